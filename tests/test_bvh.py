"""Light BVH sampler: tree invariants, frequency = pmf (pbrt-v4's lightsamplers_test.cpp pattern),
masses sum to 1, weight = 1 / mass, pmf > 0 wherever a light can contribute, and an unbiased
image against the power sampler.

Most checks run on a synthetic light set (triangles in every orientation, omnidirectional
emitters, zero-power lights) so that cone unions and importance see hard cases that the
ceiling-lit built-ins never produce.
"""
from types import SimpleNamespace

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import scenes
from slc.backend import dr, mi
from slc.lights import EMITTER, TRIANGLE
from slc.samplers.bvh import NONE, BVHSampler
from stattest import assert_unbiased, block_means, z_for


def fake_lights(num=300, omni=6, seed=2):
    """The part of a LightSet that the BVH reads: random triangles in a 4 m cube, every
    orientation, powers over three decades; ``omni`` point-like emitters; two zero-power lights."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2, 2, (num, 3))
    size = rng.uniform(0.02, 0.3, num)[:, None]
    p0, p1, p2 = (c + size * rng.normal(size=(num, 3)) for _ in range(3))
    nrm = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(nrm, axis=1)
    kind = np.full(num, TRIANGLE, np.uint32)
    kind[:omni] = EMITTER
    for p in (p0, p1, p2):
        p[:omni] = c[:omni]
    power = rng.lognormal(0, 1.2, num) * area
    power[[omni, num - 1]] = 0.0
    P = np.stack([p0, p1, p2])
    unit = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    return SimpleNamespace(
        num_lights=num, np_kind=kind, np_p0=p0, np_p1=p1, np_p2=p2, np_center=P.mean(0),
        np_radius=np.where(kind == EMITTER, rng.uniform(0, 0.1, num),
                           np.linalg.norm(P - P.mean(0), axis=2).max(0)),
        np_normal=unit, np_shading_axis=unit, np_shading_spread=np.zeros(num), np_power=power)


@pytest.fixture(scope="module", params=[1, 4], ids=["leaf1", "leaf4"])
def bvh(request):
    lights = fake_lights()
    return lights, BVHSampler(lights, leaf_size=request.param)


def shading_points(count, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.5, 2.5, (count, 3))
    n = rng.normal(size=(count, 3))
    return x, n / np.linalg.norm(n, axis=1)[:, None]


def vec(T, a):
    a = np.asarray(a, np.float32)
    return T(*(mi.Float(np.ascontiguousarray(a[:, k])) for k in range(3)))


def masses(s, lights, x, n):
    """(points, lights) matrix of mass(x_j, n_j, i) in one call."""
    P, N = len(x), lights.num_lights
    X, Nn = np.repeat(x, N, 0), np.repeat(n, N, 0)
    idx = mi.UInt32(np.tile(np.arange(N, dtype=np.uint32), P))
    return np.array(s.mass(vec(mi.Point3f, X), vec(mi.Normal3f, Nn), idx, mi.Bool(True)),
                    np.float64).reshape(P, N)


def draw(s, x, n, seed):
    """One choice per row of x, n -> (index, weight, mass, active) as numpy."""
    smp = mi.load_dict({"type": "independent"})
    smp.seed(seed, len(x))
    (c,) = s.sample(vec(mi.Point3f, x), vec(mi.Normal3f, n), smp, mi.Bool(True))
    dr.eval(c.index, c.weight, c.mass, c.active)
    return np.array(c.index), np.array(c.weight), np.array(c.mass), np.array(c.active)


def test_tree_bounds_hold_their_lights(bvh):
    """Every powered light is in exactly one leaf; every ancestor's box, cone and phi bound it."""
    lights, s = bvh
    t, b = s.tree, s.tree.bounds
    powered = np.flatnonzero(lights.np_power > 0)
    assert sorted(t.order) == list(powered)
    assert np.all(t.leaf_of[lights.np_power == 0] == NONE)
    inner = np.flatnonzero(t.count == 0)
    kids = np.r_[t.child[inner], t.child[inner] + 1]
    assert np.all(t.parent[kids] == np.r_[inner, inner])
    assert np.allclose(b.phi[inner], b.phi[t.child[inner]] + b.phi[t.child[inner] + 1])
    P = np.stack([lights.np_p0, lights.np_p1, lights.np_p2])
    node = t.leaf_of[powered].astype(np.int64)
    while len(node):
        li = powered
        assert np.all(P[:, li].min(0) >= b.lo[node] - 1e-12) and np.all(P[:, li].max(0) <= b.hi[node] + 1e-12)
        ang = np.arccos(np.clip(np.sum(b.axis[node] * lights.np_normal[li], 1), -1, 1))
        tri = lights.np_kind[li] == TRIANGLE
        assert np.all(ang[tri] <= b.theta_o[node][tri] + 1e-9)
        assert np.all(b.theta_o[node][~tri] >= np.pi - 1e-12)
        up = node != 0
        powered, node = powered[up], t.parent[node[up]].astype(np.int64)


