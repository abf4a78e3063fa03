"""Light BVH sampler with pbrt-v4's importance (Conty Estevez & Kulla 2018): the modern baseline.

Build (numpy, once): lights sorted by the Morton code of their centroids, then top-down, level by
level over all nodes of a depth at once; every node is a range of that order and its two children
keep it (a stable partition). A node of more than max(1, N >> SAOH_SHIFT) lights is split by the
surface-area-orientation heuristic, estimated from at most SAOH_SAMPLES of its lights evenly spaced
in Morton order (the buckets' costs are sums over lights, so a sample scales them all alike): light
centroids are binned into 12 buckets along each of the 3 axes, and the split minimising

    cost(L) + cost(R),    cost(B) = phi_B * M_Omega(theta_o, theta_e) * area(box_B) * K_r,

is taken (K_r = the node's longest box side over its side along the split axis penalises thin
slabs). Smaller nodes split at their highest differing Morton bit (an LBVH's spatial median).
Node bounds are then merged bottom-up, a parent's from its two children (box, power, cone union).
Lights with zero power are left out (they are never sampled; their mass is 0).

Sampling at a shading point (p, n): from the root, the two children's importances I_0, I_1
(``light_bounds``) give the first child with probability p_0 = I_0 / (I_0 + I_1) and the second
with 1 - p_0, both in float64 from the same p_0, which is also the number ``mass`` multiplies: the
probability a light is claimed to have is the one it is chosen with (a float32 I_1 / fl(I_0 + I_1)
beside a float64 1 - p_0 claimed 1e-8 for a child never chosen). One uniform number is rescaled at
every level and reused. Inside a leaf of several lights, light i is taken with probability
I_i / sum_leaf I (float64 sums on both sides). The pmf is the product of the choices on the path, so the
estimate f(i) / pmf(i) is unbiased whenever pmf(i) > 0 wherever light i can contribute, which
importance guarantees (it is 0 only where no light below a node can reach p). If both children
have importance 0 nothing is sampled.

The uniform number is kept in float64, built from two sampler draws (46 random bits): every level
divides it by the probability taken, so the bits left after reaching light i are 46 + log2 pmf(i);
with one float32 draw a light of pmf 1e-5 would be chosen on a grid of only 2^6 steps, i.e. with a
frequency off its pmf by up to ~1/64.

``mass(p, n, i)`` recomputes pmf(i) deterministically by walking from the light's leaf up to the
root through the parent array, multiplying the same p_0 or 1 - p_0 (the product does not depend
on the order, up to float64 rounding).
"""
import math
import time

import numpy as np

from slc.backend import dr, mi
from slc.light_bounds import (Bounds, BoundsTable, cone_union, light_bounds, orientation_measure,
                              union_segments)
from slc.sphere_tree import morton_codes, morton_splits, partition, segment_positions
from slc import values as A
from slc.samplers.base import LIGHT_SAMPLES, LightChoice, LightSampler, Option

BUCKETS = 12
#: The SAOH of a node is estimated from at most this many of its lights; nodes of at most
#: max(1, N >> SAOH_SHIFT) lights (N in the tree) split at their Morton median instead, so that the
#: build's per-level work over every light stops after ~SAOH_SHIFT levels (docs/bvh.md: 10^6 lights
#: in 4.8 s of CPU, against 10 s with the SAOH down to 64 lights).
SAOH_SAMPLES, SAOH_SHIFT = 128, 10
_CONE_PAD = 1e-7
NONE = np.uint32(0xFFFFFFFF)


def _bucket_bounds(b, key, nkeys):
    """Per-key (segment, bucket) bounds of rows ``b``: count, phi, box, cone (mean axis),
    theta_e. Empty keys have count 0, an empty box and an empty cone (angle -1)."""
    perm = np.argsort(key, kind="stable")
    k = key[perm]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    used = k[starts]
    m = union_segments(b.take(perm), starts)

    def full(a, fill):
        out = np.full((nkeys,) + a.shape[1:], fill, a.dtype)
        out[used] = a
        return out
    cnt = full(np.diff(np.append(starts, len(k))), 0)
    return (cnt, full(m.phi, 0.0), full(m.lo, np.inf), full(m.hi, -np.inf), full(m.axis, 0.0),
            full(m.theta_o, -1.0), full(m.theta_e, 0.0))


