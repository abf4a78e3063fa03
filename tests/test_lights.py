"""LightSet extraction: one light per emissive triangle and per other finite emitter, with the
values the culling maths relies on (centre, bounding radius, normal, area, radiance, I, power);
ray hits map back to the right light; bad scenes fail as one InputError line (also from the CLI).
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from slc.backend import dr, mi
from slc.errors import InputError
from slc.lights import EMITTER, TRIANGLE, LightSet
from slc.scenes.geometry import area_emitter, diffuse, mesh

# Rec. 709 luminance, written out here rather than imported so the test checks the constant too.
Y709 = np.array([0.2126, 0.7152, 0.0722])
GREY = diffuse([0.5, 0.5, 0.5])


def rgb(v):
    return {"type": "rgb", "value": list(map(float, v))}


def triangles_at(xy, size, z, flip=()):
    """Right triangles with their right-angle corner at each (x, y), in the plane z; -> (V, F).

    Vertices are multiples of 1/8 so float32 storage is exact. Faces listed in ``flip`` are wound
    the other way, so their normal points to -z instead of +z.
    """
    V, F = [], []
    for i, (x, y) in enumerate(xy):
        V += [[x, y, z], [x + size, y, z], [x, y + size, z]]
        F.append([3 * i, 3 * i + 2, 3 * i + 1] if i in flip else [3 * i, 3 * i + 1, 3 * i + 2])
    return np.array(V, float), np.array(F, np.int64)


MESH_A = triangles_at([(0, 0), (1, 0), (2, 0)], 0.5, 0.0, flip=(1,))
MESH_B = triangles_at([(0, 2), (1, 2)], 0.25, 0.5)
L_A, L_B = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.25, 4.0])


def mixed_scene():
    """Two emissive meshes, a grey occluder-free floor, disk, sphere, rectangle, point, spot, env."""
    return mi.load_dict({
        "type": "scene",
        "floor": mesh("floor", *triangles_at([(-5, -5)], 20.0, -1.0), GREY),
        "a": mesh("a", *MESH_A, GREY, area_emitter(L_A)),
        "b": mesh("b", *MESH_B, GREY, area_emitter(L_B)),
        "disk": {"type": "disk", "emitter": area_emitter([2, 2, 2]),
                 "to_world": mi.ScalarTransform4f().translate([4, 4, 1]).scale(0.5)},
        "ball": {"type": "sphere", "center": [-3, 4, 1], "radius": 0.25, "emitter": area_emitter([1, 3, 1])},
        "rect": {"type": "rectangle", "emitter": area_emitter([3, 3, 3]),
                 "to_world": mi.ScalarTransform4f().translate([6, 0, 2]).scale(0.5)},
        "bulb": {"type": "point", "position": [1, 2, 3], "intensity": rgb([4, 5, 6])},
        "spot": {"type": "spot", "cutoff_angle": 30.0, "intensity": rgb([1, 2, 3]),
                 "to_world": mi.ScalarTransform4f().look_at(origin=[0, 5, 0], target=[0, 0, 0], up=[0, 0, 1])},
        "sky": {"type": "constant", "radiance": rgb([0.1, 0.1, 0.1])},
    })


@pytest.fixture(scope="module")
def mixed():
    scene = mixed_scene()
    return scene, LightSet(scene)


def lights_of(scene, lights, shape_id):
    """Indices of the lights whose emitter belongs to the shape ``shape_id``, in light order."""
    shape = next(s for s in scene.shapes() if s.id() == shape_id)
    ems = scene.emitters()
    return np.nonzero([ems[e].ptr == shape.emitter().ptr for e in lights.np_emitter])[0]


def test_counts(mixed):
    """Each emissive triangle is a light (rectangle = 2), other finite emitters one each, env apart."""
    scene, L = mixed
    assert L.summary() == {"lights": 3 + 2 + 2 + 4, "triangle_lights": 7, "emitter_lights": 4,
                           "point_lights": 1, "spot_lights": 1, "infinite_lights": 1, "dropped_zero_area": 0}
    assert len(L) == L.num_lights == 11
    assert scene.emitters()[L.infinite[0]].is_environment()


@pytest.mark.parametrize("shape_id, mesh_vf, L_rgb", [("a", MESH_A, L_A), ("b", MESH_B, L_B)])
def test_triangle_values(mixed, shape_id, mesh_vf, L_rgb):
    """Per triangle, in face order: vertices, centre, R, normal, area, radiance, I = lum*A, power."""
    scene, L = mixed
    V, F = mesh_vf
    idx = lights_of(scene, L, shape_id)
    assert len(idx) == len(F) and np.all(np.diff(idx) == 1), "a mesh's lights must be contiguous"
    P = V[F]
    for name, want in (("np_p0", P[:, 0]), ("np_p1", P[:, 1]), ("np_p2", P[:, 2])):
        np.testing.assert_allclose(getattr(L, name)[idx], want, atol=1e-7, err_msg=name)
    c = P.mean(axis=1)
    np.testing.assert_allclose(L.np_center[idx], c, atol=1e-7)
    np.testing.assert_allclose(L.np_radius[idx], np.linalg.norm(P - c[:, None], axis=2).max(1), rtol=1e-5)
    area = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    np.testing.assert_allclose(L.np_area[idx], area, rtol=1e-6)
    z = np.where(np.arange(len(F)) == 1, -1.0, 1.0) if shape_id == "a" else np.ones(len(F))
    np.testing.assert_allclose(L.np_normal[idx], np.c_[0 * z, 0 * z, z], atol=1e-7)
    np.testing.assert_allclose(L.np_radiance[idx], np.tile(L_rgb, (len(F), 1)))
    lum = L_rgb @ Y709
    np.testing.assert_allclose(L.np_intensity[idx], lum * area, rtol=1e-6)
    np.testing.assert_allclose(L.np_power[idx], math.pi * lum * area, rtol=1e-6)
    assert np.all(L.np_kind[idx] == TRIANGLE)


def test_rectangle_is_two_triangle_lights(mixed):
    """Mitsuba's rectangle is a mesh: two triangle lights covering its 1 x 1 area (scale 0.5)."""
    scene, L = mixed
    idx = lights_of(scene, L, "rect")
    assert len(idx) == 2 and np.all(L.np_kind[idx] == TRIANGLE)
    assert L.np_area[idx].sum() == pytest.approx(1.0, rel=1e-6)
    np.testing.assert_allclose(L.np_power[idx].sum(), math.pi * 3.0 * 1.0, rtol=1e-6)


