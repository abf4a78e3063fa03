"""Light culling for deferred shading: per-bin light lists, built in Dr.Jit [Olsson11, Harada12, Olsson12].

A *bin* is a group of pixels of one sub-image that share one light list: a screen tile (tiled
culling) or a tile cut into view-space depth slices (clustered culling). Each bin's bounds are
the axis-aligned box of its G-buffer positions, so empty space between foreground and background
does not enlarge it. A light goes into a bin's list when its range sphere overlaps the box and the
box is not entirely behind the light's emitting hemisphere (a VPL emits a cosine lobe).

The lists are built like on a GPU, data-parallel, one lane per bin and one pass: bin b owns as
many slots as it has candidates, starting at the exclusive prefix sum of the candidate counts (a
list never outgrows its candidates), and writes the candidates that overlap into its slots in
order (stream compaction without a counting pass). The bins form a pyramid (``PYRAMID``): the top
level (4 x 4 tiles; for clusters, their tile) tests every light of its subset, each level below
only its parent's list, so a light far from a region costs one test per top bin rather than one
per bin. Random ranges change every frame, so the lists are rebuilt every frame. Culling is
conservative (a margin on the tests, and tests that are monotone in the box, so a light that
meets a bin meets its parent); the per-pixel test in shading decides survival exactly.
"""
import math
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi, upload
from slc.vpl.rsm import MIN_EMISSION_COS

#: Relative margin that keeps box tests conservative w.r.t. the per-pixel float test.
MARGIN = 1e-4
#: ... and the angle (radians) that the lobe cones of ``Bins.reach_to`` give up for float32 rounding.
ANGLE_MARGIN = 1e-3


#: The culling pyramid above the tiles: each level's bins are f x f bins of the level below (f per
#: level, finest first). One level of 4 x 4 tiles is the fastest at 1920 x 1152 and 65,536 VPLs in
#: both built-in VPL scenes: (2, 4), (4, 4), (2, 2, 2) test 20-40 % fewer pairs but take as long or
#: longer, since a SIMD packet of bins with different parents loops over the longest of their lists.
PYRAMID = (4,)
#: Tiles smaller than this many sub-image pixels get 2 x 2 levels above PYRAMID until the top bins
#: are this wide (the glossy tile of 4: (4, 2), 0.8x the culling time of (4,) in vpl-room-glossy).
TOP = 32


@dataclass
class Bins:
    pixel_bin: mi.UInt32   # per reordered pixel (the finest level only)
    subset: mi.UInt32      # per bin: the light subset of its sub-image
    count: int
    lo: mi.Point3f = None  # per bin bounds (set by bounds())
    hi: mi.Point3f = None
    reach: mi.Float = None  # per bin the largest ``gbuffer.Receiver.reach`` of its pixels (None: 1)
    cone: tuple = None     # per bin (axis, spread, side, back) of its glossy pixels' lobes (``reach_to``)
    fanout: int = 1        # bins per bin of the coarse level: bin b's parent is b // fanout
    coarse: "Bins" = None  # the next level up (None: this level tests every light)

    def reach_to(self, point):
        """The largest reach of any pixel of the bin towards ``point`` (per bin lane), the factor of
        every range in the bin's test: each glossy pixel's reach towards w is at most sqrt(min(k,
        1 + k ext^2)) (``gbuffer.Receiver.lobe_axis``), ext falling with w's angle psi from the
        pixel's lobe axis; every pixel's axis is within ``spread`` of the bin's, and every direction
        from the box to ``point`` within asin(h / l) of the box's middle's (h its half diagonal, l
        the distance), so psi >= the angle between the middle's direction and the bin's axis minus
        both. Pixels of reach 1 (diffuse) are not in the cone: their reach is 1 everywhere."""
        if self.reach is None:
            return 1.0
        axis, spread, side, back = self.cone
        mid, half = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
        d = point - mid
        dist = dr.norm(d)
        apart = dr.atan2(dr.norm(dr.cross(axis, d)), dr.dot(axis, d))
        psi = apart - dr.asin(dr.minimum(dr.norm(half) / dist, 1.0)) - spread - ANGLE_MARGIN
        ext = dr.maximum(dr.select(psi < 0.5 * math.pi, side / dr.sin(psi), 0.0), back) * (1.0 + MARGIN)
        k = dr.square(self.reach)
        return dr.select(psi > 0.0, dr.minimum(self.reach, dr.sqrt(1.0 + k * dr.square(ext))), self.reach)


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


