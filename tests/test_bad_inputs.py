"""Every bad input to ``slc render`` ends with exit code 2, one ``slc: ...`` line on stderr naming
the problem (no traceback) and no file written or changed.

Each case runs the command in this process (``slc.cli.main``, stderr read at the file descriptor,
so Mitsuba's and Dr.Jit's own messages count too, but Python's logging goes to pytest's handler);
the cases in ``END_TO_END``, one of each kind, also run the real command in a subprocess. The tests run as root here, where permission bits don't
stop writes, so the unwritable output is a path below a regular file.
"""
import os
import subprocess
import sys

import numpy as np
import pytest

_QUAD = "v -1 0 -1\nv -1 0 1\nv 1 0 1\nv 1 0 -1\nv -0.2 1 -0.2\nv 0.2 1 -0.2\nv 0 1 0.2\n"


def _obj(verts=_QUAD, lamp="5 6 7", mtl="lit.mtl"):
    return f"mtllib {mtl}\n{verts}usemtl floor\nf 1 2 3 4\nusemtl lamp\nf {lamp}\n"


def _mtl(ke="5 5 5", kd="0 0 0"):
    return f"newmtl floor\nKd 0.5 0.5 0.5\nnewmtl lamp\nKd {kd}\nKe {ke}\n"


def _xml(radiance, shape='<string name="filename" value="plain.obj"/>', kind="obj"):
    """A floor and a lamp, both mesh ``kind``; a radiance of None leaves the lamp dark."""
    emitter = "" if radiance is None else f'<emitter type="area"><rgb name="radiance" value="{radiance}"/></emitter>'
    return f"""<scene version="3.0.0">
  <shape type="{kind}">{shape}<bsdf type="diffuse"/></shape>
  <shape type="{kind}">{shape}
    <transform name="to_world"><translate y="2"/></transform>{emitter}
  </shape>
</scene>
"""


# Input files, written fresh for every case.
FILES = {
    "ok.obj": _obj(),
    "lit.mtl": _mtl(),
    "dark.mtl": "newmtl floor\nKd 0.5 0.5 0.5\nnewmtl lamp\nKd 0.5 0.5 0.5\n",
    "badkd.mtl": _mtl(kd="grey"),
    "neg.mtl": _mtl(ke="-1 2 2"),
    "nanke.mtl": _mtl(ke="nan 1 1"),
    "dark.obj": _obj(mtl="dark.mtl"),
    "badkd.obj": _obj(mtl="badkd.mtl"),
    "neg.obj": _obj(mtl="neg.mtl"),
    "nanke.obj": _obj(mtl="nanke.mtl"),
    "nomtl.obj": _obj(mtl="missing.mtl"),
    "index.obj": _obj(lamp="5 6 99"),
    "garbage.obj": "mtllib lit.mtl\nv 1 2\nv x y z\nf 1 2 3\n",
    "nan.obj": _obj(verts=_QUAD.replace("v 0.2 1", "v nan 1")),
    "inf.obj": _obj(verts=_QUAD.replace("v 1 0 1", "v inf 0 1")),
    "flat.obj": _obj(verts=_QUAD + "v 0 1 0\nv 0.1 1 0\nv 0.2 1 0\n", lamp="8 9 10"),
    "truncated.xml": '<scene version="3.0.0"><shape type="obj"',
    "plain.obj": _QUAD + "f 1 2 3 4\n",
    "neg.xml": _xml("-1, 1, 1"),
    "dark.xml": _xml(None),
    "rect.xml": _xml("-1, 1, 1", shape="", kind="rectangle"),
    "bad.gltf": '{"asset": ',
    "bad.glb": b"glTF\x02\x00\x00\x00garbage",
    "scene.ply": "ply\n",
    "file.txt": "not a directory\n",
    "junk.ckpt.npz": b"PK\x03\x04 not a zip",
}

