"""Scene files: OBJ+MTL, glTF/GLB and Mitsuba XML load with the right lights, colours and camera;
every bad file is one InputError line naming it."""
import numpy as np
import pygltflib
import pytest

from slc.backend import mi
from slc.errors import InputError
from slc.scenes.files import load_file

# A 2 m floor quad (y = 0, facing up) and a small lamp triangle above it facing down; the OBJ adds
# a back-wall triangle (facing +z) and one more floor triangle behind the quad.
FLOOR_V = np.array([[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]], float)
LAMP_V = np.array([[-0.2, 1, -0.2], [0.2, 1, -0.2], [0, 1, 0.2]], float)

OBJ = """mtllib scene.mtl
v -1 0 -1
v -1 0 1
v 1 0 1
v 1 0 -1
v -0.2 1 -0.2
v 0.2 1 -0.2
v 0 1 0.2
v 0 1 -1
v 0 0 -2
usemtl wall
f 1 2 3 4
usemtl lamp
f 5 6 7
usemtl plain
f 1 4 8
usemtl wall
f 1 4 9
"""
MTL = """newmtl wall
Kd 0.8 0.1 0.2
newmtl lamp
Kd 0 0 0
Ke 5 4 3
newmtl plain
Ns 10
"""


def write_obj(tmp_path, obj=OBJ, mtl=MTL, name="scene.obj"):
    (tmp_path / "scene.mtl").write_text(mtl)
    path = tmp_path / name
    path.write_text(obj)
    return str(path)


def write_gltf(path, prims, materials, camera_node=None):
    """prims: (V, F, material index or None, node fields); one root node per primitive."""
    blob, views, accessors, meshes, nodes = b"", [], [], [], []
    for V, F, mat, node in prims:
        for arr, kind, ctype in ((np.asarray(F, np.uint32).ravel(), "SCALAR", pygltflib.UNSIGNED_INT),
                                 (np.asarray(V, np.float32), "VEC3", pygltflib.FLOAT)):
            views.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=arr.nbytes))
            accessors.append(pygltflib.Accessor(bufferView=len(views) - 1, componentType=ctype,
                                                count=len(arr), type=kind))
            blob += arr.tobytes()
        prim = pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=len(accessors) - 1),
                                   indices=len(accessors) - 2, material=mat)
        meshes.append(pygltflib.Mesh(primitives=[prim]))
        nodes.append(pygltflib.Node(mesh=len(meshes) - 1, **node))
    cameras = []
    if camera_node is not None:
        cameras = [pygltflib.Camera(type="perspective",
                                    perspective=pygltflib.Perspective(yfov=0.8, znear=0.01, aspectRatio=1.5))]
        nodes.append(camera_node)
    doc = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=list(range(len(nodes))))], nodes=nodes,
                          meshes=meshes, accessors=accessors, bufferViews=views, materials=materials,
                          cameras=cameras, buffers=[pygltflib.Buffer(byteLength=len(blob))])
    doc.set_binary_blob(blob)
    if str(path).endswith(".gltf"):
        doc.convert_buffers(pygltflib.BufferFormat.DATAURI)
    doc.save(str(path))
    return str(path)


def gltf_materials(emissive=(1.0, 0.5, 0.25), strength=4.0):
    lamp = pygltflib.Material(name="lamp", emissiveFactor=list(emissive),
                              extensions={"KHR_materials_emissive_strength": {"emissiveStrength": strength}},
                              pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[0, 0, 0, 1]))
    wall = pygltflib.Material(name="wall",
                              pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[0.3, 0.6, 0.9, 1]))
    return [lamp, wall]


def gltf_scene(path, V=LAMP_V, lamp_node=None, **kw):
    """Floor (wall material) moved to y = -1 by its node; lamp (emissive) in place."""
    floor = (FLOOR_V, [[0, 1, 2], [0, 2, 3]], 1, {"translation": [0, -1, 0]})
    return write_gltf(path, [floor, (V, [[0, 1, 2]], 0, lamp_node or {})], gltf_materials(**kw))


