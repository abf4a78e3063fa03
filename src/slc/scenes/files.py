"""Scene files -> ``mi.Scene``: Mitsuba XML as Mitsuba reads it; OBJ+MTL and glTF 2.0 via trimesh.

OBJ and glTF carry no renderer settings, so their materials become a diffuse BSDF plus, when they
emit, an area emitter, one in-memory mesh per material, seen by a default camera unless the glTF
has one. A glTF's ``KHR_lights_punctual`` lights become Mitsuba ``point``, ``spot`` and
``directional`` emitters (``_gltf_lights``). Every problem with a file surfaces as one
``InputError`` line naming it, never a traceback.
"""
import io
import math
import os
import re

import numpy as np
import pygltflib
import trimesh

from slc.backend import mi
from slc.errors import InputError
from slc.scenes.geometry import area_emitter, camera, diffuse, merge, mesh

DEFAULT_RES = (512, 384)
DEFAULT_FOV = 60.0  # degrees, x axis
GREY = 0.5          # reflectance of surfaces whose file gives no colour
_VIEW_DIR = np.array([0.6, 0.5, 1.4]) / np.linalg.norm([0.6, 0.5, 1.4])  # from above, front, right


def load_file(path, res=None):
    """Load a scene file; ``res`` (W, H) overrides the film size, None keeps the file's own.

    The file is read here first so that a missing or unreadable one reads the same in every format.
    """
    loader = _LOADERS.get(os.path.splitext(path)[1].lower())
    if loader is None:
        raise InputError(f"{path}: unknown scene file type; expected .xml, .obj, .gltf or .glb")
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise InputError(f"{path}: cannot read file ({e.strerror})") from None
    return loader(path, data, res)


def integrator_settings(path):
    """A Mitsuba XML's own integrator ``max_depth`` and ``hide_emitters``, as a dict of the ones
    it sets ({} for OBJ / glTF, which carry no renderer settings). Render and compare use them
    when no flag is given, as they use the file's film size: the file then renders as Mitsuba
    renders it. Each is taken from the first integrator in the file that sets it (a wrapper such
    as ``aov`` sets neither; its nested ``path`` does). ``$name`` defaults are resolved."""
    if os.path.splitext(path)[1].lower() != ".xml":
        return {}
    try:
        state = mi.parser.parse_file(mi.parser.ParserConfig(mi.variant()), path)
    except Exception as e:  # noqa: BLE001 - as in _load_xml
        raise InputError(f"{path}: {_first_line(e)}") from None
    found = {}
    for node in state.nodes:
        if node.type == mi.ObjectType.Integrator:
            for key, kind in (("max_depth", int), ("hide_emitters", bool)):
                if key in node.props and key not in found:
                    found[key] = kind(node.props[key])
    return found


def _first_line(e):
    """A library's message, shortened to its first line without Mitsuba's ``[file.cpp:N]`` tag."""
    lines = str(e).strip().splitlines() or [type(e).__name__]
    return re.sub(r"^\[[\w.]+:\d+\]\s*", "", lines[0])


# --- Mitsuba XML -----------------------------------------------------------------------------------

def _load_xml(path, data, res):
    try:
        scene = mi.load_file(path)
    except Exception as e:  # noqa: BLE001 - Mitsuba raises RuntimeError for every parse/plugin error
        raise InputError(f"{path}: {_first_line(e)}") from None
    if not scene.shapes():
        raise InputError(f"{path}: no geometry")
    for m in (s for s in scene.shapes() if isinstance(s, mi.Mesh)):
        _check_finite(path, np.array(m.vertex_positions_buffer()))  # built-in shapes too (rectangle)
    if not scene.sensors():
        return _with_default_camera(scene, res)
    if res is not None:
        for sensor in scene.sensors():
            params = mi.traverse(sensor)
            params["film.size"] = list(map(int, res))  # the film resizes its crop window with it
            params.update()
    return scene