def _tile_ids(il, tile, levels):
    """Each reordered pixel's tile number, and how many tile numbers each phase has.

    Tiles are numbered down the pyramid (``levels``, finest first): the top bins row-major in each
    phase, then each bin's f x f children consecutively, so bin b's parent is b // f^2, and the
    bins that test one parent's list fill whole SIMD packets of list building (a packet loops over
    that list, not over the longest of several). At the sub-image's edges some numbers stay empty
    bins (no pixels, so no list)."""
    tx, ty = -(-il.sub_width // tile), -(-il.sub_height // tile)
    cell = math.prod(levels)  # tiles per top bin along each axis
    ctx, cty = -(-tx // cell), -(-ty // cell)
    bx, by = il.sub_x // tile, il.sub_y // tile
    ids = (il.phase * cty + by // cell) * ctx + bx // cell
    for f in reversed(levels):
        cell //= f
        ids = ids * f * f + (by // cell) % f * f + (bx // cell) % f
    return ids, ctx * cty * math.prod(levels) ** 2


def _pyramid(phases, per_phase, levels):
    """The Bins of ``phases * per_phase`` ids numbered by ``_tile_ids``, with their levels above."""
    coarse, n = None, phases * per_phase
    sizes = [n // math.prod(levels[:j]) ** 2 for j in range(len(levels) + 1)]
    for j in reversed(range(len(levels) + 1)):
        fanout = levels[j] ** 2 if j < len(levels) else 1
        subset = np.arange(sizes[j], dtype=np.uint32) // (sizes[j] // phases)
        coarse = Bins(None, upload(mi.UInt32, subset), sizes[j], fanout=fanout, coarse=coarse)
    return coarse


def pyramid(tile):
    """The levels above tiles of ``tile`` sub-image pixels: PYRAMID, then 2 x 2 ones up to TOP."""
    levels = PYRAMID
    while tile * math.prod(levels) < TOP:
        levels += (2,)
    return levels


def tiles(il, tile=16, levels=None):
    """Screen tiles of ``tile`` x ``tile`` pixels in each sub-image (pixels of one subset), and
    the pyramid of coarser bins above them (``levels``, default ``pyramid(tile)``; bounds come from
    the tiles)."""
    levels = pyramid(tile) if levels is None else levels
    ids, per_phase = _tile_ids(il, tile, levels)
    bins = _pyramid(il.phases, per_phase, levels)
    bins.pixel_bin = upload(mi.UInt32, ids.astype(np.uint32))
    return bins


def clusters(il, depth, mask, tile=32, slices=16, levels=()):
    """Tiles cut into ``slices`` view-space depth slices, exponentially spaced between the nearest
    and farthest visible depth (equal relative thickness, like [Olsson12]); a cluster's coarse bin
    is its tile (with ``levels`` above the tiles)."""
    ids, per_phase = _tile_ids(il, tile, levels)
    z = dr.select(mask, depth, dr.nan)
    near = dr.maximum(dr.min(dr.select(mask, depth, dr.inf)), 1e-6)
    far = dr.maximum(dr.max(dr.select(mask, depth, 0.0)), near * (1 + 1e-6))
    s = dr.floor(dr.log(z / near) / dr.log(far / near) * slices)
    s = mi.UInt32(dr.clip(dr.select(mask, s, 0.0), 0, slices - 1))
    top = _pyramid(il.phases, per_phase, levels)
    subset = np.arange(top.count * slices, dtype=np.uint32) // (top.count * slices // il.phases)
    return Bins(upload(mi.UInt32, ids.astype(np.uint32)) * slices + s, upload(mi.UInt32, subset), top.count * slices,
                fanout=slices, coarse=top)


def bounds(bins, position, mask, lobes=None):
    """Axis-aligned box of the covered pixels of every bin (empty bins get lo > hi), and of every
    bin above it (the box of its children's boxes: a block reduction, as children are consecutive).
    With ``lobes`` (per pixel: ``gbuffer.Receiver.reach`` and ``lobe_axis``) also each bin's largest
    reach and the cone of its glossy pixels' lobes (``Bins.reach_to``): the axis is their axes'
    normalised sum, the spread the largest angle from it (a coarse bin: from its children's axes
    plus their spread), side and back the largest."""
    lo = [dr.full(mi.Float, math.inf, bins.count) for _ in range(3)]
    hi = [dr.full(mi.Float, -math.inf, bins.count) for _ in range(3)]
    for k in range(3):
        dr.scatter_reduce(dr.ReduceOp.Min, lo[k], position[k], bins.pixel_bin, mask)
        dr.scatter_reduce(dr.ReduceOp.Max, hi[k], position[k], bins.pixel_bin, mask)
    bins.lo, bins.hi = mi.Point3f(*lo), mi.Point3f(*hi)
    if lobes is not None:
        reach, axis, side, back = lobes
        glossy = mask & (reach > 1.0)
        bins.reach = _reduce(dr.ReduceOp.Max, reach, bins, glossy, 1.0)
        bins.cone = _cone(bins, lambda a: dr.gather(mi.Vector3f, a, bins.pixel_bin), axis, 0.0, side, back,
                          lambda op, x, init: _reduce(op, x, bins, glossy, init))
    dr.eval(bins.lo, bins.hi, bins.reach, bins.cone)
    b = bins
    while b.coarse is not None:
        c = b.coarse
        c.lo = mi.Point3f(*(dr.block_reduce(dr.ReduceOp.Min, b.lo[k], b.fanout) for k in range(3)))
        c.hi = mi.Point3f(*(dr.block_reduce(dr.ReduceOp.Max, b.hi[k], b.fanout) for k in range(3)))
        if lobes is not None:
            glossy = b.reach > 1.0
            c.reach = dr.block_reduce(dr.ReduceOp.Max, b.reach, b.fanout)
            parent = dr.arange(mi.UInt32, b.count) // b.fanout
            c.cone = _cone(c, lambda a: dr.gather(mi.Vector3f, a, parent), *b.cone,
                           lambda op, x, init: dr.block_reduce(op, dr.select(glossy, x, init), b.fanout))
        dr.eval(c.lo, c.hi, c.reach, c.cone)
        b = c
    return bins


def _reduce(op, x, bins, active, init):
    """Per bin the reduction ``op`` of the pixels' ``x`` where ``active``; ``init`` where none is."""
    out = dr.full(mi.Float, init, bins.count)
    dr.scatter_reduce(op, out, x, bins.pixel_bin, active)
    return out


def _cone(bins, below, axis, spread, side, back, reduce):
    """(axis, spread, side, back) of ``bins`` from those of the level below (pixels or child bins,
    their ``axis`` unit or zero): ``reduce(op, x, init)`` reduces per bin over the glossy ones,
    ``below`` gathers a bin's value for each of them."""
    total = mi.Vector3f(*(reduce(dr.ReduceOp.Add, axis[k], 0.0) for k in range(3)))
    n = dr.norm(total)
    unit = dr.select(n > 0.0, total / n, 0.0)
    dr.eval(unit)
    up = below(unit)
    apart = dr.atan2(dr.norm(dr.cross(up, axis)), dr.dot(up, axis)) + spread
    # no usable axis (opposite lobes cancel, or a lobe without one): spread inf, the bin keeps its peak reach
    spread = reduce(dr.ReduceOp.Max, dr.select(dr.isfinite(side), apart, math.inf), 0.0)
    spread = dr.select(n > 0.0, spread, math.inf)
    return unit, spread, reduce(dr.ReduceOp.Max, side, 0.0), reduce(dr.ReduceOp.Max, back, 0.0)


def overlaps(center, normal, radius, lo, hi, meets=None):
    """Sphere (center, radius) meets box [lo, hi] (or ``meets``, a glossy VPL's ellipsoid test, holds),
    and part of the box is inside the light's emission lobe (beyond its grazing cut-off, so a VPL
    lights no bin of its own flat surface)."""
    q = dr.maximum(dr.maximum(lo - center, center - hi), 0.0)
    q2 = dr.squared_norm(q)
    near = q2 <= radius * radius * (1.0 + MARGIN)
    if meets is not None:
        near |= meets
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    # The most any box point x gets of normal . (x - center), against the emission lobe's cut-off
    # at the box's nearest point (no point of the box is closer): both grow with the box (monotone).
    support = dr.dot(normal, mid - center) + dr.dot(dr.abs(normal), half)
    front = support >= MIN_EMISSION_COS * (1.0 - MARGIN) * dr.sqrt(q2) - MARGIN * dr.norm(dr.abs(mid - center) + half)
    return near & front & (lo.x <= hi.x)


def overlaps_lobe(center, lobe, scale, lo, hi):
    """A glossy VPL's ellipsoid (``shade.GlossyLight``) scaled by ``scale`` about the VPL at ``center``
    meets box [lo, hi]: in the ellipsoid's own coordinates (axes divided by their semi-axes, so the
    ellipsoid is the unit ball) the box becomes a parallelepiped, whose exact bounding box is tested
    against the unit ball (conservative, and monotone in the box as the sphere test is)."""
    cx, cz, ax, az, *axes = lobe.shape
    t, b, n = lobe.frame.s, lobe.frame.t, lobe.frame.n
    e = (t * ax + n * az, n * ax - t * az, b)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    m = mid - (center + (t * cx + n * cz) * scale)
    q2 = 0.0
    for ek, a in zip(e, axes):
        q = dr.maximum(dr.abs(dr.dot(ek, m)) - dr.dot(dr.abs(ek), half), 0.0) / (a * scale)
        q2 += q * q
    return q2 <= 1.0 + MARGIN


def _lists(bins, lights, cand, most):
    """Per-bin lists of the candidates (``cand``: LightLists per bin) whose range meets the bin:
    one lane per bin walks its candidates STEP at a time and writes each hit into its next slot.
    ``most`` (a multiple of STEP) bounds any bin's candidates, so the index array is sized from it
    rather than from the candidate counts, which would have to be read back first (a sync per
    level: 2.5-3 ms of the stage at 1920 x 1152, benchmarks/vpl_culling_sync.py); the slots past a
    bin's count are never written or read, so that memory is never touched."""
    count = dr.select(bins.lo.x <= bins.hi.x, cand.count, 0)  # empty bins: no slots, no loop
    padded = (count + (STEP - 1)) // STEP * STEP
    slots = dr.prefix_sum(padded)  # exclusive: bin b's first slot
    index = dr.empty(mi.UInt32, max(bins.count * most, STEP))
    end = cand.offset + count

    def body(k, n):
        for i, valid in cand.entries(k, end):
            position, normal, radius, _ = lights.at(i, valid)
            reach = bins.reach_to(position)
            radius = radius * reach
            meets = None
            if lights.lobes is not None:  # glossy VPLs: the union of the sphere and the lobe's ellipsoid
                glossy = lights.glossy(i, valid)
                lobe = lights.lobe(i, normal, glossy)
                meets = glossy & overlaps_lobe(position, lobe, lobe.scale * reach, bins.lo, bins.hi)
            hit = valid & overlaps(position, normal, radius, bins.lo, bins.hi, meets)
            dr.scatter(index, i, slots + n, hit)
            n = n + dr.select(hit, 1, 0)
        return k + STEP, n
    _, n = dr.while_loop((mi.UInt32(cand.offset), mi.UInt32(0)), lambda k, n: k < end, body)
    lists = LightLists(slots, n, index)
    dr.eval(lists.offset, lists.count, lists.index)
    return lists


def candidates(bins, upper):
    """Each bin's candidates: its parent's list (``upper``: the coarse level's lists)."""
    parent = dr.arange(mi.UInt32, bins.count) // bins.fanout
    return LightLists(dr.gather(mi.UInt32, upper.offset, parent), dr.gather(mi.UInt32, upper.count, parent), upper.index)


def most_candidates(subset_count):
    """The most candidates a bin can have: every light of the largest subset, padded to STEP."""
    return -(-int(np.max(subset_count, initial=0)) // STEP) * STEP


def cull(bins, lights, subset_start, subset_count):
    """Per-bin light lists of the lights (of the bin's subset) whose range overlaps the bin, down
    the pyramid: the top level from every light of its subset, each level below from its parent's."""
    most = most_candidates(subset_count)
    if bins.coarse is None:
        return _lists(bins, lights, every_light(bins, subset_start, subset_count), most)
    return _lists(bins, lights, candidates(bins, cull(bins.coarse, lights, subset_start, subset_count)), most)


def every_light(bins, subset_start, subset_count):
    """No culling: every bin lists all lights of its subset (method ``none``, and brute force)."""
    sub = bins.subset
    # new every frame: uploaded aligned (see backend.upload)
    start, count = (upload(mi.UInt32, np.asarray(a, np.uint32)) for a in (subset_start, subset_count))
    lists = LightLists(dr.gather(mi.UInt32, start, sub), dr.gather(mi.UInt32, count, sub))
    dr.eval(lists.offset, lists.count)
    return lists
