"""``slc vpl``: outputs and vpl.json as in docs/vpl.md; bad input is an InputError, nothing written."""
import argparse
import json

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


@pytest.mark.parametrize("method,culling,extra", [("slc", "tiled", []), ("clamp", "clustered", []),
                                                  ("none", "brute", []),
                                                  ("slc", "tiled", ["--xi", "dithered", "--resample"])])
def test_vpl_writes_images_and_json(tmp_path, method, culling, extra):
    out = tmp_path / "o"
    _run("vpl-room", "--vpls", 1024, "--res", "48x32", "--method", method, "--culling", culling, *extra, "--out", out)
    info = json.loads((out / "vpl.json").read_text())
    assert info["vpls"] > 0.7 * 1024 and info["method"] == method
    assert info["resample"] == ("--resample" in extra) and info["xi"] == "dithered"  # the default
    assert info["candidate_rsm_resolution"] == (64 if extra else None)
    assert set(info["timings_ms"]) >= {"rsm", "gbuffer", "culling", "shading", "denoise", "total"}
    assert info["rmse"] > 0 and info["lights_per_pixel"] > 0
    assert (info["clamp_scale"] is not None) == (method == "clamp")
    for name in ("indirect_raw", "indirect_filtered", "final", "reference"):
        assert (out / f"{name}.exr").stat().st_size > 0 and (out / f"{name}.png").stat().st_size > 0


def test_vpl_animation_writes_a_gif_and_per_frame_records(tmp_path):
    _run("vpl-room", "--vpls", 1024, "--res", "32x24", "--frames", 3, "--no-reference", "--out", tmp_path)
    info = json.loads((tmp_path / "vpl.json").read_text())
    assert len(info["frames"]) == 3 and info["rmse"] is None
    assert (tmp_path / "animation.gif").read_bytes()[:3] == b"GIF"


@pytest.mark.parametrize("method,xi,flickers", [("slc", "dithered", True), ("slc", "independent", True),
                                                ("none", "dithered", False), ("clamp", "dithered", False)])
def test_flicker_in_a_static_scene(tmp_path, method, xi, flickers):
    """--sweep 0: only xi changes between frames, so slc flickers and the deterministic methods do not."""
    _run("vpl-room", "--vpls", 1024, "--res", "32x24", "--frames", 3, "--sweep", 0, "--method", method, "--xi", xi,
         "--no-reference", "--out", tmp_path)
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
])
def test_bad_input_is_one_error_and_writes_nothing(tmp_path, argv, match):
    out = tmp_path / "o"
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
