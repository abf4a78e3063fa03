"""Bounding-sphere tree over the lights' random spheres (the talk's "BOUNDING SPHERE TREE").

Light i's sphere in a pass has centre c_i and radius R_i + r_i (bounding radius plus random
range). The shading points of a path tracer are not on screen, so culling is a tree query: find
every light whose sphere contains x. The ranges change every pass, so the topology is built once
(on the CPU, from the centres alone) and the node radii are refit every pass, bottom-up, in
Dr.Jit kernels, two per step of SKIP depths (``refit``).

Topology: lights sorted by Morton code and split top-down, all nodes of one depth at once (numpy),
each side keeping its Morton order. Trees of up to COST_SPLIT_LIGHTS lights take, per node, the
cheapest of five splits (``cost_splits``): the middle of its centres' box along x, y or z, its
threshold ranges r_t below and above their geometric middle, or its first class of normals (axis and
sign of the largest component) apart from the rest, by sum over both sides of n (h + rho)^2, a
side's sphere radius at the median range, squared, times its lights, and times FACING_SHARE for a
side of two or more lights that share one normal. A node's sphere is as wide as its brightest light
reaches, so bright lights in subtrees of their own keep the dim lights' spheres small (fewer nodes
per walk: docs/slc.md); the two faces of a blade sign, 1 cm apart, go to subtrees of their own.
Larger trees split at the highest Morton bit that differs in the range (a spatial median, as in an
LBVH), the build's cost at 10^6 lights; so does a node that no candidate divides (the middle when
all codes are equal). Layout: preorder, so the left child of node i is i + 1 and a subtree of
n leaves has 2n - 1 nodes (a node of leaf range [lo, hi) is node 2 lo + its number of left turns);
``skip[i]`` is the node after i's subtree, which makes the walk stackless:
``node = inside ? node + 1 : skip[node]``. Leaves hold one light and are tested with the exact
per-light test (``in_range`` and ``in_cone``), the same expressions brute force uses, so the
tree returns exactly the brute-force survivors.

Static centres, per-pass radii: a node's centre c_N (the middle of its lights' centres' box) never
moves; only its radius depends on the ranges. With D the distance from a child's centre to its
parent's, a refit is r_N = max over the two children of (D + b + r_child), b = R_i for a leaf
child (whose r is its light's range) and 0 for an inner one: a sphere around both children's
spheres. The whole static part (centres, D + b, the float32 margins) is computed once, so a pass
stores and refits one float per node and ``copies``: the sampler's xi sets (``ranges.rotate_sets``)
share the node records and differ only in their radii, interleaved so that the copies of one node
are adjacent (copy m of node j is entry j * copies + m: one row of the refit).

Orientation: a one-sided emitter cannot light a point behind it, and lights a point beside it
at a grazing angle only. With s = n . (x - c) + R + mu (``facing``: the light's plane pushed back by
its bounding radius R and a float32 margin mu), s / d bounds its emission cosine towards x
(d = |x - c| - R), and a leaf's light survives iff its range times the square root of that bound
holds x: d^2 < r^2 min(1, s / d) (``in_cone``; s <= 0, facing away, is an exact zero). The
survival probability is then min(1, r_t^2 min(1, s / d) / d^2), the weight 1 / p keeps the estimate
unbiased, and a culled light still adds at most the tolerance (its contribution is at most
I min(1, s / d) / d^2). Both parts of the test run only at a leaf inside its sphere, in a symbolic
``if``. An inner node whose lights are all one-sided with one normal n (the same float32 words)
takes the same test with R = 2 G (G: its radius were every range 0, so |c_N - c_i| + R_i <= G for
each light i below): then d_N = |x - c_N| - 2 G <= d_i, s_N >= s_i (``facing``) and r_N >= r_i, so
no light below survives where the node fails. Which trees keep that node test is the sampler's
choice (``set_facing``): it costs more per node, and pays only where it removes many (a cone of
the normals at every inner node removed 10-20 % and cost more than it saved: docs/slc.md).

A node is one 8-word record, read by one packet gather per step of the walk, and one radius per
copy: a leaf's is its light's centre, bounding radius R, normal and light index; an inner node's
is its centre, G (the test of scaled ranges in ``enters``; 2 G at a node of one normal), that
normal or zeros, and its skip with the INNER bit; the last word's top bit (ONE_SIDED) marks a
one-sided light or a node of one normal that tests it. A walk over these records took 0.85-0.88x
the time of one over separate topology and geometry records (five scenes; docs/slc.md).

Scaled ranges: a path vertex whose throughput is below 1 can walk with every range times s <= 1
(``enters``); the same topology and radii serve every s.

Lights apart: in a pass, a light whose random range drew far above its usual one widens every node
above it. The sampler names such (light, copy) pairs (``refit``'s ``apart``); their leaves get a NaN
radius (no test passes it, and the refit's maximum skips it), and copies of their leaves, per copy,
follow the tree's nodes: the walk of copy m goes on from the root's end to copy m's apart lights,
in the same loop, with the same leaf test (a second loop cost 2-4x a node per light: docs/slc.md).

``traverse`` is the one stackless walk; what decides whether a node is entered is the caller's
test: the random-range test of this module (``walk``) or the per-point roulette of
``hierarchical_rr``.
"""
import math
import time

import numpy as np

from slc.backend import dr, mi, records, upload

