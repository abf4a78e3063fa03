"""Bounding-sphere tree over the lights' random spheres (the talk's "BOUNDING SPHERE TREE").

Light i's sphere in a pass has centre c_i and radius R_i + r_i (bounding radius plus random
range). The shading points of a path tracer are not on screen, so culling is a tree query: find
every light whose sphere contains x. The ranges change every pass, so the topology is built once
(on the CPU, from the centres alone) and the node spheres are refit every pass, bottom-up, one
Dr.Jit kernel per tree level.

Topology: lights sorted by Morton code, split top-down at the highest Morton bit that differs in
the range (a spatial median, as in an LBVH; the middle when all codes are equal). Layout: preorder,
so the left child of node i is i + 1 and a subtree of n leaves has 2n - 1 nodes; ``skip[i]`` is the
node after i's subtree, which makes the walk stackless: ``node = inside ? node + 1 : skip[node]``.
Leaves hold one light and are tested with the exact per-light test (``in_range``), the same
expression brute force uses, so the tree returns exactly the brute-force survivors.

With ``copies`` > 1 the tree holds that many sets of node spheres over one topology (the sampler's
xi sets, ``ranges.rotate_sets``), interleaved so that the copies of one node (and of one light's
radius) are adjacent: copy m of node j is entry j * copies + m, copy m of light i has radius
``radii[i * copies + m]``. All copies are refit by the same per-level kernels, and each point
walks the copy it is given.

Node spheres are 4-float records (centre, radius), as are the lights' (centre, bounding radius R):
a visited node costs one packet gather of its topology and one of its sphere, where separate
arrays cost a scalar gather per float (several times slower on a CPU).

``traverse`` is the one stackless walk; what decides whether a node is entered is the caller's
test: the random-range test of this module (``walk``) or the per-point roulette of
``hierarchical_rr``.
"""
import time

import numpy as np

from slc.backend import dr, mi, records

NO_LIGHT = 0xFFFFFFFF
# Node spheres are inflated so that float32 rounding in the merge can never make a node exclude a
# point that a child (or light) contains: relative to the radius (the distance test's own
# rounding), absolute, and relative to the centre's coordinates (|c|_1 * 2^-21, 16 half-ulps: the
# merged centre is rounded to float32, an error that grows with |c|, not with the radius).
_REL, _ABS, _COORD = 1e-5, 1e-6, 2.0 ** -21


def morton_codes(points):
    """30-bit Morton codes of points quantised to a 1024^3 grid over their bounding box."""
    lo, ext = points.min(axis=0), np.ptp(points, axis=0)
    q = ((points - lo) / np.where(ext > 0, ext, 1.0) * 1023.0).astype(np.uint64)

    def spread(v):
        v = (v | (v << 16)) & 0x030000FF
        v = (v | (v << 8)) & 0x0300F00F
        v = (v | (v << 4)) & 0x030C30C3
        return (v | (v << 2)) & 0x09249249

    return (spread(q[:, 0]) << 2) | (spread(q[:, 1]) << 1) | spread(q[:, 2])


def _split(codes, lo, hi):
    """Split [lo, hi) of sorted codes at the highest differing bit (middle if all are equal)."""
    a, b = int(codes[lo]), int(codes[hi - 1])
    if a == b:
        return (lo + hi) // 2
    bit = 1 << ((a ^ b).bit_length() - 1)
    prefix = (b >> (bit.bit_length() - 1)) << (bit.bit_length() - 1)  # first code with the bit set
    return int(np.searchsorted(codes[lo:hi], prefix, side="left")) + lo


def in_range(dist, bound_radius, rng):
    """The culling test of one light: its random sphere contains x (|x - c| - R < r)."""
    return dist - bound_radius < rng


def copy_entry(i, copies, copy):
    """Entry of node or light ``i`` in copy ``copy`` of a ``copies``-fold array (copy None: i)."""
    return i if copy is None else dr.fma(i, copies, copy)


def light_records(centers, bounds):
    """The lights' (centre, bounding radius R) records that ``SphereTree.walk`` tests leaves with."""
    return records((centers.x, centers.y, centers.z, bounds))


def sphere(table, i, active=True):
    """(centre, radius) of record ``i`` of a sphere table (one packet gather)."""
    s = dr.gather(mi.Vector4f, table, i, active)
    return mi.Point3f(s.x, s.y, s.z), s.w


def _merge(spheres, left, right):
    """The smallest sphere around two children's spheres, inflated (``_REL``, ``_ABS``, ``_COORD``);
    evaluated here, so that no pending gather of ``spheres`` outlives the call: a scatter into an
    array that a live unevaluated gather reads makes Dr.Jit copy the whole array first."""
    (c1, r1), (c2, r2) = sphere(spheres, left), sphere(spheres, right)
    d = dr.norm(c2 - c1)
    one_holds_two, two_holds_one = d + r2 <= r1, d + r1 <= r2
    rm = 0.5 * (d + r1 + r2)
    cm = dr.fma(c2 - c1, (rm - r1) / dr.maximum(d, 1e-30), c1)
    cm = dr.select(one_holds_two, c1, dr.select(two_holds_one, c2, cm))
    rm = dr.select(one_holds_two, r1, dr.select(two_holds_one, r2, rm))
    coord = dr.abs(cm.x) + dr.abs(cm.y) + dr.abs(cm.z)
    rm = rm * (1 + _REL) + _ABS + _COORD * coord
    merged = mi.Vector4f(cm.x, cm.y, cm.z, rm)
    dr.eval(merged)
    return merged