@pytest.mark.parametrize("shape_id, radius, area, L_rgb", [
    ("disk", 0.5, math.pi * 0.25, [2, 2, 2]),
    ("ball", 0.25, 4 * math.pi * 0.0625, [1, 3, 1]),
])
def test_area_emitter_shapes(mixed, shape_id, radius, area, L_rgb):
    """Disk / sphere: one light whose sphere contains every point of the shape (sampled by Mitsuba)."""
    scene, L = mixed
    (i,) = lights_of(scene, L, shape_id)
    assert L.np_kind[i] == EMITTER
    shape = next(s for s in scene.shapes() if s.id() == shape_id)
    ps = shape.sample_position(0.0, mi.Point2f(np.random.default_rng(1).random((2, 4096)).astype(np.float32)))
    pts = np.array(ps.p).T
    assert np.linalg.norm(pts - L.np_center[i], axis=1).max() <= L.np_radius[i] * (1 + 1e-5)
    assert radius <= L.np_radius[i] <= 2 * radius, "bounding sphere far looser than the shape"
    lum = np.dot(L_rgb, Y709)
    np.testing.assert_allclose(L.np_radiance[i], L_rgb)
    np.testing.assert_allclose(L.np_power[i], math.pi * lum * area, rtol=1e-5)  # Lambertian, one side per point
    # I >= the true peak intensity (disk: lum*A along the normal; sphere: lum*pi*r^2) keeps ranges conservative.
    peak = lum * (area if shape_id == "disk" else math.pi * radius ** 2)
    assert L.np_intensity[i] >= peak * (1 - 1e-5)