BAD = [  # id, arguments after `slc render` ({i}: input folder, {o}: output folder), words of the one line
    ("missing-file", ["{i}/nope.obj"], "no such scene file"),
    ("unknown-builtin", ["tinny"], "did you mean tiny"),
    ("unreadable-file", ["{i}/dir.obj"], "cannot read file"),
    ("unknown-file-type", ["{i}/scene.ply"], "unknown scene file type"),
    ("malformed-xml", ["{i}/truncated.xml"], "truncated.xml: parsing of xml file"),
    ("malformed-obj-index", ["{i}/index.obj"], "index.obj: malformed obj"),
    ("malformed-obj-text", ["{i}/garbage.obj"], "garbage.obj: malformed obj"),
    ("missing-mtl", ["{i}/nomtl.obj"], "material library 'missing.mtl' not found"),
    ("malformed-mtl", ["{i}/badkd.obj"], "badkd.mtl"),
    ("malformed-gltf", ["{i}/bad.gltf"], "bad.gltf: malformed gltf"),
    ("malformed-glb", ["{i}/bad.glb"], "bad.glb: malformed gltf"),
    ("no-emitters-obj", ["{i}/dark.obj"], "no emitters"),
    ("no-emitters-xml", ["{i}/dark.xml"], "no emitters"),
    ("nan-vertex", ["{i}/nan.obj"], "nan or inf vertex"),
    ("inf-vertex", ["{i}/inf.obj"], "nan or inf vertex"),
    ("negative-radiance-mtl", ["{i}/neg.obj"], "negative, nan or inf ke"),
    ("negative-radiance-xml", ["{i}/neg.xml"], "emission must be finite and non-negative"),
    ("negative-radiance-xml-rectangle", ["{i}/rect.xml"], "emission must be finite and non-negative"),
    ("nan-radiance", ["{i}/nanke.obj"], "negative, nan or inf ke"),
    ("zero-area-lights-only", ["{i}/flat.obj"], "zero area"),
    ("unknown-sampler", ["tiny", "--sampler", "magic"], "--sampler: invalid choice: 'magic'"),
    ("tolerance-zero", ["tiny", "--tolerance", "0"], "--tolerance: must be a positive finite number"),
    ("tolerance-negative", ["tiny", "--tolerance", "-0.001"], "--tolerance: must be a positive finite number"),
    ("tolerance-nan", ["tiny", "--tolerance", "nan"], "--tolerance: must be a positive finite number"),
    ("tolerance-inf", ["tiny", "--tolerance", "inf"], "--tolerance: must be a positive finite number"),
    ("tolerance-word", ["tiny", "--tolerance", "automatic"], "--tolerance: expected a number"),
    ("unknown-xi", ["tiny", "--xi", "magic"], "--xi: invalid choice: 'magic'"),
    ("unknown-culling", ["tiny", "--culling", "magic"], "--culling: invalid choice: 'magic'"),
    ("unknown-reservoir", ["tiny", "--reservoir", "magic"], "--reservoir: invalid choice: 'magic'"),
    ("leaf-size-zero", ["tiny", "--leaf-size", "0"], "--leaf-size: must be a positive integer"),
    ("target-survivors-zero", ["tiny", "--target-survivors", "0"], "--target-survivors: must be a positive finite"),
    ("exposure-zero", ["tiny", "--exposure", "0"], "--exposure: must be a positive finite number"),
    ("exposure-negative", ["tiny", "--exposure", "-2"], "--exposure: must be a positive finite number"),
    ("k-zero", ["tiny", "--k", "0"], "--k: must be a positive integer"),
    ("sets-zero", ["tiny", "--sets", "0"], "--sets: must be a positive integer"),
    ("sets-per-point-xi", ["tiny", "--sampler", "slc", "--xi", "poisson", "--sets", "4"], "1 for xi=poisson"),
    ("k-text", ["tiny", "--k", "two"], "--k: expected an integer"),
    ("spp-zero", ["tiny", "--spp", "0"], "--spp: must be a positive integer"),
    ("spp-negative", ["tiny", "--spp", "-4"], "--spp: must be a positive integer"),
    ("spp-per-pass-zero", ["tiny", "--spp-per-pass", "0"], "--spp-per-pass: must be a positive integer"),
    ("time-zero", ["tiny", "--time", "0"], "--time: must be a positive finite number"),
    ("time-nan", ["tiny", "--time", "nan"], "--time: must be a positive finite number"),
    ("max-depth-zero", ["tiny", "--max-depth", "0"], "--max-depth: must be a positive integer"),
    ("seed-negative", ["tiny", "--seed", "-1"], "--seed: must be in [0, 2^31)"),
    ("seed-too-large", ["tiny", "--seed", str(2**31)], "--seed: must be in [0, 2^31)"),
    ("checkpoint-every-negative", ["tiny", "--checkpoint-every", "-1"], "--checkpoint-every: must be >= 0"),
    ("res-malformed", ["tiny", "--res", "8by8"], "--res: expected widthxheight"),
    ("res-half", ["tiny", "--res", "8x"], "--res: expected widthxheight"),
    ("res-zero", ["tiny", "--res", "0x8"], "--res: width and height must be positive"),
    ("res-too-big", ["tiny", "--res", "4096x4096"], "resolution 4096x4096 needs about"),
    ("out-not-exr", ["tiny", "--out", "{o}/img.png"], "--out must name an .exr file"),
    ("out-below-file", ["tiny", "--out", "{i}/file.txt/img.exr"], "file.txt is not a directory"),
    ("out-is-directory", ["tiny", "--out", "{i}/dir.obj"], "must name an .exr"),
    ("out-exr-directory", ["tiny", "--out", "{i}/dir.exr"], "dir.exr: it is a directory"),
    ("json-below-file", ["tiny", "--json", "{i}/file.txt/s.json"], "file.txt is not a directory"),
    ("checkpoint-below-file", ["tiny", "--checkpoint", "{i}/file.txt/c.npz"], "file.txt is not a directory"),
    ("checkpoint-is-out", ["tiny", "--checkpoint", "{o}/img.exr"], "must be different files"),
    ("resume-without-checkpoint", ["tiny", "--resume"], "no checkpoint to resume from"),
    ("resume-corrupt-checkpoint", ["tiny", "--resume", "--checkpoint", "{i}/junk.ckpt.npz"], "cannot read checkpoint"),
]


