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
from slc.backend import dr, mi, records
from slc.vpl.interleave import PERIOD

NORMAL_POWER = 32           # applied by five squarings
PLANE_TOLERANCE = 0.02      # plane distance allowed, as a fraction of the view depth
MODES = ("separable", "full")


def _tent(d, half, size):
    return 0.5 if abs(d) == half and size % 2 == 0 else 1.0


def guide(gb):
    """(n_x, n_y, n_z, n . p) per pixel as one 4-float record: what ``pair_weight`` reads of its
    other pixel, in one packet gather instead of four scalar ones (gathers are what the filter's
    time goes to on a CPU)."""
    n = gb.normal
    return records((n.x, n.y, n.z, dr.dot(n, gb.position)))


def pair_weight(gb, guides, j, valid):
    """Edge-stopping weight between every pixel and pixel j (0 where not ``valid`` or masked:
    a masked pixel's normal is 0). ``guides`` = ``guide(gb)``: b's plane offset c_b = n_b . p_b is
    stored, so b's plane needs no position read: plane = n_b . p_a - c_b."""
    g = dr.gather(mi.Vector4f, guides, j, valid)
    n2 = mi.Vector3f(g.x, g.y, g.z)
    c = dr.maximum(dr.dot(gb.normal, n2), 0.0)
    for _ in range(5):  # c^32
        c = c * c
    plane = (dr.dot(n2, gb.position) - g.w) / (PLANE_TOLERANCE * dr.maximum(gb.depth, 1e-6))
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


def _full(light, gb, guides, size):
    half = size // 2
    acc, wsum = mi.Color3f(0.0), mi.Float(0.0)
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            j, inside = _neighbour(gb, dx, dy)
            wt = _tent(dx, half, size) * _tent(dy, half, size) * pair_weight(gb, guides, j, inside)
            acc += wt * dr.gather(mi.Color3f, light, j, inside)
            wsum += wt
    return acc, wsum


def _table(light, edge, pad):
    """The padded 4-float records (light, weight of the pair with the next pixel on the axis) one
    pass reads: a tap d pixels away needs both, so one packet gather per tap serves both
    directions, and a tap beyond the image's first or last row reads a zero record."""
    return records((light.x, light.y, light.z, edge), pad)


def _taps(table, gb, axis, size):
    """One separable pass along ``axis`` (0: x, 1: y) over ``_table``'s records, whose light is
    premultiplied by the mask (so a masked pixel gets 0 with weight 1 and needs no test). A tap at
    q = p + d reads the light at q and the weight of (q, q + 1) for the next tap; one at q = p - d
    the weight of (q, q + 1), which its light needs, and the light."""
    half, n = size // 2, gb.width * gb.height
    step, pad = (1, half) if axis == 0 else (gb.width, half * gb.width)
    i = mi.Int32(dr.arange(mi.UInt32, n)) + pad
    centre = dr.gather(mi.Vector4f, table, mi.UInt32(i))
    acc, wsum = mi.Color3f(centre.x, centre.y, centre.z), mi.Float(1.0)
    for sign in (1, -1):
        run = centre.w if sign > 0 else mi.Float(1.0)  # the weight of the first pair on the path
        for d in range(1, half + 1):
            tap = dr.gather(mi.Vector4f, table, mi.UInt32(i + sign * d * step))
            if sign < 0:
                run = run * tap.w
            wt = _tent(d, half, size) * run
            acc = acc + wt * mi.Color3f(tap.x, tap.y, tap.z)
            wsum = wsum + wt
            if sign > 0:
                run = run * tap.w
    return acc / wsum


def _separable(light, gb, size):
    """Three kernels: the edge weights with the x pass's records, the x pass writing the y pass's
    records, the y pass. No intermediate array is written and read again."""
    guides = guide(gb)
    e_x, e_y = (pair_weight(gb, guides, *_neighbour(gb, dx, dy)) for dx, dy in ((1, 0), (0, 1)))
    half = size // 2
    table = _table(dr.select(gb.mask, light, 0.0), e_x, half)
    dr.eval(table, e_y)
    table = _table(_taps(table, gb, 0, size), e_y, half * gb.width)
    dr.eval(table)
    out = _taps(table, gb, 1, size)
    dr.eval(out)
    return out


def denoise(indirect, gb, size=PERIOD, mode="separable"):
    """Filter ``indirect`` (image order, mi.Color3f) with the G-buffer ``gb`` as guide."""
    if mode not in MODES:
        raise ValueError(f"denoise mode must be one of {MODES}, got {mode!r}")
    if mode == "full":
        acc, wsum = _full(indirect, gb, guide(gb), size)
        out = dr.select(gb.mask & (wsum > 0), acc / wsum, 0.0)
        dr.eval(out)
        return out
    return _separable(indirect, gb, size)
