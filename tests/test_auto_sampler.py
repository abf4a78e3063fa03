"""``auto`` measures its candidates by pilot passes, takes the one of least rmse@1s, and its image is
then exactly that sampler's render with the same seed (so it is unbiased as every candidate is: their
own tests show it); the pilot passes are not in the image, a resumed render keeps its choice."""
import numpy as np
import pytest

from slc import checkpoint, render, samplers
from slc.errors import InputError
from slc.session import Job, JobConfig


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
    assert np.isclose(auto.stats()["pilot"]["power"]["rmse_at_1s"], 0.3)


def test_image_is_the_chosen_samplers_and_pilot_is_reported(job):
    acc, integ = job.render("auto", spp=3, progress=False)
    stats = integ.light_sampler.stats()
    assert set(stats["pilot"]) == {"uniform", "power", "bvh", "slc"}
    assert all(m["passes"] == render.PILOT_PASSES and m["pixel_variance"] > 0 for m in stats["pilot"].values())
    best = min(stats["pilot"], key=lambda n: stats["pilot"][n]["rmse_at_1s"])
    assert stats["chosen"] == acc.chosen == best and acc.passes == 3
    alone, _ = job.render(best, spp=3, progress=False)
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
    chosen = integ.light_sampler.chosen
    assert set(integ.light_sampler.measured) == {"uniform", "power", "bvh", "slc"}
    alone = mi.load_dict({"type": "slc_path", "max_depth": 3, "light_sampler": chosen, "hide_emitters": True})
    assert np.array_equal(img, np.array(mi.render(job.scene, integrator=alone, spp=2, seed=5)))