NO_LIGHT = 0xFFFFFFFF
#: A record's last word: a leaf's light index, or with INNER an inner node's skip (below INNER either
#: way), and ONE_SIDED for a one-sided light or an inner node whose lights are all one-sided with one
#: normal (its "facing" test: module docstring).
INNER, ONE_SIDED = 0x40000000, 0x80000000
# Node radii are inflated so that float32 rounding in the refit can never make a node exclude a
# point that a child (or light) contains: relative to the radius (the distance test's own
# rounding), absolute, and relative to the centre's coordinates (|c|_1 * 2^-21, 16 half-ulps: the
# distance to a float32 centre has an error that grows with |c|, not with the radius).
_REL, _ABS, _COORD = 1e-5, 1e-6, 2.0 ** -21
#: Margin of the orientation test relative to |x - c|_1-scale quantities (module docstring).
_FACE_MARGIN = 1e-5
#: A node's radius is refit from its descendants this many levels down (or the leaves above them):
#: one level (the children) lets the distances between centres add up along every path, and the
#: spheres grow by ~0.7 of their extent (measured: 139 nodes per walk on building-5k, against 106
#: for 3 levels, 101 for 4 and 94 for the exact maximum over every light below).
SKIP = 3
#: The scaled inner test's allowance for float32 rounding, relative to the node's radius (``enters``).
_SCALE_PAD = 2.0 ** -22
#: Trees of at most this many lights split by ``cost_splits`` (fewer nodes per walk: docs/slc.md);
#: larger ones at the highest differing Morton bit (build time).
COST_SPLIT_LIGHTS = 1 << 15
#: ``cost_splits``' weight of a side whose lights share one normal (its node can be culled where they
#: all face away, or lie outside its cosine bound).
FACING_SHARE = 0.5
#: Nodes whose refit reaches are computed at once: bounds the build's float64 temporaries (~6 MB).
_CHUNK = 1 << 15


def _spread(v):
    """Bits 0..9 of v moved to bits 0, 3, 6, ..., 27."""
    v = (v | (v << 16)) & 0x030000FF
    v = (v | (v << 8)) & 0x0300F00F
    v = (v | (v << 4)) & 0x030C30C3
    return (v | (v << 2)) & 0x09249249


#: ``_spread`` of every 10-bit value: a table lookup per coordinate.
_SPREAD = _spread(np.arange(1024, dtype=np.uint64))


def morton_codes(points):
    """30-bit Morton codes of points quantised to a 1024^3 grid over their bounding box."""
    p = np.ascontiguousarray(np.asarray(points, np.float64).T)  # one row per axis: fast reductions
    lo, hi = p.min(axis=1), p.max(axis=1)
    ext = hi - lo
    q = ((p - lo[:, None]) / np.where(ext > 0, ext, 1.0)[:, None] * 1023.0).astype(np.intp)
    return (_SPREAD.take(q[0]) << 2) | (_SPREAD.take(q[1]) << 1) | _SPREAD.take(q[2])


def morton_ranks(points):
    """Each point's rank in the order of its Morton code (ties by index): neighbours in space get
    nearby ranks (rqmc's strata, ``ranges.phases``)."""
    return _ranks(_sorted_codes(morton_codes(points))[1])


def _ranks(order):
    """The inverse permutation of ``order`` (uint32): element order[j] has rank j."""
    ranks = np.empty(len(order), np.uint32)
    ranks[order] = np.arange(len(order))
    return ranks


def _sorted_codes(codes):
    """(sorted codes, the stable argsort): one unstable sort of code << 32 | index (codes have 30
    bits), whose keys are unique, in place of a stable argsort."""
    key = np.sort((codes << np.uint64(32)) | np.arange(len(codes), dtype=np.uint64))
    return key >> np.uint64(32), (key & np.uint64(0xFFFFFFFF)).astype(np.int64)


def highest_bit(v):
    """Index of the highest set bit of each (non-zero) uint64."""
    v, out = v.copy(), np.zeros(len(v), np.uint64)
    for s in (32, 16, 8, 4, 2, 1):
        big = v >= (np.uint64(1) << np.uint64(s))
        out[big] += np.uint64(s)
        v[big] >>= np.uint64(s)
    return out


def segment_positions(starts, counts):
    """Positions start_s + 0 .. count_s - 1 of every segment, concatenated."""
    starts, counts = np.asarray(starts, np.int64), np.asarray(counts, np.int64)
    offs = np.cumsum(counts) - counts
    return np.arange(counts.sum()) - np.repeat(offs - starts, counts)


def morton_splits(codes, starts, counts, ordered=False):
    """Left sizes of segments split at their highest differing Morton bit (half where all codes
    are equal); ``codes`` need only be sorted within each segment, or with ``ordered`` are sorted
    as a whole (one search in them: the segments hold ranges of codes)."""
    a, b = codes[starts], codes[starts + counts - 1]
    nleft = counts // 2
    k = np.flatnonzero(a != b)
    if len(k):
        bit = highest_bit(a[k] ^ b[k])
        prefix = (b[k] >> bit) << bit  # the first code with the bit set
        if ordered:  # codes before a segment are below its first, after it at least its last
            nleft[k] = np.searchsorted(codes, prefix) - starts[k]
            return nleft
        rank = np.arange(len(k), dtype=np.uint64) << np.uint64(32)  # codes have 30 bits
        key = np.repeat(rank, counts[k]) | codes[segment_positions(starts[k], counts[k])]
        nleft[k] = np.searchsorted(key, rank | prefix) - (np.cumsum(counts[k]) - counts[k])
    return nleft


def partition(right, counts):
    """Stable partition of concatenated segments (``counts`` long each) by ``right`` (bool per
    element): -> (each element's new position in the concatenation, lefts first and each side in
    its order; the left sizes). Ranks by running counts, no sort."""
    off = np.cumsum(counts) - counts
    left = ~right
    lefts = np.cumsum(left)  # lefts up to and including each element
    nl = np.add.reduceat(left, off, dtype=np.int64)
    start = np.repeat(off, counts)
    rank_l = lefts - np.repeat(lefts[off] - left[off], counts) - left  # lefts before it in its segment
    new = np.where(right, np.arange(len(right)) - rank_l + np.repeat(nl, counts), start + rank_l)
    return new, nl


