"""Hierarchical Russian roulette (Tokuyoshi & Harada, TOG 38(4), 2019) over the bounding-sphere tree.

Stochastic light culling's survival test, played per shading point instead of with one xi per
light per pass. Every node N of a *static* sphere tree gets the bound

    p_N(x) = min(1, r_t,N^2 / d_N(x)^2),   d_N(x) = max(|x - c_N| - R_N, 0),

with r_t,N the largest threshold range of the lights below N and (c_N, R_N) a sphere that holds
its children's spheres; a leaf's bound is its light's own p_i(x) (the same float32 expression as
the sampler's ``survival``). Then p_child <= p_parent, and a walk that enters the root with
probability p_root and every child of an entered node with probability p_child / p_parent, using
this point's own uniforms, reaches light i with probability

    prod_{path} p_child / p_parent = p_i(x).

So the SLC estimate sum_{reached} f_i / p_i(x) keeps its weights, the reservoir and the MIS mass
p_i(x) are unchanged, no two shading points share a decision, and the tree needs no refit per
pass (its spheres do not hold random ranges). The expected work is sum_N p_N(x).

Float32: the node spheres are merged in float64, then rounded outward (the centre's rounding is
added to the radius, plus a margin relative to the radius and to the centre's coordinates), and
the inner nodes' r_t are raised by a relative 1e-5, more than the relative rounding of a float32
distance, so the computed p_child <= p_parent also in float32 (tests/test_hierarchical_rr.py
checks it with coordinates of 10^4 and small radii). The uniforms carry 46 bits (two sampler draws,
compared in float64), so a light with p_i(x) = 1e-9 is still reached with frequency p_i(x).
"""
import numpy as np

from slc.backend import dr, mi
from slc.ranges import sphere_distance, survival_probability
from slc.sphere_tree import _ABS, _COORD, _REL, NO_LIGHT, SphereTree

#: Relative raise of an inner node's r_t: covers the float32 rounding of d (a few 1e-7).
_RT_REL = 1e-5


def _merge(c1, r1, c2, r2):
    """Smallest sphere holding spheres (c1, r1) and (c2, r2), in float64, vectorised."""
    d = np.linalg.norm(c2 - c1, axis=1)
    one_holds_two, two_holds_one = d + r2 <= r1, d + r1 <= r2
    rm = 0.5 * (d + r1 + r2)
    cm = c1 + (c2 - c1) * ((rm - r1) / np.maximum(d, 1e-300))[:, None]
    cm = np.where(one_holds_two[:, None], c1, np.where(two_holds_one[:, None], c2, cm))
    rm = np.where(one_holds_two, r1, np.where(two_holds_one, r2, rm))
    return cm, rm


def node_bounds(tree, centers, radii, r_t):
    """Static node spheres and r_t,N (float64 inputs per light, as the walk sees them) ->
    float32 (centre (M, 3), radius (M,), r_t (M,)), rounded outward as the module says."""
    M = tree.num_nodes
    c, R, rt = np.zeros((M, 3)), np.zeros(M), np.zeros(M)
    leaf = tree.np_light != NO_LIGHT
    lid = tree.np_light[leaf].astype(np.int64)
    c[leaf], R[leaf], rt[leaf] = centers[lid], radii[lid], r_t[lid]
    for d in range(tree.depth, -1, -1):
        idx = np.nonzero((tree.np_depth == d) & ~leaf)[0]
        if len(idx):
            a, b = idx + 1, tree.np_right[idx]
            c[idx], R[idx] = _merge(c[a], R[a], c[b], R[b])
            rt[idx] = np.maximum(rt[a], rt[b])
    c32 = c.astype(np.float32)
    shift = np.linalg.norm(c32.astype(np.float64) - c, axis=1)
    margin = np.where(leaf, 0.0, _REL * R + _ABS + _COORD * np.abs(c).sum(axis=1))
    up = lambda v: np.nextafter(v.astype(np.float32), np.float32(np.inf))  # noqa: E731
    # Leaves' entries are the lights' own values (the walk reads those from the light arrays).
    R32 = np.where(leaf, R.astype(np.float32), up(R + shift + margin))
    rt32 = np.where(leaf, rt.astype(np.float32), up(rt * (1 + _RT_REL)))
    return c32, R32, rt32


class HierarchicalRR:
    """Per-point roulette down a static ``SphereTree`` over lights with centres, bounding radii
    and threshold ranges r_t (numpy, one per light of the caller's arrays)."""

    def __init__(self, tree: SphereTree, centers, radii, r_t):
        self.tree = tree
        c, R, rt = node_bounds(tree, np.asarray(centers, np.float32).astype(np.float64),
                               np.asarray(radii, np.float32).astype(np.float64),
                               np.asarray(r_t, np.float32).astype(np.float64))
        self.np_center, self.np_radius, self.np_rt = c, R, rt
        self.center = mi.Point3f(*(mi.Float(np.ascontiguousarray(c[:, i])) for i in range(3)))
        self.radius, self.rt = mi.Float(R), mi.Float(rt)

    def node_probability(self, x, node, lc, lb, lrt, active):
        """p_N(x) of ``node`` and, at leaves, |x - c_light| (the light's own arrays there)."""
        t = self.tree
        lid = dr.gather(mi.UInt32, t.node_light, node, active)
        leaf = active & (lid != NO_LIGHT)
        inner = active & ~leaf
        c = dr.select(leaf, dr.gather(mi.Point3f, lc, lid, leaf), dr.gather(mi.Point3f, self.center, node, inner))
        R = dr.select(leaf, dr.gather(mi.Float, lb, lid, leaf), dr.gather(mi.Float, self.radius, node, inner))
        rt = dr.select(leaf, dr.gather(mi.Float, lrt, lid, leaf), dr.gather(mi.Float, self.rt, node, inner))
        dist = dr.norm(x - c)
        return survival_probability(sphere_distance(dist, R), rt), dist

    def walk(self, x, lc, lb, lrt, visit, state, active):
        """``SphereTree.traverse`` with the roulette test: enter node N with probability
        p_N / p_parent(N) (p_parent(root) = 1). ``state[-1]`` must be the Mitsuba sampler that
        gives this point its uniforms. ``visit`` sees ``hit`` at reached leaves."""
        t = self.tree

        def test(node, lid, leaf, state):
            smp = state[-1]
            p, dist = self.node_probability(x, node, lc, lb, lrt, mi.Bool(True))
            par = dr.gather(mi.UInt32, t.node_parent, node)
            pp, _ = self.node_probability(x, par, lc, lb, lrt, node != 0)
            pp = dr.select(node == 0, 1.0, pp)
            # 46 bits: two float32 draws (multiples of 2^-23), kept below 1.
            u = mi.Float64(smp.next_1d()) + mi.Float64(smp.next_1d()) * 2.0 ** -23
            u = dr.minimum(u, 1.0 - 2.0 ** -52)
            enter = (p > 0) & (u * mi.Float64(pp) < mi.Float64(p))
            return enter, dist, state[:-1] + (smp,)

        return t.traverse(x, test, visit, state, active)
