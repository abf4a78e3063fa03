"""Per-point roulette down the static sphere tree (``hierarchical_rr``): light i is reached with
frequency p_i(x) (within the measured standard error), independently of the other lights in
'poisson' mode, and the node bounds nest in float32 (p_child <= p_parent, g_child <= g_parent)
even at coordinates of 10^4 with small radii. Negative controls: deliberately broken walks fail."""
import math

import numpy as np
import pytest

from slc import ranges
from slc.backend import dr, mi
from slc.hierarchical_rr import HierarchicalRR
from slc.sphere_tree import SphereTree
from stattest import assert_unbiased, z_for

RUNS, LANES = 32, 4096  # per point: RUNS independent frequency estimates of LANES walks each


def assert_frequencies(freq, p, what):
    """Frequencies of events with probabilities p: the SE floor is the binomial one under the
    hypothesis (the measured SE of a rare event's few hits is too small to trust)."""
    assert_unbiased(freq, p, min_se=np.sqrt(p * (1 - p) / (RUNS * LANES)), what=what)


def _lights(offset, n=48, seed=0):
    rng = np.random.default_rng(seed)
    c = offset + rng.uniform(-3, 3, (n, 3))
    radii = rng.uniform(0, 0.05 if offset == 0 else 2e-3, n)
    r_t = rng.uniform(0.05, 0.8, n)
    return c, radii, r_t