def _with_default_camera(scene, res):
    """A sensor can't be added to a loaded scene: rebuild it from its own objects plus a camera."""
    bbox = scene.bbox()
    parts = {"type": "scene", "sensor": _default_camera(np.array(bbox.min), np.array(bbox.max), res)}
    parts.update({f"shape_{i}": s for i, s in enumerate(scene.shapes())})
    # Area emitters travel with their shapes; environment, point and spot emitters stand alone.
    parts.update({f"emitter_{i}": e for i, e in enumerate(scene.emitters()) if e.get_shape() is None})
    if scene.integrator() is not None:
        parts["integrator"] = scene.integrator()
    return mi.load_dict(parts)


# --- OBJ + MTL and glTF: trimesh geometry, our materials ----------------------------------------

def _load_obj(path, data, res):
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text OBJ file") from None
    # trimesh silently drops a material library it can't find; the lights would vanish with it.
    lib = re.search(r"^\s*mtllib\s+(.+?)\s*$", text, re.M)
    if lib and not os.path.isfile(os.path.join(os.path.dirname(path), lib.group(1))):
        raise InputError(f"{path}: material library {lib.group(1)!r} not found")
    tm = _trimesh_load(path, io.StringIO(text), "obj")

    def material(geom):
        mat = getattr(geom.visual, "material", None)
        if mat is None:  # no MTL, or a `usemtl` name the MTL doesn't define
            return "default", (GREY,) * 3, (0.0,) * 3
        kw = mat.kwargs  # trimesh parses Kd into floats but leaves unknown keys such as Ke as strings
        return mat.name, _rgb(path, mat.name, "Kd", kw.get("kd", GREY)), _rgb(path, mat.name, "Ke", kw.get("ke", 0.0))

    return _build(path, tm, material, res)


def _load_gltf(path, data, res):
    ext = os.path.splitext(path)[1].lower()
    try:
        doc = (pygltflib.GLTF2.load_from_bytes(data) if ext == ".glb"
               else pygltflib.GLTF2.from_json(data.decode("utf-8"), infer_missing=True))
        if doc is None:
            raise ValueError("no JSON chunk")
    except Exception as e:  # noqa: BLE001 - json, struct, unicode and dataclass errors alike
        raise InputError(f"{path}: malformed glTF ({_first_line(e)})") from None
    materials = [_gltf_material(path, i, m) for i, m in enumerate(doc.materials)]
    # trimesh drops KHR_materials_emissive_strength and rounds baseColorFactor to 8 bits, and keeps
    # no material index, only the name: name each material by its index to find it again.
    for i, m in enumerate(doc.materials):
        m.name = str(i)
    data = b"".join(doc.save_to_bytes()) if ext == ".glb" else doc.gltf_to_json().encode()
    tm = _trimesh_load(path, io.BytesIO(data), ext[1:])

    def material(geom):
        mat = getattr(geom.visual, "material", None)
        if mat is None:  # a primitive without a material
            return "default", (GREY,) * 3, (0.0,) * 3
        return materials[int(mat.name)]

    return _build(path, tm, material, res, _gltf_camera(doc, tm, res or DEFAULT_RES), _gltf_lights(path, doc))


