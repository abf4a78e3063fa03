"""Scenes with glossy or specular materials: what the VPL renderer does with BSDFs beyond diffuse.

A BSDF with a glossy microfacet lobe makes glossy VPLs (Mitsuba's eval of the BSDF, ranges bounded
by the lobe's ellipsoid); other BSDFs with lobes beyond diffuse reflection (smooth metals, say)
reflect VPL light by their diffuse part only (``materials.albedo``), never by Mitsuba's
``eval_diffuse_reflectance``, which for a metal is near its specular peak; diffuse scenes take the
unchanged diffuse path.
"""
from dataclasses import replace

import numpy as np
import pytest

from stattest import assert_unbiased, block_means
from slc import scenes
from slc.backend import mi
from slc.scenes import vpl_room
from slc.scenes.geometry import boxes, diffuse, mesh
from slc.vpl import materials, pipeline, reference, tiles

RES = (48, 32)
FRAMES = 32
#: Marks the boxes' pixels and VPLs: no other surface of vpl-room has this colour.
MARKER = [0.0, 1.0, 0.0]


BOX_LO = np.array([[3.6, 0.0, 3.4], [4.4, 0.0, 1.9], [0.9, 0.0, 1.2]])
BOX_HI = np.array([[4.6, 1.6, 4.4], [5.2, 0.7, 2.7], [1.7, 0.5, 2.0]])


def _room(boxes_bsdf):
    """vpl-room with its boxes in ``boxes_bsdf``."""
    d = vpl_room.scene(RES)
    d["boxes"] = mesh("boxes", *boxes(BOX_LO, BOX_HI), boxes_bsdf)
    return mi.load_dict(d)


METAL = {"type": "roughconductor", "material": "Al", "alpha": 0.15}
#: A metal whose lobe the VPLs do not reflect by (anisotropic): its diffuse part, 0, stands in.
ANISOTROPIC_METAL = {"type": "roughconductor", "material": "Al", "alpha_u": 0.1, "alpha_v": 0.2}


@pytest.fixture(scope="module")
def marked():
    """(box pixels, box test on VPL positions) from vpl-room with the boxes in the marker colour."""
    r = pipeline.Renderer(_room(diffuse(MARKER)), pipeline.Settings(vpls=1024))
    albedo = np.asarray(r.gbuffer().albedo).T
    v = r.candidates(r.spot)
    return np.all(albedo == MARKER, axis=1), _on_boxes(v.position), len(v)


def _on_boxes(position):
    """VPLs on the surface of one of vpl-room's boxes (their faces are within 1e-4 of the box)."""
    p = position[:, None, :]
    return np.any(np.all((p > BOX_LO - 1e-4) & (p < BOX_HI + 1e-4), axis=2), axis=1)


def _metal_box_checks(r, box_pixels, box_vpls_diffuse):
    """The anisotropic metal boxes reflect no VPL light: albedo 0, no VPL on them, and they are not white."""
    gb = r.gbuffer()
    albedo = np.asarray(gb.albedo).T
    assert np.all(albedo[box_pixels] == 0), albedo[box_pixels].max()
    v = r.candidates(r.spot)
    assert box_vpls_diffuse > 0 and not np.any(_on_boxes(v.position)), "VPLs on the metal boxes"
    final = r.frame().final.reshape(-1, 3)
    assert final[box_pixels].mean() < 2 * final.mean(), (final[box_pixels].mean(), final.mean())


def test_a_metal_box_is_not_white(marked, capsys):
    box_pixels, _, _ = marked
    assert box_pixels.sum() > 20
    r = pipeline.Renderer(_room(ANISOTROPIC_METAL), pipeline.Settings(vpls=1024))
    v_diffuse = pipeline.Renderer(_room(diffuse(MARKER)), pipeline.Settings(vpls=1024)).candidates(r.spot)
    _metal_box_checks(r, box_pixels, _on_boxes(v_diffuse.position).sum())
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "boxes (RoughConductor)" in err[0], err


