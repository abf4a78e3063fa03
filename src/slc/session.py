"""The session layer: a render job from a frozen config, shared by every front end.

``slc render`` / ``slc compare`` (``slc.commands``: they parse arguments into these configs),
``slc.experiments`` (the report's and the benchmarks' measurements) and ``slc.cluster`` (a Dask
worker rebuilds the job from its ``JobConfig``) all go through here:

* ``JobConfig`` -> ``Job``: scene, lights, integrators and their passes (in this process or on a
  cluster), with the statistics of a run;
* ``render_files``: one checkpointed, resumable render and its files (``RenderRun``); SIGINT /
  SIGTERM stop after the pass in flight and what finished is written;
* ``compare``: equal-time runs of several samplers against one reference (``CompareRun``), with
  ``equal_time`` and ``reference``;
* ``write_image`` / ``write_denoised``: the output files.

Nothing here reads an argparse namespace or changes a config: a caller states every parameter.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, ContextManager, Optional

import numpy as np

from slc import memory
from slc import integrators  # noqa: F401 - registers slc_path
from slc import checkpoint, fileio, metrics, oidn, render, samplers, scenes
from slc.backend import mi
from slc.errors import InputError
from slc.integrators.slc_path import DEFAULT_MAX_DEPTH
from slc.lights import LightSet
from slc.scenes import files

if TYPE_CHECKING:
    from slc.cluster import Cluster

#: Rough memory per sample of a wavefront pass (ray, interaction, sampler state) plus buffers.
BYTES_PER_SAMPLE = 600
#: Sum (float64 RGB), its in-memory copy while a checkpoint is written, kept-pass count, pass image.
BYTES_PER_PIXEL = 2 * 3 * 8 + 4 + 4 * 4

#: (seconds, RMSE against the reference) of a running mean, at log-spaced moments.
Curve = list[tuple[float, float]]


@dataclass(frozen=True)
class JobConfig:
    """Everything that makes a render's image what it is (the checkpoint fingerprints it)."""
    scene: str                               # built-in name or scene file
    res: Optional[tuple[int, int]] = None    # None: the scene's own film size
    max_depth: Optional[int] = None          # None: the scene file's integrator's, else DEFAULT_MAX_DEPTH
    rr_depth: int = 5
    hide_emitters: Optional[bool] = None     # None: the scene file's integrator's, else False
    options: dict[str, Any] = field(default_factory=dict)  # sampler options by name; None: its default
    seed: int = 0
    spp_per_pass: int = 1
    denoise: bool = False                    # also accumulate the denoiser's albedo and normal

    @property
    def exposure(self) -> float:
        """The camera exposure of the PNGs (and slc's ranges): the ``exposure`` option, else 1."""
        e = self.options.get("exposure")
        return 1.0 if e is None else e


@dataclass(frozen=True)
class Where:
    """Where passes run: this process, a local Dask cluster of ``workers``, or ``scheduler``'s."""
    workers: Optional[int] = None
    scheduler: Optional[str] = None


@dataclass(frozen=True)
class RenderRun:
    """``slc render``: one sampler for ``spp`` samples or ``seconds``, checkpointed, and its files."""
    job: JobConfig
    sampler: str
    spp: Optional[int] = None                # exactly one of spp and seconds
    seconds: Optional[float] = None
    out: Optional[str] = None                # EXR; None: out/SCENE-SAMPLER.exr
    json: Optional[str] = None               # None: beside out, .json
    checkpoint: Optional[str] = None         # None: beside out, .ckpt.npz
    checkpoint_every: int = 16               # passes; 0: only at the end
    resume: bool = False
    progress: bool = True
    where: Where = Where()


@dataclass(frozen=True)
class CompareRun:
    """``slc compare``: every sampler for ``seconds`` against one reference, files in ``out``."""
    job: JobConfig
    samplers: tuple[str, ...]
    seconds: float
    out: str
    reference: Optional[str] = None          # an EXR; None: rendered with reference_sampler
    reference_sampler: str = "power"
    reference_spp: int = 1024
    progress: bool = True
    where: Where = Where()


def sampler_options(config: JobConfig, sampler_name: str) -> dict[str, Any]:
    """The options of sampler ``sampler_name`` in ``config`` (absent or None ones keep its defaults)."""
    opts = {o.name: config.options.get(o.name) for o in samplers.options_of(sampler_name)}
    return {k: v for k, v in opts.items() if v is not None}


