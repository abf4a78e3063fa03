"""The contract of ``samplers.base``, checked on every sampler registered in ``samplers.SAMPLERS``
(a new sampler is tested by registering it), through the ``estimate`` the integrator calls:

1. unbiased selection: E[sum_j weight_j 1[index_j = i]] = 1 for every light i at every shading
   point (all lights here face all points, so every one can contribute), tolerance from the
   standard error measured over independent passes (``stattest``);
2. MIS consistency: each choice's ``mass`` is ``mass(x, n, index)``, the mass BSDF hits use;
3. for one-slot samplers whose mass is a selection pmf (one choice per point through the base
   ``estimate``; not stochastic light culling, whose mass is the survival probability p_i(x)):
   the frequency of ``sample`` choosing light i at x is ``mass(x, n, i)``, binomial SE.

Negative controls register deliberately wrong samplers and expect each check to fail.
"""
import math

import numpy as np
import pytest

from slc import samplers
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.samplers import SAMPLERS, LightChoice, LightSampler
from slc.samplers.auto import CANDIDATES
from slc.draws import uniform_index
from slc.samplers.power import PowerSampler
from slc.samplers.slc import SLCSampler
from slc.samplers.uniform import UniformSampler
from slc.scenes.geometry import area_emitter, ceiling_triangles, diffuse, mesh
from stattest import assert_unbiased, z_for

RUNS, PER_POINT = 64, 1024
FREQ_SAMPLES = 1 << 16
#: Shading points on the floor (y = 0) under the lights, normals up or tilted.
POINTS = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, -0.4], [-0.7, 0.0, 0.5], [0.2, 0.0, 0.9]])
NORMALS = np.array([[0.0, 1.0, 0.0], [0.3, 0.95, 0.0], [0.0, 0.9, -0.4], [-0.2, 0.97, 0.1]])
#: Variants beside the registered defaults, each a different estimator.
EXTRA = [("slc", {"k": 1}), ("slc", {"reservoir": "weighted"}), ("slc", {"culling": "naive"}),
         ("slc", {"xi": "independent", "sets": 8}), ("uniform", {"light_samples": 2}),
         ("power", {"light_samples": 3}), ("bvh", {"light_samples": 4}), ("slc", {"light_samples": 2})]


@pytest.fixture(scope="module")
def lights():
    """Ten small triangle lights of mixed size and radiance facing down from y = 1.2 to 2, a point,
    a spot aimed down and a small sphere: few enough for an exhaustive check, all visible."""
    rng = np.random.default_rng(4)
    c = np.c_[rng.uniform(-1, 1, 10), rng.uniform(1.2, 2.0, 10), rng.uniform(-1, 1, 10)]
    V, F = ceiling_triangles(c, rng.uniform(0.05, 0.3, 10), rng)
    levels = rng.uniform(0.5, 8.0, 10)
    tris = {f"t{i}": mesh(f"t{i}", V[3 * i:3 * i + 3], F[i:i + 1] - 3 * i, diffuse([0, 0, 0]),
                          area_emitter([levels[i]] * 3)) for i in range(10)}
    rgb = lambda v: {"type": "rgb", "value": v}
    scene = mi.load_dict({
        "type": "scene", **tris,
        "bulb": {"type": "point", "position": [0.5, 1.5, 0.5], "intensity": rgb([2.0, 2.0, 2.0])},
        "spot": {"type": "spot", "cutoff_angle": 70.0, "intensity": rgb([3.0, 3.0, 3.0]),
                 "to_world": mi.ScalarTransform4f().look_at(origin=[-0.3, 2.2, 0], target=[-0.3, 0, 0], up=[0, 0, 1])},
        "ball": {"type": "sphere", "center": [0.0, 1.7, -0.8], "radius": 0.1, "emitter": area_emitter([5, 5, 5])},
    })
    L = LightSet(scene)
    assert L.num_lights == 13
    return L


def build(name, lights, options=()):
    """The sampler at a tolerance where slc's survival probabilities at the points are between 0.2
    and 1 (r_t^2 = I / (2 pi eps): a median light at distance 3 would survive with probability
    1/2), so that culling happens and 1/p stays small enough for a sharp test."""
    tol = float(np.median(lights.np_intensity)) / (2 * math.pi * 0.5 * 3.0 ** 2)
    own = {"tolerance": tol} if "tolerance" in {o.name for o in samplers.options_of(name)} else {}
    return samplers.make(name, lights, **{**own, **dict(options)})


def points(count):
    x = np.repeat(POINTS, count, axis=0)
    n = np.repeat(NORMALS / np.linalg.norm(NORMALS, axis=1, keepdims=True), count, axis=0)
    f = lambda a: [mi.Float(np.ascontiguousarray(a[:, k], np.float32)) for k in range(3)]
    return mi.Point3f(*f(x)), mi.Normal3f(*f(n))


