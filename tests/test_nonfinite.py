"""The NaN/Inf guard: non-finite pixel values of a pass are counted, dropped (not averaged in as
zero) and reported in the JSON; real samplers on ``tiny`` produce none in 10,000 samples per pixel."""
import json
import types

import numpy as np
import pytest

from slc import cli, render, samplers, session
from slc.backend import dr, mi


class _Poison(mi.SamplingIntegrator):
    """Radiance 1 per sample, except NaN, +Inf or -Inf with probability 1/6 each."""

    light_sampler = types.SimpleNamespace(stats=dict)

    def sample(self, scene, sampler, ray, medium=None, active=True):
        u = sampler.next_1d()
        v = dr.select(u < 1 / 6, dr.nan, dr.select(u < 2 / 6, dr.inf, dr.select(u < 3 / 6, -dr.inf, 1.0)))
        return mi.Spectrum(v), mi.Bool(True), []

    def begin_pass(self, seed, pass_index):
        pass


mi.register_integrator("poison_test", lambda props: _Poison(props))


def test_accumulation_drops_and_counts():
    acc = render.Accumulation()
    a = np.ones((2, 2, 3))
    b = a * 3
    b[0, 0, 1], b[1, 1, 2] = np.nan, -np.inf
    for img in (a, b):
        acc.add(img, 1, 0.0, 0)
    assert acc.nonfinite == 2 and acc.passes == 2
    assert np.array_equal(acc.good, [[1, 2], [2, 1]])
    assert np.array_equal(acc.mean()[..., 0], [[1, 2], [2, 1]])  # kept passes only: 1 and (1+3)/2


def test_poisoned_passes_are_dropped(tmp_path, monkeypatch):
    """Through ``slc render``: the image and JSON stay finite, the bad pixel-passes are counted."""
    passes = 40
    monkeypatch.setattr(session.Job, "integrator", lambda self, name: mi.load_dict({"type": "poison_test"}))
    out = tmp_path / "p.exr"
    assert cli.main(["render", "tiny", "--res", "8x8", "--spp", str(passes), "--quiet", "--out", str(out)]) == 0
    stats = json.loads((tmp_path / "p.json").read_text())
    with np.load(tmp_path / "p.ckpt.npz") as z:
        dropped = passes * 64 - int(z["good"].sum())
    assert stats["nonfinite_pixel_passes"] == stats["nonfinite_samples_dropped"] == dropped
    # Each pixel-pass is bad with probability 1/2: within 6 binomial standard deviations.
    assert abs(dropped - passes * 32) < 6 * np.sqrt(passes * 64 / 4)
    assert stats["mean_rgb"] == [1.0, 1.0, 1.0]  # zeros averaged in would give about 0.5


@pytest.mark.parametrize("sampler", sorted(samplers.SAMPLERS))
def test_no_nonfinite_samples_on_tiny(sampler):
    """10,000 samples per pixel, batched as 10 passes of 1,000 (one pass costs about 8 ms of tracing,
    so 10,000 one-sample passes would take minutes). A single NaN or Inf sample makes its pixel's
    pass value non-finite, so a count of zero pixel-passes means zero bad samples."""
    job = session.Job(session.JobConfig("tiny", res=(8, 8), spp_per_pass=1000))
    acc, _ = job.render(sampler, spp=10_000, progress=False)
    assert acc.spp == 10_000 and acc.passes == 10
    assert acc.nonfinite == 0
    assert np.all(acc.mean() > 0)  # every pixel sees light: the samples were real
