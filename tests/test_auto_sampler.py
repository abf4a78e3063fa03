"""``auto`` measures its candidates by pilot passes, takes the one of least rmse@1s, and its image is
then that sampler's render with the same seed (so it is unbiased as every candidate is: their own
tests show it), plus, with a time budget, the later pilot passes at weights fixed before each of them
(unbiased whatever the choice: a synthetic pilot whose choice is skewed shows it, and keeping the
chosen's passes instead fails); a resumed render keeps its choice and its pilot passes."""
import types

import numpy as np
import pytest

from slc import checkpoint, render, samplers
from slc.errors import InputError
from slc.session import Job, JobConfig
from stattest import assert_unbiased


@pytest.fixture(scope="module")
def job():
    return Job(JobConfig("tiny", res=(16, 12), max_depth=3, hide_emitters=True))


def test_choice_is_least_rmse_at_1s(job):
    auto = samplers.make("auto", job.lights, scene=job.scene)
    measured = {"uniform": {"pixel_variance": 4.0, "pass_seconds": 0.01},   # rmse@1s 0.2
                "power": {"pixel_variance": 1.0, "pass_seconds": 0.09},     # 0.3
                "bvh": {"pixel_variance": 0.5, "pass_seconds": 0.05},       # 0.158
                "slc": {"pixel_variance": 0.1, "pass_seconds": 0.4}}        # 0.2
    assert auto.choose(measured) == "bvh"
    assert auto.stats()["chosen"] == "bvh" and auto.slots == auto.candidates["bvh"].slots
    assert [n for n, c in auto.candidates.items() if c is not None] == ["bvh"]  # the others let go
    assert auto.stats()["candidates"] == ["uniform", "power", "bvh", "bvh-k", "slc", "slc-cosine"]
    assert np.isclose(auto.stats()["pilot"]["power"]["rmse_at_1s"], 0.3)


def test_image_is_the_chosen_samplers_and_pilot_is_reported(job):
    acc, integ = job.render("auto", spp=3, progress=False)
    stats = integ.light_sampler.stats()
    assert set(stats["pilot"]) == {"uniform", "power", "bvh", "bvh-k", "slc", "slc-cosine"}
    assert all(m["passes"] == render.PILOT_PASSES and m["pixel_variance"] > 0 for m in stats["pilot"].values())
    best = min(stats["pilot"], key=lambda n: stats["pilot"][n]["rmse_at_1s"])
    assert stats["chosen"] == acc.chosen == best and acc.passes == 3
    name, own = samplers.auto.resolve(best)  # a candidate may be a sampler with options (slc-cosine)
    alone = render.render_passes(job.scene, job.integrator(name, **own), job.config.seed, range(3))
    assert np.array_equal(acc.total, alone.total)


def test_time_budget_pilot_takes_the_minimum_when_the_budget_is_tiny(job):
    acc, integ = job.render("auto", seconds=1e-3, progress=False)
    stats = integ.light_sampler.stats()
    assert all(m["passes"] == render.MIN_PILOT_PASSES for m in stats["pilot"].values())
    assert acc.passes == 1  # a time limit always gets one pass


def test_resume_keeps_the_recorded_choice(job, tmp_path):
    acc, integ = job.render("auto", spp=2, progress=False)
    other = next(n for n in ("uniform", "power") if n != acc.chosen)
    acc.chosen = other                  # as if the first run had chosen ``other``
    fp = checkpoint.fingerprint(job.config, "auto", job.size)
    checkpoint.save(tmp_path / "c.npz", acc, fp)
    back = checkpoint.load(tmp_path / "c.npz", fp)
    assert back.chosen == other
    more, integ2 = job.render("auto", spp=4, progress=False, acc=back)
    assert integ2.light_sampler.stats()["chosen"] == other and integ2.light_sampler.measured == {}
    alone, _ = job.render(other, spp=4, progress=False)
    assert np.array_equal(more.total - acc.total, alone.total - render.render_passes(
        job.scene, job.integrator(other), job.config.seed, range(2)).total)


def test_checkpoint_keeps_the_pilot_passes_in_the_image(job, tmp_path):
    acc, _ = job.render("auto", spp=2, progress=False)
    acc.add_pilot(np.full(acc.total.shape, 3.0), 0.25, 1)
    fp = checkpoint.fingerprint(job.config, "auto", job.size)
    checkpoint.save(tmp_path / "c.npz", acc, fp)
    back = checkpoint.load(tmp_path / "c.npz", fp)
    assert back.pilot_passes == 1 and np.array_equal(back.mean(), acc.mean())