def test_frequency_matches_mass(bvh):
    """200k draws at each of 6 points: |count - M p_i| <= z sqrt(M p_i (1 - p_i)) for every light
    (binomial SE, Bonferroni over lights x points); zero-mass lights are never drawn."""
    lights, s = bvh
    M, P = 200_000, 6
    x, n = shading_points(P, seed=11)
    m = masses(s, lights, x, n)
    z = z_for(P * lights.num_lights)
    for j in range(P):
        idx, _, _, ok = draw(s, np.repeat(x[j:j + 1], M, 0), np.repeat(n[j:j + 1], M, 0), seed=j)
        count = np.bincount(idx[ok], minlength=lights.num_lights)
        p = m[j]
        assert np.all(count[p == 0] == 0)
        assert ok.mean() == pytest.approx(p.sum(), abs=1e-6 + z * np.sqrt(p.sum() / M))
        dev = np.abs(count - M * p)
        assert np.all(dev <= z * np.sqrt(M * p * (1 - p)) + 1e-9), \
            f"point {j}: light {np.argmax(dev / np.sqrt(M * p * (1 - p) + 1e-30))} off its pmf"


@pytest.fixture(scope="module")
def tiny_lights():
    from slc.lights import LightSet
    return LightSet(mi.load_dict(scenes.builtin.tiny()))


@pytest.mark.parametrize("leaf_size", [1, 4])
def test_mass_sums_to_one(tiny_lights, leaf_size):
    """sum_i mass(x, n, i) = 1 at 40 random points below tiny's ceiling lights: every light faces
    them, so no node on any path has zero importance and no probability is lost."""
    s = BVHSampler(tiny_lights, leaf_size=leaf_size)
    rng = np.random.default_rng(12)
    x = rng.uniform([0, 0, 0], [1, 0.95, 1], (40, 3))
    n = rng.normal(size=(40, 3))
    total = masses(s, tiny_lights, x, n / np.linalg.norm(n, axis=1)[:, None]).sum(axis=1)
    np.testing.assert_allclose(total, 1.0, rtol=2e-5)


def test_mass_sums_to_at_most_one(bvh):
    """With lights facing every way a node may have importance while both children have none
    (their tighter bounds prove no light below reaches x): the walk then stops without a light,
    so the masses sum to P(a light is drawn) <= 1 (equality with the draw rate is checked in
    test_frequency_matches_mass)."""
    lights, s = bvh
    total = masses(s, lights, *shading_points(40, seed=12)).sum(axis=1)
    assert np.all(total > 0) and np.all(total <= 1 + 2e-5)


def test_weight_is_inverse_mass(bvh):
    """Per lane (each its own point): weight * mass(index) = 1 and the returned mass equals it;
    lanes that drew nothing (a dead end) have weight 0."""
    lights, s = bvh
    x, n = shading_points(20_000, seed=13)
    idx, w, m_ret, ok = draw(s, x, n, seed=5)
    assert ok.mean() > 0.5 and np.all(w[~ok] == 0)
    m = np.array(s.mass(vec(mi.Point3f, x[ok]), vec(mi.Normal3f, n[ok]), mi.UInt32(idx[ok]), mi.Bool(True)))
    np.testing.assert_allclose(w[ok] * m, 1.0, rtol=1e-5)
    np.testing.assert_allclose(m_ret[ok], m, rtol=1e-5)


def test_mass_positive_wherever_light_reaches(bvh):
    """Unbiasedness needs pmf_i(x) > 0 whenever light i can light x: a triangle whose front side
    faces x (beyond a float margin), or any omnidirectional emitter."""
    lights, s = bvh
    x, n = shading_points(30, seed=14)
    m = masses(s, lights, x, n)
    P = np.stack([lights.np_p0, lights.np_p1, lights.np_p2])  # (3, lights, 3)
    facing = np.einsum("li,pvli->pvl", lights.np_normal, x[:, None, None] - P[None]).max(axis=1) > 1e-4
    reach = (facing | (lights.np_kind == EMITTER)) & (lights.np_power > 0)
    assert np.all(m[reach] > 0)
    assert np.all(m[:, lights.np_power == 0] == 0)


def test_nothing_sampled_behind_every_light(tiny_lights):
    """Above tiny's ceiling every light faces away: no sample, and every mass is 0 (consistent)."""
    lights = tiny_lights
    s = BVHSampler(lights)
    x = np.tile([[0.5, 1.5, 0.5]], (64, 1))
    n = np.tile([[0.0, 1.0, 0.0]], (64, 1))
    _, w, _, ok = draw(s, x, n, seed=1)
    assert not ok.any() and np.all(w == 0)
    assert np.all(masses(s, lights, x[:2], n[:2]) == 0)


