"""``LightSet.sample_point`` and ``pdf_point``: the density a point is drawn with is the density
claimed for it, and integrating a constant with the samples gives the light's solid angle.

Scene: ``test_lights.mixed_scene`` (triangle meshes, one with a flipped face, a rectangle, a disk
and a sphere area emitter, a point and a spot light). Exact values: the solid angle of a triangle
(Van Oosterom & Strackee 1983), of a sphere (2 pi (1 - sqrt(1 - r^2 / d^2))) and of a disk seen
from its axis (2 pi (1 - h / sqrt(h^2 + r^2))); a point light's weight is I / d^2.
"""
import math

import numpy as np
import pytest

from slc.backend import dr, mi
from slc.lights import EMITTER, TRIANGLE, LightSet
from stattest import assert_unbiased
from test_lights import lights_of, mixed  # noqa: F401 - the module fixture

RUNS, PER_RUN = 32, 4096


def interactions(x, normal=None):
    """Shading points at the rows of x (n, 3) as Mitsuba interactions."""
    si = dr.zeros(mi.SurfaceInteraction3f, len(x))
    si.p = mi.Point3f(*(mi.Float(np.ascontiguousarray(x[:, k], np.float32)) for k in range(3)))
    nrm = np.tile([0.0, 0.0, 1.0], (len(x), 1)) if normal is None else normal
    si.n = mi.Normal3f(*(mi.Float(np.ascontiguousarray(nrm[:, k], np.float32)) for k in range(3)))
    si.sh_frame = mi.Frame3f(si.n)
    return si