def test_point_and_spot(mixed):
    """Point / spot: position, R = 0, I = lum(intensity), power 4*pi*I and 2*pi*(1 - cos cutoff)*I."""
    scene, L = mixed
    ems = scene.emitters()
    by_id = {ems[e].id(): i for i, e in enumerate(L.np_emitter) if L.np_kind[i] == EMITTER}
    b, s = by_id["bulb"], by_id["spot"]
    np.testing.assert_allclose(L.np_center[b], [1, 2, 3], atol=1e-6)
    np.testing.assert_allclose(L.np_center[s], [0, 5, 0], atol=1e-6)
    assert L.np_radius[b] == L.np_radius[s] == 0
    Ib, Is = np.dot([4, 5, 6], Y709), np.dot([1, 2, 3], Y709)
    np.testing.assert_allclose([L.np_intensity[b], L.np_intensity[s]], [Ib, Is], rtol=1e-6)
    np.testing.assert_allclose(L.np_power[b], 4 * math.pi * Ib, rtol=1e-6)
    np.testing.assert_allclose(L.np_power[s], 2 * math.pi * (1 - math.cos(math.radians(30))) * Is, rtol=1e-5)


def test_drjit_copies_match_numpy(mixed):
    """Kernels read the Dr.Jit arrays: they must hold the same values as the numpy copies."""
    _, L = mixed
    np.testing.assert_allclose(np.array(L.center).T, L.np_center, atol=1e-6)
    for name in ("radius", "intensity", "power"):
        np.testing.assert_allclose(np.array(getattr(L, name)), getattr(L, "np_" + name), rtol=1e-6, err_msg=name)
    j = dr.arange(mi.UInt32, L.num_lights)
    got = L.triangle(j, mi.Bool(True))
    for name, v in zip(("p0", "p1", "p2", "normal", "area", "radiance"), got):
        np.testing.assert_allclose(np.array(v).T, getattr(L, "np_" + name), rtol=1e-6, atol=1e-6, err_msg=name)
    assert all(np.array_equal(np.array(a), np.array(b)) for a, b in zip(got[3:], L.triangle(j, mi.Bool(True), False)[3:]))
    assert np.array_equal(np.array(L.kind), L.np_kind) and np.array_equal(np.array(L.emitter), L.np_emitter)


def test_hit_index_maps_ray_hits_to_lights(mixed):
    """A ray aimed at each triangle light's centroid (and at the disk) hits it, and hit_index
    returns that light's index; Mitsuba's geometric normal there equals the light's normal."""
    scene, L = mixed
    tri = np.r_[lights_of(scene, L, "a"), lights_of(scene, L, "b"), lights_of(scene, L, "rect")]
    (disk,) = lights_of(scene, L, "disk")
    want = np.r_[tri, disk]
    target = np.r_[L.np_center[tri], L.np_center[[disk]]]
    origin = target + [0.01, 0.02, 3.0]  # from above, slightly slanted
    d = target - origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    f32 = lambda a: np.ascontiguousarray(a.T, np.float32)
    ray = mi.Ray3f(mi.Point3f(f32(origin)), mi.Vector3f(f32(d)))
    si = scene.ray_intersect(ray)
    em = si.emitter(scene)
    got = np.array(L.hit_index(si, em, si.is_valid() & (em != None)))  # noqa: E711
    assert np.all(np.array(si.is_valid())), "a ray missed its light"
    assert got.tolist() == want.tolist()
    np.testing.assert_allclose(np.array(si.n).T[: len(tri)], L.np_normal[tri], atol=1e-6)


# --- bad inputs --------------------------------------------------------------------------------

ONE_TRI = triangles_at([(0, 0)], 1.0, 0.0)


def scene_with(**shapes):
    return mi.load_dict({"type": "scene", **shapes})


def nan_vertex():
    V, F = ONE_TRI
    V = V.copy()
    V[1, 2] = np.nan
    return scene_with(m=mesh("m", V, F, GREY, area_emitter([1, 1, 1])))


def collinear():
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    return scene_with(m=mesh("m", V, np.array([[0, 1, 2]]), GREY, area_emitter([1, 1, 1])))


