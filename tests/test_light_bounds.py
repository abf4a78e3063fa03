"""Light bounds under float32 rounding (light_bounds, module docstring "Rounding"): the importance
of a light or node is 0 only where no light in it can reach the point.

Two inputs that once rounded a positive bound to 0 (a float32 box centre far from the origin next
to a sub-millimetre triangle; a node cone seen from almost straight behind), and the error bound
the margins rest on, checked on adversarial rows: float32 cos theta' is never below the exact
cosine (float64 angles, the exact centre and radius) by more than ``COS_ERROR``.
"""
import math
from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings, strategies as st

from slc.backend import mi
from slc.light_bounds import COS_ERROR, COS_MARGIN, Bounds, BoundsTable, light_bounds
from slc.lights import TRIANGLE
from slc.samplers.bvh import BVHSampler


def vec(T, a):
    a = np.asarray(a, np.float32)
    return T(*(mi.Float(np.ascontiguousarray(a[:, k])) for k in range(3)))


def triangles(P):
    """The part of a LightSet that light_bounds and the BVH read, for triangles P (n, 3, 3)."""
    P = np.asarray(P, np.float64)
    nrm = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    unit = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    n = len(P)
    return SimpleNamespace(num_lights=n, np_kind=np.full(n, TRIANGLE, np.uint32), np_p0=P[:, 0], np_p1=P[:, 1],
                           np_p2=P[:, 2], np_center=P.mean(1), np_radius=np.linalg.norm(P - P.mean(1)[:, None], axis=2).max(1),
                           np_normal=unit, np_shading_axis=unit, np_shading_spread=np.zeros(n), np_power=np.ones(n))


def reaches(P, normal, x):
    """Exact (float64 on float32 inputs): some point of triangle P faces x, i.e. its plane has x
    in front of at least one vertex."""
    return np.max(np.einsum("j,pkj->pk", normal, x[:, None] - P[None]), axis=1) > 0


def importance(table, rows, x, n):
    return np.array(table.importance(mi.UInt32(np.asarray(rows, np.uint32)), vec(mi.Point3f, x),
                                     vec(mi.Normal3f, n), mi.Bool(True)), np.float64)


def test_float32_centre_far_from_origin():
    """A triangle of one-ulp edges (0.5 mm) at 10^4, whose box centre float32 rounds by as much as
    its radius: every grazing point 1-30 cm away that the triangle reaches keeps importance > 0
    (before the margins: 257 of the ~10k reached points had 0)."""
    P = np.array([[[-4606.2236328125, -5565.59130859375, -2123.201904296875],
                   [-4606.22314453125, -5565.59130859375, -2123.202392578125],
                   [-4606.22314453125, -5565.591796875, -2123.201904296875]]])
    L = triangles(P)
    table = BoundsTable(light_bounds(L))
    rng = np.random.default_rng(0)
    count = 20_000
    w = L.np_normal[0]
    t = rng.normal(size=(count, 3))
    t -= (t @ w)[:, None] * w
    t /= np.linalg.norm(t, axis=1)[:, None]
    dist = rng.uniform(0.01, 0.3, count)[:, None]
    h = rng.uniform(-1e-3, 1e-3, count)[:, None]  # a few ulps either side of the plane
    x = (L.np_center + dist * t + h * w).astype(np.float32).astype(np.float64)
    reach = reaches(P[0], w, x)
    assert 0.3 * count < reach.sum() < 0.7 * count, "the points straddle the plane"
    imp = importance(table, np.zeros(count), x, -t)
    assert np.all(imp[reach] > 0), f"{np.sum(imp[reach] <= 0)} reached points have importance 0"


