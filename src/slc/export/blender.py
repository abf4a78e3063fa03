"""A scene description (``slc.export.description``) -> a Blender scene, rendered with Cycles.

Runs in an interpreter that has ``bpy`` (Blender 5.0.1 as a Python module): it imports only
``bpy``, numpy and the standard library, never the rest of slc (see ``description`` for why).

    python -m slc.export.blender DESC.npz JOBS.json RESULTS.json    (bpy's interpreter, PYTHONPATH=src)

JOBS.json is a list of renders {"exr", "light_tree", "seed", and "samples" or "seconds" (as many
samples as fit, see ``equal_time``)}; RESULTS.json gets one {"samples", "seconds", ...} per job.

Each setting below makes Cycles compute what Mitsuba's ``path`` (and ``slc_path``) computes; the
comments say the Mitsuba behaviour it matches. Mitsuba's diffuse BSDF is black seen from below its
shading normal, and area emitters emit only on the front of the winding: both get a
"back-facing -> black" mix (two-sided emission made a test street +340 % too bright), and the
emitters sample their front only. Emission strength 1 x colour is Mitsuba's radiance.
"""
import json
import math
import sys
import time

import bpy
import mathutils
import numpy as np

#: Mitsuba's camera looks along local +z with +x to the image's left; Blender's along -z with +x right.
_MITSUBA_TO_BLENDER_CAMERA = np.diag([-1.0, 1.0, -1.0, 1.0])


def _node(tree, kind, **inputs):
    n = tree.nodes.new(kind)
    for k, v in inputs.items():
        n.inputs[k].default_value = v
    return n


def _black_where(tree, diffuse_below_normal: bool, camera_rays: bool):
    """Node output that is 1 where the Mitsuba surface gives black: the back face (Blender flips
    N there), below the shading normal (dot(incoming, N) < 0, for smooth normals) and, for
    ``hide_emitters``, camera rays."""
    geo = tree.nodes.new("ShaderNodeNewGeometry")
    out = geo.outputs["Backfacing"]
    if diffuse_below_normal:
        dot = tree.nodes.new("ShaderNodeVectorMath")
        dot.operation = "DOT_PRODUCT"
        tree.links.new(geo.outputs["Incoming"], dot.inputs[0])
        tree.links.new(geo.outputs["Normal"], dot.inputs[1])
        below = tree.nodes.new("ShaderNodeMath")
        below.operation = "LESS_THAN"
        tree.links.new(dot.outputs["Value"], below.inputs[0])
        below.inputs[1].default_value = 0.0
        out = _max(tree, out, below.outputs[0])
    if camera_rays:
        out = _max(tree, out, tree.nodes.new("ShaderNodeLightPath").outputs["Is Camera Ray"])
    return out


def _max(tree, a, b):
    m = tree.nodes.new("ShaderNodeMath")
    m.operation = "MAXIMUM"
    tree.links.new(a, m.inputs[0])
    tree.links.new(b, m.inputs[1])
    return m.outputs[0]


def _mix_to_black(tree, shader, fac):
    black = _node(tree, "ShaderNodeBsdfDiffuse", Color=(0, 0, 0, 1))
    mix = tree.nodes.new("ShaderNodeMixShader")
    tree.links.new(fac, mix.inputs["Fac"])
    tree.links.new(shader, mix.inputs[1])
    tree.links.new(black.outputs[0], mix.inputs[2])
    return mix.outputs[0]