def _gltf_material(path, i, m):
    name = m.name or f"material {i}"
    pbr = m.pbrMetallicRoughness
    base = pbr.baseColorFactor if pbr and pbr.baseColorFactor is not None else [1.0, 1.0, 1.0, 1.0]
    strength = (m.extensions or {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    emission = np.multiply(_rgb(path, name, "emissiveFactor", m.emissiveFactor or 0.0),
                           _rgb(path, name, "emissiveStrength", strength))
    return f"{i}_{name}", _rgb(path, name, "baseColorFactor", base[:3]), tuple(emission.tolist())


def _gltf_camera(doc, tm, res):
    """The file's perspective camera, when trimesh found one and placed it right: trimesh gives a
    camera node its own transform only, which is its world transform just for root nodes."""
    roots = doc.scenes[doc.scene or 0].nodes if doc.scenes else []
    if not tm.has_camera or any(n.camera is not None and i not in roots for i, n in enumerate(doc.nodes)):
        return None
    T = np.asarray(tm.camera_transform)
    fov_x = 2 * math.degrees(math.atan(math.tan(math.radians(tm.camera.fov[1]) / 2) * res[0] / res[1]))
    origin = T[:3, 3]  # glTF cameras look down -z with +y up
    return camera(origin, origin - T[:3, 2], fov_x, res, up=T[:3, 1])


def _node_matrix(node):
    """A glTF node's local transform: its column-major ``matrix``, else T * R * S."""
    if node.matrix is not None:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T
    x, y, z, w = node.rotation or (0.0, 0.0, 0.0, 1.0)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    M = np.eye(4)
    M[:3, :3] = R * np.asarray(node.scale or (1.0, 1.0, 1.0), np.float64)[None, :]
    M[:3, 3] = node.translation or (0.0, 0.0, 0.0)
    return M


def _gltf_lights(path, doc):
    """``KHR_lights_punctual`` lights of the nodes of the file's scene -> Mitsuba emitter dicts.

    Units: glTF gives point and spot intensity in candela and directional in lux; they are taken
    one to one as Mitsuba's radiant intensity (W/sr) and irradiance (W/m^2), times ``color``, as
    the file's emissive materials are (a photometric reading, /683 lm/W at 555 nm, only scales the
    image: ``--exposure``). Position and direction (the node's -z) come from the node's world
    transform; the light ignores the node's scale, as the extension says. A spot's outerConeAngle
    and innerConeAngle become Mitsuba's ``cutoff_angle`` and ``beam_width``: the extension suggests a
    smooth ramp that is squared-linear in the cosine between them, Mitsuba's ramp is linear in the
    angle, so the rim differs in shape but not in extent. ``range`` is ignored (the extension
    allows that: it is a hint that a light may be culled there); the fall-off is inverse-square
    everywhere, which is what the samplers' culling is built on."""
    lights = (doc.extensions or {}).get("KHR_lights_punctual", {}).get("lights", [])
    if not lights:
        return {}
    out = {}

    def visit(i, parent, seen):
        if i in seen or not 0 <= i < len(doc.nodes):
            raise InputError(f"{path}: malformed glTF (node {i} is missing or in a cycle)")
        node = doc.nodes[i]
        M = parent @ _node_matrix(node)
        ref = (node.extensions or {}).get("KHR_lights_punctual")
        if ref is not None:
            out[f"gltf_light_{i}"] = _gltf_light(path, lights, ref.get("light"), M)
        for c in node.children or []:
            visit(c, M, seen | {i})

    for root in (doc.scenes[doc.scene or 0].nodes if doc.scenes else []) or []:
        visit(root, np.eye(4), frozenset())
    return out


def _gltf_light(path, lights, index, M):
    if not isinstance(index, int) or not 0 <= index < len(lights) or not isinstance(lights[index], dict):
        raise InputError(f"{path}: a node refers to KHR_lights_punctual light {index!r}, which is not defined")
    light = lights[index]
    name = f"KHR_lights_punctual light {index}" + (f" ({light['name']!r})" if light.get("name") else "")
    kind = light.get("type")
    strength = _rgb(path, None, "intensity", light.get("intensity", 1.0), owner=name)
    colour = _rgb(path, None, "color", light.get("color", 1.0), owner=name)
    rgb = {"type": "rgb", "value": [float(c * v) for c, v in zip(colour, strength)]}
    position = M[:3, 3]
    axis = -M[:3, 2]
    if not np.all(np.isfinite(M)) or not np.linalg.norm(axis) > 0:
        raise InputError(f"{path}: {name}: its node's transform is singular or not finite")
    axis = axis / np.linalg.norm(axis)
    if kind == "point":
        return {"type": "point", "position": position.tolist(), "intensity": rgb}
    if kind == "directional":
        return {"type": "directional", "direction": axis.tolist(), "irradiance": rgb}
    if kind != "spot":
        raise InputError(f"{path}: {name}: unknown KHR_lights_punctual type {kind!r} (point, spot or directional)")
    cone = light.get("spot") or {}
    inner, outer = cone.get("innerConeAngle", 0.0), cone.get("outerConeAngle", math.pi / 4)
    if not (isinstance(inner, (int, float)) and isinstance(outer, (int, float)) and 0 <= inner <= outer <= math.pi / 2):
        raise InputError(f"{path}: {name}: spot cone angles must satisfy 0 <= innerConeAngle <= outerConeAngle "
                         f"<= pi/2, got {inner!r} and {outer!r}")
    up = [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0]
    to_world = mi.ScalarTransform4f().look_at(origin=position.tolist(), target=(position + axis).tolist(), up=up)
    return {"type": "spot", "to_world": to_world, "cutoff_angle": math.degrees(outer),
            "beam_width": math.degrees(inner), "intensity": rgb}


def _trimesh_load(path, stream, file_type):
    try:
        return trimesh.load(stream, file_type=file_type, force="scene", process=False,
                            resolver=trimesh.resolvers.FilePathResolver(path))
    except Exception as e:  # noqa: BLE001 - trimesh raises anything from IndexError to KeyError
        raise InputError(f"{path}: malformed {file_type.upper()} file ({_first_line(e)})") from None


def _build(path, tm, material, res, sensor=None, lights=None):
    """World-space triangles grouped by material -> one mesh each (face order kept), plus the
    file's other ``lights`` (Mitsuba emitter dicts) -> mi.Scene."""
    groups = {}
    for geom in tm.dump():  # copies with node transforms applied (winding flipped for mirrors)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # points and lines can't be rendered
        key, kd, ke = material(geom)
        groups.setdefault(key, (kd, ke, []))[2].append((np.asarray(geom.vertices), np.asarray(geom.faces)))
    if not groups:
        raise InputError(f"{path}: no geometry (no triangle faces)")
    parts = {"type": "scene"}
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i, (key, (kd, ke, pieces)) in enumerate(groups.items()):
        V, F = merge(*pieces)
        _check_finite(path, V)
        lo, hi = np.minimum(lo, V.min(0)), np.maximum(hi, V.max(0))
        name = f"mesh_{i}"
        parts[name] = mesh(name, V, F, diffuse(kd), area_emitter(ke) if max(ke) > 0 else None)
    parts["sensor"] = sensor or _default_camera(lo, hi, res)
    parts.update(lights or {})
    return mi.load_dict(parts)


def _rgb(path, material, what, value, owner=None):
    """An MTL/glTF colour (one or three numbers, maybe strings) -> 3 floats, or one clear error
    naming the ``material`` (or the ``owner``, e.g. a light)."""
    owner = owner or f"material {material!r}"
    try:
        v = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{path}: {owner}: {what} is not a number: {value!r}") from None
    if len(v) not in (1, 3):
        raise InputError(f"{path}: {owner}: {what} needs 1 or 3 numbers, got {len(v)}")
    if not np.all(np.isfinite(v) & (v >= 0)):
        raise InputError(f"{path}: {owner}: negative, NaN or Inf {what} {v.tolist()}")
    return tuple(float(x) for x in np.broadcast_to(v, 3))


def _check_finite(path, V):
    if not np.all(np.isfinite(V)):
        raise InputError(f"NaN or Inf vertex coordinates in {path}")


def _default_camera(lo, hi, res):
    """Look at the bbox centre along a fixed diagonal, from just far enough to fit its sphere."""
    w, h = res or DEFAULT_RES
    radius = 0.5 * (np.linalg.norm(hi - lo) or 1.0)  # a point-sized bbox still gets a valid view
    half_x = math.radians(DEFAULT_FOV) / 2
    half = min(half_x, math.atan(math.tan(half_x) * h / w))  # the narrower of the two fields
    centre = 0.5 * (lo + hi)
    return camera(centre + _VIEW_DIR * radius / math.sin(half), centre, DEFAULT_FOV, (w, h))


_LOADERS = {".xml": _load_xml, ".obj": _load_obj, ".gltf": _load_gltf, ".glb": _load_gltf}
