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
  one precomputed edge weight and the light per tap (no transcendental function), and a surface
  edge anywhere on the path stops the tap. In a flat region every weight is 1, the product of the
  two tents is the full kernel, and the pattern cancels exactly as well. Every tap of every pass
  is a ``shifted`` view of an image-order array with ``slack`` masked pixels around it (the
  G-buffer and the light are made with it): on a CPU a kernel reads those with vector loads where
  gathers cost ~20x more.
* ``full``: the (size+1)^2 taps at once, each weighted by its direct ``pair_weight`` with the
  centre (the filter as first written; the reference the separable one is measured against).
"""
from slc.backend import dr, mi, records, shifted, with_slack
from slc.vpl.interleave import PERIOD

NORMAL_POWER = 32           # applied by five squarings
PLANE_TOLERANCE = 0.02      # plane distance allowed, as a fraction of the view depth
MODES = ("separable", "full")


def _tent(d, half, size):
    return 0.5 if abs(d) == half and size % 2 == 0 else 1.0


def slack(width, size=PERIOD):
    """Lanes of slack the separable filter reads around an image ``width`` pixels wide: the y pass
    reads half * width around it, the x pass half more, and the edge weights of those lanes read
    their +1 and +width neighbours."""
    half = size // 2
    return (half + 1) * width + half


def pair_weight(normal, position, depth, n_b, c_b, valid=True):
    """Edge-stopping weight between pixels a (``normal``, ``position``, view ``depth``) and b, given
    by its normal n_b and plane offset c_b = n_b . p_b: plane = n_b . p_a - c_b. 0 where not
    ``valid`` or where either pixel is masked (a masked pixel's normal is 0)."""
    c = dr.maximum(dr.dot(normal, n_b), 0.0)
    for _ in range(5):  # c^32
        c = c * c
    plane = (dr.dot(n_b, position) - c_b) / (PLANE_TOLERANCE * dr.maximum(depth, 1e-6))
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


def _full(light, gb, size):
    """The (size+1)^2 taps, each weighted by its ``pair_weight`` with the centre; the neighbour's
    (n_x, n_y, n_z, n . p) is one 4-float record, one packet gather instead of four scalar ones."""
    half, n = size // 2, gb.normal
    guides = records((n.x, n.y, n.z, dr.dot(n, gb.position)))
    acc, wsum = mi.Color3f(0.0), mi.Float(0.0)
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            j, inside = _neighbour(gb, dx, dy)
            g = dr.gather(mi.Vector4f, guides, j, inside)
            wt = _tent(dx, half, size) * _tent(dy, half, size) * pair_weight(
                gb.normal, gb.position, gb.depth, mi.Vector3f(g.x, g.y, g.z), g.w, inside)
            acc += wt * dr.gather(mi.Color3f, light, j, inside)
            wsum += wt
    return acc, wsum


def _pass(light, l0, edge, e0, step, lanes, size):
    """One separable pass along ``step`` (1: x, width: y) over ``lanes`` pixels: the pixel of lane j
    is lane l0 + j of ``light`` and e0 + j of ``edge`` (the weight of the pair (q, q + step)). A tap
    d steps away weighs the tent times the product of the d pair weights on its path; the light is
    premultiplied by the mask, so a masked pixel gets 0 with weight 1 and needs no test."""
    half = size // 2
    tap = lambda x, x0, d: shifted(x, x0 + d * step, lanes)  # noqa: E731
    acc, wsum = tap(light, l0, 0), mi.Float(1.0)
    for sign in (1, -1):
        run = mi.Float(1.0)
        for d in range(1, half + 1):
            run = run * tap(edge, e0, d - 1 if sign > 0 else -d)  # the pair (p + d - 1, p + d) or (p - d, p - d + 1)
            wt = _tent(d, half, size) * run
            acc = acc + wt * tap(light, l0, sign * d)
            wsum = wsum + wt
    return acc / wsum


def _separable(light, gb, size):
    """Three kernels, each over the slack the next one reads: the edge weights and the masked light,
    the x pass, the y pass (over the image)."""
    half, w, n = size // 2, gb.width, gb.width * gb.height
    p_y = half * w   # the y pass reads this far around the image: the x pass runs over it
    p_x = p_y + half  # ... and the x pass this far: the edge weights run over it
    pad = slack(w, size)
    position, normal, depth, mask = gb.around(pad)
    lanes = n + 2 * p_x
    at = lambda x, d=0: shifted(x, pad - p_x + d, lanes)  # noqa: E731

    def edge(d, valid=True):
        n_b = at(normal, d)
        return pair_weight(at(normal), at(position), at(depth), n_b, dr.dot(n_b, at(position, d)), valid)
    x = (dr.arange(mi.UInt32, lanes) + (w - p_x % w)) % w  # lane j is pixel j - p_x
    e_x, e_y = edge(1, x != w - 1), edge(w)
    lit = dr.select(at(mask), with_slack(light, p_x, gb.pad), 0.0)
    dr.eval(lit, e_x, e_y)
    lit = _pass(lit, p_x - p_y, e_x, p_x - p_y, 1, n + 2 * p_y, size)
    dr.eval(lit)
    out = _pass(lit, p_y, e_y, p_x, w, n, size)
    dr.eval(out)
    return out


def denoise(indirect, gb, size=PERIOD, mode="separable"):
    """Filter ``indirect`` (image order, mi.Color3f, with the G-buffer's ``pad`` lanes of slack
    around it, as ``interleave.reorder_back`` writes it) with the G-buffer ``gb`` as guide."""
    if mode not in MODES:
        raise ValueError(f"denoise mode must be one of {MODES}, got {mode!r}")
    n = gb.width * gb.height
    if dr.width(indirect) != n + 2 * gb.pad:
        raise ValueError(f"the light has {dr.width(indirect)} lanes, the G-buffer {n} and {gb.pad} of slack each side")
    if mode == "full":
        acc, wsum = _full(shifted(indirect, gb.pad, n) if gb.pad else indirect, gb, size)
        out = dr.select(gb.mask & (wsum > 0), acc / wsum, 0.0)
        dr.eval(out)
        return out
    return _separable(indirect, gb, size)