def triangle_solid_angle(P, x):
    """Solid angle of triangles P (n, 3, 3) from points x (n, 3), 0 where x is behind them
    (the side opposite ``normal``: one-sided emitters send nothing there)."""
    a, b, c = (P[:, k] - x for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb \
        + np.einsum("ij,ij->i", b, c) * la
    return np.abs(2.0 * np.arctan2(det, den))


def pairs(scene, L):
    """(light index, shading point, exact solid angle) for every area light at a few points,
    near and far, in front and (triangles) behind."""
    out = []
    for j in np.flatnonzero(L.np_kind == TRIANGLE):
        c, n = L.np_center[j], L.np_normal[j]
        t = np.cross(n, [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        P = np.stack([L.np_p0[j], L.np_p1[j], L.np_p2[j]])[None]
        for x in (c + 0.1 * n + 0.2 * t, c + 1.5 * n - 0.7 * t, c - 0.5 * n):
            front = np.dot(x - c, n) > 0
            out.append((j, x, triangle_solid_angle(P, x[None])[0] if front else 0.0))
    (disk,) = lights_of(scene, L, "disk")
    for h in (0.3, 2.0):
        out.append((disk, np.array([4.0, 4.0, 1.0 + h]), 2 * math.pi * (1 - h / math.hypot(h, 0.5))))
    (ball,) = lights_of(scene, L, "ball")
    for x in (np.array([-3.0, 4.0, 1.6]), np.array([-1.0, 2.5, 0.0])):
        d = np.linalg.norm(x - [-3.0, 4.0, 1.0])
        out.append((ball, x, 2 * math.pi * (1 - math.sqrt(1 - (0.25 / d) ** 2))))
    j, x, omega = zip(*out)
    return np.array(j, np.uint32), np.array(x), np.array(omega)


def draw(L, j, x, count, seed, warp=None):
    """``count`` sample_point draws for each (j, x) pair -> (weight (count, pairs, 3), PointSample)."""
    n = len(j) * count
    smp = mi.load_dict({"type": "independent"})
    smp.seed(seed, n)
    u = smp.next_2d()
    if warp is not None:
        u = warp(u)
    s = L.sample_point(mi.UInt32(np.tile(j, count)), interactions(np.tile(x, (count, 1))), u, mi.Bool(True))
    w = dr.select(s.ok, s.weight, 0.0)
    dr.eval(w)
    return np.array(w).T.reshape(count, len(j), 3), s


def run_means(L, j, x, warp=None):
    """RUNS independent estimates of E[weight] per pair and channel, each from PER_RUN draws."""
    w, _ = draw(L, j, x, RUNS * PER_RUN, seed=11, warp=warp)
    return w.astype(np.float64).reshape(RUNS, PER_RUN, len(j), 3).mean(axis=1).reshape(RUNS, -1)


def test_weight_integrates_to_radiance_times_solid_angle(mixed):
    """E[Le / q] over y ~ q is Le times the solid angle of the light's front side: q is a density
    that covers the whole light (triangles, disk, sphere). Deterministic weights (the sphere's
    cone sampling) get a floor of 3e-5 relative for float32 rounding."""
    scene, L = mixed
    j, x, omega = pairs(scene, L)
    exact = (L.np_radiance[j] * omega[:, None]).ravel()
    assert_unbiased(run_means(L, j, x), exact, min_se=3e-5 * exact, what="E[Le/q]")


def test_negative_control_wrong_warp_fails(mixed):
    """Barycentrics drawn with u.x instead of sqrt(u.x) are not uniform in area while q still says
    they are: the same test must fail."""
    scene, L = mixed
    j, x, omega = pairs(scene, L)
    exact = (L.np_radiance[j] * omega[:, None]).ravel()
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(run_means(L, j, x, warp=lambda u: mi.Point2f(dr.square(u.x), u.y)), exact,
                        min_se=3e-5 * exact)


def test_pdf_point_is_the_sampled_density(mixed):
    """Trace the ray from x toward each sampled y: where it hits y on the same light, pdf_point
    of the hit equals the q sample_point gave (up to float32 rounding of the hit point). The ray
    starts at x itself: ``spawn_ray``'s offset (1 + |x|) 8.9e-5 along the normal would move it."""
    scene, L = mixed
    j, x, _ = pairs(scene, L)
    count = 256
    _, s = draw(L, j, x, count, seed=5)
    jj, xx = np.tile(j, count), np.tile(x, (count, 1))
    si_x = interactions(xx)
    hit = scene.ray_intersect(mi.Ray3f(si_x.p, s.d))
    em = hit.emitter(scene)
    on = hit.is_valid() & (em != None) & s.ok  # noqa: E711 - Dr.Jit pointer comparison
    same = on & (L.hit_index(hit, em, on) == mi.UInt32(jj)) & (dr.norm(hit.p - s.p) < 1e-5)
    q = L.pdf_point(mi.UInt32(jj), mi.Interaction3f(si_x), hit, same)
    keep = np.array(same)
    assert keep.sum() > 0.5 * np.array(s.ok).sum(), "most sampled points should be hit directly"
    assert set(jj[keep]) == set(j[np.array([o.any() for o in np.array(s.ok).reshape(count, -1).T])])
    np.testing.assert_allclose(np.array(q)[keep], np.array(s.pdf)[keep], rtol=2e-5)
    # Behind a triangle sample_point cannot draw the point, and its density there is 0.
    back = mi.Interaction3f(interactions(2 * np.array(hit.p).T - xx))
    q_back = np.array(L.pdf_point(mi.UInt32(jj), back, hit, same))
    assert np.all(q_back[keep & (L.np_kind[jj] == TRIANGLE)] == 0)


def test_point_and_spot_are_deltas_with_weight_intensity_over_d2(mixed):
    """A point light and a spot light seen on its axis: delta samples of weight I / d^2."""
    scene, L = mixed
    ems = scene.emitters()
    by_id = {ems[e].id(): i for i, e in enumerate(L.np_emitter)}
    j = np.array([by_id["bulb"], by_id["spot"]], np.uint32)
    x = np.array([[1.0, 2.0, 1.0], [0.0, 1.0, 0.0]])  # 2 below the bulb; 4 down the spot's axis
    _, s = draw(L, j, x, 1, seed=1)
    assert np.all(np.array(s.delta)) and np.all(np.array(s.ok))
    want = np.array([[4, 5, 6], [1, 2, 3]]) / np.array([[4.0], [16.0]])
    np.testing.assert_allclose(np.array(s.weight).T, want, rtol=1e-5)
    np.testing.assert_allclose(np.array(s.p).T, [[1, 2, 3], [0, 5, 0]], atol=1e-6)


# -- point and spot lights as data: Mitsuba's own emitter evaluation is the reference ----------------
def spot(cutoff, to_world, rgb, beam=None, **extra):
    d = {"type": "spot", "cutoff_angle": float(cutoff), "intensity": {"type": "rgb", "value": list(rgb)},
         "to_world": to_world, **extra}
    return d if beam is None else {**d, "beam_width": float(beam)}


T = mi.ScalarTransform4f
PUNCTUAL_LIGHTS = {
    "narrow": spot(30, T().look_at(origin=[0, 5, 0], target=[0, 0, 0], up=[0, 0, 1]), [1, 2, 3], beam=10),
    "default_beam": spot(20, T().translate([2, 1, -1]).rotate([1, 1, 0], 35), [3, 1, 1]),
    # Non-uniform scale and shear: Mitsuba takes the angle in the light's own (unnormalised) frame.
    "stretched": spot(45, T().translate([-2, 3, 1]).rotate([0, 1, 1], 70).scale([2.0, 0.5, 1.5]), [1, 1, 4], beam=40),
    "wide": spot(120, T().translate([1, -2, 2]).rotate([1, 0, 0], -50), [2, 2, 2], beam=30),
    "hard": spot(25, T().translate([0, 0, 3]), [1, 3, 2], beam=25),  # no ramp: beam = cutoff
    "bulb": {"type": "point", "position": [1, 2, 3], "intensity": {"type": "rgb", "value": [4, 5, 6]}},
}


def frame_points(em, params, n, rng):
    """Points x seen from the light at local angles that are random over the whole sphere and
    within 1e-4..1e-2 rad of the cut-off and the beam edge, on both sides; -> (n + edges, 3)."""
    to_world = np.array(params["to_world"].matrix, np.float64).reshape(4, 4) if "to_world" in params else np.eye(4)
    pos = np.array(em.world_transform().translation() if "position" not in params else params["position"],
                   np.float64).ravel()
    theta = [np.arccos(rng.uniform(-1, 1, n))]
    for key in ("cutoff_angle", "beam_width"):
        if key in params:
            edge = math.radians(float(np.array(params[key]).ravel()[0]))
            theta.append(edge + np.outer([-1, 1], [1e-4, 1e-3, 1e-2]).ravel())
    theta = np.concatenate(theta)
    phi = rng.uniform(0, 2 * math.pi, len(theta))
    local = np.c_[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    world = local @ to_world[:3, :3].T
    dist = rng.uniform(0.5, 6.0, len(theta))
    return pos + world / np.linalg.norm(world, axis=1, keepdims=True) * dist[:, None]


@pytest.fixture(scope="module")
def punctual():
    scene = mi.load_dict({"type": "scene", **PUNCTUAL_LIGHTS})
    return scene, LightSet(scene)


@pytest.mark.parametrize("name", list(PUNCTUAL_LIGHTS))
def test_punctual_lights_evaluate_as_mitsuba_does(punctual, name):
    """A point or spot light as data gives what its Mitsuba emitter's ``sample_direction`` gives,
    on random directions and on both sides of the cut-off and beam edges: the same point, direction,
    delta pdf, weight (intensity x falloff / d^2), zero exactly where Mitsuba's is zero."""
    scene, L = punctual
    ems = scene.emitters()
    (i,) = [k for k, e in enumerate(ems) if e.id() == name]
    (j,) = np.flatnonzero(L.np_emitter == i)
    assert L.np_kind[j] == EMITTER and L.np_punctual[j]
    em = ems[i]
    x = frame_points(em, mi.traverse(em), 4096, np.random.default_rng(7))
    si = interactions(x)
    u = mi.Point2f(0.5, 0.5)
    ours = L.sample_point(mi.UInt32(np.full(len(x), j, np.uint32)), si, u, mi.Bool(True))
    ds, w = em.sample_direction(si, u, True)
    w_ours = np.array(dr.select(ours.ok, ours.weight, 0.0)).T
    w_mi = np.array(w).T
    assert np.all(np.array(ours.delta)) and np.all(np.array(ours.pdf) == 1.0)
    np.testing.assert_allclose(np.array(ours.p).T, np.broadcast_to(np.array(ds.p).T, x.shape), rtol=0, atol=0)
    np.testing.assert_allclose(np.array(ours.d).T, np.array(ds.d).T, rtol=0, atol=2e-7)
    np.testing.assert_array_equal(w_ours > 0, w_mi > 0)
    np.testing.assert_array_equal(np.array(ours.ok), w_mi.max(axis=1) > 0)
    np.testing.assert_allclose(w_ours, w_mi, rtol=2e-6, atol=0)
    if name != "bulb":  # the test reaches both sides of the edge, and the ramp
        falloff = w_mi[:, 0] * np.array(ds.dist) ** 2 / L.np_radiance[j, 0]
        ramp = (falloff > 1e-3) & (falloff < 1 - 1e-3)
        assert np.any(falloff == 0) and np.any(np.isclose(falloff, 1)) and np.any(ramp) == (name != "hard")


def test_spot_with_a_projection_texture_stays_on_mitsubas_methods(tmp_path):
    """A projection texture is more than the arrays hold: that spot is sampled by Mitsuba
    (an EMITTER light) and still gives its emitter's own values; the plain spot beside it is data."""
    tex = np.linspace(0.1, 1.0, 4 * 4 * 3).reshape(4, 4, 3).astype(np.float32)
    scene = mi.load_dict({"type": "scene", "plain": PUNCTUAL_LIGHTS["narrow"],
                          "projector": {**PUNCTUAL_LIGHTS["narrow"], "texture": {"type": "bitmap",
                                                                                "bitmap": mi.Bitmap(tex)}}})
    L = LightSet(scene)
    ems = scene.emitters()
    as_data = {ems[e].id(): bool(k) for e, k in zip(L.np_emitter, L.np_punctual)}
    assert as_data == {"plain": True, "projector": False} and L.has_emitter_lights
    assert L.summary()["spot_lights"] == 1 and L.summary()["emitter_lights"] == 2
    (i,) = [k for k, e in enumerate(ems) if e.id() == "projector"]
    x = frame_points(ems[i], mi.traverse(ems[i]), 1024, np.random.default_rng(3))
    si = interactions(x)
    ours = L.sample_point(mi.UInt32(np.full(len(x), np.flatnonzero(L.np_emitter == i)[0], np.uint32)), si,
                          mi.Point2f(0.5, 0.5), mi.Bool(True))
    _, w = ems[i].sample_direction(si, mi.Point2f(0.5, 0.5), True)
    assert np.array(w).max() > 0
    np.testing.assert_allclose(np.array(dr.select(ours.ok, ours.weight, 0.0)), np.array(w), rtol=1e-6)


def test_directional_lights_as_data_are_mitsubas():
    """Directional lights of constant irradiance are data (``sample_directional``): the same
    direction, far point and weight as their emitter's ``sample_direction``, from points inside
    and outside the scene's bounding sphere; other infinite emitters stay on their own methods."""
    scene = mi.load_dict({
        "type": "scene", "floor": {"type": "rectangle", "to_world": T().scale(3)},
        "sun": {"type": "directional", "direction": [0.4, -1.0, 0.3], "irradiance": {"type": "rgb", "value": [3, 2, 1]}},
        "moon": {"type": "directional", "to_world": T().rotate([1, 0, 0], 120), "irradiance": {"type": "rgb", "value": 0.1}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.1, 0.1, 0.2]}}})
    L = LightSet(scene)
    ems = scene.emitters()
    assert L.num_directional == 2 and [ems[i].class_name() for i in L.infinite_emitters] == ["ConstantBackgroundEmitter"]
    assert L.summary()["infinite_lights"] == 3
    x = np.random.default_rng(2).uniform(-20, 20, (512, 3))
    si = interactions(x)
    suns = [i for i in L.infinite if i not in L.infinite_emitters]
    for k, i in enumerate(suns):
        ours = L.sample_directional(mi.UInt32(np.full(len(x), k, np.uint32)), si, mi.Bool(True))
        ds, w = ems[i].sample_direction(si, mi.Point2f(0.5, 0.5), True)
        np.testing.assert_allclose(np.array(ours.d).T, np.broadcast_to(np.array(ds.d).T, x.shape), atol=1e-7)
        np.testing.assert_allclose(np.array(ours.p).T, np.array(ds.p).T, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(np.array(ours.weight).T, np.broadcast_to(np.array(w).T, x.shape), rtol=1e-7)
        assert np.all(np.array(ours.delta)) and np.all(np.array(ours.pdf) == 1)
