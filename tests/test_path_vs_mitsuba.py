"""``slc_path`` against Mitsuba's own ``path`` integrator (independent code): the per-block image
mean agrees within the measured standard error of both estimates, for every light sampler and
every kind of light: triangle meshes (with and without ``flip_normals``), rectangle, disk and
sphere area emitters, point, spot and directional lights, constant and bitmap environments,
scenes without any finite light, and a room under many spot lights.

Each side renders RUNS independent images (distinct seeds, disjoint between the sides; one pass
each, so stochastic light culling draws new ranges per run and its per-pass correlation is in the
measured SE); blocks of BLOCK x BLOCK pixels average out the camera-ray jitter's variance, which
still enters the measured SE.
"""
from functools import lru_cache

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import scenes
from slc.backend import mi
from slc.scenes.geometry import area_emitter, boxes, camera, ceiling_triangles, diffuse, mesh
from stattest import assert_unbiased, block_means

RUNS, SPP, BLOCK = 24, 128, 4
RES = (24, 24)
SAMPLERS = ("uniform", "power", "bvh", "slc", "exhaustive")
#: slc's ranges at a tolerance whose survival probabilities are mostly below 1 in these scenes.
OPTIONS = {"slc": {"tolerance": 0.05}}
rgb = lambda v: {"type": "rgb", "value": v}
down = lambda x, y, z, s: mi.ScalarTransform4f().translate([x, y, z]).rotate([1, 0, 0], 90).scale(s)
up = lambda x, y, z, s: mi.ScalarTransform4f().translate([x, y, z]).rotate([1, 0, 0], -90).scale(s)


def flipped_mesh(name, V, F, bsdf, emitter):
    """An in-memory mesh with ``flip_normals``: it emits against its winding."""
    return mesh(name, V, F, bsdf, emitter, flip_normals=True)


def mixed_scene():
    """Every finite light kind at once: rectangles (triangle lights; one wound up with
    flip_normals), a flip_normals triangle mesh, disk and sphere area emitters (through Mitsuba's
    emitter methods), point and spot lights (as data), plus a directional light and a constant sky."""
    V, F = ceiling_triangles(np.array([[0.3, 1.4, -0.6], [-0.4, 1.3, 0.9]]), np.array([0.4, 0.3]),
                             np.random.default_rng(3), y_down=False)
    return mi.load_dict({
        "type": "scene",
        "sensor": camera(origin=[0, 1.6, -3], target=[0, 0.3, 0], fov=60, res=RES),
        "floor": mesh("floor", *boxes([[-3, -0.1, -3]], [[3, 0, 3]]), diffuse([0.6, 0.6, 0.6])),
        "block": mesh("block", *boxes([[-0.3, 0, -0.3]], [[0.3, 0.6, 0.3]]), diffuse([0.7, 0.4, 0.2])),
        "rect": {"type": "rectangle", "to_world": down(0.8, 1.5, 0.0, 0.3), "emitter": area_emitter([4, 3, 2])},
        "rect_flipped": {"type": "rectangle", "flip_normals": True, "to_world": up(-0.9, 1.6, -0.6, 0.25),
                         "emitter": area_emitter([2, 3, 4])},
        "tris_flipped": flipped_mesh("tris_flipped", V, F, diffuse([0, 0, 0]), area_emitter([3, 2, 3])),
        "disk": {"type": "disk", "to_world": down(-0.8, 1.2, 0.5, 0.2), "emitter": area_emitter([2, 4, 3])},
        "ball": {"type": "sphere", "center": [0, 1.0, -0.8], "radius": 0.1, "emitter": area_emitter([5, 5, 8])},
        "bulb": {"type": "point", "position": [0.5, 1.0, 0.8], "intensity": rgb([1.0, 0.8, 0.6])},
        "spot": {"type": "spot", "cutoff_angle": 40.0, "intensity": rgb([3.0, 3.0, 4.0]),
                 "to_world": mi.ScalarTransform4f().look_at(origin=[-1, 2, -1], target=[0, 0, 0], up=[0, 1, 0])},
        "sun": {"type": "directional", "direction": [0.4, -1.0, 0.3], "irradiance": rgb([0.6, 0.5, 0.4])},
        "sky": {"type": "constant", "radiance": rgb([0.2, 0.25, 0.3])},
    })


