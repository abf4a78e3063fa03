"""``auto`` picks SLC where a few near lights dominate and the light BVH where every light
matters alike (the pilot's variance proxies), and then *is* the chosen sampler."""
import numpy as np

from slc import integrators  # noqa: F401
from slc import samplers, scenes
from slc.backend import mi
from slc.lights import LightSet
from slc.render import pass_seed
from slc.samplers.auto import variance_proxies


def test_variance_proxies_of_one_light():
    """One light: power sampling is exact (V_pow = 0); SLC's roulette leaves (1 - p) / p."""
    x = np.array([[0.0, 0, 0], [0, 0, 3.0]])
    v_slc, v_pow = variance_proxies(x, np.array([[0.0, 0, 1]]), np.array([0.0]), np.array([2.0]),
                                    np.array([5.0]), np.array([1.5]))
    assert np.allclose(v_pow, 0, atol=1e-12)
    p = np.minimum(1, 1.5 ** 2 / np.array([1.0, 4.0]))
    assert np.allclose(v_slc, (1 - p) / p)


def test_auto_chooses_by_scene_kind():
    """building-5k (facades of windows: near lights dominate) -> slc; dim-room (one quad light)
    -> power; room-5k (5,000 similar ceiling lights) -> bvh."""
    chosen = {}
    for name in ("building-5k", "dim-room", "room-5k"):
        scene = scenes.load(name, (32, 18))
        chosen[name] = samplers.make("auto", LightSet(scene), scene=scene).stats()["chosen"]
    assert chosen == {"building-5k": "slc", "dim-room": "power", "room-5k": "bvh"}


def test_auto_renders_as_its_choice():
    scene = scenes.load("tiny", (16, 16))
    lights = LightSet(scene)
    auto = samplers.make("auto", lights, scene=scene)
    name = auto.stats()["chosen"]
    images = []
    for ls, sampler_name in ((auto, "auto"), (samplers.make(name, lights, scene=scene), name)):
        integ = mi.load_dict({"type": "slc_path", "max_depth": 3, "light_sampler": sampler_name})
        integ.prepare(scene, light_sampler=ls, lights=lights)
        integ.begin_pass(0, 2)
        images.append(np.array(mi.render(scene, integrator=integ, spp=4, seed=pass_seed(0, 2))))
    assert np.array_equal(images[0], images[1])