def _scan(stats, reverse=False):
    """Running unions over the leading (bucket) axis: bucket prefixes, or suffixes."""
    cnt, phi, lo, hi, axis, theta_o, theta_e = stats
    out = [np.empty_like(a) for a in stats]
    acc = None
    for j in (range(BUCKETS - 1, -1, -1) if reverse else range(BUCKETS)):
        cur = tuple(a[j] for a in stats)
        if acc is not None:
            w, t = cone_union(acc[4], acc[5], cur[4], cur[5])
            cur = (acc[0] + cur[0], acc[1] + cur[1], np.minimum(acc[2], cur[2]),
                   np.maximum(acc[3], cur[3]), w, t, np.maximum(acc[6], cur[6]))
        acc = cur
        for o, a in zip(out, acc):
            o[j] = a
    return out


def _cost(phi, lo, hi, theta_o, theta_e):
    ext = np.maximum(hi - lo, 0.0)
    area = 2 * (ext[..., 0] * ext[..., 1] + ext[..., 1] * ext[..., 2] + ext[..., 2] * ext[..., 0])
    return phi * orientation_measure(np.maximum(theta_o, 0.0), theta_e) * area


def _best_splits(b, seg, nseg, node_lo, node_hi):
    """SAOH over 12 buckets x 3 axes for the members ``b`` of segments ``seg`` (0..nseg-1).

    -> (axis, bucket, per-segment centroid minimum and extent (nseg, 3)); bucket -1 where no
    split leaves both sides non-empty (all centroids equal)."""
    c = 0.5 * (b.lo + b.hi)
    starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    cmin, cmax = np.minimum.reduceat(c, starts), np.maximum.reduceat(c, starts)
    diag = node_hi - node_lo
    best = np.full(nseg, np.inf)
    best_axis = np.zeros(nseg, np.int64)
    best_bucket = np.full(nseg, -1)
    for a in range(3):
        ext = cmax[:, a] - cmin[:, a]
        stats = _bucket_bounds(b, seg * BUCKETS + _bucket(c[:, a], cmin[seg, a], ext[seg]), nseg * BUCKETS)
        # Bucket-major layout (BUCKETS, nseg, ...) so that the scans touch contiguous rows.
        stats = [np.ascontiguousarray(np.moveaxis(s.reshape((nseg, BUCKETS) + s.shape[1:]), 1, 0))
                 for s in stats]
        pre, suf = _scan(stats), _scan(stats, reverse=True)
        left = _cost(*(pre[k][:-1] for k in (1, 2, 3, 5, 6)))
        right = _cost(*(suf[k][1:] for k in (1, 2, 3, 5, 6)))
        kr = diag.max(axis=1) / np.where(diag[:, a] > 0, diag[:, a], 1.0)
        cost = (left + right) * kr
        cost[(pre[0][:-1] == 0) | (suf[0][1:] == 0) | ~(ext > 0)] = np.inf
        j = np.argmin(cost, axis=0)
        cj = cost[j, np.arange(nseg)]
        better = cj < best
        best[better], best_axis[better], best_bucket[better] = cj[better], a, j[better]
    return best_axis, best_bucket, cmin, cmax - cmin


def _bucket(c, cmin, ext):
    """Bucket of centroid coordinates c in [cmin, cmin + ext] (12 equal buckets)."""
    rel = (c - cmin) / np.where(ext > 0, ext, 1.0)
    return np.clip((rel * BUCKETS).astype(np.int64), 0, BUCKETS - 1)


def _union2(a, b):
    """Bounds of the row pairs (a_i, b_i): what a parent bounds of its two children. The cone is
    widened by ``_CONE_PAD``: float64 arccos cannot resolve angles below ~1.5e-8, so two normals
    that differ by rounding would otherwise fall just outside a cone of angle 0."""
    w, t = cone_union(a.axis, a.theta_o, b.axis, b.theta_o)
    return Bounds(np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi), w, np.minimum(t + _CONE_PAD, math.pi),
                  np.maximum(a.theta_e, b.theta_e), a.phi + b.phi, a.two_sided | b.two_sided)


