"""A scene moved far from the origin renders the same image: a 4 m room with 256 ceiling triangle
lights, a rectangle light and a point light, camera included, moved by (10^4, 0, 10^4) and
(10^5, 0, 10^5). Every coordinate is a multiple of 1/64, exact in float32 at both offsets, so the
moved scene is the same scene and only the renderer's float32 arithmetic can tell them apart.

Passes of the moved and the unmoved scene use the same seeds, so their per-pass image means are
paired: the check is that the mean of the paired differences, with Student's t times its measured
standard error on either side, lies within 1 % of the unmoved mean. The negative control renders
with Mitsuba's own ray set-up (``si.spawn_ray`` / ``si.spawn_ray_to``: offsets of (1 + max|p|) 8.9e-5,
0.9 m at 10^4) and must be biased by more than 1 % with the same confidence.
"""
import numpy as np
import pytest

from slc.backend import mi
from slc.integrators import slc_path
from slc.scenes.geometry import area_emitter, boxes, camera, diffuse, mesh
from stattest import t_for

SAMPLERS = ("uniform", "power", "bvh", "slc", "exhaustive")
#: (passes, spp per pass): exhaustive shades every light at every vertex, and varies least; slc's pass
#: means swing with the pass's shared xi, which float32 rounding at 10^5 decides a little differently in
#: the moved scene, so the pairing is looser and only more passes narrow it (48 x 4: +-0.6 %, half the
#: margin; 48 x 16 the same; 384 x 1: +-0.26 %).
BUDGET = {"exhaustive": (12, 1), "slc": (384, 1)}
RES = (32, 32)


def room(shift):
    """The scene, every position moved by (shift, 0, shift)."""
    s = np.array([shift, 0.0, shift])
    V, F = boxes([0, 0, 0], [4, 2.5, 4])
    g = np.arange(16) / 4 + 1 / 8  # 16 x 16 lamps 1/16 below the ceiling, 1/8 wide, facing down
    x, z = (a.ravel() for a in np.meshgrid(g, g))
    y = np.full_like(x, 2.5 - 1 / 16)
    LV = np.stack([np.c_[x, y, z], np.c_[x + 1 / 8, y, z], np.c_[x, y, z + 1 / 8]], 1).reshape(-1, 3)
    LF = np.arange(len(LV)).reshape(-1, 3)
    # A rectangle faces +z: on the back wall, facing the camera, with no rotation to round.
    rect = mi.ScalarTransform4f().translate([shift + 2.5, 1.25, shift + 1 / 64]).scale(0.25)
    return {
        "type": "scene",
        "walls": mesh("walls", V + s, F[:, ::-1], diffuse([0.7, 0.7, 0.7])),  # wound to face inside
        "lamps": mesh("lamps", LV + s, LF, diffuse([0, 0, 0]), area_emitter([0.5, 0.5, 0.5])),
        "panel": {"type": "rectangle", "to_world": rect, "emitter": area_emitter([0.6, 0.5, 0.4])},
        "bulb": {"type": "point", "position": list(s + [3, 1.5, 1]), "intensity": {"type": "rgb", "value": [0.05, 0.05, 0.08]}},
        "sensor": camera(s + [2, 1.25, 3.875], s + [2, 0, 1], 70, RES),  # below the lamps
    }


def pass_means(shift, sampler):
    """Image means of passes 0, 1, ... (seeds 0, 1, ...) of ``sampler`` on the room moved by ``shift``."""
    passes, spp = BUDGET.get(sampler, (48, 4))
    scene = mi.load_dict(room(shift))
    integ = mi.load_dict({"type": "slc_path", "light_sampler": sampler, "max_depth": 3})
    return np.array([float(np.mean(mi.render(scene, integrator=integ, spp=spp, seed=i))) for i in range(passes)])


def relative_bias(moved, ref):
    """-> (bias, half-width): the mean paired difference and t * its SE, both over the mean of ref."""
    d = moved - ref
    return d.mean() / ref.mean(), t_for(1, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d)) / ref.mean()


@pytest.fixture(scope="module")
def unmoved():
    return {s: pass_means(0.0, s) for s in SAMPLERS}


@pytest.mark.slow
@pytest.mark.parametrize("shift", [1e4, 1e5])
@pytest.mark.parametrize("sampler", SAMPLERS)
def test_moved_scene_renders_the_same_mean(unmoved, sampler, shift):
    bias, half = relative_bias(pass_means(shift, sampler), unmoved[sampler])
    assert abs(bias) + half < 0.01, f"{sampler} at {shift:g}: mean off by {bias:+.2%} (+- {half:.2%})"


@pytest.mark.slow
def test_mitsuba_ray_offsets_fail_at_1e4(unmoved, monkeypatch):
    """Negative control: with Mitsuba's offsets the same check sees the moved room darken."""
    monkeypatch.setattr(slc_path, "spawn_ray", lambda si, d: si.spawn_ray(d))
    monkeypatch.setattr(slc_path, "spawn_ray_between", lambda si, y, n: si.spawn_ray_to(y))
    bias, half = relative_bias(pass_means(1e4, "uniform"), unmoved["uniform"])
    assert abs(bias) - half > 0.01, f"mean off by only {bias:+.2%} (+- {half:.2%})"
