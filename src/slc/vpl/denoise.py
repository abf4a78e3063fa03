"""Geometry-aware filter that removes the interleaved-sampling pattern [Wald02, Segovia06].

Each pixel averages the indirect light of its (size+1) x (size+1) neighbourhood with tent end
weights (1/2 at the two ends of each axis), so in a flat region every one of the size x size
phases, i.e. every VPL subset, gets the same total weight and the 8 x 8 pattern cancels exactly.
Across edges the weights stop, so light does not leak between surfaces. The weight between two
pixels a, b (``pair_weight``) is cos(n_a, n_b)^NORMAL_POWER * exp(-(plane / tol)^2), where plane is
a's distance from b's tangent plane and tol = PLANE_TOLERANCE x a's view depth. It filters indirect
light only; albedo is applied afterwards.

Two modes:

* ``separable`` (default): a horizontal pass of size+1 taps, then a vertical one on its result.
  The weight of a tap d pixels away is the product of the ``pair_weight`` of the d adjacent pairs
  between them (an edge-avoiding path weight, as in the domain transform), so one pass reads only
  one precomputed edge weight and the light per tap (4 floats, no transcendental function), and a
  surface edge anywhere on the path stops the tap. In a flat region every weight is 1, the product
  of the two tents is the full kernel, and the pattern cancels exactly as well.
* ``full``: the (size+1)^2 taps at once, each weighted by its direct ``pair_weight`` with the
  centre (the filter as first written; the reference the separable one is measured against).
"""
from slc.backend import dr, mi
from slc.vpl.interleave import PERIOD

NORMAL_POWER = 32           # applied by five squarings
PLANE_TOLERANCE = 0.02      # plane distance allowed, as a fraction of the view depth
MODES = ("separable", "full")


def _tent(d, half, size):
    return 0.5 if abs(d) == half and size % 2 == 0 else 1.0


def pair_weight(gb, plane_offset, j, valid):
    """Edge-stopping weight between every pixel and pixel j (0 where not ``valid`` or masked:
    a masked pixel's normal is 0). ``plane_offset`` = n . p per pixel, so b's plane needs no
    position read: plane = n_b . p_a - c_b."""
    n2 = dr.gather(mi.Vector3f, gb.normal, j, valid)
    c = dr.maximum(dr.dot(gb.normal, n2), 0.0)
    for _ in range(5):  # c^32
        c = c * c
    plane = (dr.dot(n2, gb.position) - dr.gather(mi.Float, plane_offset, j, valid)) / (
        PLANE_TOLERANCE * dr.maximum(gb.depth, 1e-6))
    return dr.select(valid, c * dr.exp(-plane * plane), 0.0)


def _neighbour(gb, dx, dy):
    """(index, inside the image) of the pixel (dx, dy) away from every pixel."""
    w, h = gb.width, gb.height
    idx = mi.Int32(dr.arange(mi.UInt32, w * h))
    x, y = idx % w, idx // w
    inside = mi.Bool(True)
    if dx:
        inside &= (x + dx >= 0) & (x + dx < w)
    if dy:
        inside &= (y + dy >= 0) & (y + dy < h)
    return mi.UInt32(dr.select(inside, idx + (dy * w + dx), 0)), inside


def _full(light, gb, plane_offset, size):
    half = size // 2
    acc, wsum = mi.Color3f(0.0), mi.Float(0.0)
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            j, inside = _neighbour(gb, dx, dy)
            wt = _tent(dx, half, size) * _tent(dy, half, size) * pair_weight(gb, plane_offset, j, inside)
            acc += wt * dr.gather(mi.Color3f, light, j, inside)
            wsum += wt
    return acc, wsum


def _pass(light, gb, edge, axis, size):
    """One separable pass along ``axis`` (0: x, 1: y). ``edge`` = ``edge_weights``' padded array:
    edge[pad + p] = weight between p and its next pixel on the axis, 0 at the image border and in
    the padding, so no tap crosses the border and no read needs a mask."""
    half, n = size // 2, gb.width * gb.height
    step = 1 if axis == 0 else gb.width
    idx = mi.Int32(dr.arange(mi.UInt32, n))
    self_w = dr.select(gb.mask, 1.0, 0.0)
    acc, wsum = light * self_w, self_w
    for sign in (1, -1):
        run = self_w
        for d in range(1, half + 1):
            crossed = (d - 1) * step if sign > 0 else -d * step  # the pair this step crosses
            run = run * dr.gather(mi.Float, edge, mi.UInt32(idx + (half * step + crossed)))
            wt = _tent(d, half, size) * run  # 0 beyond the border: the clamped read is never used
            acc = acc + wt * dr.gather(mi.Color3f, light, mi.UInt32(dr.clip(idx + sign * d * step, 0, n - 1)))
            wsum = wsum + wt  # not +=: wsum starts as self_w, which the other direction reuses
    out = dr.select(wsum > 0, acc / wsum, 0.0)
    dr.eval(out)
    return out


def edge_weights(gb, size=PERIOD):
    """(e_x, e_y): ``pair_weight`` between each pixel and its right / lower neighbour, with
    size/2 pixels (x) or rows (y) of zeros before and after (``_pass`` reads them unmasked)."""
    plane_offset = dr.dot(gb.normal, gb.position)
    n, half = gb.width * gb.height, size // 2
    edges = []
    for step, (dx, dy) in ((1, (1, 0)), (gb.width, (0, 1))):
        e = dr.zeros(mi.Float, n + 2 * half * step)
        dr.scatter(e, pair_weight(gb, plane_offset, *_neighbour(gb, dx, dy)), dr.arange(mi.UInt32, n) + half * step)
        edges.append(e)
    dr.eval(edges)
    return edges


def denoise(indirect, gb, size=PERIOD, mode="separable"):
    """Filter ``indirect`` (image order, mi.Color3f) with the G-buffer ``gb`` as guide."""
    if mode not in MODES:
        raise ValueError(f"denoise mode must be one of {MODES}, got {mode!r}")
    if mode == "full":
        plane_offset = dr.dot(gb.normal, gb.position)
        acc, wsum = _full(indirect, gb, plane_offset, size)
        out = dr.select(gb.mask & (wsum > 0), acc / wsum, 0.0)
        dr.eval(out)
        return out
    e_x, e_y = edge_weights(gb, size)
    return _pass(_pass(indirect, gb, e_x, 0, size), gb, e_y, 1, size)
