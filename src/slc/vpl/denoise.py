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


def _pass(light, gb, edge, axis, size):
    """One separable pass along ``axis`` (0: x, 1: y). ``edge`` = ``edge_weights``' padded array:
    edge[pad + p] = weight between p and its next pixel on the axis, 0 at the image border and in
    the padding. A tap at q = p + d (d > 0) needs the light at q and the weight of the pair (q - 1,
    q), one at q = p - d the weight of (q, q + 1): each is one padded 4-float record,
    read by one packet gather (``backend.records``), and a tap beyond the border reads a zero record."""
    half, n = size // 2, gb.width * gb.height
    step, pad = (1, half) if axis == 0 else (gb.width, half * gb.width)
    i = dr.arange(mi.UInt32, n)
    towards = {1: records((light.x, light.y, light.z, dr.gather(mi.Float, edge, i + (pad - step))), pad),  # (q - 1, q)
               -1: records((light.x, light.y, light.z, dr.gather(mi.Float, edge, i + pad)), pad)}         # (q, q + 1)
    dr.eval(towards[1], towards[-1])
    self_w = dr.select(gb.mask, 1.0, 0.0)
    acc, wsum = light * self_w, self_w
    for sign, table in towards.items():
        run = self_w
        for d in range(1, half + 1):
            tap = dr.gather(mi.Vector4f, table, mi.UInt32(mi.Int32(i) + (pad + sign * d * step)))
            run = run * tap.w
            wt = _tent(d, half, size) * run
            acc = acc + wt * mi.Color3f(tap.x, tap.y, tap.z)
            wsum = wsum + wt  # not +=: wsum starts as self_w, which the other direction reuses
    out = dr.select(wsum > 0, acc / wsum, 0.0)
    dr.eval(out)
    return out


def edge_weights(gb, size=PERIOD):
    """(e_x, e_y): ``pair_weight`` between each pixel and its right / lower neighbour, with
    size/2 pixels (x) or rows (y) of zeros before and after (``_pass`` reads them unmasked)."""
    guides = guide(gb)
    n, half = gb.width * gb.height, size // 2
    edges = []
    for step, (dx, dy) in ((1, (1, 0)), (gb.width, (0, 1))):
        e = dr.zeros(mi.Float, n + 2 * half * step)
        dr.scatter(e, pair_weight(gb, guides, *_neighbour(gb, dx, dy)), dr.arange(mi.UInt32, n) + half * step)
        edges.append(e)
    dr.eval(edges)
    return edges


def denoise(indirect, gb, size=PERIOD, mode="separable"):
    """Filter ``indirect`` (image order, mi.Color3f) with the G-buffer ``gb`` as guide."""
    if mode not in MODES:
        raise ValueError(f"denoise mode must be one of {MODES}, got {mode!r}")
    if mode == "full":
        acc, wsum = _full(indirect, gb, guide(gb), size)
        out = dr.select(gb.mask & (wsum > 0), acc / wsum, 0.0)
        dr.eval(out)
        return out
    e_x, e_y = edge_weights(gb, size)
    return _pass(_pass(indirect, gb, e_x, 0, size), gb, e_y, 1, size)
