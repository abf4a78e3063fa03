"""MIS between next-event estimation and BSDF sampling, where both strategies matter, with
negative controls that must fail the same test.

The scene: a large emissive quad (8 x 8 cells = 128 triangle lights, three radiance levels) over
a rough-metal floor, one half alpha 0.03, the other alpha 0.1, seen from straight above, so that
every pixel is the quad's glossy reflection. The light strategy's density m_i(x) q(y) is large for
stochastic light culling (m = p_i(x), near 1 at this tolerance) and small for one-light samplers
(m = pmf), so each half is a place where the BSDF density p_f is comparable to one of them:
doubling the hit-side mass darkened the whole image by 7 % (power, bvh) and 12 % (slc) when this
test was written, and the weakest control failed by 2.6x the allowed deviation.

Each estimator renders RUNS independent one-pass images and is compared with Mitsuba's ``path``
(independent code) per BLOCK x BLOCK block within z SE (``stattest``). The controls break one
piece each, by monkeypatching the sampler in the test: drop the 1/p of the NEE weight, double the
mass used for BSDF hits only, weight every reservoir survivor 1 instead of max(1, |S|/k).
"""
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import reservoir
from slc.backend import mi
from slc.integrators.slc_path import power_heuristic
from slc.samplers import SAMPLERS
from slc.scenes.geometry import area_emitter, boxes, camera, diffuse, mesh
from stattest import assert_unbiased, block_means

RUNS, SPP, BLOCK = 64, 16, 4
REF_RUNS, REF_SPP = 32, 256
RES = (16, 16)
OPTIONS = {"slc": {"tolerance": 0.01}}


def quad(cells, size, height):
    """A horizontal size x size quad at ``height`` as 2 cells^2 triangles facing down."""
    xs = np.linspace(-size / 2, size / 2, cells + 1)
    V = np.array([[x, height, z] for x in xs for z in xs])
    a = (np.arange(cells)[:, None] * (cells + 1) + np.arange(cells)[None]).ravel()
    F = np.concatenate([np.stack([a, a + cells + 1, a + cells + 2], 1), np.stack([a, a + cells + 2, a + 1], 1)])
    P = V[F]
    up = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 1] > 0
    F[up] = F[up][:, ::-1]
    return V, F


def mis_scene():
    V, F = quad(8, 1.6, 1.2)
    level = np.random.default_rng(0).integers(0, 3, len(F))
    lights = {f"quad_{k}": mesh(f"quad_{k}", V, F[level == k], diffuse([0, 0, 0]),
                                area_emitter(np.array([1.0, 0.9, 0.8]) * (0.5, 1.0, 2.0)[k])) for k in range(3)}
    metal = lambda alpha: {"type": "roughconductor", "alpha": alpha}
    return mi.load_dict({
        "type": "scene", "sensor": camera([0, 0.5, 0], [0, 0, 0], 60, RES, up=(0, 0, 1)),
        "floor_left": mesh("floor_left", *boxes([[0, -0.1, -2]], [[2, 0, 2]]), metal(0.03)),
        "floor_right": mesh("floor_right", *boxes([[-2, -0.1, -2]], [[0, 0, 2]]), metal(0.1)),
        **lights})


@lru_cache(maxsize=None)
def scene():
    return mis_scene()


def estimates(integrator, first_seed, runs, spp):
    imgs = [np.array(mi.render(scene(), integrator=integrator, spp=spp, seed=first_seed + r)) for r in range(runs)]
    return block_means(imgs, BLOCK)


@lru_cache(maxsize=None)
def mitsuba_path():
    est = estimates(mi.load_dict({"type": "path", "max_depth": 2}), 10_000, REF_RUNS, REF_SPP)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(REF_RUNS)


def check(sampler):
    """slc_path with ``sampler`` (direct light, MIS on) against Mitsuba's path, per block."""
    exact, exact_se = mitsuba_path()
    assert exact.min() > 0, "a dark block tests nothing"
    integ = mi.load_dict({"type": "slc_path", "max_depth": 2, "light_sampler": sampler, **OPTIONS.get(sampler, {})})
    assert_unbiased(estimates(integ, 0, RUNS, SPP), exact, exact_se=exact_se, what=f"MIS scene, {sampler}")


