"""benchmarks/slc_equal_time.py's core on ``tiny`` with 2 passes: the JSON fields are there, the
numbers obey their definitions (rmse@1s from the measured variance and pass time), the reference is
cached, sampler specs parse with typed options, and bad specs are one line with exit code 2."""
import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

from slc.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("slc_equal_time", os.path.join(ROOT, "benchmarks", "slc_equal_time.py"))
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


@pytest.fixture(scope="module")
def row(tmp_path_factory):
    refs = str(tmp_path_factory.mktemp("refs"))
    specs = [bench.parse_spec(s) for s in ("uniform", "slc:k=1")]
    return bench.measure_scene("tiny", 2, specs, (16, 12), seconds=0.0, passes=2, reference_spp=16,
                               refs_dir=refs, progress=False), refs


def test_row_fields_and_definitions(row):
    row, _ = row
    assert (row["scene"], row["max_depth"], row["width"], row["height"], row["lights"]) == ("tiny", 2, 16, 12, 48)
    ref = row["reference"]
    assert ref["integrator"] == "path" and ref["spp"] >= 16 and ref["chunks"] >= 2 and ref["rmse"] > 0
    assert row["reference_rmse"] == ref["rmse"]
    uni, slc = row["results"]
    assert (uni["sampler"], slc["sampler"], slc["name"], slc["options"]) == ("uniform", "slc:k=1", "slc", {"k": 1})
    for r in (uni, slc):
        assert r["variance_passes"] == 2 and r["passes"] == 1 and r["pixel_variance"] > 0 and r["pass_ms"] > 0
        assert r["rmse_at_1s"] == pytest.approx(np.sqrt(r["pixel_variance"] * r["pass_ms"] / 1000), rel=1e-12)
        assert r["rmse_predicted"] == pytest.approx(
            np.sqrt(r["rmse_at_1s"] ** 2 / r["seconds"] + row["reference_rmse"] ** 2), rel=1e-12)
        assert r["rmse"] > 0 and r["curve"][-1][1] == r["rmse"] and r["pass_mean_rel_std"] >= 0
        assert r["rmse_at_1s_vs_uniform"] == pytest.approx(r["rmse_at_1s"] / uni["rmse_at_1s"])
        assert r["pass_cost_vs_uniform"] == pytest.approx(r["pass_ms"] / uni["pass_ms"])
    assert "walk" not in uni and {"survivors_mean", "nodes_visited_mean"} <= set(slc["walk"])
    assert slc["sampler_stats"]["slots"] == 1
    md = bench.table([row])
    assert md.count("\n") == 3 and "| tiny | 16×12, 2 | slc:k=1 |" in md


def test_variance_and_swing_match_the_pass_images(row):
    """The same two uniform passes rendered again (same seeds, no per-pass sampler state): the
    variance of one pass from two is (a - b)^2 / 2, the swing |m_a - m_b| / sqrt(2) / mean."""
    row, _ = row
    job = bench.Job(bench.experiments.job_config("tiny", (16, 12), 2))
    totals = []
    bench.render.render(job.scene, job.integrator("uniform"), spp=2, seed=0, progress=False,
                        on_pass=lambda acc: totals.append(acc.total.copy()))
    a, b = totals[0], totals[1] - totals[0]
    uni = row["results"][0]
    assert uni["pixel_variance"] == pytest.approx(np.mean((a - b) ** 2 / 2), rel=1e-6)
    ma, mb = a.mean(), b.mean()
    assert uni["image_mean"] == pytest.approx((ma + mb) / 2, rel=1e-6)
    assert uni["pass_mean_rel_std"] == pytest.approx(abs(ma - mb) / np.sqrt(2) / ((ma + mb) / 2), rel=1e-5)


def test_reference_is_cached(row):
    row, refs = row
    job = bench.Job(bench.experiments.job_config("tiny", (16, 12), 2))
    img, info = bench.reference(job, 16, refs, progress=False)
    assert info["cached"] and not row["reference"]["cached"] and info["rmse"] == row["reference_rmse"]
    assert img.shape == (12, 16, 3) and os.path.basename(info["image"]) == "tiny-16x12-d2-path-16spp.exr"


def test_parse_spec_and_scene():
    s = bench.parse_spec("slc:k=3,tolerance=0.25,culling=naive")
    assert s.name == "slc" and s.options == {"k": 3, "tolerance": 0.25, "culling": "naive"}
    assert type(s.options["k"]) is int and bench.parse_spec("bvh").options == {}
    assert bench.parse_scene("city@2", 5) == ("city", 2) and bench.parse_scene("room-5k", 5) == ("room-5k", 5)
    for bad in ("nope", "slc:bogus=1", "slc:k", "uniform:k=1"):
        with pytest.raises(InputError):
            bench.parse_spec(bad)
    with pytest.raises(InputError):
        bench.parse_scene("city@x", 5)


@pytest.mark.parametrize("argv, word", [(["--samplers", "slc:bogus=1"], "bogus"),
                                        (["--scenes", "no-such-scene"], "no-such-scene"),
                                        (["--res", "16by9"], "--res")])
def test_bad_input_is_one_line_exit_2(tmp_path, argv, word):
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "slc_equal_time.py"), "--quick",
                        "--out", str(out), *argv], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": os.path.join(ROOT, "src")})
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and word in p.stderr
    assert not out.exists()