class SphereTree:
    """Stackless binary tree over a fixed set of lights (indices into the caller's arrays)."""

    def __init__(self, centers, lights=None, copies=1):
        t0 = time.perf_counter()
        centers = np.asarray(centers, np.float64)
        lights = np.arange(len(centers)) if lights is None else np.asarray(lights)
        n = len(lights)
        if n == 0:
            raise ValueError("a sphere tree needs at least one light")
        codes = morton_codes(centers[lights])
        order = np.argsort(codes, kind="stable")
        codes, sorted_lights = codes[order], lights[order]
        M = 2 * n - 1
        light = np.full(M, NO_LIGHT, np.uint32)
        skip = np.zeros(M, np.uint32)
        depth = np.zeros(M, np.int32)
        right = np.zeros(M, np.uint32)
        parent = np.zeros(M, np.uint32)  # the root's parent is itself (0)
        stack, nid = [(0, n, 0)], 0
        while stack:
            lo, hi, d = stack.pop()
            i = nid
            nid += 1
            depth[i] = d
            skip[i] = i + 2 * (hi - lo) - 1
            if hi - lo == 1:
                light[i] = sorted_lights[lo]
                continue
            mid = _split(codes, lo, hi)
            right[i] = i + 2 * (mid - lo)
            parent[i + 1] = parent[right[i]] = i
            stack.append((mid, hi, d + 1))  # popped after the whole left subtree
            stack.append((lo, mid, d + 1))
        self.num_nodes, self.num_lights = M, n
        self.np_light, self.np_skip, self.np_depth = light, skip, depth
        self.np_parent, self.np_right = parent, right  # right: the second child of an inner node
        self.depth = int(depth.max())
        self.node_light, self.node_parent = mi.UInt32(light), mi.UInt32(parent)
        # (light, skip, parent, depth) per node: one packet gather per step of the walk.
        self.node_topology = mi.UInt32(np.stack([light, skip, parent, depth.astype(np.uint32)], 1).ravel())
        leaves = np.nonzero(light != NO_LIGHT)[0]
        self.copies = int(copies)
        every = np.arange(self.copies, dtype=np.uint32)

        def every_copy(index):  # node (or light) indices -> that entry in every copy
            return mi.UInt32((index.astype(np.uint32)[:, None] * np.uint32(self.copies) + every).ravel())

        self._leaf_node, self._leaf_light = every_copy(leaves), every_copy(light[leaves])
        self._leaf_center = mi.UInt32(np.repeat(light[leaves], self.copies))
        self._levels = []  # deepest first: (internal nodes, left children, right children)
        for d in range(self.depth, -1, -1):
            idx = np.nonzero((depth == d) & (light == NO_LIGHT))[0].astype(np.uint32)
            if len(idx):
                self._levels.append((every_copy(idx), every_copy(idx + 1), every_copy(right[idx])))
        self.node_sphere = dr.zeros(mi.Float, 4 * M * self.copies)  # (centre, radius) per entry
        self.build_seconds = time.perf_counter() - t0

    @property
    def levels(self):
        return len(self._levels)

    def refit(self, centers, radii):
        """Node spheres from the lights' spheres (mi.Point3f over all lights, mi.Float over all
        lights of every copy), bottom-up.

        A parent's sphere is the smallest sphere around its two children's spheres, one tree level at
        a time (the talk's refit slide; a merge and a scatter kernel per level), every copy at once.
        Leaves are refit from the lights directly.
        """
        spheres = dr.zeros(mi.Float, 4 * self.num_nodes * self.copies)
        c = dr.gather(mi.Vector4f, records((centers.x, centers.y, centers.z)), self._leaf_center)
        dr.scatter(spheres, mi.Vector4f(c.x, c.y, c.z, dr.gather(mi.Float, radii, self._leaf_light)), self._leaf_node)
        dr.eval(spheres)
        for idx, left, right in self._levels:
            dr.scatter(spheres, _merge(spheres, left, right), idx)
            dr.eval(spheres)
        self.node_sphere = spheres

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

    def walk(self, x, lights, lr, visit, state, active, copy=None):
        """``traverse`` with the random-range test: enter an inner node whose refit sphere holds
        x, and a leaf whose light's random sphere does (``in_range``, as brute force); ``lights``:
        ``light_records`` (centres, bounds R), ``lr`` the ranges r of every copy; ``copy``: the copy
        each point walks (mi.UInt32; None: copy 0)."""
        tree = self

        def test(node, topo, leaf, state):
            inner, lid = ~leaf, topo.x
            c, r = sphere(tree.node_sphere, copy_entry(node, tree.copies, copy), inner)
            inside = inner & (dr.squared_norm(x - c) <= dr.square(r))
            lc, lb = sphere(lights, lid, leaf)
            dist = dr.norm(x - lc)
            hit = leaf & in_range(dist, lb, dr.gather(mi.Float, lr, copy_entry(lid, tree.copies, copy), leaf))
            return inside | hit, dist, state

        return self.traverse(x, test, visit, state, active)
