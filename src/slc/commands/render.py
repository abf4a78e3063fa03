"""``slc render``: load a scene, build a light sampler and ``slc_path``, render passes, write files.

Every output path is checked before the scene loads (nothing is created on bad input). The
accumulation is checkpointed every ``--checkpoint-every`` passes and at the end; ``--resume``
continues from the checkpoint. SIGINT / SIGTERM stop after the pass in flight, the checkpoint,
image and JSON are then written with every finished pass, and the exit code is 128 + the signal.
``--workers`` / ``--scheduler`` render the passes on a Dask cluster (``slc.cluster``), ``--denoise``
also writes OUT-denoised.exr/.png (``slc.oidn``).
"""
import contextlib
import os
import signal
import sys

import numpy as np

from slc import args as A
from slc import integrators# noqa: F401 - registers slc_path
from slc import checkpoint, fileio, oidn, render, samplers, scenes
from slc.backend import mi
from slc.errors import InputError
from slc.integrators.slc_path import DEFAULT_MAX_DEPTH
from slc.lights import LightSet
from slc.scenes import files

#: Rough memory per sample of a wavefront pass (ray, interaction, sampler state) plus buffers.
BYTES_PER_SAMPLE = 600
#: Sum (float64 RGB), its in-memory copy while a checkpoint is written, kept-pass count, pass image.
BYTES_PER_PIXEL = 2 * 3 * 8 + 4 + 4 * 4


def sampler_options(args, sampler_name):
    """The options of sampler ``sampler_name`` in ``args`` (absent or None ones keep its defaults)."""
    opts = {o.name: getattr(args, o.name, None) for o in samplers.options_of(sampler_name)}
    return {k: v for k, v in opts.items() if v is not None}


class Job:
    """A scene with its lights, ready to render with any sampler (lights are extracted once)."""

    def __init__(self, args, cluster=None):
        self.args = args
        self.cluster = cluster  # a slc.cluster.Cluster, or None: passes in this process
        self.aovs = bool(getattr(args, "denoise", False))  # albedo and normal for the denoiser
        self.scene = scenes.load(args.scene, args.res)
        # Unset --max-depth / --hide-emitters: the scene file's integrator's, as --res (written
        # back into args, so that the checkpoint and the JSON hold the values used).
        own = {} if scenes.is_builtin(args.scene) else files.integrator_settings(args.scene)
        if args.max_depth is None:
            args.max_depth = own.get("max_depth", DEFAULT_MAX_DEPTH)
        if args.hide_emitters is None:
            args.hide_emitters = own.get("hide_emitters", False)
        w, h = self.size
        A.check_resolution(w, h, BYTES_PER_PIXEL + BYTES_PER_SAMPLE * args.spp_per_pass)
        self.lights = LightSet(self.scene)
        if self.lights.num_lights == 0 and not self.lights.infinite:
            raise InputError("the scene has no usable light")

    @property
    def size(self):
        return tuple(int(v) for v in self.scene.sensors()[0].film().crop_size())

    def integrator(self, sampler_name, **options):
        """``slc_path`` with sampler ``sampler_name``; ``options`` (sampler keywords) override the args'."""
        try:
            ls = samplers.make(sampler_name, self.lights, scene=self.scene,
                               **{**sampler_options(self.args, sampler_name), **options})
        except ValueError as e:
            raise InputError(str(e)) from None
        integ = mi.load_dict({"type": "slc_path_aov" if self.aovs else "slc_path", "max_depth": self.args.max_depth,
                              "rr_depth": self.args.rr_depth, "light_sampler": sampler_name,
                              "hide_emitters": self.args.hide_emitters})
        integ.prepare(self.scene, light_sampler=ls, lights=self.lights)
        return integ

    def render(self, sampler_name, spp=None, seconds=None, progress=True, **kw):
        integ = self.integrator(sampler_name)  # in a cluster run: for its checks and statistics
        if self.cluster is not None:
            from slc import cluster
            spec = cluster.job_spec(self.args, sampler_name, checkpoint.fingerprint(self.args, sampler_name, self.size))
            acc = self.cluster.render(spec, self.args.spp_per_pass, spp=spp, seconds=seconds, progress=progress, **kw)
        else:
            acc = render.render(self.scene, integ, spp=spp, seconds=seconds, seed=self.args.seed,
                                spp_per_pass=self.args.spp_per_pass, progress=progress, **kw)
        return acc, integ

    def stats(self, sampler_name, acc, integ):
        w, h = self.size
        mean = acc.mean().reshape(-1, acc.mean().shape[-1]).mean(axis=0)
        return {
            "scene": self.args.scene, "sampler": sampler_name, "spp": acc.spp, "passes": acc.passes,
            "seconds": acc.seconds, "width": w, "height": h, "lights": self.lights.num_lights,
            "mean_rgb": [float(v) for v in mean[:3]],
            "light_set": self.lights.summary(),
            "max_depth": self.args.max_depth, "hide_emitters": self.args.hide_emitters,
            "seed": self.args.seed, "exposure": self.args.exposure,
            "sampler_options": sampler_options(self.args, sampler_name), "sampler_stats": sampler_stats(integ),
            "tolerance": sampler_stats(integ).get("tolerance"),  # slc: the epsilon used (None otherwise)
            "nonfinite_pixel_passes": acc.nonfinite,
            "nonfinite_samples_dropped": acc.nonfinite * self.args.spp_per_pass,
            "kernels_compiled_first_pass": acc.kernels_compiled[0] if acc.kernels_compiled else 0,
            "kernels_compiled_later_passes": int(sum(acc.kernels_compiled[1:])),
            "interrupted_by": acc.interrupted, "variant": mi.variant(),
            "pass_mean_rel_std": acc.pass_mean_rel_std(),
            "workers": self.cluster.workers if self.cluster is not None else 0,
            "passes_per_worker": dict(sorted(acc.workers.items())),
        }