def cost_splits(p, reach, rt, counts, normal=None):
    """The right side of each segment (``counts`` consecutive rows of centres ``p``, reaches
    R + sqrt(2) r_t ``reach`` and threshold ranges ``rt`` or None): of the splits at the middle of
    the segment's centres' box along x, y and z, and (with ``rt``) at the geometric middle of its
    smallest and largest r_t, the one of least sum over both sides of n (h + rho)^2, the square of
    a side's sphere radius at the median range (h: half its box's diagonal, rho: its largest reach;
    sqrt(2) r_t is r at xi = 1/2) times its lights; ties go to the first. With ``normal`` (each
    one-sided light's unit normal, NaN for any other), a side of two or more lights that share one
    normal costs FACING_SHARE of that (the walk can cull it where they all face away: ``enters``),
    and one more candidate puts the lights of the segment's first normal class (axis and sign of the
    largest component) apart from the rest, where that gives such a side. -> (right mask, valid per segment: False where no candidate
    leaves both sides non-empty)."""
    off = np.cumsum(counts) - counts
    seg = np.repeat(np.arange(len(counts)), counts)
    mid = 0.5 * (np.minimum.reduceat(p, off) + np.maximum.reduceat(p, off))
    cands = [p[:, a] >= mid[seg, a] for a in range(3)]
    if rt is not None:
        middle = np.sqrt(np.minimum.reduceat(rt, off) * np.maximum.reduceat(rt, off))
        cands.append(rt >= middle[seg])
    if normal is not None:
        big = np.argmax(np.abs(np.nan_to_num(normal)), axis=1)
        cls = np.where(np.isnan(normal[:, 0]), 6, 2 * big + (normal[np.arange(len(p)), big] > 0))
        cands.append(cls > np.minimum.reduceat(cls, off)[seg])
    best, choice = np.full(len(counts), np.inf), np.zeros(len(counts), np.int64)
    at = np.empty(len(p), np.int64)
    for j, right in enumerate(cands):
        new, nl = partition(right, counts)
        at[new] = np.arange(len(p))  # the sides side by side: each one's box is one reduction
        sides = np.minimum(np.stack([off, off + nl], axis=1).ravel(), len(p) - 1)  # an empty side: not ok
        q = p[at]
        ext = np.maximum.reduceat(q, sides) - np.minimum.reduceat(q, sides)
        h = 0.5 * np.sqrt(ext[:, 0] * ext[:, 0] + ext[:, 1] * ext[:, 1] + ext[:, 2] * ext[:, 2])
        rho = np.maximum.reduceat(reach[at], sides)
        size = np.stack([nl, counts - nl], axis=1).ravel()
        cost = size * (h + rho) * (h + rho)
        if normal is not None:  # NaN (a light of no one normal) makes a side's spread NaN: not one normal
            n = normal[at]  # a side of one light is a leaf, not a node of one normal
            one = np.all(np.maximum.reduceat(n, sides) - np.minimum.reduceat(n, sides) == 0, axis=1) & (size > 1)
            cost *= np.where(one, FACING_SHARE, 1.0)
            if j == len(cands) - 1:  # the class split only where it gives a side of one normal
                cost = np.where(one.reshape(-1, 2).any(axis=1).repeat(2), cost, np.inf)
        cost = cost.reshape(-1, 2)
        cost = cost[:, 0] + cost[:, 1]
        better = (nl > 0) & (nl < counts) & (cost < best)
        best[better], choice[better] = cost[better], j
    return np.choose(choice[seg], cands), np.isfinite(best)


def in_range(dist2, bound_radius, rng):
    """The culling test of one light: its random sphere contains x, |x - c| - R < r, compared
    squared (|x - c|^2 < (R + r)^2: no square root in the walk)."""
    return dist2 < dr.square(bound_radius + rng)


def facing(x, c, radius, n, one_sided):
    """s = n . (x - c) + R + mu for a one-sided light (``one_sided``, mi.Bool) of centre c, bounding
    radius R and unit normal n: no point of the light's sphere is further in front of its plane
    than s below x (mu, a float32 margin: module docstring). s <= 0: the light faces away from x
    (its contribution is exactly 0); s / (|x - c| - R) bounds its emission cosine towards x. Any
    other light: +inf.

    An inner node whose lights share one normal n, with R = 2 G (G: |c - c_i| + R_i <= G for each
    light i below), bounds their s: n . (x - c_i) + R_i <= n . (x - c) + G, and each margin mu_i
    (|x - c_i|_1 + R_i <= |x - c|_1 + sqrt(3) |c - c_i| + R_i) is at most the node's."""
    v = x - c
    mu = _FACE_MARGIN * (dr.abs(v.x) + dr.abs(v.y) + dr.abs(v.z) + radius + dr.abs(x.x) + dr.abs(x.y) + dr.abs(x.z))
    return dr.select(one_sided, dr.dot(n, v) + radius + mu, dr.inf)


def in_cone(dist, radius, rng, s):
    """The emission-cosine part of a one-sided light's culling test (``facing``'s s): with
    d = |x - c| - R, survive iff s > 0 and d^2 < r^2 min(1, s / d), i.e. (d / r)^2 d < s, together
    with ``in_range`` (d < r): the random range times the square root of the bound on the emission
    cosine, so that the survival probability is min(1, r_t^2 min(1, s / d) / d^2)
    (``ranges.survival_probability``). No power of d or r can overflow: d / r < 1 wherever it matters."""
    d = dist - radius
    return (s > 0) & ((d <= 0) | (dr.square(d / rng) * d < s))


def lights_x(dist, radius, rng, s, cosine):
    """The orientation part of a one-sided light's culling test, as the tree's leaves and brute
    force apply it: ``in_cone`` with ``cosine``, else only that it does not face away (s > 0)."""
    return in_cone(dist, radius, rng, s) if cosine else s > 0


def copy_entry(i, copies, copy):
    """Entry of node or light ``i`` in copy ``copy`` of a ``copies``-fold array (copy None: i)."""
    return i if copy is None else dr.fma(i, copies, copy)


