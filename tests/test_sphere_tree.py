"""The bounding-sphere tree returns exactly the brute-force survivors, before and after refits,
with and without the orientation test."""
import numpy as np
import pytest

from slc import ranges, sphere_tree
from slc.backend import dr, mi
from slc.sphere_tree import SphereTree, facing, in_cone, in_range


def _f(a):
    return mi.Float(np.ascontiguousarray(a, np.float32))


def _p(a):
    a = np.asarray(a, np.float32)
    return mi.Point3f(_f(a[:, 0]), _f(a[:, 1]), _f(a[:, 2]))


def tree_survivors(tree, x, centers, bounds, rng, copy=None, scale=None, apart=None):
    """Dense (points, lights) survivor matrix from a tree walk (scatter inside the loop); ``rng``
    holds every copy's ranges (light-major), refit here (``apart``: the (light, copy) pairs kept
    out of the tree), ``copy`` the copy each point walks, ``scale`` each point's range scale."""
    n_pts, n_lights = len(x), len(centers)
    out = dr.zeros(mi.UInt32, n_pts * n_lights)
    lane = dr.arange(mi.UInt32, n_pts)
    tree.refit(np.asarray(rng, np.float32).reshape(n_lights, -1), apart=apart)

    def visit(state, light, hit, dist):
        dr.scatter_add(out, mi.UInt32(1), lane * n_lights + light, hit)
        return state

    _, visited = tree.walk(_p(x), visit, (mi.UInt32(0),), mi.Bool(True), None if copy is None else mi.UInt32(copy),
                           scale=None if scale is None else _f(scale))
    dr.eval(out)
    return np.array(out).reshape(n_pts, n_lights), np.array(visited)


def brute_survivors(x, centers, bounds, rng, normals=None, cone=None, scale=None):
    """The same float32 tests, evaluated for every (point, light) pair in Dr.Jit: in range (times
    the point's ``scale``), and (with ``normals``, ``cone`` per light: 1 one-sided, -1 every
    direction) not facing away."""
    n_pts, n_lights = len(x), len(centers)
    i = dr.arange(mi.UInt32, n_pts * n_lights)
    xp, lid = i // n_lights, i % n_lights
    px, c, R = dr.gather(mi.Point3f, _p(x), xp), dr.gather(mi.Point3f, _p(centers), lid), dr.gather(mi.Float, _f(bounds), lid)
    r = dr.gather(mi.Float, _f(rng), lid)
    if scale is not None:
        r = dr.gather(mi.Float, _f(scale), xp) * r
    d2 = dr.squared_norm(px - c)
    hit = in_range(d2, R, r)
    if normals is not None:
        w = dr.gather(mi.Vector3f, mi.Vector3f(_p(normals)), lid)
        hit &= in_cone(dr.sqrt(d2), R, r, facing(px, c, R, w, dr.gather(mi.Float, _f(cone), lid) > 0))
    return np.array(mi.UInt32(hit)).reshape(n_pts, n_lights)


