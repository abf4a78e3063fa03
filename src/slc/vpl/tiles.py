"""Light culling for deferred shading: per-bin light lists, built in Dr.Jit [Olsson11, Harada12, Olsson12].

A *bin* is a group of pixels of one sub-image that share one light list: a screen tile (tiled
culling) or a tile cut into view-space depth slices (clustered culling). Each bin's bounds are
the axis-aligned box of its G-buffer positions, so empty space between foreground and background
does not enlarge it. A light goes into a bin's list when its range sphere overlaps the box and the
box is not entirely behind the light's emitting hemisphere (a VPL emits a cosine lobe).

The lists are built like on a GPU, data-parallel, one lane per bin and one pass: bin b owns as
many slots as it has candidates, starting at the exclusive prefix sum of the candidate counts (a
list never outgrows its candidates), and writes the candidates that overlap into its slots in
order (stream compaction without a counting pass). Two levels: coarse bins (COARSE x COARSE tiles,
or for clusters their tile) first test every light of their subset, then each bin tests only its
coarse bin's list, so a light far from a region costs one test per coarse bin rather than one per
bin. Random ranges change every frame, so the lists are rebuilt every frame. Culling is
conservative (a margin on the tests, and tests that are monotone in the box, so a light that
meets a bin meets its coarse bin); the per-pixel test in shading decides survival exactly.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi
from slc.vpl.rsm import MIN_EMISSION_COS

#: Relative margin that keeps box tests conservative w.r.t. the per-pixel float test.
MARGIN = 1e-4


#: Tiles per coarse tile along each axis (the first culling level).
COARSE = 4


@dataclass
class Bins:
    pixel_bin: mi.UInt32   # per reordered pixel
    subset: mi.UInt32      # per bin: the light subset of its sub-image
    count: int
    lo: mi.Point3f = None  # per bin bounds (set by bounds())
    hi: mi.Point3f = None
    parent: mi.UInt32 = None   # per bin: its coarse bin (None: a single level)
    coarse: "Bins" = None


#: List entries read per step of a list walk: a bin's list starts at a multiple of STEP, so one
#: packet gather reads STEP light indices (a scalar gather per entry costs several times more on a CPU).
STEP = 4


@dataclass
class LightLists:
    offset: mi.UInt32      # per bin: first entry in ``index`` (a multiple of STEP when index is given)
    count: mi.UInt32       # per bin: number of entries
    index: mi.UInt32 = None  # light indices (each bin's entries contiguous); None: entry k is light k

    def entries(self, k, end):
        """(light, entry < end) for the STEP entries k, k + 1, ... of a walk (k a multiple of STEP
        after a bin's offset): without ``index`` the entries themselves, else one packet gather."""
        if self.index is None:
            return [(k + j, k + j < end) for j in range(STEP)]
        q = dr.gather(mi.Vector4u, self.index, k // STEP)
        return [(q[j], k + j < end) for j in range(STEP)]


def _tile_ids(il, tile):
    """Each reordered pixel's tile number, and how many tile numbers each phase has.

    Tiles are numbered coarse bin by coarse bin, COARSE^2 numbers to a coarse bin (at the
    sub-image's edges some stay empty bins): the bins that test one coarse list then fill whole
    SIMD packets of list building, so a packet loops over that list, not over the longest of
    several (lane work of the finer level in vpl-house: 7.0 M lane-tests in grid order, 2.3 M)."""
    tx, ty = -(-il.sub_width // tile), -(-il.sub_height // tile)
    ctx, cty = -(-tx // COARSE), -(-ty // COARSE)
    bx, by = il.sub_x // tile, il.sub_y // tile
    ids = ((il.phase * cty + by // COARSE) * ctx + bx // COARSE) * COARSE ** 2 + (by % COARSE) * COARSE + bx % COARSE
    return ids, ctx * cty * COARSE ** 2


def tiles(il, tile=16):
    """Screen tiles of ``tile`` x ``tile`` pixels in each sub-image (pixels of one subset), and
    their coarse bins of COARSE x COARSE tiles (bounds come from the tiles)."""
    ids, per_phase = _tile_ids(il, tile)
    n = il.phases * per_phase
    subset = np.repeat(np.arange(il.phases), per_phase)
    coarse = Bins(None, mi.UInt32(subset[::COARSE ** 2].astype(np.uint32)), n // COARSE ** 2)
    return Bins(mi.UInt32(ids.astype(np.uint32)), mi.UInt32(subset.astype(np.uint32)), n,
                parent=mi.UInt32((np.arange(n) // COARSE ** 2).astype(np.uint32)), coarse=coarse)


def clusters(il, depth, mask, tile=32, slices=16):
    """Tiles cut into ``slices`` view-space depth slices, exponentially spaced between the nearest
    and farthest visible depth (equal relative thickness, like [Olsson12]); a cluster's coarse bin
    is its tile."""
    ids, per_phase = _tile_ids(il, tile)
    z = dr.select(mask, depth, dr.nan)
    near = dr.maximum(dr.min(dr.select(mask, depth, dr.inf)), 1e-6)
    far = dr.maximum(dr.max(dr.select(mask, depth, 0.0)), near * (1 + 1e-6))
    s = dr.floor(dr.log(z / near) / dr.log(far / near) * slices)
    s = mi.UInt32(dr.clip(dr.select(mask, s, 0.0), 0, slices - 1))
    tile_subset = np.repeat(np.arange(il.phases), per_phase)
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
    """Sphere (center, radius) meets box [lo, hi], and part of the box is inside the light's
    emission lobe (beyond its grazing cut-off, so a VPL lights no bin of its own flat surface)."""
    q = dr.maximum(dr.maximum(lo - center, center - hi), 0.0)
    q2 = dr.squared_norm(q)
    near = q2 <= radius * radius * (1.0 + MARGIN)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    # The most any box point x gets of normal . (x - center), against the emission lobe's cut-off
    # at the box's nearest point (no point of the box is closer): both grow with the box (monotone).
    support = dr.dot(normal, mid - center) + dr.dot(dr.abs(normal), half)
    front = support >= MIN_EMISSION_COS * (1.0 - MARGIN) * dr.sqrt(q2) - MARGIN * dr.norm(dr.abs(mid - center) + half)
    return near & front & (lo.x <= hi.x)


def _lists(bins, lights, cand):
    """Per-bin lists of the candidates (``cand``: LightLists per bin) whose range meets the bin:
    one lane per bin walks its candidates STEP at a time and writes each hit into its next slot."""
    count = dr.select(bins.lo.x <= bins.hi.x, cand.count, 0)  # empty bins: no slots, no loop
    padded = (count + (STEP - 1)) // STEP * STEP
    slots = dr.prefix_sum(padded)  # exclusive: bin b's first slot
    index = dr.zeros(mi.UInt32, max(int(dr.sum(padded)[0]) if bins.count else 0, STEP))
    end = cand.offset + count

    def body(k, n):
        for i, valid in cand.entries(k, end):
            position, normal, radius, _ = lights.at(i, valid)
            hit = valid & overlaps(position, normal, radius, bins.lo, bins.hi)
            dr.scatter(index, i, slots + n, hit)
            n = n + dr.select(hit, 1, 0)
        return k + STEP, n
    _, n = dr.while_loop((mi.UInt32(cand.offset), mi.UInt32(0)), lambda k, n: k < end, body)
    lists = LightLists(slots, n, index)
    dr.eval(lists.offset, lists.count, lists.index)
    return lists


def cull(bins, lights, subset_start, subset_count):
    """Per-bin light lists of the lights (of the bin's subset) whose range overlaps the bin:
    first for the coarse bins from every light of their subset, then for the bins from their
    coarse bin's list (or, with one level, from the subset)."""
    top = bins.coarse if bins.coarse is not None else bins
    lists = _lists(top, lights, every_light(top, subset_start, subset_count))
    if bins.coarse is None:
        return lists
    return _lists(bins, lights, LightLists(dr.gather(mi.UInt32, lists.offset, bins.parent),
                                           dr.gather(mi.UInt32, lists.count, bins.parent), lists.index))


def every_light(bins, subset_start, subset_count):
    """No culling: every bin lists all lights of its subset (method ``none``, and brute force)."""
    sub = bins.subset
    lists = LightLists(dr.gather(mi.UInt32, mi.UInt32(subset_start), sub), dr.gather(mi.UInt32, mi.UInt32(subset_count), sub))
    dr.eval(lists.offset, lists.count)
    return lists