def _points(c, k, seed=1):
    rng = np.random.default_rng(seed)
    x = c.mean(0) + rng.uniform(-4, 4, (k, 3))
    x[: k // 2] = c[rng.integers(0, len(c), k // 2)] + rng.normal(0, 0.3, (k // 2, 3))  # near lights
    return x.astype(np.float32)


def _exact(x, c, radii, r_t):
    """p_i(x) in float64 from the float32 values the walk sees."""
    f = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    d = np.maximum(np.linalg.norm(f(x)[:, None] - f(c)[None], axis=2) - f(radii), 0)
    return np.minimum(1.0, f(r_t) ** 2 / np.maximum(d * d, 1e-30))


def _walk(hrr, x, n_lights, pairs=None):
    """-> (per-run frequencies (RUNS, points * lights), per-run joint frequencies of ``pairs``)."""
    P = len(x)
    lanes = P * RUNS * LANES
    idx = dr.arange(mi.UInt32, lanes)
    point = idx // (RUNS * LANES)
    run = (idx // LANES) % RUNS
    xp = mi.Point3f(*(dr.gather(mi.Float, mi.Float(np.ascontiguousarray(x[:, i])), point) for i in range(3)))
    counts = dr.zeros(mi.UInt32, RUNS * P * n_lights)
    smp = mi.load_dict({"type": "independent"})
    smp.seed(7, lanes)

    def visit(state, light, hit, dist):
        dr.scatter_add(counts, mi.UInt32(1), (run * P + point) * n_lights + light, hit)
        if pairs:
            a, b = state[0], state[1]
            a |= hit & (light == pairs[0])
            b |= hit & (light == pairs[1])
            return (a, b) + state[2:]
        return state

    state = (dr.zeros(mi.Bool, lanes), dr.zeros(mi.Bool, lanes), smp) if pairs else (smp,)
    state, _ = hrr.walk(xp, visit, state, mi.Bool(True))
    freq = np.array(counts).reshape(RUNS, P * n_lights) / LANES
    joint = None
    if pairs:
        both = np.array(state[0] & state[1]).reshape(P, RUNS, LANES).mean(axis=2)
        joint = both.T  # (RUNS, P)
    return freq, joint


def _hrr(c, radii, r_t, mode, cls=HierarchicalRR):
    return cls(SphereTree(c), c, radii, r_t, mode)


@pytest.mark.parametrize("mode", HierarchicalRR.MODES)
@pytest.mark.parametrize("offset", [0.0, 1e4])
def test_every_light_reached_with_its_survival_probability(mode, offset):
    c, radii, r_t = _lights(offset)
    x = _points(c, 6)
    freq, _ = _walk(_hrr(c, radii, r_t, mode), x, len(c))
    exact = _exact(x, c, radii, r_t).ravel()
    assert np.any((exact > 0.01) & (exact < 0.9)) and np.any(exact == 1)  # real roulette happens
    assert_frequencies(freq, exact, f"{mode} reach frequency at offset {offset:g}")


class _NoForcedSibling(HierarchicalRR):
    """Broken: a right child never learns that its left sibling was empty."""

    @classmethod
    def _poisson_step(cls, u, root, left, forced, e_node, e_par, o_node, o_rest):
        return super()._poisson_step(u, root, left, forced & False, e_node, e_par, o_node, o_rest)


class _Unconditional(HierarchicalRR):
    """Broken: enter with p_N instead of p_N / p_parent."""

    @classmethod
    def _tog_step(cls, u, p, p_parent, root):
        return super()._tog_step(u, p, p_parent * 0 + 1, root)


@pytest.mark.parametrize("mode,cls", [("poisson", _NoForcedSibling), ("tog", _Unconditional)])
def test_broken_walks_fail_the_same_check(mode, cls):
    c, radii, r_t = _lights(0.0)
    x = _points(c, 6)
    freq, _ = _walk(_hrr(c, radii, r_t, mode, cls), x, len(c))
    with pytest.raises(AssertionError, match="biased"):
        assert_frequencies(freq, _exact(x, c, radii, r_t).ravel(), f"broken {mode}")


def test_poisson_survivals_are_independent_tog_are_not():
    """Two neighbouring lights: joint frequency p_i p_j in 'poisson' mode; the TOG walk, where
    lights of one subtree survive together, fails the same check."""
    c, radii, r_t = _lights(0.0)
    tree = SphereTree(c)
    lt = tree.np_light
    pairs = [(int(lt[n + 1]), int(lt[tree.np_right[n]])) for n in range(tree.num_nodes)
             if lt[n] == 0xFFFFFFFF and lt[n + 1] != 0xFFFFFFFF and lt[tree.np_right[n]] != 0xFFFFFFFF]
    i, j = max(pairs, key=lambda ij: min(r_t[ij[0]], r_t[ij[1]]))  # sibling leaves
    h = 2 * max(r_t[i], r_t[j]) + np.linalg.norm(c[i] - c[j])  # far enough that both have p < 1
    x = np.repeat(((c[i] + c[j]) / 2 + np.array([0, h, 0]))[None], 4, axis=0)
    x = (x + np.random.default_rng(3).normal(0, 0.1 * h, x.shape)).astype(np.float32)
    p = _exact(x, c, radii, r_t)
    want = p[:, i] * p[:, j]
    assert np.all((want > 1e-3) & (want < 0.5)), want
    for mode in HierarchicalRR.MODES:
        _, joint = _walk(HierarchicalRR(tree, c, radii, r_t, mode), x, len(c), pairs=(i, j))
        if mode == "poisson":
            assert_frequencies(joint, want, "poisson joint survival")
        else:
            with pytest.raises(AssertionError, match="biased"):
                assert_frequencies(joint, want, "tog joint survival")


@pytest.mark.parametrize("offset", [0.0, 1e3, 1e4])
def test_node_bounds_nest_in_float32(offset):
    """At every (point, node): computed p_child <= p_parent and g_child <= g_parent (float32),
    with coordinates of 10^4 and radii of 10^-3 (the walk's correctness needs exactly this)."""
    rng = np.random.default_rng(4)
    n = 300
    c = offset + rng.uniform(-2, 2, (n, 3))
    radii = rng.uniform(0, 1e-3, n)
    r_t = rng.uniform(1e-3, 0.5, n)
    hrr = HierarchicalRR(SphereTree(c), c, radii, r_t, "poisson")
    t = hrr.tree
    x = np.concatenate([c[rng.integers(0, n, 200)] + rng.normal(0, 0.01, (200, 3)),
                        c.mean(0) + rng.uniform(-3, 3, (200, 3))]).astype(np.float32)
    child = np.arange(1, t.num_nodes)
    P, C = len(x), len(child)
    k = dr.arange(mi.UInt32, P * C)
    xp = mi.Point3f(*(dr.gather(mi.Float, mi.Float(np.ascontiguousarray(x[:, i])), k // C) for i in range(3)))
    node = dr.gather(mi.UInt32, mi.UInt32(child.astype(np.uint32)), k % C)
    par = dr.gather(mi.UInt32, t.node_parent, node)
    pc, dc, rc, _, _ = hrr.node_bound(xp, node, mi.Bool(True))
    pp, dp, rp, _, _ = hrr.node_bound(xp, par, mi.Bool(True), leaf=False)
    gc, gp = hrr._rate_bound(dc, rc), hrr._rate_bound(dp, rp)
    pc, pp, gc, gp = (np.array(v) for v in (pc, pp, gc, gp))
    assert np.all(pc <= pp), f"{np.sum(pc > pp)} (point, node) pairs with p_child > p_parent"
    assert np.all(gc <= gp), f"{np.sum(gc > gp)} (point, node) pairs with g_child > g_parent"
    assert np.any(pc < 1)
    # Inner boxes hold their children's boxes, leaf boxes their light's sphere (float64 check).
    lo, hi = hrr.np_lo.astype(np.float64), hrr.np_hi.astype(np.float64)
    pa = t.np_parent[child]
    assert np.all(lo[pa] <= lo[child]) and np.all(hi[child] <= hi[pa])
    leaf = t.np_light != 0xFFFFFFFF
    c32, r32 = c.astype(np.float32).astype(np.float64), radii.astype(np.float32).astype(np.float64)
    lid = t.np_light[leaf].astype(np.int64)
    assert np.all(lo[leaf] < c32[lid] - r32[lid, None]) and np.all(c32[lid] + r32[lid, None] < hi[leaf])


def test_ranges_survive_beyond_the_float32_xi_cap():
    """1 - xi in float64: survival is v < p for p far below 2^-24 (a float32 xi caps every range
    at 4096 r_t, so a light at 10^4 r_t would never survive)."""
    r_t = 0.5
    for p in (1e-6, 1e-9, 1e-12):
        d = np.float32(r_t / np.sqrt(p))
        for rel in (-1e-4, -1e-6, 1e-6, 1e-4):
            v = p * (1 + rel)
            r = ranges.range_from_survival(r_t, v).astype(np.float32)
            assert (d < r) == (v < p), (p, rel)
    v = ranges.one_minus_xi(1 << 16, 3, 5)
    assert v.dtype == np.float64 and v.min() > 0 and v.max() <= 1
    assert len(np.unique(v)) == len(v)  # 53-bit values, no 2^-24 grid
    assert ranges.range_from_survival(1.0, 1e-300) == np.finfo(np.float32).max  # clamped, finite


def test_rotated_sets_are_uniform_each_and_a_lattice_per_light():
    """Set m of ``rotate_sets`` is v - m/M wrapped into (0, 1]: set 0 is v itself, every set is
    uniform over lights, and one light's M values are spaced exactly 1/M apart."""
    n, M = 4096, 16
    v = ranges.one_minus_xi(n, 5, 1)
    w = ranges.rotate_sets(v, M)
    assert w.shape == (M, n) and w.min() > 0 and w.max() <= 1 and np.array_equal(w[0], v)
    for m in (1, 7, 15):
        counts = np.histogram(w[m], bins=16, range=(0, 1))[0]
        assert np.all(np.abs(counts - n / 16) < 5 * np.sqrt(n / 16))
    assert np.allclose(np.diff(np.sort(w, axis=0), axis=0), 1 / M, atol=1e-12)


@pytest.mark.parametrize("sets", [1, 10, 16])
def test_set_ranges_are_each_sets_range_from_survival(sets):
    """``set_ranges`` (Dr.Jit, every set of every light in one kernel) gives bit for bit numpy's
    range_from_survival(r_t, rotate_set(v, m)) for each set m, huge ranges clamped, for a number of
    sets whose 1/sets is not exact (10); the Dr.Jit rotate_set is numpy's."""
    n = 2500
    v = ranges.one_minus_xi(n, 5, 3)
    v[:3] = [1e-300, 1.0, 2.0 ** -52]
    r_t = np.random.default_rng(2).uniform(0.01, 5.0, n)
    got = np.array(ranges.set_ranges(r_t, v, sets)).reshape(n, sets)
    want = np.stack([ranges.range_from_survival(r_t, ranges.rotate_set(v, m, sets)).astype(np.float32)
                     for m in range(sets)], axis=1)
    assert got.dtype == np.float32 and np.array_equal(got, want) and got[0].max() == np.finfo(np.float32).max
    m = np.arange(n) % sets
    assert np.array_equal(np.array(ranges.rotate_set(mi.Float64(v), mi.UInt32(m), sets)), ranges.rotate_set(v, m, sets))


def test_rqmc_xi_is_uniform_each_pass_and_stratified_over_passes():
    """Each pass's xi_i = frac(phi_i + pass g) is uniform over lights; over passes one light's xi
    fill [0, 1) evenly (gaps of a golden-ratio sequence), unlike independent draws."""
    n, passes = 4096, 89
    v = np.stack([ranges.one_minus_xi(n, 11, p, "rqmc") for p in range(passes)])
    for p in (0, 1, 40):
        counts = np.histogram(1 - v[p], bins=16, range=(0, 1))[0]
        assert np.all(np.abs(counts - n / 16) < 5 * np.sqrt(n / 16))
    gaps = np.diff(np.sort(1 - v, axis=0), axis=0).max(axis=0)
    assert gaps.max() < 2.7 / passes  # three-gap theorem: at most ~phi^2 / N
    ind = np.stack([ranges.one_minus_xi(n, 11, p) for p in range(passes)])
    assert np.diff(np.sort(1 - ind, axis=0), axis=0).max(axis=0).mean() > 3 / passes


def test_rqmc_phases_are_uniform_stratified_within_a_half_and_independent_across_halves():
    """phi_i = frac(U_h + floor(s_i / 2) a): uniform for every light over seeds; the two halves
    (even and odd ranks) independent: over seeds the pair (phi_0, phi_1) fills a 4 x 4 grid evenly,
    where lights 0 and 2 of one half sit a fixed a apart (the same check fails for them: negative
    control); within a render any 64 lights of consecutive ranks of one half spread over [0, 1) (at
    most ~4 per 1/16, where independent phases put up to 10 there); ranks permute the phases;
    53-bit values."""
    n, seeds = 256, 2000
    phi = np.stack([ranges.phases(s, np.arange(n)) for s in range(seeds)])
    assert np.all(phi * 2 ** 53 == np.floor(phi * 2 ** 53)) and phi.min() >= 0 and phi.max() < 1
    counts = np.stack([np.histogram(phi[:, i], bins=8, range=(0, 1))[0] for i in (0, 1, 100, 255)])
    se = np.sqrt(seeds / 8 * (1 - 1 / 8))
    assert np.abs(counts - seeds / 8).max() <= z_for(counts.size) * se

    def pair_cells(i, j):
        return np.histogram2d(phi[:, i], phi[:, j], bins=4, range=((0, 1), (0, 1)))[0].ravel()

    se = np.sqrt(seeds / 16 * (1 - 1 / 16))
    for i, j in ((0, 1), (10, 11), (0, 255)):
        assert np.abs(pair_cells(i, j) - seeds / 16).max() <= z_for(3 * 16) * se
    assert np.abs(pair_cells(0, 2) - seeds / 16).max() > z_for(3 * 16) * se
    one = ranges.phases(3, np.arange(8192))[::2]  # half 0
    blocks = np.stack([np.histogram(one[j:j + 64], bins=16, range=(0, 1))[0] for j in range(0, 4096 - 64, 7)])
    assert blocks.max() <= 6
    iid = np.random.default_rng(3).random(4096)
    assert max(np.histogram(iid[j:j + 64], bins=16, range=(0, 1))[0].max() for j in range(0, 4096 - 64, 7)) >= 9
    perm = np.random.default_rng(1).permutation(n)
    assert np.array_equal(ranges.phases(9, perm), ranges.phases(9, np.arange(n))[perm])


def test_xi_draws_in_an_order_are_one_minus_xi_in_that_order():
    """``XiDraws`` (the draws of one render, for lights in the tree's leaf order) gives bit for bit
    ``one_minus_xi(...)[order]`` in both modes, at passes where phi + pass g crosses 1 and the old
    np.mod form of rqmc; negative control: another seed differs."""
    n = 50_000
    order = np.random.default_rng(4).permutation(n)
    for mode in ranges.XI_MODES:
        draws = ranges.XiDraws(n, 7, mode, order)
        for p in (0, 1, 2, 33, 123_457):
            want = ranges.one_minus_xi(n, 7, p, mode)
            assert np.array_equal(np.array(draws(p)).view(np.uint64), want[order].view(np.uint64)), (mode, p)
            assert not np.array_equal(np.array(ranges.XiDraws(n, 8, mode, order)(p)), np.array(draws(p)))
    phi = ranges.phases(7, np.arange(n))
    for p in (1, 2, 5):
        mod = 1.0 - np.mod(phi + math.fmod(p * ranges.GOLDEN, 1.0), 1.0)
        assert np.array_equal(ranges.one_minus_xi(n, 7, p, "rqmc").view(np.uint64), mod.view(np.uint64))


def test_leaf_bound_is_the_lights_survival_probability():
    """The packed node record: at every leaf, node_bound's p is bit-identical to p_i(x) computed
    from the light's own float32 centre, radius and r_t (the sampler's expression), and an inner
    node's bound read with ``leaf=False`` equals the one read with the leaf test."""
    c, radii, r_t = _lights(1e4, n=64, seed=5)
    hrr = _hrr(c, radii, r_t, "poisson")
    t = hrr.tree
    x = _points(c, 32)
    leaves = np.nonzero(t.np_light != 0xFFFFFFFF)[0]
    P, L = len(x), len(leaves)
    k = dr.arange(mi.UInt32, P * L)
    xp = mi.Point3f(*(dr.gather(mi.Float, mi.Float(np.ascontiguousarray(x[:, i])), k // L) for i in range(3)))
    node = dr.gather(mi.UInt32, mi.UInt32(leaves.astype(np.uint32)), k % L)
    lid = dr.gather(mi.UInt32, t.node_light, node)
    c32 = mi.Point3f(*(mi.Float(np.ascontiguousarray(c[:, i].astype(np.float32))) for i in range(3)))
    dist = dr.norm(xp - dr.gather(mi.Point3f, c32, lid))
    d = ranges.sphere_distance(dist, dr.gather(mi.Float, mi.Float(radii.astype(np.float32)), lid))
    want = ranges.survival_probability(d, dr.gather(mi.Float, mi.Float(r_t.astype(np.float32)), lid))
    got = hrr.node_bound(xp, node, mi.Bool(True))[0]
    assert np.array_equal(np.array(got), np.array(want))
    assert 0 < np.mean(np.array(want) < 1) < 1
    inner = np.nonzero(t.np_light == 0xFFFFFFFF)[0].astype(np.uint32)
    xi = mi.Point3f(*(mi.Float(np.full(len(inner), x[0, i])) for i in range(3)))
    a = hrr.node_bound(xi, mi.UInt32(inner), mi.Bool(True))
    b = hrr.node_bound(xi, mi.UInt32(inner), mi.Bool(True), leaf=False)
    for u, v in zip(a[:3] + a[4:], b[:3] + b[4:]):
        assert np.array_equal(np.array(u), np.array(v))



@pytest.mark.parametrize("broken", [False, True])
def test_uniform_compares_as_46_bits(broken):
    """``below`` in float32 decides u < t as the float64 sum u1 + u2 2^-23 does, at thresholds
    inside u1's 2^-23 cell and elsewhere; the negative control (u1 alone) differs."""
    n = 1 << 16
    rng = np.random.default_rng(2)
    u1 = rng.integers(0, 1 << 23, n) * 2.0 ** -23
    u2 = rng.integers(0, 1 << 23, n) * 2.0 ** -23
    t = rng.uniform(0, 1, n).astype(np.float32)
    inside = np.arange(n) % 2 == 0  # t a few float32 ulps above u1, inside its cell
    t[inside] = u1[inside].astype(np.float32)
    for k in range(1, 4):
        step = inside & (np.arange(n) % 8 >= 2 * k - 2)
        t[step] = np.nextafter(t[step], np.float32(1))
    u1[: n // 16], t[: n // 16] = 0.0, t[: n // 16] * np.float32(1e-6)  # tiny probabilities: u2 decides
    want = u1 + u2 * 2.0 ** -23 < t.astype(np.float64)
    F = lambda a: mi.Float(a.astype(np.float32))  # noqa: E731
    got = np.array(HierarchicalRR.below((F(u1), F(0 * u2 if broken else u2)), mi.Float(t)))
    assert 0.1 < np.mean(want[inside]) < 0.9 and np.any(want[: n // 16])
    assert np.array_equal(got, want) != broken
