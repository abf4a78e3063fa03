"""The exact VPL sum on request, cached on disk by what it depends on, and ``slc vpl --compare``."""
import argparse
import json
import os

import numpy as np
import pytest

from slc import fileio, scenes
from slc.commands import vpl as command
from slc.vpl import pipeline, reference
from test_bad_inputs import assert_refused, cli_in_process

ARGS = ("vpl-room", "--vpls", 1024, "--res", "40x24")


def _run(*argv):
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    command.run(p.parse_args([*map(str, argv), "--quiet"]))


def _json(out, name="vpl.json"):
    return json.loads((out / name).read_text())


def _entries(cache):
    return sorted(p.name for p in cache.iterdir() if p.suffix == ".exr") if cache.exists() else []


@pytest.fixture
def no_exact(monkeypatch):
    """Make computing the exact sum fail: what runs then read it from the cache."""
    def refuse(*a, **k):
        raise AssertionError("the exact VPL sum was computed again")
    monkeypatch.setattr(pipeline.Renderer, "exact", refuse)


def test_default_run_computes_no_reference(tmp_path, no_exact):
    _run(*ARGS, "--cache", tmp_path / "cache", "--out", tmp_path / "o")
    info = _json(tmp_path / "o")
    assert info["rmse"] is None and info["rmse_computed"] is False and info["reference_cache"] is None
    assert not (tmp_path / "o" / "reference.exr").exists() and not (tmp_path / "cache").exists()


def test_second_method_reads_the_reference_from_the_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    _run(*ARGS, "--method", "slc", "--reference", "--cache", cache, "--out", tmp_path / "a")
    a = _json(tmp_path / "a")
    assert a["rmse_computed"] and a["rmse"] > 0 and a["reference_cached"] is False and a["reference_seconds"] > 0
    assert len(_entries(cache)) == 1

    monkeypatch.setattr(pipeline.Renderer, "exact", lambda *x, **k: pytest.fail("the exact sum was recomputed"))
    for method in ("none", "clamp"):
        _run(*ARGS, "--method", method, "--reference", "--cache", cache, "--out", tmp_path / method)
        b = _json(tmp_path / method)
        assert b["reference_cached"] is True and b["reference_seconds"] == a["reference_seconds"]
        assert np.array_equal(fileio.read_exr(str(tmp_path / method / "reference.exr")),
                              fileio.read_exr(str(tmp_path / "a" / "reference.exr")))
    # the seed draws xi only: the exact sum is the same, and so is its entry
    _run(*ARGS, "--seed", 7, "--reference", "--cache", cache, "--out", tmp_path / "s")
    assert _json(tmp_path / "s")["reference_cached"] is True and len(_entries(cache)) == 1


def test_the_exact_sum_does_not_depend_on_what_the_key_leaves_out():
    """Seed, method, culling, interleave, denoiser, tolerance and xi are not in the key: the sum is the
    same bit for bit."""
    scene = scenes.load("vpl-room", (40, 24))
    base = pipeline.Renderer(scene, pipeline.Settings(vpls=1024)).exact()[1]
    other = pipeline.Settings(vpls=1024, seed=7, method="clamp", culling="clustered", interleave=False,
                              denoiser="full", tolerance=0.01, xi="independent")
    assert np.array_equal(pipeline.Renderer(scene, other).exact()[1], base)


@pytest.mark.parametrize("change", [("--res", "48x24"), ("--vpls", 4096), ("--vpl-shadows",),
                                    ("--min-distance", 0.5), ("--frames", 3)])
def test_a_changed_input_misses(tmp_path, change):
    cache = tmp_path / "cache"
    _run(*ARGS, "--reference", "--cache", cache, "--out", tmp_path / "a")
    args = list(ARGS)
    if change[0] in args:
        args[args.index(change[0]) + 1] = change[1]
    else:
        args += change
    _run(*args, "--reference", "--cache", cache, "--out", tmp_path / "b")
    b = _json(tmp_path / "b")
    assert b["reference_cached"] is False
    # --frames 3: the spot light sweeps; frame 0's spot is the single frame's, frames 1 and 2 are new
    assert len(_entries(cache)) == (3 if change[0] == "--frames" else 2)