def shapes_by_emission(scene):
    """(emitting meshes, other meshes), each with its traversed parameters."""
    lit, unlit = [], []
    for s in scene.shapes():
        (lit if s.emitter() is not None else unlit).append(mi.traverse(s))
    return lit, unlit


def value(params, key):
    return np.array(params[key]).ravel()


def render(scene):
    return np.array(mi.render(scene, spp=1, integrator=mi.load_dict({"type": "path", "max_depth": 3})))


def lit_fraction(img):
    """Share of pixels that received any light: the camera sees the lit geometry when it is large."""
    return (img.sum(2) > 0).mean()


# --- OBJ --------------------------------------------------------------------------------------------

def test_obj_materials_become_meshes_with_kd_and_ke(tmp_path):
    scene = load_file(write_obj(tmp_path))
    assert len(scene.emitters()) == 1
    lit, unlit = shapes_by_emission(scene)
    assert len(lit) == 1 and len(unlit) == 2
    np.testing.assert_allclose(value(lit[0], "emitter.radiance.value"), [5, 4, 3])
    np.testing.assert_allclose(value(lit[0], "vertex_positions").reshape(-1, 3), LAMP_V, atol=1e-6)
    colours = sorted(value(p, "bsdf.reflectance.value").tolist() for p in unlit)
    assert colours == [[0.5, 0.5, 0.5], pytest.approx([0.8, 0.1, 0.2])]  # "plain" has no Kd: grey
    wall = next(p for p in unlit if value(p, "bsdf.reflectance.value")[1] < 0.2)
    # The quad splits into two triangles; the later `usemtl wall` face follows them, in file order.
    tris = value(wall, "vertex_positions").reshape(-1, 3)[value(wall, "faces").reshape(-1, 3)]
    expected = np.r_[FLOOR_V, [[0, 0, -2]]][[[0, 1, 2], [2, 3, 0], [0, 3, 4]]]
    np.testing.assert_allclose(tris, expected, atol=1e-6)


def test_obj_default_camera_sees_the_lit_geometry(tmp_path):
    scene = load_file(write_obj(tmp_path))
    img = render(scene)
    assert img.shape == (384, 512, 3)
    assert lit_fraction(img) > 0.05


def test_obj_res_override(tmp_path):
    assert render(load_file(write_obj(tmp_path), res=(40, 30))).shape == (30, 40, 3)


# --- glTF -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["scene.gltf", "scene.glb"])
def test_gltf_emission_strength_base_colour_and_node_transforms(tmp_path, name):
    scene = load_file(gltf_scene(tmp_path / name))
    assert len(scene.emitters()) == 1
    lit, unlit = shapes_by_emission(scene)
    np.testing.assert_allclose(value(lit[0], "emitter.radiance.value"), [4.0, 2.0, 1.0])
    # Exactly 0.3, not trimesh's 8-bit 77/255.
    np.testing.assert_allclose(value(unlit[0], "bsdf.reflectance.value"), [0.3, 0.6, 0.9], rtol=1e-6)
    floor = value(unlit[0], "vertex_positions").reshape(-1, 3)
    np.testing.assert_allclose(floor, FLOOR_V + [0, -1, 0], atol=1e-6)
    assert lit_fraction(render(scene)) > 0.05


def test_gltf_mirroring_node_keeps_the_lamp_facing_down(tmp_path):
    scene = load_file(gltf_scene(tmp_path / "m.gltf", lamp_node={"scale": [-1, 1, 1]}))
    lamp = shapes_by_emission(scene)[0][0]
    P = value(lamp, "vertex_positions").reshape(-1, 3)[value(lamp, "faces")[:3]]
    assert np.cross(P[1] - P[0], P[2] - P[0])[1] < 0  # area lights emit on the front side only


# glTF KHR_lights_punctual: one light of each type, placed through a hierarchy of nodes.
SQRT_HALF = float(np.sqrt(0.5))
LIGHTS = [{"type": "point", "color": [1.0, 0.5, 0.25], "intensity": 8.0, "range": 0.5, "name": "bulb"},
          {"type": "spot", "color": [0.5, 1.0, 1.0], "intensity": 20.0, "spot": {"innerConeAngle": 0.3,
                                                                                  "outerConeAngle": 0.6}},
          {"type": "directional", "intensity": 3.0},
          {"type": "spot"}]   # the defaults: white, 1 cd, cone 0 .. pi/4


