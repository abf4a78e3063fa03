"""``LightSet.sample_point`` and ``pdf_point``: the density a point is drawn with is the density
claimed for it, and integrating a constant with the samples gives the light's solid angle.

Scene: ``test_lights.mixed_scene`` (triangle meshes, one with a flipped face, a rectangle, a disk
and a sphere area emitter, a point and a spot light). Exact values: the solid angle of a triangle
(Van Oosterom & Strackee 1983), of a sphere (2 pi (1 - sqrt(1 - r^2 / d^2))) and of a disk seen
from its axis (2 pi (1 - h / sqrt(h^2 + r^2))); a point light's weight is I / d^2.
"""
import math

import numpy as np
import pytest

from slc.backend import dr, mi
from slc.lights import TRIANGLE
from stattest import assert_unbiased
from test_lights import lights_of, mixed  # noqa: F401 - the module fixture

RUNS, PER_RUN = 32, 4096


def interactions(x, normal=None):
    """Shading points at the rows of x (n, 3) as Mitsuba interactions."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(x))
    si.p = mi.Point3f(*(mi.Float(np.ascontiguousarray(x[:, k], np.float32)) for k in range(3)))
    nrm = np.tile([0.0, 0.0, 1.0], (len(x), 1)) if normal is None else normal
    si.n = mi.Normal3f(*(mi.Float(np.ascontiguousarray(nrm[:, k], np.float32)) for k in range(3)))
    si.sh_frame = mi.Frame3f(si.n)
    return si


def triangle_solid_angle(P, x):
    """Solid angle of triangles P (n, 3, 3) from points x (n, 3), 0 where x is behind them
    (the side opposite ``normal``: one-sided emitters send nothing there)."""
    a, b, c = (P[:, k] - x for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb \
        + np.einsum("ij,ij->i", b, c) * la
    return np.abs(2.0 * np.arctan2(det, den))


def pairs(scene, L):
    """(light index, shading point, exact solid angle) for every area light at a few points,
    near and far, in front and (triangles) behind."""
    out = []
    for j in np.flatnonzero(L.np_kind == TRIANGLE):
        c, n = L.np_center[j], L.np_normal[j]
        t = np.cross(n, [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        P = np.stack([L.np_p0[j], L.np_p1[j], L.np_p2[j]])[None]
        for x in (c + 0.1 * n + 0.2 * t, c + 1.5 * n - 0.7 * t, c - 0.5 * n):
            front = np.dot(x - c, n) > 0
            out.append((j, x, triangle_solid_angle(P, x[None])[0] if front else 0.0))
    (disk,) = lights_of(scene, L, "disk")
    for h in (0.3, 2.0):
        out.append((disk, np.array([4.0, 4.0, 1.0 + h]), 2 * math.pi * (1 - h / math.hypot(h, 0.5))))
    (ball,) = lights_of(scene, L, "ball")
    for x in (np.array([-3.0, 4.0, 1.6]), np.array([-1.0, 2.5, 0.0])):
        d = np.linalg.norm(x - [-3.0, 4.0, 1.0])
        out.append((ball, x, 2 * math.pi * (1 - math.sqrt(1 - (0.25 / d) ** 2))))
    j, x, omega = zip(*out)
    return np.array(j, np.uint32), np.array(x), np.array(omega)


def draw(L, j, x, count, seed, warp=None):
    """``count`` sample_point draws for each (j, x) pair -> (weight (count, pairs, 3), PointSample)."""
    n = len(j) * count
    smp = mi.load_dict({"type": "independent"})
    smp.seed(seed, n)
    u = smp.next_2d()
    if warp is not None:
        u = warp(u)
    s = L.sample_point(mi.UInt32(np.tile(j, count)), interactions(np.tile(x, (count, 1))), u, mi.Bool(True))
    w = dr.select(s.ok, s.weight, 0.0)
    dr.eval(w)
    return np.array(w).T.reshape(count, len(j), 3), s


def run_means(L, j, x, warp=None):
    """RUNS independent estimates of E[weight] per pair and channel, each from PER_RUN draws."""
    w, _ = draw(L, j, x, RUNS * PER_RUN, seed=11, warp=warp)
    return w.astype(np.float64).reshape(RUNS, PER_RUN, len(j), 3).mean(axis=1).reshape(RUNS, -1)


def test_weight_integrates_to_radiance_times_solid_angle(mixed):
    """E[Le / q] over y ~ q is Le times the solid angle of the light's front side: q is a density
    that covers the whole light (triangles, disk, sphere). Deterministic weights (the sphere's
    cone sampling) get a floor of 3e-5 relative for float32 rounding."""
    scene, L = mixed
    j, x, omega = pairs(scene, L)
    exact = (L.np_radiance[j] * omega[:, None]).ravel()
    assert_unbiased(run_means(L, j, x), exact, min_se=3e-5 * exact, what="E[Le/q]")


def test_negative_control_wrong_warp_fails(mixed):
    """Barycentrics drawn with u.x instead of sqrt(u.x) are not uniform in area while q still says
    they are: the same test must fail."""
    scene, L = mixed
    j, x, omega = pairs(scene, L)
    exact = (L.np_radiance[j] * omega[:, None]).ravel()
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(run_means(L, j, x, warp=lambda u: mi.Point2f(dr.square(u.x), u.y)), exact,
                        min_se=3e-5 * exact)


def test_pdf_point_is_the_sampled_density(mixed):
    """Trace the ray from x toward each sampled y: where it hits y on the same light, pdf_point
    of the hit equals the q sample_point gave (up to float32 rounding of the hit point). The ray
    starts at x itself: ``spawn_ray``'s offset (1 + |x|) 8.9e-5 along the normal would move it."""
    scene, L = mixed
    j, x, _ = pairs(scene, L)
    count = 256
    _, s = draw(L, j, x, count, seed=5)
    jj, xx = np.tile(j, count), np.tile(x, (count, 1))
    si_x = interactions(xx)
    hit = scene.ray_intersect(mi.Ray3f(si_x.p, s.d))
    em = hit.emitter(scene)
    on = hit.is_valid() & (em != None) & s.ok  # noqa: E711 - Dr.Jit pointer comparison
    same = on & (L.hit_index(hit, em, on) == mi.UInt32(jj)) & (dr.norm(hit.p - s.p) < 1e-5)
    q = L.pdf_point(mi.UInt32(jj), mi.Interaction3f(si_x), hit, same)
    keep = np.array(same)
    assert keep.sum() > 0.5 * np.array(s.ok).sum(), "most sampled points should be hit directly"
    assert set(jj[keep]) == set(j[np.array([o.any() for o in np.array(s.ok).reshape(count, -1).T])])
    np.testing.assert_allclose(np.array(q)[keep], np.array(s.pdf)[keep], rtol=2e-5)
    # Behind a triangle sample_point cannot draw the point, and its density there is 0.
    back = mi.Interaction3f(interactions(2 * np.array(hit.p).T - xx))
    q_back = np.array(L.pdf_point(mi.UInt32(jj), back, hit, same))
    assert np.all(q_back[keep & (L.np_kind[jj] == TRIANGLE)] == 0)


def test_point_and_spot_are_deltas_with_weight_intensity_over_d2(mixed):
    """A point light and a spot light seen on its axis: delta samples of weight I / d^2."""
    scene, L = mixed
    ems = scene.emitters()
    by_id = {ems[e].id(): i for i, e in enumerate(L.np_emitter)}
    j = np.array([by_id["bulb"], by_id["spot"]], np.uint32)
    x = np.array([[1.0, 2.0, 1.0], [0.0, 1.0, 0.0]])  # 2 below the bulb; 4 down the spot's axis
    _, s = draw(L, j, x, 1, seed=1)
    assert np.all(np.array(s.delta)) and np.all(np.array(s.ok))
    want = np.array([[4, 5, 6], [1, 2, 3]]) / np.array([[4.0], [16.0]])
    np.testing.assert_allclose(np.array(s.weight).T, want, rtol=1e-5)
    np.testing.assert_allclose(np.array(s.p).T, [[1, 2, 3], [0, 5, 0]], atol=1e-6)
