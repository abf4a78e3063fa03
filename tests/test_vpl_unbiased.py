"""The SLC VPL estimator is unbiased: the mean over frames (new xi each) equals the exact VPL sum.

Without interleaving the target is the exact sum over all VPLs; with 8 x 8 interleaving the target
is the interleaved estimate without culling (``none``: same subsets, every VPL of the subset),
because interleaving itself is the approximation the denoiser resolves, not part of SLC. The
tolerance comes from the measured standard error over pixel blocks (tests/stattest.py).
"""
import math

import numpy as np
import pytest

from stattest import assert_unbiased, block_means, z_for
from slc import metrics
from slc.backend import dr, mi
from slc.scenes import vpl_room
from slc.vpl import gbuffer, pipeline, resample, shade

FRAMES = 48
BLOCK = 4


@pytest.fixture(scope="module")
def scene():
    return mi.load_dict(vpl_room.scene((48, 32)))


def _frames(renderer, method="slc", frames=FRAMES):
    return np.stack([renderer.frame(index=k, method=method).raw for k in range(frames)])


@pytest.fixture(scope="module")
def slc_frames(scene):
    """xi mode -> (frames of the raw SLC estimate without interleaving, the exact VPL sum)."""
    out = {}
    for xi in pipeline.XI:
        r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, interleave=False, denoise=False, xi=xi))
        out[xi] = _frames(r), r.exact()[0]
    return out


@pytest.mark.parametrize("xi", pipeline.XI)
def test_slc_mean_equals_exact_sum(slc_frames, xi):
    raw, exact = slc_frames[xi]
    assert_unbiased(block_means(raw, BLOCK), block_means(exact[None], BLOCK)[0], what=f"slc ({xi} xi)")
    # The frames really differ (new xi every frame), else the test would be vacuous.
    assert np.std(raw, axis=0).max() > 0


def test_dithered_xi_lowers_the_error(slc_frames):
    """The dithered lattice's per-frame mean squared error is below independent xi's, by more
    than z standard errors of the difference (frames are independent, z for level 1e-3)."""
    mse = {xi: ((raw - exact[None]) ** 2).mean(axis=(1, 2, 3)) for xi, (raw, exact) in slc_frames.items()}
    d, i = mse["dithered"], mse["independent"]
    se = math.sqrt(d.var(ddof=1) / len(d) + i.var(ddof=1) / len(i))
    assert i.mean() - d.mean() > z_for(1, 2e-3) * se, (d.mean(), i.mean(), se)


def test_interleaved_slc_mean_equals_interleaved_sum(scene):
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, denoise=False, culling="clustered"))
    target = r.frame(method="none").raw
    assert_unbiased(block_means(_frames(r), BLOCK), block_means(target[None], BLOCK)[0], what="interleaved slc")


def test_slc_with_vpl_shadows_is_unbiased(scene):
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, interleave=False, denoise=False, vpl_shadows=True))
    exact, _ = r.exact()
    unshadowed, _ = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, interleave=False)).exact()
    assert exact.sum() < 0.99 * unshadowed.sum()  # the shadow rays do occlude
    assert_unbiased(block_means(_frames(r, frames=32), BLOCK), block_means(exact[None], BLOCK)[0], what="shadowed slc")


def test_the_check_detects_a_missing_weight(scene, monkeypatch):
    """Power check: dropping the 1/p weight (culling by the random range only) must be caught."""
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, interleave=False, denoise=False))
    exact, _ = r.exact()
    original = shade.LightArrays.make

    def unweighted(position, normal, flux, rng, r_t):
        return original(position, normal, flux, rng, dr.full(mi.Float, np.inf, dr.width(r_t)))
    monkeypatch.setattr(shade.LightArrays, "make", staticmethod(unweighted))
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(block_means(_frames(r), BLOCK), block_means(exact[None], BLOCK)[0])


@pytest.mark.parametrize("method", ["none", "slc"])
def test_resampled_vpls_estimate_the_candidate_sum(scene, method):
    """Importance resampling: over frames (new draw each), the resampled VPLs' sum, and SLC on
    top of it, average to the exact sum over every candidate of the finer RSM."""
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=256, interleave=False, denoise=False, resample=True))
    exact, _ = r.exact()
    raw = _frames(r, method=method)
    assert_unbiased(block_means(raw, BLOCK), block_means(exact[None], BLOCK)[0], what=f"resampled {method}")
    assert np.std(raw, axis=0).max() > 0


def test_resampling_pmf_keeps_every_lit_candidate(scene, monkeypatch):
    """Candidates the camera importance misses (here: half of them, forced to 0) keep a positive
    probability, the flux share; without it the estimate would lose their light."""
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=256, resample=True))
    v, gb = r.candidates(r.spot), gbuffer.render_gbuffer(scene)
    seen = resample.camera_importance(v, gb, r.min_distance_value)
    assert seen.max() > 0
    monkeypatch.setattr(resample, "camera_importance",
                        lambda c, g, d: np.where(np.arange(len(c)) % 2 == 0, seen, 0.0))
    q = resample.pmf(v, gb, r.min_distance_value)
    assert np.all(q > 0) and abs(q.sum() - 1) < 1e-9
    power = v.flux.astype(np.float64) @ metrics.LUMINANCE
    assert np.allclose(q[1::2], resample.FLUX_SHARE * power[1::2] / power.sum())


def test_slc_is_unbiased_in_the_second_scene():
    """vpl-house (light through a doorway, VPLs mostly behind walls from the camera): the default
    settings (dithered xi, interleaved, clustered culling) average to interleaved ``none``."""
    from slc.scenes import vpl_house
    r = pipeline.Renderer(mi.load_dict(vpl_house.scene((48, 32))), pipeline.Settings(vpls=1024, denoise=False,
                                                                                     culling="clustered"))
    target = r.frame(method="none").raw
    assert target.max() > 0
    raw = _frames(r)
    assert_unbiased(block_means(raw, BLOCK), block_means(target[None], BLOCK)[0], what="slc in vpl-house")
    assert np.std(raw, axis=0).max() > 0