def test_candidates_option(job):
    auto = samplers.make("auto", job.lights, scene=job.scene, candidates="uniform,bvh")
    assert list(auto.candidates) == ["uniform", "bvh"]
    with pytest.raises(RuntimeError, match="pilot passes"):
        auto.begin_pass(0, 0)
    one = Job(JobConfig("tiny", res=(8, 8), options={"candidates": "power"}))
    acc, integ = one.render("auto", spp=2, progress=False)
    assert acc.chosen == "power" and integ.light_sampler.measured == {}
    for bad in ("uniform,nope", "", "bvh,bvh"):
        with pytest.raises(Exception, match="candidates must be"):
            samplers.make("auto", job.lights, scene=job.scene, candidates=bad)
    with pytest.raises(InputError, match="candidates must be"):
        Job(JobConfig("tiny", res=(8, 8), options={"candidates": "exhaustive"})).integrator("auto")


def test_slc_with_the_cosine_in_its_ranges_is_measured_where_it_differs(job):
    """slc-cosine (slc with --range-shape cosine) is a default candidate only where it renders otherwise
    than slc: some live one-sided light, ranges in use, and no --range-shape given."""
    auto = samplers.make("auto", job.lights, scene=job.scene)
    assert list(auto.candidates) == ["uniform", "power", "bvh", "bvh-k", "slc", "slc-cosine"]
    assert auto.candidates["slc-cosine"].cosine and not auto.candidates["slc"].cosine
    assert auto.candidates["slc"].one_sided and auto.candidates["slc"].stats()["range_shape"] == "sphere"
    assert auto.candidates["slc-cosine"].stats()["range_shape"] == "cosine"
    for given in ("cosine", "sphere"):
        assert "slc-cosine" not in samplers.make("auto", job.lights, scene=job.scene, range_shape=given).candidates
    spots = Job(JobConfig("zoo-garage-0", res=(16, 9), max_depth=2))  # spot and point lights: no cosine
    assert list(samplers.make("auto", spots.lights, scene=spots.scene).candidates) == ["uniform", "power", "bvh", "bvh-k", "slc"]
    dark = Job(JobConfig("zoo-dark-0", res=(16, 9), max_depth=2))  # two triangles, both connected: no ranges
    assert not samplers.make("slc", dark.lights, scene=dark.scene, range_shape="cosine").cosine
    assert "slc-cosine" not in samplers.make("auto", dark.lights, scene=dark.scene).candidates
    named = samplers.make("auto", spots.lights, scene=spots.scene, candidates="bvh,slc-cosine")
    assert list(named.candidates) == ["bvh", "slc-cosine"]  # named: measured even where it equals slc
    assert samplers.auto.resolve("slc-cosine") == ("slc", {"range_shape": "cosine"})
    assert samplers.auto.resolve("slc-cosine", {"range_shape": "sphere", "k": None}) == ("slc", {"range_shape": "sphere"})
    assert samplers.auto.resolve("bvh") == ("bvh", {})


def test_bvh_with_as_many_light_samples_as_slc_keeps_lights(job):
    """bvh-k is the light BVH with slc's k light samples per vertex (a given --k too), measured by
    default unless --light-samples is given (it would hold for both BVHs) or k is 1 (it is bvh)."""
    auto = samplers.make("auto", job.lights, scene=job.scene)
    k = auto.candidates["slc"].res.k
    assert k > 1 and auto.candidates["bvh-k"].light_samples == k and auto.candidates["bvh"].light_samples == 1
    assert samplers.make("auto", job.lights, scene=job.scene, k=3).candidates["bvh-k"].light_samples == 3
    for given in ({"light_samples": 2}, {"k": 1}):
        assert "bvh-k" not in samplers.make("auto", job.lights, scene=job.scene, **given).candidates
    assert samplers.make("auto", job.lights, scene=job.scene, candidates="bvh-k", k=1).candidates["bvh-k"].light_samples == 1
    assert samplers.auto.resolve("bvh-k") == ("bvh", {"light_samples": k})
    assert samplers.auto.resolve("bvh-k", {"k": 4, "light_samples": None}) == ("bvh", {"light_samples": 4, "k": 4})
    assert samplers.auto.resolve("bvh-k", {"k": 4, "light_samples": 2}) == ("bvh", {"light_samples": 2, "k": 4})


def test_one_light_takes_uniform_without_a_pilot():
    """With one light every candidate draws it at every vertex; uniform's draw is the cheapest, so
    auto takes it and runs no pilot (unless uniform is not a candidate)."""
    one = Job(JobConfig("zoo-dark-1", res=(16, 9), max_depth=3))
    assert one.lights.num_lights == 1
    acc, integ = one.render("auto", spp=2, progress=False)
    assert acc.chosen == "uniform" and integ.light_sampler.measured == {}
    assert samplers.make("auto", one.lights, scene=one.scene, candidates="power,bvh").chosen is None
    assert samplers.make("slc", one.lights, scene=one.scene).slots == 1  # no more slots than lights


