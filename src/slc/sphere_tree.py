"""Bounding-sphere tree over the lights' random spheres (the talk's "BOUNDING SPHERE TREE").

Light i's sphere in a pass has centre c_i and radius R_i + r_i (bounding radius plus random
range). The shading points of a path tracer are not on screen, so culling is a tree query: find
every light whose sphere contains x. The ranges change every pass, so the topology is built once
(on the CPU, from the centres alone) and the node radii are refit every pass, bottom-up, one
Dr.Jit kernel per tree level.

Topology: lights sorted by Morton code, split top-down at the highest Morton bit that differs in
the range (a spatial median, as in an LBVH; the middle when all codes are equal), all ranges of
one depth at once (numpy). Layout: preorder, so the left child of node i is i + 1 and a subtree of
n leaves has 2n - 1 nodes (a node of leaf range [lo, hi) is node 2 lo + its number of left turns);
``skip[i]`` is the node after i's subtree, which makes the walk stackless:
``node = inside ? node + 1 : skip[node]``. Leaves hold one light and are tested with the exact
per-light test (``in_range`` and ``faces_away``), the same expressions brute force uses, so the
tree returns exactly the brute-force survivors.

Static centres, per-pass radii: a node's centre c_N (the middle of its lights' centres' box) never
moves; only its radius depends on the ranges. With D the distance from a child's centre to its
parent's, a refit is r_N = max over the two children of (D + b + r_child), b = R_i for a leaf
child (whose r is its light's range) and 0 for an inner one: a sphere around both children's
spheres. The whole static part (centres, D + b, the float32 margins) is computed once, so a pass
stores and refits one float per node and ``copies``: the sampler's xi sets (``ranges.rotate_sets``)
share the topology, the centres and the cones, and differ only in their radii, interleaved so that
the copies of one node are adjacent (copy m of node j is entry j * copies + m; one packet gather
and one packet scatter per node in the refit).

Orientation: every node also stores a cone bounding its one-sided emitters' normals (axis w, half
angle theta_o; a light that emits in all directions has theta_o = pi) and a static sphere (c_N, G)
around its lights' bounding spheres. No point of a light below N can light x when

    max over y in the sphere, n in the cone of  n . (x - y)  =  |x - c| cos(max(phi - theta_o, 0)) + G  <=  -mu,

phi the angle between w and x - c: then every light below faces away from x, its contribution is
exactly 0, and the subtree is skipped (``faces_away``; mu, a margin for float32 rounding, is larger
at inner nodes than at leaves, so that a culled node always holds only lights whose own test
culls them). A light alone is the same test with its own normal, theta_o = 0 and G = R_i: x lies
behind the light's plane by more than R_i + mu.

A node is one 4-word topology record (light, skip, parent, depth) and one 8-float static record
(c, G, w, cos theta_o; a leaf's is its light's centre, R_i and normal), read by packet gathers, and
one radius per copy.

``traverse`` is the one stackless walk; what decides whether a node is entered is the caller's
test: the random-range test of this module (``walk``) or the per-point roulette of
``hierarchical_rr``.
"""
import math
import time

import numpy as np

from slc.backend import dr, mi, records
from slc.light_bounds import cone_union

NO_LIGHT = 0xFFFFFFFF
# Node radii are inflated so that float32 rounding in the refit can never make a node exclude a
# point that a child (or light) contains: relative to the radius (the distance test's own
# rounding), absolute, and relative to the centre's coordinates (|c|_1 * 2^-21, 16 half-ulps: the
# distance to a float32 centre has an error that grows with |c|, not with the radius).
_REL, _ABS, _COORD = 1e-5, 1e-6, 2.0 ** -21
#: Margins of the orientation test relative to |x - c|_1-scale quantities (module docstring):
#: a light's own and a node's; the gap between them covers both tests' float32 rounding.
_FACE_LIGHT, _FACE_NODE = 1e-5, 3e-5
#: A node's radius is refit from its descendants this many levels down (or the leaves above them):
#: one level (the children) lets the distances between centres add up along every path, and the
#: spheres grow by ~0.7 of their extent (measured: 139 nodes per walk on building-5k, against 106
#: for 3 levels, 101 for 4 and 94 for the exact maximum over every light below).
SKIP = 3
#: Nodes whose refit reaches are computed at once: bounds the build's float64 temporaries (~6 MB).
_CHUNK = 1 << 15
#: Widening of a node's normal cone (radians): its float32 axis and cosine still hold every
#: light's float32 normal.
_CONE_PAD = 1e-4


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