#: Cases also run as ``python -m slc.cli``: a missing file, a Mitsuba parse error, NaN geometry, two
#: bad options, an unwritable output and the memory check.
END_TO_END = ("missing-file", "malformed-xml", "nan-vertex", "unknown-sampler", "tolerance-nan", "res-too-big",
              "out-below-file")

# Known gaps, each owned elsewhere; strict, so a fix makes the case fail until its mark goes.
KNOWN = {"malformed-mtl": "trimesh swallows MTL parse errors, so scenes/files.py reports 'no emitters' "
                          "instead of naming the MTL file"}


def run_slc(args, env=None):
    """``slc ARGS`` in a subprocess -> CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "slc.cli", *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def snapshot(root):
    """Every file below ``root`` with its bytes: what a failed command must leave as it found it."""
    out = {}
    for d, _, names in os.walk(root):
        for n in names:
            p = os.path.join(d, n)
            with open(p, "rb") as f:
                out[os.path.relpath(p, root)] = f.read()
    return out


def assert_refused(proc, words):
    """Exit 2 and exactly one ``slc:`` line on stderr that contains ``words`` (any case)."""
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("slc: "), proc.stderr
    assert words.lower() in lines[0].lower(), lines[0]
    assert "Traceback" not in proc.stderr


def cli_in_process(args, capfd):
    """``slc ARGS`` by ``slc.cli.main`` in this process -> CompletedProcess (text)."""
    from slc import cli
    capfd.readouterr()
    try:
        code = cli.main(args) or 0
    except SystemExit as e:
        code = e.code
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


@pytest.mark.parametrize("args, words", [
    pytest.param(a, w, id=i, marks=[pytest.mark.xfail(reason=KNOWN[i], strict=True)] if i in KNOWN else [])
    for i, a, w in BAD])
def test_bad_input_refused(tmp_path, args, words, request, capfd, monkeypatch):
    inp = tmp_path / "in"
    inp.mkdir()
    for name, content in FILES.items():
        (inp / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    (inp / "dir.obj").mkdir()
    (inp / "dir.exr").mkdir()
    before = snapshot(tmp_path)
    argv = [a.format(i=inp, o=tmp_path / "out") for a in args]
    argv = ["render", "--res", "8x8", "--quiet", "--out", str(tmp_path / "out" / "img.exr"), *argv]  # later win
    monkeypatch.setenv("SLC_MEMORY_LIMIT", str(256 << 20))
    runs = [cli_in_process(argv, capfd)]
    if request.node.callspec.id in END_TO_END:
        runs.append(run_slc(argv))
    for proc in runs:
        assert_refused(proc, words)
        assert snapshot(tmp_path) == before
        assert not (tmp_path / "out").exists()


def test_vpl_unknown_method_refused(tmp_path):
    proc = run_slc(["vpl", "vpl-room", "--method", "magic", "--res", "16x16", "--out", str(tmp_path / "out")])
    assert_refused(proc, "--method: invalid choice: 'magic'")
    assert not (tmp_path / "out").exists()


def test_good_inputs_render(tmp_path):
    """The fixtures above are bad only where meant: the good OBJ renders, the memory limit allows 8x8."""
    (tmp_path / "ok.obj").write_text(FILES["ok.obj"])
    (tmp_path / "lit.mtl").write_text(FILES["lit.mtl"])
    out = tmp_path / "out" / "img.exr"
    proc = run_slc(["render", str(tmp_path / "ok.obj"), "--res", "8x8", "--spp", "1", "--quiet", "--out", str(out)],
                   env={"SLC_MEMORY_LIMIT": str(256 << 20)})
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(out.parent)) == ["img.ckpt.npz", "img.exr", "img.json", "img.png"]
    with np.load(out.parent / "img.ckpt.npz") as z:
        assert int(z["passes"]) == 1
