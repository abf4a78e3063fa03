"""A closed-form ellipsoid that contains the reflection lobe of a glossy (GGX) VPL.

Canonical frame: n = z, w_s = (s, 0, c), mirror w_r = (-s, 0, c), e1 = (c, 0, s), y. The lobe is
S = {t w : w_z > 0, 0 <= t <= T(w)}, T = sqrt(D(h)/D(n)) = a^2 / (a^2 h_z^2 + |h_t|^2) (a = alpha).

1. Every w (but -w_s) has a half vector h with h_z > 0 (T and w(h) = 2(h.w_s)h - w_s are even in h).
   With (xi, eta, zeta) = unit(h_x/a, h_y/a, h_z), A = (1+a^2)/2, C = (1-a^2)/2, in (w_r, e1, y):
       T w = (1 - 2A(xi^2+eta^2) + 2a^2 s^2 eta^2,  2a zeta xi - 2a^2 sc eta^2,  2a eta (c zeta + a s xi)).
2. Rotating (xi, zeta) by the angle with (cos, sin) ~ (c, a s) (g = sqrt(c^2 + a^2 s^2)) turns this into
       T w = C w_r + L mu + kappa eta^2 w_s,   L = diag(A, a, a g),   kappa = a^2 s^2 (1-a^2) / g^2,
   mu = R_gamma(z'^2 - x'^2 - eta^2, 2z'x', 2z'eta) a unit vector (cos, sin gamma = (c^2 - a^2 s^2,
   2acs)/g^2): the spheroid of the case c = 1 (exact there), squeezed to a g across the plane of
   incidence and sheared by kappa eta^2 along w_s. In x = L^-1(p - C w_r): x = mu + e om,
   e = eta^2 in [0, 1], om = kappa (cos 2th / A, sin 2th / a, 0), and mu_3^2 = 2e(1 + b.mu),
   b = (cos gamma, sin gamma, 0). Hence mu_in = (1-e)u - e b, mu_3^2 = 2e(1-e)(1 + u.b), u a unit 2-vector.
3. Ball about o = BETA om: |x - o|^2 = 1 - e^2 + |eW - o|^2 + 2(1-e) u.(e om - o), W = om - b, so by
   Cauchy-Schwarz |x - o|^2 <= f(e) = 1 - e^2 + |eW - o|^2 + 2(1-e)|om||e - BETA|: piecewise quadratic,
   max over [0, 1] exact from five candidates. lam = sqrt(max f): semi-axes lam (A, a, a g) about
   C w_r + BETA kappa w_s contain the whole (unclipped) lobe. BETA only tunes tightness (any value is valid).
4. S lies in z >= 0: the deep-cut (Loewner-John) ellipsoid of E cut by the horizon,
       c' = c - tau g_hat, P' = rho (P - sig g_hat g_hat^T),  tau = (1+3d)/4, sig = 2tau/(1+d), rho = 9(1-d^2)/8,
   d = -c_z / sqrt(P_zz) >= -1/3 (clamped: d = -1/3 is the identity), g_hat = -P z / sqrt(P_zz), contains
   E n {z >= 0}: in E's unit-ball frame y, the new gauge^2 of a point is at most a convex function of
   y along the cut normal, equal to 1 at both ends of the kept interval (y_n = -1 and y_n = -d).
   The origin is interior to the unclipped lobe (T >= a^2 > 0) and lies on z = 0, so it is inside.
"""
import numpy as np

from slc.backend import dr, mi

#: Centre shift along om (step 3): the volume-optimal shift is 0.09..0.16 over alpha in [0.01, 1].
BETA = 0.125
_TINY = 1e-30


def _lib(*xs):
    if all(isinstance(x, (np.ndarray, float, int, np.floating)) for x in xs):
        return np, np.where
    return dr, dr.select


