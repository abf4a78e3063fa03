"""Scale: build time, peak memory and pass time of uniform, bvh and slc as the light count grows.

The scene is ``room`` (scenes/builtin.py) with N random small ceiling triangles. Every (sampler, N)
runs in a process of its own, so that its peak RSS (``ru_maxrss``) is its own: scene, LightSet,
sampler construction (timed; ``build_seconds`` is the tree build alone, from the sampler's stats), then ``--passes`` passes of ``--spp`` samples each (the first two compile
and are left out of the median ms per pass; ``cpu_ms_per_pass`` is the process's CPU time per
pass, all threads, which a shared machine's load inflates less than the wall time). The sampler's memory is its peak RSS above the
uniform run's at the same N (uniform keeps no per-light state beyond the LightSet).
Samplers of one N run back to back, so compare ratios within one N of one run.

``--tree-build``: instead, the sphere tree build alone at each N, on the inputs slc's sampler gives
it (live lights' centres, bounding radii, normal cones; 1 set), in the ``room`` and in
``zoo-scale-3`` (10^6 lights): CPU seconds of ``--repeats`` builds (a shared machine's load inflates
wall time more) and the build's peak numpy memory above what it keeps (tracemalloc), for each of
``--splits``.

    python benchmarks/slc_scale.py --lights 10000,100000,1000000 --samplers uniform bvh slc slc:sets=16 \
        --out benchmarks/results/slc_scale.json
    python benchmarks/slc_scale.py --tree-build --lights 1000000 --out benchmarks/results/slc_tree_build.json
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import time

SAMPLERS = ("uniform", "bvh", "slc")


def worker(spec, n, res, depth, spp, passes, seed):
    """One (sampler spec ``name[:opt=val,...]``, N) in this process -> a JSON line on stdout."""
    import numpy as np

    from slc import integrators  # noqa: F401
    from slc import samplers
    from slc.backend import dr, mi
    from slc.lights import LightSet
    from slc.render import pass_seed
    from slc.scenes.builtin import room

    scene = mi.load_dict(room(n, res=res, seed=seed))
    lights = LightSet(scene)
    t0 = time.perf_counter()
    sampler, _, opts = spec.partition(":")
    options = {k: int(v) if v.isdigit() else v for k, v in (o.split("=") for o in opts.split(",") if o)}
    ls = samplers.make(sampler, lights, scene=scene, **options)
    dr.sync_thread()
    build = time.perf_counter() - t0
    integ = mi.load_dict({"type": "slc_path", "max_depth": depth, "light_sampler": sampler, "hide_emitters": True})
    integ.prepare(scene, light_sampler=ls, lights=lights)
    ms, cpu = [], []
    for r in range(passes + 2):
        t0, c0 = time.perf_counter(), time.process_time()
        integ.begin_pass(0, r)
        dr.eval(mi.render(scene, integrator=integ, spp=spp, seed=pass_seed(0, r)))
        dr.sync_thread()
        ms.append(1000 * (time.perf_counter() - t0))
        cpu.append(1000 * (time.process_time() - c0))
    stats = ls.stats()
    return {"sampler": spec, "lights": lights.num_lights, "sampler_seconds": build,
            "build_seconds": stats.get("tree_build_seconds", stats.get("build_seconds", 0.0)),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "ms_per_pass": float(np.median(ms[2:])), "cpu_ms_per_pass": float(np.median(cpu[2:])), "pass_ms": ms}


def tree_build(name, scene, lights, repeats, split):
    """CPU seconds of ``repeats`` sphere tree builds over ``lights`` (a LightSet) as ``SLCSampler``
    builds it (its auto-tolerance ranges; ``split``: auto as the sampler chooses, or cost or morton
    whatever the light count), and the build's transient numpy memory."""
    import tracemalloc

    import numpy as np

    from slc import sphere_tree
    from slc.light_bounds import light_bounds
    from slc.samplers.slc import calibrated_ranges, pilot_points
    from slc.sphere_tree import SphereTree

    cones = light_bounds(lights)
    live = np.nonzero(lights.np_intensity > 0)[0].astype(np.uint32)
    args = (lights.np_center, live)
    kw = {"radii": lights.np_radius, "normals": cones.axis, "cone_angles": cones.theta_o,
          "ranges": calibrated_ranges(lights, "auto", pilot=pilot_points(scene), bounds=cones)[1]}
    limit = sphere_tree.COST_SPLIT_LIGHTS
    sphere_tree.COST_SPLIT_LIGHTS = {"auto": limit, "cost": 1 << 62, "morton": 0}[split]
    cpu = []
    for _ in range(repeats):
        t = time.process_time()
        SphereTree(*args, **kw)
        cpu.append(time.process_time() - t)
    tracemalloc.start()
    tree = SphereTree(*args, **kw)
    kept, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del tree
    sphere_tree.COST_SPLIT_LIGHTS = limit
    return {"scene": name, "lights": len(live), "split": split, "cpu_seconds": [round(c, 3) for c in cpu],
            "cpu_seconds_best": round(min(cpu), 3), "cpu_seconds_median": round(float(np.median(cpu)), 3),
            "numpy_peak_mb": round(peak / 2 ** 20, 1), "numpy_kept_mb": round(kept / 2 ** 20, 1),
            "load_average": os.getloadavg()[0]}


