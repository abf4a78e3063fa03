"""``slc_path`` against Mitsuba's own ``path`` integrator (independent code): the per-block image
mean agrees within the measured standard error of both estimates, for each light sampler.

Each side renders RUNS independent images (distinct seeds, disjoint between the sides); blocks of
8 x 8 pixels average out the camera-ray jitter's variance, which still enters the measured SE.
"""
from functools import lru_cache

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import scenes
from slc.backend import mi
from slc.scenes.geometry import area_emitter, boxes, camera, diffuse, mesh
from stattest import assert_unbiased, block_means

RUNS, SPP, BLOCK = 24, 256, 8
RES = (32, 32)
SAMPLERS = ("uniform", "power")


def mixed_scene():
    """Every light kind at once: rectangle (two triangle lights), disk and sphere area emitters,
    point and spot lights (through Mitsuba's emitter methods) and a constant environment."""
    down = lambda x, y, z, s: mi.ScalarTransform4f().translate([x, y, z]).rotate([1, 0, 0], 90).scale(s)
    rgb = lambda v: {"type": "rgb", "value": v}
    return mi.load_dict({
        "type": "scene",
        "sensor": camera(origin=[0, 1.6, -3], target=[0, 0.3, 0], fov=60, res=RES),
        "floor": mesh("floor", *boxes([[-3, -0.1, -3]], [[3, 0, 3]]), diffuse([0.6, 0.6, 0.6])),
        "block": mesh("block", *boxes([[-0.3, 0, -0.3]], [[0.3, 0.6, 0.3]]), diffuse([0.7, 0.4, 0.2])),
        "rect": {"type": "rectangle", "to_world": down(0.8, 1.5, 0.0, 0.3), "emitter": area_emitter([4, 3, 2])},
        "disk": {"type": "disk", "to_world": down(-0.8, 1.2, 0.5, 0.2), "emitter": area_emitter([2, 4, 3])},
        "ball": {"type": "sphere", "center": [0, 1.0, -0.8], "radius": 0.1, "emitter": area_emitter([5, 5, 8])},
        "bulb": {"type": "point", "position": [0.5, 1.0, 0.8], "intensity": rgb([1.0, 0.8, 0.6])},
        "spot": {"type": "spot", "cutoff_angle": 40.0, "intensity": rgb([3.0, 3.0, 4.0]),
                 "to_world": mi.ScalarTransform4f().look_at(origin=[-1, 2, -1], target=[0, 0, 0], up=[0, 1, 0])},
        "sky": {"type": "constant", "radiance": rgb([0.2, 0.25, 0.3])},
    })


SCENES = {"tiny": lambda: scenes.load("tiny", RES), "mixed": mixed_scene}


@lru_cache(maxsize=None)
def scene(name):
    return SCENES[name]()


def block_estimates(scene_name, integrator, first_seed):
    """RUNS independent renders -> (RUNS, blocks * 3) block means."""
    sc = scene(scene_name)
    imgs = [np.array(mi.render(sc, integrator=integrator, spp=SPP, seed=first_seed + r)) for r in range(RUNS)]
    return block_means(imgs, BLOCK)


@lru_cache(maxsize=None)
def mitsuba_path(scene_name, depth):
    """Mitsuba's estimate per block and its SE (shared by both samplers' tests)."""
    integ = mi.load_dict({"type": "path", "max_depth": depth, "rr_depth": 100})
    est = block_estimates(scene_name, integ, first_seed=10_000)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(RUNS)


@pytest.mark.parametrize("sampler", SAMPLERS)
@pytest.mark.parametrize("scene_name, depth", [("tiny", 2), ("tiny", 3), ("mixed", 2), ("mixed", 3)])
def test_slc_path_matches_mitsuba_path(scene_name, depth, sampler):
    """Same expectation as Mitsuba's path tracer (depth 2: direct light; 3: one bounce, MIS on)."""
    exact, exact_se = mitsuba_path(scene_name, depth)
    assert exact.min() > 0, "a dark block tests nothing"
    integ = mi.load_dict({"type": "slc_path", "max_depth": depth, "rr_depth": 100, "light_sampler": sampler})
    est = block_estimates(scene_name, integ, first_seed=0)
    assert_unbiased(est, exact, exact_se=exact_se, what=f"slc_path/{sampler} vs path on {scene_name}, depth {depth}")