def test_the_check_fails_with_eval_diffuse_reflectance(marked, monkeypatch):
    """Negative control: Mitsuba's eval_diffuse_reflectance as the albedo (what a diffuse-only
    pipeline reads) renders the metal boxes white, and the check above catches it."""
    box_pixels, _, _ = marked
    monkeypatch.setattr(materials.Materials, "albedo",
                        lambda self, si, normal, wi, active: si.bsdf().eval_diffuse_reflectance(si, active))
    r = pipeline.Renderer(_room(ANISOTROPIC_METAL), pipeline.Settings(vpls=1024))
    with pytest.raises(AssertionError):
        _metal_box_checks(r, box_pixels, 1)


@pytest.mark.parametrize("bsdf, expected", [
    ({"type": "roughplastic", "alpha": 0.08, "diffuse_reflectance": {"type": "rgb", "value": [0.5, 0.3, 0.1]}},
     None),
    ({"type": "principled", "base_color": {"type": "rgb", "value": [0.8, 0.4, 0.2]}, "metallic": 1.0}, [0, 0, 0]),
    ({"type": "principled", "base_color": {"type": "rgb", "value": [0.8, 0.4, 0.2]}, "metallic": 0.25},
     [0.6, 0.3, 0.15]),
    ({"type": "conductor"}, [0, 0, 0]),
    ({"type": "twosided", "bsdf": METAL}, [0, 0, 0]),
])
def test_diffuse_part_of_non_diffuse_bsdfs(bsdf, expected, marked):
    """A plastic's diffuse part is its diffuse reflectance scaled by the coating's transmittance
    (Mitsuba's model: about 1 facing the camera, less at grazing views); metals (conductors, a
    fully metallic principled BSDF) have none."""
    box_pixels, _, _ = marked
    r = pipeline.Renderer(_room(bsdf), pipeline.Settings(vpls=1024))
    assert r.materials.names == [f"boxes ({mi.load_dict(bsdf).class_name()})"]
    albedo = np.asarray(r.gbuffer().albedo).T[box_pixels]
    if expected is None:
        ratio = albedo / [0.5, 0.3, 0.1]
        assert np.allclose(ratio, ratio[:, :1], rtol=1e-4)  # a grey factor
        assert np.all((ratio > 0.3) & (ratio < 1.1)) and np.median(ratio) > 0.8, (ratio.min(), np.median(ratio))
    else:
        assert np.allclose(albedo, expected, rtol=1e-6)


def test_diffuse_scenes_take_the_diffuse_path(monkeypatch, capsys):
    """A diffuse scene never reaches the non-diffuse code and warns nothing."""
    def fail(*args):
        raise AssertionError("materials.albedo called in a diffuse scene")
    monkeypatch.setattr(materials.Materials, "albedo", fail)
    r = pipeline.Renderer(mi.load_dict(vpl_room.scene(RES)), pipeline.Settings(vpls=1024, vpl_shadows=True))
    assert not r.materials
    r.frame()
    r.exact()
    assert capsys.readouterr().err == ""


def _glossy_room(res=RES):
    """vpl-room with a rough plastic floor (GGX, alpha 0.08, its checker as the diffuse part) and
    rough aluminium boxes (alpha 0.15)."""
    d = vpl_room.scene(res)
    d["floor"]["bsdf"] = {"type": "roughplastic", "alpha": 0.08, "diffuse_reflectance": d["floor"]["bsdf"]["reflectance"]}
    d["boxes"] = mesh("boxes", *boxes(BOX_LO, BOX_HI), METAL)
    return mi.load_dict(d)


@pytest.fixture(scope="module", params=pipeline.BOUNDS)
def glossy_renderer(request):
    return pipeline.Renderer(_glossy_room(), pipeline.Settings(vpls=1024, interleave=False, denoise=False,
                                                               bound=request.param))


def test_glossy_vpls_are_unbiased(glossy_renderer):
    """Over frames (new xi each) SLC with glossy VPLs (the spot light lands on the rough plastic
    floor) and GGX receivers averages to the exact glossy VPL sum (every VPL at every pixel through
    Mitsuba's eval at both ends), per 4 x 4 block within the measured SE, with either bound of the
    lobes; the ranges of glossy pixels really are widened (reach > 1) and the frames really differ."""
    r = glossy_renderer
    v = r.candidates(r.spot)
    assert (v.lobe.alpha > 0).sum() > 100 and (v.lobe.alpha == 0).sum() > 100
    reach = np.asarray(r.gbuffer().receiver.reach)
    assert reach.max() > 2 and np.median(reach) == 1.0
    exact, _ = r.exact()
    raw = np.stack([r.frame(index=k).raw for k in range(FRAMES)])
    assert np.std(raw, axis=0).max() > 0
    assert_unbiased(block_means(raw, 4), block_means(exact[None], 4)[0], what=f"slc with glossy VPLs ({r.s.bound})")