def lobe_ellipsoid(alpha, cos_s):
    """(cx, cz, ax, az, a1, a2, a3): centre (cx, 0, cz), semi-axis a1 along (ax, 0, az), a2 along
    (-az, 0, ax), a3 along y, of an ellipsoid containing the normalised lobe S (peak T = 1) and the
    origin, for GGX roughness ``alpha`` and cos_s = w_s.n; numpy or Dr.Jit arrays. See the module text."""
    m, where = _lib(alpha, cos_s)
    if m is np:
        alpha, cos_s = np.asarray(alpha, np.float64), np.asarray(cos_s, np.float64)
    a, c = alpha, cos_s
    s = m.sqrt(m.maximum((1.0 - c) * (1.0 + c), 0.0))
    a2, big_a, one_m_a2 = a * a, 0.5 * (1.0 + a * a), (1.0 - a) * (1.0 + a)
    g2 = c * c + a2 * s * s
    kap = a2 * s * s * one_m_a2 / g2
    om1, om2 = kap * (c * c - s * s) / big_a, kap * 2.0 * s * c / a
    w1, w2 = om1 - (c * c - a2 * s * s) / g2, om2 - 2.0 * a * s * c / g2
    n = m.sqrt(om1 * om1 + om2 * om2)
    # f(e) = q2 e^2 + q1 e + q0 on [0, BETA] (sign -1) and [BETA, 1] (sign +1)
    b2, b1, b0 = w1 * w1 + w2 * w2 - 1.0, -2.0 * BETA * (w1 * om1 + w2 * om2), 1.0 + BETA * BETA * n * n
    lam2 = m.maximum((1.0 + BETA * n) ** 2, (w1 - BETA * om1) ** 2 + (w2 - BETA * om2) ** 2)
    for sign, lo, hi in ((-1.0, 0.0, BETA), (1.0, BETA, 1.0)):
        q2, q1, q0 = b2 - sign * 2.0 * n, b1 + sign * 2.0 * n * (1.0 + BETA), b0 - sign * 2.0 * n * BETA
        e = m.minimum(m.maximum(q1 / (2.0 * m.maximum(-q2, _TINY)), lo), hi)
        lam2 = m.maximum(lam2, (q2 * e + q1) * e + q0)
    lam = m.sqrt(lam2)
    r1, r2, a3 = lam * big_a, lam * a, lam * a * m.sqrt(g2)
    cx = -0.5 * one_m_a2 * s + BETA * kap * s
    cz = 0.5 * one_m_a2 * c + BETA * kap * c
    # deep cut by the horizon z >= 0 (step 4)
    pxx, pxz, pzz = r1 * r1 * s * s + r2 * r2 * c * c, (r2 * r2 - r1 * r1) * s * c, r1 * r1 * c * c + r2 * r2 * s * s
    sz = m.sqrt(pzz)
    d = m.maximum(-cz / sz, -1.0 / 3.0)
    tau, rho = (1.0 + 3.0 * d) / 4.0, 9.0 * (1.0 - d * d) / 8.0
    sig = 2.0 * tau / (1.0 + d)
    cx, cz = cx + tau * pxz / sz, cz + tau * sz
    p, q, r = rho * (pxx - sig * pxz * pxz / pzz), rho * (1.0 - sig) * pxz, rho * (1.0 - sig) * pzz
    a3 = a3 * m.sqrt(rho)
    # principal axes of [[p, q], [q, r]], by the branch without cancellation
    hd = 0.5 * (p - r)
    rad = m.sqrt(hd * hd + q * q)
    l1 = 0.5 * (p + r) + rad
    l2 = (p * r - q * q) / l1
    vx, vz = where(hd >= 0.0, hd + rad, q), where(hd >= 0.0, q, rad - hd)
    nv = m.sqrt(vx * vx + vz * vz)
    ax, az = where(nv > 0.0, vx / m.maximum(nv, _TINY), 1.0), where(nv > 0.0, vz / m.maximum(nv, _TINY), 0.0)
    return cx, cz, ax, az, m.sqrt(l1), m.sqrt(m.maximum(l2, 0.0)), a3


