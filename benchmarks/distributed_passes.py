"""Passes per second on a Dask LocalCluster of 1 and 2 workers against the single process, same run,
and the driver's overhead per block.

Every configuration renders the same ``--passes`` passes of one scene (1 spp each) after a
warm-up that loads the scene in every worker and compiles its kernels, so the rates compare
steady state; the cluster's start-up (seconds, printed) is not in them. Rounds alternate the
configurations so that other load on a shared machine hits each alike; the median round is
reported. The overhead per block is measured on one worker: the same passes in blocks of 1
pass and of ``--big-block`` passes,

    overhead per block = (t(blocks of 1) - t(blocks of B)) / (P - P / B),

i.e. what a block costs beyond its passes: submitting, scheduling, the worker's bookkeeping, the
float64 sum's transfer (W x H x 3 x 8 bytes) and the driver's merge. Each worker gets cores/N
Dr.Jit threads, so on a 2-core machine 2 workers use the same cores as one process.

    .venv/bin/python benchmarks/distributed_passes.py [--out benchmarks/results/distributed.json]

(Not named distributed.py: run as a script, that name would shadow the distributed package.)
"""
import argparse
import math
import os
import platform
import statistics
import time

from slc import fileio
from slc.cluster import Cluster
from slc.session import Job, JobConfig
from slc.values import resolution


def job(scene, res, cluster=None):
    return Job(JobConfig(scene, res=resolution(res)), cluster)


def timed(j, sampler, passes, **kw):
    """(wall seconds for ``passes`` passes, seconds the workers spent inside passes); the wall time
    is the accumulation's own clock, which excludes the workers' scene loading."""
    acc, _ = j.render(sampler, spp=passes, progress=False, **kw)
    assert acc.passes == passes
    return acc.seconds, sum(acc.pass_seconds)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="building-5k")
    ap.add_argument("--res", default="160x90")
    ap.add_argument("--sampler", default="slc")
    ap.add_argument("--passes", type=int, default=150)
    ap.add_argument("--overhead-scene", default="tiny", help="cheap passes, so that a block's overhead shows")
    ap.add_argument("--overhead-res", default="16x16")
    ap.add_argument("--overhead-passes", type=int, default=400)
    ap.add_argument("--big-block", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/distributed.json")
    args = ap.parse_args()

    main_jobs = {"single process": job(args.scene, args.res)}
    clusters, startup = {}, {}
    for n in (1, 2):
        t0 = time.perf_counter()
        clusters[n] = Cluster(workers=n)
        startup[n] = time.perf_counter() - t0
        print(f"{n} worker(s): cluster started in {startup[n]:.1f} s")
        main_jobs[f"{n} worker{'s' if n > 1 else ''}"] = job(args.scene, args.res, clusters[n])
    small = job(args.overhead_scene, args.overhead_res, clusters[1])
    b, p, q = args.big_block, args.passes, args.overhead_passes
    runs = {name: (j, p, {}) for name, j in main_jobs.items()}
    runs.update({"overhead, blocks of 1": (small, q, {"block": 1}),
                 f"overhead, blocks of {b}": (small, q, {"block": b})})
    for j, _, kw in runs.values():  # warm-up: every worker loads the scene and compiles its kernels
        timed(j, args.sampler, 4 * (j.cluster.workers if j.cluster else 1), **kw)
    seconds = {name: [] for name in runs}
    inside = {name: [] for name in runs}
    for r in range(args.rounds):
        for name, (j, n, kw) in runs.items():
            wall, work = timed(j, args.sampler, n, **kw)
            seconds[name].append(wall)
            inside[name].append(work)
        print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in seconds.items()))
    for c in clusters.values():
        c.close()

    med = {k: statistics.median(v) for k, v in seconds.items()}
    rates = {k: p / med[k] for k in main_jobs}
    one, big = med["overhead, blocks of 1"], med[f"overhead, blocks of {b}"]
    blocks = {"overhead, blocks of 1": q, f"overhead, blocks of {b}": math.ceil(q / b)}
    result = {
        "scene": args.scene, "res": args.res, "sampler": args.sampler, "passes": p, "rounds": args.rounds,
        "cores": os.cpu_count(), "machine": platform.processor() or platform.machine(),
        "load_average_at_end": os.getloadavg(),
        "cluster_startup_seconds": {f"{n} worker(s)": s for n, s in startup.items()},
        "passes_per_second": rates,
        "relative_to_single_process": {k: v / rates["single process"] for k, v in rates.items()},
        "overhead_scene": f"{args.overhead_scene} {args.overhead_res}, {q} passes on 1 worker",
        "overhead_per_block_ms": 1000 * (one - big) / (q - blocks[f"overhead, blocks of {b}"]),
        # Wall time in which the worker was not inside a pass, per pass: the per-pass bookkeeping
        # (finite check, sum, kernel history) plus whatever per-block cost the pipelining does not hide.
        "wall_outside_passes_ms_per_pass": {k: 1000 * (med[k] - statistics.median(inside[k])) / q for k in blocks},
        "seconds_per_round": seconds, "seconds_inside_passes_per_round": inside,
        "note": "median of rounds; the machine was shared with other jobs (see load_average_at_end)",
    }
    for k, v in rates.items():
        print(f"{k:16s} {v:7.1f} passes/s ({v / rates['single process']:.2f}x single process)")
    print(f"overhead per block: {result['overhead_per_block_ms']:.2f} ms; wall outside passes per pass: "
          + ", ".join(f"{k} {v:.2f} ms" for k, v in result["wall_outside_passes_ms_per_pass"].items()))
    fileio.write_json(args.out, result)


if __name__ == "__main__":
    main()