def sampler_stats(integ):
    """The light sampler's numbers ({} for a scene without finite lights: it has no sampler)."""
    return integ.light_sampler.stats() if integ.light_sampler is not None else {}


def write_image(path, img, exposure):
    """EXR at ``path`` and a tonemapped PNG beside it."""
    fileio.write_exr(path, img)
    fileio.write_png(os.path.splitext(path)[0] + ".png", img, exposure)


def write_denoised(path, mean, exposure):
    """The denoised ``mean`` (colour + AOVs) as ``path`` with -denoised, EXR and PNG; -> it and its path."""
    img = oidn.denoise(mean)
    write_image(oidn.denoised_path(path), img, exposure)
    return img, oidn.denoised_path(path)


def connect(args):
    """The Dask cluster of --workers / --scheduler, or a do-nothing context for one process."""
    if not (getattr(args, "workers", None) or getattr(args, "scheduler", None)):
        return contextlib.nullcontext()
    from slc.cluster import Cluster
    return Cluster(workers=args.workers, scheduler=args.scheduler)


def output_paths(args):
    """(EXR, JSON, checkpoint) paths from --out, --json, --checkpoint and their defaults."""
    stem = os.path.splitext(os.path.basename(args.scene))[0]
    out = args.out or os.path.join("out", f"{stem}-{args.sampler}.exr")
    if not out.lower().endswith(".exr"):
        raise InputError(f"--out must name an .exr file, got {out!r}")
    base = os.path.splitext(out)[0]
    paths = (out, args.json or base + ".json", args.checkpoint or base + ".ckpt.npz")
    images = (base + ".png",) + ((oidn.denoised_path(out), oidn.denoised_path(base + ".png")) if args.denoise else ())
    if len({os.path.abspath(p) for p in paths + images}) != len(paths + images):
        raise InputError(f"--out, --json and --checkpoint must be different files (and not {', '.join(images)})")
    for p in paths + images:
        fileio.check_writable(p)
    return paths


def run(args):
    if args.spp is None and args.time is None:
        args.spp = 16
    out, json_path, ckpt = output_paths(args)
    if args.denoise:
        oidn.require()
    with connect(args) as cluster:
        return _run(args, out, json_path, ckpt, cluster)


def _run(args, out, json_path, ckpt, cluster):
    job = Job(args, cluster)
    fp = checkpoint.fingerprint(args, args.sampler, job.size)
    acc = checkpoint.load(ckpt, fp) if args.resume else None
    every, saved = args.checkpoint_every, [acc.passes if acc else 0]

    def periodic(a):  # a cluster adds blocks of passes: save when a multiple of N is crossed
        if every and a.passes // every > saved[0] // every:
            checkpoint.save(ckpt, a, fp)
            saved[0] = a.passes

    with render.graceful_stop() as stop:  # also covers the writes: a first signal there waits for them
        acc, integ = job.render(args.sampler, spp=args.spp, seconds=args.time, progress=not args.quiet,
                                acc=acc, on_pass=periodic, stop=stop)
        if acc.passes == 0:
            sys.stderr.write(f"slc: stopped by {acc.interrupted} before the first pass finished: nothing written\n")
            return 128 + signal.Signals[acc.interrupted].value
        checkpoint.save(ckpt, acc, fp)
        write_image(out, acc.mean(), args.exposure)
        stats = job.stats(args.sampler, acc, integ)
        stats.update({"image": out, "png": os.path.splitext(out)[0] + ".png", "checkpoint": ckpt})
        if args.denoise:
            stats["denoised"] = write_denoised(out, acc.mean(), args.exposure)[1]
        fileio.write_json(json_path, stats)
    print(f"{out}: {acc.spp} spp in {acc.seconds:.1f} s, mean {np.round(stats['mean_rgb'], 4).tolist()}"
          + (f" (stopped by {acc.interrupted})" if acc.interrupted else ""))
    return 128 + signal.Signals[acc.interrupted].value if acc.interrupted else 0