class Job:
    """A scene with its lights, ready to render with any sampler (lights are extracted once).

    ``config`` is the given one with ``max_depth`` and ``hide_emitters`` resolved, so that the
    checkpoint and the JSON hold the values used."""

    def __init__(self, config: JobConfig, cluster: Optional[Cluster] = None):
        self.cluster = cluster  # a slc.cluster.Cluster, or None: passes in this process
        self.scene = scenes.load(config.scene, config.res)
        own = {} if scenes.is_builtin(config.scene) else files.integrator_settings(config.scene)
        self.config = replace(
            config, max_depth=own.get("max_depth", DEFAULT_MAX_DEPTH) if config.max_depth is None else config.max_depth,
            hide_emitters=own.get("hide_emitters", False) if config.hide_emitters is None else config.hide_emitters)
        w, h = self.size
        memory.check_resolution(w, h, BYTES_PER_PIXEL + BYTES_PER_SAMPLE * config.spp_per_pass)
        self.lights = LightSet(self.scene)
        if self.lights.num_lights == 0 and not self.lights.infinite:
            raise InputError("the scene has no usable light")

    @property
    def size(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.scene.sensors()[0].film().crop_size())

    def integrator(self, sampler_name: str, **options: Any) -> mi.SamplingIntegrator:
        """``slc_path`` with sampler ``sampler_name``; ``options`` (sampler keywords) override the config's."""
        c = self.config
        try:
            ls = samplers.make(sampler_name, self.lights, scene=self.scene,
                               **{**sampler_options(c, sampler_name), **options})
        except ValueError as e:
            raise InputError(str(e)) from None
        integ = mi.load_dict({"type": "slc_path_aov" if c.denoise else "slc_path", "max_depth": c.max_depth,
                              "rr_depth": c.rr_depth, "light_sampler": sampler_name,
                              "hide_emitters": c.hide_emitters})
        integ.prepare(self.scene, light_sampler=ls, lights=self.lights)
        return integ

    def render(self, sampler_name: str, spp: Optional[int] = None, seconds: Optional[float] = None,
               progress: bool = True, seed: Optional[int] = None,
               **kw: Any) -> tuple[render.Accumulation, mi.SamplingIntegrator]:
        """Passes of ``sampler_name`` (``render.render``'s keywords); ``seed`` replaces the config's."""
        config = self.config if seed is None else replace(self.config, seed=seed)
        integ = self.integrator(sampler_name)  # in a cluster run: for its checks and statistics
        if self.cluster is not None:
            from slc import cluster
            acc = kw.pop("acc", None) or render.Accumulation()
            with contextlib.nullcontext(kw["stop"]) if "stop" in kw else render.graceful_stop() as stop:
                spent = render.choose(self.scene, integ, config.seed, config.spp_per_pass, seconds, acc, progress, stop)
            if stop["stop"] is not None:
                acc.interrupted = stop["stop"]
                return acc, integ
            name = sampler_name
            if acc.chosen:  # auto: the workers render its choice (a candidate may be a sampler with options)
                name, options = samplers.auto.resolve(acc.chosen, config.options)
                config = replace(config, options=options)
            spec = cluster.job_spec(Job, config, name, checkpoint.fingerprint(config, name, self.size))
            acc = self.cluster.render(spec, config.spp_per_pass, spp=spp, progress=progress, acc=acc,
                                      seconds=None if seconds is None else max(seconds - spent, 0.0), **kw)
        else:
            acc = render.render(self.scene, integ, spp=spp, seconds=seconds, seed=config.seed,
                                spp_per_pass=config.spp_per_pass, progress=progress, **kw)
        return acc, integ

    def stats(self, sampler_name: str, acc: render.Accumulation, integ: mi.SamplingIntegrator) -> dict[str, Any]:
        """The JSON of ``slc render`` for this run (without the file names)."""
        c, (w, h) = self.config, self.size
        mean = acc.mean().reshape(-1, acc.mean().shape[-1]).mean(axis=0)
        return {
            "scene": c.scene, "sampler": sampler_name, "spp": acc.spp, "passes": acc.passes,
            "pilot_passes_in_image": acc.pilot_passes,
            "seconds": acc.seconds, "width": w, "height": h, "lights": self.lights.num_lights,
            "mean_rgb": [float(v) for v in mean[:3]],
            "light_set": self.lights.summary(),
            "max_depth": c.max_depth, "hide_emitters": c.hide_emitters,
            "seed": c.seed, "exposure": c.exposure,
            "sampler_options": sampler_options(c, sampler_name), "sampler_stats": sampler_stats(integ),
            "tolerance": sampler_stats(integ).get("tolerance"),  # slc: the epsilon used (None otherwise)
            "nonfinite_pixel_passes": acc.nonfinite,
            "nonfinite_samples_dropped": acc.nonfinite * c.spp_per_pass,
            "kernels_compiled_first_pass": acc.kernels_compiled[0] if acc.kernels_compiled else 0,
            "kernels_compiled_later_passes": int(sum(acc.kernels_compiled[1:])),
            "interrupted_by": acc.interrupted, "variant": mi.variant(),
            "pass_mean_rel_std": acc.pass_mean_rel_std(),
            "workers": self.cluster.workers if self.cluster is not None else 0,
            "passes_per_worker": dict(sorted(acc.workers.items())),
        }


