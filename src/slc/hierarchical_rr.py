"""Hierarchical Russian roulette (Tokuyoshi & Harada, TOG 38(4), 2019) over the light tree.

Stochastic light culling's survival test, played per shading point instead of with one xi per
light per pass, down the ``SphereTree`` topology with *static* bounds (no refit per pass: nothing
random is stored in the tree). Every node N gets the bound

    p_N(x) = min(1, r_t,N^2 / d_N(x)^2),

with r_t,N the largest threshold range of the lights below N and d_N the distance from x to the
node's box, which holds its lights' bounding spheres (boxes, not spheres: the lights of a facade
or a ceiling lie in a plane, and the box is much tighter there; measured: 28-50 % fewer nodes
visited); a leaf's bound is its light's own p_i(x) (the sampler's float32 expression on the same
numbers). Then p_child <= p_parent.

``mode='tog'`` (the paper's walk): enter the root with probability p_root and every child of an
entered node with probability p_child / p_parent, using this point's own uniforms: light i is
reached with probability prod p_child / p_parent = p_i(x). Weights 1/p_i(x), the reservoir and
the MIS mass p_i(x) are unchanged, and no two points share a decision; but lights of one subtree
survive together (measured on room-5k: 85 % of points see no survivor, the others dozens),
which multiplies the per-pixel variance.

``mode='poisson'`` (ours): the same walk, but every light survives *independently* with p_i(x),
as with the paper's independent xi per light, only per point. Light i gets a Poisson process of
rate lambda_i = -ln(1 - p_i(x)) and survives iff it has a point. At node N each light's rate is
bounded by r_t,i^2 g_N, g_N = 1 / (d_N^2 - r_t,N^2) (infinite when d_N <= r_t,N), so the count
below a node C at N's level is Poisson with mean S_C g_N, S_C = sum of r_t^2 below C. With
O(C, N) = 1 - exp(-S_C g_N) and E(C) = O(C, C) (E(leaf) = p_i), a walk that has entered the
parent P (P holds >= 1 point at its own level) decides:

* left child L: occupied at P's level with probability O(L, P) / E(P), entered (>= 1 point left
  after thinning to L's level) with probability E(L) / E(P), from one uniform; whether L was
  occupied decides the right sibling's state, kept as one bit per depth in a 64-bit word;
* right child R: if L was not occupied, P's point is in the rest of P (rate (S_P - S_L) g_P,
  which holds R's S_R g_P: S_P is raised a little over its children's sum, a spare region
  without lights): enter with E(R) / (1 - exp(-(S_P - S_L) g_P)); otherwise R is unconditioned:
  enter with E(R).

Cost: the walk is bound by memory reads, so a node's values are one 8-float record read by two
packet gathers, a parent (always an inner node) reads its box only, and the tree's topology is one
4-word gather per step (measured: benchmarks/slc_walk.py, docs/slc.md).

Float32: leaf boxes hold their light spheres with a margin relative to R and to |c| (the sphere
distance's rounding), inner boxes are exact unions (min / max do not round, and float32 box
distances are monotone), inner r_t are raised by 1e-5 over their children's: the computed
p_child <= p_parent and g_child <= g_parent also in float32 (tests/test_hierarchical_rr.py checks
it at coordinates of 10^4 with radii of 10^-3). The uniforms carry 46 bits (two sampler draws,
compared exactly in float32), so a light with p_i(x) = 1e-9 is still reached with frequency p_i(x).
"""
import numpy as np

from slc.backend import dr, mi, upload
from slc.ranges import sphere_distance, survival_probability
from slc.sphere_tree import _ABS, _COORD, _REL, NO_LIGHT, SphereTree

#: Relative raise of an inner node's r_t: covers the float32 rounding of d (a few 1e-7).
_RT_REL = 1e-5


