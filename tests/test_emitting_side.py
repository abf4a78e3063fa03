"""The side a triangle light emits to is Mitsuba's: its shading normal's (the interpolated vertex
normal where the mesh has vertex normals, negated with flip_normals), not its winding's.

A room lit by three quads half-way up: one whose vertex normals point down against an upward
winding, one with flip_normals whose vertex normals point up against the same winding flipped (so
it lights the ceiling), and a control whose normals agree with its winding. ``slc_path`` with every
light sampler against Mitsuba's ``path`` (independent code), block means within the measured
standard error (as in test_path_vs_mitsuba.py); a negative control shows the same check fails when
the lights follow the winding; and the sampled points' emitting side equals Mitsuba's shading
normal at the same points, on a curved quad whose vertex normals differ.
"""
from functools import lru_cache

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.light_bounds import light_bounds
from slc.scenes.geometry import area_emitter, boxes, camera, diffuse, mesh
from stattest import assert_unbiased, block_means

RUNS, SPP, BLOCK, RES, DEPTH = 24, 64, 4, (24, 24), 2
SAMPLERS = ("uniform", "power", "bvh", "slc")
OPTIONS = {"slc": {"tolerance": 0.05}}


def quad_with_normals(name, center, half, up, normals, emitter, flip_normals=False):
    """A horizontal quad wound with its face normal along +y (``up``) or -y, whose four vertex
    normals are ``normals`` (one (3,) vector, or (4, 3))."""
    x, z = center[0], center[2]
    V = np.array([[x - half, center[1], z - half], [x + half, center[1], z - half],
                  [x + half, center[1], z + half], [x - half, center[1], z + half]], np.float32)
    F = np.array([[0, 2, 1], [0, 3, 2]] if up else [[0, 1, 2], [0, 2, 3]], np.uint32)
    props = mi.Properties()
    if flip_normals:
        props["flip_normals"] = True
    props["bsdf"] = mi.load_dict(diffuse([0, 0, 0]))
    props["emitter"] = mi.load_dict(emitter)
    m = mi.Mesh(name, 4, 2, props=props, has_vertex_normals=True)
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(V.ravel())
    p["faces"] = mi.UInt32(F.ravel())
    p["vertex_normals"] = mi.Float(np.broadcast_to(np.asarray(normals, np.float32), (4, 3)).ravel().copy())
    p.update()
    return m


def room():
    walls = boxes([[-1, -0.1, -1], [-1.1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 2, -1]],
                  [[1, 0, 1], [-1, 2, 1], [1.1, 2, 1], [1, 2, 1.1], [1, 2.1, 1]])
    return mi.load_dict({
        "type": "scene", "sensor": camera([0, 1, -0.95], [0, 0.9, 1], 80, RES),
        "room": mesh("room", *walls, diffuse([0.7, 0.6, 0.5])),
        # wound up, normals down: Mitsuba lights the floor with it
        "opposed": quad_with_normals("opposed", [-0.5, 1.0, 0.3], 0.2, True, [0, -1, 0], area_emitter([5, 4, 3])),
        # wound up, flip_normals (wound down), normals down then flipped up: it lights the ceiling
        "opposed_flipped": quad_with_normals("opposed_flipped", [0.5, 1.0, 0.3], 0.2, True, [0, -1, 0],
                                             area_emitter([3, 4, 5]), flip_normals=True),
        # control: wound down, normals down
        "agreeing": quad_with_normals("agreeing", [0.0, 1.2, 0.6], 0.15, False, [0, -1, 0], area_emitter([4, 4, 4])),
    })


@lru_cache(maxsize=None)
def scene():
    return room()


def block_estimates(integrator, first_seed):
    imgs = [np.array(mi.render(scene(), integrator=integrator, spp=SPP, seed=first_seed + r)) for r in range(RUNS)]
    return block_means(imgs, BLOCK)


@lru_cache(maxsize=None)
def mitsuba_path():
    est = block_estimates(mi.load_dict({"type": "path", "max_depth": DEPTH, "rr_depth": 100}), first_seed=10_000)
    return est.mean(axis=0), est.std(axis=0, ddof=1) / np.sqrt(RUNS)