def copy_lanes(n, copies):
    """One lane per entry of a ``copies``-fold array of ``n`` rows (lane = its entry): (row, copy)
    per lane, copy None with one copy (``copy_entry``'s)."""
    lane = dr.arange(mi.UInt32, n * copies)
    return (lane, None) if copies == 1 else (lane // copies, lane % copies)


def light_records(centers, bounds):
    """The lights' (centre, bounding radius R) records (one packet gather): the sampler's
    survival probability and the naive walk read them."""
    return records((centers.x, centers.y, centers.z, bounds))


def sphere(table, i, active=True):
    """(centre, radius) of record ``i`` of a sphere table (one packet gather)."""
    s = dr.gather(mi.Vector4f, table, i, active)
    return mi.Point3f(s.x, s.y, s.z), s.w


def _aligned(shape, dtype=np.float32):
    """A zeroed 4-byte-word numpy array at a 64-byte boundary: the kernels that read it are compiled
    for its alignment (the same every pass), and a node's record never straddles two cache lines
    (walks over records at numpy's usual 16-byte alignment took 1.5-1.9x as long)."""
    n = int(np.prod(shape))
    buf = np.zeros(4 * n + 64, np.uint8)
    start = -buf.ctypes.data % 64
    return buf[start:start + 4 * n].view(dtype).reshape(shape)


def _length(v):
    """Euclidean length along the last axis (faster than np.linalg.norm)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def _up32(v):
    """float64 v >= 0 -> float32 values at or above it: v (1 + 2^-23) rounded to the nearest float32
    is at least v (a rounding moves it by at most 2^-24 of itself), and 2^-126 is added below the
    normal numbers, where that bound does not hold (a single nextafter where rounding went down
    took 4x the time)."""
    v = np.asarray(v, np.float64)
    f = (v * (1.0 + 2.0 ** -23)).astype(np.float32)
    return np.where(v < 2.0 ** -126, f + np.float32(2.0 ** -126), f) if np.any(v < 2.0 ** -126) else f


def _refit_step(radius, step, copies):
    """One refit step into ``radius`` (Dr.Jit, entry j * copies + m), in place: for the step's nodes
    ``ids`` and every copy m, r = max over their descendants ``fronts`` of (r_d + reach), inflated
    (``SphereTree.refit``). A NaN r_d (a light apart, or every light below it) is skipped, as
    ``np.fmax`` skips it; the maximum of NaNs alone stays NaN. One kernel computes the radii and
    one writes them (a step's nodes never read each other, and a scatter into the array its own
    kernel gathers from would copy the array first)."""
    ids, fronts, reaches, pad = step
    j, m = copy_lanes(dr.width(ids), copies)
    top = dr.full(mi.Float, math.nan, dr.width(j))
    for front, reach in zip(fronts, reaches):
        v = dr.gather(mi.Float, radius, copy_entry(dr.gather(mi.UInt32, front, j), copies, m)) + dr.gather(mi.Float, reach, j)
        top = dr.select(dr.isnan(top) | (v > top), v, top)
    top = top * np.float32(1 + _REL) + dr.gather(mi.Float, pad, j)
    del v  # its gather of ``radius``, unevaluated, would make the scatter copy the whole array
    dr.eval(top)
    dr.scatter(radius, top, copy_entry(dr.gather(mi.UInt32, ids, j), copies, m))


class SphereTree:
    """Stackless binary tree over a fixed set of lights (indices into the caller's arrays).

    ``centers`` (n, 3) for every light of the caller; ``radii`` (bounding radius R per light),
    ``normals`` (unit cone axis per light) and ``cone_angles`` (theta_o per light: 0 for a one-sided
    triangle, pi for an emitter that lights every direction) for the orientation test; without
    them R = 0 and no light faces away. ``cosine``: one-sided leaves also test their emission cosine
    bound (``in_cone``); else only whether they face away (the sphere of the range)."""

    def __init__(self, centers, lights=None, copies=1, radii=None, normals=None, cone_angles=None, ranges=None,
                 apart_slots=0, cosine=True):
        t0 = time.perf_counter()
        self.cosine = bool(cosine)
        centers = np.asarray(centers, np.float64)
        lights = np.arange(len(centers)) if lights is None else np.asarray(lights)
        n = len(lights)
        if n == 0:
            raise ValueError("a sphere tree needs at least one light")
        if len(centers) > INNER // 2:
            raise ValueError(f"a sphere tree indexes at most {INNER // 2} lights, got {len(centers)}")
        codes, order = _sorted_codes(morton_codes(centers[lights]))
        #: Each of ``lights``' rank in the Morton order of their centres (``morton_ranks`` of them).
        self.morton_rank = _ranks(order)
        sorted_lights = lights[order]
        split = self._splitter(centers, radii, ranges, sorted_lights, codes, normals, cone_angles)
        M = 2 * n - 1
        light = np.full(M, NO_LIGHT, np.uint32)
        skip = np.zeros(M, np.uint32)
        depth = np.zeros(M, np.int32)
        right = np.zeros(M, np.uint32)
        parent = np.zeros(M, np.uint32)  # the root's parent is itself (0)
        lo, hi, ids, d = np.array([0]), np.array([n]), np.array([0]), 0
        levels = []  # per depth: every node's id (per inner node of the depth above: left, right child), leaf mask
        while len(lo):
            depth[ids] = d
            skip[ids] = ids + 2 * (hi - lo) - 1
            one = hi - lo == 1
            levels.append((ids, one))
            light[ids[one]] = sorted_lights[lo[one]]
            lo, hi, ids = lo[~one], hi[~one], ids[~one]
            if not len(lo):
                break
            mid = lo + split(lo, hi - lo)
            r = ids + 2 * (mid - lo)
            right[ids] = r
            parent[ids + 1] = parent[r] = ids
            # Children side by side, so that a depth's nodes stay in preorder (the refit's sweeps).
            lo, hi, ids = (np.stack(p, axis=1).ravel() for p in ((lo, mid), (mid, hi), (ids + 1, r)))
            d += 1
        del codes, order, sorted_lights
        self.num_nodes, self.num_lights = M, n
        self.np_light, self.np_skip, self.np_depth = light, skip, depth
        self.np_parent, self.np_right = parent, right  # right: the second child of an inner node
        self.depth = int(depth.max())
        self.node_light, self.node_parent = mi.UInt32(light), mi.UInt32(parent)
        self.copies, self.apart_slots = int(copies), int(apart_slots)
        record = self._static(centers, radii, normals, cone_angles, levels, self.copies * self.apart_slots)
        self._leaf_nodes = np.nonzero(light != NO_LIGHT)[0].astype(np.int32)
        self._leaf_index = upload(mi.UInt32, self._leaf_nodes.astype(np.uint32))
        #: The light of every leaf, in preorder: the order of ``refit``'s ranges with ``leaf_order``.
        self.leaf_lights = light[light != NO_LIGHT].astype(np.int32)
        # An inner node's word 3: G_N, its radius with every range 0 (its lights' bounding spheres
        # alone), for the scaled test (``enters``).
        inner = light == NO_LIGHT
        reach = dr.zeros(mi.Float, M)  # every range 0
        dr.make_opaque(reach)  # in memory, as a pass's radii are: the same step kernels
        self._fit(reach, 1)
        record[:M][inner, 3] = np.array(reach)[inner]
        # The inner nodes whose lights share one normal (``_static``) test it with R = 2 G (``facing``,
        # ``enters``); the scaled test's chord then starts at 2 G, which still holds every scaled
        # light sphere below.
        self._facing = np.flatnonzero(inner & (record[:M, 7].view(np.uint32) >= ONE_SIDED))
        self.facing_nodes = len(self._facing)
        record[self._facing, 3] *= 2
        del reach, inner
        self._record = record  # (M + copies x apart_slots, 8): the rows past M are this pass's apart lights
        self.node_record = mi.Float(record.ravel())
        #: Every node's radius per copy (entry j * copies + m), refit in place every pass (``refit``).
        self.node_radius = dr.zeros(mi.Float, len(record) * self.copies)
        self.apart_count = dr.zeros(mi.UInt32, self.copies)
        self.build_seconds = time.perf_counter() - t0

    def set_facing(self, on):
        """Whether the nodes of one normal test it (``enters``; the ONE_SIDED bit and 2 G in word 3)
        or only their spheres: the same survivors either way (``SLCSampler`` keeps the test only
        where it removes enough of a walk's nodes to pay for itself)."""
        rec, ids = self._record, self._facing
        flagged = bool(len(ids)) and bool(rec[ids[:1], 7].view(np.uint32)[0] >= ONE_SIDED)
        if bool(on) == flagged or not len(ids):
            return
        rec[ids, 3] *= 2.0 if on else 0.5  # exact
        word = rec[:, 7].view(np.uint32)
        word[ids] = word[ids] | ONE_SIDED if on else word[ids] & ~np.uint32(ONE_SIDED)
        self.node_record = mi.Float(rec.ravel())

    @staticmethod
    def _splitter(centers, radii, ranges, order, codes, normals=None, cone_angles=None):
        """-> split(starts, counts): the left sizes of the segments [start, start + count) of
        ``order`` (the lights, each segment sorted by ``codes``), reordered in place. Up to
        COST_SPLIT_LIGHTS lights, ``cost_splits`` (each side keeps its Morton order; the Morton
        split where no candidate divides a segment); above, the highest differing Morton bit."""
        if len(order) > COST_SPLIT_LIGHTS:
            return lambda starts, counts: morton_splits(codes, starts, counts, ordered=True)
        p = centers[order]
        reach = np.zeros(len(order)) if radii is None else np.asarray(radii, np.float64)[order]
        rt = None if ranges is None else np.asarray(ranges, np.float64)[order]
        if rt is not None:
            reach += math.sqrt(2) * rt
        nrm = None  # each one-sided light's normal as its leaf holds it (float32), NaN for any other
        if normals is not None:
            nrm = np.where((np.asarray(cone_angles, np.float64)[order] < math.pi)[:, None],
                           np.asarray(normals, np.float32)[order].astype(np.float64), np.nan)
        arrays = [a for a in (order, codes, p, reach, rt, nrm) if a is not None]

        def split(starts, counts):
            every = segment_positions(starts, counts)
            right, ok = cost_splits(p[every], reach[every], None if rt is None else rt[every], counts,
                                    None if nrm is None else nrm[every])
            right &= np.repeat(ok, counts)  # a segment no candidate divides keeps its order
            new, nleft = partition(right, counts)
            for a in arrays:
                moved = np.empty_like(a[every])
                moved[new] = a[every]
                a[every] = moved
            return np.where(ok, nleft, morton_splits(codes, starts, counts))
        return split

    def _static(self, centers, radii, normals, cone_angles, levels, spare=0):
        """-> the node records in preorder (numpy (M, 8); module docstring), and the per-level
        refit constants.

        Computed in level order (the nodes of each depth side by side, left to right, in ``levels``'
        order): the children of a depth's inner nodes are the even and odd entries of the next
        depth (left, right) and a subtree's nodes a few monotone runs, so each bottom-up step reads
        contiguous memory where preorder scattered it over the whole tree; one permutation at the
        end gives preorder."""
        M = self.num_nodes
        node = np.concatenate([ids for ids, _ in levels])  # level order -> preorder id
        leaf = np.concatenate([one for _, one in levels])
        start = np.cumsum([0] + [len(ids) for ids, _ in levels])
        leaves = np.flatnonzero(leaf)
        lid = self.np_light[node[leaves]].astype(np.int64)
        # The record, in level order: a leaf's R is exactly its light's float32 R (the in_range
        # test's); one-sided: a light of one normal (theta_o < pi).
        rec = np.zeros((M, 8), np.float32)
        word = rec.view(np.uint32)
        word[~leaf, 7] = INNER | self.np_skip[node[~leaf]]
        word[leaves, 7] = lid
        if radii is not None:
            rec[leaves, 3] = np.take(np.asarray(radii, np.float64), lid)
        if normals is not None:
            rec[leaves, 4:7] = np.take(np.asarray(normals, np.float64), lid, axis=0)
            word[leaves, 7] |= np.where(np.take(np.asarray(cone_angles, np.float64), lid) < math.pi, ONE_SIDED, 0
                                        ).astype(np.uint32)
        # The box of each node's light centres, in float32 (min and max are exact, and the middle
        # (lo + hi) / 2 rounds once either way, as it would from float64; a leaf's: its light's own
        # float32 centre). Every inner node's is set below, from its children.
        lo, hi = np.empty((M, 3), np.float32), np.empty((M, 3), np.float32)
        lo[leaves] = hi[leaves] = np.take(np.asarray(centers, np.float32), lid, axis=0)
        del lid
        # Per depth with inner nodes, deepest first: their level-order indices and their children's slices.
        steps = []
        for d in range(len(levels) - 2, -1, -1):
            inner, k = start[d] + np.flatnonzero(~levels[d][1]), start[d + 1]
            steps.append((inner, slice(k, k + 2 * len(inner), 2), slice(k + 1, k + 2 * len(inner), 2)))
        levels.clear()  # consumed: ``node`` and ``leaf`` hold it (memory)
        for inner, a, b in steps:  # children are final
            lo[inner], hi[inner] = np.minimum(lo[a], lo[b]), np.maximum(hi[a], hi[b])
        # An inner node whose lights are all one-sided with one normal (the same float32 words) keeps
        # it in words 4-6 and the ONE_SIDED bit: the walk tests it like a light (``enters``).
        one = word[:, 7] >= ONE_SIDED
        for inner, a, b in steps:
            same = one[a] & one[b] & np.all(rec[a, 4:7] == rec[b, 4:7], axis=1)
            one[inner] = same
            rec[inner, 4:7] = np.where(same[:, None], rec[a, 4:7], 0.0)
        word[~leaf, 7] |= np.where(one[~leaf], ONE_SIDED, 0).astype(np.uint32)
        del one
        lo += hi
        del hi
        lo *= np.float32(0.5)
        center = lo  # float32; the refit's distances between these are computed in float64
        del lo
        left, right = np.arange(M, dtype=np.int32), np.arange(M, dtype=np.int32)  # a node's children; a leaf's: itself
        for inner, a, b in steps:
            left[inner], right[inner] = np.arange(a.start, a.stop, 2), np.arange(b.start, b.stop, 2)
        g_leaf = np.where(leaf, rec[:, 3], 0.0)  # b: R_i below a leaf, 0 below an inner node
        # Refit steps, bottom-up. A node whose front is all leaves less than SKIP depths down reads only
        # leaves (final from the start): all of them, at any depth, refit first, one step per front
        # width. Then SKIP consecutive depths make one step: their nodes refit from descendants SKIP
        # depths down (in an earlier step), so they never read each other. Each step is two kernel
        # launches (``_refit_step``): fewer, larger steps cost less.
        groups = {}
        for j, (inner, _, _) in enumerate(steps):  # each node's descendants SKIP levels down (or leaves above them)
            fronts = [inner[None, :]]  # (descendant, node) after 0, 1, ... SKIP steps down
            for _ in range(SKIP):
                fronts.append(np.concatenate([left[fronts[-1]], right[fronts[-1]]]))
            # Below a front of leaves the next steps only repeat it (a leaf's children are itself),
            # and a maximum over repeats is the same maximum: each node refits from its first such
            # front (two descendants for a parent of two leaves instead of eight).
            steps_down = np.full(len(inner), SKIP)
            for t in range(SKIP - 1, 0, -1):
                steps_down[np.all(leaf[fronts[t]], axis=0)] = t
            for t in range(1, SKIP + 1):
                here = steps_down == t
                if here.any():
                    groups.setdefault((-1 if t < SKIP else j // SKIP, t), []).append(
                        self._refit_step(node, inner[here], fronts[t][:, here], center, g_leaf))
        #: The refit's steps, deepest first: (ids, fronts, reaches, pad) as Dr.Jit arrays, a front and
        #: its reaches one array per descendant (``_refit_step``).
        self._steps = []
        for _, parts in sorted(groups.items()):  # deepest first; the nodes of one step side by side
            ids, front, reach, pad = zip(*parts)
            ids, front, reach, pad = (np.concatenate(ids), np.concatenate(front, axis=1),
                                      np.concatenate(reach, axis=1), np.concatenate(pad))
            # In preorder, so that the step reads its descendants and writes its nodes in one sweep of
            # memory each (at 10^6 lights level order made the refit 3x as long: cache misses).
            o = np.argsort(ids, kind="stable")  # a few sorted runs (one per depth): a merge
            # (aligned: a kernel is compiled for the alignment of the numpy memory it maps)
            u32 = lambda a: upload(mi.UInt32, a.astype(np.uint32))  # noqa: E731
            self._steps.append((u32(ids[o]), tuple(u32(f) for f in front[:, o]),
                                tuple(upload(mi.Float, r) for r in reach[:, o, 0]), upload(mi.Float, pad[o, 0])))
            del ids, front, reach, pad
        del groups, left, right, g_leaf
        rec[:, :3] = center
        del center
        level_of = np.empty(M, np.int64)  # preorder id -> level order (a gather is faster than a scatter)
        level_of[node] = np.arange(M)
        out = _aligned((M + spare, 8))  # ``spare`` rows after the tree's (apart lights)
        np.take(rec, level_of, axis=0, out=out[:M], mode="clip")  # mode="raise" buffers ``out``: 4x the time
        return out

    @staticmethod
    def _refit_step(node, inner, front, center, g_leaf):
        """One refit step (level-order ``inner`` nodes, their descendants ``front`` (k, n)) ->
        (preorder ids, preorder fronts, reach |c_N - c_d| + b rounded up, pad)."""
        c = np.take(center, inner, axis=0).astype(np.float64)
        reach = np.empty(front.shape, np.float32)
        for j in range(0, len(inner), _CHUNK):
            # |c_N - c_d| + b, rounded up with room for its own float64 rounding
            f = front[:, j:j + _CHUNK]
            v = np.take(center, f, axis=0).astype(np.float64)  # a float32 row is half the gather
            v -= c[j:j + _CHUNK]
            d = _length(v)
            d += g_leaf[f]
            d *= 1 + 1e-7
            reach[:, j:j + _CHUNK] = _up32(d)
        pad = _up32(_ABS + _COORD * np.abs(c).sum(axis=1))
        return node[inner].astype(np.int32), node[front].astype(np.int32), reach[:, :, None], pad[:, None]

    @property
    def levels(self):
        return len(self._steps)

    def refit(self, ranges, leaf_order=False, apart=None):
        """Node radii from the lights' ranges, bottom-up: a leaf's radius is its light's range r, a
        parent's r_N = max over its descendants ``SKIP`` levels down of (D + b + r) inflated (module
        docstring), every copy at once, in Dr.Jit kernels (two per step: ``_refit_step``). ``ranges``:
        light i's copies side by side, as numpy (lights, copies) or Dr.Jit (lights * copies); by
        light index, or with ``leaf_order`` the rows of ``leaf_lights`` in that order (how the
        sampler draws them: numpy's ranges only may come by light index).

        ``apart`` (bool, the shape and order of ``ranges``; trees with ``apart_slots``): (light, copy)
        pairs kept out of the tree this pass, at most ``apart_slots`` per copy (the first in leaf
        order; the rest stay in): their leaf radius is NaN (no test passes it, and the refit's maximum
        skips it), and a copy of their leaf after the tree's nodes is what the walk of that copy tests
        for them (``traverse``). A light whose range is far above its usual one widens every node
        above it."""
        lanes = None
        if isinstance(ranges, np.ndarray):
            ranges = np.asarray(ranges, np.float32).reshape(self.num_lights, self.copies)
            if not leaf_order:
                ranges, apart = ranges[self.leaf_lights], None if apart is None else apart[self.leaf_lights]
            ranges = upload(mi.Float, ranges.ravel())
            if apart is not None:
                lanes = np.flatnonzero(np.asarray(apart).ravel())
        elif not leaf_order:
            raise ValueError("Dr.Jit ranges come in leaf order")
        # A leaf's radius is its light's range (with the mask of lights apart: one kernel).
        c = self.copies
        leaf, m = copy_lanes(self.num_lights, c)
        dr.scatter(self.node_radius, ranges, copy_entry(dr.gather(mi.UInt32, self._leaf_index, leaf), c, m))
        if lanes is None and apart is not None:
            dr.eval(self.node_radius, apart)
            lanes = np.sort(np.array(dr.compress(apart)))  # the few apart (leaf, copy) pairs
        count, rows = np.zeros(c, np.int64), None
        if lanes is not None and len(lanes) and self.apart_slots:
            ranks, copies = lanes // c, lanes % c
            order = np.argsort(copies, kind="stable")
            ranks, copies = ranks[order], copies[order]
            count = np.bincount(copies, minlength=c)
            slot = segment_positions(np.zeros_like(count), count)  # each pair's place among its copy's
            keep = slot < self.apart_slots
            ranks, copies, slot = ranks[keep], copies[keep], slot[keep]
            count = np.minimum(count, self.apart_slots)
            rows = self.num_nodes + copies * self.apart_slots + slot
            self._record[rows] = self._record[self._leaf_nodes[ranks]]
            # Each kept pair's leaf entry and apart entry, in arrays of one size every pass, aligned (a
            # kernel is compiled for the alignment of the memory it maps), the count opaque: the apart
            # entry takes the leaf's range, and the leaf NaN.
            size = c * self.apart_slots
            at, to = np.zeros((2, size), np.uint32)
            at[:len(rows)], to[:len(rows)] = self._leaf_nodes[ranks] * c + copies, rows * c + copies
            at, to = upload(mi.UInt32, at), upload(mi.UInt32, to)
            kept = dr.arange(mi.UInt32, size) < dr.opaque(mi.UInt32, len(rows))
            moved = dr.gather(mi.Float, self.node_radius, at, kept)
            dr.eval(moved)
            dr.scatter(self.node_radius, moved, to, kept)
            dr.scatter(self.node_radius, math.nan, at, kept)
        self._fit(self.node_radius, c)
        # The kernels read the records: on the CPU they map the numpy memory (no copy), on a GPU the
        # apart lights' rows are this pass's upload.
        self.apart_count = upload(mi.UInt32, count.astype(np.uint32))
        if not mi.variant().startswith("cuda"):
            self.node_record = mi.Float(self._record.ravel())
        elif rows is not None:
            at = (rows[:, None] * 8 + np.arange(8)).ravel().astype(np.uint32)
            dr.scatter(self.node_record, mi.Float(self._record[rows].ravel()), mi.UInt32(at))

    def _fit(self, radius, copies):
        """``refit``'s steps into ``radius`` (Dr.Jit, ``copies`` per node, its leaves set), in place."""
        for step in self._steps:
            _refit_step(radius, step, copies)
        dr.eval(radius)

    def spheres(self, copy=0):
        """(centre, radius) per node as numpy (M, 4) float64 for copy ``copy``: a leaf's radius is
        R + r (its light's random sphere), an inner node's its refit radius (for tests)."""
        M = self.num_nodes
        rec = np.array(self.node_record, np.float64).reshape(-1, 8)[:M]
        r = np.array(self.node_radius, np.float64).reshape(-1, self.copies)[:M, copy]
        leaf = self.np_light != NO_LIGHT
        return np.c_[rec[:, :3], np.where(leaf, rec[:, 3] + r, r)]

    def traverse(self, x, test, visit, state, active, copy=None):
        """The stackless walk from the root for points x, entering the nodes that ``test`` passes.

        ``enter, dist, state = test(node, record, leaf, state)`` decides per lane (``record``: the
        node's 8 words, as mi.Float; ``dist`` = |x - c_light| at leaves, or None if the test does
        not compute it); then
        ``state = visit(state, light, leaf & enter, dist)`` is called once per node visited.
        An entered node continues at node + 1 (its left child, or for a leaf the next node, which
        is its skip), any other at its skip. With ``apart_slots``, the walk of ``copy`` goes on from
        the root's end to that copy's apart lights (``refit``), leaves after the tree's nodes.
        ``state`` is the caller's loop state (a tuple of Dr.Jit arrays). Returns (state, nodes
        visited per lane).
        """
        tree, M = self, self.num_nodes
        if self.apart_slots:
            m = mi.UInt32(0) if copy is None else copy
            first = M + m * self.apart_slots  # this copy's apart lights
            end = dr.select(active, first + dr.gather(mi.UInt32, self.apart_count, m, active), 0)
        else:
            first, end = M, mi.UInt32(M)

        def body(node, visited, state):
            record = tree.record(node)
            word = dr.reinterpret_array(mi.UInt32, record[7])
            leaf = (word & INNER) == 0
            index = word & (INNER - 1)  # a leaf's light, an inner node's skip
            enter, dist, state = test(node, record, leaf, state)
            state = visit(state, index, leaf & enter, dist)
            skip = dr.select(leaf, node + 1, index)
            nxt = dr.select(enter, node + 1, skip)
            if self.apart_slots:
                nxt = dr.select(nxt == M, first, nxt)
            return nxt, visited + 1, state

        node0 = dr.select(active, mi.UInt32(0), mi.UInt32(M))
        _, visited, state = dr.while_loop(state=(node0, mi.UInt32(0), state), cond=lambda node, v, s: node < end,
                                          body=body, labels=("node", "visited", "state"), label="sphere_tree_walk")
        return state, visited

    def record(self, node, active=True):
        """The 8-word record of ``node`` (mi.Float components; one packet gather)."""
        return dr.gather(mi.ArrayXf, self.node_record, node, active, shape=(8, dr.width(node)))

    def enters(self, x, node, record, leaf, copy=None, distance=True, scale=None):
        """-> (entered, |x - c| or None without ``distance``) at ``node`` (its ``record``) for
        points x: an inner node whose refit sphere holds x, a leaf whose light's random sphere
        holds x (``in_range``, as brute force) and, for a one-sided light, its range scaled by the
        emission cosine bound too (``in_cone``);
        ``copy``: the copy each point walks (mi.UInt32; None: copy 0).

        ``scale`` s in [0, 1] per point (mi.Float; None: 1) multiplies every range r_i: a leaf
        tests R + s r, an inner node the radius G + s (r_N - G) + 2^-22 r_N, G its radius with
        every range 0 (record word 3). That holds every scaled light sphere below it: the largest
        |c_N - c_i| + R_i + s r_i over them is convex in s and at most G at s = 0 and r_N at s = 1,
        so it stays below the chord; the 2^-22 r_N covers the float32 rounding of s r and of the
        chord (a node of one normal holds 2 G there: a longer chord, as safe). At s = 1 the test is
        the unscaled one, bit for bit."""
        c, g = mi.Point3f(record[0], record[1], record[2]), record[3]
        r = dr.gather(mi.Float, self.node_radius, copy_entry(node, self.copies, copy))
        d2 = dr.squared_norm(x - c)
        rl = r if scale is None else scale * r  # a leaf's range
        if scale is None:
            inside = dr.select(leaf, in_range(d2, g, r), d2 <= dr.square(r))
            reach = r  # a light's range, or a node's radius
        else:
            chord = dr.select(scale < 1, dr.fma(scale, r - g, dr.fma(_SCALE_PAD, r, g)), r)
            inside = dr.select(leaf, in_range(d2, g, rl), d2 <= dr.square(chord))
            reach = dr.select(leaf, rl, chord)
        # A one-sided light's orientation test (as brute force's), and the same test at a node of one
        # normal, whose word 3 is 2 G (``__init__``): its d_N = |x - c| - 2 G is at most every light's
        # d below, its s_N (``facing`` with R = 2 G) at least every light's s, its radius at least
        # every light's range, so a light below can survive only where the node passes.
        one_sided = dr.reinterpret_array(mi.UInt32, record[7]) >= ONE_SIDED
        lit = dr.if_stmt(args=(x, c, g, mi.Vector3f(record[4], record[5], record[6]), d2, reach),
                         cond=one_sided & inside,
                         true_fn=lambda x, c, g, n, d2, r: lights_x(dr.sqrt(d2), g, r, facing(x, c, g, n, True),
                                                                    self.cosine),
                         false_fn=lambda x, c, g, n, d2, r: mi.Bool(True))
        return inside & lit, dr.sqrt(d2) if distance else None

    def walk(self, x, visit, state, active, copy=None, distance=False, scale=None):
        """``traverse`` with the random-range test ``enters`` (ranges times ``scale``); ``visit``
        sees the distance to a leaf's light with ``distance`` (else None)."""
        def test(node, record, leaf, state):
            return *self.enters(x, node, record, leaf, copy, distance, scale), state

        return self.traverse(x, test, visit, state, active, copy)