def node_bounds(tree, centers, radii, r_t):
    """Static node bounds from float64 inputs per light (the float32 values the walk sees) ->
    float32 arrays: per node a box (lo, hi), r_t,N, S_N = sum of r_t^2 below N, and for right
    children the rate ``rest`` = S_parent - S_left sibling; leaves also keep their light's own
    centre and radius. A leaf's box holds its light's sphere with a margin (relative to R and
    to |c|: the float32 rounding of the sphere distance); an inner box is the union of its
    children's (min / max are exact, and float32 box distances are monotone: no margin needed);
    r_t,N is raised by 1e-5 over its children's and S_N by 1e-6 over their sum (a node's spare
    rate is a region without lights)."""
    M = tree.num_nodes
    f32 = lambda v: np.asarray(v, np.float32).astype(np.float64)  # noqa: E731
    up = lambda v: np.nextafter(np.asarray(v, np.float32), np.float32(np.inf)).astype(np.float64)  # noqa: E731
    down = lambda v: np.nextafter(np.asarray(v, np.float32), np.float32(-np.inf)).astype(np.float64)  # noqa: E731
    c, R, rt, S, rest = np.zeros((M, 3)), np.zeros(M), np.zeros(M), np.zeros(M), np.zeros(M)
    leaf = tree.np_light != NO_LIGHT
    lid = tree.np_light[leaf].astype(np.int64)
    # Leaves keep their lights' own float32 values: their p_N is then bit-identical to the
    # sampler's survival p_i(x) (the same expression on the same numbers).
    c[leaf], R[leaf], rt[leaf] = f32(centers[lid]), f32(radii[lid]), f32(r_t[lid])
    S[leaf] = up(np.square(rt[leaf]) * (1 + 1e-6))
    pad = (_REL * R + _ABS + _COORD * np.abs(c).sum(axis=1))[:, None]
    lo, hi = down(c - R[:, None] - pad), up(c + R[:, None] + pad)
    for d in range(tree.depth, -1, -1):
        idx = np.nonzero((tree.np_depth == d) & ~leaf)[0]
        if len(idx):
            a, b = idx + 1, tree.np_right[idx]
            lo[idx], hi[idx] = np.minimum(lo[a], lo[b]), np.maximum(hi[a], hi[b])
            rt[idx] = up(np.maximum(rt[a], rt[b]) * (1 + _RT_REL))
            S[idx] = up((S[a] + S[b]) * (1 + 1e-6))
            rest[b] = f32(S[idx] - S[a])
    return tuple(v.astype(np.float32) for v in (c, R, rt, S, rest, lo, hi))


def _occupied(mean):
    """1 - exp(-mean) (float32), by its series below 0.1 (no expm1 in Dr.Jit): relative error
    below 1e-6 for every mean, 1 at inf."""
    series = mean * (1.0 - 0.5 * mean * (1.0 - mean / 3.0 * (1.0 - 0.25 * mean)))
    return dr.select(mean < 0.1, series, 1.0 - dr.exp(-mean))