class LightTree:
    """Flat node arrays of a light BVH (numpy). Nodes are numbered breadth first; the two
    children of an interior node are ``child`` and ``child + 1``; a leaf holds
    ``order[first : first + count]``; ``parent`` of the root is NONE."""

    def __init__(self, bounds, leaf_size=1):
        t0 = time.perf_counter()
        lights = np.flatnonzero(bounds.phi > 0)
        self._centroid = 0.5 * (bounds.lo + bounds.hi)
        codes = morton_codes(self._centroid[lights])
        perm = np.argsort(codes, kind="stable")
        self.order, codes = lights[perm], codes[perm]  # Morton order inside every node, throughout
        N = len(lights)
        starts, counts = np.array([0]), np.array([N])
        ids, parent_of = np.array([0]), np.array([NONE])
        parents, childs, firsts, cnts, level_ids = [], [], [], [], []
        num_nodes, depth = 1, 0
        while len(starts):
            split = counts > leaf_size
            child = np.full(len(starts), NONE)
            child[split] = num_nodes + 2 * np.arange(split.sum())
            parents.append(parent_of), childs.append(child)
            firsts.append(np.where(split, 0, starts)), cnts.append(np.where(split, 0, counts))
            level_ids.append(ids)
            if not split.any():
                break
            s, c = starts[split], counts[split]
            nleft = self._split(bounds, codes, s, c)
            starts = np.stack([s, s + nleft], 1).ravel()
            counts = np.stack([nleft, c - nleft], 1).ravel()
            ids = (child[split][:, None] + np.array([0, 1])).ravel()
            parent_of = level_ids[-1][np.repeat(np.flatnonzero(split), 2)].astype(np.uint32)
            num_nodes += 2 * split.sum()
            depth += 1
        # Scatter the per-level rows into breadth-first node order.
        idx = np.concatenate(level_ids)
        inv = np.empty(num_nodes, np.int64)
        inv[idx] = np.arange(num_nodes)
        cat = lambda arrs: np.concatenate(arrs)[inv]  # noqa: E731
        self.parent, self.child = cat(parents).astype(np.uint32), cat(childs).astype(np.uint32)
        self.first, self.count = cat(firsts).astype(np.uint32), cat(cnts).astype(np.uint32)
        self.num_nodes, self.depth, self.leaf_size = num_nodes, depth, leaf_size
        self.bounds = self._bounds(bounds, level_ids)
        del self._centroid
        # Leaf of every light (NONE for the lights left out).
        self.leaf_of = np.full(len(bounds), NONE)
        leaves = np.flatnonzero(self.count > 0)
        self.leaf_of[self.order[segment_positions(self.first[leaves], self.count[leaves])]] = \
            np.repeat(leaves, self.count[leaves])
        self.build_seconds = time.perf_counter() - t0

    def _split(self, bounds, codes, starts, counts):
        """Split the segments [start, start + count) of ``order`` in place (each side keeps its
        Morton order) -> the left side's size. Segments of more than N >> ``SAOH_SHIFT`` lights take
        the SAOH split, estimated from at most ``SAOH_SAMPLES`` of their lights (evenly spaced in
        Morton order: the costs of the buckets are sums, so a sample scales them all alike);
        smaller ones, and those whose centroids all coincide, split at the highest differing
        Morton bit (an LBVH's spatial median)."""
        nleft = morton_splits(codes, starts, counts)
        big = np.flatnonzero(counts > max(1, len(codes) >> SAOH_SHIFT))
        if not len(big):
            return nleft
        s, c = starts[big], counts[big]
        take = np.minimum(c, SAOH_SAMPLES)
        pos = np.repeat(s, take) + (segment_positions(np.zeros(len(big)), take) * np.repeat(c / take, take)).astype(np.int64)
        sample, first = bounds.take(self.order[pos]), np.cumsum(take) - take
        # The node's box (for K_r) from its sample: exact below SAOH_SAMPLES lights, close above.
        box_lo, box_hi = np.minimum.reduceat(sample.lo, first), np.maximum.reduceat(sample.hi, first)
        axis, bucket, cmin, ext = _best_splits(sample, np.repeat(np.arange(len(big)), take), len(big), box_lo, box_hi)
        ok = bucket >= 0  # else every light stays left, and the Morton split holds
        s, c, axis, bucket, cmin, ext, big = s[ok], c[ok], axis[ok], bucket[ok], cmin[ok], ext[ok], big[ok]
        every = segment_positions(s, c)
        seg = np.repeat(np.arange(len(s)), c)
        a = axis[seg]
        lights = self.order[every]
        right = _bucket(self._centroid[lights, a], cmin[seg, a], ext[seg, a]) > bucket[seg]
        new, nl = partition(right, c)  # lefts first, each side in its Morton order
        moved_l, moved_c = np.empty_like(lights), np.empty_like(codes[every])
        moved_l[new], moved_c[new] = lights, codes[every]
        self.order[every], codes[every] = moved_l, moved_c
        nleft[big] = nl
        return nleft

    def _bounds(self, bounds, level_ids):
        """Node bounds bottom-up: a leaf's from its lights, a parent's from its two children."""
        out = Bounds(*(np.zeros((self.num_nodes,) + getattr(bounds, f).shape[1:], getattr(bounds, f).dtype)
                       for f in bounds.__dataclass_fields__))
        leaves = np.flatnonzero(self.count > 0)
        first, count = self.first[leaves].astype(np.int64), self.count[leaves].astype(np.int64)
        lb = union_segments(bounds.take(self.order[segment_positions(first, count)]), np.cumsum(count) - count)
        for f in bounds.__dataclass_fields__:
            getattr(out, f)[leaves] = getattr(lb, f)
        for ids in reversed(level_ids):
            inner = ids[self.count[ids] == 0]
            if len(inner):
                u = _union2(out.take(self.child[inner]), out.take(self.child[inner] + 1))
                for f in bounds.__dataclass_fields__:
                    getattr(out, f)[inner] = getattr(u, f)
        return out


