"""Tiled and clustered culling give exactly the survivors of brute force, and the same shading.

Brute force tests every VPL of a pixel's subset; culled lists only the VPLs whose range meets the
pixel's bin. The survivor sets (pixel, light) after the per-pixel test must be identical, and as
lists keep the lights in index order, the shaded sums must be bit-identical too.
"""
import numpy as np
import pytest

from slc.backend import dr, mi
from slc.scenes import vpl_room
from slc.vpl import gbuffer, interleave, pipeline, rsm, shade, tiles


@pytest.fixture(scope="module")
def setup():
    scene = mi.load_dict(vpl_room.scene((64, 40)))
    spot = rsm.Spot.from_scene(scene)
    return scene, rsm.render_rsm(scene, spot, 32), gbuffer.render_gbuffer(scene)


def _survivors(lists, pixel_bin, pos, nrm, mask, lights):
    """Every (pixel, light) pair that the shader would evaluate, as sorted pixel * N + light."""
    off, cnt, idx = (np.asarray(a) for a in (lists.offset, lists.count, lists.index))
    pb = np.asarray(pixel_bin)
    m = np.asarray(mask)
    n = np.where(m, cnt[pb], 0).astype(np.int64)
    pix = np.repeat(np.arange(len(pb)), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    light = idx[off[pb][pix] + k]
    pi, li = mi.UInt32(pix.astype(np.uint32)), mi.UInt32(light.astype(np.uint32))
    lp, ln, radius, _ = lights.at(li)
    hit, *_ = shade.reaches(dr.gather(mi.Point3f, pos, pi), dr.gather(mi.Vector3f, nrm, pi), lp, ln, radius)
    hit = np.asarray(hit)
    return np.sort(pix[hit] * dr.width(lights.flux) + light[hit])


@pytest.mark.parametrize("interleaved", [True, False])
@pytest.mark.parametrize("method", ["slc", "clamp"])
def test_culled_lists_have_brute_force_survivors(setup, interleaved, method):
    scene, v, gb = setup
    il = interleave.make(gb.width, gb.height, 8 if interleaved else 1)
    settings = pipeline.Settings(vpls=1024)
    order, start, count = interleave.light_subsets(v.texel, il)
    r_t = pipeline.threshold_ranges(v, settings)
    rng, wt = pipeline.light_ranges(method, r_t, pipeline.frame_xi(v, settings, 3), clamp_scale=2.0)
    lights = shade.LightArrays.from_numpy(v.position[order], v.normal[order], v.flux[order], rng[order], wt[order])
    pos, nrm, mask, depth = (interleave.reorder(a, il) for a in (gb.position, gb.normal, gb.mask, gb.depth))

    flat = tiles.tiles(il, 4)
    brute = tiles.every_light(flat, start, count)
    expected = _survivors(brute, flat.pixel_bin, pos, nrm, mask, lights)
    assert len(expected) > 0
    acc0, n0, visited0 = shade.shade(pos, nrm, mask, flat.pixel_bin, brute, lights, float(il.phases), 0.05)
    for bins in (tiles.tiles(il, 4), tiles.tiles(il, 3), tiles.clusters(il, depth, mask, 4, 8)):
        lists = tiles.cull(tiles.bounds(bins, pos, mask), lights, start, count)
        got = _survivors(lists, bins.pixel_bin, pos, nrm, mask, lights)
        assert np.array_equal(got, expected)
        acc, n, visited = shade.shade(pos, nrm, mask, bins.pixel_bin, lists, lights, float(il.phases), 0.05)
        assert np.array_equal(np.asarray(n), np.asarray(n0))
        assert np.array_equal(np.asarray(acc), np.asarray(acc0))
        assert np.all(np.asarray(visited) >= np.asarray(n))
        assert np.asarray(visited).sum() < np.asarray(visited0).sum()  # the lists really are culled
