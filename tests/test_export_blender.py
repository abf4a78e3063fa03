"""The scene converter for Blender Cycles (slc.export).

The description half runs everywhere. The Cycles half needs an interpreter with ``bpy`` (given by
$SLC_BLENDER_PYTHON; bpy 5.0.1 cannot share slc's environment, see docs/cycles.md) and is skipped
without one.
"""
import json
import os
import subprocess

import numpy as np
import pytest
import trimesh

from slc import fileio, scenes
from slc.backend import mi
from slc.errors import InputError
from slc.export import cycles, description


def test_description_of_tiny_keeps_lights_camera_and_materials(tmp_path):
    scene = scenes.load("tiny", (32, 24))
    meta = description.write(str(tmp_path / "d.npz"), scene, 5, True)
    data = np.load(tmp_path / "d.npz")
    assert json.loads(str(data["meta"])) == meta
    emitting = [s for s in meta["shapes"] if s["radiance"] is not None]
    assert sum(len(data[f"F{s['index']}"]) for s in emitting) == 48
    for s, shape in zip(meta["shapes"], scene.shapes()):
        assert np.allclose(data[f"V{s['index']}"].ravel(), np.array(shape.vertex_positions_buffer()))
        assert not s["normals"] and not s["two_sided"]  # in-memory meshes: flat, one-sided diffuse
    assert meta["camera"]["size"] == [32, 24] and meta["camera"]["x_fov"] == pytest.approx(50.0)
    assert np.allclose(meta["camera"]["to_world"], np.array(scene.sensors()[0].world_transform().matrix)[..., 0])
    assert (meta["max_depth"], meta["hide_emitters"]) == (5, True)


def test_description_refuses_what_it_cannot_convert():
    scene = mi.load_dict({"type": "scene", "s": {"type": "sphere"}, "p": {"type": "point"}})
    with pytest.raises(InputError, match="only area emitters"):
        description.describe(scene, 5, False)


def _bpy_python():
    try:
        return cycles.find_python(os.environ.get("SLC_BLENDER_PYTHON"))
    except InputError:
        pytest.skip("no interpreter with bpy (set SLC_BLENDER_PYTHON)")


def _quad(path, y, down):
    V = np.array([[-0.3, y, -0.3], [0.3, y, -0.3], [0.3, y, 0.3], [-0.3, y, 0.3]])
    F = np.array([[0, 1, 2], [0, 2, 3]]) if down else np.array([[0, 2, 1], [0, 3, 2]])
    trimesh.Trimesh(V, F, process=False).export(path, include_normals=False)


def _xml_scene(tmp_path):
    """A floor, a smooth sphere (OBJ without normals: Mitsuba computes them), a lamp facing down
    and one facing up (one-sided: it must add nothing below it)."""
    floor = trimesh.Trimesh([[-2, 0, -2], [2, 0, -2], [2, 0, 2], [-2, 0, 2]], [[0, 2, 1], [0, 3, 2]], process=False)
    floor.export(tmp_path / "floor.obj", include_normals=False)
    sphere = trimesh.creation.icosphere(1, 0.6)  # coarse: flat shading would show its facets
    sphere.apply_translation([0.2, 0.6, -0.2])
    sphere.export(tmp_path / "sphere.obj", include_normals=False)
    _quad(tmp_path / "down.obj", 1.5, True)
    _quad(tmp_path / "up.obj", 1.2, False)
    shape = ('<shape type="obj"><string name="filename" value="{}.obj"/>'
             '<bsdf type="diffuse"><rgb name="reflectance" value="{}"/></bsdf>{}</shape>')
    lamp = '<emitter type="area"><rgb name="radiance" value="{}"/></emitter>'
    xml = ('<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="3"/></integrator>'
           '<sensor type="perspective"><float name="fov" value="45"/>'
           '<transform name="to_world"><lookat origin="0, 1.3, -2.2" target="0.1, 0.5, 0" up="0, 1, 0"/></transform>'
           '<film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/>'
           '<rfilter type="box"/></film></sensor>'
           + shape.format("floor", "0.6 0.5 0.4", "") + shape.format("sphere", "0.3 0.6 0.3", "")
           + shape.format("down", "0 0 0", lamp.format("4 4 3")) + shape.format("up", "0 0 0", lamp.format("9 9 9"))
           + "</scene>")
    (tmp_path / "scene.xml").write_text(xml)
    return scenes.load(str(tmp_path / "scene.xml"))