def sampler_stats(integ: mi.SamplingIntegrator) -> dict[str, Any]:
    """The light sampler's numbers ({} for a scene without finite lights: it has no sampler)."""
    return integ.light_sampler.stats() if integ.light_sampler is not None else {}


def write_image(path: str, img: np.ndarray, exposure: float) -> None:
    """EXR at ``path`` and a tonemapped PNG beside it."""
    fileio.write_exr(path, img)
    fileio.write_png(os.path.splitext(path)[0] + ".png", img, exposure)


def write_denoised(path: str, mean: np.ndarray, exposure: float) -> tuple[np.ndarray, str]:
    """The denoised ``mean`` (colour + AOVs) as ``path`` with -denoised, EXR and PNG; -> it and its path."""
    img = oidn.denoise(mean)
    write_image(oidn.denoised_path(path), img, exposure)
    return img, oidn.denoised_path(path)


def connect(where: Where) -> ContextManager[Optional[Cluster]]:
    """The Dask cluster of ``where``, or a do-nothing context for one process."""
    if not (where.workers or where.scheduler):
        return contextlib.nullcontext()
    from slc.cluster import Cluster
    return Cluster(workers=where.workers, scheduler=where.scheduler)


def output_paths(run: RenderRun) -> tuple[str, str, str]:
    """(EXR, JSON, checkpoint) paths of ``run``, each checked writable before anything is rendered."""
    stem = os.path.splitext(os.path.basename(run.job.scene))[0]
    out = run.out or os.path.join("out", f"{stem}-{run.sampler}.exr")
    if not out.lower().endswith(".exr"):
        raise InputError(f"--out must name an .exr file, got {out!r}")
    base = os.path.splitext(out)[0]
    paths = (out, run.json or base + ".json", run.checkpoint or base + ".ckpt.npz")
    images = (base + ".png",) + ((oidn.denoised_path(out), oidn.denoised_path(base + ".png")) if run.job.denoise
                                 else ())
    if len({os.path.abspath(p) for p in paths + images}) != len(paths + images):
        raise InputError(f"--out, --json and --checkpoint must be different files (and not {', '.join(images)})")
    for p in paths + images:
        fileio.check_writable(p)
    return paths


def render_files(run: RenderRun) -> tuple[render.Accumulation, Optional[dict[str, Any]]]:
    """Render ``run`` and write its checkpoint, image and JSON; -> (Accumulation, the JSON's dict).

    The checkpoint is saved every ``checkpoint_every`` passes and at the end; ``resume`` continues
    from it. A signal stops after the pass in flight (``acc.interrupted``); before the first pass
    finished nothing is written and the dict is None."""
    out, json_path, ckpt = output_paths(run)
    if run.job.denoise:
        oidn.require()
    with connect(run.where) as cluster:
        job = Job(run.job, cluster)
        fp = checkpoint.fingerprint(job.config, run.sampler, job.size)
        acc = checkpoint.load(ckpt, fp) if run.resume else None
        every, saved = run.checkpoint_every, [acc.passes if acc else 0]

        def periodic(a):  # a cluster adds blocks of passes: save when a multiple of N is crossed
            if every and a.passes // every > saved[0] // every:
                checkpoint.save(ckpt, a, fp)
                saved[0] = a.passes

        with render.graceful_stop() as stop:  # also covers the writes: a first signal there waits for them
            acc, integ = job.render(run.sampler, spp=run.spp, seconds=run.seconds, progress=run.progress,
                                    acc=acc, on_pass=periodic, stop=stop)
            if acc.passes == 0:
                return acc, None
            checkpoint.save(ckpt, acc, fp)
            exposure = job.config.exposure
            write_image(out, acc.mean(), exposure)
            stats = job.stats(run.sampler, acc, integ)
            stats.update({"image": out, "png": os.path.splitext(out)[0] + ".png", "checkpoint": ckpt})
            if run.job.denoise:
                stats["denoised"] = write_denoised(out, acc.mean(), exposure)[1]
            fileio.write_json(json_path, stats)
    return acc, stats