@pytest.mark.parametrize("damage", ["truncated", "flipped", "json", "missing json"])
def test_a_damaged_entry_is_computed_again(tmp_path, damage):
    cache = tmp_path / "cache"
    _run(*ARGS, "--reference", "--cache", cache, "--out", tmp_path / "a")
    (name,) = _entries(cache)
    exr, meta = cache / name, (cache / name).with_suffix(".json")
    data = exr.read_bytes()
    if damage == "truncated":
        exr.write_bytes(data[:len(data) // 2])
    elif damage == "flipped":  # a readable EXR with other pixels: only the checksum tells
        img = fileio.read_exr(str(exr))
        img[3, 5, 1] *= 1.5
        fileio.write_exr(str(exr), img)
    elif damage == "json":
        meta.write_text("{not json")
    else:
        meta.unlink()
    _run(*ARGS, "--method", "none", "--reference", "--cache", cache, "--out", tmp_path / "b")
    assert _json(tmp_path / "b")["reference_cached"] is False
    assert np.array_equal(fileio.read_exr(str(tmp_path / "b" / "reference.exr")),
                          fileio.read_exr(str(tmp_path / "a" / "reference.exr")))
    _run(*ARGS, "--reference", "--cache", cache, "--out", tmp_path / "c")  # repaired
    assert _json(tmp_path / "c")["reference_cached"] is True


_XML = """<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="0, 1.5, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/></film>
  </sensor>
  <emitter type="spot"><float name="cutoff_angle" value="40"/><rgb name="intensity" value="20"/>
    <transform name="to_world"><lookat origin="1, 2, 1" target="0, 0, 0" up="0, 1, 0"/></transform>
  </emitter>
  <shape type="obj"><string name="filename" value="floor.obj"/><bsdf type="diffuse"/></shape>
  <shape type="obj"><string name="filename" value="wall.obj"/>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.3, 0.2"/></bsdf></shape>
</scene>
"""
_FLOOR = "v -2 0 -2\nv -2 0 2\nv 2 0 2\nv 2 0 -2\nf 1 2 3 4\n"
_WALL = "v -2 0 -1\nv 2 0 -1\nv 2 {top} -1\nv -2 {top} -1\nf 1 2 3 4\n"


@pytest.mark.slow
def test_a_scene_file_is_keyed_by_its_content_and_what_it_references(tmp_path):
    """An edited XML misses, and so does an edited OBJ that the XML only names (the key holds the
    loaded scene's parameters, not just the file's bytes)."""
    cache, xml = tmp_path / "cache", tmp_path / "room.xml"
    xml.write_text(_XML)
    (tmp_path / "floor.obj").write_text(_FLOOR)
    (tmp_path / "wall.obj").write_text(_WALL.format(top=2))

    def run(out):
        _run(xml, "--vpls", 1024, "--reference", "--cache", cache, "--out", tmp_path / out)
        return _json(tmp_path / out)["reference_cached"]

    assert run("a") is False and run("b") is True
    (tmp_path / "wall.obj").write_text(_WALL.format(top=1))
    assert run("c") is False
    xml.write_text(_XML.replace('value="20"', 'value="30"'))
    assert run("d") is False
    assert len(_entries(cache)) == 3


def test_the_chunked_sum_equals_one_kernel_over_every_pixel(monkeypatch):
    """The exact sum goes in chunks of pixels (for its progress bar); each pixel's value is the same."""
    r = pipeline.Renderer(scenes.load("vpl-room", (40, 24)), pipeline.Settings(vpls=1024))
    seen = []
    whole = r.exact(on_pixels=seen.append)
    assert seen == [40 * 24]
    monkeypatch.setattr(pipeline, "EXACT_CHUNK", 256)
    seen.clear()
    chunked = r.exact(on_pixels=seen.append)
    assert seen == [256, 256, 256, 192]
    assert all(np.array_equal(a, b) for a, b in zip(whole, chunked))


@pytest.mark.parametrize("name", ["vpl-room", "vpl-room-glossy"])
def test_the_strided_sum_equals_those_pixels_of_the_whole(name, tmp_path):
    """``stride`` s computes the pixels image[s//2::s, s//2::s] only, bit for bit, and is cached
    apart from the whole image."""
    r = pipeline.Renderer(scenes.load(name, (40, 26)), pipeline.Settings(vpls=1024))
    whole = r.exact()
    strided = r.exact(stride=4)
    assert strided[1].shape == (6, 10, 3)
    assert all(np.array_equal(a[2::4, 2::4], b) for a, b in zip(whole, strided))
    cached = reference.exact(r, name, cache=str(tmp_path), progress=False, stride=4)
    assert np.array_equal(cached.final, strided[1]) and len(_entries(tmp_path)) == 1
    assert reference.exact(r, name, cache=str(tmp_path), progress=False).final.shape == (26, 40, 3)


def test_cache_dir_follows_the_environment(monkeypatch):
    monkeypatch.setenv("SLC_CACHE", "/x/slc")
    assert reference.cache_dir() == "/x/slc/vpl" and reference.cache_dir("/y") == "/y"
    monkeypatch.delenv("SLC_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", "/z")
    assert reference.cache_dir() == "/z/slc/vpl"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert reference.cache_dir() == os.path.expanduser("~/.cache/slc/vpl")


def test_compare_writes_one_picture_and_the_numbers_of_single_runs(tmp_path):
    """--compare renders none, slc and clamp alike: its RMSEs are those of the single-method runs
    (same seed and frame index, so the same images), and compare.png holds the four panels."""
    from PIL import Image
    cache = tmp_path / "cache"
    _run(*ARGS, "--compare", "--cache", cache, "--out", tmp_path / "cmp")
    info = _json(tmp_path / "cmp", "compare.json")
    assert list(info["methods"]) == ["none", "slc", "clamp"] and info["width"] == 40
    im = Image.open(tmp_path / "cmp" / "compare.png")
    assert im.size == (2 * 40, 2 * 24) and (tmp_path / "cmp" / "reference.exr").exists()
    assert not (tmp_path / "cmp" / "vpl.json").exists()
    for method, m in info["methods"].items():
        assert m["rmse_computed"] and m["timings_ms"]["total"] > 0
        _run(*ARGS, "--method", method, "--reference", "--cache", cache, "--out", tmp_path / method)
        single = _json(tmp_path / method)
        assert single["reference_cached"] is True
        assert m["rmse"] == pytest.approx(single["rmse"], rel=1e-6)


@pytest.mark.parametrize("argv,words", [
    (["--gif", "--video", "--frames", "2"], "not allowed with argument"),
    (["--gif"], "--frames 2 or more"),
    (["--reference", "--cache", "{f}/below"], "reference cache"),
    (["--compare", "--cache", "{f}/below"], "reference cache"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, capfd, argv, words):
    (tmp_path / "file").write_text("")
    argv = [a.format(f=tmp_path / "file") for a in argv]
    proc = cli_in_process(["vpl", "vpl-room", "--vpls", "1024", "--res", "16x16", "--quiet",
                           "--out", str(tmp_path / "o"), *argv], capfd)
    assert_refused(proc, words)
    assert not (tmp_path / "o").exists()
