"""8 x 8 interleaving: the reorder is a permutation whose tiles hold one phase each, and
reorder / reorder-back round-trips exactly; VPL subsets partition the lights by RSM phase."""
import numpy as np
import pytest

from slc.backend import mi
from slc.vpl import interleave


@pytest.mark.parametrize("w,h,size", [(64, 40, 8), (37, 23, 8), (16, 16, 1), (5, 3, 8)])
def test_reorder_round_trip_is_exact(w, h, size):
    il = interleave.make(w, h, size)
    order = np.asarray(il.order)
    assert np.array_equal(np.sort(order), np.arange(w * h))
    rng = np.random.default_rng(w * h)
    data = rng.standard_normal((3, w * h)).astype(np.float32)
    x = mi.Color3f(*data)
    moved = interleave.reorder(x, il)
    back = interleave.reorder_back(moved, il)
    assert np.array_equal(np.asarray(back), data)
    # Moved values sit in (sub-image pixel, phase) order, and each one's phase matches.
    y, xx = np.divmod(order, w)
    assert np.array_equal(il.phase, (y % size) * size + xx % size)
    assert np.all(np.diff((il.sub_y * w + il.sub_x) * size * size + il.phase) >= 0)
    assert np.array_equal(np.asarray(moved)[0], data[0][order])


def test_reorder_all_equals_each_array_gathered():
    """Packed records change nothing: position, mask, normal and depth reordered together are
    bit for bit numpy's gather of each array (large values, and a Bool mask carried as 0 / 1)."""
    w, h = 37, 23
    il = interleave.make(w, h, 8, 8)
    rng = np.random.default_rng(3)
    p, n = (rng.standard_normal((3, w * h)).astype(np.float32) * 1e30 for _ in range(2))
    depth, mask = rng.random(w * h).astype(np.float32), rng.random(w * h) < 0.7
    got = interleave.reorder_all((mi.Point3f(*p), mi.Bool(mask), mi.Vector3f(*n), mi.Float(depth)), il)
    order = np.asarray(il.order)
    for g, want in zip(got, (p[:, order], mask[order], n[:, order], depth[order])):
        assert np.array_equal(np.asarray(g), want)


def test_light_subsets_partition_by_rsm_phase():
    il = interleave.make(32, 32, 8)
    texel = np.stack(np.divmod(np.arange(40 * 40), 40)[::-1], 1)[::3]  # a sparse RSM (some texels dropped)
    order, start, count = interleave.light_subsets(texel, il)
    assert np.array_equal(np.sort(order), np.arange(len(texel)))
    assert count.sum() == len(texel) and np.all(start[1:] == start[:-1] + count[:-1])
    phase = (texel[:, 1] % 8) * 8 + texel[:, 0] % 8
    for s in range(64):
        assert np.all(phase[order[start[s]:start[s] + count[s]]] == s)


def test_the_rsm_emits_vpls_in_subset_order():
    """``rsm.render_rsm`` enumerates texels by subset, so a frame skips the sort; ``by_subset`` of a
    shuffled copy groups it again (the same VPLs per subset)."""
    from slc.scenes import vpl_room
    from slc.vpl import rsm
    scene = mi.load_dict(vpl_room.scene((32, 20)))
    il = interleave.make(32, 20, 8)
    for res in (32, 36):  # 36: partial 8 x 8 blocks of the RSM
        v = rsm.render_rsm(scene, rsm.Spot.from_scene(scene), res)
        order, start, count = interleave.light_subsets(v.texel, il)
        assert order is None and len(v) > 64 * 4
        shuffled = v.subset(np.random.default_rng(res).permutation(len(v)))
        back, start2, count2 = interleave.by_subset(shuffled, il)
        assert interleave.light_subsets(back.texel, il)[0] is None
        assert np.array_equal(start, start2) and np.array_equal(count, count2)
        key = lambda u: np.sort(u.texel[:, 1] * res + u.texel[:, 0])
        assert np.array_equal(key(back), key(v))


@pytest.mark.parametrize("w,h,block", [(64, 40, 4), (37, 23, 3)])
def test_blocks_of_a_sub_image_are_contiguous(w, h, block):
    """With ``block``, the pixels of each block x block block of a sub-image (one culling tile)
    are consecutive in the reordered layout, so neighbouring lanes share a light list."""
    il = interleave.make(w, h, 8, block)
    assert np.array_equal(np.sort(np.asarray(il.order)), np.arange(w * h))
    key = ((il.sub_y // block) * 10_000 + il.sub_x // block) * 100 + il.phase
    starts = np.flatnonzero(np.diff(key)) + 1
    assert len(np.unique(key)) == len(starts) + 1  # each block is one run
    assert np.all(np.diff(key) >= 0)  # the 64 phases' blocks of one screen region are consecutive


def test_reorder_back_writes_the_slack_as_zeros():
    """With ``pad``, reorder_back writes the image between ``pad`` zero lanes on each side (what the
    denoiser reads around the image), the image itself as without."""
    w, h, pad = 37, 23, 45
    data = np.random.default_rng(2).uniform(1.0, 2.0, (3, w * h)).astype(np.float32)
    il = interleave.make(w, h, 8, 4, pad)
    back = np.asarray(interleave.reorder_back(interleave.reorder(mi.Color3f(*data), il), il))
    assert back.shape == (3, w * h + 2 * pad)
    assert np.array_equal(back[:, pad:-pad], data)
    assert not np.any(back[:, :pad]) and not np.any(back[:, -pad:])