def throughputs(count, seed=5):
    """Path throughputs per point, channels in [0.02, 1.3] (slc scales its ranges by them)."""
    rng = np.random.default_rng(seed)
    return mi.Spectrum(*(mi.Float(rng.uniform(0.02, 1.3, len(POINTS) * count).astype(np.float32)) for _ in range(3)))


def estimates(s, lights, runs=RUNS, throughput=None):
    """-> (runs, points x lights) per-pass means of sum_j weight_j 1[index_j = i], and the
    largest relative gap between a choice's mass and mass(x, n, index), with ``throughput`` at
    the points."""
    x, n = points(PER_POINT)
    N, P = lights.num_lights, len(POINTS)
    out, gap = np.zeros((runs, P, N)), 0.0
    for r in range(runs):
        s.begin_pass(1000 + r, r)
        smp = mi.load_dict({"type": "independent"})
        smp.seed(r, P * PER_POINT)
        for first in range(0, N, 3):  # three lights per estimate, one per colour channel
            def connect(choices, smp, one_ray, first=first):
                return sum((mi.Spectrum(*(dr.select(c.active & (c.index == i), c.weight, 0.0)
                                          if i < N else mi.Float(0.0) for i in range(first, first + 3)))
                            for c in choices), dr.zeros(mi.Spectrum, P * PER_POINT))
            total, _ = s.estimate(x, n, smp, mi.Bool(True), connect, throughput)
            est = np.array(total).T.reshape(P, PER_POINT, 3).mean(axis=1)
            width = min(3, N - first)
            out[r, :, first:first + width] = est[:, :width]
        if r < 2:  # the gap is the same at every pass: check it on the first two
            gap = max(gap, _mass_gap(s, x, n, smp, throughput))
    return out.reshape(runs, -1), gap


def _mass_gap(s, x, n, smp, throughput=None):
    """Largest |choice.mass - mass(x, n, index, drawn)| / mass over the choices of one draw (of one
    estimate for a sampler that connects without drawing: drawn is then empty)."""
    def gap(c, drawn):
        m = s.mass(x, n, c.index, c.active, drawn)
        big = dr.maximum(m, c.mass)
        return dr.select(c.active & (big > 0), dr.abs(c.mass - m) / big, 0.0)

    if type(s).sample is LightSampler.sample:
        total, _ = s.estimate(x, n, smp, mi.Bool(True), lambda cs, smp, one: sum(mi.Spectrum(gap(c, ())) for c in cs),
                              throughput)
        return float(np.array(total).max())
    choices, drawn = s.draw(x, n, smp, mi.Bool(True), throughput)
    return max(float(np.array(gap(c, drawn)).max()) for c in choices)


def check_unbiased_selection(name, lights, options=(), runs=RUNS, throughput=None):
    s = build(name, lights, options)
    est, gap = estimates(s, lights, runs, throughput)
    assert_unbiased(est, np.ones(est.shape[1]), what=f"{name} {dict(options)}: E[sum weight 1[index = i]]")
    assert gap <= 1e-5, f"{name}: a choice's mass differs from mass(x, n, index) by {gap:.3g} (relative)"


def pmf_mass(s):
    """One choice per point through the base estimate, and a mass that is a selection pmf."""
    return s.slots == 1 and type(s).estimate is LightSampler.estimate and not isinstance(s, SLCSampler)


def check_frequency_is_mass(name, lights):
    """Counts of FREQ_SAMPLES ``sample`` draws per point vs FREQ_SAMPLES mass(x, n, i)."""
    s = build(name, lights)
    N, P = lights.num_lights, len(POINTS)
    x, n = points(FREQ_SAMPLES)
    s.begin_pass(0, 0)
    smp = mi.load_dict({"type": "independent"})
    smp.seed(3, P * FREQ_SAMPLES)
    (c,) = s.sample(x, n, smp, mi.Bool(True))
    index = np.array(c.index)
    active = np.broadcast_to(np.array(c.active), index.shape)
    assert np.all(index[active] < N), f"{name}: light index out of range"
    idx = np.where(active, index, N).reshape(P, FREQ_SAMPLES)  # N: no light chosen
    counts = np.stack([np.bincount(row, minlength=N + 1)[:N] for row in idx])
    xs, ns = points(1)
    mass = np.stack([np.array(s.mass(xs, ns, mi.UInt32(i), mi.Bool(True))) for i in range(N)], 1).astype(np.float64)
    assert np.all(mass > 0), f"{name}: a light that can contribute has mass 0"
    expected = FREQ_SAMPLES * mass
    dev = np.abs(counts - expected) / np.sqrt(expected * (1 - mass))
    z = z_for(P * N)
    assert dev.max() <= z, f"{name}: frequency of light {dev.argmax() % N} off its mass by {dev.max():.1f} SE > {z:.2f}"


