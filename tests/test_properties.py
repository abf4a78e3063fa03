"""Property-based tests (hypothesis) of the random-range mathematics and the sphere tree, over
random light sets and the degenerate ones: one light, all lights at one point, collinear lights,
huge and tiny ranges, coordinates from 10 micrometres to 100 kilometres."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from test_sphere_tree import brute_survivors, tree_survivors

from slc import ranges, sphere_tree
from slc.backend import mi
from slc.sphere_tree import NO_LIGHT, SphereTree, morton_codes

positive = st.floats(1e-6, 1e6, allow_nan=False, allow_infinity=False)
unit = st.floats(0.0, 1.0, exclude_max=True)
FAST = settings(max_examples=200, deadline=None)
SLOW = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --- ranges ------------------------------------------------------------------------------------

@FAST
@given(intensity=positive, tolerance=positive, exposure=positive)
def test_threshold_range_matches_tolerance(intensity, tolerance, exposure):
    """r_t^2 = E I / (2 pi eps): beyond r_t one light adds about eps in display units."""
    r_t = ranges.threshold_range(ranges.alpha_from_tolerance(intensity, tolerance, exposure))
    assert math.isclose(float(r_t) ** 2, exposure * intensity / (2 * math.pi * tolerance), rel_tol=1e-12)


@given(bad=st.sampled_from([0.0, -1e-3, -math.inf, math.inf, math.nan]), which=st.sampled_from(["tolerance", "exposure"]))
def test_bad_tolerance_or_exposure_refused(bad, which):
    with pytest.raises(ValueError, match=which):
        ranges.alpha_from_tolerance(1.0, **{which: bad})


def test_dark_light_has_no_range():
    assert ranges.threshold_range(ranges.alpha_from_tolerance(np.zeros(3))).tolist() == [0, 0, 0]


@FAST
@given(r_t=positive, d1=st.floats(0, 1e7), d2=st.floats(0, 1e7))
def test_survival_probability(r_t, d1, d2):
    """In [0, 1], 1 inside r_t, r_t^2/d^2 beyond, never increasing with distance."""
    p1, p2 = (float(ranges.survival_probability(np.float64(d), r_t)) for d in (d1, d2))
    assert 0 <= p1 <= 1
    assert p1 == 1 if d1 <= r_t else math.isclose(p1, r_t ** 2 / d1 ** 2, rel_tol=1e-12)
    if d1 <= d2:
        assert p1 >= p2


@FAST
@given(r_t=positive, factor=st.floats(0.0, 1e3), xi=unit, xi2=unit)
def test_random_range_is_roulette_with_p(r_t, factor, xi, xi2):
    """r(xi) >= r_t grows with xi, and the share of xi with l < r(xi) is exactly p(l) (which makes
    the 1/p weight of a survivor unbiased): checked on a midpoint grid of 4096 xi."""
    r = ranges.random_range(np.float64(r_t), np.float64(xi))
    assert r >= r_t
    if xi <= xi2:
        assert r <= ranges.random_range(np.float64(r_t), np.float64(xi2))
    dist = r_t * factor
    grid = (np.arange(4096) + 0.5) / 4096
    share = np.mean(dist < ranges.random_range(r_t, grid))
    assert abs(share - ranges.survival_probability(np.float64(dist), r_t)) <= 1 / 4096


@FAST
@given(n=st.integers(1, 2000), seed=st.integers(0, 2 ** 32 - 1), p=st.integers(0, 10 ** 6))
def test_draw_xi_is_a_replayable_unit_draw(n, seed, p):
    xi = ranges.draw_xi(n, seed, p)
    assert xi.dtype == np.float32 and xi.shape == (n,)
    assert np.all((xi >= 0) & (xi < 1))
    assert np.array_equal(xi, ranges.draw_xi(n, seed, p))  # a pass replays exactly (resume)
    if n >= 8:
        assert not np.array_equal(xi, ranges.draw_xi(n, seed, p + 1))  # and the next pass is new


def _cells(res):
    y, x = np.divmod(np.arange(res * res), res)
    return np.stack([x, y], 1)


@FAST
@given(levels=st.integers(0, 5))
def test_bayer_windows_hold_evenly_spread_ranks(levels):
    """Every aligned 2^j x 2^j window of the Bayer matrix holds one rank of each residue class
    of its top 2j bits (ordered dithering: the window's thresholds span the whole range)."""
    m = ranges.bayer(levels)
    assert sorted(m.ravel()) == list(range(4 ** levels))
    for j in range(levels + 1):
        w = 1 << j
        tops = m.reshape(m.shape[0] // w, w, m.shape[1] // w, w).transpose(0, 2, 1, 3).reshape(-1, w * w)
        tops = tops // 4 ** (levels - j)
        assert all(len(set(t)) == w * w for t in tops)


@FAST
@given(res=st.integers(1, 300), seed=st.integers(0, 2 ** 32 - 1), drop=st.floats(0.0, 0.9))
def test_dither_ranks(res, seed, drop):
    """Distinct ranks; a block's P lights share rank mod n (so their xi = frac(c + b/P) fill the
    P strata of width 1/P); on a full grid, one phase's ranks leave no gap above (P+1)/(P n)."""
    cells = _cells(res)
    cells = cells[np.random.default_rng(seed).random(len(cells)) >= drop]  # unlit texels are missing
    if not len(cells):
        return
    rank, modulus = ranges.dither_ranks(cells, 8, np.random.default_rng(seed))
    n = modulus // 64
    assert len(np.unique(rank)) == len(rank) and rank.min() >= 0 and rank.max() < modulus
    block = (cells[:, 1] // 8) * res + cells[:, 0] // 8
    # One residue per block (with distinct ranks, the block's r // n are then distinct too).
    assert len(np.unique(np.c_[block, rank % n], axis=0)) == len(np.unique(block))
    full = _cells(8 << (seed % 5))   # 8 ... 128 texels a side: whole blocks, n = blocks
    rank, modulus = ranges.dither_ranks(full, 8, np.random.default_rng(seed))
    phase = (full[:, 1] % 8) * 8 + full[:, 0] % 8
    for p in range(64):
        r = np.sort(rank[phase == p])
        gaps = np.diff(np.concatenate([r, [r[0] + modulus]]))
        assert gaps.max() * 64 * len(r) <= 65 * modulus


@FAST
@given(res=st.integers(1, 70), seed=st.integers(0, 2 ** 32 - 1), p=st.integers(0, 10 ** 6))
def test_dithered_xi_is_a_replayable_unit_draw(res, seed, p):
    """In [0, 1), replayable, new each pass, and the same drawn on the device."""
    cells = _cells(res)
    xi = ranges.draw_xi_dithered(cells, 8, seed, p)
    assert xi.dtype == np.float32 and xi.shape == (len(cells),)
    assert np.all((xi >= 0) & (xi < 1))
    assert np.array_equal(xi, ranges.draw_xi_dithered(cells, 8, seed, p))  # a pass replays exactly
    device = tuple(mi.UInt32(cells[:, c].astype(np.uint32)) for c in range(2))
    for top in (None, int(cells.max()) // 8):  # read back from the device, or given by the caller
        assert np.array_equal(np.asarray(ranges.draw_xi_dithered(device, 8, seed, p, top)), xi)
    if res >= 4:
        assert not np.array_equal(xi, ranges.draw_xi_dithered(cells, 8, seed, p + 1))


def test_dithered_xi_is_uniform_for_every_light():
    """Each light's xi over passes is U[0,1): chi-square tests per light, at overall level 1e-3."""
    from statistics import NormalDist
    cells, passes, bins = _cells(24), 4000, 16
    xi = np.stack([ranges.draw_xi_dithered(cells, 8, 7, k) for k in range(passes)])
    counts = np.stack([np.bincount(np.minimum((x * bins).astype(int), bins - 1), minlength=bins) for x in xi.T])
    chi2 = ((counts - passes / bins) ** 2 / (passes / bins)).sum(axis=1)
    # Also the offset within each light's own stratum of width 1/(P n) (P n = 64 * 16 here): a
    # lattice without the rotation U would pass the first check but put every xi on k/(P n).
    offsets = np.mod(xi.astype(np.float64) * 64 * 16, 1.0)
    counts2 = np.stack([np.bincount(np.minimum((o * bins).astype(int), bins - 1), minlength=bins) for o in offsets.T])
    chi2 = np.concatenate([chi2, ((counts2 - passes / bins) ** 2 / (passes / bins)).sum(axis=1)])
    k = bins - 1  # Wilson-Hilferty: chi2_k -> normal; Bonferroni over both checks of every light
    z = ((chi2 / k) ** (1 / 3) - (1 - 2 / (9 * k))) / math.sqrt(2 / (9 * k))
    assert z.max() < NormalDist().inv_cdf(1 - 1e-3 / (2 * len(cells)))


vec = hnp.arrays(np.float64, 3, elements=st.floats(-1e3, 1e3))


@FAST
@given(c=vec, x=vec, direction=vec, radius=st.floats(0, 1e3), t=st.floats(0, 1), r_t=positive)
def test_sphere_distance_is_conservative(c, x, direction, radius, t, r_t):
    """No point y of a light within R of its centre is closer to x than d, so p(d) >= p(|x - y|)."""
    norm = np.linalg.norm(direction)
    y = c + (direction / norm * radius * t if norm > 0 else 0.0)
    d = ranges.sphere_distance(np.linalg.norm(x - c), radius)
    assert 0 <= d <= np.linalg.norm(x - y) * (1 + 1e-12) + 1e-9
    assert ranges.survival_probability(np.float64(d), r_t) >= ranges.survival_probability(
        np.linalg.norm(x - y), r_t) * (1 - 1e-9)


@SLOW
@given(a=hnp.arrays(np.float64, 64, elements=st.floats(0, 1e3)), b=hnp.arrays(np.float64, 64, elements=st.floats(1e-3, 1e3)),
       xi=hnp.arrays(np.float64, 64, elements=st.floats(0, 0.999)))
def test_numpy_and_drjit_agree(a, b, xi):
    """The functions serve the CPU (numpy) and kernels (Dr.Jit float32) with the same formulas."""
    f32 = lambda v: np.asarray(v, np.float32)
    for fn, args in [(ranges.threshold_range, (b,)), (ranges.random_range, (b, xi)),
                     (ranges.survival_probability, (a, b)), (ranges.sphere_distance, (a, b))]:
        want = fn(*(f32(v).astype(np.float64) for v in args))
        got = np.array(fn(*(mi.Float(f32(v)) for v in args)))
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-30, err_msg=fn.__name__)


# --- sphere tree -------------------------------------------------------------------------------

@st.composite
def light_sets(draw, max_lights=48):
    """(centres, bounding radii, threshold ranges) of a random or degenerate light set."""
    layout = draw(st.sampled_from(["random", "one_light", "one_point", "collinear", "clustered"]))
    n = 1 if layout == "one_light" else draw(st.integers(2, max_lights))
    scale = 10.0 ** draw(st.integers(-5, 5))  # 10 um to 100 km
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if layout == "one_point":
        c = np.tile(rng.uniform(-1, 1, 3), (n, 1))
    elif layout == "collinear":
        c = rng.uniform(-1, 1, 3) + np.outer(rng.uniform(-1, 1, n), rng.normal(size=3))
    elif layout == "clustered":  # two tight clusters far apart
        c = rng.normal(size=(n, 3)) * 1e-4 + np.where(np.arange(n) % 2, 1.0, -1.0)[:, None]
    else:
        c = rng.uniform(-1, 1, (n, 3))
    sizes = draw(st.sampled_from(["mixed", "huge", "tiny", "zero_bounds"]))
    bounds = np.zeros(n) if sizes == "zero_bounds" else rng.uniform(0, 0.05, n)
    r_t = {"mixed": np.where(rng.random(n) < 0.5, 1e-5, 30.0), "huge": np.full(n, 1e3),
           "tiny": np.full(n, 1e-6)}.get(sizes, rng.uniform(0.01, 1.0, n))
    return c * scale, bounds * scale, r_t * scale


@SLOW
@given(lights=light_sets(max_lights=200))
def test_tree_topology(lights):
    """Preorder layout of 2n - 1 nodes: left child i + 1, ``skip`` past the subtree, each light in
    exactly one leaf; with Morton splits (trees above COST_SPLIT_LIGHTS lights) leaves in Morton order."""
    c = lights[0]
    for morton in (False, True):
        with pytest.MonkeyPatch.context() as mp:
            if morton:
                mp.setattr(sphere_tree, "COST_SPLIT_LIGHTS", 0)
            _check_topology(SphereTree(c), c, morton)


def _check_topology(tree, c, morton):
    n, M = len(c), tree.num_nodes
    assert M == 2 * n - 1
    leaf, skip = tree.np_light, tree.np_skip.astype(np.int64)
    assert sorted(leaf[leaf != NO_LIGHT].tolist()) == list(range(n))
    assert skip[0] == M
    for i in np.nonzero(leaf == NO_LIGHT)[0]:
        right = skip[i + 1]                          # the right child follows the left subtree
        assert i + 1 < right < skip[i] == skip[right]
        assert tree.np_depth[i + 1] == tree.np_depth[right] == tree.np_depth[i] + 1
    for i in np.nonzero(leaf != NO_LIGHT)[0]:
        assert skip[i] == i + 1
    if morton:
        codes = morton_codes(c)[leaf[leaf != NO_LIGHT]]
        assert np.all(np.diff(codes.astype(np.int64)) >= 0)


def _walk_points(c, bounds, rng_r, rng):
    """Query points: uniform in the box around the lights, at the lights, and on sphere surfaces."""
    n = len(c)
    span = max(float(np.ptp(c)), float(np.max(bounds + rng_r)), 1e-3)
    lo, hi = c.min(0) - span, c.max(0) + span
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    on_surface = c + u * (bounds + rng_r)[:, None]
    return np.concatenate([rng.uniform(lo, hi, (64, 3)), c, on_surface])


@SLOW
@given(lights=light_sets(), seed=st.integers(0, 2 ** 16), passes=st.integers(1, 3))
def test_tree_walk_equals_brute_force(lights, seed, passes):
    """After each refit (new random ranges) the tree finds exactly the brute-force survivors."""
    c, bounds, r_t = lights
    tree = SphereTree(c, radii=bounds)
    rng = np.random.default_rng(seed)
    for p in range(passes):
        r = ranges.random_range(r_t, ranges.draw_xi(len(c), seed, p)).astype(np.float32)
        x = _walk_points(c, bounds, r, rng)
        got, visited = tree_survivors(tree, x, c, bounds, r)
        assert np.array_equal(got, brute_survivors(x, c, bounds, r)), f"pass {p}"
        assert visited.max() <= tree.num_nodes


@SLOW
@given(lights=light_sets())
def test_refit_node_spheres_hold_their_lights(lights):
    """Every node's sphere contains the sphere of every light below it (what makes culling safe)."""
    c, bounds, r_t = lights
    tree = SphereTree(c, radii=bounds)
    radii = bounds.astype(np.float32).astype(np.float64) + r_t.astype(np.float32)
    tree.refit(r_t.astype(np.float32).reshape(-1, 1))
    spheres = tree.spheres()
    nc, nr = spheres[:, :3], spheres[:, 3]
    c32 = c.astype(np.float32).astype(np.float64)
    leaf, skip = tree.np_light, tree.np_skip
    for i in range(tree.num_nodes):
        below = leaf[i:skip[i]]
        below = below[below != NO_LIGHT]
        reach = np.linalg.norm(c32[below] - nc[i], axis=1) + radii[below]
        assert np.all(reach <= nr[i] * (1 + 1e-6) + 1e-30), f"node {i}"
