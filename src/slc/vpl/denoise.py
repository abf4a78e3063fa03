"""Geometry-aware filter that removes the interleaved-sampling pattern [Wald02, Segovia06].

Each pixel averages the indirect light of its (size+1) x (size+1) neighbourhood with tent end
weights (1/2 at the two ends of each axis), so in a flat region every one of the size x size
phases, i.e. every VPL subset, gets the same total weight and the 8 x 8 pattern cancels exactly.
Across edges the weights stop: a neighbour counts only when its normal agrees (cos^NORMAL_POWER)
and it lies near the pixel's tangent plane (relative to the pixel's depth), so light does not leak
between surfaces. It filters indirect light only; albedo is applied afterwards.
"""
from slc.backend import dr, mi

NORMAL_POWER = 32.0
PLANE_TOLERANCE = 0.02  # plane distance allowed, as a fraction of the view depth


def denoise(indirect, gb, size=8):
    """Filter ``indirect`` (image order, mi.Color3f) with the G-buffer ``gb`` as guide."""
    w, h = gb.width, gb.height
    idx = dr.arange(mi.UInt32, w * h)
    x, y = mi.Int32(idx % w), mi.Int32(idx // w)
    half = size // 2
    acc, wsum = mi.Color3f(0.0), mi.Float(0.0)
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            tent = (0.5 if abs(dx) == half and size % 2 == 0 else 1.0) * (0.5 if abs(dy) == half and size % 2 == 0 else 1.0)
            xx, yy = x + dx, y + dy
            inside = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h)
            j = mi.UInt32(dr.select(inside, yy * w + xx, 0))
            m = inside & dr.gather(mi.Bool, gb.mask, j)
            n2 = dr.gather(mi.Vector3f, gb.normal, j, m)
            p2 = dr.gather(mi.Point3f, gb.position, j, m)
            wn = dr.power(dr.maximum(dr.dot(gb.normal, n2), 0.0), NORMAL_POWER)
            plane = dr.abs(dr.dot(gb.normal, p2 - gb.position)) / (PLANE_TOLERANCE * dr.maximum(gb.depth, 1e-6))
            wt = dr.select(m, tent * wn * dr.exp(-plane * plane), 0.0)
            acc += wt * dr.gather(mi.Color3f, indirect, j, m)
            wsum += wt
    out = dr.select(gb.mask & (wsum > 0), acc / wsum, 0.0)
    dr.eval(out)
    return out