@pytest.mark.parametrize("build, words", [
    (nan_vertex, "NaN"),
    (lambda: scene_with(m=mesh("m", *ONE_TRI, GREY, area_emitter([1, -1, 1]))), "non-negative"),
    (lambda: scene_with(m=mesh("m", *ONE_TRI, GREY, area_emitter([np.nan, 1, 1]))), "finite"),
    (lambda: scene_with(p={"type": "point", "position": [0, 0, 1], "intensity": rgb([-1, 1, 1])}), "non-negative"),
    (collinear, "zero area"),
    (lambda: scene_with(m=mesh("m", *ONE_TRI, GREY)), "no emitters"),
], ids=["nan-vertex", "negative-radiance", "nan-radiance", "negative-point", "zero-area-only", "no-emitters"])
def test_bad_scene_is_one_line_input_error(build, words):
    """Bad geometry or emission is the user's input error: InputError, one line, saying what."""
    scene = build()
    with pytest.raises(InputError) as e:
        LightSet(scene)
    msg = str(e.value)
    assert "\n" not in msg and words in msg


def test_zero_area_triangles_dropped_and_counted():
    """Degenerate emissive triangles carry no power or intensity (never sampled by power) and are
    counted; the others keep their values and light indices stay aligned with face indices."""
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [3, 3, 0]], float)
    F = np.array([[0, 1, 3], [0, 1, 2], [1, 2, 3], [2, 2, 4]])  # faces 1 and 3 have zero area
    L = LightSet(scene_with(m=mesh("m", V, F, GREY, area_emitter([1, 1, 1]))))
    assert L.num_dropped == 2 and L.summary()["dropped_zero_area"] == 2
    np.testing.assert_allclose(L.np_power, [math.pi * 0.5, 0, math.pi * 0.5, 0], rtol=1e-6)
    np.testing.assert_allclose(L.np_intensity, [0.5, 0, 0.5, 0], rtol=1e-6)


# --- the CLI: one line on stderr, exit code 2, nothing written ------------------------------------

NO_EMITTER_XML = """<scene version="3.0.0">
  <shape type="SHAPE"><bsdf type="diffuse"/></shape>
  <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
    <integer name="height" value="8"/></film></sensor>
</scene>"""
NEGATIVE_XML = NO_EMITTER_XML.replace(
    '<bsdf type="diffuse"/>',
    '<bsdf type="diffuse"/><emitter type="area"><rgb name="radiance" value="-1, 1, 1"/></emitter>')
NAN_OBJ = "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"