def test_node_cone_seen_from_behind():
    """Two 10-micron triangles whose normals lean 1e-4 short of +-x from +z, and a third light
    elsewhere: the pair's node has a cone of half angle pi/2 - 1e-4 about +z. From 1 m below, 1e-4 to 2.4e-4 off the -z axis, triangle 0
    still faces the point, but float32 rounded cos theta_w to -1 there and sin theta_w =
    sqrt(1 - cos^2) to 0: the node's importance, and so both lights' masses, were 0."""
    gamma, s = 1e-4, 1e-5
    alpha = math.pi / 2 - gamma
    tri = []
    for sign in (1, -1):
        n = np.array([sign * math.sin(alpha), 0.0, math.cos(alpha)])
        u = np.array([0.0, 1.0, 0.0])
        v = np.cross(n, u)
        c = np.array([sign * s, 0.0, 0.0])
        tri.append([c, c + s * u, c + s * v])  # wound along n: (u x (n x u)) = n
    tri.append([[0.5, 0, 0], [0.5, 0.1, 0], [0.6, 0, 0]])  # a third light, facing down, so that the pair is a node
    L = triangles(np.array(tri).astype(np.float32))
    assert np.allclose(L.np_normal[:, 1], 0) and L.np_normal[0, 0] > 0 > L.np_normal[1, 0]
    sampler = BVHSampler(L)
    assert sampler.tree.num_nodes == 5 and sorted(sampler.tree.order[sampler.tree.first[3:]]) == [0, 1]
    eps = np.linspace(0.0, 3e-4, 301)
    x = np.stack([eps, np.zeros_like(eps), -np.ones_like(eps)], 1).astype(np.float32).astype(np.float64)
    reach = reaches(np.array(tri)[0], L.np_normal[0], x)
    assert reach.sum() > 100
    m = np.array(sampler.mass(vec(mi.Point3f, x), vec(mi.Normal3f, -x), mi.UInt32(np.zeros(len(x), np.uint32)),
                              mi.Bool(True)))
    assert np.all(m[reach] > 0), f"{np.sum(m[reach] <= 0)} of {reach.sum()} reached points have mass 0"


def exact_cosines(b, x, n):
    """cos theta' and cos theta_i' of rows b at points x, normals n, in float64 with angles from
    atan2 (accurate at every angle), the exact box centre and radius."""
    c = 0.5 * (b.lo + b.hi)
    r = np.linalg.norm(0.5 * (b.hi - b.lo), axis=1)
    d = x - c
    dist = np.linalg.norm(d, axis=1)
    wi = d / np.maximum(dist, 1e-300)[:, None]  # at the centre itself: inside (theta_b = pi)
    theta_w = np.arctan2(np.linalg.norm(np.cross(b.axis, wi), axis=1), np.sum(b.axis * wi, 1))
    theta_w = np.where(b.two_sided, np.minimum(theta_w, math.pi - theta_w), theta_w)
    theta_b = np.where(dist <= r, math.pi, np.arcsin(np.minimum(r / np.maximum(dist, 1e-300), 1.0)))
    cos_p = np.cos(np.maximum(theta_w - b.theta_o - theta_b, 0.0))
    theta_i = np.arctan2(np.linalg.norm(np.cross(wi, n), axis=1), np.abs(np.sum(wi * n, 1)))
    return cos_p, np.cos(np.maximum(theta_i - theta_b, 0.0))


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), magnitude=st.sampled_from([1.0, 1e2, 1e3, 1e4, 1e5]),
       size=st.sampled_from([1e-6, 1e-4, 1e-2, 1.0]), dist=st.sampled_from([1e-3, 1e-1, 1.0, 30.0]),
       cone=st.sampled_from(["zero", "small", "half", "near_half", "any"]), two_sided=st.booleans())