def flipped_room():
    """A closed room lit only by 16 ceiling triangles wound upward with flip_normals = true (the
    case where NEE once lit the ceiling's back and BSDF hits its front: mean red 0.46 against
    Mitsuba's 0.84)."""
    rng = np.random.default_rng(1)
    c = np.stack([rng.uniform(-0.8, 0.8, 16), np.full(16, 1.95), rng.uniform(-0.8, 0.8, 16)], 1)
    V, F = ceiling_triangles(c, np.full(16, 0.3), rng, y_down=False)
    room = boxes([[-1, -0.1, -1], [-1.1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 2, -1]],
                 [[1, 0, 1], [-1, 2, 1], [1.1, 2, 1], [1, 2, 1.1], [1, 2.1, 1]])
    return mi.load_dict({
        "type": "scene", "sensor": camera([0, 1, -0.9], [0, 0.6, 1], 75, RES),
        "room": mesh("room", *room, diffuse([0.8, 0.3, 0.3])),
        "lights": flipped_mesh("lights", V, F, diffuse([0, 0, 0]), area_emitter([4, 4, 4]))})


def sky_only():
    """No finite light: a bitmap environment with a bright patch (importance-sampled, so MIS
    matters) and two directional lights, over a diffuse floor and a rough metal block."""
    env = np.full((16, 32, 3), 0.1, np.float32)
    env[3:5, 10:13] = [20.0, 15.0, 8.0]
    return mi.load_dict({
        "type": "scene", "sensor": camera([0, 1.6, -3], [0, 0.3, 0], 60, RES),
        "floor": mesh("floor", *boxes([[-3, -0.1, -3]], [[3, 0, 3]]), diffuse([0.6, 0.6, 0.6])),
        "block": mesh("block", *boxes([[-0.3, 0, -0.3]], [[0.3, 0.6, 0.3]]),
                      {"type": "roughconductor", "alpha": 0.2}),
        "env": {"type": "envmap", "bitmap": mi.Bitmap(env)},
        "sun": {"type": "directional", "direction": [0.3, -1.0, 0.2], "irradiance": rgb([1.0, 1.0, 0.8])},
        "moon": {"type": "directional", "direction": [-0.6, -0.5, 0.4], "irradiance": rgb([0.2, 0.3, 0.5])},
    })


