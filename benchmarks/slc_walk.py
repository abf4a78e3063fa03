"""Cost of stochastic light culling's per-point walk alone, at the camera's first hits.

For each scene and ``--xi`` mode: the walk (survivors into the default reservoir) over
``--points`` camera first hits, timed as the median of ``--reps`` runs after one that compiles;
nodes whose bound was computed per point (mean, p95), survivors per point, points with none.
With ``--passes``, also the median time of a whole path-traced pass per mode and for uniform.
With ``--splits cost,morton``, each mode's walk over a tree split both ways (``sphere_tree.cost_splits``,
and the highest differing Morton bit that trees above ``COST_SPLIT_LIGHTS`` lights use); node and
survivor counts are means over every repetition's ranges.
With ``--offsets``, the default sampler's walk with its node records placed at those byte offsets
from a 64-byte boundary, interleaved (a record that straddles two cache lines costs a walk dearly).
Modes alternate within every repetition, so a change of machine load hits each alike; compare
ratios within one run (or across runs of different checkouts made back to back).

    python benchmarks/slc_walk.py --scenes building-5k,street --out benchmarks/results/slc_walk.json
"""
import argparse
import time

import numpy as np

from slc import integrators  # noqa: F401
from slc import fileio, samplers, scenes, sphere_tree
from slc.backend import dr, mi
from slc.lights import LightSet
from slc.render import pass_seed
from slc.samplers.slc import XI_MODES, pilot_points


def measure(scene, ls, points, reps):
    pts = pilot_points(scene, points)
    x = mi.Point3f(*(mi.Float(pts[:, i].astype(np.float32)) for i in range(3)))
    smp = mi.load_dict({"type": "independent"})
    times, n, s = [], [], []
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
        n.append(np.array(visited))
        s.append(np.array(state[0]))
    n, s = np.concatenate(n), np.concatenate(s)  # over every pass's ranges
    return {"points": len(pts), "walk_ms": 1000 * float(np.median(times)),
            "ns_per_node": 1e9 * float(np.median(times)) / max(1.0, float(n.sum()) / (reps + 1)),
            "nodes_mean": float(n.mean()), "nodes_p95": float(np.percentile(n, 95)),
            "survivors_mean": float(s.mean()), "survivors_zero_fraction": float(np.mean(s == 0))}


def at_offset(values, offset):
    """mi.Float over a copy of ``values`` placed ``offset`` bytes past a 64-byte boundary."""
    values = np.asarray(values)
    buf = np.empty(values.nbytes + 128, np.uint8)
    start = -buf.ctypes.data % 64 + offset
    view = buf[start:start + values.nbytes].view(values.dtype)
    view[...] = values
    return mi.Float(view)


def offset_times(scene, ls, points, reps, offsets):
    """Median walk ms per record offset, the offsets taking turns within every repetition."""
    pts = pilot_points(scene, points)
    x = mi.Point3f(*(mi.Float(pts[:, i].astype(np.float32)) for i in range(3)))
    smp, tree = mi.load_dict({"type": "independent"}), ls.tree
    records = {o: at_offset(np.array(tree.node_record), o) for o in offsets}
    times = {o: [] for o in offsets}
    for r in range(reps + 1):
        for o in offsets:
            tree.node_record = records[o]
            ls.begin_pass(0, r)
            smp.seed(dr.opaque(mi.UInt32, r), len(pts))
            dr.sync_thread()
            t0 = time.perf_counter()
            dr.eval(*ls.survivors(x, smp, mi.Bool(True)))
            dr.sync_thread()
            if r:
                times[o].append(time.perf_counter() - t0)
    return {str(o): 1000 * float(np.median(t)) for o, t in times.items()}