def splits(codes, lo, hi):
    """Split each [lo, hi) of sorted codes at the highest differing bit (the middle if all equal)."""
    a, b = codes[lo], codes[hi - 1]
    mid = (lo + hi) // 2
    todo = np.flatnonzero(a != b)
    bit = highest_bit(a[todo] ^ b[todo])
    prefix = (b[todo] >> bit) << bit  # the first code with the bit set
    # A binary search within each range (codes[low] < prefix <= codes[high]), not over all codes.
    low, high = lo[todo], hi[todo] - 1
    while len(todo):
        m = (low + high) >> 1
        below = codes[m] < prefix
        low, high = np.where(below, m, low), np.where(below, high, m)
        done = high - low == 1
        mid[todo[done]] = high[done]
        todo, low, high, prefix = todo[~done], low[~done], high[~done], prefix[~done]
    return mid


def in_range(dist, bound_radius, rng):
    """The culling test of one light: its random sphere contains x (|x - c| - R < r)."""
    return dist - bound_radius < rng


def faces_away(x, c, g, w, cos_o, margin):
    """No point within g of c emitting along a normal within theta_o of w lights x (module docstring).

    ``margin``: ``_FACE_LIGHT`` for a light, ``_FACE_NODE`` for a node. A light that emits in all
    directions (cos_o = -1) never faces away."""
    v = x - c
    d = dr.norm(v)
    along = dr.dot(w, v)
    sin_o = dr.safe_sqrt(1.0 - dr.square(cos_o))
    reach = dr.select(along >= d * cos_o, d, along * cos_o + dr.safe_sqrt(dr.square(d) - dr.square(along)) * sin_o)
    mu = margin * (dr.abs(v.x) + dr.abs(v.y) + dr.abs(v.z) + g + dr.abs(x.x) + dr.abs(x.y) + dr.abs(x.z))
    return reach + g <= -mu


def copy_entry(i, copies, copy):
    """Entry of node or light ``i`` in copy ``copy`` of a ``copies``-fold array (copy None: i)."""
    return i if copy is None else dr.fma(i, copies, copy)


def light_records(centers, bounds):
    """The lights' (centre, bounding radius R) records (one packet gather): the sampler's
    survival probability and the naive walk read them."""
    return records((centers.x, centers.y, centers.z, bounds))


def sphere(table, i, active=True):
    """(centre, radius) of record ``i`` of a sphere table (one packet gather)."""
    s = dr.gather(mi.Vector4f, table, i, active)
    return mi.Point3f(s.x, s.y, s.z), s.w


def _aligned(shape):
    """A zeroed float32 numpy array at a 64-byte boundary (the kernels that read it are compiled
    for its alignment: the same every pass)."""
    n = int(np.prod(shape))
    buf = np.zeros(4 * n + 64, np.uint8)
    start = -buf.ctypes.data % 64
    return buf[start:start + 4 * n].view(np.float32).reshape(shape)