def material(shape: dict, hide_emitters: bool):
    """Mitsuba diffuse (one- or two-sided) plus an optional one-sided area emitter."""
    mat = bpy.data.materials.new(shape["name"])
    mat.use_nodes = True
    tree = mat.node_tree
    tree.nodes.clear()
    parts = []
    if any(shape["reflectance"]):
        d = _node(tree, "ShaderNodeBsdfDiffuse", Color=(*shape["reflectance"], 1.0), Roughness=0.0).outputs[0]
        parts.append(d if shape["two_sided"] else _mix_to_black(tree, d, _black_where(tree, True, False)))
    if shape["radiance"] is not None:
        e = _node(tree, "ShaderNodeEmission", Color=(*shape["radiance"], 1.0), Strength=1.0).outputs[0]
        parts.append(_mix_to_black(tree, e, _black_where(tree, False, hide_emitters)))
        mat.cycles.emission_sampling = "FRONT"
    else:
        mat.cycles.emission_sampling = "NONE"
    if not parts:
        parts.append(_node(tree, "ShaderNodeBsdfDiffuse", Color=(0, 0, 0, 1)).outputs[0])
    if len(parts) == 2:
        add = tree.nodes.new("ShaderNodeAddShader")
        tree.links.new(parts[0], add.inputs[0])
        tree.links.new(parts[1], add.inputs[1])
        parts = [add.outputs[0]]
    tree.links.new(parts[0], tree.nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    return mat


def mesh_object(shape: dict, V, F, N, hide_emitters: bool):
    m = bpy.data.meshes.new(shape["name"])
    m.vertices.add(len(V))
    m.vertices.foreach_set("co", np.ascontiguousarray(V, np.float32).ravel())
    m.loops.add(F.size)
    m.loops.foreach_set("vertex_index", np.ascontiguousarray(F, np.int32).ravel())
    m.polygons.add(len(F))
    m.polygons.foreach_set("loop_start", np.arange(0, F.size, 3, dtype=np.int32))
    m.polygons.foreach_set("use_smooth", np.full(len(F), N is not None))
    m.update()
    if N is not None:  # Mitsuba's own (angle-weighted) vertex normals, not Blender's
        m.normals_split_custom_set_from_vertices(np.asarray(N, np.float64).tolist())
    m.materials.append(material(shape, hide_emitters))
    obj = bpy.data.objects.new(shape["name"], m)
    obj.cycles.shadow_terminator_offset = 0.0           # Mitsuba offsets nothing
    obj.cycles.shadow_terminator_geometry_offset = 0.0
    bpy.context.scene.collection.objects.link(obj)
    return obj


def camera(cam: dict, bbox):
    data = bpy.data.cameras.new("camera")
    data.sensor_fit = "HORIZONTAL"
    data.angle = math.radians(cam["x_fov"])
    data.clip_start = cam["near_clip"]
    data.clip_end = 10.0 * (1.0 + float(np.linalg.norm(np.subtract(bbox[1], bbox[0]))))  # beyond the scene
    obj = bpy.data.objects.new("camera", data)
    M = np.array(cam["to_world"]) @ _MITSUBA_TO_BLENDER_CAMERA
    obj.matrix_world = mathutils.Matrix(M.tolist())  # rows (a plain list would be read as columns)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def settings(scene, meta: dict, threads: int):
    w, h = meta["camera"]["size"]
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
    r.threads_mode, r.threads = "FIXED", threads
    r.film_transparent = False
    r.use_persistent_data = False
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    r.image_settings.color_mode = "RGB"
    c = scene.cycles
    c.device = "CPU"
    c.pixel_filter_type, c.filter_width = "BOX", 1.0    # Mitsuba's box filter, one pixel wide
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
    bounces = max(meta["max_depth"] - 2, 0)             # Mitsuba max_depth d = d - 2 bounces in Cycles
    c.max_bounces = c.diffuse_bounces = bounces
    c.glossy_bounces = c.transmission_bounces = c.volume_bounces = bounces
    c.caustics_reflective = c.caustics_refractive = True
    c.blur_glossy = 0.0
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0
    world = bpy.data.worlds.new("black")                # no environment: camera misses are black
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    scene.world = world


def build(path: str, threads: int = 2) -> dict:
    """Replace the current Blender scene with the description in ``path``; -> its meta."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    data = np.load(path)
    meta = json.loads(str(data["meta"]))
    scene = bpy.context.scene
    for s in meta["shapes"]:
        i = s["index"]
        mesh_object(s, data[f"V{i}"], data[f"F{i}"], data[f"N{i}"] if s["normals"] else None, meta["hide_emitters"])
    scene.camera = camera(meta["camera"], meta["bbox"])
    settings(scene, meta, threads)
    return meta


def render(exr: str, light_tree: bool, seed: int, samples: int) -> dict:
    """One Cycles render of ``samples`` spp to ``exr``. -> {"samples", "seconds" (from the first
    path-tracing progress report to the end: scene sync excluded), "cpu_seconds" (this process,
    all threads, sync included), "wall_seconds"}."""
    scene = bpy.context.scene
    c = scene.cycles
    c.use_light_tree, c.seed, c.samples, c.time_limit = light_tree, seed, int(samples), 0.0
    started = []
    handler = lambda s: started or ("Sample" in s and started.append(time.perf_counter()))  # noqa: E731
    bpy.app.handlers.render_stats.append(handler)
    scene.render.filepath = exr
    t, cpu = time.perf_counter(), time.process_time()
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        bpy.app.handlers.render_stats.remove(handler)
    end = time.perf_counter()
    return {"samples": int(samples), "seconds": end - (started[0] if started else t), "wall_seconds": end - t,
            "cpu_seconds": time.process_time() - cpu, "blender": bpy.app.version_string,
            "sampling_pattern": c.sampling_pattern, "light_sampling_threshold": c.light_sampling_threshold}


def equal_time(exr: str, light_tree: bool, seed: int, seconds: float) -> dict:
    """As many samples as fit in ``seconds``, measured rather than cut by Cycles' time limit (which
    does not say how many samples it finished): time 4 samples, then a third of the budget, then
    render the count that the second rate predicts."""
    n = 4
    for share in (1 / 3, 1.0):
        r = render(exr, light_tree, seed, n)
        n = max(1, int(round(share * seconds * r["samples"] / max(r["seconds"], 1e-3))))
    return render(exr, light_tree, seed, n)


def main(argv=None):
    desc, jobs_path, results_path = (argv or sys.argv[1:])[:3]
    with open(jobs_path) as f:
        jobs = json.load(f)
    build(desc, threads=jobs[0].get("threads", 2) if jobs else 2)
    results = []
    for job in jobs:
        if "seconds" in job:
            results.append(equal_time(job["exr"], job["light_tree"], job["seed"], job["seconds"]))
        else:
            results.append(render(job["exr"], job["light_tree"], job["seed"], job["samples"]))
        with open(results_path, "w") as f:
            json.dump(results, f)


if __name__ == "__main__":
    main()
