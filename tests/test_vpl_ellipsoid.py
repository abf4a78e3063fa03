"""The closed-form ellipsoid of a GGX reflection lobe (slc.vpl.ellipsoid): containment, tightness,
the gauge, and numpy/Dr.Jit agreement. The lobe is sampled straight from its definition."""
import numpy as np
import pytest

from slc.backend import mi
from slc.vpl.ellipsoid import axis_bound, gauge, lobe_ellipsoid

ALPHAS = np.geomspace(0.01, 1.0, 12)
THETAS = np.radians(np.linspace(0.0, 89.0, 12))
#: The bound is exact in real arithmetic and touches S (at th = 0 the lobe lies on it), so computed
#: gauges of touching points are 1 up to the rounding of ~100 float64 operations on O(1/alpha)
#: quantities (seen: 1 + 2e-12). 1e-9 sits well above that and far below a real miss (2e-2 below).
TOL = 1e-9


def _directions(alpha, th):
    """Unit w with w_z >= 0: a Fibonacci hemisphere, a horizon band, and a patch about w_r made by
    half vectors h ~ (alpha U, alpha V, 1) (geometric radii, so the tip and the tails are dense)."""
    s, c = np.sin(th), np.cos(th)
    ws = np.array([s, 0.0, c])
    k = np.arange(20000) + 0.5
    z = k / k.size
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    fib = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], 1)
    zb, pb = np.meshgrid([0.0, 1e-9, 1e-6, 1e-4, 1e-2], np.linspace(0.0, np.pi, 2000))
    zb, pb = zb.ravel(), pb.ravel()
    band = np.stack([np.sqrt(1 - zb * zb) * np.cos(pb), np.sqrt(1 - zb * zb) * np.sin(pb), zb], 1)
    rr, pp = np.meshgrid(np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 150)]), np.linspace(0.0, np.pi, 150))
    h = np.stack([alpha * (rr * np.cos(pp)).ravel(), alpha * (rr * np.sin(pp)).ravel(), np.ones(rr.size)], 1)
    h /= np.linalg.norm(h, axis=1)[:, None]
    patch = 2.0 * (h @ ws)[:, None] * h - ws
    w = np.vstack([fib, band, patch])
    w /= np.linalg.norm(w, axis=1)[:, None]
    return w[w[:, 2] >= 0.0], ws


def _lobe(alpha, th):
    """T(w) w for the directions above: T = sqrt(D(h) / D(n)), D the GGX distribution, 0 below."""
    w, ws = _directions(alpha, th)
    h = w + ws
    h /= np.linalg.norm(h, axis=1)[:, None]

    def ggx(hz):
        return alpha**2 / (np.pi * ((alpha**2 - 1.0) * hz**2 + 1.0) ** 2)

    return np.sqrt(ggx(h[:, 2]) / ggx(1.0))[:, None] * w


def _max_gauge(p, e):
    return float(np.max(gauge(p[:, 0], p[:, 1], p[:, 2], *e)))


@pytest.mark.parametrize("alpha", ALPHAS)
def test_contains_lobe_and_is_tight(alpha):
    for th in THETAS:
        e = lobe_ellipsoid(alpha, np.cos(th))
        p = _lobe(alpha, th)
        worst = _max_gauge(p, e)
        assert worst <= 1.0 + TOL, (alpha, np.degrees(th), worst)
        # negative control: the same ellipsoid, semi-axes 2 % shorter, misses part of the lobe
        shrunk = e[:4] + tuple(0.98 * np.asarray(a) for a in e[4:])
        assert _max_gauge(p, shrunk) > 1.0, (alpha, np.degrees(th))
        assert worst > 0.98  # and scaled by 0.98 about the origin too


def test_origin_inside():
    a, th = np.meshgrid(np.geomspace(0.01, 1.0, 40), np.radians(np.linspace(0.0, 89.9, 40)))
    cx, cz, ax, az, a1, a2, a3 = lobe_ellipsoid(a.ravel(), np.cos(th.ravel()))
    assert np.all(((cx * ax + cz * az) / a1) ** 2 + ((cz * ax - cx * az) / a2) ** 2 < 1.0)
    assert np.all(gauge(0.0, 0.0, 0.0, cx, cz, ax, az, a1, a2, a3) == 0.0)
    assert np.all(np.isfinite([cx, cz, ax, az, a1, a2, a3])) and np.allclose(ax * ax + az * az, 1.0)


