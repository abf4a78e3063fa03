"""Equal-time RMSE of the light BVH against uniform, power and slc, plus the BVH build time.

For each scene a long reference is rendered (its own seed), then every sampler
renders the same scene for the same wall-clock time and its RMSE against the reference is
measured. The reference is itself noisy: E[MSE] = MSE_true + mean pixel variance of the
reference, so the script also reports ``rmse_corrected`` = sqrt(max(MSE - var_ref, 0)), with
var_ref measured from the reference's own passes (sum of squares of the pass images / passes).

    .venv/bin/python benchmarks/bvh_vs_baselines.py [--seconds 20] [--reference-seconds 60]

The reference sampler is the BVH by default, not power: on room-5k (64x36, direct light,
max_depth 2) 960 spp of power came out 1.3% darker than the exhaustive sum (rare bright samples
from near, low-power lights not yet seen: a heavy tail) while the BVH agreed with it to 0.2%, so
a power reference of a minute would be off by more than the errors being compared. Camera
rays that hit a light see black (``--hide-emitters``): edge aliasing of bright visible lights
would otherwise dominate every sampler's error equally.

Writes benchmarks/results/bvh_vs_baselines.json.
"""
import argparse
import os
import platform
import time

import numpy as np

from slc import fileio, render
from slc.backend import dr, mi
from slc.session import Job, JobConfig
from slc.lights import LightSet
from slc.light_bounds import light_bounds
from slc.samplers.bvh import BVHSampler, LightTree

SCENES = ("building-5k", "building-59k", "room-5k")
#: (label, sampler name, options): bvh with pbrt-v4's one light per leaf, and with 4 per leaf.
SAMPLERS = (("uniform", "uniform", {}), ("power", "power", {}), ("slc", "slc", {}),
            ("bvh", "bvh", {"leaf_size": 1}), ("bvh-leaf4", "bvh", {"leaf_size": 4}))
OUT = os.path.join(os.path.dirname(__file__), "results", "bvh_vs_baselines.json")


def job_for(scene, res, seed, max_depth):
    """A Job with ``slc compare``'s defaults for every option not set here."""
    return Job(JobConfig(scene, res=tuple(res), seed=seed, max_depth=max_depth, hide_emitters=True))


def integrator(job, name, options):
    integ = job.integrator(name)
    if options:  # a non-default BVH: build it here, keep the rest of the integrator
        integ.prepare(job.scene, light_sampler=BVHSampler(job.lights, **options), lights=job.lights)
    return integ


def run_for(job, integ, seconds, seed):
    """-> (Accumulation, per-pixel variance of the mean) for ``seconds`` of passes."""
    sq, prev = [0.0], [None]

    def on_pass(acc):
        img = acc.total - (prev[0] if prev[0] is not None else 0.0)
        sq[0] = sq[0] + np.square(img[..., :3])
        prev[0] = acc.total.copy()

    acc = render.render(job.scene, integ, seconds=seconds, seed=seed, progress=False, on_pass=on_pass)
    mean = acc.mean()[..., :3]
    var_mean = np.maximum(sq[0] / acc.passes - np.square(mean), 0.0) / max(acc.passes - 1, 1)
    return acc, var_mean


def build_times(repeats=3):
    """Median BVH build time (numpy, this machine) for every scene and leaf size."""
    out = {}
    for scene in SCENES:
        lights = LightSet(job_for(scene, (32, 18), 0, 2).scene)
        b = light_bounds(lights)
        for leaf in (1, 4):
            t = [LightTree(b, leaf) for _ in range(repeats)]
            out[f"{scene}/leaf{leaf}"] = {"lights": lights.num_lights, "nodes": int(t[0].num_nodes),
                                          "depth": int(t[0].depth),
                                          "seconds": float(np.median([x.build_seconds for x in t]))}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="render time per sampler")
    ap.add_argument("--reference-seconds", type=float, default=60.0, help="render time of each reference")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--max-depth", type=int, default=5)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--reference-sampler", default="bvh")
    a = ap.parse_args()
    res = tuple(int(v) for v in a.res.split("x"))
    report = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                          "variant": mi.variant(), "load_average_start": os.getloadavg()},
              "seconds_per_sampler": a.seconds, "reference_seconds": a.reference_seconds,
              "res": list(res), "max_depth": a.max_depth, "build": build_times(), "scenes": {}}
    for scene in a.scenes.split(","):
        job = job_for(scene, res, 0, a.max_depth)
        ref_acc, ref_var = run_for(job, integrator(job, a.reference_sampler, {}), a.reference_seconds, seed=1000)
        ref = ref_acc.mean()[..., :3]
        entry = {"lights": job.lights.num_lights, "reference": {"sampler": a.reference_sampler, "spp": ref_acc.spp,
                                                               "seconds": ref_acc.seconds,
                                                               "mean_pixel_variance": float(ref_var.mean())},
                 "results": []}
        for label, name, options in SAMPLERS:
            integ = integrator(job, name, options)
            dr.sync_thread()
            acc, _ = run_for(job, integ, a.seconds, seed=0)
            mse = float(np.mean(np.square(acc.mean()[..., :3] - ref)))
            r = {"sampler": label, "spp": acc.spp, "seconds": acc.seconds, "rmse": mse ** 0.5,
                 "rmse_corrected": max(mse - float(ref_var.mean()), 0.0) ** 0.5,
                 "spp_per_second": acc.spp / acc.seconds, "sampler_stats": integ.light_sampler.stats()}
            entry["results"].append(r)
            print(f"{scene:14s} {label:10s} {acc.spp:5d} spp {acc.seconds:5.1f} s  RMSE {r['rmse']:.5f}"
                  f"  (corrected {r['rmse_corrected']:.5f})", flush=True)
        base = {r["sampler"]: r["rmse_corrected"] for r in entry["results"]}
        entry["rmse_ratio_vs_bvh"] = {k: (v / base["bvh"] if base["bvh"] > 0 else None) for k, v in base.items()}
        report["scenes"][scene] = entry
    report["machine"]["load_average_end"] = os.getloadavg()
    report["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    fileio.ensure_writable_dir(OUT)
    fileio.write_json(OUT, report)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