def many_spots():
    """A low room under 32 spot lights (point and spot lights are data in slc_path: their own
    kernel, not Mitsuba's emitter methods) of random cut-off, beam width and tilt, some with a
    stretched frame, 6 point lights, and one spot with a projection texture (Mitsuba's methods)."""
    rng = np.random.default_rng(5)
    spots = {}
    for i in range(32):
        x, z = rng.uniform(-1.8, 1.8, 2)
        cutoff = rng.uniform(10, 80)
        T = mi.ScalarTransform4f().look_at(origin=[x, 1.95, z], target=[x + rng.uniform(-1, 1), 0,
                                                                           z + rng.uniform(-1, 1)], up=[1, 0, 0])
        if i % 8 == 0:
            T = T.scale([1.5, 0.7, 1.0])
        spots[f"spot_{i}"] = {"type": "spot", "cutoff_angle": cutoff, "beam_width": cutoff * rng.uniform(0.2, 1.0),
                              "intensity": rgb((rng.uniform(0.2, 1.0, 3) * 1.2).tolist()), "to_world": T}
    for i in range(6):
        spots[f"bulb_{i}"] = {"type": "point", "position": [*rng.uniform(-1.8, 1.8, 1), 1.5, *rng.uniform(-1.8, 1.8, 1)],
                              "intensity": rgb([0.15, 0.12, 0.1])}
    tex = np.linspace(0.2, 1.0, 8 * 8 * 3).reshape(8, 8, 3).astype(np.float32)
    spots["projector"] = {"type": "spot", "cutoff_angle": 35.0, "intensity": rgb([2.0, 2.0, 2.0]),
                          "texture": {"type": "bitmap", "bitmap": mi.Bitmap(tex)},
                          "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.9, -1], target=[0, 0, 0.5], up=[0, 1, 0])}
    room = boxes([[-2, -0.1, -2], [-2.1, 0, -2], [2, 0, -2], [-2, 0, 2], [-2, 2, -2]],
                 [[2, 0, 2], [-2, 2, 2], [2.1, 2, 2], [2, 2, 2.1], [2, 2.1, 2]])
    return mi.load_dict({"type": "scene", "sensor": camera([0, 1.2, -1.9], [0, 0.2, 1], 80, RES),
                         "room": mesh("room", *room, diffuse([0.6, 0.6, 0.5])),
                         "block": mesh("block", *boxes([[-0.4, 0, 0.2]], [[0.4, 0.5, 0.8]]),
                                       {"type": "roughplastic", "alpha": 0.2}), **spots})


SCENES = {"tiny": lambda: scenes.load("tiny", RES), "mixed": mixed_scene, "flipped": flipped_room,
          "sky": sky_only, "spots": many_spots}
CASES = [("tiny", 2), ("tiny", 3), ("mixed", 2), ("mixed", 3), ("flipped", 3), ("sky", 3),
         pytest.param("spots", 3, marks=pytest.mark.slow)]


@lru_cache(maxsize=None)
def scene(name):
    return SCENES[name]()


def block_estimates(scene_name, integrator, first_seed):
    """RUNS independent renders -> (RUNS, blocks * 3) block means."""
    sc = scene(scene_name)
    imgs = [np.array(mi.render(sc, integrator=integrator, spp=SPP, seed=first_seed + r)) for r in range(RUNS)]
    return block_means(imgs, BLOCK)


@lru_cache(maxsize=None)
def mitsuba_path(scene_name, depth, rr_depth=100):
    """Mitsuba's estimate per block and its SE (shared by every sampler's test)."""
    integ = mi.load_dict({"type": "path", "max_depth": depth, "rr_depth": rr_depth})
    est = block_estimates(scene_name, integ, first_seed=10_000)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(RUNS)


@pytest.mark.parametrize("sampler", SAMPLERS)
@pytest.mark.parametrize("scene_name, depth", CASES)
def test_slc_path_matches_mitsuba_path(scene_name, depth, sampler):
    """Same expectation as Mitsuba's path tracer (depth 2: direct light; 3: one bounce, MIS on)."""
    exact, exact_se = mitsuba_path(scene_name, depth)
    assert exact.min() > 0, "a dark block tests nothing"
    integ = mi.load_dict({"type": "slc_path", "max_depth": depth, "rr_depth": 100, "light_sampler": sampler,
                          **OPTIONS.get(sampler, {})})
    est = block_estimates(scene_name, integ, first_seed=0)
    assert_unbiased(est, exact, exact_se=exact_se, what=f"slc_path/{sampler} vs path on {scene_name}, depth {depth}")


def test_max_depth_conventions():
    """Mitsuba's max_depth conventions: -1 is no limit (paths end by Russian roulette or by leaving
    the scene: the same expectation as ``path`` with -1), 0 renders black, below -1 is refused."""
    exact, exact_se = mitsuba_path("mixed", -1, rr_depth=3)
    integ = mi.load_dict({"type": "slc_path", "max_depth": -1, "rr_depth": 3, "light_sampler": "power"})
    assert_unbiased(block_estimates("mixed", integ, first_seed=0), exact, exact_se=exact_se,
                    what="slc_path vs path, max_depth -1")
    black = mi.render(scene("flipped"), integrator=mi.load_dict({"type": "slc_path", "max_depth": 0}), spp=4)
    assert not np.any(np.array(black))
    with pytest.raises(Exception, match="max_depth"):
        mi.load_dict({"type": "slc_path", "max_depth": -2})
