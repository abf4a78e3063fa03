"""A loaded ``mi.Scene`` -> a renderer-neutral description (numpy arrays + JSON), for Blender.

Blender's ``bpy`` 5.0.1 pins numpy < 2 and slc pins numpy 2.4.6, so the two cannot share one
Python environment: this half runs in slc's (Mitsuba) and writes one ``.npz`` file that
``slc.export.blender`` reads in the other (``bpy``, numpy and the standard library only).

What is kept is exactly what decides the image: world-space triangles per shape; the vertex
normals only where Mitsuba has them (it computes angle-weighted ones when a PLY/OBJ has none;
a mesh without them is shaded flat); the diffuse reflectance and whether the BSDF is two-sided
(Mitsuba's ``diffuse`` is black seen from below its shading normal, ``twosided`` is not); the
area emitter's radiance (one-sided, along the winding); the camera (to_world, horizontal field
of view, near clip, film size); the path settings (max_depth, hide_emitters). Anything else
(textures, other BSDFs, point, spot or environment emitters, non-mesh shapes) is refused with
one ``InputError`` line rather than converted approximately.
"""
import json

import numpy as np

from slc.backend import mi
from slc.errors import InputError


def _constant(params, key, what):
    value = params.get(key) if key in params.keys() else None
    if value is None:
        raise InputError(f"cannot convert {what} to Blender: only a constant RGB {key.split('.')[-2]} "
                         f"is supported (keys: {', '.join(params.keys())})")
    return [float(v) for v in np.ravel(np.array(value))[:3]]


def _bsdf(shape):
    bsdf = shape.bsdf()
    params = mi.traverse(bsdf)
    two_sided = bool(int(bsdf.flags()) & int(mi.BSDFFlags.BackSide))
    key = "brdf_0.reflectance.value" if two_sided else "reflectance.value"
    if not str(bsdf).startswith(("SmoothDiffuse", "TwoSided")) or (two_sided and "brdf_1.reflectance.value" in params.keys()):
        raise InputError(f"cannot convert the BSDF of shape {shape.id()!r} to Blender: only diffuse "
                         f"and twosided diffuse are supported, got {str(bsdf).split('[')[0]}")
    return _constant(params, key, f"the BSDF of shape {shape.id()!r}"), two_sided


def describe(scene: "mi.Scene", max_depth: int, hide_emitters: bool) -> tuple:
    """-> (meta dict, {name: array}): everything ``slc.export.blender.build`` needs."""
    for e in scene.emitters():
        if e.get_shape() is None:
            raise InputError(f"cannot convert emitter {str(e).split('[')[0]} to Blender: only area "
                             "emitters on meshes are supported")
    arrays, shapes = {}, []
    for i, shape in enumerate(scene.shapes()):
        if not isinstance(shape, mi.Mesh):
            raise InputError(f"cannot convert shape {shape.id()!r} to Blender: only triangle meshes are supported")
        reflectance, two_sided = _bsdf(shape)
        radiance = None
        if shape.emitter() is not None:
            radiance = _constant(mi.traverse(shape.emitter()), "radiance.value", f"the emitter of {shape.id()!r}")
        arrays[f"V{i}"] = np.array(shape.vertex_positions_buffer(), np.float32).reshape(-1, 3)
        arrays[f"F{i}"] = np.array(shape.faces_buffer(), np.int32).reshape(-1, 3)
        if shape.has_vertex_normals():
            arrays[f"N{i}"] = np.array(shape.vertex_normals_buffer(), np.float32).reshape(-1, 3)
        shapes.append({"name": shape.id() or f"shape_{i}", "index": i, "reflectance": reflectance,
                       "two_sided": two_sided, "radiance": radiance, "normals": shape.has_vertex_normals()})
    sensor = scene.sensors()[0]
    params = mi.traverse(sensor)
    bbox = scene.bbox()
    meta = {
        "shapes": shapes,
        "camera": {"to_world": np.array(sensor.world_transform().matrix, np.float64).reshape(4, 4).tolist(),
                   "x_fov": float(np.ravel(np.array(params["x_fov"]))[0]), "near_clip": float(sensor.near_clip()),
                   "size": [int(v) for v in sensor.film().crop_size()]},
        "bbox": [list(map(float, bbox.min)), list(map(float, bbox.max))],
        "max_depth": int(max_depth), "hide_emitters": bool(hide_emitters),
    }
    return meta, arrays


def write(path: str, scene: "mi.Scene", max_depth: int, hide_emitters: bool) -> dict:
    """Describe ``scene`` into the ``.npz`` file ``path`` (meta as JSON under the key ``meta``)."""
    meta, arrays = describe(scene, max_depth, hide_emitters)
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    return meta