def test_single_light_tree():
    """A one-node tree (root is a leaf) still checks the light's importance."""
    one = fake_lights(num=3, omni=0, seed=4)
    one.np_power[:] = [0.0, 2.0, 0.0]
    s = BVHSampler(one)
    assert s.tree.num_nodes == 1
    x, n = shading_points(2000, seed=15)
    m = masses(s, one, x, n)
    front = (x - one.np_center[1]) @ one.np_normal[1] > 1e-4
    assert np.all(m[front, 1] == 1.0) and np.all(m[:, [0, 2]] == 0)
    idx, w, _, ok = draw(s, x, n, seed=2)
    np.testing.assert_array_equal(ok, m[:, 1] > 0)
    assert np.all(idx[ok] == 1) and np.all(w[ok] == 1.0)


def test_image_unbiased_against_power():
    """slc_path with bvh vs with power on ``tiny`` (max_depth 2: direct light, MIS with BSDF
    hits): per 4x4 pixel block the bvh mean over 24 seeds equals the power mean within the
    combined measured SE."""
    scene = mi.load_dict(scenes.builtin.tiny(res=(24, 24)))
    runs = {}
    for name in ("bvh", "power"):
        integ = mi.load_dict({"type": "slc_path", "light_sampler": name, "max_depth": 2})
        imgs = [np.array(mi.render(scene, integrator=integ, spp=4, seed=k)) for k in range(24)]
        runs[name] = block_means(imgs, 4)
    ref = runs["power"]
    assert_unbiased(runs["bvh"], ref.mean(0), exact_se=ref.std(0, ddof=1) / np.sqrt(len(ref)),
                    what="bvh image block")


def faint_lights():
    """16 omnidirectional lights (importance > 0 at every point, so the chosen light is a monotone
    function of the uniform), four of them 1e-8 or 1e-9 as bright as a neighbour 1 cm away: the
    sibling ratios where a float32 I_1 / fl(I_0 + I_1) and a float64 1 - p_0 part ways."""
    rng = np.random.default_rng(4)
    c = rng.uniform(-1, 1, (16, 3))
    power = rng.lognormal(0, 1, 16)
    for faint, bright, ratio in ((1, 0, 1e-8), (3, 2, 1e-9), (5, 4, 3e-9), (7, 6, 1e-8)):
        c[faint] = c[bright] + 0.01
        power[faint] = ratio * power[bright]
    kind = np.full(16, EMITTER, np.uint32)
    return SimpleNamespace(num_lights=16, np_kind=kind, np_p0=c, np_p1=c, np_p2=c, np_center=c,
                           np_radius=np.full(16, 0.001), np_normal=np.tile([0.0, 0.0, 1.0], (16, 1)),
                           np_shading_axis=np.tile([0.0, 0.0, 1.0], (16, 1)), np_shading_spread=np.zeros(16),
                           np_power=power)


class Scripted:
    """A stand-in for a Mitsuba sampler: ``next_1d`` returns the given columns in turn."""

    def __init__(self, *columns):
        self.columns = [mi.Float(np.asarray(c, np.float64)) for c in columns]

    def next_1d(self, active=True):
        return self.columns.pop(0)


@pytest.mark.parametrize("leaf_size", [1, 4])
def test_realised_probability_is_the_mass(leaf_size):
    """Exact, not statistical: the sampler maps the 46-bit uniform r = a 2^23 + b (two sampler
    draws) to lights in tree order, so light j is chosen for one interval of r. Its ends are found
    by bisection (47 steps, every boundary at once) at 3 points; the interval's length / 2^46 is
    the probability the light is really chosen and must equal mass(x, n, j), to the 2^-46 grid
    and float32 rounding, for lights of pmf 1e-9 too."""
    lights = faint_lights()
    s = BVHSampler(lights, leaf_size=leaf_size)
    order = s.tree.order
    L = len(order)
    position = np.empty(lights.num_lights, np.int64)
    position[order] = np.arange(L)
    x, n = shading_points(3, seed=21)
    for j in range(3):
        X, Nn = np.repeat(x[j:j + 1], L - 1, 0), np.repeat(n[j:j + 1], L - 1, 0)
        want = np.arange(1, L)  # boundary k: the smallest r whose light is at position >= k
        lo, hi = np.full(L - 1, -1, np.int64), np.full(L - 1, 1 << 46, np.int64)
        while np.any(hi - lo > 1):
            mid = (lo + hi) // 2
            u1, u2 = (mid >> 23) / float(1 << 23), (mid & ((1 << 23) - 1)) / float(1 << 23)
            (c,) = s.sample(vec(mi.Point3f, X), vec(mi.Normal3f, Nn), Scripted(u1, u2), mi.Bool(True))
            assert np.all(np.array(c.active)), "importance is positive everywhere: something is chosen"
            up = position[np.array(c.index)] >= want
            hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
        realised = np.diff(np.r_[0, hi, 1 << 46]) / 2.0 ** 46
        m = masses(s, lights, x[j:j + 1], n[j:j + 1])[0][order]
        assert m.min() < 1e-8, "the faint lights must be in the test"
        np.testing.assert_allclose(realised, m, rtol=2e-7, atol=2 * 2.0 ** -46)