class HierarchicalRR:
    """Per-point roulette down a static ``SphereTree`` over lights with centres, bounding radii
    and threshold ranges r_t (numpy, one per light of the caller's arrays); ``mode`` 'tog' (the
    TOG 2019 walk) or 'poisson' (independent survival per light), see the module docstring."""

    MODES = ("tog", "poisson")

    def __init__(self, tree: SphereTree, centers, radii, r_t, mode="tog"):
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {self.MODES}, got {mode!r}")
        if tree.depth >= 64:
            raise ValueError(f"the light tree is {tree.depth} levels deep: the walk keeps one bit per level in 64")
        self.tree, self.mode = tree, mode
        c, R, rt, S, rest, lo, hi = node_bounds(tree, np.asarray(centers, np.float64),
                                                np.asarray(radii, np.float64), np.asarray(r_t, np.float64))
        self.np_center, self.np_radius, self.np_rt, self.np_sum, self.np_lo, self.np_hi = c, R, rt, S, lo, hi
        # One 8-float record per node, read by two packet gathers (instead of 11 scalar ones):
        # inner (lo, r_t, hi, S), leaf (centre, r_t, R, 0, 0, S).
        leaf = tree.np_light != NO_LIGHT
        rec = np.zeros((tree.num_nodes, 8), np.float32)
        rec[:, 0:3] = np.where(leaf[:, None], c, lo)
        rec[:, 4:7] = np.where(leaf[:, None], np.stack([R, 0 * R, 0 * R], 1), hi)
        rec[:, 3], rec[:, 7] = rt, S
        self.record, self.rest = upload(mi.Float, rec), mi.Float(rest)
        self.parent_depth = upload(mi.UInt32, np.stack([tree.np_parent, tree.np_depth.astype(np.uint32)], 1))

    def node_bound(self, x, node, active, leaf=None):
        """-> (p_N(x), d_N(x), r_t,N, |x - c_light|, S_N) of ``node``: d_N is the distance to an
        inner node's box, to a leaf's light sphere (so a leaf's p_N is exactly p_i(x)).
        ``leaf``: the mask of leaves if known (False: an inner node, such as a parent)."""
        a = dr.gather(mi.Vector4f, self.record, 2 * node, active)
        b = dr.gather(mi.Vector4f, self.record, 2 * node + 1, active)
        corner, far = mi.Point3f(a.x, a.y, a.z), mi.Point3f(b.x, b.y, b.z)
        box = dr.norm(dr.maximum(dr.maximum(corner - x, x - far), 0.0))
        if leaf is False:
            dist, d = mi.Float(0), box
        else:
            if leaf is None:
                leaf = dr.gather(mi.UInt32, self.tree.node_light, node, active) != NO_LIGHT
            dist = dr.norm(x - corner)
            d = dr.select(leaf, sphere_distance(dist, b.x), box)
        return survival_probability(d, a.w), d, a.w, dist, b.w

    @staticmethod
    def _rate_bound(d, rt):
        """g_N = 1 / (d_N^2 - r_t,N^2), inf when d_N <= r_t,N."""
        gap = dr.square(d) - dr.square(rt)
        return dr.select(gap > 0, 1.0 / gap, dr.inf)

    @staticmethod
    def uniform(smp):
        """46 bits: two float32 draws (u1, u2), multiples of 2^-23: u = u1 + u2 2^-23 (``below``)."""
        return smp.next_1d(), smp.next_1d()

    @staticmethod
    def below(u, t):
        """u < t for the 46-bit u = u1 + u2 2^-23 and a float32 probability t, exactly, in float32:
        u1 + 2^-23 <= t decides yes, u1 >= t no, and inside u1's cell t - u1 (a multiple of
        t's ulp below 2^-23) and its scaling by 2^23 are exact."""
        u1, u2 = u
        return (u1 + 2.0 ** -23 <= t) | ((u1 < t) & (u2 < (t - u1) * 2.0 ** 23))

    @classmethod
    def _tog_step(cls, u, p, p_parent, root):
        """TOG 2019: enter with p_N / p_parent (p_parent(root) = 1)."""
        return (p > 0) & cls.below(u, p / dr.select(root, 1.0, p_parent))

    @classmethod
    def _poisson_step(cls, u, root, left, forced, e_node, e_par, o_node, o_rest):
        """-> (enter, empty): enter with E(N) / E(P) (left child), E(N) / O_rest (right child
        whose left sibling was empty: ``forced``; P's points are then in the rest of P, rate
        (S_P - S_left) g_P), E(N) (any other); ``empty``: a left child without a point at P's
        level (u >= O(N, P) / E(P)), which forces its sibling."""
        denom = dr.select(root, 1.0, dr.select(left, e_par, dr.select(forced, o_rest, 1.0)))
        return cls.below(u, e_node / denom), left & ~cls.below(u, o_node / denom)

    def walk(self, x, visit, state, active):
        """``SphereTree.traverse`` with this mode's roulette. ``state[-1]`` must be the Mitsuba
        sampler that gives this point its uniforms; ``visit`` sees ``hit`` at reached leaves."""
        t, poisson = self.tree, self.mode == "poisson"

        def test(node, record, leaf, st):
            bits, smp = st[0], st[-1]
            p, d, rt, dist, s_node = self.node_bound(x, node, mi.Bool(True), leaf)
            topo = dr.gather(mi.Vector2u, self.parent_depth, node)
            root, par = node == 0, topo.x
            pp, dp, rtp, _, s_par = self.node_bound(x, par, ~root, leaf=False)
            u = self.uniform(smp)
            if not poisson:
                return self._tog_step(u, p, pp, root), dist, st[:-1] + (smp,)
            e_node = dr.select(leaf, p, _occupied(s_node * self._rate_bound(d, rt)))
            g_par = self._rate_bound(dp, rtp)
            e_par = _occupied(s_par * g_par)
            o_node = _occupied(s_node * g_par)
            left = ~root & (par + 1 == node)
            depth = mi.UInt64(topo.y)
            forced = ~left & (((bits >> depth) & 1) == 1)
            o_rest = _occupied(dr.gather(mi.Float, self.rest, node, forced) * g_par)
            enter, empty = self._poisson_step(u, root, left, forced, e_node, e_par, o_node, o_rest)
            bit = mi.UInt64(1) << depth
            bits = dr.select(left, dr.select(empty, bits | bit, bits & ~bit), bits)
            return enter, dist, (bits,) + st[1:-1] + (smp,)

        def visit_w(st, light, hit, dist):
            return (st[0],) + visit(st[1:], light, hit, dist)

        st, visited = t.traverse(x, test, visit_w, (mi.UInt64(0),) + tuple(state), active)
        return st[1:], visited
