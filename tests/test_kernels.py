"""Kernels are compiled in the first pass only: per-pass values (seeds, random ranges) must reach
the kernels as arrays, not as Python scalars baked into the IR (docs/architecture.md, "Dr.Jit and Mitsuba notes")."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from slc import integrators  # noqa: F401 - registers slc_path
from slc import render, scenes
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.samplers import SAMPLERS
from slc.samplers.uniform import UniformSampler


@pytest.mark.parametrize("sampler", sorted(SAMPLERS))
def test_render_json_reports_no_recompilation(tmp_path, sampler):
    """`slc render` with 4 passes: kernels_compiled_later_passes == 0. HOME points at an empty
    directory so Dr.Jit's on-disk kernel cache is empty: the first pass must then compile (the
    counter works), and a later pass with new IR would compile too instead of loading from disk."""
    out = tmp_path / "r.exr"
    env = dict(os.environ, HOME=str(tmp_path))
    p = subprocess.run([sys.executable, "-m", "slc.cli", "render", "tiny", "--sampler", sampler, "--spp", "4",
                        "--max-depth", "3", "--res", "16x16", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    stats = json.loads((tmp_path / "r.json").read_text())
    assert stats["passes"] == 4
    first = stats["kernels_compiled_first_pass"]
    if sampler == "auto":  # its pilot passes compiled the chosen sampler's kernels before the image's first pass
        first += sum(m["compiling_passes"] for m in stats["sampler_stats"]["pilot"].values())
    assert first >= 1
    assert stats["kernels_compiled_later_passes"] == 0


class LeakySampler(UniformSampler):
    """Uniform sampling with a per-pass Python int baked into the trace: recompiles every pass."""

    salt = int.from_bytes(os.urandom(3), "little")  # new IR each test run: never in any cache

    def begin_pass(self, seed, pass_index):
        self.cap = (1 << 28) + (self.salt << 4) + pass_index

    def sample(self, x, n, sampler, active):
        (c,) = super().sample(x, n, sampler, active)
        c.index = dr.minimum(c.index, mi.UInt32(self.cap))  # same value, different literal
        return [c]


def test_recompilation_is_detected():
    """The counter the JSON reports sees a sampler that recompiles each pass (the check can fail)."""
    scene = scenes.load("tiny", (16, 16))
    integ = mi.load_dict({"type": "slc_path", "max_depth": 2, "light_sampler": "uniform"})
    lights = LightSet(scene)
    integ.prepare(scene, light_sampler=LeakySampler(lights), lights=lights)
    acc = render.render(scene, integ, spp=3, seed=0, progress=False)
    assert acc.passes == 3 and all(k >= 1 for k in acc.kernels_compiled[1:]), acc.kernels_compiled


@pytest.mark.parametrize("xi,culling", [("dithered", "tiled"), ("independent", "clustered")])
def test_vpl_frames_compile_nothing_after_the_first(xi, culling):
    """A VPL frame's new xi, ranges and dither offsets reach its kernels as data: the frames after
    the first two (warm-up) compile no kernel (and the counter does see a new one)."""
    from slc.scenes import vpl_room
    from slc.vpl import pipeline
    scene = mi.load_dict(vpl_room.scene((64, 40)))
    r = pipeline.Renderer(scene, pipeline.Settings(vpls=1024, xi=xi, culling=culling))
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        r.frame(index=0), r.frame(index=1)
        render._compiled_kernels()
        r.frame(index=2), r.frame(index=3)
        assert render._compiled_kernels() == 0
        dr.eval(dr.arange(mi.Float, 64) + float(int.from_bytes(os.urandom(3), "little")))  # new IR
        assert render._compiled_kernels() >= 1
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def test_refits_compile_nothing_after_the_first():
    """The sampler's per-pass draw and refit (Dr.Jit kernels), lights kept apart included, whose
    number and places change every pass: the passes after the first two compile no kernel (the
    counter: ``test_recompilation_is_detected``)."""
    from slc import samplers
    scene = scenes.load("tiny", (16, 16))
    ls = samplers.make("slc", LightSet(scene), scene=scene, sets=3)
    assert ls.tree is not None and ls.tree.apart_slots
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        render._compiled_kernels()
        counts = []
        for p in range(1, 9):
            ls.begin_pass(5, p)
            dr.eval(ls.tree.node_radius)
            counts.append(int(np.array(ls.tree.apart_count).sum()))
            if p == 2:
                render._compiled_kernels()
        assert render._compiled_kernels() == 0
        assert len(set(counts)) > 1 and max(counts) > 0, counts  # the apart lights did change
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
