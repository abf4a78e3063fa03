"""Cost of stochastic light culling's per-point walk alone, at the camera's first hits.

For each scene and ``--xi`` mode: the walk (survivors into the default reservoir) over
``--points`` camera first hits, timed as the median of ``--reps`` runs after one that compiles;
nodes whose bound was computed per point (mean, p95), survivors per point, points with none.
Modes alternate within every repetition, so a change of machine load hits each alike; compare
ratios within one run (or across runs of different checkouts made back to back).

    python benchmarks/slc_walk.py --scenes building-5k,street --out benchmarks/results/slc_walk.json
"""
import argparse
import time

import numpy as np

from slc import integrators  # noqa: F401
from slc import fileio, samplers, scenes
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.samplers.slc import XI_MODES, pilot_points


def measure(scene, ls, points, reps):
    pts = pilot_points(scene, points)
    x = mi.Point3f(*(mi.Float(pts[:, i].astype(np.float32)) for i in range(3)))
    smp = mi.load_dict({"type": "independent"})
    times = []
    for r in range(reps + 1):
        ls.begin_pass(0, r)
        smp.seed(dr.opaque(mi.UInt32, r), len(pts))  # opaque: a literal seed would recompile the walk
        dr.sync_thread()
        t0 = time.perf_counter()
        state, visited = ls.survivors(x, smp, mi.Bool(True))
        dr.eval(state[0], visited)
        dr.sync_thread()
        if r:
            times.append(time.perf_counter() - t0)
    n, s = np.array(visited), np.array(state[0])
    return {"points": len(pts), "walk_ms": 1000 * float(np.median(times)),
            "ns_per_node": 1e9 * float(np.median(times)) / max(1.0, float(n.sum())),
            "nodes_mean": float(n.mean()), "nodes_p95": float(np.percentile(n, 95)),
            "survivors_mean": float(s.mean()), "survivors_zero_fraction": float(np.mean(s == 0))}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,street", help="built-in scenes, comma-separated")
    ap.add_argument("--xi", default="poisson,hierarchical,independent",
                    help=f"xi modes of the slc sampler, comma-separated, of {', '.join(XI_MODES)}")
    ap.add_argument("--points", type=int, default=16384, help="camera first hits (about)")
    ap.add_argument("--reps", type=int, default=7, help="timed walks per mode (median)")
    ap.add_argument("--res", default="160x90", help="film size, which sets the camera's aspect")
    ap.add_argument("--out", default="benchmarks/results/slc_walk.json")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    rows = []
    for name in a.scenes.split(","):
        scene = scenes.load(name, res)
        lights = LightSet(scene)
        for xi in a.xi.split(","):
            ls = samplers.make("slc", lights, scene=scene, xi=xi)
            row = {"scene": name, "lights": lights.num_lights, "xi": xi, **measure(scene, ls, a.points, a.reps)}
            print(f"{name:13s} {xi:13s} {row['walk_ms']:8.2f} ms  {row['ns_per_node']:6.1f} ns/node"
                  f"  nodes {row['nodes_mean']:6.1f} (p95 {row['nodes_p95']:.0f})  surv {row['survivors_mean']:.2f}",
                  flush=True)
            rows.append(row)
        fileio.write_json(a.out, {"points": a.points, "reps": a.reps, "variant": mi.variant(),
                                  "threads": dr.thread_count(), "rows": rows})


if __name__ == "__main__":
    main()