@pytest.mark.parametrize("sampler", sorted(SAMPLERS))
def test_mis_scene_unbiased(sampler):
    check(sampler)


@pytest.mark.parametrize("sampler", ["bvh", "slc"])
def test_mis_scene_unbiased_with_light_samples(sampler, monkeypatch):
    """N = 3 light samples per vertex: each weighted 1/3, the mass 3 times one draw's on both sides."""
    monkeypatch.setitem(OPTIONS, sampler, {**OPTIONS.get(sampler, {}), "light_samples": 3})
    check(sampler)


def test_mis_scene_unbiased_with_one_shadow_ray(monkeypatch):
    """slc tracing one shadow ray per draw, to a kept light picked by its unshadowed contribution."""
    monkeypatch.setitem(OPTIONS, "slc", {**OPTIONS["slc"], "shadow_rays": "one"})
    check("slc")


# --- negative controls: each must fail ``check`` ----------------------------------------------------

def drop_inverse_probability(monkeypatch, cls):
    """NEE weight times the mass (1 / pmf -> 1, slc's c / p -> 1): the selection probability is not divided out."""
    draw = cls.draw

    def weighted_one(self, *a):
        choices, drawn = draw(self, *a)
        return [replace(c, weight=c.weight * c.mass) for c in choices], drawn
    monkeypatch.setattr(cls, "draw", weighted_one)


def double_hit_mass(monkeypatch, cls):
    """The mass of BSDF-sampled hits doubled, the NEE side unchanged: w_L + w_B != 1."""
    mass = cls.mass
    monkeypatch.setattr(cls, "mass", lambda self, *a: 2.0 * mass(self, *a))


def reservoir_weight_one(monkeypatch, cls):
    """Each kept survivor weighted 1 instead of max(1, |S|/k)."""
    kept = reservoir.Uniform.kept
    monkeypatch.setattr(reservoir.Uniform, "kept",
                        lambda self, state: [(light, mi.Float(1.0), ok) for light, _, ok in kept(self, state)])


CONTROLS = [("power", drop_inverse_probability), ("power", double_hit_mass), ("bvh", double_hit_mass),
            ("slc", drop_inverse_probability), ("slc", double_hit_mass), ("slc", reservoir_weight_one)]


@pytest.mark.parametrize("sampler, control", CONTROLS, ids=[f"{s}-{c.__name__}" for s, c in CONTROLS])
def test_negative_control_fails(monkeypatch, sampler, control):
    control(monkeypatch, SAMPLERS[sampler])
    with pytest.raises(AssertionError, match="biased"):
        check(sampler)


# --- the power heuristic itself -------------------------------------------------------------------

def heuristic(a, b):
    return np.array(power_heuristic(mi.Float(np.asarray(a, np.float32)), mi.Float(np.asarray(b, np.float32))))


def test_power_heuristic_finite_at_overflow_and_infinity():
    """a^2 overflows float32 at 1.8e19 (a grazing sample on a tiny triangle: m q ~ 1e20), which
    made the old a^2 / (a^2 + b^2) NaN; inf and 0 are limits, not NaN."""
    a = [1e20, 1e19, 3e38, np.inf, 1.0, np.inf, 0.0, 0.0, 1.0, 1e-30]
    b = [1e19, 1e20, 3e38, 1.0, np.inf, np.inf, 1.0, 0.0, 0.0, 1e-30]
    want = [1 / 1.01, 0.01 / 1.01, 0.5, 1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 0.5]
    np.testing.assert_allclose(heuristic(a, b), want, rtol=1e-6, atol=0)


def test_power_heuristic_pairs_sum_to_one():
    """h(a, b) + h(b, a) = 1 (so MIS stays unbiased) over 74 decades (the normal float32 numbers:
    Dr.Jit flushes denormals), and h equals a^2 / (a^2 + b^2) computed in float64."""
    rng = np.random.default_rng(1)
    a = np.float32(10.0 ** rng.uniform(-37, 37, 10000))
    b = np.float32(10.0 ** rng.uniform(-37, 37, 10000))
    np.testing.assert_allclose(heuristic(a, b) + heuristic(b, a), 1.0, rtol=0, atol=2e-7)
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    np.testing.assert_allclose(heuristic(a, b), 1.0 / (1.0 + (b64 / a64) ** 2), rtol=1e-6, atol=1e-30)