def reference(job: Job, run: CompareRun) -> tuple[np.ndarray, str]:
    """The reference image of ``run`` and its path: read from ``run.reference``, or rendered once and saved."""
    if run.reference:
        ref = fileio.read_exr(run.reference)
        if ref.shape[:2] != job.size[::-1]:
            raise InputError(f"reference {run.reference} is {ref.shape[1]}x{ref.shape[0]}, "
                             f"the render is {job.size[0]}x{job.size[1]}")
        return ref, run.reference
    path = os.path.join(run.out, "reference.exr")
    acc, _ = job.render(run.reference_sampler, spp=run.reference_spp, progress=run.progress)
    if acc.interrupted:
        raise InputError("interrupted while rendering the reference: nothing written")
    write_image(path, acc.mean(), job.config.exposure)
    return acc.mean(), path


def equal_time(job: Job, name: str, seconds: float, ref: np.ndarray,
               progress: bool = True) -> tuple[render.Accumulation, mi.SamplingIntegrator, Curve]:
    """Render ``name`` for ``seconds``; -> (Accumulation, integrator, [(seconds, rmse), ...])."""
    curve, next_pass = [], [1]

    def on_pass(acc):
        if acc.passes >= next_pass[0]:
            curve.append((acc.seconds, metrics.rmse(acc.mean(), ref)))
            next_pass[0] = max(acc.passes + 1, int(acc.passes * 1.25))

    acc, integ = job.render(name, seconds=seconds, progress=progress, on_pass=on_pass)
    if acc.passes and (not curve or curve[-1][0] != acc.seconds):
        curve.append((acc.seconds, metrics.rmse(acc.mean(), ref)))
    return acc, integ, curve


def compare(run: CompareRun, on_result: Callable[[str], None] = print) -> dict[str, Any]:
    """``run``'s equal-time comparison: writes OUT/compare.json (returned), OUT/<sampler>.exr/.png,
    OUT/reference.exr (when rendered), OUT/convergence.png and, with denoise, the denoised images.
    ``on_result`` gets one line per sampler as it finishes."""
    from slc import plots  # matplotlib: only here, so that a render (and a Dask worker) starts without it
    fileio.check_writable(os.path.join(run.out, "compare.json"))
    if run.job.denoise:
        oidn.require()
    with connect(run.where) as cluster:
        job = Job(run.job, cluster)
        c, exposure = job.config, job.config.exposure
        ref, ref_path = reference(job, run)
        results, curves = [], {}
        for name in run.samplers:
            acc, integ, curve = equal_time(job, name, run.seconds, ref, progress=run.progress)
            if acc.passes == 0:
                continue
            write_image(os.path.join(run.out, f"{name}.exr"), acc.mean(), exposure)
            results.append({"sampler": name, "spp": acc.spp, "seconds": acc.seconds, "rmse": curve[-1][1],
                            "passes_per_second": acc.passes / acc.seconds, "curve": curve,
                            "pass_mean_rel_std": acc.pass_mean_rel_std(), "passes_per_worker": acc.workers,
                            "sampler_stats": sampler_stats(integ)})
            curves[name] = curve
            line = f"{name:10s} {acc.spp:6d} spp in {acc.seconds:6.1f} s   RMSE {curve[-1][1]:.5f}"
            if c.denoise:
                denoised, _ = write_denoised(os.path.join(run.out, f"{name}.exr"), acc.mean(), exposure)
                results[-1]["rmse_denoised"] = metrics.rmse(denoised, ref)
                line += f"   denoised {results[-1]['rmse_denoised']:.5f}"
            on_result(line)
            if acc.interrupted:
                break
        plots.convergence(curves, os.path.join(run.out, "convergence.png"),
                          title=f"{c.scene}: RMSE vs time ({job.lights.num_lights} lights)")
        summary = {"scene": c.scene, "reference": ref_path, "width": job.size[0], "height": job.size[1],
                   "max_depth": c.max_depth, "hide_emitters": c.hide_emitters,
                   "lights": job.lights.num_lights, "time_per_sampler": run.seconds, "denoise": c.denoise,
                   "workers": job.cluster.workers if job.cluster is not None else 0, "results": results}
        fileio.write_json(os.path.join(run.out, "compare.json"), summary)
    return summary