def _halves_mean_and_se(a, b):
    """Image mean of (a + b) / 2 and its standard error from the per-pixel spread of a - b."""
    a, b = np.asarray(a, np.float64)[..., :3].mean(-1), np.asarray(b, np.float64)[..., :3].mean(-1)
    return 0.5 * (a + b).mean(), (a - b).std() / (2 * np.sqrt(a.size))


def test_cycles_converged_mean_equals_mitsuba(tmp_path):
    python = _bpy_python()
    scene = _xml_scene(tmp_path)
    meta = description.write(str(tmp_path / "d.npz"), scene, 3, False)
    assert [s["normals"] for s in meta["shapes"]] == [True, True, True, True]  # Mitsuba computed them
    jobs = [{"exr": str(tmp_path / f"c{s}.exr"), "light_tree": True, "seed": s, "samples": 256} for s in (1, 2)]
    cycles.run(python, str(tmp_path / "d.npz"), jobs)
    c = _halves_mean_and_se(*(fileio.read_exr(j["exr"]) for j in jobs))
    integ = mi.load_dict({"type": "path", "max_depth": 3})
    m = _halves_mean_and_se(*(np.array(mi.render(scene, integrator=integ, spp=256, seed=s)) for s in (1, 2)))
    assert c[0] > 0.01
    assert abs(c[0] - m[0]) < 4 * np.hypot(c[1], m[1]), (c, m)


def test_blender_mesh_gets_mitsubas_vertex_normals(tmp_path):
    """Smooth shading uses the description's normals, not Blender's own: they are tilted here so
    that Blender's would differ."""
    python = _bpy_python()
    description.write(str(tmp_path / "d.npz"), _xml_scene(tmp_path), 3, False)
    data = dict(np.load(tmp_path / "d.npz"))
    for k in [k for k in data if k.startswith("N")]:
        tilted = data[k] + np.array([0.4, 0.0, 0.0], np.float32)
        data[k] = tilted / np.linalg.norm(tilted, axis=1, keepdims=True)
    np.savez(tmp_path / "d.npz", **data)
    code = ("import sys, json, numpy as np, bpy\n"
            "from slc.export import blender\n"
            "meta = blender.build(sys.argv[1]); d = np.load(sys.argv[1]); out = []\n"
            "for s in meta['shapes']:\n"
            "    m = bpy.data.objects[s['name']].data\n"
            "    cn = np.array([v.vector[:] for v in m.corner_normals])\n"
            "    vi = np.array([l.vertex_index for l in m.loops])\n"
            "    out.append(float(np.abs(cn - d['N%d' % s['index']][vi]).max()))\n"
            "print(json.dumps(out))\n")
    p = subprocess.run([python, "-c", code, str(tmp_path / "d.npz")], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=cycles.SRC))
    assert p.returncode == 0, p.stderr[-2000:]
    assert max(json.loads(p.stdout.strip().splitlines()[-1])) < 1e-3


def test_cycles_renders_tiny(tmp_path):
    """tiny converts and renders at its size. Its means differ by ~7 %: its coplanar lights overlap,
    and Mitsuba's light sampling counts both where a hit sees one (see docs/cycles.md)."""
    python = _bpy_python()
    description.write(str(tmp_path / "d.npz"), scenes.load("tiny", (24, 16)), 5, True)
    res = cycles.run(python, str(tmp_path / "d.npz"),
                     [{"exr": str(tmp_path / "t.exr"), "light_tree": False, "seed": 0, "samples": 16}])
    img = fileio.read_exr(str(tmp_path / "t.exr"))
    assert img.shape[:2] == (16, 24) and res[0]["samples"] == 16
    assert 0.05 < img[..., :3].mean() < 0.15