def test_glossy_culling_keeps_every_survivor(glossy_renderer):
    """Tiled and clustered lists, built with each bin's largest reach and each glossy VPL's lobe
    bound, shade bit-identically to brute force."""
    r = glossy_renderer
    images = {c: pipeline.Renderer(r.scene, pipeline.Settings(vpls=1024, culling=c, denoise=False, bound=r.s.bound))
              .frame(index=3).raw for c in ("brute", "tiled", "clustered")}
    assert images["brute"].max() > 0
    assert np.array_equal(images["brute"], images["tiled"]) and np.array_equal(images["brute"], images["clustered"])


def test_bins_reach_towards_each_light(monkeypatch):
    """A bin culls with its glossy pixels' reach towards each light (``tiles.Bins.reach_to``: the
    cone of their lobes), not their peak reach in every direction: its lists are shorter, and tiled
    and clustered lists still shade bit-identically to brute force with small bins (4 x 4 pixels),
    where the cone is narrow and the bound is tight. Negative control: bins culled with reach 1
    (the diffuse ranges) drop lights that glossy pixels shade."""
    scene = _glossy_room((96, 64))

    def frame(culling):
        s = pipeline.Settings(vpls=4096, culling=culling, tile=4, cluster_tile=4, interleave=False, denoise=False)
        return pipeline.Renderer(scene, s).frame(index=3)

    brute = frame("brute")
    tiled, clustered = frame("tiled"), frame("clustered")
    assert brute.raw.max() > 0
    assert np.array_equal(brute.raw, tiled.raw) and np.array_equal(brute.raw, clustered.raw)
    monkeypatch.setattr(tiles.Bins, "reach_to", lambda self, point: 1.0 if self.reach is None else self.reach)
    peak = frame("tiled")
    assert np.array_equal(brute.raw, peak.raw)
    assert tiled.list_per_pixel < 0.8 * peak.list_per_pixel, (tiled.list_per_pixel, peak.list_per_pixel)
    monkeypatch.setattr(tiles.Bins, "reach_to", lambda self, point: 1.0)
    assert not np.array_equal(brute.raw, frame("tiled").raw)


def test_the_ellipsoid_culls_more_than_the_sphere():
    """At the same xi the lobe's ellipsoid lists fewer lights per pixel than its peak sphere (the point
    of the bound), and both shade the same survivors' estimate in expectation (tests above)."""
    scene = _glossy_room((160, 96))
    n = {b: pipeline.Renderer(scene, pipeline.Settings(vpls=4096, bound=b)).frame(index=2) for b in pipeline.BOUNDS}
    assert n["ellipsoid"].lights_per_pixel < n["sphere"].lights_per_pixel
    assert n["ellipsoid"].list_per_pixel < n["sphere"].list_per_pixel


def _errors(final, ref):
    """(mean error, RMSE), both relative to the reference's mean."""
    m = ref.mean()
    return final.mean() / m - 1, float(np.sqrt(((final - ref) ** 2).mean()) / m)


def test_glossy_room_matches_mitsubas_path_tracer(monkeypatch):
    """The glossy room at 96 x 64 with 16,384 RSM texels and VPL shadows, slc's default pipeline
    (interleaved, denoised), against ``path`` at 512 spp: mean within 3 %, RMSE at most 15 % of the
    mean (measured: -0.6 % and 11 %). The spot light is aimed at the red wall, so the light it
    reflects comes from diffuse surfaces: a glossy surface's VPLs emit its diffuse part only
    (docs/vpl.md). Negative control: albedos from eval_diffuse_reflectance and diffuse receivers
    (a diffuse-only pipeline) fail it (RMSE 36 %)."""
    d = vpl_room.scene((96, 64))
    d["spot"]["to_world"] = mi.ScalarTransform4f().look_at(origin=list(vpl_room.SPOT_POSITION), target=[0.0, 1.2, 4.0],
                                                           up=[0, 1, 0])
    d["floor"]["bsdf"] = {"type": "roughplastic", "alpha": 0.08, "diffuse_reflectance": d["floor"]["bsdf"]["reflectance"]}
    d["boxes"] = mesh("boxes", *boxes(BOX_LO, BOX_HI), METAL)
    scene = mi.load_dict(d)
    ref = reference.path_at_centres(scene, 512)
    settings = pipeline.Settings(vpls=16384, vpl_shadows=True)
    mean, rmse = _errors(pipeline.Renderer(scene, settings).frame().final, ref)
    assert abs(mean) < 0.03 and rmse <= 0.15, (mean, rmse)
    monkeypatch.setattr(materials.Materials, "__bool__", lambda self: False)
    mean, rmse = _errors(pipeline.Renderer(scene, settings).frame().final, ref)
    assert not (abs(mean) < 0.03 and rmse <= 0.15), (mean, rmse)


