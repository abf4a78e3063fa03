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
    off, cnt = np.asarray(lists.offset), np.asarray(lists.count)
    idx = np.arange(len(lights)) if lists.index is None else np.asarray(lists.index)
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
    return np.sort(pix[hit] * len(lights) + light[hit])


@pytest.mark.parametrize("interleaved", [True, False])
@pytest.mark.parametrize("method", ["slc", "clamp"])
def test_culled_lists_have_brute_force_survivors(setup, interleaved, method):
    scene, v, gb = setup
    il = interleave.make(gb.width, gb.height, 8 if interleaved else 1)
    settings = pipeline.Settings(vpls=1024)
    start, count, lights = pipeline.frame_lights(v, il, settings, method, 3, clamp_scale=2.0)
    pos, nrm, mask, depth = (interleave.reorder(a, il) for a in (gb.position, gb.normal, gb.mask, gb.depth))

    flat = tiles.tiles(il, 4)
    brute = tiles.every_light(flat, start, count)
    expected = _survivors(brute, flat.pixel_bin, pos, nrm, mask, lights)
    assert len(expected) > 0
    acc0, n0, visited0 = shade.shade(pos, nrm, mask, flat.pixel_bin, brute, lights, float(il.phases), 0.05)
    for bins in (tiles.tiles(il, 4), tiles.tiles(il, 3), tiles.tiles(il, 2, (2, 2)),
                 tiles.clusters(il, depth, mask, 4, 8), tiles.clusters(il, depth, mask, 4, 8, (2,))):
        lists = tiles.cull(tiles.bounds(bins, pos, mask), lights, start, count)
        got = _survivors(lists, bins.pixel_bin, pos, nrm, mask, lights)
        assert np.array_equal(got, expected)
        acc, n, visited = shade.shade(pos, nrm, mask, bins.pixel_bin, lists, lights, float(il.phases), 0.05)
        assert np.array_equal(np.asarray(n), np.asarray(n0))
        assert np.array_equal(np.asarray(acc), np.asarray(acc0))
        assert np.all(np.asarray(visited) >= np.asarray(n))
        assert np.asarray(visited).sum() < np.asarray(visited0).sum()  # the lists really are culled


def _box(index, points, count):
    """numpy's per-index min / max of ``points`` (float32; empty indices get lo = inf > hi = -inf)."""
    lo, hi = np.full((count, 3), np.inf, np.float32), np.full((count, 3), -np.inf, np.float32)
    np.minimum.at(lo, index, points)
    np.maximum.at(hi, index, points)
    return lo, hi


def test_bounds_are_each_bins_box(setup):
    """Tile and cluster boxes, and the boxes of every level above them, equal numpy's min / max over
    the bin's covered pixels (a parent's: over its children's boxes) bit for bit."""
    _, _, gb = setup
    il = interleave.make(gb.width, gb.height, 8)
    pos, mask, depth = (interleave.reorder(a, il) for a in (gb.position, gb.mask, gb.depth))
    p, m = np.stack([np.asarray(c) for c in pos], 1), np.asarray(mask)
    for bins in (tiles.tiles(il, 4), tiles.tiles(il, 2, (2, 2)), tiles.clusters(il, depth, mask, 4, 8),
                 tiles.clusters(il, depth, mask, 4, 8, (2,))):
        tiles.bounds(bins, pos, mask)
        lo, hi = _box(np.asarray(bins.pixel_bin)[m], p[m], bins.count)
        assert np.any(lo[:, 0] <= hi[:, 0]) and np.any(lo[:, 0] > hi[:, 0])  # covered and empty bins
        b = bins
        while True:
            for got, want in ((b.lo, lo), (b.hi, hi)):
                assert np.array_equal(np.stack([np.asarray(c) for c in got], 1), want)
            if b.coarse is None:
                break
            parent = np.arange(b.count) // b.fanout  # a coarse box holds its bins' boxes
            lo, hi = _box(parent, lo, b.coarse.count)[0], _box(parent, hi, b.coarse.count)[1]
            b = b.coarse


def test_box_test_is_conservative_and_drops_a_vpl_from_its_own_flat_surface():
    """``tiles.overlaps`` holds for every box that holds a point the per-pixel test reaches (random
    lights, boxes and points, many of them grazing), and it drops a VPL lying on a flat floor from
    the floor's boxes beside it (the emission lobe's cut-off), while a box above the floor keeps it."""
    rng = np.random.default_rng(4)
    n = 200_000
    center = rng.uniform(-1, 1, (n, 3))
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    lo = rng.uniform(-1, 1, (n, 3))
    hi = lo + rng.uniform(0, 0.5, (n, 3)) * (rng.random((n, 1)) < 0.7)  # 30 %: flat in every axis
    t = rng.random((n, 3))
    x = lo + t * (hi - lo)
    # Many grazing points: on the light's tangent plane (ties decided by rounding), or just inside
    # or outside the emission lobe's cut-off.
    kind = rng.integers(0, 3, n)
    d = x - center
    d -= np.sum(d * normal, 1, keepdims=True) * normal  # in the tangent plane
    cos = rsm.MIN_EMISSION_COS * (1 + rng.uniform(-1e-3, 1e-3, n)) * (kind > 0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True) * np.sqrt(1 - cos ** 2)[:, None] + cos[:, None] * normal
    x[kind < 2] = (center + d * rng.uniform(0.01, 1.5, (n, 1)))[kind < 2]
    lo, hi = np.minimum(lo, x), np.maximum(hi, x)
    radius = rng.uniform(0, 2, n)
    f = lambda a: mi.Point3f(*a.astype(np.float32).T)  # noqa: E731
    nx = mi.Vector3f(*(center - x).astype(np.float32).T)  # the point faces the light
    hit, *_ = shade.reaches(f(x), nx, f(center), mi.Vector3f(*normal.astype(np.float32).T), mi.Float(radius.astype(np.float32)))
    ok = tiles.overlaps(f(center), mi.Vector3f(*normal.astype(np.float32).T), mi.Float(radius.astype(np.float32)), f(lo), f(hi))
    hit, ok = np.asarray(hit), np.asarray(ok)
    assert hit.sum() > 10_000
    assert not np.any(hit & ~ok), f"{np.sum(hit & ~ok)} boxes dropped a light that reaches one of their points"

    up = mi.Vector3f(0, 1, 0)
    floor = tiles.overlaps(mi.Point3f(0, 0, 0), up, mi.Float(10.0), mi.Point3f(0.5, 0, -0.2), mi.Point3f(0.9, 0, 0.2))
    above = tiles.overlaps(mi.Point3f(0, 0, 0), up, mi.Float(10.0), mi.Point3f(0.5, 0, -0.2), mi.Point3f(0.9, 0.01, 0.2))
    assert not floor[0] and above[0]
