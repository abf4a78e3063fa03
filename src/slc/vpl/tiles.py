"""Light culling for deferred shading: per-bin light lists, built in Dr.Jit [Olsson11, Harada12, Olsson12].

A *bin* is a group of pixels of one sub-image that share one light list: a screen tile (tiled
culling) or a tile cut into view-space depth slices (clustered culling). Each bin's bounds are
the axis-aligned box of its G-buffer positions, so empty space between foreground and background
does not enlarge it. A light goes into a bin's list when its range sphere overlaps the box and the
box is not entirely behind the light's emitting hemisphere (a VPL emits a cosine lobe).

The lists are built like on a GPU, in two data-parallel passes over (bin, chunk of lights) lanes:
count the overlaps, exclusive prefix sum for the offsets, then write the light indices (stream
compaction). Random ranges change every frame, so the lists are rebuilt every frame. Culling is
conservative (a margin on the tests); the per-pixel test in shading decides survival exactly.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi

#: Relative margin that keeps box tests conservative w.r.t. the per-pixel float test.
MARGIN = 1e-4


@dataclass
class Bins:
    pixel_bin: mi.UInt32   # per reordered pixel
    subset: mi.UInt32      # per bin: the light subset of its sub-image
    count: int
    lo: mi.Point3f = None  # per bin bounds (set by bounds())
    hi: mi.Point3f = None


@dataclass
class LightLists:
    offset: mi.UInt32      # per bin: first entry in ``index``
    count: mi.UInt32       # per bin: number of entries
    index: mi.UInt32       # concatenated light indices


def _tile_ids(il, tile):
    tx, ty = -(-il.sub_width // tile), -(-il.sub_height // tile)
    ids = (il.phase * ty + il.sub_y // tile) * tx + il.sub_x // tile
    return ids, tx * ty


def tiles(il, tile=16):
    """Screen tiles of ``tile`` x ``tile`` pixels in each sub-image (pixels of one subset)."""
    ids, per_sub = _tile_ids(il, tile)
    subset = np.repeat(np.arange(il.phases), per_sub)
    return Bins(mi.UInt32(ids.astype(np.uint32)), mi.UInt32(subset.astype(np.uint32)), il.phases * per_sub)


def clusters(il, depth, mask, tile=32, slices=16):
    """Tiles cut into ``slices`` view-space depth slices, exponentially spaced between the nearest
    and farthest visible depth (equal relative thickness, like [Olsson12])."""
    ids, per_sub = _tile_ids(il, tile)
    z = dr.select(mask, depth, dr.nan)
    near = dr.maximum(dr.min(dr.select(mask, depth, dr.inf)), 1e-6)
    far = dr.maximum(dr.max(dr.select(mask, depth, 0.0)), near * (1 + 1e-6))
    s = dr.floor(dr.log(z / near) / dr.log(far / near) * slices)
    s = mi.UInt32(dr.clip(dr.select(mask, s, 0.0), 0, slices - 1))
    subset = np.repeat(np.arange(il.phases), per_sub * slices)
    return Bins(mi.UInt32(ids.astype(np.uint32)) * slices + s, mi.UInt32(subset.astype(np.uint32)),
                il.phases * per_sub * slices)


def bounds(bins, position, mask):
    """Axis-aligned box of the covered pixels of every bin (empty bins get lo > hi)."""
    lo = [dr.full(mi.Float, math.inf, bins.count) for _ in range(3)]
    hi = [dr.full(mi.Float, -math.inf, bins.count) for _ in range(3)]
    for k in range(3):
        dr.scatter_reduce(dr.ReduceOp.Min, lo[k], position[k], bins.pixel_bin, mask)
        dr.scatter_reduce(dr.ReduceOp.Max, hi[k], position[k], bins.pixel_bin, mask)
    bins.lo, bins.hi = mi.Point3f(*lo), mi.Point3f(*hi)
    dr.eval(bins.lo, bins.hi)
    return bins


def overlaps(center, normal, radius, lo, hi):
    """Sphere (center, radius) meets box [lo, hi], and part of the box is in front of the light."""
    q = dr.maximum(dr.maximum(lo - center, center - hi), 0.0)
    near = dr.squared_norm(q) <= radius * radius * (1.0 + MARGIN)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    support = dr.dot(normal, mid - center) + dr.dot(dr.abs(normal), half)
    front = support >= -MARGIN * (dr.norm(half) + dr.norm(mid - center))
    return near & front & (lo.x <= hi.x)


def _scan(lights, start, end, lo, hi, out=None, base=None):
    """Loop over lights [start, end) of each lane: count overlaps, or write them at base + k."""
    def body(i, n):
        hit = overlaps(dr.gather(mi.Point3f, lights.position, i), dr.gather(mi.Vector3f, lights.normal, i),
                       dr.gather(mi.Float, lights.range, i), lo, hi)
        if out is not None:
            dr.scatter(out, i, base + n, hit)
        return i + 1, n + dr.select(hit, 1, 0)
    _, n = dr.while_loop((mi.UInt32(start), mi.UInt32(0)), lambda i, n: i < end, body)
    return n


def cull(bins, lights, subset_start, subset_count, chunk=32):
    """Per-bin light lists of the lights (of the bin's subset) whose range overlaps the bin."""
    nc = max(1, -(-int(np.max(subset_count)) // chunk))
    lane = dr.arange(mi.UInt32, bins.count * nc)
    b, c = lane // nc, lane % nc
    sub = dr.gather(mi.UInt32, bins.subset, b)
    first = dr.gather(mi.UInt32, mi.UInt32(subset_start), sub)
    start = first + c * chunk
    end = dr.minimum(start + chunk, first + dr.gather(mi.UInt32, mi.UInt32(subset_count), sub))
    lo, hi = dr.gather(mi.Point3f, bins.lo, b), dr.gather(mi.Point3f, bins.hi, b)
    end = dr.select(lo.x <= hi.x, end, start)  # empty bins: no loop
    n = _scan(lights, start, end, lo, hi)
    base = dr.prefix_sum(n)  # exclusive
    dr.eval(n, base)
    total = int(dr.sum(n)[0]) if len(n) else 0
    index = dr.zeros(mi.UInt32, max(total, 1))
    _scan(lights, start, end, lo, hi, index, base)
    first_lane = dr.arange(mi.UInt32, bins.count) * nc
    lists = LightLists(dr.gather(mi.UInt32, base, first_lane), dr.block_sum(n, nc), index)
    dr.eval(lists.offset, lists.count, lists.index)
    return lists


def every_light(bins, subset_start, subset_count):
    """No culling: every bin lists all lights of its subset (method ``none``, and brute force)."""
    sub = bins.subset
    lists = LightLists(dr.gather(mi.UInt32, mi.UInt32(subset_start), sub),
                       dr.gather(mi.UInt32, mi.UInt32(subset_count), sub),
                       dr.arange(mi.UInt32, max(int(np.sum(subset_count)), 1)))
    dr.eval(lists.offset, lists.count)
    return lists