def test_plain_mitsuba_render_runs_the_pilot_first(job):
    """``mi.render`` with ``slc_path`` and auto (the Python API without slc.render): the first call
    measures, and the image is the chosen sampler's for the same seed."""
    from slc.backend import mi
    integ = mi.load_dict({"type": "slc_path", "max_depth": 3, "light_sampler": "auto", "hide_emitters": True})
    img = np.array(mi.render(job.scene, integrator=integ, spp=2, seed=5))
    name, own = samplers.auto.resolve(integ.light_sampler.chosen)
    assert set(integ.light_sampler.measured) == {"uniform", "power", "bvh", "bvh-k", "slc", "slc-cosine"}
    alone = mi.load_dict({"type": "slc_path", "max_depth": 3, "light_sampler": name, "hide_emitters": True, **own})
    assert np.array_equal(img, np.array(mi.render(job.scene, integrator=alone, spp=2, seed=5)))


class _Synthetic:
    """A pilot without a renderer: candidate ``skewed`` renders 0.5 + N(0, 0.5^2) per pixel, and with
    probability 0.1 a pass 5 brighter everywhere (as shared ranges make a pass's pixels move
    together); ``even`` renders 1 + N(0, 1) per pixel. Both have mean 1 and take one time unit a
    pass on a fake clock. Passes of ``skewed`` without the bright one measure a variance a quarter
    of ``even``'s: it is then chosen, with a mean of 0.5."""

    def __init__(self, rng):
        self.rng, self.now, self.images = rng, 0.0, {"skewed": [], "even": []}
        self.chosen, self.candidates, self.chooses, self.pilot_seconds = None, {"skewed": 0, "even": 1}, True, 0.0
        self.light_sampler = self

    def use(self, name):
        self.current = name

    def choose(self, measured):
        self.chosen = min(measured, key=lambda n: measured[n]["pixel_variance"] * measured[n]["pass_seconds"])
        return self.chosen

    def should_stop(self):
        return False

    def render_pass(self, scene, integrator, seed, index, spp):
        self.now += 1.0
        noise = self.rng.standard_normal((4, 4, 3))
        if self.current == "skewed":
            img = 0.5 + 5.0 * (self.rng.random() < 0.1) + 0.5 * noise
        else:
            img = 1.0 + noise
        self.images[self.current].append(img)
        return img


def _synthetic_pilots(monkeypatch, runs=3000, seconds=1000.0):
    """-> per run (the pilot passes' weighted image mean P - W, the chosen's pilot passes' sum - their
    count, the image weight W) over ``runs`` pilots of ``_Synthetic``."""
    rng = np.random.default_rng(5)
    out = []
    for _ in range(runs):
        fake = _Synthetic(rng)
        monkeypatch.setattr(render, "render_pass", fake.render_pass)
        monkeypatch.setattr(render, "_compiled_kernels", lambda: 0)
        monkeypatch.setattr(render, "time", types.SimpleNamespace(perf_counter=lambda: fake.now))
        acc = render.Accumulation()
        render.choose(None, fake, 0, 1, seconds, acc, False, {"stop": None, "in_pass": False})
        W = 0.0 if acc.pilot_weight is None else float(acc.pilot_weight.mean())
        P = 0.0 if acc.pilot_total is None else float(acc.pilot_total[..., :3].mean())
        kept = fake.images[acc.chosen]
        out.append((P - W, (np.mean(kept) - 1.0) * len(kept) / seconds, W))
    return np.array(out)


def test_pilot_passes_in_the_image_keep_it_unbiased(monkeypatch):
    """With weights fixed before each pass, E[sum w_t I_t] = E[W] x the mean (1 here), although the
    choice is skewed; keeping the chosen candidate's pilot passes at the same weight (1 / budget) is
    biased low, the negative control."""
    est = _synthetic_pilots(monkeypatch)
    assert np.mean(est[:, 2] > 0) > 0.5 and est[:, 2].max() < 0.5  # pilot passes joined most images
    assert_unbiased(est[:, :1], [0.0], what="pilot passes in the image")
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(est[:, 1:2], [0.0], what="the chosen's pilot passes")


def test_image_mixes_pilot_and_passes():
    """mean() = sum w_t I_t + (1 - W) x the passes' mean, per pixel; a pixel with no pass kept but the
    pilot's is the pilot's weighted mean."""
    acc = render.Accumulation()
    acc.add_pilot(np.full((1, 2, 3), 2.0), 0.1, 1)
    acc.add_pilot(np.full((1, 2, 3), 4.0), 0.2, 1)
    assert np.allclose(acc.mean(), (0.2 + 0.8) / 0.3)
    bad = np.full((1, 2, 3), 1.0)
    bad[0, 1] = np.nan
    acc.add(bad, 1, 0.0, 0)
    assert np.allclose(acc.mean()[0, 0], 0.2 + 0.8 + 0.7 * 1.0) and np.allclose(acc.mean()[0, 1], 1.0 / 0.3)
    assert acc.spp == 3 and acc.passes == 1 and acc.pilot_passes == 2 and acc.nonfinite == 1