def _length(v):
    """Euclidean length along the last axis (faster than np.linalg.norm)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def _up32(v):
    """float64 -> the float32 values at or above it."""
    f = np.asarray(v, np.float64).astype(np.float32)
    return np.nextafter(f, np.float32(np.inf), out=f, where=f < v)


def _up(v):
    """float64 -> the float32 values at or above it (as float64)."""
    return _up32(v).astype(np.float64)


class SphereTree:
    """Stackless binary tree over a fixed set of lights (indices into the caller's arrays).

    ``centers`` (n, 3) for every light of the caller; ``radii`` (bounding radius R per light),
    ``normals`` (unit cone axis per light) and ``cone_angles`` (theta_o per light: 0 for a one-sided
    triangle, pi for an emitter that lights every direction) for the orientation test; without
    them R = 0 and no light faces away."""

    def __init__(self, centers, lights=None, copies=1, radii=None, normals=None, cone_angles=None):
        t0 = time.perf_counter()
        centers = np.asarray(centers, np.float64)
        lights = np.arange(len(centers)) if lights is None else np.asarray(lights)
        n = len(lights)
        if n == 0:
            raise ValueError("a sphere tree needs at least one light")
        codes, order = _sorted_codes(morton_codes(centers[lights]))
        sorted_lights = lights[order]
        M = 2 * n - 1
        light = np.full(M, NO_LIGHT, np.uint32)
        skip = np.zeros(M, np.uint32)
        depth = np.zeros(M, np.int32)
        right = np.zeros(M, np.uint32)
        parent = np.zeros(M, np.uint32)  # the root's parent is itself (0)
        lo, hi, ids, d = np.array([0]), np.array([n]), np.array([0]), 0
        levels = []  # per depth: every node's id (the left children of the depth above, then the right ones), leaf mask
        while len(lo):
            depth[ids] = d
            skip[ids] = ids + 2 * (hi - lo) - 1
            one = hi - lo == 1
            levels.append((ids, one))
            light[ids[one]] = sorted_lights[lo[one]]
            lo, hi, ids = lo[~one], hi[~one], ids[~one]
            if not len(lo):
                break
            mid = splits(codes, lo, hi)
            r = ids + 2 * (mid - lo)
            right[ids] = r
            parent[ids + 1] = parent[r] = ids
            lo, hi, ids = np.concatenate([lo, mid]), np.concatenate([mid, hi]), np.concatenate([ids + 1, r])
            d += 1
        del codes, order, sorted_lights
        self.num_nodes, self.num_lights = M, n
        self.np_light, self.np_skip, self.np_depth = light, skip, depth
        self.np_parent, self.np_right = parent, right  # right: the second child of an inner node
        self.depth = int(depth.max())
        self.node_light, self.node_parent = mi.UInt32(light), mi.UInt32(parent)
        # (light, skip, parent, depth) per node: one packet gather per step of the walk.
        self.node_topology = mi.UInt32(np.stack([light, skip, parent, depth.astype(np.uint32)], 1).ravel())
        self._static(centers, radii, normals, cone_angles, levels)
        self.copies = int(copies)
        self._leaf_nodes = np.nonzero(light != NO_LIGHT)[0].astype(np.int32)
        self._leaf_lights = light[light != NO_LIGHT].astype(np.int32)
        leaf_of = np.full(len(centers), NO_LIGHT, np.uint32)  # light -> its leaf (``contains``)
        leaf_of[self._leaf_lights] = self._leaf_nodes
        self.leaf_of = mi.UInt32(leaf_of)
        self._radius = _aligned((M, self.copies))  # refit in place, on the CPU
        self.node_radius = mi.Float(self._radius.ravel())
        self.build_seconds = time.perf_counter() - t0

    def _static(self, centers, radii, normals, cone_angles, levels):
        """Static node records (centre, G, cone) and the per-level refit constants.

        Computed in level order (the nodes of each depth side by side, in ``levels``' order): the
        children of a depth's inner nodes are two slices of the next depth (left, right) and a
        subtree's nodes a few monotone runs, so each bottom-up step reads contiguous memory where
        preorder scattered it over the whole tree; one permutation at the end gives preorder."""
        M = self.num_nodes
        node = np.concatenate([ids for ids, _ in levels])  # level order -> preorder id
        leaf = np.concatenate([one for _, one in levels])
        start = np.cumsum([0] + [len(ids) for ids, _ in levels])
        leaves = np.flatnonzero(leaf)
        lid = self.np_light[node[leaves]].astype(np.int64)
        c32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
        lo, hi = np.empty((M, 3)), np.empty((M, 3))  # every inner node's is set below, from its children
        G, axis, theta = np.zeros(M), np.zeros((M, 3)), np.full(M, math.pi)
        lo[leaves] = hi[leaves] = np.take(centers, lid, axis=0)
        if radii is not None:
            G[leaves] = c32(np.take(np.asarray(radii, np.float64), lid))
        if normals is not None:
            axis[leaves] = np.take(np.asarray(normals, np.float64), lid, axis=0)
            theta[leaves] = np.take(np.asarray(cone_angles, np.float64), lid)
        del lid
        # Per depth with inner nodes, deepest first: their level-order indices and their children's slices.
        steps = []
        for d in range(len(levels) - 2, -1, -1):
            inner, k = start[d] + np.flatnonzero(~levels[d][1]), start[d + 1]
            steps.append((inner, slice(k, k + len(inner)), slice(k + len(inner), k + 2 * len(inner))))
        levels.clear()  # consumed: ``node`` and ``leaf`` hold it (memory)
        for inner, a, b in steps:  # children are final
            lo[inner], hi[inner] = np.minimum(lo[a], lo[b]), np.maximum(hi[a], hi[b])
        lo += hi  # in place: this is the build's largest set of float64 arrays
        del hi
        lo *= 0.5
        lo[...] = lo.astype(np.float32)
        center = lo  # the box's middle in float32 (a leaf's: its light's own float32 centre)
        del lo
        left, right = np.arange(M, dtype=np.int32), np.arange(M, dtype=np.int32)  # a node's children; a leaf's: itself
        for inner, a, b in steps:  # static G (the cone test's sphere) and cones
            left[inner], right[inner] = np.arange(a.start, a.stop), np.arange(b.start, b.stop)
            c = np.take(center, inner, axis=0)
            g = np.maximum(_length(center[a] - c) + G[a], _length(center[b] - c) + G[b])
            G[inner] = _up(g * (1 + _REL) + _ABS)
            if normals is not None:
                w, t = cone_union(axis[a], theta[a], axis[b], theta[b])
                axis[inner], theta[inner] = w, np.minimum(t, math.pi)
        # The record (a leaf's G: exactly its light's float32 R, the in_range test's), filled as
        # the float64 arrays are done with, which are then released: they set the build's peak memory.
        rec = np.empty((M, 8), np.float32)
        rec[:, 3], rec[:, 4:7], rec[:, 7] = G, axis, -1.0  # cos_o -1: every direction (and every leaf without normals)
        t = theta[~leaf] + _CONE_PAD
        rec[~leaf, 7] = np.where(t >= math.pi, -1.0, np.cos(t))
        if normals is not None:
            rec[leaves, 7] = np.where(theta[leaves] >= math.pi, -1.0, 1.0)
        g_leaf = np.where(leaf, G, 0.0)  # b: R_i below a leaf, 0 below an inner node
        del G, axis, theta, t
        self._levels = []
        for inner, _, _ in steps:  # each node's descendants SKIP levels down (or leaves above them)
            front = inner[None, :]  # (descendant, node)
            for _ in range(SKIP):
                front = np.concatenate([left[front], right[front]])
            c = np.take(center, inner, axis=0)
            reach = np.empty(front.shape, np.float32)
            for j in range(0, len(inner), _CHUNK):
                # |c_N - c_d| + b, rounded up with room for its own float64 rounding
                f = front[:, j:j + _CHUNK]
                v = np.take(center, f, axis=0)
                v -= c[j:j + _CHUNK]
                d = _length(v)
                d += g_leaf[f]
                d *= 1 + 1e-7
                reach[:, j:j + _CHUNK] = _up32(d)
            pad = _up32(_ABS + _COORD * np.abs(c).sum(axis=1))
            self._levels.append((node[inner].astype(np.int32), node[front].astype(np.int32), reach[:, :, None],
                                 pad[:, None]))
        del left, right, g_leaf
        rec[:, :3] = center
        del center
        level_of = np.empty(M, np.int64)  # preorder id -> level order (a gather is faster than a scatter)
        level_of[node] = np.arange(M)
        self.node_static = mi.Float(np.take(rec, level_of, axis=0).ravel())

    @property
    def levels(self):
        return len(self._levels)

    def refit(self, ranges):
        """Node radii from the lights' ranges (numpy float32 (lights, copies): light i's copies side
        by side), bottom-up: a leaf's radius is its light's range r, a parent's r_N = max over its
        descendants ``SKIP`` levels down of (D + b + r) inflated (module docstring), every copy at
        once. In numpy: a node's copies are one 64-byte row, and row gathers are plain copies, where
        a Dr.Jit kernel spent ~1 us per node on 8 gathers of 16-float packets."""
        radius = self._radius
        radius[self._leaf_nodes] = ranges[self._leaf_lights]
        with np.errstate(over="ignore"):  # ranges near float32's largest value: inf, which holds every point
            for ids, front, reach, pad in self._levels:
                top = radius[front[0]] + reach[0]
                for f, e in zip(front[1:], reach[1:]):
                    np.maximum(top, radius[f] + e, out=top)
                radius[ids] = top * np.float32(1 + _REL) + pad
        # The kernels read the refit radii through this array: on the CPU it maps the numpy memory
        # (no copy), on a GPU it is this pass's upload.
        self.node_radius = mi.Float(radius.ravel())

    def spheres(self, copy=0):
        """(centre, radius) per node as numpy (M, 4) float64 for copy ``copy``: a leaf's radius is
        R + r (its light's random sphere), an inner node's its refit radius (for tests)."""
        rec = np.array(self.node_static, np.float64).reshape(-1, 8)
        r = np.array(self.node_radius, np.float64).reshape(-1, self.copies)[:, copy]
        leaf = self.np_light != NO_LIGHT
        return np.c_[rec[:, :3], np.where(leaf, rec[:, 3] + r, r)]

    def traverse(self, x, test, visit, state, active):
        """The stackless walk from the root for points x, entering the nodes that ``test`` passes.

        ``enter, dist, state = test(node, topo, leaf, state)`` decides per lane (``topo`` =
        (light, skip, parent, depth) of the node, light NO_LIGHT at inner nodes; ``dist`` =
        |x - c_light| at leaves); then
        ``state = visit(state, light, leaf & enter, dist)`` is called once per node visited.
        An entered node continues at node + 1 (its left child, or for a leaf the next node, which
        is its skip), any other at its skip. ``state`` is the caller's loop state (a tuple of
        Dr.Jit arrays). Returns (state, nodes visited per lane).
        """
        tree, M = self, self.num_nodes

        def body(node, visited, state):
            topo = dr.gather(mi.Vector4u, tree.node_topology, node)
            leaf = topo.x != NO_LIGHT
            enter, dist, state = test(node, topo, leaf, state)
            state = visit(state, topo.x, leaf & enter, dist)
            node = dr.select(enter, node + 1, topo.y)
            return node, visited + 1, state

        node0 = dr.select(active, mi.UInt32(0), mi.UInt32(M))
        _, visited, state = dr.while_loop(state=(node0, mi.UInt32(0), state), cond=lambda node, v, s: node < M,
                                          body=body, labels=("node", "visited", "state"), label="sphere_tree_walk")
        return state, visited

    def enters(self, x, node, leaf, copy=None):
        """-> (entered, |x - c|) at ``node`` for points x: an inner node whose refit sphere holds x
        and whose lights do not all face away from it, a leaf whose light's random sphere holds x
        (``in_range``, as brute force) and that does not face away (``faces_away``); ``copy``: the
        copy each point walks (mi.UInt32; None: copy 0)."""
        s = dr.gather(mi.ArrayXf, self.node_static, node, shape=(8, dr.width(node)))
        c, g = mi.Point3f(s[0], s[1], s[2]), s[3]
        r = dr.gather(mi.Float, self.node_radius, copy_entry(node, self.copies, copy))
        dist = dr.norm(x - c)
        inside = dr.select(leaf, in_range(dist, g, r), dr.squared_norm(x - c) <= dr.square(r))
        away = faces_away(x, c, g, mi.Vector3f(s[4], s[5], s[6]), s[7], dr.select(leaf, _FACE_LIGHT, _FACE_NODE))
        return inside & ~away, dist

    def walk(self, x, visit, state, active, copy=None):
        """``traverse`` with the random-range test ``enters``."""
        def test(node, topo, leaf, state):
            return *self.enters(x, node, leaf, copy), state

        return self.traverse(x, test, visit, state, active)

    def contains(self, x, light, copy=None, active=True):
        """-> (the walk from x visits ``light`` as a survivor, |x - c_light|): its leaf's test alone,
        the same expressions as in the walk (an inner node on the way holds x whenever the leaf does)."""
        node = dr.gather(mi.UInt32, self.leaf_of, light, active)
        ok = active & (node != NO_LIGHT)
        entered, dist = self.enters(x, dr.select(ok, node, 0), mi.Bool(True), copy)
        return ok & entered, dist