def gltf_with_lights(path, lights=LIGHTS, refs=(0, 1, 2, 3)):
    """``gltf_scene`` plus light nodes: the point light at (0.5, 1, 0) in a parent node moved up by
    1 and scaled 2x along x (a child at x = 0.25); the spot at (0, 2, 0) turned to look down (-z
    rotated onto -y: -90 degrees about x); the directional light tilted 90 degrees about z
    (it shines along -z, unchanged); the default spot at the origin of a node given by ``matrix``."""
    gltf_scene(path)
    doc = pygltflib.GLTF2.load(str(path))
    first = len(doc.nodes)
    ext = lambda i: {"KHR_lights_punctual": {"light": i}}
    doc.nodes += [pygltflib.Node(translation=[0, 1, 0], scale=[2, 1, 1], children=[first + 1]),
                  pygltflib.Node(translation=[0.25, 0, 0], extensions=ext(refs[0])),
                  pygltflib.Node(translation=[0, 2, 0], rotation=[-SQRT_HALF, 0, 0, SQRT_HALF], extensions=ext(refs[1])),
                  pygltflib.Node(rotation=[0, 0, SQRT_HALF, SQRT_HALF], extensions=ext(refs[2])),
                  pygltflib.Node(matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 3, 4, 5, 1], extensions=ext(refs[3]))]
    doc.scenes[0].nodes += [first, first + 2, first + 3, first + 4]
    doc.extensions = {"KHR_lights_punctual": {"lights": lights}}
    doc.extensionsUsed = ["KHR_lights_punctual"]
    doc.save(str(path))
    return str(path)


def emitted(emitter, x):
    """Mitsuba's own (direction to the light, weight) of ``emitter`` at the points x (n, 3)."""
    it = mi.Interaction3f()
    it.p = mi.Point3f(*(np.asarray(x, np.float32).T))
    ds, w = emitter.sample_direction(it, mi.Point2f(0.5, 0.5), True)
    return np.array(ds.d).T, np.array(w).T