@pytest.mark.parametrize("files, argv, words", [
    ({}, ["render", "{d}/missing.xml"], "missing.xml"),
    ({"s.xml": NO_EMITTER_XML.replace("SHAPE", "sphere")}, ["render", "{d}/s.xml"], "no emitters"),
    ({"s.xml": NEGATIVE_XML.replace("SHAPE", "sphere")}, ["render", "{d}/s.xml"], "non-negative"),
    ({"s.xml": NEGATIVE_XML.replace("SHAPE", "rectangle")}, ["render", "{d}/s.xml"], "non-negative"),
    ({"s.obj": NAN_OBJ}, ["render", "{d}/s.obj"], "NaN"),
    ({}, ["render", "tiny", "--spp", "0"], "--spp"),
    ({}, ["render", "tiny", "--sampler", "nope"], "--sampler"),
    ({}, ["render", "tiny", "--res", "0x8"], "--res"),
], ids=["missing", "no-emitters", "negative-sphere", "negative-rectangle", "nan-obj", "spp0", "sampler", "res"])
def test_cli_bad_input(tmp_path, files, argv, words):
    """`slc render <bad>`: exit code 2, exactly one line on stderr naming the problem, no file."""
    src = tmp_path / "in"
    src.mkdir()
    for name, text in files.items():
        (src / name).write_text(text)
    out = tmp_path / "out"
    argv = [a.format(d=src) for a in argv] + ["--quiet", "--out", str(out / "x.exr"), "--json", str(out / "x.json")]
    p = subprocess.run([sys.executable, "-m", "slc.cli", *argv], capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and lines[0].startswith("slc: ") and words in lines[0], p.stderr
    written = [os.path.join(r, f) for r, _, fs in os.walk(tmp_path) for f in fs if not r.startswith(str(src))]
    assert written == []


# --- flip_normals and infinite lights -----------------------------------------------------------

def flipped(name, V, F, emitter):
    return mesh(name, V, F, GREY, emitter, flip_normals=True)


def test_flip_normals_light_faces_where_mitsuba_emits():
    """A flip_normals mesh (and rectangle) emits against its winding: the light's normal (used by
    NEE and the BVH's normal cone) must be Mitsuba's si.n at a hit, which emission follows."""
    up = mi.ScalarTransform4f().translate([5, 0, 1]).scale(0.5)  # a rectangle faces +z
    scene = scene_with(a=flipped("a", *MESH_A, area_emitter(L_A)),
                       r={"type": "rectangle", "flip_normals": True, "to_world": up,
                          "emitter": area_emitter([1, 1, 1])})
    L = LightSet(scene)
    winding = np.cross(L.np_p1 - L.np_p0, L.np_p2 - L.np_p0)
    np.testing.assert_allclose(L.np_normal, -winding / np.linalg.norm(winding, axis=1)[:, None], atol=1e-12)
    # Rays down and up through every light's centre: Mitsuba's si.n at the hit is the stored
    # normal, and the side it emits to (eval > 0) is the side that normal faces.
    dz = np.r_[np.full(L.num_lights, -1.0), np.full(L.num_lights, 1.0)]
    c = np.r_[L.np_center, L.np_center]
    o = mi.Point3f(*(mi.Float(c[:, k] - (dz if k == 2 else 0.0)) for k in range(3)))
    si = scene.ray_intersect(mi.Ray3f(o, mi.Vector3f(0, 0, mi.Float(dz))))
    assert np.all(np.array(si.is_valid()))
    j = np.array(L.hit_index(si, si.emitter(scene), si.is_valid()))
    np.testing.assert_allclose(np.array(si.n).T, L.np_normal[j], atol=1e-6)
    lit = np.array(si.emitter(scene).eval(si, si.is_valid())).max(axis=0) > 0
    np.testing.assert_array_equal(lit, L.np_normal[j][:, 2] * dz < 0)


def test_directional_light_is_infinite():
    """A directional emitter is an infinite light (sampled by its own sample_direction), not a
    finite one that the samplers would have to refuse."""
    scene = scene_with(m=mesh("m", *ONE_TRI, GREY, area_emitter([1, 1, 1])),
                       sun={"type": "directional", "direction": [0, 0, -1], "irradiance": rgb([1, 1, 1])})
    L = LightSet(scene)
    assert L.summary()["infinite_lights"] == 1 and L.num_lights == 1
    assert scene.emitters()[L.infinite[0]].class_name() == "DirectionalEmitter"


SKY_XML = """<scene version="3.0.0">
  <shape type="rectangle"><bsdf type="diffuse"/></shape>
  <emitter type="directional"><vector name="direction" value="0.2, 0.1, -1"/><rgb name="irradiance" value="2"/></emitter>
  EMITTERS
  <sensor type="perspective"><transform name="to_world"><lookat origin="0, -1, 3" target="0, 0, 0" up="0, 0, 1"/>
    </transform><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/>
    <rfilter type="box"/></film></sensor>
</scene>"""  # box filter: one sample per pixel, no order-dependent splatting, so images compare exactly


@pytest.mark.parametrize("sky", ["", '<emitter type="constant"><rgb name="radiance" value="0.3"/></emitter>'],
                         ids=["directional", "directional+constant"])
def test_scene_without_finite_lights_renders_with_every_sampler(tmp_path, sky):
    """No finite light: every sampler renders it (no finite-light sampler is built), the same
    image whichever was asked for, lit, with an empty sampler_stats."""
    import json

    from slc import cli, fileio
    from slc.samplers import SAMPLERS
    path = tmp_path / "sky.xml"
    path.write_text(SKY_XML.replace("EMITTERS", sky))
    images = []
    for name in sorted(SAMPLERS):
        out = tmp_path / f"{name}.exr"
        argv = ["render", str(path), "--sampler", name, "--spp", "2", "--quiet", "--out", str(out)]
        assert (cli.main(argv) or 0) == 0
        stats = json.loads((tmp_path / f"{name}.json").read_text())
        assert stats["sampler_stats"] == {} and stats["light_set"]["infinite_lights"] == (2 if sky else 1)
        images.append(fileio.read_exr(str(out)))
    assert images[0].mean() > 0
    for img in images[1:]:
        np.testing.assert_array_equal(img, images[0])
