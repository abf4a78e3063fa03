"""RSM -> VPLs and direct light agree with Mitsuba's own spot emitter and with the spot's power."""
import math

import numpy as np
import pytest

from slc.backend import dr, mi
from slc.errors import InputError
from slc.scenes import load
from slc.scenes.geometry import camera, diffuse
from slc.vpl import gbuffer, rsm


def _floor_scene(beam):
    to_world = mi.ScalarTransform4f().look_at(origin=[0, 2, 0], target=[0.3, 0, 0.2], up=[0, 0, 1])
    return mi.load_dict({
        "type": "scene", "sensor": camera([0, 3, -3], [0, 0, 0], 60, (24, 16)),
        "floor": {"type": "rectangle", "bsdf": diffuse([0.5, 0.25, 0.125]),
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(50)},
        "spot": {"type": "spot", "cutoff_angle": 30.0, "beam_width": beam, "to_world": to_world,
                 "intensity": {"type": "rgb", "value": [4.0, 2.0, 1.0]}},
    })


def test_vpl_flux_sums_to_the_reflected_spot_power():
    """Constant-intensity cone on an infinite-ish floor: sum Phi = albedo * I * 2 pi (1 - cos theta_c)."""
    scene = _floor_scene(beam=30.0)
    res = 128
    v = rsm.render_rsm(scene, rsm.Spot.from_scene(scene), res)
    expected = np.array([0.5 * 4.0, 0.25 * 2.0, 0.125 * 1.0]) * 2 * math.pi * (1 - math.cos(math.radians(30)))
    # Texels straddling the cone's rim are in or out whole: error below the rim's texel share.
    assert np.allclose(v.flux.sum(0), expected, rtol=4.0 / res)
    assert np.allclose(v.normal, [0, 1, 0], atol=1e-5) and np.allclose(v.position[:, 1], 0, atol=1e-5)
    assert len(v) < res * res and len(v) > 0.7 * res * res  # the circle's share of the square, about pi/4


def test_direct_light_matches_mitsubas_spot_emitter():
    scene = load("vpl-room", (40, 24))
    spot = rsm.Spot.from_scene(scene)
    gb = gbuffer.render_gbuffer(scene)
    mine, _, _ = spot.radiance_to(gb.position)
    it = dr.zeros(mi.Interaction3f, gb.width * gb.height)
    it.p = gb.position
    emitter = [e for e in scene.emitters() if e.class_name() == "SpotLight"][0]
    ds, theirs = emitter.sample_direction(it, mi.Point2f(0.5), gb.mask)
    m = np.asarray(gb.mask)
    a, b = np.asarray(mine)[:, m], np.asarray(theirs)[:, m]
    assert np.abs(b).max() > 0 and np.count_nonzero(b[0]) > 0.1 * m.sum()
    # float32 acos in the beam's fall-off ramp differs by ~1e-6 of the peak between the two codes
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5 * b.max())


def test_swept_spot_keeps_an_orthonormal_frame():
    spot = rsm.Spot.from_scene(load("vpl-room", (8, 8))).swept(0.3)
    assert np.allclose(spot.frame @ spot.frame.T, np.eye(3), atol=1e-6)


def test_scene_without_spot_light_is_an_input_error():
    with pytest.raises(InputError, match="spot"):
        rsm.Spot.from_scene(load("tiny", (8, 8)))


@pytest.mark.parametrize("n", [1000, 32, 0])
def test_vpl_count_must_be_a_square(n):
    with pytest.raises(InputError):
        rsm.rsm_resolution(n)


def test_room_indirect_light_bleeds_colour():
    """The built-in scene's point: VPLs on the red wall make the indirect light redder than the direct."""
    scene = load("vpl-room", (8, 8))
    v = rsm.render_rsm(scene, rsm.Spot.from_scene(scene), 32)
    red_wall = v.position[:, 0] < 1e-3
    assert red_wall.sum() > 0.05 * len(v)
    f = v.flux[red_wall].sum(0)
    assert f[0] > 3 * f[1]


@pytest.mark.parametrize("name", ["vpl-room", "vpl-house"])
def test_emission_cut_off_barely_changes_the_exact_sum(name, monkeypatch):
    """The VPL lobe's cut-off at cos = MIN_EMISSION_COS drops only grazing light: the exact VPL sum
    (every VPL at every pixel) moves by less than 1e-4 of itself, per channel, against cos > 0."""
    from slc.vpl import pipeline, shade
    r = pipeline.Renderer(load(name, (48, 32)), pipeline.Settings(vpls=1024))
    cut, _ = r.exact()
    monkeypatch.setattr(shade, "MIN_EMISSION_COS", 0.0)
    full, _ = r.exact()
    total = full.reshape(-1, 3).sum(0)
    assert np.all(total > 0)
    change = np.abs(full - cut).reshape(-1, 3).sum(0) / total
    assert np.all(change < 1e-4), change  # measured: 7e-7 (vpl-room), 2e-8 (vpl-house)
    assert np.all(cut <= full + 1e-7)  # it only ever removes light