def frame(normal, w, fallback):
    """The canonical frame of a lobe lit from (or seen from) the unit direction ``w`` (Dr.Jit): its
    tangent is w's part in the surface (``fallback``'s where w is the normal), then the bitangent
    and ``normal`` (z)."""
    t = w - normal * dr.dot(normal, w)
    t = dr.select(dr.squared_norm(t) > 1e-12, t, fallback - normal * dr.dot(normal, fallback))
    t = dr.normalize(t)
    return mi.Frame3f(t, dr.cross(normal, t), normal)


def scaled(shape, length):
    """``lobe_ellipsoid``'s (cx, cz, ax, az, a1, a2, a3) for a lobe ``length`` times as long: the
    centre and semi-axes times it, the axis direction as it is."""
    cx, cz, ax, az, a1, a2, a3 = shape
    return cx * length, cz * length, ax, az, a1 * length, a2 * length, a3 * length


def axis_bound(cx, cz, ax, az, a1, a2, a3):
    """(ux, uz, side, back) of an ellipsoid (``lobe_ellipsoid``'s tuple) that holds the origin: the unit
    axis u = (ux, 0, uz) from the origin through its centre c, ``side`` D = the farthest any of its
    points lies from that line, and ``back`` = sqrt(B^2 + D^2), B = how far it reaches behind the
    origin along -u. A unit w at angle psi from u meets E at t w only for t sin psi <= D and, where
    psi > 90 deg, t |cos psi| <= B; so 1 / gauge(w) <= D / sin psi for psi <= 90 deg and <= ``back``
    beyond (t^2 = t^2 sin^2 + t^2 cos^2). As the line holds c, D^2 is the largest eigenvalue of E's
    shape matrix P across u: in the plane of incidence u'.P u' (u' = u turned by 90 deg), or a3^2.
    The centre at the origin (no axis) gives side = back = inf."""
    m, where = _lib(cx, cz, ax, az, a1, a2, a3)
    length = m.sqrt(cx * cx + cz * cz)
    ok = length > _TINY
    ux, uz = where(ok, cx / m.maximum(length, _TINY), 0.0), where(ok, cz / m.maximum(length, _TINY), 1.0)

    def quad(x, z):  # v.P v for v = (x, 0, z)
        return (a1 * (x * ax + z * az)) ** 2 + (a2 * (z * ax - x * az)) ** 2

    side = m.sqrt(m.maximum(quad(-uz, ux), a3 * a3))
    behind = m.maximum(m.sqrt(quad(ux, uz)) - length, 0.0)
    inf = np.inf if m is np else dr.inf
    return ux, uz, where(ok, side, inf), where(ok, m.sqrt(behind * behind + side * side), inf)


def gauge(px, py, pz, cx, cz, ax, az, a1, a2, a3):
    """rho >= 0 with p on the boundary of rho * E (E scaled about the origin): rho <= 1 iff p in E.

    With u = p and v = centre in E's axes, each divided by its semi-axis, |u - rho v|^2 = rho^2, i.e.
    (1 - |v|^2) rho^2 + 2 (u.v) rho - |u|^2 = 0; its root >= 0 is |u|^2 / (u.v + sqrt((u.v)^2 +
    (1 - |v|^2)|u|^2)). p = 0 gives 0; with the origin on E (|v| = 1), points with u.v <= 0 give inf."""
    m, where = _lib(px, py, pz, cx, cz, ax, az, a1, a2, a3)
    u1, u2, u3 = (px * ax + pz * az) / a1, (pz * ax - px * az) / a2, py / a3
    v1, v2 = (cx * ax + cz * az) / a1, (cz * ax - cx * az) / a2
    uu, uv = u1 * u1 + u2 * u2 + u3 * u3, u1 * v1 + u2 * v2
    k = m.maximum(1.0 - v1 * v1 - v2 * v2, 0.0)
    den = uv + m.sqrt(uv * uv + k * uu)
    inf = np.inf if m is np else dr.inf
    return where(uu > 0.0, where(den > 0.0, uu / m.maximum(den, _TINY), inf), 0.0)