def test_float32_cosines_within_the_error_bound(seed, magnitude, size, dist, cone, two_sided):
    """Rows placed where rounding hurts: boxes of float32 corners of every size far from the
    origin, points (float32) on the edge of the bound, theta_w = pi/2 + theta_o + theta_b +- 1e-4
    (grazing; behind the axis for cones near pi/2): float32 cos theta' >= exact - COS_ERROR, the
    receiver's likewise, and importance > 0 wherever the exact bound is above cos theta_e."""
    rng = np.random.default_rng(seed)
    k = 2000
    center = rng.uniform(-1, 1, (k, 3)) * magnitude
    half = size * rng.uniform(0, 1, (k, 3)) ** 2
    lo = (center - half).astype(np.float32).astype(np.float64)
    hi = np.maximum((center + half).astype(np.float32).astype(np.float64), lo)
    axis = unit(rng.normal(size=(k, 3)))
    theta_o = {"zero": np.zeros(k), "small": rng.uniform(0, 1e-3, k), "half": np.full(k, math.pi / 2),
               "near_half": math.pi / 2 - rng.uniform(0, 1e-3, k), "any": rng.uniform(0, math.pi, k)}[cone]
    b = Bounds(lo, hi, axis, theta_o, np.full(k, math.pi / 2), np.ones(k), np.full(k, two_sided))
    # A point at distance D from the centre whose direction makes the bound's critical angle.
    c = 0.5 * (lo + hi)
    r = np.linalg.norm(0.5 * (hi - lo), axis=1)
    D = dist * rng.uniform(1, 2, k) + 2 * r
    theta_w = np.clip(math.pi / 2 + theta_o + np.arcsin(r / D) + rng.uniform(-1e-4, 1e-4, k), 0, math.pi)
    perp = unit(np.cross(axis, rng.normal(size=(k, 3))))
    to_x = np.cos(theta_w)[:, None] * axis + np.sin(theta_w)[:, None] * perp
    x = (c + D[:, None] * to_x).astype(np.float32).astype(np.float64)
    # Receivers near grazing the light too.
    n = unit(unit(np.cross(to_x, rng.normal(size=(k, 3)))) + rng.uniform(-1e-4, 1e-4, (k, 1)) * to_x)
    n = unit(n.astype(np.float32).astype(np.float64))
    table = BoundsTable(b)
    rows = mi.UInt32(np.arange(k, dtype=np.uint32))
    cos_p, cos_pi, _, _ = table.cosines(rows, vec(mi.Point3f, x), vec(mi.Normal3f, n), mi.Bool(True))
    ref_p, ref_pi = exact_cosines(b, x, n)
    low_p = ref_p - np.array(cos_p, np.float64)
    low_pi = ref_pi - np.array(cos_pi, np.float64)
    assert low_p.max() <= COS_ERROR, f"cos theta' below the exact one by {low_p.max():.3g} > {COS_ERROR:.3g}"
    assert low_pi.max() <= COS_ERROR, f"cos theta_i' below the exact one by {low_pi.max():.3g} > {COS_ERROR:.3g}"
    imp = importance(table, np.arange(k), x, n)
    assert np.all(imp[ref_p > 0] > 0)
    assert COS_ERROR < COS_MARGIN


def test_importance_unchanged_away_from_the_margin():
    """The margins move importance only where a cosine is below COS_MARGIN (and by the relative
    2^-20 of the radius): elsewhere it is pbrt-v4's formula, here against float64."""
    rng = np.random.default_rng(5)
    k = 4000
    lo = rng.uniform(-2, 2, (k, 3))
    hi = lo + rng.uniform(0, 0.3, (k, 3))
    b = Bounds(lo, hi, unit(rng.normal(size=(k, 3))), rng.uniform(0, math.pi, k), np.full(k, math.pi / 2),
               rng.uniform(0.1, 2, k), rng.uniform(size=k) < 0.3)
    x = rng.uniform(-4, 4, (k, 3))
    n = unit(rng.normal(size=(k, 3)))
    ref_p, ref_pi = exact_cosines(b, x, n)
    d2 = np.sum(np.square(x - 0.5 * (lo + hi)), 1)
    r2 = np.sum(np.square(0.5 * (hi - lo)), 1)
    ref = np.where(ref_p > 1e-20, b.phi * ref_p * ref_pi / np.maximum(d2, r2), 0.0)
    imp = importance(BoundsTable(b), np.arange(k), x, n)
    clear = (ref_p > 1e-3) & (ref_pi > 1e-3)
    assert clear.sum() > k / 4 and np.all(imp[ref_p < -1e-3] == 0)
    np.testing.assert_allclose(imp[clear], ref[clear], rtol=2e-3)
