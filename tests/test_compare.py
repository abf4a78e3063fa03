"""`slc compare` writes compare.json, one PNG per sampler and a convergence plot."""
import json
import os
import subprocess
import sys

import numpy as np

from slc import fileio


def test_compare_outputs(tmp_path):
    out = tmp_path / "cmp"
    r = subprocess.run([sys.executable, "-m", "slc.cli", "compare", "tiny", "--samplers", "uniform,slc",
                        "--time", "1.5", "--reference-spp", "64", "--res", "16x16", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "compare.json").read_text())
    assert data["reference"] == str(out / "reference.exr")
    assert (data["max_depth"], data["hide_emitters"]) == (5, False)  # the values used (no flag, built-in)
    assert [row["sampler"] for row in data["results"]] == ["uniform", "slc"]
    ref = fileio.read_exr(data["reference"])
    for row in data["results"]:
        assert row["spp"] > 0 and row["seconds"] > 0
        assert (out / f"{row['sampler']}.png").is_file()
        img = fileio.read_exr(str(out / f"{row['sampler']}.exr"))
        assert np.isclose(row["rmse"], np.sqrt(np.mean((img.astype(np.float64) - ref) ** 2)), rtol=1e-4)
        assert all(e > 0 for _, e in row["curve"])
    assert (out / "convergence.png").stat().st_size > 1000


def test_compare_rejects_unknown_sampler(tmp_path):
    r = subprocess.run([sys.executable, "-m", "slc.cli", "compare", "tiny", "--samplers", "uniform,nope",
                        "--out", str(tmp_path / "c")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "nope" in r.stderr
    assert not os.path.exists(tmp_path / "c" / "compare.json")
