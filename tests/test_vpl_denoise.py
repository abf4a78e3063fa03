"""The denoiser removes the 8 x 8 interleave pattern and is geometry-aware.

A synthetic G-buffer of three surfaces seen head-on: a near wall (left half), a far wall (right
half, a depth edge between them) and a floor strip at the bottom (a normal edge). The indirect
light is a per-surface level times an 8 x 8 pattern of mean 1 (what interleaved sampling leaves).
Filtered, the interior of each surface must be its level (the pattern cancels), and no pixel may
take light from another surface: its value stays within its own surface's range of values, while
the levels differ 100-fold. A filter without edge stopping must fail the second check.
"""
import numpy as np
import pytest

from slc.backend import dr, mi
from slc.vpl import denoise, gbuffer

W, H, SPLIT, FLOOR = 64, 48, 29, 35          # x < SPLIT: near wall; y >= FLOOR: floor
LEVEL = {"near": 1.0, "far": 100.0, "floor": 10.0}


def _scene():
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    near = x < SPLIT
    floor = y >= FLOOR
    z = np.where(floor, 3.0 + 0.1 * (H - y), np.where(near, 2.0, 5.0))
    pos = np.stack([x * 0.05, np.where(floor, -3.0, -y * 0.05), z], -1)  # the floor is the plane y = -3
    nrm = np.where(floor[..., None], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0])
    region = np.where(floor, "floor", np.where(near, "near", "far"))
    mask = np.ones((H, W), bool)
    mask[2, 40] = False                       # a pixel that sees nothing
    flat = lambda a: a.reshape(W * H, -1).T.astype(np.float32)
    gb = gbuffer.GBuffer(W, H, mi.Point3f(*flat(pos)), mi.Vector3f(*flat(np.where(mask[..., None], nrm, 0.0))),
                         mi.Color3f(1.0), mi.Float(np.where(mask, z, 0.0).ravel().astype(np.float32)),
                         mi.Bool(mask.ravel()), 1.0)
    rng = np.random.default_rng(1)
    pattern = rng.uniform(0.2, 1.8, (8, 8))
    pattern /= pattern.mean()
    level = np.vectorize(LEVEL.get)(region)
    light = level * pattern[y.astype(int) % 8, x.astype(int) % 8] * mask
    return gb, light, level, pattern, region, mask


def _filtered(gb, light, mode):
    out = denoise.denoise(mi.Color3f(*np.repeat(light.reshape(1, -1), 3, 0).astype(np.float32)), gb, mode=mode)
    return np.asarray(out)[0].reshape(H, W)


@pytest.mark.parametrize("mode", denoise.MODES)
def test_denoiser_removes_the_pattern_and_keeps_edges(mode):
    gb, light, level, pattern, region, mask = _scene()
    out = _filtered(gb, light, mode)
    # Interior (5 pixels from any edge, the border and the masked pixel): exactly the level.
    yy, xx = np.mgrid[0:H, 0:W]
    far_from_edges = (np.abs(xx - SPLIT + 0.5) > 5) & (np.abs(yy - FLOOR + 0.5) > 5) & (xx >= 5) & (xx < W - 5) \
        & (yy >= 5) & (yy < H - 5) & ((np.abs(yy - 2) > 5) | (np.abs(xx - 40) > 5))
    assert far_from_edges.sum() > 200
    np.testing.assert_allclose(out[far_from_edges], level[far_from_edges], rtol=1e-5)
    assert np.std(light[far_from_edges] / level[far_from_edges]) > 0.3  # there was a pattern to remove
    # No leak: every pixel stays within its own surface's values.
    for name, value in LEVEL.items():
        own = (region == name) & mask
        assert np.all(out[own] >= value * pattern.min() * (1 - 1e-5))
        assert np.all(out[own] <= value * pattern.max() * (1 + 1e-5)), name
    assert np.all(out[~mask] == 0)


def test_a_filter_without_edge_stopping_leaks(monkeypatch):
    """Negative control: with every pair weight 1 (a plain tent filter) the leak check fails."""
    monkeypatch.setattr(denoise, "pair_weight", lambda gb, po, j, valid: dr.select(valid, 1.0, 0.0))
    gb, light, level, pattern, region, mask = _scene()
    out = _filtered(gb, light, "separable")
    near = (region == "near") & mask
    assert np.any(out[near] > LEVEL["near"] * pattern.max() * (1 + 1e-5))