class BVHSampler(LightSampler):
    name = "bvh"
    OPTIONS = (Option("leaf_size", A.positive_int, 1, "most lights in one leaf of the light BVH (a leaf of several "
                                                      "chooses among them by importance)"), LIGHT_SAMPLES)

    def __init__(self, lights, leaf_size=1, light_samples=1):
        super().__init__(lights, light_samples)
        leaf_size = int(leaf_size)
        if leaf_size < 1:
            raise ValueError(f"leaf_size must be at least 1, got {leaf_size}")
        lb = light_bounds(lights)
        if not lb.phi.sum() > 0:
            raise ValueError("the light BVH needs at least one light with positive power")
        self.tree = t = LightTree(lb, leaf_size)
        self.nodes = BoundsTable(t.bounds)
        u = lambda a: mi.UInt32(np.ascontiguousarray(a, np.uint32))
        self.child, self.parent = u(t.child), u(t.parent)
        self.first, self.count = u(t.first), u(t.count)
        self.order, self.leaf_of = u(t.order), u(t.leaf_of)
        # Per-light importance is needed inside leaves of several lights, and at a root leaf.
        self.leaf_choice = bool(t.count.max() > 1 or t.num_nodes == 1)
        self.light_table = BoundsTable(lb) if self.leaf_choice else None
        dr.eval(self.child, self.parent, self.first, self.count, self.order, self.leaf_of)

    def _first_child_probability(self, node, p, n, active):
        """-> (first child c0, p_0 = I_c0 / (I_c0 + I_c0+1) in float64, NaN when both are 0)."""
        c0 = dr.gather(mi.UInt32, self.child, node, active)
        i0 = mi.Float64(self.nodes.importance(c0, p, n, active))
        i1 = mi.Float64(self.nodes.importance(c0 + 1, p, n, active))
        return c0, i0 / (i0 + i1)

    @dr.syntax
    def _leaf_total(self, leaf, p, n, active):
        """-> (first slot, light count, sum of the leaf's light importances)."""
        first = dr.gather(mi.UInt32, self.first, leaf, active)
        count = dr.gather(mi.UInt32, self.count, leaf, active)
        total, k = mi.Float64(0.0), mi.UInt32(0)
        while dr.hint(active & (k < count), label="bvh_leaf_total"):
            light = dr.gather(mi.UInt32, self.order, first + k, active)
            total += mi.Float64(self.light_table.importance(light, p, n, active))
            k += 1
        return first, count, total

    @dr.syntax
    def _leaf_pick(self, leaf, p, n, u, active):
        """-> (light, its probability in the leaf): the first light whose running importance
        sum exceeds u * total."""
        first, count, total = self._leaf_total(leaf, p, n, active)
        target = u * total
        light, w = dr.gather(mi.UInt32, self.order, first, active), mi.Float64(0.0)
        acc, k = mi.Float64(0.0), mi.UInt32(0)
        searching = active & (total > 0)
        while dr.hint(searching, label="bvh_leaf_pick"):
            light = dr.gather(mi.UInt32, self.order, first + k, searching)
            w = mi.Float64(self.light_table.importance(light, p, n, searching))
            acc += w
            k += 1
            searching = (acc <= target) & (k < count)
        return light, dr.select(total > 0, w / total, 0.0)

    @dr.syntax
    def _descend(self, p, n, u, active):
        """-> (leaf, pmf of the path in float64, u rescaled for the leaf, ok)."""
        node, pmf, ok = mi.UInt32(0), mi.Float64(1.0), mi.Bool(active)
        inner = ok & (dr.gather(mi.UInt32, self.count, node, ok) == 0)
        while dr.hint(inner, label="bvh_descend"):
            c0, p0 = self._first_child_probability(node, p, n, inner)
            right = u >= p0
            taken = dr.select(right, 1.0 - p0, p0)
            u = dr.select(right, u - p0, u) / taken
            pmf *= taken
            node = c0 + dr.select(right, mi.UInt32(1), mi.UInt32(0))
            ok = taken > 0  # False for p0 = NaN (both children 0)
            inner = ok & (dr.gather(mi.UInt32, self.count, node, ok) == 0)
        return node, pmf, u, ok

    def sample(self, x, n, sampler, active):
        # 46 random bits in float64 (module docstring), kept below 1.
        u = mi.Float64(sampler.next_1d(active)) + mi.Float64(sampler.next_1d(active)) * 2.0 ** -23
        u = dr.minimum(u, 1.0 - 2.0 ** -52)
        leaf, pmf, u, ok = self._descend(x, n, u, active)
        if self.leaf_choice:
            light, q = self._leaf_pick(leaf, x, n, u, ok)
            pmf *= q
        else:
            light = dr.gather(mi.UInt32, self.order, dr.gather(mi.UInt32, self.first, leaf, ok), ok)
        ok &= pmf > 0
        return [LightChoice(light, mi.Float(dr.select(ok, 1.0 / pmf, 0.0)),
                            mi.Float(dr.select(ok, self.light_samples * pmf, 0.0)), ok)]

    @dr.syntax
    def mass(self, x, n, index, active, drawn=()):
        node = dr.gather(mi.UInt32, self.leaf_of, index, active)
        ok = mi.Bool(active) & (node != NONE)
        m = mi.Float64(1.0)
        if self.leaf_choice:
            first, count, total = self._leaf_total(node, x, n, ok)
            own = mi.Float64(self.light_table.importance(index, x, n, ok))
            m = dr.select(total > 0, own / total, 0.0)
        while dr.hint(ok & (node != 0) & (m > 0), label="bvh_mass"):
            par = dr.gather(mi.UInt32, self.parent, node, ok)
            c0, p0 = self._first_child_probability(par, x, n, ok)
            taken = dr.select(node == c0, p0, 1.0 - p0)
            m *= dr.select(taken > 0, taken, 0.0)  # NaN (both children 0) -> 0
            node = par
        return mi.Float(dr.select(ok, self.light_samples * m, 0.0))

    def stats(self):
        t = self.tree
        return {"build_seconds": t.build_seconds, "nodes": int(t.num_nodes), "depth": int(t.depth),
                "leaf_size": int(t.leaf_size), "lights_in_tree": int(len(t.order))}