def test_gauge_matches_bisection():
    rng = np.random.default_rng(7)
    n = 2000
    e = lobe_ellipsoid(rng.uniform(0.01, 1.0, n), rng.uniform(0.01, 1.0, n))
    cx, cz, ax, az, a1, a2, a3 = e
    p = rng.normal(size=(n, 3)) * rng.uniform(0.01, 2.0, (n, 1))

    def inside(rho):  # is p / rho in E?
        q = p / rho[:, None]
        dx, dz = q[:, 0] - cx, q[:, 2] - cz
        return ((dx * ax + dz * az) / a1) ** 2 + ((dz * ax - dx * az) / a2) ** 2 + (q[:, 1] / a3) ** 2 <= 1.0

    lo, hi = np.full(n, 1e-12), np.full(n, 1e12)
    for _ in range(200):
        mid = np.sqrt(lo * hi)
        ok = inside(mid)
        hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
    assert np.allclose(gauge(p[:, 0], p[:, 1], p[:, 2], *e), hi, rtol=1e-9)
    # an ellipsoid with the origin on its boundary: centre (0, 0, 1), unit sphere
    g = gauge(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(4), np.array([0.0, 2.0, -1.0, -1e-3]), 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    assert g[0] == 0.0 and g[1] == pytest.approx(1.0) and np.isinf(g[2]) and np.isinf(g[3])


def test_drjit_matches_numpy():
    rng = np.random.default_rng(3)
    n = 4096
    a = rng.uniform(0.01, 1.0, n).astype(np.float32)
    c = np.concatenate([[1.0, 1.0 - 2**-24, 0.7071068, 1e-3], rng.uniform(0.0, 1.0, n - 4)]).astype(np.float32)
    c[c == 0.0] = 1e-3
    ref = lobe_ellipsoid(a.astype(np.float64), c.astype(np.float64))
    got = [np.asarray(x, np.float64) for x in lobe_ellipsoid(mi.Float(a), mi.Float(c))]
    for i in (0, 1, 6):  # centre and a3 are unique; the xz-plane axes may swap where a1 ~ a2
        assert np.allclose(got[i], ref[i], rtol=1e-4, atol=1e-6), i
    # points rho * (a point of E's boundary): their gauge is rho, float32 or not
    cx, cz, ax, az, a1, a2, a3 = ref
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    rho = rng.uniform(0.0, 1.5, n)
    l1, l2 = a1 * u[:, 0], a2 * u[:, 1]
    p = rho[:, None] * np.stack([cx + l1 * ax - l2 * az, a3 * u[:, 2], cz + l1 * az + l2 * ax], 1)
    assert np.allclose(gauge(*p.T, *ref), rho, rtol=1e-9, atol=1e-12)
    g_dr = np.asarray(gauge(*(mi.Float(x.astype(np.float32)) for x in p.T), *(mi.Float(x.astype(np.float32)) for x in got)))
    assert np.allclose(g_dr, rho, rtol=1e-4, atol=1e-6)


def test_axis_bound_holds_every_direction():
    """``axis_bound``: every unit direction w at angle psi from the axis meets the ellipsoid no
    farther than side / sin psi (psi <= 90 deg) and back (beyond): 1 / gauge(w) <= that, for lobes
    of every roughness and angle, with directions dense about the axis and behind the origin.
    Negative control: without the part behind the origin (back = side) the bound fails."""
    a, th = np.meshgrid(np.geomspace(0.01, 1.0, 10), np.radians(np.linspace(0.0, 89.0, 10)))
    rng = np.random.default_rng(11)
    w = rng.normal(size=(20000, 3))
    w /= np.linalg.norm(w, axis=1)[:, None]
    missed_without_back = False
    for alpha, t in zip(a.ravel(), th.ravel()):
        e = lobe_ellipsoid(alpha, np.cos(t))
        ux, uz, side, back = axis_bound(*e)
        assert np.isfinite(side) and side <= back
        u = np.array([ux, 0.0, uz])
        # the random directions, and a fan about the axis (psi from 1e-4 rad to pi)
        psi = np.concatenate([np.geomspace(1e-4, np.pi, 400)] * 2)
        v = np.array([-uz, 0.0, ux]) * np.where(np.arange(psi.size) < 400, 1.0, 0.0)[:, None] \
            + np.array([0.0, 1.0, 0.0]) * np.where(np.arange(psi.size) >= 400, 1.0, 0.0)[:, None]
        fan = np.cos(psi)[:, None] * u + np.sin(psi)[:, None] * v
        d = np.vstack([w, fan])
        cos = np.clip(d @ u, -1.0, 1.0)
        angle = np.arccos(cos)
        extent = 1.0 / gauge(d[:, 0], d[:, 1], d[:, 2], *e)
        bound = np.where(angle <= np.pi / 2, side / np.maximum(np.sin(angle), 1e-300), back)
        assert np.all(extent <= bound * (1 + 1e-9)), (alpha, np.degrees(t))
        behind = angle > np.pi / 2
        missed_without_back |= bool(np.any(extent[behind] > side * (1 + 1e-9)))
    assert missed_without_back