def pass_times(scene, lights, specs, passes, max_depth=5):
    """Median wall time of one path-traced pass (emitters hidden) per sampler spec, round robin."""
    runs = {}
    for name, opts in specs:
        ls = samplers.make(name, lights, scene=scene, **opts)
        integ = mi.load_dict({"type": "slc_path", "max_depth": max_depth, "light_sampler": name,
                              "hide_emitters": True})
        integ.prepare(scene, light_sampler=ls, lights=lights)
        runs[name + ":" + ",".join(f"{k}={v}" for k, v in opts.items())] = (integ, [])
    for r in range(passes + 2):  # the first two compile
        for integ, ts in runs.values():
            t0 = time.perf_counter()
            integ.begin_pass(0, r)
            dr.eval(mi.render(scene, integrator=integ, spp=1, seed=pass_seed(0, r)))
            dr.sync_thread()
            ts.append(time.perf_counter() - t0)
    return {k: 1000 * float(np.median(ts[2:])) for k, (_, ts) in runs.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,street", help="built-in scenes, comma-separated")
    ap.add_argument("--xi", default="poisson,hierarchical,independent",
                    help=f"xi modes of the slc sampler, comma-separated, of {', '.join(XI_MODES)}")
    ap.add_argument("--points", type=int, default=16384, help="camera first hits (about)")
    ap.add_argument("--reps", type=int, default=7, help="timed walks per mode (median)")
    ap.add_argument("--res", default="160x90", help="film size: the camera's aspect, and the passes' size")
    ap.add_argument("--passes", type=int, default=0,
                    help="also time this many path-traced passes (depth 5) of uniform and of each mode, round robin")
    ap.add_argument("--offsets", default="",
                    help="also time the default walk with its node records at these byte offsets from a 64-byte "
                         "boundary, comma-separated (for example 0,16,32,48)")
    ap.add_argument("--splits", default="cost", help="tree splits to walk, comma-separated, of cost, morton "
                    "(default: cost, what trees of up to 2^15 lights use)")
    ap.add_argument("--out", default="benchmarks/results/slc_walk.json")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    rows = []
    for name in a.scenes.split(","):
        scene = scenes.load(name, res)
        lights = LightSet(scene)
        limit = sphere_tree.COST_SPLIT_LIGHTS
        for split in a.splits.split(","):
            sphere_tree.COST_SPLIT_LIGHTS = {"cost": limit, "morton": 0}[split]
            for xi in a.xi.split(","):
                ls = samplers.make("slc", lights, scene=scene, xi=xi)
                row = {"scene": name, "lights": lights.num_lights, "xi": xi, "split": split,
                       **measure(scene, ls, a.points, a.reps)}
                print(f"{name:13s} {xi:13s} {split:6s} {row['walk_ms']:8.2f} ms  {row['ns_per_node']:6.1f} ns/node"
                      f"  nodes {row['nodes_mean']:6.1f} (p95 {row['nodes_p95']:.0f})  surv {row['survivors_mean']:.2f}",
                      flush=True)
                rows.append(row)
        sphere_tree.COST_SPLIT_LIGHTS = limit
        if a.offsets:
            ms = offset_times(scene, samplers.make("slc", lights, scene=scene), a.points, a.reps,
                              [int(o) for o in a.offsets.split(",")])
            print(f"{name:13s} walk ms by record offset: " + ", ".join(f"{k} B {v:.1f}" for k, v in ms.items()),
                  flush=True)
            rows.append({"scene": name, "walk_ms_by_record_offset": ms})
        if a.passes:
            specs = [("uniform", {})] + [("slc", {"xi": xi}) for xi in a.xi.split(",")]
            ms = pass_times(scene, lights, specs, a.passes)
            print(f"{name:13s} pass ms: " + ", ".join(f"{k} {v:.0f}" for k, v in ms.items()), flush=True)
            rows.append({"scene": name, "pass_ms": ms, "res": list(res)})
        fileio.write_json(a.out, {"points": a.points, "reps": a.reps, "variant": mi.variant(),
                                  "threads": dr.thread_count(), "rows": rows})


if __name__ == "__main__":
    main()
