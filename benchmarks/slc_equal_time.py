"""Equal-time comparison of stochastic light culling with uniform, power and light-BVH sampling.

Like the talk's "5,000 / 59,000 triangle lights, after 2 min" slides, shorter: every sampler
renders each scene for ``--seconds`` in this one process, and its RMSE against a long reference
is recorded over time. Also measured: the tree refit's share of a pass and the nodes a walk
visits (at the camera-visible points). Writes JSON, PNGs and convergence plots.

    python benchmarks/slc_equal_time.py --seconds 20 --out benchmarks/results/slc_equal_time.json

The reference's own error is estimated from its per-pass variance and reported (``reference_rmse``):
measured RMSEs include it in quadrature. Emitters are hidden from the camera (``--hide-emitters``):
the pixel-coverage noise of small visible lights is the same for every light sampler.
"""
import argparse
import os
import time
from types import SimpleNamespace

import numpy as np
from tqdm import tqdm

from slc import io, plots
from slc.backend import dr, mi
from slc.commands.compare import equal_time
from slc.commands.render import Job, write_image
from slc.samplers import SAMPLERS, slc as slc_sampler


def job_args(scene, res, max_depth, seed=0):
    return SimpleNamespace(scene=scene, res=res, max_depth=max_depth, rr_depth=5, hide_emitters=True,
                           k=None, tolerance=None, exposure=1.0, seed=seed, spp_per_pass=1)


def reference(job, sampler, passes, path):
    """Two independent half-length renders A, B -> ((A + B) / 2, its RMSE estimate |A - B| / 2)."""
    halves = []
    for seed in (1000, 2000):
        job.args.seed = seed
        acc, _ = job.render(sampler, spp=passes // 2, progress=True)
        halves.append(acc.mean())
    job.args.seed = 0
    ref = 0.5 * (halves[0] + halves[1])
    write_image(path, ref, 1.0)
    return ref, float(np.sqrt(np.mean((halves[0] - halves[1]) ** 2)) / 2)


def walk_stats(job, sampler):
    """Survivors and nodes visited per walk at camera-visible points; refit time per pass."""
    scene = job.scene
    w, h = job.size
    idx = dr.arange(mi.UInt32, w * h)
    pos = mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h)
    ray, _ = scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    smp = mi.load_dict({"type": "independent"})
    smp.seed(0, w * h)
    valid = np.array(si.is_valid())
    counts, visited, refit = [], [], []
    for p in range(8):
        t0 = time.perf_counter()
        sampler.begin_pass(0, p)
        dr.eval(sampler.tree.node_center, sampler.tree.node_radius)
        dr.sync_thread()
        refit.append(time.perf_counter() - t0)
        state, nodes = sampler.survivors(si.p, smp, si.is_valid())
        dr.eval(state[0], nodes)
        counts.append(np.array(state[0])[valid])
        visited.append(np.array(nodes)[valid])
    c, v = np.concatenate(counts), np.concatenate(visited)
    return {"survivors_mean": float(c.mean()), "survivors_zero_fraction": float(np.mean(c == 0)),
            "nodes_visited_mean": float(v.mean()), "nodes_visited_p95": float(np.percentile(v, 95)),
            "tree_nodes": sampler.tree.num_nodes, "tree_depth": sampler.tree.depth,
            "tree_levels_refit": sampler.tree.levels, "tree_build_seconds": sampler.tree.build_seconds,
            "refit_ms": 1000 * float(np.median(refit[1:]))}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,room-5k")
    ap.add_argument("--samplers", default="uniform,power,bvh,slc")
    ap.add_argument("--res", default="320x180")
    ap.add_argument("--seconds", type=float, default=20.0, help="render time per sampler")
    ap.add_argument("--max-depth", type=int, default=5)
    ap.add_argument("--reference-sampler", default="slc")
    ap.add_argument("--reference-passes", type=int, default=2048)
    ap.add_argument("--out", default="benchmarks/results/slc_equal_time.json")
    ap.add_argument("--images", default="docs/img/slc")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    names = [s for s in a.samplers.split(",") if s in SAMPLERS]
    rows = []
    for scene in a.scenes.split(","):
        job = Job(job_args(scene, res, a.max_depth))
        ref_sampler = a.reference_sampler if scene.startswith("building") else "power"
        ref, ref_rmse = reference(job, ref_sampler, a.reference_passes,
                                  os.path.join(a.images, f"{scene}-reference.exr"))
        curves, results = {}, []
        for name in tqdm(names, desc=scene):
            acc, integ, curve = equal_time(job, name, a.seconds, ref, progress=False)
            write_image(os.path.join(a.images, f"{scene}-{name}.exr"), acc.mean(), 1.0)
            curves[name] = curve
            results.append({"sampler": name, "passes": acc.passes, "seconds": acc.seconds,
                            "pass_ms": 1000 * float(np.median(acc.pass_seconds[1:])), "rmse": curve[-1][1],
                            "curve": curve, "sampler_stats": integ.light_sampler.stats()})
            tqdm.write(f"{scene:13s} {name:8s} {acc.passes:5d} passes  RMSE {curve[-1][1]:.4f}")
        by = {r["sampler"]: r for r in results}
        if "slc" in by and "uniform" in by:
            by["slc"]["rmse_vs_uniform"] = by["slc"]["rmse"] / by["uniform"]["rmse"]
            by["slc"].update(walk_stats(job, integ_sampler(job, "slc")))
            by["slc"]["refit_share_of_pass"] = by["slc"]["refit_ms"] / by["slc"]["pass_ms"]
        plots.convergence(curves, os.path.join(a.images, f"{scene}-convergence.png"),
                          title=f"{scene}: RMSE vs time, {res[0]}x{res[1]}, max depth {a.max_depth}")
        rows.append({"scene": scene, "lights": job.lights.num_lights, "reference_sampler": ref_sampler,
                     "reference_passes": a.reference_passes, "reference_rmse": ref_rmse, "results": results})
        io.write_json(a.out, {"res": list(res), "seconds_per_sampler": a.seconds, "max_depth": a.max_depth,
                              "hide_emitters": True, "variant": mi.variant(), "threads": dr.thread_count(),
                              "slc_defaults": {"k": slc_sampler.DEFAULT_K,
                                               "tolerance": slc_sampler.DEFAULT_TOLERANCE},
                              "scenes": rows})


def integ_sampler(job, name):
    return job.integrator(name).light_sampler


if __name__ == "__main__":
    main()
