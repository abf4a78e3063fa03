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
    monkeypatch.setattr(denoise, "pair_weight",
                        lambda normal, *_, valid=True: dr.select(valid & (normal.x == normal.x), 1.0, 0.0))
    gb, light, level, pattern, region, mask = _scene()
    out = _filtered(gb, light, "separable")
    near = (region == "near") & mask
    assert np.any(out[near] > LEVEL["near"] * pattern.max() * (1 + 1e-5))


def _pair_weights(gb, dx, dy):
    """numpy: the documented edge weight between each pixel and its (dx, dy) neighbour (0 at the border)."""
    n = np.asarray(gb.normal, np.float64).T.reshape(H, W, 3)
    p = np.asarray(gb.position, np.float64).T.reshape(H, W, 3)
    depth = np.asarray(gb.depth, np.float64).reshape(H, W)
    e = np.zeros((H, W))
    nb, pb = n[dy:, dx:], p[dy:, dx:]
    na, pa, da = n[:H - dy, :W - dx], p[:H - dy, :W - dx], depth[:H - dy, :W - dx]
    c = np.maximum(np.sum(na * nb, -1), 0.0) ** denoise.NORMAL_POWER
    plane = np.sum(nb * (pa - pb), -1) / (denoise.PLANE_TOLERANCE * np.maximum(da, 1e-6))
    e[:H - dy, :W - dx] = c * np.exp(-plane ** 2)
    return e


def _path_filter(light, e, size=8):
    """numpy, one row at a time: tap d away weighs tent(d) x the product of the d pair weights on its path."""
    half, out = size // 2, np.zeros_like(light)
    for y in range(light.shape[0]):
        for x in range(light.shape[1]):
            acc, wsum = light[y, x], 1.0
            for sign in (1, -1):
                run = 1.0
                for d in range(1, half + 1):
                    q = x + sign * d
                    if not 0 <= q < light.shape[1]:
                        break
                    run *= e[y, min(q, q - sign)]
                    wt = (0.5 if d == half else 1.0) * run
                    acc, wsum = acc + wt * light[y, q], wsum + wt
            out[y, x] = acc / wsum
    return out


def test_separable_filter_equals_a_direct_implementation_of_its_definition():
    """The fused kernels compute exactly the documented filter: x pass with path weights, then y."""
    gb, _, _, _, _, mask = _scene()
    light = np.random.default_rng(5).uniform(0.0, 2.0, (H, W)) * mask
    x_pass = _path_filter(light, _pair_weights(gb, 1, 0))
    want = _path_filter(x_pass.T, _pair_weights(gb, 0, 1).T).T * mask
    np.testing.assert_allclose(_filtered(gb, light, "separable"), want, rtol=2e-5, atol=1e-6)


def test_shifted_views_and_slack_equal_numpy_slices():
    """``shifted`` is x[start : start + width] (floats, booleans, vectors), ``with_slack`` pads with
    zero / False lanes or narrows the slack an array already has; bounds are checked."""
    from slc.backend import shifted, with_slack
    a = np.arange(20, dtype=np.float32) * 1.5
    x, b = mi.Float(a), mi.Bool(a % 3 == 0)
    np.testing.assert_array_equal(np.asarray(shifted(x, 3, 9)), a[3:12])
    np.testing.assert_array_equal(np.asarray(shifted(b, 5, 10)), (a % 3 == 0)[5:15])
    v = shifted(mi.Point3f(x, 2 * x, -x), 17, 3)
    np.testing.assert_array_equal(np.asarray(v), np.stack([a, 2 * a, -a])[:, 17:20])
    padded = np.asarray(with_slack(x, 4))
    np.testing.assert_array_equal(padded, np.concatenate([np.zeros(4), a, np.zeros(4)]))
    np.testing.assert_array_equal(np.asarray(with_slack(with_slack(x, 4), 1, 4)), padded[3:-3])
    np.testing.assert_array_equal(np.asarray(with_slack(with_slack(x, 1), 6, 1)),
                                  np.concatenate([np.zeros(6), a, np.zeros(6)]))
    assert not np.any(np.asarray(with_slack(b, 2))[[0, 1, -2, -1]])
    with pytest.raises(IndexError):
        shifted(x, 15, 6)


def test_gbuffer_rendered_with_slack_filters_as_without():
    """A G-buffer rendered with the denoiser's slack (its fields views of the padded arrays) has the
    same pixels as one without, and the filter over views of it equals the filter over padded copies."""
    from slc.backend import with_slack
    from slc.scenes import load
    scene = load("vpl-room", (72, 40))
    pad = denoise.slack(72)
    plain, padded = gbuffer.render_gbuffer(scene), gbuffer.render_gbuffer(scene, pad)
    for name in ("position", "normal", "albedo", "depth", "mask"):
        np.testing.assert_array_equal(np.asarray(getattr(padded, name)), np.asarray(getattr(plain, name)))
    assert not np.any(np.asarray(padded.padded[3])[:pad]) and not np.any(np.asarray(padded.padded[3])[-pad:])
    rng = np.random.default_rng(3)
    light = mi.Color3f(*(rng.uniform(0, 1, (3, 72 * 40)).astype(np.float32)))
    a = np.asarray(denoise.denoise(light, plain))
    b = np.asarray(denoise.denoise(with_slack(light, pad), padded))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError):
        denoise.denoise(light, padded)