#: ``auto`` is each of its candidates once it has chosen (one candidate: chosen at construction).
CONFIGS = ([(name, ()) for name in sorted(SAMPLERS) if name != "auto"] + [(name, tuple(o.items())) for name, o in EXTRA]
           + [("auto", (("candidates", c),)) for c in CANDIDATES])


@pytest.mark.parametrize("name, options", CONFIGS, ids=[f"{n}{dict(o) or ''}" for n, o in CONFIGS])
def test_unbiased_selection(name, options, lights):
    check_unbiased_selection(name, lights, options)


#: slc scales its ranges by the path throughput (``range_scale``); the others ignore it.
SCALED = [("slc", ()), ("slc", (("reservoir", "weighted"),)), ("slc", (("culling", "naive"),)),
          ("slc", (("light_samples", 2),)), ("uniform", ())]


@pytest.mark.parametrize("name, options", SCALED, ids=[f"{n}{dict(o) or ''}" for n, o in SCALED])
def test_unbiased_selection_under_a_throughput(name, options, lights):
    """The same contract at points whose path throughput is below 1 (and above, clamped)."""
    check_unbiased_selection(name, lights, options, throughput=throughputs(PER_POINT))


@pytest.mark.parametrize("name", sorted(SAMPLERS))
def test_one_slot_frequency_is_mass(name, lights):
    s = build(name, lights)
    if not pmf_mass(s):
        pytest.skip(f"{name}: not a one-slot sampler whose mass is a pmf")
    check_frequency_is_mass(name, lights)


def test_name_is_the_registered_name():
    """``LightSampler.name`` is how auto's stats report its choice (``sampler_stats.chosen``)."""
    assert {name: cls.name for name, cls in SAMPLERS.items()} == {name: name for name in SAMPLERS}


def test_every_one_slot_pmf_sampler_is_checked(lights):
    """The frequency check must not silently cover nothing: uniform, power and bvh are in it."""
    assert {"uniform", "power", "bvh"} <= {name for name in SAMPLERS if pmf_mass(build(name, lights))}


# --- negative controls: registered like any sampler, they must fail -------------------------------

class SkipsLastLight(UniformSampler):
    """Never chooses the last light but keeps the weight N: E = 0 there, N / (N - 1) elsewhere."""

    def sample(self, x, n, sampler, active):
        N = self.lights.num_lights
        idx = uniform_index(sampler.next_1d(active), sampler.next_1d(active), N - 1)
        return [LightChoice(idx, dr.select(active, mi.Float(N), 0.0), mi.Float(1.0 / N), active)]


class ClaimsUniformMass(PowerSampler):
    """Samples by power with the right weight 1 / pmf, but claims the uniform mass 1 / N on both
    sides: unbiased selection and consistent MIS masses, yet mass is not what ``sample`` does."""

    def sample(self, x, n, sampler, active):
        (c,) = super().sample(x, n, sampler, active)
        return [LightChoice(c.index, c.weight, mi.Float(1.0 / self.lights.num_lights), c.active)]

    def mass(self, x, n, index, active, drawn=()):
        return mi.Float(1.0 / self.lights.num_lights)


class HitMassDoubled(PowerSampler):
    """Right choices, but BSDF hits would see twice the mass the light side used."""

    def mass(self, x, n, index, active, drawn=()):
        return 2.0 * super().mass(x, n, index, active, drawn)


def test_negative_control_biased_selection_fails(lights, monkeypatch):
    monkeypatch.setitem(SAMPLERS, "skips_last", SkipsLastLight)
    with pytest.raises(AssertionError, match="biased"):
        check_unbiased_selection("skips_last", lights, runs=24)


def test_negative_control_mass_not_frequency_fails(lights, monkeypatch):
    monkeypatch.setitem(SAMPLERS, "claims_uniform", ClaimsUniformMass)
    assert pmf_mass(build("claims_uniform", lights))
    check_unbiased_selection("claims_uniform", lights, runs=24)  # the weights are right
    with pytest.raises(AssertionError, match="off its mass"):
        check_frequency_is_mass("claims_uniform", lights)


def test_negative_control_inconsistent_mass_fails(lights, monkeypatch):
    monkeypatch.setitem(SAMPLERS, "hit_mass_doubled", HitMassDoubled)
    with pytest.raises(AssertionError, match="differs from mass"):
        check_unbiased_selection("hit_mass_doubled", lights, runs=24)