@pytest.mark.parametrize("name", ["lights.gltf", "lights.glb"])
def test_gltf_punctual_lights(tmp_path, name):
    """KHR_lights_punctual point, spot and directional lights become Mitsuba emitters at their
    node's world transform, with color x intensity (candela, lux) as Mitsuba's intensity and
    irradiance, outer / inner cone as cutoff / beam width, range ignored; the light set lists them."""
    from slc.lights import LightSet

    scene = load_file(gltf_with_lights(tmp_path / name))
    ems = {e.id(): e for e in scene.emitters() if e.id().startswith("gltf_light_")}
    assert sorted(e.class_name() for e in ems.values()) == ["DirectionalEmitter", "PointLight", "SpotLight", "SpotLight"]
    point, spot, sun, plain = (ems[f"gltf_light_{i}"] for i in (3, 4, 5, 6))
    # Point: at the parent's (0, 1, 0) + 2 x (0.25, 0, 0); 1 m below it the weight is I / 1.
    np.testing.assert_allclose(np.array(mi.traverse(point)["position"]).ravel(), [0.5, 1, 0], atol=1e-6)
    _, w = emitted(point, [[0.5, 0.0, 0.0]])
    np.testing.assert_allclose(w[0], [8.0, 4.0, 2.0], rtol=1e-6)  # range 0.5 ignored: 1 m away still lit
    # Spot at (0, 2, 0) looking down: full on its axis, Mitsuba's linear ramp inside, 0 outside.
    angles = np.array([0.0, 0.2, 0.45, 0.59, 0.61, 1.0])
    x = np.c_[2 * np.tan(angles), np.zeros(6), np.zeros(6)]
    d, w = emitted(spot, x)
    np.testing.assert_allclose(d[0], [0, 1, 0], atol=1e-6)
    falloff = w[:, 1] * (4 + x[:, 0] ** 2) / 20.0
    want = np.clip((0.6 - angles) / (0.6 - 0.3), 0, 1)
    np.testing.assert_allclose(falloff, want, atol=1e-5)
    # Directional: the node's -z (a rotation about z keeps it), irradiance = intensity.
    d, w = emitted(sun, [[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(d[0], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(w[0], [3, 3, 3], rtol=1e-6)
    # The default spot: at the matrix's translation, facing -z, cone pi/4, no ramp below 0 degrees.
    params = mi.traverse(plain)
    np.testing.assert_allclose(np.array(params["to_world"].matrix).reshape(4, 4)[:3, 3], [3, 4, 5], atol=1e-6)
    assert float(np.array(params["cutoff_angle"]).ravel()[0]) == pytest.approx(45.0)
    assert float(np.array(params["beam_width"]).ravel()[0]) == 0.0
    d, w = emitted(plain, [[3.0, 4.0, 4.0]])
    np.testing.assert_allclose(d[0], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(w[0], [1, 1, 1], rtol=1e-6)
    summary = LightSet(scene).summary()
    assert (summary["point_lights"], summary["spot_lights"], summary["infinite_lights"], summary["triangle_lights"]) \
        == (1, 2, 1, 1)


def camera_origin(scene):
    return np.array(scene.sensors()[0].world_transform().matrix).reshape(4, 4)[:3, 3]


def test_gltf_camera_node_is_used(tmp_path):
    cam = pygltflib.Node(camera=0, translation=[0.0, 0.5, 5.0])  # glTF cameras look down -z
    path = write_gltf(tmp_path / "cam.gltf", [(LAMP_V, [[0, 1, 2]], 0, {})], gltf_materials(), camera_node=cam)
    scene = load_file(path, res=(30, 20))
    np.testing.assert_allclose(camera_origin(scene), [0, 0.5, 5], atol=1e-5)
    to_world = np.array(scene.sensors()[0].world_transform().matrix).reshape(4, 4)
    np.testing.assert_allclose(to_world[:3, 2], [0, 0, -1], atol=1e-5)  # Mitsuba looks down its +z
    assert render(scene).shape == (20, 30, 3)


def test_nested_gltf_camera_falls_back_to_the_default_camera(tmp_path):
    """trimesh would place a child camera by its local transform alone: wrong, so it is not used."""
    cam = pygltflib.Node(camera=0, translation=[0.0, 0.5, 5.0])
    path = tmp_path / "nested.gltf"
    write_gltf(path, [(LAMP_V, [[0, 1, 2]], 0, {"translation": [0, 0, 1]})], gltf_materials(), camera_node=cam)
    doc = pygltflib.GLTF2.load(str(path))
    doc.nodes[0].children, doc.scenes[0].nodes = [1], [0]
    doc.save(str(path))
    assert np.linalg.norm(camera_origin(load_file(str(path))) - [0, 0.5, 5]) > 1


# --- Mitsuba XML ------------------------------------------------------------------------------------

XML_SHAPE = """<shape type="obj"><string name="filename" value="meshes/tri.obj"/>
    <emitter type="area"><rgb name="radiance" value="1, 2, 3"/></emitter></shape>"""
XML_SENSOR = """<sensor type="perspective"><float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="30"/></film></sensor>"""


def write_xml(tmp_path, body):
    (tmp_path / "meshes").mkdir(exist_ok=True)
    (tmp_path / "meshes" / "tri.obj").write_text("v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n")
    path = tmp_path / "scene.xml"
    path.write_text(f'<scene version="3.0.0">{body}</scene>')
    return str(path)


def test_xml_relative_paths_and_res_override(tmp_path, monkeypatch):
    path = write_xml(tmp_path, XML_SENSOR + XML_SHAPE)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # meshes/tri.obj must resolve against the XML file, not the cwd
    assert render(load_file(path)).shape == (30, 40, 3)
    scene = load_file(path, res=(24, 16))
    np.testing.assert_allclose(value(mi.traverse(scene.emitters()[0]), "radiance.value"), [1, 2, 3])
    img = render(scene)
    assert img.shape == (16, 24, 3) and lit_fraction(img) > 0.05


def test_xml_without_sensor_gets_default_camera(tmp_path):
    sky = '<emitter type="constant"><rgb name="radiance" value="0.5"/></emitter>'
    scene = load_file(write_xml(tmp_path, XML_SHAPE + sky), res=(32, 24))
    assert len(scene.emitters()) == 2  # rebuilt with its area light and its environment
    img = render(scene)
    assert img.shape == (24, 32, 3) and lit_fraction(img) > 0.05


# --- bad input --------------------------------------------------------------------------------------

def _obj_with(tmp_path, obj=OBJ, mtl=MTL):
    return write_obj(tmp_path, obj, mtl)


BAD = {
    "missing file": (lambda t: str(t / "nope.obj"), "cannot read"),
    "directory": (lambda t: str((t / "d.obj").mkdir() or t / "d.obj"), "cannot read"),
    "unknown extension": (lambda t: str((t / "x.ply").write_text("ply") and t / "x.ply"), "unknown scene file"),
    "malformed xml": (lambda t: write_xml(t, "<shape type='obj'>"), "Start-end tags mismatch"),
    "xml unknown plugin": (lambda t: write_xml(t, "<shape type='nosuch'/>"), "nosuch"),
    "xml without geometry": (lambda t: write_xml(t, XML_SENSOR), "no geometry"),
    "garbage obj": (lambda t: _obj_with(t, "hello world\nthis is not an obj\n"), "no geometry"),
    "binary obj": (lambda t: str((t / "b.obj").write_bytes(bytes(range(256))) and t / "b.obj"), "not a text"),
    "obj without faces": (lambda t: _obj_with(t, "v 0 0 0\nv 1 0 0\n"), "no geometry"),
    "obj bad face index": (lambda t: _obj_with(t, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"), "malformed OBJ"),
    "missing mtl": (lambda t: _obj_with(t, OBJ.replace("scene.mtl", "other.mtl")), "'other.mtl' not found"),
    "mtl Ke not a number": (lambda t: _obj_with(t, mtl=MTL.replace("Ke 5 4 3", "Ke 5 x 3")), "Ke is not a number"),
    "mtl Ke two numbers": (lambda t: _obj_with(t, mtl=MTL.replace("Ke 5 4 3", "Ke 5 4")), "1 or 3 numbers"),
    "negative Ke": (lambda t: _obj_with(t, mtl=MTL.replace("Ke 5 4 3", "Ke 5 -4 3")), "negative, NaN"),
    "NaN Ke": (lambda t: _obj_with(t, mtl=MTL.replace("Ke 5 4 3", "Ke nan 4 3")), "negative, NaN"),
    "NaN obj vertex": (lambda t: _obj_with(t, OBJ.replace("v 1 0 1", "v 1 nan 1")), "NaN or Inf vertex"),
    "malformed gltf json": (lambda t: str((t / "s.gltf").write_text('{"asset": ') and t / "s.gltf"), "malformed glTF"),
    "garbage glb": (lambda t: str((t / "s.glb").write_bytes(b"not a glb at all") and t / "s.glb"), "malformed glTF"),
    "gltf without meshes": (lambda t: str((t / "e.gltf").write_text('{"asset": {"version": "2.0"}}')
                                          and t / "e.gltf"), "no geometry"),
    "Inf gltf vertex": (lambda t: gltf_scene(t / "s.gltf", V=LAMP_V * [1, np.inf, 1]), "NaN or Inf vertex"),
    "negative emissiveFactor": (lambda t: gltf_scene(t / "s.glb", emissive=(1, -1, 1)), "negative, NaN"),
    "negative emissiveStrength": (lambda t: gltf_scene(t / "s.gltf", strength=-2.0), "negative, NaN"),
    "unknown gltf light type": (lambda t: gltf_with_lights(t / "l.gltf", [*LIGHTS[:3], {"type": "area"}]),
                                "unknown KHR_lights_punctual type 'area'"),
    "gltf spot cone inverted": (lambda t: gltf_with_lights(t / "l.gltf", [*LIGHTS[:3], {
        "type": "spot", "spot": {"innerConeAngle": 0.5, "outerConeAngle": 0.2}}]), "innerConeAngle <= outerConeAngle"),
    "negative gltf light": (lambda t: gltf_with_lights(t / "l.glb", [{**LIGHTS[0], "intensity": -1}, *LIGHTS[1:]]),
                            "negative, NaN"),
    "undefined gltf light": (lambda t: gltf_with_lights(t / "l.gltf", refs=(0, 1, 2, 9)), "light 9, which is not defined"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_naming_the_file(tmp_path, case):
    make, expected = BAD[case]
    path = make(tmp_path)
    with pytest.raises(InputError) as info:
        load_file(path)
    message = str(info.value)
    assert "\n" not in message and path in message and expected in message, message


def test_unreadable_file(tmp_path):
    path = write_obj(tmp_path)
    (tmp_path / "scene.obj").chmod(0)
    try:
        open(path).close()
        pytest.skip("running with permissions that read any file (root)")
    except PermissionError:
        pass
    with pytest.raises(InputError, match="cannot read file"):
        load_file(path)


# --- the file's own integrator settings ----------------------------------------------------------

XML_ROOM = """<default name="depth" value="3"/>
    <integrator type="path"><integer name="max_depth" value="$depth"/>
    <boolean name="hide_emitters" value="true"/></integrator>
    <shape type="cube"><transform name="to_world"><scale value="6"/></transform>
    <bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance" value="0.8"/></bsdf></bsdf></shape>"""


def test_integrator_settings_of_each_file_kind(tmp_path):
    """A path integrator's max_depth ($default resolved) and hide_emitters; a wrapper's nested
    integrator; nothing for files that carry no renderer settings."""
    from slc.scenes.files import integrator_settings
    assert integrator_settings(write_xml(tmp_path, XML_ROOM + XML_SHAPE)) == {"max_depth": 3, "hide_emitters": True}
    aov = '<integrator type="aov"><string name="aovs" value="d:depth"/><integrator type="path">' \
          '<integer name="max_depth" value="7"/></integrator></integrator>'
    assert integrator_settings(write_xml(tmp_path, aov + XML_SHAPE)) == {"max_depth": 7}
    assert integrator_settings(write_xml(tmp_path, XML_SHAPE)) == {}
    assert integrator_settings(write_obj(tmp_path)) == {}


def test_render_uses_the_files_max_depth_and_hide_emitters(tmp_path):
    """Without flags, ``slc render`` of an XML whose path has max_depth 3 and hide_emitters renders
    bit-identically to the same flags given, differs from depth 5 (the built-in default), and
    writes the values used into the JSON; a flag still wins."""
    import json

    from slc import cli, fileio
    box = XML_SENSOR.replace("</film>", '<rfilter type="box"/></film>')  # exact: no splatting order
    path = write_xml(tmp_path, box + XML_ROOM + XML_SHAPE)

    def run(name, *flags):
        out = tmp_path / f"{name}.exr"
        assert (cli.main(["render", path, "--res", "16x12", "--spp", "4", "--sampler", "power", "--quiet", "--out", str(out),
                          *flags])
                or 0) == 0
        return fileio.read_exr(str(out)), json.loads((tmp_path / f"{name}.json").read_text())

    own, js = run("own")
    assert (js["max_depth"], js["hide_emitters"]) == (3, True)
    given, _ = run("given", "--max-depth", "3", "--hide-emitters")
    np.testing.assert_array_equal(own, given)
    deeper, js5 = run("deeper", "--max-depth", "5")
    assert (js5["max_depth"], js5["hide_emitters"]) == (5, True)
    assert deeper.mean() > own.mean() * 1.01, "depth 5 must add light in a closed room"
    _, shown = run("shown", "--no-hide-emitters")
    assert (shown["max_depth"], shown["hide_emitters"]) == (3, False)