def check(centers, bounds, r_t, passes=3, n_pts=300, seed=0, x=None, normals=None, cone=None, scale=None):
    rng_np = np.random.default_rng(seed)
    lo, hi = centers.min(0) - 1, centers.max(0) + 1
    if x is None:
        x = rng_np.uniform(lo, hi, (n_pts, 3))
        x[: n_pts // 4] = centers[rng_np.integers(0, len(centers), n_pts // 4)]  # points at the lights too
    angles = None if cone is None else np.where(cone < 0, np.pi, 0.0)
    tree = SphereTree(centers, radii=bounds, normals=normals, cone_angles=angles)
    total = 0
    for p in range(passes):
        r = ranges.random_range(r_t, ranges.draw_xi(len(centers), seed, p)).astype(np.float32)
        got, visited = tree_survivors(tree, x, centers, bounds, r, scale=scale)
        want = brute_survivors(x, centers, bounds, r, normals, cone, scale)
        assert np.array_equal(got, want), f"pass {p}: {np.sum(got != want)} (point, light) pairs differ"
        assert visited.max() <= tree.num_nodes
        total += want.sum()
    return total


def test_every_copy_equals_brute_force_with_its_own_ranges():
    """A tree of 5 copies (one per xi set), all refit at once: a point walking copy m gets exactly
    the brute-force survivors of set m's ranges, whatever copies its neighbouring lanes walk."""
    rng = np.random.default_rng(4)
    n, copies, n_pts = 300, 5, 400
    c, bounds, r_t = rng.uniform(-5, 5, (n, 3)), rng.uniform(0, 0.2, n), rng.uniform(0.05, 1.0, n)
    v = ranges.rotate_sets(ranges.one_minus_xi(n, 9, 2), copies)  # (copies, n)
    r = ranges.range_from_survival(r_t, v).astype(np.float32)
    tree = SphereTree(c, copies=copies, radii=bounds)
    x = rng.uniform(-6, 6, (n_pts, 3))
    copy = rng.integers(0, copies, n_pts).astype(np.uint32)
    got, _ = tree_survivors(tree, x, c, bounds, r.T.ravel(), copy)
    want = np.stack([brute_survivors(x, c, bounds, r[m]) for m in range(copies)])[copy, np.arange(n_pts)]
    assert want.sum() > n_pts and np.array_equal(got, want)


@pytest.mark.parametrize("slots", [3, 32])
def test_lights_apart_from_the_tree_equal_brute_force(slots):
    """Lights kept out of the tree in some copies (the walk tests them after the tree; a copy with
    more than ``apart_slots`` keeps the rest in the tree): with 5 copies, scaled ranges and one-sided
    lights, every point gets exactly the brute-force survivors of its copy's ranges."""
    rng = np.random.default_rng(8)
    n, copies, n_pts = 200, 5, 300
    c, bounds, r_t = rng.uniform(-5, 5, (n, 3)), rng.uniform(0, 0.2, n), rng.uniform(0.2, 2.0, n)
    _, _, nrm, cone = _facing_lights(n, rng, 0.5)
    angles = np.where(cone < 0, np.pi, 0.0)
    v = ranges.rotate_sets(ranges.one_minus_xi(n, 5, 1), copies)  # (copies, n)
    r = ranges.range_from_survival(r_t, v).astype(np.float32)
    apart = (v.T < 0.15) | (rng.uniform(size=(n, copies)) < 0.03)
    assert apart.sum(axis=0).max() > slots or slots == 32
    tree = SphereTree(c, copies=copies, radii=bounds, normals=nrm, cone_angles=angles, apart_slots=slots)
    x = np.concatenate([rng.uniform(-6, 6, (n_pts - 50, 3)), c[:50]])
    copy = rng.integers(0, copies, n_pts).astype(np.uint32)
    s = rng.uniform(0, 1, n_pts).astype(np.float32)
    got, _ = tree_survivors(tree, x, c, bounds, r.T.ravel(), copy, scale=s, apart=apart)
    want = np.stack([brute_survivors(x, c, bounds, r[m], nrm, cone, s) for m in range(copies)])[copy, np.arange(n_pts)]
    assert want.sum() > n_pts and np.array_equal(got, want)


def test_refit_in_leaf_order_equals_refit_by_light_index():
    """``refit(..., leaf_order=True)`` with the rows of ``leaf_lights`` (how the sampler refits)
    gives bit for bit the radii of a refit by light index, for every copy; negative control: rows
    by light index given as leaf order give other radii."""
    rng = np.random.default_rng(12)
    n, copies = 2000, 3
    c, bounds = rng.uniform(-5, 5, (n, 3)), rng.uniform(0, 0.2, n)
    r = rng.uniform(0.01, 2.0, (n, copies)).astype(np.float32)
    tree = SphereTree(c, copies=copies, radii=bounds)
    tree.refit(r)
    by_index = np.array(tree.node_radius).copy()
    tree.refit(np.ascontiguousarray(r[tree.leaf_lights]), leaf_order=True)
    assert np.array_equal(np.array(tree.node_radius), by_index)
    tree.refit(r, leaf_order=True)
    assert not np.array_equal(np.array(tree.node_radius), by_index)


def reference_refit(tree, ranges, apart_lanes=()):
    """The refit in numpy, step by step from the tree's steps: every radius r_N = max over its
    front of (r_d + reach), NaN skipped (np.fmax), times (1 + _REL), plus pad, in float32."""
    M, copies = tree.num_nodes, tree.copies
    radius = np.zeros((M, copies), np.float32)
    r = np.array(ranges, np.float32).reshape(-1, copies).copy()
    r.reshape(-1)[list(apart_lanes)] = np.nan
    radius[np.array(tree._leaf_index)] = r
    with np.errstate(over="ignore", invalid="ignore"):
        for ids, fronts, reaches, pad in tree._steps:
            top = np.full((dr.width(ids), copies), np.nan, np.float32)
            for f, g in zip(fronts, reaches):
                top = np.fmax(top, radius[np.array(f)] + np.array(g)[:, None])
            radius[np.array(ids)] = top * np.float32(1 + sphere_tree._REL) + np.array(pad)[:, None]
    return radius


@pytest.mark.parametrize("copies", [1, 3, 16])
def test_refit_equals_a_numpy_reference(copies):
    """The Dr.Jit refit (one kernel per step) gives bit for bit the radii of the same steps in numpy
    with np.fmax, for 1, 3 and 16 copies, ranges near float32's largest value (inf above them), lights
    kept apart (NaN, skipped: a node above them still holds its other lights) and a node whose
    lights are all apart (NaN); the caller's ranges are left as they were."""
    rng = np.random.default_rng(13)
    n = 3000
    c, bounds = rng.uniform(-5, 5, (n, 3)), rng.uniform(0, 0.2, n)
    tree = SphereTree(c, copies=copies, radii=bounds, apart_slots=8)
    r = rng.uniform(0.01, 2.0, (n, copies)).astype(np.float32)
    r[tree.leaf_lights[:5]] = np.finfo(np.float32).max
    ordered = np.ascontiguousarray(r[tree.leaf_lights])
    par = tree.np_parent[tree._leaf_nodes]
    i = int(np.flatnonzero(par[:-1] == par[1:])[3])  # leaves i and i + 1: the two children of one node
    apart = np.zeros_like(ordered, bool)
    apart[[i, i + 1, 40], :] = True
    kept = np.array(tree.node_radius)
    given = mi.Float(ordered.ravel())
    tree.refit(given, leaf_order=True, apart=mi.Bool(apart.ravel()))
    got = np.array(tree.node_radius).reshape(-1, copies)[:tree.num_nodes]
    want = reference_refit(tree, ordered, np.flatnonzero(apart))
    assert np.isinf(got).any() and np.isnan(got).any() and not np.isnan(got[0]).any()
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    assert np.array_equal(np.array(given), ordered.ravel()) and not np.array_equal(kept, np.array(tree.node_radius))
    tree.node_radius = dr.full(mi.Float, np.nan, dr.width(tree.node_radius))  # a refit overwrites every node
    tree.refit(r)
    got = np.array(tree.node_radius).reshape(-1, copies)[:tree.num_nodes]
    assert np.array_equal(got.view(np.uint32), reference_refit(tree, ordered).view(np.uint32))


def test_random_lights_equal_brute_force():
    rng = np.random.default_rng(1)
    c = rng.uniform(-5, 5, (500, 3))
    n = check(c, rng.uniform(0, 0.2, 500), rng.uniform(0.05, 1.5, 500))
    assert n > 0  # the check saw survivors


@pytest.mark.parametrize("case", ["one_point", "one_light", "line", "huge_and_tiny"])
def test_degenerate_light_sets(case):
    rng = np.random.default_rng(2)
    if case == "one_point":
        c = np.tile([[0.3, -0.2, 1.0]], (64, 1))
    elif case == "one_light":
        c = np.array([[1.0, 2.0, 3.0]])
    elif case == "line":
        c = np.c_[np.linspace(-3, 3, 100), np.zeros(100), np.zeros(100)]
    else:
        c = rng.uniform(-1, 1, (200, 3))
    n = len(c)
    bounds = rng.uniform(0, 0.05, n)
    r_t = rng.uniform(0.1, 1.0, n) if case != "huge_and_tiny" else np.where(np.arange(n) % 2, 1e-4, 50.0)
    check(c, bounds, r_t)


def test_refit_follows_new_ranges():
    """After a refit with other ranges the walk sees the new survivors, not the old ones."""
    rng = np.random.default_rng(3)
    c = rng.uniform(-2, 2, (128, 3))
    b = np.zeros(128)
    x = rng.uniform(-2, 2, (200, 3))
    tree = SphereTree(c)
    small, large = np.full(128, 0.01, np.float32), np.full(128, 10.0, np.float32)
    assert tree_survivors(tree, x, c, b, large)[0].all()
    got, _ = tree_survivors(tree, x, c, b, small)
    assert np.array_equal(got, brute_survivors(x, c, b, small))
    assert got.sum() < 10


def _far_lights(offset, n=400, seed=6):
    """Lights far from the origin, and points just inside their first pass's random spheres
    (where a node sphere that is too small loses survivors)."""
    rng = np.random.default_rng(seed)
    c, b, r_t = offset + rng.uniform(-3, 3, (n, 3)), rng.uniform(0, 1e-3, n), rng.uniform(1e-3, 0.05, n)
    r = ranges.random_range(r_t, ranges.draw_xi(n, 0, 0))
    u = rng.normal(size=(n, 3))
    x = c + u / np.linalg.norm(u, axis=1, keepdims=True) * ((b + r) * (1 - 1e-4))[:, None]
    return c, b, r_t, np.concatenate([x, rng.uniform(c.min(0), c.max(0), (100, 3))])


@pytest.mark.parametrize("offset", [1e3, 1e4])
def test_far_coordinates_small_radii_equal_brute_force(offset):
    """Coordinates of 10^3-10^4 with radii of 10^-3: the merged centres' float32 rounding grows
    with |c|, and the margin must cover it."""
    c, b, r_t, x = _far_lights(offset)
    assert check(c, b, r_t, passes=1, x=x) > 0


def _scales(n, rng):
    """Range scales in [0, 1]: uniform, and the edge cases 0, 1, 1 - 1 ulp and tiny ones."""
    s = rng.uniform(0, 1, n).astype(np.float32)
    s[:4] = [0.0, 1.0, np.nextafter(np.float32(1), np.float32(0)), 1e-6]
    s[4:n // 4] = 1.0
    return s


@pytest.mark.parametrize("offset", [0.0, 1e4])
def test_scaled_ranges_equal_brute_force(offset):
    """Each point walking with its own range scale s in [0, 1] (inner nodes test the chord
    G + s (r_N - G)) gets exactly the brute-force survivors of the ranges times s: lights spread
    out and far-off lights with points just inside their unscaled spheres."""
    rng = np.random.default_rng(11)
    if offset:
        c, b, r_t, x = _far_lights(offset)
    else:
        c, b, r_t = rng.uniform(-5, 5, (500, 3)), rng.uniform(0, 0.2, 500), rng.uniform(0.05, 1.5, 500)
        x = rng.uniform(-6, 6, (400, 3))
        x[:100] = c[rng.integers(0, len(c), 100)]
    scale = _scales(len(x), rng)
    scaled = check(c, b, r_t, passes=2, x=x, scale=scale)
    assert 0 < scaled < check(c, b, r_t, passes=2, x=x)  # the scale removed survivors, not all


def test_scaled_inner_test_without_its_chord_loses_survivors(monkeypatch):
    """Negative control: testing inner nodes with s r_N (the chord without G) is too small a sphere
    and the tree misses survivors that brute force finds."""
    import slc.sphere_tree as st
    real = st.SphereTree.enters

    def shrunk(self, x, node, record, leaf, copy=None, distance=True, scale=None):
        g = dr.select(leaf, record[3], 0.0)  # inner nodes' G dropped, leaves' R kept
        return real(self, x, node, [*record[:3], g, *record[4:]], leaf, copy, distance, scale)

    monkeypatch.setattr(st.SphereTree, "enters", shrunk)
    rng = np.random.default_rng(11)
    c, b, r_t = rng.uniform(-5, 5, (500, 3)), rng.uniform(0, 0.2, 500), rng.uniform(0.05, 1.5, 500)
    x = rng.uniform(-6, 6, (400, 3))
    with pytest.raises(AssertionError, match="pairs differ"):
        check(c, b, r_t, passes=2, x=x, scale=_scales(len(x), rng))


def _contained_shortfall(offset):
    """Largest amount (float64) by which a refit node sphere misses a light sphere below it."""
    from slc.sphere_tree import NO_LIGHT
    c, b, r_t, _ = _far_lights(offset)
    r = ranges.random_range(r_t, ranges.draw_xi(len(c), 0, 0)).astype(np.float32)
    tree = SphereTree(c, radii=b)
    radii = b.astype(np.float32).astype(np.float64) + r
    tree.refit(r.reshape(-1, 1))
    spheres = tree.spheres()
    nc, nr = spheres[:, :3], spheres[:, 3]
    c32 = c.astype(np.float32).astype(np.float64)
    worst = -np.inf
    for i in range(tree.num_nodes):
        below = tree.np_light[i:tree.np_skip[i]]
        below = below[below != NO_LIGHT]
        worst = max(worst, float(np.max(np.linalg.norm(c32[below] - nc[i], axis=1) + radii[below] - nr[i])))
    return worst


@pytest.mark.parametrize("offset", [1e3, 1e4])
def test_far_node_spheres_hold_their_lights(offset):
    assert _contained_shortfall(offset) <= 0


def _facing_lights(n, rng, spread):
    """Triangle-like lights with unit normals: all facing down (``spread`` 0) or scattered by
    ``spread``, and a few that light every direction (cone -1)."""
    c = rng.uniform(-4, 4, (n, 3))
    nrm = np.array([0.0, -1.0, 0.0]) + spread * rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    cone = np.where(rng.random(n) < 0.05, -1.0, 1.0)
    return c, rng.uniform(0, 0.1, n), nrm, cone


@pytest.mark.parametrize("spread", [0.0, 0.3, 10.0])
def test_orientation_culling_equals_brute_force(spread):
    """With one-sided lights the tree still returns exactly the brute-force survivors (in range and
    not facing away), and the orientation test removes survivors that the range test keeps."""
    rng = np.random.default_rng(5)
    c, b, nrm, cone = _facing_lights(400, rng, spread)
    r_t = rng.uniform(0.3, 2.0, len(c))
    x = np.concatenate([rng.uniform(-5, 5, (300, 3)), c + 1e-3 * rng.normal(size=c.shape)])
    kept = check(c, b, r_t, passes=2, x=x, normals=nrm, cone=cone)
    r = ranges.random_range(r_t, ranges.draw_xi(len(c), 0, 0)).astype(np.float32)
    assert brute_survivors(x, c, b, r).sum() > brute_survivors(x, c, b, r, nrm, cone).sum() > 0 < kept


def test_lights_culled_by_orientation_cannot_light_the_point():
    """Every (point, light) pair the orientation test removes has the point behind the plane of
    every point of the light's bounding sphere: the light's contribution there is exactly 0."""
    rng = np.random.default_rng(6)
    c, b, nrm, cone = _facing_lights(300, rng, 0.5)
    x = rng.uniform(-5, 5, (400, 3))
    big = np.full(len(c), 1e6, np.float32)
    culled = (brute_survivors(x, c, b, big) == 1) & (brute_survivors(x, c, b, big, nrm, cone) == 0)
    assert culled.sum() > 1000
    p, li = np.nonzero(culled)
    assert np.all(cone[li] > 0)
    assert np.all(np.sum((x[p] - c[li]) * nrm[li], axis=1) + b[li] < 0)


def reference_split(p, reach, rt, normal=None):
    """``cost_splits`` for one node, spelled out: -> the right side (bool per light), or None."""
    from slc.sphere_tree import FACING_SHARE
    lo, hi = p.min(axis=0), p.max(axis=0)
    cands = [p[:, a] >= 0.5 * (lo[a] + hi[a]) for a in range(3)]
    if rt is not None:
        cands.append(rt >= np.sqrt(rt.min() * rt.max()))
    if normal is not None:  # the class of a light's normal: axis and sign of its largest component
        cls = [6 if np.isnan(n[0]) else 2 * int(np.argmax(np.abs(n))) + int(n[np.argmax(np.abs(n))] > 0)
               for n in normal]
        cands.append(np.array(cls) > min(cls))
    best, choice = np.inf, None
    for j, right in enumerate(cands):
        if right.all() or not right.any():
            continue
        cost, uniform = 0.0, []
        for side in (~right, right):
            e = p[side].max(axis=0) - p[side].min(axis=0)
            h = 0.5 * np.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            one = (normal is not None and side.sum() > 1
                   and bool(np.all(normal[side].max(axis=0) - normal[side].min(axis=0) == 0)))
            uniform.append(one)
            cost = cost + side.sum() * (h + reach[side].max()) * (h + reach[side].max()) * (FACING_SHARE if one else 1.0)
        if normal is not None and j == len(cands) - 1 and not any(uniform):
            continue  # the class split only where it gives a side of one normal
        if cost < best:
            best, choice = cost, right
    return choice


def reference_build(centers, lights, radii, normals, cone_angles, ranges=None, cost=True):
    """The build spelled out one node at a time (recursive, preorder), the same float arithmetic
    (``cost``: split by ``reference_split``, else at the highest differing Morton bit):
    -> (topology (light, skip, parent, depth) per node, 8-word record per node, {inner node:
    (front, reach, pad)} of the refit)."""
    from slc.sphere_tree import _ABS, _COORD, _REL, INNER, NO_LIGHT, ONE_SIDED, SKIP, _length, _up32, morton_codes
    one_sided = np.asarray(cone_angles) < np.pi
    normal = np.where(one_sided[:, None], np.asarray(normals, np.float32).astype(np.float64), np.nan)
    order = np.argsort(morton_codes(centers[lights]), kind="stable")
    codes, lights = morton_codes(centers[lights])[order], lights[order]
    reach = radii[lights] + (0.0 if ranges is None else np.sqrt(2) * ranges[lights])
    f32 = lambda a: np.float32(a).astype(np.float64)  # noqa: E731
    topo, kids, box = [], {}, {}

    def build(seq, depth, parent):  # seq: positions in Morton order, each side kept in that order
        i = len(topo)
        topo.append([NO_LIGHT, 0, parent, depth])
        if len(seq) == 1:
            topo[i][0], topo[i][1] = lights[seq[0]], i + 1
            box[i] = (f32(centers[lights[seq[0]]]), f32(centers[lights[seq[0]]]))  # the light's float32 centre
            return i
        right = reference_split(centers[lights[seq]], reach[seq], None if ranges is None else ranges[lights[seq]],
                                normal[lights[seq]]) if cost else None
        if right is None:  # no candidate divides it: the highest differing Morton bit
            a, b = int(codes[seq[0]]), int(codes[seq[-1]])
            bit = (a ^ b).bit_length() - 1
            right = np.arange(len(seq)) >= (len(seq) // 2 if a == b else
                                            next(j for j in range(len(seq)) if int(codes[seq[j]]) >> bit & 1))
        kids[i] = (build(seq[~right], depth + 1, i), build(seq[right], depth + 1, i))
        topo[i][1] = len(topo)
        box[i] = tuple(f(box[kids[i][0]][k], box[kids[i][1]][k]) for k, f in enumerate((np.minimum, np.maximum)))
        return i

    build(np.arange(len(lights)), 0, 0)
    M = len(topo)
    center = [f32(0.5 * (box[i][0] + box[i][1])) for i in range(M)]
    G, axis, flag = np.zeros(M), np.zeros((M, 3)), np.zeros(M)  # inner nodes: zeros
    for i in range(M):
        if i not in kids:
            G[i] = f32(radii[topo[i][0]])
            axis[i], flag[i] = normals[topo[i][0]], cone_angles[topo[i][0]] < np.pi
    refit = {}
    for i in kids:
        front = []
        for r in range(2 ** SKIP):  # bit j of r: the child taken at step j
            node = i
            for j in range(SKIP):
                node = node if node not in kids else kids[node][r >> j & 1]
            front.append(node)
        reach = [_up32((_length(center[d] - center[i]) + (0.0 if d in kids else G[d])) * (1 + 1e-7)) for d in front]
        refit[i] = (front, reach, _up32(_ABS + _COORD * np.abs(center[i]).sum()))
    # An inner node's word 3: its refit radius with every range 0 (deepest first, in float32 as refit).
    zero = np.zeros(M, np.float32)
    for i in sorted(kids, key=lambda i: -topo[i][3]):
        front, reach, pad = refit[i]
        top = max(np.float32(reach[j]) + zero[d] for j, d in enumerate(front)) * np.float32(1 + _REL)
        zero[i] = top + np.float32(pad)
    G = np.where([i in kids for i in range(M)], zero, G)
    # An inner node whose lights are all one-sided with one float32 normal: that normal, 2 G, the flag.
    for i in sorted(kids, key=lambda i: -topo[i][3]):
        a, b = kids[i]
        if flag[a] and flag[b] and np.array_equal(np.float32(axis[a]), np.float32(axis[b])):
            axis[i], flag[i], G[i] = axis[a], 1, 2 * np.float32(G[i])
    static = np.array([[*center[i], G[i], *axis[i], 0] for i in range(M)], np.float32)
    word = static.view(np.uint32)
    for i in range(M):  # a leaf's light, an inner node's skip and INNER; the one-sided bit
        word[i, 7] = (topo[i][0] if i not in kids else INNER | topo[i][1]) | (ONE_SIDED if flag[i] else 0)
    return np.array(topo, np.uint32), static, refit


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("cost", [True, False])
def test_build_equals_a_node_by_node_reference(seed, cost, monkeypatch):
    """The vectorised build (level by level, in level order) gives the reference's tree bit for
    bit: topology, node records, each inner node's refit front (cut where it is all leaves), reach
    and pad, each light's leaf; with cost splits, and with Morton splits (the build of large trees)."""
    if not cost:
        monkeypatch.setattr(sphere_tree, "COST_SPLIT_LIGHTS", 0)
    rng = np.random.default_rng(seed)
    n = [1, 2, 37, 300][seed]
    c = rng.uniform(-5, 5, (n, 3)) * 10.0 ** rng.uniform(-2, 3)
    c[rng.integers(0, n, n // 3)] = c[0]  # equal centres (equal codes: split in the middle)
    c, b, nrm, cone = c, rng.uniform(0, 0.2, n), *_facing_lights(n, rng, 0.5)[2:]
    angles = np.where(cone < 0, np.pi, 0.0)
    live = np.sort(rng.choice(n, max(1, n - n // 5), replace=False))
    r_t = None if seed % 2 else rng.uniform(0.01, 1.0, n) ** 3  # the ranges' split too
    tree = SphereTree(c, live, radii=b, normals=nrm, cone_angles=angles, ranges=r_t)
    topo, static, refit = reference_build(c, live, b, nrm, angles, r_t, cost)
    assert np.array_equal(np.stack([tree.np_light, tree.np_skip, tree.np_parent, tree.np_depth], 1), topo)
    assert np.array_equal(np.array(tree.node_record).reshape(-1, 8).view(np.uint32), static.view(np.uint32))
    got = {}
    for step in tree._steps:  # a front of w < 2^SKIP leaves stands for itself repeated
        ids, front, reach, pad = np.array(step[0]), np.stack([np.array(f) for f in step[1]]), \
            np.stack([np.array(r) for r in step[2]]), np.array(step[3])
        for k, i in enumerate(ids):
            rep = len(refit[int(i)][0]) // len(front)
            got[int(i)] = (np.tile(front[:, k], rep).tolist(), np.tile(reach[:, k], rep).tolist(), float(pad[k]))
    assert got == {i: (f, [float(v) for v in r], float(p)) for i, (f, r, p) in refit.items()}


def test_emission_cosine_survival_happens_with_its_probability():
    """A one-sided light survives at x iff ``in_range`` and ``in_cone`` pass for its random range
    r = r_t / sqrt(v): over a grid of v = (j + 1/2) / n, the share of survivals is the sampler's
    p = min(1, r_t^2 min(1, s / d) / d^2) (``ranges.survival_probability``) to 1 / n, at grazing
    angles, in front and behind; the cosine makes p smaller than the sphere's alone."""
    rng = np.random.default_rng(21)
    c, b, nrm, cone = _facing_lights(60, rng, 0.4)
    x = rng.uniform(-5, 5, (200, 3))
    r_t = rng.uniform(0.5, 4.0, len(c))
    n = 4096
    i = np.arange(len(x) * len(c))
    xp, li = _p(x[i // len(c)]), i % len(c)
    cc, R, w = _p(c[li]), _f(b[li]), mi.Vector3f(_p(nrm[li]))
    d2 = dr.squared_norm(xp - cc)
    s = facing(xp, cc, R, w, _f(cone[li]) > 0)
    count = np.zeros(len(i))
    for j in range(n):
        r = _f(r_t[li] / np.sqrt((j + 0.5) / n))
        count += np.array(in_range(d2, R, r) & in_cone(dr.sqrt(d2), R, r, s))
    d = ranges.sphere_distance(dr.sqrt(d2), R)
    p = np.array(ranges.survival_probability(d, _f(r_t[li]), s))
    sphere_only = np.array(ranges.survival_probability(d, _f(r_t[li])))
    assert np.max(np.abs(count / n - p)) <= 1.5 / n
    assert np.sum((p > 0) & (p < 1)) > 2000 and np.sum(p < 0.5 * sphere_only) > 500 and np.sum(p == 0) > 500


def test_sphere_shape_equals_brute_force_facing_only():
    """``cosine=False`` (``range_shape='sphere'``): a one-sided leaf is culled only when it faces
    away, and the tree still returns exactly brute force's survivors, which then outnumber those of
    the cosine test at the same ranges."""
    rng = np.random.default_rng(23)
    c, b, nrm, cone = _facing_lights(300, rng, 0.3)
    r = ranges.random_range(rng.uniform(0.3, 2.0, len(c)), ranges.draw_xi(len(c), 3, 0)).astype(np.float32)
    x = rng.uniform(-5, 5, (300, 3))
    tree = SphereTree(c, radii=b, normals=nrm, cone_angles=np.where(cone < 0, np.pi, 0.0), cosine=False)
    got, _ = tree_survivors(tree, x, c, b, r)
    n_pts, n = len(x), len(c)
    i = dr.arange(mi.UInt32, n_pts * n)
    px, cc = dr.gather(mi.Point3f, _p(x), i // n), dr.gather(mi.Point3f, _p(c), i % n)
    R, rr = dr.gather(mi.Float, _f(b), i % n), dr.gather(mi.Float, _f(r), i % n)
    w = dr.gather(mi.Vector3f, mi.Vector3f(_p(nrm)), i % n)
    hit = in_range(dr.squared_norm(px - cc), R, rr) & (facing(px, cc, R, w, dr.gather(mi.Float, _f(cone), i % n) > 0) > 0)
    want = np.array(mi.UInt32(hit)).reshape(n_pts, n)
    assert np.array_equal(got, want)
    assert want.sum() > brute_survivors(x, c, b, r, nrm, cone).sum() > 0


def test_up32_is_at_or_above_and_close():
    """``_up32`` never rounds below its float64 input, subnormal inputs and 0 included, and stays
    within two float32 steps of it (of 2^-125 below the normal numbers); negative control: rounding
    to nearest goes below for some."""
    from slc.sphere_tree import _up32
    rng = np.random.default_rng(21)
    v = rng.uniform(0, 1, 100000) * 10.0 ** rng.uniform(-40, 38, 100000)
    v = np.concatenate([v, [0.0, 1e-45, 1e-40, 2.0 ** -126, 2.0 ** -126 * (1 - 1e-9), 1.0, 3e38]])
    f = _up32(v)
    assert f.dtype == np.float32 and np.all(f.astype(np.float64) >= v)
    near = v.astype(np.float32)
    two_up = np.nextafter(np.nextafter(near, np.float32(np.inf)), np.float32(np.inf))
    normal = v >= 2.0 ** -126
    assert np.all(f[normal] <= two_up[normal]) and np.all(f[~normal] <= 2.0 ** -125)
    assert np.any(near.astype(np.float64) < v)


def test_morton_splits_over_sorted_codes_equal_the_per_segment_search():
    """In codes sorted as a whole (the Morton build's), one search in them gives the left sizes
    of the per-segment search, segments of equal codes included."""
    from slc.sphere_tree import morton_splits
    rng = np.random.default_rng(22)
    codes = np.sort(rng.integers(0, 1 << 30, 5000).astype(np.uint64))
    codes[100:140] = codes[100]
    cuts = np.unique(np.concatenate([[0, 5000], rng.integers(1, 5000, 300), [100, 140]]))
    starts, counts = cuts[:-1], np.diff(cuts)
    want = morton_splits(codes, starts, counts)
    assert np.array_equal(morton_splits(codes, starts, counts, ordered=True), want)
    assert np.all((want > 0) & (want < counts) | (counts == 1))


def _blade_signs(rng, n_signs=6, cells=40):
    """Blade signs: back-to-back panels of small one-sided lights 1 cm apart, facing +x and -x."""
    c, nrm = [], []
    for _ in range(n_signs):
        at = rng.uniform(-4, 4, 3)
        face = at + np.c_[np.zeros(cells), rng.uniform(0, 0.5, cells), rng.uniform(0, 1.0, cells)]
        for sign in (1.0, -1.0):
            c.append(face + [0.005 * sign, 0, 0])
            nrm.append(np.tile([sign, 0.0, 0.0], (cells, 1)))
    return np.concatenate(c), np.concatenate(nrm)


def test_nodes_of_one_normal_cull_and_equal_brute_force(monkeypatch):
    """Nodes whose lights share one normal test that orientation themselves (``enters``): the walk
    returns exactly the brute-force survivors, scaled ranges included, with fewer nodes than with
    the nodes' test switched off; negative control: the node test without its reach 2 G misses
    survivors."""
    from slc.sphere_tree import INNER, ONE_SIDED
    rng = np.random.default_rng(31)
    c, nrm = _blade_signs(rng)
    b, cone = np.full(len(c), 0.02), np.ones(len(c))
    r_t = rng.uniform(0.3, 1.5, len(c))
    x = np.concatenate([rng.uniform(-6, 6, (300, 3)), c + 0.05 * rng.normal(size=c.shape)])
    tree = SphereTree(c, radii=b, normals=nrm, cone_angles=np.zeros(len(c)), ranges=r_t)
    assert tree.facing_nodes > len(c) // 2
    r = ranges.random_range(r_t, ranges.draw_xi(len(c), 0, 0)).astype(np.float32)
    s = _scales(len(x), rng)
    for scale in (None, s):
        got, _ = tree_survivors(tree, x, c, b, r, scale=scale)
        assert np.array_equal(got, brute_survivors(x, c, b, r, nrm, cone, scale))
    _, visited = tree_survivors(tree, x, c, b, r)
    tree.set_facing(False)
    _, plain = tree_survivors(tree, x, c, b, r)
    tree.set_facing(True)
    assert visited.mean() < 0.8 * plain.mean()
    rec = np.array(tree.node_record).reshape(-1, 8)
    word = rec.view(np.uint32)
    tight = rec.copy()
    tight[(word[:, 7] & INNER != 0) & (word[:, 7] >= ONE_SIDED), 3] = 0.0
    monkeypatch.setattr(tree, "refit", lambda *a, **k: None)  # keep this record through the walk
    tree.node_record = mi.Float(tight.ravel())
    got, _ = tree_survivors(tree, x, c, b, r)
    assert not np.array_equal(got, brute_survivors(x, c, b, r, nrm, cone))


def test_set_facing_keeps_the_survivors_and_round_trips():
    """Switching the nodes' orientation test off and on again gives the records back bit for bit,
    and the same survivors either way (only the nodes visited differ)."""
    rng = np.random.default_rng(32)
    c, nrm = _blade_signs(rng)
    b, r_t = np.full(len(c), 0.02), rng.uniform(0.3, 1.5, len(c))
    tree = SphereTree(c, radii=b, normals=nrm, cone_angles=np.zeros(len(c)), ranges=r_t)
    r = ranges.random_range(r_t, ranges.draw_xi(len(c), 1, 0)).astype(np.float32)
    x = np.concatenate([rng.uniform(-6, 6, (200, 3)), c + 0.05 * rng.normal(size=c.shape)])
    before = np.array(tree.node_record).copy()
    on, v_on = tree_survivors(tree, x, c, b, r)
    tree.set_facing(False)
    off, v_off = tree_survivors(tree, x, c, b, r)
    tree.set_facing(True)
    assert np.array_equal(np.array(tree.node_record).view(np.uint32), before.view(np.uint32))
    assert np.array_equal(on, off) and v_on.mean() < v_off.mean()