def slc_path(sampler):
    return mi.load_dict({"type": "slc_path", "max_depth": DEPTH, "rr_depth": 100, "light_sampler": sampler,
                         **OPTIONS.get(sampler, {})})


def test_lights_face_their_shading_normals():
    """The lights' normals and the bounds' cone axes point where the vertex normals do."""
    L = LightSet(scene())
    down = L.np_shading_axis[:, 1] < 0
    assert sorted(down) == [False, False, True, True, True, True]  # the flipped quad faces up
    np.testing.assert_allclose(np.abs(L.np_shading_axis[:, 1]), 1.0, atol=1e-7)
    np.testing.assert_array_equal(np.sign(L.np_normal[:, 1]), np.sign(L.np_shading_axis[:, 1]))
    b = light_bounds(L)
    np.testing.assert_array_equal(b.axis, L.np_shading_axis)
    assert np.all(b.theta_o == 0)


@pytest.mark.slow
@pytest.mark.parametrize("sampler", SAMPLERS)
def test_emitting_side_matches_mitsuba_path(sampler):
    exact, exact_se = mitsuba_path()
    assert exact.min() > 0, "a dark block tests nothing"
    assert_unbiased(block_estimates(slc_path(sampler), first_seed=0), exact, exact_se=exact_se,
                    what=f"slc_path/{sampler} vs path, quads whose vertex normals oppose their winding")


@pytest.mark.slow
def test_negative_control_winding_fails(monkeypatch):
    """The same check with the lights' side taken from the winding (vertex normals ignored, as
    before): slc_path lights the other side of both opposed quads and fails."""
    monkeypatch.setattr("slc.lights._vertex_normals", lambda shape: None)
    exact, exact_se = mitsuba_path()
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(block_estimates(slc_path("power"), first_seed=0), exact, exact_se=exact_se)


def test_sampled_side_is_mitsubas_on_curved_normals():
    """On a quad whose vertex normals lean four ways, a point sample_point draws is usable
    (emits toward x) exactly where Mitsuba's shading normal at that point, from a ray hit there,
    faces x (away from grazing, where float32 interpolation may differ)."""
    lean = np.array([[0.9, -1, 0], [0, -1, 0.9], [-0.9, -1, 0], [0, -1, -0.9]]) / np.sqrt(1.81)
    sc = mi.load_dict({"type": "scene", "q": quad_with_normals("q", [0, 1, 0], 0.5, False, lean, area_emitter([1, 1, 1]))})
    L = LightSet(sc)
    assert L.has_shading_normals and np.all(light_bounds(L).theta_o == np.pi)
    rng = np.random.default_rng(3)
    count = 20_000
    x = np.c_[rng.uniform(-3, 3, count), rng.uniform(0.5, 1.05, count), rng.uniform(-3, 3, count)]
    si = dr.zeros(mi.SurfaceInteraction3f, count)
    si.p = mi.Point3f(*(mi.Float(x[:, k].astype(np.float32)) for k in range(3)))
    j = mi.UInt32(rng.integers(0, 2, count).astype(np.uint32))
    u = mi.Point2f(mi.Float(rng.uniform(size=count).astype(np.float32)), mi.Float(rng.uniform(size=count).astype(np.float32)))
    s = L.sample_point(j, si, u, mi.Bool(True))
    # Mitsuba's shading normal at the same points: a ray from above onto each y.
    y = np.array(s.p).T
    hit = sc.ray_intersect(mi.Ray3f(mi.Point3f(*(mi.Float(np.float32(v)) for v in (y[:, 0], y[:, 1] + 1, y[:, 2]))),
                                    mi.Vector3f(0, -1, 0)))
    ns = np.array(hit.sh_frame.n).T
    assert np.all(np.array(hit.is_valid()))
    facing = np.einsum("ij,ij->i", ns, x - y)
    ok = np.array(s.ok)
    clear = np.abs(facing) > 1e-4 * np.linalg.norm(x - y, axis=1)
    assert 0.2 < ok[clear].mean() < 0.8, "x on both sides of the shading normals"
    np.testing.assert_array_equal(ok[clear], facing[clear] > 0)
    q = np.array(L.pdf_point(j, mi.Interaction3f(si), hit, mi.Bool(True)))
    np.testing.assert_array_equal(q[clear] > 0, facing[clear] > 0)