def test_glossy_vpls_match_mitsubas_path_tracer(monkeypatch):
    """vpl-room-glossy (the spot light lands on the GGX floor, whose glossy lobes light the walls) at
    96 x 64 with 65,536 RSM texels and VPL shadows, slc's default pipeline, against ``path`` at
    1,024 spp (whose own noise is about 5 % RMSE): mean within 3 %, RMSE at most 15 % of the mean
    (measured: -0.1 % and 14 %). Negative control: the same VPLs emitting their diffuse part only
    (no glossy VPLs) miss the light of the floor's lobes (mean -8 %)."""
    scene = mi.load_dict(vpl_room.scene((96, 64), glossy=True))
    ref = reference.path_at_centres(scene, 1024)
    settings = pipeline.Settings(vpls=65536, vpl_shadows=True)
    mean, rmse = _errors(pipeline.Renderer(scene, settings).frame().final, ref)
    assert abs(mean) < 0.03 and rmse <= 0.15, (mean, rmse)
    monkeypatch.setattr(materials.Materials, "glossy", property(lambda self: False))
    mean, rmse = _errors(pipeline.Renderer(scene, settings).frame().final, ref)
    assert not (abs(mean) < 0.03 and rmse <= 0.15), (mean, rmse)


@pytest.mark.parametrize("name", ["vpl-room-glossy", "vpl-house-glossy"])
def test_the_clamp_shades_as_many_lights_as_slc(name, monkeypatch):
    """The clamp's calibration counts the receivers' reach towards each light and the glossy VPLs'
    lobe bounds, so it shades as many lights per pixel as slc does (within 3 % of the mean of 8
    frames; measured within 1.3 %). Negative control: calibrated with diffuse spheres only, it shades
    more than 5 % more (measured 8 % and 15 %)."""
    r = pipeline.Renderer(scenes.load(name, (320, 192)), pipeline.Settings(vpls=16384))
    slc = np.mean([r.frame(index=k).lights_per_pixel for k in range(8)])
    assert r.frame(method="clamp").lights_per_pixel == pytest.approx(slc, rel=0.03)
    diffuse_only = pipeline.calibrate_clamp
    monkeypatch.setattr(pipeline, "calibrate_clamp", lambda v, r_t, gb, *a: diffuse_only(
        replace(v, lobe=None), r_t, replace(gb, receiver=None), *a))
    r = pipeline.Renderer(r.scene, pipeline.Settings(vpls=16384))
    assert r.frame(method="clamp").lights_per_pixel != pytest.approx(slc, rel=0.05)


def test_resampled_glossy_vpls_estimate_the_candidate_sum():
    """Importance resampling draws glossy VPLs with their lobes (and their flux scaled by 1 / (N q)):
    over frames, SLC on them averages to the exact glossy sum over every candidate, per 4 x 4 block
    within the measured SE."""
    r = pipeline.Renderer(scenes.load("vpl-room-glossy", (48, 32)),
                          pipeline.Settings(vpls=1024, resample=True, interleave=False, denoise=False))
    v = r.vpls(r.spot, r.gbuffer(), 0)
    assert (v.lobe.alpha > 0).sum() > 100
    exact, _ = r.exact()
    raw = np.stack([r.frame(index=k).raw for k in range(FRAMES)])
    assert_unbiased(block_means(raw, 4), block_means(exact[None], 4)[0], what="resampled glossy VPLs")
