"""SIGINT / SIGTERM during ``slc render``: the pass in flight finishes, then the checkpoint, image
and JSON hold every finished pass (exit code 128 + signal); a second signal aborts at once."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from slc import fileio
from ckpt_helpers import passes_in

ARGS = ["render", "tiny", "--res", "8x8", "--max-depth", "2", "--sampler", "slc", "--quiet", "--checkpoint-every", "1"]


def start(out):
    """A render that would take two minutes, with a checkpoint after every pass."""
    return subprocess.Popen([sys.executable, "-m", "slc.cli", *ARGS, "--time", "120", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_passes(proc, ckpt, n):
    """Block until the render has checkpointed ``n`` passes; -> the count seen."""
    deadline = time.monotonic() + 60
    while (seen := passes_in(ckpt)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "render made no progress"
        time.sleep(0.02)
    return seen


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_keeps_every_finished_pass(tmp_path, sig):
    out = tmp_path / "img.exr"
    proc = start(out)
    seen = wait_for_passes(proc, tmp_path / "img.ckpt.npz", 3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    stats = json.loads((tmp_path / "img.json").read_text())
    with np.load(tmp_path / "img.ckpt.npz") as z:
        passes, mean = int(z["passes"]), z["total"] / z["good"][..., None]
    assert passes >= seen and stats["passes"] == stats["spp"] == passes
    assert stats["interrupted_by"] == sig.name
    img = fileio.read_exr(str(out))
    assert np.array_equal(img, mean.astype(np.float32))
    # The same passes rendered without interruption give the same bits: nothing lost, none twice.
    ref = tmp_path / "ref.exr"
    done = subprocess.run([sys.executable, "-m", "slc.cli", *ARGS, "--spp", str(passes), "--out", str(ref)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert np.array_equal(fileio.read_exr(str(ref)), img)


def test_second_signal_aborts(tmp_path):
    """Two signals: the first asks for a clean stop, the second aborts; no half-written file."""
    proc = start(tmp_path / "img.exr")
    seen = wait_for_passes(proc, tmp_path / "img.ckpt.npz", 2)
    proc.send_signal(signal.SIGTERM)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and err.strip() == "slc: interrupted", (proc.returncode, err)
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".tmp-")]
    assert passes_in(tmp_path / "img.ckpt.npz") >= seen  # the last checkpoint is whole
