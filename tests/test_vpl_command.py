"""``slc vpl``: outputs and vpl.json as in DESIGN section 5; bad input is an InputError, nothing written."""
import argparse
import json

import pytest

from slc.errors import InputError
from slc.vpl import command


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
    assert info["resample"] == ("--resample" in extra) and info["xi"] == ("dithered" if extra else "independent")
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
