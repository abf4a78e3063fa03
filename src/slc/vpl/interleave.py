"""8 x 8 interleaved sampling [Wald02] with the G-buffer reordered into sub-images [Segovia06].

Pixel (x, y) belongs to phase s = (y mod 8) * 8 + (x mod 8) and shades only VPL subset s (times
64). Its sub-image is phase s's pixels at (x // 8, y // 8); light culling works on tiles of a
sub-image (``block`` x ``block`` sub-image pixels), whose pixels share one light subset and one
light list. The reordered layout keeps each tile's pixels consecutive, so neighbouring SIMD lanes
use the same lights (the GPU motivation is the same: no divergence), and puts the 64 phases' tiles
of one screen region next to each other (tile row, tile column, phase, then row and column within
the tile): the reorder then reads and writes one screen region at a time, which stays in cache,
where a phase-major layout (each sub-image contiguous) sweeps the whole image 64 times (~30 %
slower reorder, no change in culling or shading, the same image bit for bit). ``size=1``
switches interleaving off: one sub-image, the whole image, every light.
"""
from dataclasses import dataclass

import numpy as np

from slc.backend import dr, mi, records

#: The interleave period: pixel (x, y) is in phase (y mod PERIOD, x mod PERIOD), PERIOD^2 VPL subsets.
PERIOD = 8


@dataclass
class Interleave:
    size: int                 # 8 (or 1: off)
    width: int
    height: int
    order: mi.UInt32          # reordered position -> pixel index (row-major)
    inverse: mi.UInt32        # pixel index -> reordered position (``pad`` lanes of slack around it)
    phase: np.ndarray         # per reordered position: its sub-image (= VPL subset)
    sub_x: np.ndarray         # per reordered position: x // size
    sub_y: np.ndarray         # per reordered position: y // size
    pad: int = 0              # lanes of slack that ``reorder_back`` writes around the image

    @property
    def phases(self):
        return self.size * self.size

    @property
    def sub_width(self):
        return -(-self.width // self.size)

    @property
    def sub_height(self):
        return -(-self.height // self.size)


def make(width, height, size=PERIOD, block=1, pad=0):
    """The permutation that groups pixels by block row and column of the sub-images, then by
    phase, then row and column within the block; ``reorder_back`` writes ``pad`` zero lanes before
    and after the image."""
    if size < 1 or size & (size - 1):
        raise ValueError(f"the interleave size must be a power of two, got {size}")
    y, x = np.divmod(np.arange(width * height, dtype=np.int64), width)
    phase = (y % size) * size + (x % size)
    sx, sy = x // size, y // size
    order = np.lexsort((sx, sy, phase, sx // block, sy // block))
    inverse = np.zeros(len(order) + 2 * pad, np.uint32)
    inverse[pad + order] = np.arange(len(order))
    return Interleave(size, width, height, mi.UInt32(order.astype(np.uint32)), mi.UInt32(inverse),
                      phase[order], (x // size)[order], (y // size)[order], pad)


def permute(index, *values, active=True):
    """Each of ``values`` (mi.Float, mi.Bool or 3-vectors) gathered at ``index`` (0 where not
    ``active``), with their floats packed four to a record first and each record read by one
    packet gather. The reorder is a scattered permutation, so a gather of separate arrays costs a
    cache miss per float; a record is one line. A Bool travels as 0 / 1. Bit-identical to
    gathering each array."""
    floats, shapes = [], []
    for v in values:
        comps = [dr.select(v, 1.0, 0.0)] if isinstance(v, mi.Bool) else (
            [v] if isinstance(v, mi.Float) else [v.x, v.y, v.z])
        floats += comps
        shapes.append((type(v), len(comps)))
    got = []
    for k in range(0, len(floats), 4):
        g = dr.gather(mi.Vector4f, records(floats[k:k + 4]), index, active)
        got += [g.x, g.y, g.z, g.w][:len(floats[k:k + 4])]
    out, k = [], 0
    for cls, m in shapes:
        part = got[k:k + m]
        k += m
        out.append(part[0] > 0.5 if cls is mi.Bool else part[0] if cls is mi.Float else cls(*part))
    return out


def reorder(value, il):
    """Image order -> sub-image order (the G-buffer 'load'); several values: ``reorder_all``."""
    return permute(il.order, value)[0]


def reorder_all(values, il):
    """``reorder`` of several arrays at once, sharing their packed records."""
    return permute(il.order, *values)


def reorder_back(value, il):
    """Sub-image order -> image order (the lighting buffer 'store'), with ``il.pad`` zero lanes of
    slack before and after (what the denoiser reads around the image as views)."""
    i = dr.arange(mi.UInt32, il.width * il.height + 2 * il.pad)
    return permute(il.inverse, value, active=(i >= il.pad) & (i < il.width * il.height + il.pad))[0]


def light_subsets(texel, il):
    """Split lights into the 64 subsets by their RSM texel's phase (a stratified 1/64 of the RSM).

    Returns (order, start, count): subset s is lights order[start[s] : start[s] + count[s]];
    ``order`` is None when the lights are in subset order already (as ``rsm.render_rsm`` emits them).
    """
    m = il.size - 1  # the size is a power of two (8 or 1): bit operations, not numpy's slow int64 %
    phase = ((texel[:, 1] & m) * il.size + (texel[:, 0] & m)).astype(np.uint16)
    grouped = bool(np.all(phase[1:] >= phase[:-1]))
    order = None if grouped else np.argsort(phase, kind="stable")  # a radix sort for 16-bit keys
    count = np.bincount(phase, minlength=il.phases)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    return order, start.astype(np.uint32), count.astype(np.uint32)


def by_subset(vpls, il):
    """(the VPLs in subset order, start, count): ``light_subsets``, sorting only when needed."""
    order, start, count = light_subsets(vpls.texel, il)
    return (vpls if order is None else vpls.subset(order)), start, count
