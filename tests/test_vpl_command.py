"""``slc vpl``: outputs and vpl.json as in docs/vpl.md; bad input is an InputError, nothing written."""
import argparse
import json
import os
import sys

import numpy as np
import pytest

from slc.errors import InputError
from slc.commands import vpl as command
from slc.vpl import pipeline
from slc.vpl import session as vpl_session


def _run(*argv):
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    return command.run(p.parse_args([*map(str, argv), "--quiet"]))


@pytest.mark.parametrize("method,culling,extra", [("slc", "tiled", []), ("clamp", "clustered", ["--reference"]),
                                                  ("none", "brute", []),
                                                  ("slc", "tiled", ["--xi", "dithered", "--resample", "--reference"])])
def test_vpl_writes_images_and_json(tmp_path, method, culling, extra):
    out = tmp_path / "o"
    _run("vpl-room", "--vpls", 1024, "--res", "48x32", "--method", method, "--culling", culling, *extra, "--out", out)
    info = json.loads((out / "vpl.json").read_text())
    assert info["vpls"] > 0.7 * 1024 and info["method"] == method
    assert info["resample"] == ("--resample" in extra) and info["xi"] == "dithered"  # the default
    assert info["candidate_rsm_resolution"] == (64 if "--resample" in extra else None)
    assert set(info["timings_ms"]) >= {"rsm", "gbuffer", "culling", "shading", "denoise", "total"}
    assert info["lights_per_pixel"] > 0
    assert (info["clamp_scale"] is not None) == (method == "clamp")
    for name in ("indirect_raw", "indirect_filtered", "final"):
        assert (out / f"{name}.exr").stat().st_size > 0 and (out / f"{name}.png").stat().st_size > 0
    with_reference = "--reference" in extra  # the exact sum only on request
    assert info["rmse_computed"] == with_reference and (out / "reference.exr").exists() == with_reference
    assert (info["rmse"] > 0) if with_reference else (info["rmse"] is None and info["reference_cached"] is None)


def test_vpl_animation_writes_a_labelled_gif_of_every_frame(tmp_path):
    from PIL import Image
    _run("vpl-room", "--vpls", 1024, "--res", "64x40", "--frames", 3, "--gif", "--out", tmp_path)
    info = json.loads((tmp_path / "vpl.json").read_text())
    assert len(info["frames"]) == 3 and info["rmse"] is None and info["images"]["animation"] == "animation.gif"
    gif = Image.open(tmp_path / "animation.gif")
    assert gif.format == "GIF" and gif.n_frames == 3 and gif.size == (64, 40)
    # frame 0 is final.png (up to the GIF's palette) but for the label in its top-left corner
    final = np.asarray(Image.open(tmp_path / "final.png").convert("RGB"), np.float64)
    diff = np.abs(np.asarray(gif.convert("RGB"), np.float64) - final).mean(axis=2)
    assert diff[:12, :32].mean() > 10 * diff[20:].mean() and diff[20:].mean() < 8


def test_without_gif_no_animation_is_written(tmp_path):
    _run("vpl-room", "--vpls", 1024, "--res", "32x24", "--frames", 2, "--out", tmp_path)
    assert not (tmp_path / "animation.gif").exists()
    assert "animation" not in json.loads((tmp_path / "vpl.json").read_text())["images"]


def test_video_pipes_every_frame_to_ffmpeg(tmp_path, monkeypatch):
    """--video hands ffmpeg the raw frames at the size it is told (a stand-in ffmpeg checks the byte
    count and writes a file; no real one is installed here)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "ffmpeg").write_text(f"""#!{sys.executable}
import sys
args = sys.argv[1:]
w, h = args[args.index("-s") + 1].split("x")
open(args[-1], "w").write(f"{{w}} {{h}} {{len(sys.stdin.buffer.read())}}")
""")
    (bin_dir / "ffmpeg").chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    _run("vpl-room", "--vpls", 1024, "--res", "32x24", "--frames", 3, "--video", "--out", tmp_path / "o")
    w, h, n = map(int, (tmp_path / "o" / "animation.mp4").read_text().split())
    assert (w, h) == (32, 24) and n == 3 * 32 * 24 * 3


@pytest.mark.parametrize("method,xi,flickers", [("slc", "dithered", True), ("slc", "independent", True),
                                                ("none", "dithered", False), ("clamp", "dithered", False)])
def test_flicker_in_a_static_scene(tmp_path, method, xi, flickers):
    """--sweep 0: only xi changes between frames, so slc flickers and the deterministic methods do not."""
    _run("vpl-room", "--vpls", 1024, "--res", "32x24", "--frames", 3, "--sweep", 0, "--method", method, "--xi", xi,
         "--out", tmp_path)
    info = json.loads((tmp_path / "vpl.json").read_text())
    assert (info["flicker"] > 0) == flickers and info["flicker"] >= 0
    assert "motion" not in info["flicker_of"]


def test_flicker_is_the_mean_frame_to_frame_change():
    a, b, c = (np.full((2, 2, 3), v, np.float32) for v in (0.0, 1.0, 3.0))
    assert pipeline.flicker([a]) is None
    assert pipeline.flicker([a, b, c], exposure=2.0) == pytest.approx(2.0 * (1.0 + 2.0) / 2)


@pytest.mark.parametrize("argv,match", [
    (["tiny"], "spot"),
    (["vpl-room", "--vpls", 1000], "square"),
    (["no-such-scene"], "no such scene"),
    (["vpl-room", "--gif"], "--frames 2 or more"),
    (["vpl-room", "--frames", 3, "--video"], "ffmpeg"),
])
def test_bad_input_is_one_error_and_writes_nothing(tmp_path, monkeypatch, argv, match):
    out = tmp_path / "o"
    if "--video" in argv:
        monkeypatch.setenv("PATH", str(tmp_path))  # no ffmpeg there
    with pytest.raises(InputError, match=match):
        _run(*argv, "--res", "16x16", "--out", out)
    assert not out.exists()


def test_a_vpl_count_that_cannot_fit_is_refused(tmp_path, monkeypatch):
    """With 4 GiB available, 100 million VPLs (an RSM of 10,000^2 texels) are refused before any work,
    while 65,536 at the same resolution are not (the check is not a blanket refusal)."""
    monkeypatch.setenv("SLC_MEMORY_LIMIT", str(4 << 30))
    out = tmp_path / "o"
    with pytest.raises(InputError, match="--vpls 100000000 at 1920x1152 needs about .* GiB"):
        _run("vpl-room", "--vpls", 100_000_000, "--res", "1920x1152", "--out", out)
    assert not out.exists()
    assert pipeline.memory_bytes(1920, 1152, pipeline.Settings(vpls=65536)) + 1920 * 1152 * vpl_session.BYTES_PER_PIXEL \
        < 4 << 30