def tree_builds(counts, res, seed, repeats, out, splits):
    from slc import scenes
    from slc.backend import mi
    from slc.lights import LightSet
    from slc.scenes.builtin import room

    rows = []
    for name, load in [*((f"room-{n}", lambda n=n: mi.load_dict(room(n, res=res, seed=seed))) for n in counts),
                       ("zoo-scale-3", lambda: scenes.load("zoo-scale-3", res))]:
        scene = load()
        for split in splits:
            row = tree_build(name, scene, LightSet(scene), repeats, split)
            rows.append(row)
            print(f"{name:14s} {row['lights']:9d} lights  {split:6s} build CPU s {row['cpu_seconds']}  "
                  f"numpy peak {row['numpy_peak_mb']:.0f} MB (keeps {row['numpy_kept_mb']:.0f})", flush=True)
    with open(out, "w") as f:
        json.dump({"res": list(res), "seed": seed, "repeats": repeats, "rows": rows}, f, indent=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lights", default="10000,100000,1000000", help="light counts N, comma-separated")
    ap.add_argument("--samplers", nargs="+", default=list(SAMPLERS), help="sampler specs name[:opt=val,...]")
    ap.add_argument("--res", default="160x90")
    ap.add_argument("--max-depth", type=int, default=2)
    ap.add_argument("--spp", type=int, default=1, help="samples per pixel of one pass")
    ap.add_argument("--passes", type=int, default=32, help="timed passes (after two that compile)")
    ap.add_argument("--seed", type=int, default=3, help="the room's seed")
    ap.add_argument("--out", default="benchmarks/results/slc_scale.json")
    ap.add_argument("--tree-build", action="store_true", help="time the sphere tree build alone (module docstring)")
    ap.add_argument("--repeats", type=int, default=5, help="--tree-build: builds per scene")
    ap.add_argument("--splits", default="auto", help="--tree-build: the tree's splits, comma-separated, of auto "
                    "(the sampler's: cost up to 2^15 lights, morton above), cost and morton (default: %(default)s)")
    ap.add_argument("--worker", nargs=2, metavar=("SAMPLER", "N"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    if not a.worker:  # before the runs, not after them
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    if a.tree_build:
        tree_builds([int(n) for n in a.lights.split(",")], res, a.seed, a.repeats, a.out, a.splits.split(","))
        return
    if a.worker:
        row = worker(a.worker[0], int(a.worker[1]), res, a.max_depth, a.spp, a.passes, a.seed)
        print("ROW " + json.dumps(row), flush=True)
        return
    rows = []
    print(f"{'N':>9s} {'sampler':12s} {'build s':>8s} {'RSS MB':>8s} {'above uniform':>14s} {'ms/pass':>8s} {'cpu ms':>8s}")
    for n in map(int, a.lights.split(",")):
        base = None
        for s in a.samplers:
            cmd = [sys.executable, __file__, "--worker", s, str(n), "--res", a.res, "--max-depth", str(a.max_depth),
                   "--spp", str(a.spp), "--passes", str(a.passes), "--seed", str(a.seed)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            lines = [ln for ln in out.stdout.splitlines() if ln.startswith("ROW ")]
            if out.returncode or not lines:
                print(f"{n:9d} {s:12s} failed (exit {out.returncode}): {out.stderr.strip()[-300:]}", flush=True)
                rows.append({"sampler": s, "requested_lights": n, "error": out.stderr.strip()[-2000:]})
                continue
            row = json.loads(lines[-1][4:])
            if s == "uniform":  # the memory baseline: keep it first
                base = row["peak_rss_mb"]
            if base is not None:
                row["rss_above_uniform_mb"] = row["peak_rss_mb"] - base
                row["bytes_per_light_above_uniform"] = 2 ** 20 * row["rss_above_uniform_mb"] / row["lights"]
            rows.append(dict(row, requested_lights=n))
            above = f"{row['rss_above_uniform_mb']:8.0f} MB" if "rss_above_uniform_mb" in row else ""
            print(f"{row['lights']:9d} {s:12s} {row['build_seconds']:8.2f} {row['peak_rss_mb']:8.0f} {above:>14s} "
                  f"{row['ms_per_pass']:8.1f} {row['cpu_ms_per_pass']:8.1f}", flush=True)
            with open(a.out, "w") as f:
                json.dump({"res": list(res), "max_depth": a.max_depth, "spp": a.spp, "passes": a.passes,
                           "scene": "room", "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
