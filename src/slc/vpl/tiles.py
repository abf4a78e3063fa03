"""Light culling for deferred shading: per-bin light lists, built in Dr.Jit [Olsson11, Harada12, Olsson12].

A *bin* is a group of pixels of one sub-image that share one light list: a screen tile (tiled
culling) or a tile cut into view-space depth slices (clustered culling). Each bin's bounds are
the axis-aligned box of its G-buffer positions, so empty space between foreground and background
does not enlarge it. A light goes into a bin's list when its range sphere overlaps the box and the
box is not entirely behind the light's emitting hemisphere (a VPL emits a cosine lobe).

The lists are built like on a GPU, in two data-parallel passes over (bin, chunk of candidates)
lanes: count the overlaps, exclusive prefix sum for the offsets, then write the light indices
(stream compaction). Two levels: coarse bins (COARSE x COARSE tiles, or for clusters their tile)
first test every light of their subset, then each bin tests only its coarse bin's list, so a light
far from a region costs one test per coarse bin rather than one per bin. Random ranges change every
frame, so the lists are rebuilt every frame. Culling is conservative (a margin on the tests, and
tests that are monotone in the box, so a light that meets a bin meets its coarse bin); the
per-pixel test in shading decides survival exactly.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi

#: Relative margin that keeps box tests conservative w.r.t. the per-pixel float test.
MARGIN = 1e-4


#: Tiles per coarse tile along each axis (the first culling level).
COARSE = 4
#: Candidates one culling lane tests (more: fewer lanes, less parallelism).
CHUNK = 128


@dataclass
class Bins:
    pixel_bin: mi.UInt32   # per reordered pixel
    subset: mi.UInt32      # per bin: the light subset of its sub-image
    count: int
    lo: mi.Point3f = None  # per bin bounds (set by bounds())
    hi: mi.Point3f = None
    parent: mi.UInt32 = None   # per bin: its coarse bin (None: a single level)
    coarse: "Bins" = None


@dataclass
class LightLists:
    offset: mi.UInt32      # per bin: first entry in ``index``
    count: mi.UInt32       # per bin: number of entries
    index: mi.UInt32       # concatenated light indices


def _tile_ids(il, tile):
    tx, ty = -(-il.sub_width // tile), -(-il.sub_height // tile)
    ids = (il.phase * ty + il.sub_y // tile) * tx + il.sub_x // tile
    return ids, tx, ty


def _coarse(il, tile):
    """Coarse bins of COARSE x COARSE tiles and each tile's coarse bin (bounds come from the tiles)."""
    _, tx, ty = _tile_ids(il, tile)
    ctx, cty = -(-tx // COARSE), -(-ty // COARSE)
    phase, by, bx = np.unravel_index(np.arange(il.phases * ty * tx), (il.phases, ty, tx))
    parent = (phase * cty + by // COARSE) * ctx + bx // COARSE
    subset = np.repeat(np.arange(il.phases), ctx * cty)
    return mi.UInt32(parent.astype(np.uint32)), Bins(None, mi.UInt32(subset.astype(np.uint32)), len(subset))


def tiles(il, tile=16):
    """Screen tiles of ``tile`` x ``tile`` pixels in each sub-image (pixels of one subset)."""
    ids, tx, ty = _tile_ids(il, tile)
    subset = np.repeat(np.arange(il.phases), tx * ty)
    parent, coarse = _coarse(il, tile)
    return Bins(mi.UInt32(ids.astype(np.uint32)), mi.UInt32(subset.astype(np.uint32)), len(subset),
                parent=parent, coarse=coarse)


def clusters(il, depth, mask, tile=32, slices=16):
    """Tiles cut into ``slices`` view-space depth slices, exponentially spaced between the nearest
    and farthest visible depth (equal relative thickness, like [Olsson12]); a cluster's coarse bin
    is its tile."""
    ids, tx, ty = _tile_ids(il, tile)
    z = dr.select(mask, depth, dr.nan)
    near = dr.maximum(dr.min(dr.select(mask, depth, dr.inf)), 1e-6)
    far = dr.maximum(dr.max(dr.select(mask, depth, 0.0)), near * (1 + 1e-6))
    s = dr.floor(dr.log(z / near) / dr.log(far / near) * slices)
    s = mi.UInt32(dr.clip(dr.select(mask, s, 0.0), 0, slices - 1))
    tile_subset = np.repeat(np.arange(il.phases), tx * ty)
    coarse = Bins(None, mi.UInt32(tile_subset.astype(np.uint32)), len(tile_subset))
    parent = np.repeat(np.arange(len(tile_subset)), slices)
    return Bins(mi.UInt32(ids.astype(np.uint32)) * slices + s, mi.UInt32(np.repeat(tile_subset, slices).astype(np.uint32)),
                len(tile_subset) * slices, parent=mi.UInt32(parent.astype(np.uint32)), coarse=coarse)


def bounds(bins, position, mask):
    """Axis-aligned box of the covered pixels of every bin (empty bins get lo > hi), and of every
    coarse bin (the box of its bins' boxes)."""
    lo = [dr.full(mi.Float, math.inf, bins.count) for _ in range(3)]
    hi = [dr.full(mi.Float, -math.inf, bins.count) for _ in range(3)]
    for k in range(3):
        dr.scatter_reduce(dr.ReduceOp.Min, lo[k], position[k], bins.pixel_bin, mask)
        dr.scatter_reduce(dr.ReduceOp.Max, hi[k], position[k], bins.pixel_bin, mask)
    bins.lo, bins.hi = mi.Point3f(*lo), mi.Point3f(*hi)
    dr.eval(bins.lo, bins.hi)
    if bins.coarse is not None:
        c = bins.coarse
        clo = [dr.full(mi.Float, math.inf, c.count) for _ in range(3)]
        chi = [dr.full(mi.Float, -math.inf, c.count) for _ in range(3)]
        for k in range(3):
            dr.scatter_reduce(dr.ReduceOp.Min, clo[k], bins.lo[k], bins.parent)
            dr.scatter_reduce(dr.ReduceOp.Max, chi[k], bins.hi[k], bins.parent)
        c.lo, c.hi = mi.Point3f(*clo), mi.Point3f(*chi)
        dr.eval(c.lo, c.hi)
    return bins


def overlaps(center, normal, radius, lo, hi):
    """Sphere (center, radius) meets box [lo, hi], and part of the box is in front of the light."""
    q = dr.maximum(dr.maximum(lo - center, center - hi), 0.0)
    near = dr.squared_norm(q) <= radius * radius * (1.0 + MARGIN)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    support = dr.dot(normal, mid - center) + dr.dot(dr.abs(normal), half)
    front = support >= -MARGIN * dr.norm(dr.abs(mid - center) + half)  # grows with the box: monotone
    return near & front & (lo.x <= hi.x)


def _scan(lights, candidates, start, end, lo, hi, out=None, base=None):
    """Loop over candidates[start, end) of each lane: count overlaps, or write them at base + k."""
    def body(k, n):
        i = dr.gather(mi.UInt32, candidates, k)
        hit = overlaps(dr.gather(mi.Point3f, lights.position, i), dr.gather(mi.Vector3f, lights.normal, i),
                       dr.gather(mi.Float, lights.range, i), lo, hi)
        if out is not None:
            dr.scatter(out, i, base + n, hit)
        return k + 1, n + dr.select(hit, 1, 0)
    _, n = dr.while_loop((mi.UInt32(start), mi.UInt32(0)), lambda k, n: k < end, body)
    return n


def _lists(bins, lights, cand, chunk):
    """Per-bin lists of the candidates (``cand``: LightLists per bin) whose range meets the bin.

    Lane (c, b) scans chunk c of bin b's candidates. Lanes go chunk-major, so neighbouring SIMD
    lanes are neighbouring bins, which share most candidates and loop as long; the counts are
    then put bin-major for the prefix sum, so each bin's entries are contiguous."""
    nb = bins.count
    nc = max(1, -(-int(dr.max(cand.count)[0]) // chunk)) if nb else 1
    lane = dr.arange(mi.UInt32, nb * nc)
    c, b = lane // nb, lane % nb
    first = dr.gather(mi.UInt32, cand.offset, b)
    start = first + c * chunk
    end = dr.minimum(start + chunk, first + dr.gather(mi.UInt32, cand.count, b))
    lo, hi = dr.gather(mi.Point3f, bins.lo, b), dr.gather(mi.Point3f, bins.hi, b)
    end = dr.select((lo.x <= hi.x) & (start < end), end, start)  # empty bins and chunks: no loop
    n = _scan(lights, cand.index, start, end, lo, hi)
    bin_major = (lane % nc) * nb + lane // nc  # lane (b, c) of the bin-major order -> its chunk-major lane
    n_bm = dr.gather(mi.UInt32, n, bin_major)
    base_bm = dr.prefix_sum(n_bm)  # exclusive
    dr.eval(n_bm, base_bm)
    total = int(dr.sum(n_bm)[0]) if len(n_bm) else 0
    index = dr.zeros(mi.UInt32, max(total, 1))
    base = dr.zeros(mi.UInt32, nb * nc)
    dr.scatter(base, base_bm, bin_major)
    _scan(lights, cand.index, start, end, lo, hi, index, base)
    first_lane = dr.arange(mi.UInt32, nb) * nc
    lists = LightLists(dr.gather(mi.UInt32, base_bm, first_lane), dr.block_sum(n_bm, nc), index)
    dr.eval(lists.offset, lists.count, lists.index)
    return lists


def cull(bins, lights, subset_start, subset_count, chunk=CHUNK):
    """Per-bin light lists of the lights (of the bin's subset) whose range overlaps the bin:
    first for the coarse bins from every light of their subset, then for the bins from their
    coarse bin's list (or, with one level, from the subset)."""
    top = bins.coarse if bins.coarse is not None else bins
    lists = _lists(top, lights, every_light(top, subset_start, subset_count), chunk)
    if bins.coarse is None:
        return lists
    return _lists(bins, lights, LightLists(dr.gather(mi.UInt32, lists.offset, bins.parent),
                                           dr.gather(mi.UInt32, lists.count, bins.parent), lists.index), chunk)


def every_light(bins, subset_start, subset_count):
    """No culling: every bin lists all lights of its subset (method ``none``, and brute force)."""
    sub = bins.subset
    lists = LightLists(dr.gather(mi.UInt32, mi.UInt32(subset_start), sub),
                       dr.gather(mi.UInt32, mi.UInt32(subset_count), sub),
                       dr.arange(mi.UInt32, max(int(np.sum(subset_count)), 1)))
    dr.eval(lists.offset, lists.count)
    return lists
