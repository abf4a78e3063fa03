"""Stochastic light culling is unbiased: the mean over passes (new xi each pass) equals the
exhaustive sum (every light, no culling) per pixel block, within the measured standard error."""
import numpy as np
import pytest

from slc import integrators  # noqa: F401
from slc import samplers, scenes
from slc.samplers import slc as slc_sampler
from slc.backend import mi
from slc.lights import LightSet
from slc.render import pass_seed
from stattest import assert_unbiased, block_means

RES, BLOCK = (16, 16), 4


@pytest.fixture(scope="module")
def tiny():
    scene = scenes.load("tiny", RES)
    return scene, LightSet(scene)


def passes(scene, lights, name, opts, n, spp, max_depth=2, seed=0, begin_pass=True, group=1):
    """Block means of ``n`` passes; with ``group`` > 1 the means of ``n // group`` independent runs
    (seeds seed, seed + 1, ...) of ``group`` passes each: rqmc's passes within a run are not
    independent, its runs are."""
    ls = samplers.make(name, lights, **opts)
    integ = mi.load_dict({"type": "slc_path", "max_depth": max_depth, "light_sampler": name})
    integ.prepare(scene, light_sampler=ls, lights=lights)
    out = []
    for p in range(n):
        run_seed, p_in_run = seed + p // group, p % group
        if begin_pass:
            integ.begin_pass(run_seed, p_in_run)
        out.append(np.array(mi.render(scene, integrator=integ, spp=spp, seed=pass_seed(seed, p))))
    est = block_means(out, BLOCK)
    return est.reshape(n // group, group, -1).mean(axis=1), ls


@pytest.fixture(scope="module")
def exhaustive(tiny):
    est, _ = passes(*tiny, "exhaustive", {}, 40, 32, seed=99)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(len(est))


CASES = {
    "naive": {"culling": "naive", "k": 4, "xi": "independent"},
    "tree": {"culling": "tree", "k": 4, "xi": "independent"},
    "cosine_tree": {"culling": "tree", "k": 4, "xi": "independent", "range_shape": "cosine"},
    "cosine_naive": {"culling": "naive", "k": 2, "xi": "rqmc", "sets": 4, "range_shape": "cosine"},
    "reservoir_k1": {"k": 1, "xi": "independent"},
    "reservoir_k2": {"k": 2, "xi": "independent"},
    "weighted": {"reservoir": "weighted", "xi": "independent"},
    "rqmc_tree": {"k": 2, "xi": "rqmc"},
    "sets_tree": {"k": 2, "xi": "independent", "sets": 4},
    "sets_naive": {"culling": "naive", "k": 2, "xi": "independent", "sets": 4},
    "rqmc_sets": {"k": 2, "xi": "rqmc", "sets": 4},
    "sets_per_8_lanes": {"k": 2, "xi": "rqmc", "sets": 4, "set_lanes": 8},
    "hierarchical_naive": {"culling": "naive", "k": 4, "xi": "hierarchical"},
    "hierarchical_tree": {"k": 4, "xi": "hierarchical"},
    "hierarchical_k1": {"k": 1, "xi": "hierarchical"},
    "hierarchical_weighted": {"reservoir": "weighted", "xi": "hierarchical"},
    "poisson_tree": {"k": 4, "xi": "poisson"},
    "poisson_k1": {"k": 1, "xi": "poisson"},
    "poisson_weighted": {"reservoir": "weighted", "xi": "poisson"},
    "weighted_cone": {"reservoir": "weighted", "xi": "independent", "target": "cone"},
    "uniform_cone": {"k": 2, "xi": "independent", "target": "cone"},
    "poisson_weighted_cone": {"reservoir": "weighted", "xi": "poisson", "target": "cone"},
    "one_shadow_ray": {"k": 4, "xi": "independent", "shadow_rays": "one"},
}


@pytest.mark.parametrize("case", list(CASES))
def test_slc_unbiased_against_exhaustive(tiny, exhaustive, case):
    opts = dict(CASES[case], tolerance=0.05)
    est, ls = passes(*tiny, "slc", opts, 150, 4, group=5 if opts["xi"] == "rqmc" else 1)
    # The case must really cull: some lights have p < 1 at most points of the box.
    assert np.mean(ls.np_rt) < 0.5
    assert_unbiased(est, exhaustive[0], exact_se=exhaustive[1], what=f"slc {case}")


@pytest.fixture(scope="module")
def exhaustive3(tiny):
    """The exhaustive sum over three-vertex paths: (block means, their standard errors)."""
    ref, _ = passes(*tiny, "exhaustive", {}, 30, 32, max_depth=3, seed=7)
    return ref.mean(axis=0), ref.std(axis=0, ddof=1) / np.sqrt(len(ref))


INDIRECT = {
    "independent": {"k": 2, "xi": "independent"},
    "hierarchical": {"k": 2, "xi": "hierarchical"},
    "unscaled": {"k": 2, "xi": "independent", "range_scale": "none"},
    "scaled_naive": {"k": 2, "xi": "independent", "culling": "naive"},
    "scaled_weighted": {"reservoir": "weighted", "xi": "independent"},
    "scaled_rqmc_sets": {"k": 2, "xi": "rqmc", "sets": 4},
    "scaled_sets_per_8_lanes": {"k": 2, "xi": "rqmc", "sets": 4, "set_lanes": 8},
}


@pytest.mark.parametrize("case", list(INDIRECT))
def test_slc_with_indirect_light_unbiased(tiny, exhaustive3, case):
    """Three-vertex paths: NEE at a secondary vertex and MIS hits there too; the shared-xi modes
    scale the ranges there by the throughput (``range_scale``) unless told not to."""
    opts = dict(INDIRECT[case], tolerance=0.05)
    est, ls = passes(*tiny, "slc", opts, 150, 4, max_depth=3, group=5 if opts["xi"] == "rqmc" else 1)
    assert ls.scaled == (case.startswith("scaled") or case == "independent")
    assert_unbiased(est, exhaustive3[0], exact_se=exhaustive3[1], what=f"slc depth 3, {case}")


def test_scaled_draw_with_unscaled_weights_fails(tiny, exhaustive3, monkeypatch):
    """Negative control: walking with scaled ranges but weighting by the unscaled survival
    probability is biased (too dark at secondary vertices), and the check above sees it."""
    real = slc_sampler.SLCSampler.survival
    monkeypatch.setattr(slc_sampler.SLCSampler, "survival",
                        lambda self, x, index, active, dist=None, scale=None: real(self, x, index, active, dist))
    est, _ = passes(*tiny, "slc", {"tolerance": 0.05, "k": 2, "xi": "independent"}, 150, 4, max_depth=3)
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(est, exhaustive3[0], exact_se=exhaustive3[1], what="unscaled weights")


def test_fixed_xi_fails_the_same_check(tiny, exhaustive):
    """Negative control: one xi for every pass (ranges never redrawn) is biased, and the check
    that the cases above pass must see it."""
    scene, lights = tiny
    ls = samplers.make("slc", lights, tolerance=0.05, k=4, xi="independent")
    ls.begin_pass(0, 3)
    ls.begin_pass = lambda seed, pass_index: None  # the mistake
    integ = mi.load_dict({"type": "slc_path", "max_depth": 2, "light_sampler": "slc"})
    integ.prepare(scene, light_sampler=ls, lights=lights)
    out = [np.array(mi.render(scene, integrator=integ, spp=4, seed=pass_seed(0, p))) for p in range(150)]
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(block_means(out, BLOCK), exhaustive[0], exact_se=exhaustive[1], what="fixed xi")


def test_weighted_target_zero_for_a_contributing_light_fails(tiny, exhaustive, monkeypatch):
    """Negative control for the weighted reservoir: a target that is 0 for every odd light
    (lights that do light the box) drops them, and the check the cone target passes must see it."""
    from slc.backend import dr
    cone = slc_sampler.SLCSampler._target

    def broken(self, x, n, index, dist, active, scale=None):
        return dr.select(index % 2 == 1, 0.0, cone(self, x, n, index, dist, active, scale))

    monkeypatch.setattr(slc_sampler.SLCSampler, "_target", broken)
    est, _ = passes(*tiny, "slc", {"tolerance": 0.05, "reservoir": "weighted", "target": "cone"}, 150, 4)
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(est, exhaustive[0], exact_se=exhaustive[1], what="target 0 for odd lights")


def test_cone_target_culls_only_lights_that_cannot_reach(tiny):
    """Both targets are 0 behind a one-sided triangle (where it cannot emit; for ``distance`` with the
    cosine in the ranges its survival probability is 0 there) and > 0 in front of it. (With the sphere's
    ranges p is that of the sphere, and the leaf test culls a light that faces away.)"""
    scene, lights = tiny
    j = int(np.argmax(lights.np_area))
    c, nrm, R = lights.np_center[j], lights.np_normal[j], lights.np_radius[j]
    rng = np.random.default_rng(8)
    dirs = rng.normal(size=(512, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    front = np.sign(dirs @ nrm)
    x = c + (3 + 2 * rng.uniform(size=(512, 1))) * R * dirs
    keep = np.abs(dirs @ nrm) > 0.5  # clear of the bounding sphere's grazing band
    x, front = x[keep], front[keep]
    xp = mi.Point3f(*(mi.Float(x[:, i].astype(np.float32)) for i in range(3)))
    dist = mi.Float(np.linalg.norm(x - c, axis=1).astype(np.float32))
    idx, n = mi.UInt32(np.full(len(x), j, np.uint32)), mi.Normal3f(0, 1, 0)
    w = {t: np.array(samplers.make("slc", lights, tolerance=0.05, reservoir="weighted", target=t, range_shape="cosine")
                     ._target(xp, n, idx, dist, mi.Bool(True))) for t in ("cone", "distance")}
    for t in ("cone", "distance"):
        assert np.all(w[t][front > 0] > 0) and np.all(w[t][front < 0] == 0), t


def test_plain_mitsuba_render_loop_unbiased(tiny, exhaustive):
    """Without the driver's begin_pass, each mi.render(seed=...) draws its own ranges."""
    est, _ = passes(*tiny, "slc", {"tolerance": 0.05}, 150, 4, begin_pass=False)
    assert_unbiased(est, exhaustive[0], exact_se=exhaustive[1], what="slc via plain mi.render")


def test_tree_and_naive_cull_the_same(tiny):
    """Same xi, same points: tree and naive culling find the same survivor counts."""
    scene, lights = tiny
    from slc.backend import dr
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 1, (4096, 3)).astype(np.float32)
    xp = mi.Point3f(*(mi.Float(x[:, i]) for i in range(3)))
    counts = []
    for culling in ("tree", "naive"):
        ls = samplers.make("slc", lights, culling=culling, tolerance=0.05, xi="independent")
        ls.begin_pass(3, 11)
        smp = mi.load_dict({"type": "independent"})
        smp.seed(0, len(x))
        state, _ = ls.survivors(xp, smp, mi.Bool(True))
        dr.eval(state[0])
        counts.append(np.array(state[0]))
    assert counts[0].sum() > 0
    assert np.array_equal(counts[0], counts[1])


def test_range_scale_where_culling_saves_work(tiny):
    """Ranges follow the throughput in the shared-xi modes with more lights than the target
    survivors; the scale is sqrt(max channel), clamped to [0, 1]; survival is min(1, s^2 r_t^2 / d^2)."""
    scene, lights = tiny
    assert samplers.make("slc", lights, tolerance=0.05).scaled
    assert not samplers.make("slc", lights, tolerance=0.05, range_scale="none").scaled
    assert not samplers.make("slc", lights, tolerance=0.05, xi="poisson").scaled
    assert not samplers.make("slc", lights, tolerance=0.05, target_survivors=lights.num_lights).scaled
    ls = samplers.make("slc", lights, tolerance=0.05)
    beta = mi.Spectrum(mi.Float([0.25, 0.0, 2.0, 0.04]), mi.Float([0.09, 0.0, 0.5, 0.01]), mi.Float(0.0))
    assert np.allclose(np.array(ls.scale(beta)), [0.5, 0.0, 1.0, 0.2])
    assert ls.scale(None) is None
    x = mi.Point3f(0.5, 0.1, 0.5)
    full = np.array(ls.survival(x, mi.UInt32(np.arange(lights.num_lights)), mi.Bool(True)))
    half = np.array(ls.survival(x, mi.UInt32(np.arange(lights.num_lights)), mi.Bool(True), scale=mi.Float(0.5)))
    assert np.allclose(half, np.minimum(1.0, np.where(full < 1, full / 4, half)), rtol=1e-5) and half.min() < full.min()


def test_survival_probability(tiny):
    """p_i(x) = min(1, r_t^2 c / d^2), d = max(|x - c| - R, 0), c = min(1, max(s, 0) / d) with
    s = n . (x - c) + R + mu for the box's one-sided ceiling lights (their emission cosine bound):
    check against numpy; the per-point modes keep the sphere's p = min(1, r_t^2 / d^2)."""
    scene, lights = tiny
    ls = samplers.make("slc", lights, tolerance=0.05, range_shape="cosine")
    rng = np.random.default_rng(6)
    x = rng.uniform([0, 0, 0], [1, 1.3, 1], (2000, 3))  # some above the ceiling lights: behind them
    idx = rng.integers(0, lights.num_lights, 2000)
    v, R = x - lights.np_center[idx], lights.np_radius[idx]
    d = np.maximum(np.linalg.norm(v, axis=1) - R, 0)
    mu = 1e-5 * (np.abs(v).sum(axis=1) + R + np.abs(x).sum(axis=1))
    s = np.sum(v * lights.np_shading_axis[idx], axis=1) + R + mu
    cos = np.minimum(1.0, np.maximum(s, 0.0) / np.maximum(d, 1e-30))
    want = np.minimum(1.0, ls.np_rt[idx] ** 2 * cos / np.maximum(d * d, 1e-30))
    xp = mi.Point3f(*(mi.Float(x[:, i].astype(np.float32)) for i in range(3)))
    got = np.array(ls.survival(xp, mi.UInt32(idx.astype(np.uint32)), mi.Bool(True)))
    assert np.allclose(got, want, rtol=1e-4, atol=1e-6)
    assert np.any((want < 1) & (want > 0)) and np.any(want == 1) and np.any(want == 0) and np.any(cos < 0.5)
    sphere = np.minimum(1.0, ls.np_rt[idx] ** 2 / np.maximum(d * d, 1e-30))
    per_point = samplers.make("slc", lights, tolerance=0.05, xi="poisson")
    got = np.array(per_point.survival(xp, mi.UInt32(idx.astype(np.uint32)), mi.Bool(True)))
    assert np.allclose(got, sphere, rtol=1e-4, atol=1e-6)


def _box_with_lights(centers, size=0.06, radiance=20.0):
    """A 1 m box (floor, back wall, a block) lit by small downward triangles at ``centers``."""
    from slc.scenes.geometry import area_emitter, boxes, camera, ceiling_triangles, diffuse, merge, mesh
    rng = np.random.default_rng(0)
    shell = boxes(np.array([[-0.02, -0.02, -0.02], [-0.02, 0, 1.0], [0.35, 0, 0.4]]),
                  np.array([[1.02, 0, 1.02], [1.02, 1.0, 1.02], [0.65, 0.3, 0.7]]))
    V, F = ceiling_triangles(np.asarray(centers, float), np.full(len(centers), size), rng)
    return mi.load_dict({"type": "scene", "sensor": camera([0.5, 0.6, -1.2], [0.5, 0.3, 0.5], 50, RES),
                         "shell": mesh("shell", *merge(shell), diffuse([0.6, 0.6, 0.6])),
                         "lights": mesh("lights", V, F, diffuse([0, 0, 0]), area_emitter([radiance] * 3))})


@pytest.mark.parametrize("layout", ["one_light", "one_point", "line"])
def test_degenerate_light_layouts_unbiased(layout):
    centers = {"one_light": [[0.5, 0.8, 0.5]],
               "one_point": [[0.5, 0.8, 0.5]] * 16,
               "line": np.c_[np.linspace(0.05, 0.95, 24), np.full(24, 0.8), np.full(24, 0.5)]}[layout]
    scene = _box_with_lights(centers)
    lights = LightSet(scene)
    ref, _ = passes(scene, lights, "exhaustive", {}, 30, 32, seed=5)
    est, ls = passes(scene, lights, "slc", {"tolerance": 0.02, "k": 2}, 120, 4)
    assert ls.tree.num_nodes == 2 * len(centers) - 1
    assert_unbiased(est, ref.mean(axis=0), exact_se=ref.std(axis=0, ddof=1) / np.sqrt(len(ref)),
                    what=f"slc on {layout}")


def test_no_more_lights_than_k_connects_every_light():
    """With the auto tolerance and no more live lights than k nothing is culled: every light is
    connected at every vertex with weight 1 (no tree, no walk), at depth 3 too, and the image is
    unbiased against the exhaustive sum; one light more than k, or a given tolerance, walks the tree."""
    scene = _box_with_lights([[0.3, 0.8, 0.5], [0.7, 0.8, 0.5], [0.5, 0.8, 0.2]])
    lights = LightSet(scene)
    ref, _ = passes(scene, lights, "exhaustive", {}, 30, 32, seed=5, max_depth=3)
    est, ls = passes(scene, lights, "slc", {"scene": scene}, 60, 4, max_depth=3)
    assert ls.every and ls.tree is None and ls.slots == 3 and ls.stats()["culling"] == "every light"
    assert_unbiased(est, ref.mean(axis=0), exact_se=ref.std(axis=0, ddof=1) / np.sqrt(len(ref)),
                    what="slc connecting every light")
    assert not samplers.make("slc", lights, scene=scene, k=2).every
    assert not samplers.make("slc", lights, tolerance=0.02).every


def _expected_survivors(x, c, R, I, eps, exposure=1.0, normals=None):
    """Sum over lights of p_i(x) at eps, by brute force; with ``normals``, every light one-sided
    (its range times min(1, max(n . (x - c) + R, 0) / d))."""
    v = x[:, None] - c[None]
    d = np.maximum(np.linalg.norm(v, axis=2) - R, 0.0)
    cos = 1.0 if normals is None else np.minimum(1.0, np.maximum(np.einsum("pld,ld->pl", v, normals) + R, 0.0)
                                                 / np.maximum(d, 1e-30))
    with np.errstate(divide="ignore"):
        return np.minimum(1.0, exposure * I * cos / (2 * np.pi * eps) / (d * d)).sum(axis=1)


@pytest.mark.parametrize("target", [1.0, 2.0, 3.5])
def test_auto_tolerance_keeps_the_target_at_the_median_point(target):
    """ranges.calibrate_tolerance: at the returned eps the median pilot point expects ``target``
    survivors (checked by brute force), and eps scales with the scene's brightness and the
    exposure, so r_t and the survivors do not change (one default for any brightness)."""
    from slc import ranges
    rng = np.random.default_rng(8)
    c, R, I = rng.uniform(-5, 5, (700, 3)), rng.uniform(0, 0.1, 700), rng.uniform(0.1, 3, 700)
    x = np.concatenate([rng.uniform(-6, 6, (301, 3)), c[:40]])  # some inside light spheres; odd count
    eps = ranges.calibrate_tolerance(x, c, R, I, 1.0, target)
    assert np.median(_expected_survivors(x, c, R, I, eps)) == pytest.approx(target, rel=1e-9)
    assert ranges.calibrate_tolerance(x, c, R, 100 * I, 1.0, target) == pytest.approx(100 * eps, rel=1e-9)
    assert ranges.calibrate_tolerance(x, c, R, I, 0.01, target) == pytest.approx(0.01 * eps, rel=1e-9)
    nrm = rng.normal(size=c.shape) + [0.0, -2.0, 0.0]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    one = ranges.calibrate_tolerance(x, c, R, I, 1.0, target, normals=nrm, one_sided=np.ones(len(c), bool))
    assert np.median(_expected_survivors(x, c, R, I, one, normals=nrm)) == pytest.approx(target, rel=1e-9)
    assert one < eps  # one-sided lights reach fewer points: a smaller eps keeps the target


def test_auto_tolerance_over_a_subset_of_many_lights():
    """Above ``max_lights`` the pilot sums over a random subset with the target scaled by m / n:
    on 20,000 ceiling lights, the median point's expected survivors over *all* lights at the eps
    from 2,048 of them stays within 5 % of the target (measured: 1.6 % at 2,048 of 40,000)."""
    from slc import ranges
    rng = np.random.default_rng(10)
    n = 20000
    c = np.c_[rng.uniform(0, 40, n), np.full(n, 3.0), rng.uniform(0, 30, n)]
    R, I = rng.uniform(0.01, 0.05, n), rng.lognormal(0, 0.6, n)
    x = np.c_[rng.uniform(0, 40, 201), np.zeros(201), rng.uniform(0, 30, 201)]
    eps = ranges.calibrate_tolerance(x, c, R, I, 1.0, 4.0, max_lights=2048)
    assert np.median(_expected_survivors(x, c, R, I, eps)) == pytest.approx(4.0, rel=0.05)
    assert ranges.calibrate_tolerance(x, c, R, I, 1.0, 4.0) != eps  # the default sums over every light here


def test_auto_tolerance_with_few_lights_keeps_them_all():
    """No more lights than the target (a dim room lit by one quad of two triangles): culling
    has nothing to remove, and every pilot point keeps every light with p = 1."""
    from slc import ranges
    rng = np.random.default_rng(9)
    c, R, I = np.array([[0, 3.0, 0], [0.2, 3.0, 0]]), np.array([0.3, 0.3]), np.array([0.5, 0.5])
    x = rng.uniform(-2, 2, (201, 3)) * [1, 0, 1]
    eps = ranges.calibrate_tolerance(x, c, R, I, 1.0, 2.0)
    assert np.all(_expected_survivors(x, c, R, I, eps) == 2)
    assert np.min(_expected_survivors(x, c, R, I, eps * 1.01)) < 2  # the largest such eps


def test_auto_tolerance_from_the_camera_is_reported(tiny):
    """With the scene, the pilot runs at camera first hits; stats() reports the eps used. An
    explicit tolerance wins; without a scene the documented fallback is used."""
    from slc.samplers import slc as slc_sampler
    scene, lights = tiny
    auto = samplers.make("slc", lights, scene=scene)
    s = auto.stats()
    assert s["tolerance_rule"] == "auto" and s["pilot_points"] > 300 and s["tolerance"] > 0
    assert s["tolerance"] != slc_sampler.FALLBACK_TOLERANCE
    given = samplers.make("slc", lights, scene=scene, tolerance=0.25).stats()
    assert (given["tolerance"], given["tolerance_rule"]) == (0.25, "given")
    assert samplers.make("slc", lights).stats()["tolerance"] == slc_sampler.FALLBACK_TOLERANCE


@pytest.mark.parametrize("opts", [{}, {"sets": 4}, {"target": "cone"}, {"sets": 4, "scaled": True}, {"xi": "rqmc"},
                                  {"xi": "rqmc", "sets": 4, "range_shape": "cosine"}],
                         ids=["one_set", "sets", "cone", "sets_scaled", "rqmc", "cosine"])
def test_mass_counts_are_the_walks_survivors(tiny, opts):
    """The MIS mass reads two counts of the draw at x, |S| and the survivors of half 1: the tree's walk
    and brute force (``culling='naive'``, the same ranges) count the same, point by point, with the
    point's xi set and range scale, and brute force's counts are those of each light's own test
    (``_naive_hit``; with the ``cone`` target, only lights whose bound is > 0). Every kept light passes
    its own test."""
    scene, lights = tiny
    opts = dict({"xi": "independent"}, **opts)
    scaled = opts.pop("scaled", False)
    tree, naive = (samplers.make("slc", lights, tolerance=0.05, culling=c, **opts) for c in ("tree", "naive"))
    assert tree.conditional and naive.conditional
    for ls in (tree, naive):
        ls.begin_pass(3, 11)
    rng = np.random.default_rng(7)
    P, N = 2048, lights.num_lights
    x = rng.uniform(0, 1, (P, 3)).astype(np.float32)
    nrm = rng.normal(size=(P, 3)).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    vec = lambda cls, a: cls(*(mi.Float(np.ascontiguousarray(a[:, i])) for i in range(3)))  # noqa: E731
    xp, nn = vec(mi.Point3f, x), vec(mi.Normal3f, nrm)
    copy = rng.integers(0, tree.sets, P).astype(np.uint32) if tree.sets > 1 else None
    scale = rng.uniform(0.2, 1.0, P).astype(np.float32) if scaled else None
    counts = []
    for ls in (tree, naive):
        smp = mi.load_dict({"type": "independent"})
        smp.seed(0, P)
        state, _ = ls.survivors(xp, smp, mi.Bool(True), nn, None if copy is None else mi.UInt32(copy),
                                None if scale is None else mi.Float(scale))
        counts.append((np.array(state[0]), np.array(state[-1])))
        for light, _, ok in ls.res.kept(state):
            hit, _ = naive._naive_hit(xp, light, None if copy is None else mi.UInt32(copy), ok,
                                      None if scale is None else mi.Float(scale))
            assert np.all(np.array(hit)[np.array(ok)])
    (total, odd), (naive_total, naive_odd) = counts
    assert total.max() > tree.res.k and 0 < odd.sum() < total.sum()
    assert np.array_equal(total, naive_total) and np.array_equal(odd, naive_odd)
    # Each light's own test at every (point, light) pair, in one launch: point-major rows of N lights.
    xs, ns = vec(mi.Point3f, np.repeat(x, N, 0)), vec(mi.Normal3f, np.repeat(nrm, N, 0))
    lid = mi.UInt32(np.tile(np.arange(N, dtype=np.uint32), P))
    sc = None if scale is None else mi.Float(np.repeat(scale, N))
    hit, dist = naive._naive_hit(xs, lid, None if copy is None else mi.UInt32(np.repeat(copy, N)), mi.Bool(True), sc)
    if naive.cones is not None:
        hit &= naive._target(xs, ns, lid, dist, hit, sc) > 0
    hit = np.array(hit).reshape(P, N)
    half1 = np.array(naive.group)[:N] == 1
    assert np.array_equal(hit.sum(axis=1), total) and np.array_equal(hit[:, half1].sum(axis=1), odd)


def test_mass_is_independent_of_the_lights_own_survival(tiny):
    """MIS stays unbiased with a mass that depends on the draw at x only through what is independent
    of light i's own survival: at fixed points, over independent renders (seeds) of rqmc's stratified
    xi, E[(1{i in S} / p_i - 1) keep_i] = 0 with keep_i the mass's factor (``_keep``: the other
    half's survivors), summed over the lights at each point, within the measured SE. Negative
    controls fail the same check: the count of i's own half, and every other survivor (n_o, the mass
    of independent survivals, which stratification within a half makes depend on i's survival)."""
    from slc.backend import dr
    scene, lights = tiny
    ls = samplers.make("slc", lights, tolerance=0.05, culling="naive", xi="rqmc", sets=1)
    N, P, runs = lights.num_lights, 64, 3000
    x = np.random.default_rng(3).uniform(0, 1, (P, 3)).astype(np.float32)
    pts = lambda a: mi.Point3f(*(mi.Float(np.ascontiguousarray(a[:, i])) for i in range(3)))  # noqa: E731
    xp, xs = pts(x), pts(np.repeat(x, N, 0))
    lid = mi.UInt32(np.tile(np.arange(N, dtype=np.uint32), P))
    group = dr.gather(mi.UInt32, ls.group, lid)
    p = np.array(ls.survival(xs, lid, mi.Bool(True)), np.float64).reshape(P, N)
    assert ((p > 0.05) & (p < 0.95)).sum() > 10 * P  # survival is random for many (point, light) pairs

    def own_half(count, odd, total, hit):
        n = dr.select(group == 1, odd, count - odd) - hit
        return dr.minimum(1.0, ls.res.k / (2.0 * mi.Float(n) + 1.0))

    keeps = {"other half": lambda count, odd, total, hit: ls._keep(count, odd, lid, mi.Bool(True)),
             "own half": own_half,
             "every other": lambda count, odd, total, hit: dr.minimum(1.0, ls.res.k / mi.Float(total - hit + 1))}
    sums = {name: [] for name in keeps}
    for seed in range(runs):
        ls.begin_pass(seed, 0)
        smp = mi.load_dict({"type": "independent"})
        smp.seed(0, P)
        state, _ = ls.survivors(xp, smp, mi.Bool(True))
        count, odd = (mi.UInt32(np.repeat(np.array(v), N)) for v in (state[0], state[-1]))
        hit, _ = ls._naive_hit(xs, lid, None)
        surprise = np.where(p > 0, np.array(hit).reshape(P, N) / np.where(p > 0, p, 1.0) - 1.0, 0.0)
        for name, keep in keeps.items():
            k = np.array(keep(count, odd, count, mi.UInt32(dr.select(hit, 1, 0))), np.float64).reshape(P, N)
            sums[name].append((surprise * k).sum(axis=1))
    assert_unbiased(np.array(sums["other half"]), np.zeros(P), what="other half's mass")
    for name in ("own half", "every other"):
        with pytest.raises(AssertionError, match="biased"):
            assert_unbiased(np.array(sums[name]), np.zeros(P), what=name)


def test_node_orientation_test_is_kept_where_it_removes_nodes():
    """The sampler keeps the tree's node test of one normal on an alley of blade signs, where its
    pilot walk visits about half the nodes with the cosine in the ranges (0.7 of them with the sphere's,
    whose nodes are culled only where every light below faces away), and not in an office of ceiling
    panels, where it visits as many (``SLCSampler._choose_facing``)."""
    for name, keep in (("zoo-signs-0", True), ("zoo-office-0", False)):
        scene = scenes.load(name, res=(64, 36))
        for shape, most in (("cosine", 0.6), ("sphere", slc_sampler.FACING_KEEP)):
            stats = slc_sampler.SLCSampler(LightSet(scene), scene=scene, range_shape=shape).stats()
            assert stats["facing_nodes"] > 0 and stats["facing_test"] is keep, (name, shape)
            ratio = stats["facing_visits_with"] / stats["facing_visits_without"]
            assert (ratio <= slc_sampler.FACING_KEEP) is keep and (ratio < most if keep else ratio > 0.95), (name, shape, ratio)


@pytest.mark.parametrize("lanes", [1, 8])
def test_sets_are_drawn_per_packet_of_lanes_uniformly_and_anew_per_draw(tiny, lanes):
    """``pick_copy``: the ``set_lanes`` lanes of a block share one set at a draw; over blocks and
    passes each set comes up 1/sets of the time (within z SE of the multinomial count); a draw at
    another vertex, or in another pass, agrees with it 1/sets of the time; within a block of 8, the
    lanes of one pixel (the sampler's sample count of consecutive lanes) take consecutive sets."""
    from stattest import z_for
    scene, lights = tiny
    ls = samplers.make("slc", lights, tolerance=0.05, sets=16, set_lanes=lanes)
    S, W, passes = ls.sets, lanes, 40
    width = 1024 * W
    one = mi.load_dict({"type": "independent", "sample_count": 1})
    counts, same_vertex, same_pass, prev = np.zeros(S), 0, 0, None
    for p in range(passes):
        ls.begin_pass(9, p)
        c0, c1 = (np.array(ls.pick_copy(one, width, mi.UInt32(v))).reshape(-1, W) for v in (0, 1))
        assert np.all(c0 == c0[:, :1]) and np.all(c1 == c1[:, :1]) and c0.max() < S
        counts += np.bincount(c0[:, 0], minlength=S)
        same_vertex += int(np.sum(c0[:, 0] == c1[:, 0]))
        same_pass += 0 if prev is None else int(np.sum(c0[:, 0] == prev))
        prev = c0[:, 0]
    n = passes * width // W
    z = z_for(S + 2)
    assert np.all(np.abs(counts - n / S) <= z * np.sqrt(n / S * (1 - 1 / S))), counts
    for same, m in ((same_vertex, n), (same_pass, n - width // W)):
        assert abs(same - m / S) <= z * np.sqrt(m / S * (1 - 1 / S)), (same, m / S)
    if lanes == 1:
        return
    three = mi.load_dict({"type": "independent", "sample_count": 3})
    c = np.array(ls.pick_copy(three, width, mi.UInt32(0)))
    first = np.arange(0, width - 2, 3)
    whole = first // W == (first + 2) // W  # pixels whose three lanes lie in one packet
    assert whole.sum() > width // 6
    for j in (1, 2):
        assert np.array_equal(c[first[whole] + j], (c[first[whole]] + j) % S)
