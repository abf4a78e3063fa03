"""What each scene of the zoo costs: load seconds, light count and the time of a uniform pass.

For every ``zoo-<kind>-<seed>`` of ``--seeds`` (and ``zoo-scale-<s>`` for ``--scale-seeds``, by
default all four of its light counts 10^3..10^6): the seconds to build the scene dict, load it
with ``mi.load_dict`` and extract its ``LightSet`` (``session.Job``), then 6 passes of the
``uniform`` sampler at 160 x 90, max depth 3, 1 spp each; the figure is the median of passes
2..6 (the first compiles), also as a ratio to the pass of the built-in ``tiny`` (a 1 m box, 48
lights: the renderer's fixed cost at this size) measured right after it: a shared machine's load
moves every pass time, the ratio moves less. Each scene is
released before the next is loaded: Dr.Jit's virtual calls span every live emitter, shape and
BSDF instance. The budget is < 10 s to load and < 100 ms a pass.

    .venv/bin/python benchmarks/zoo_costs.py --seeds 0 1 --out benchmarks/results/zoo_costs.json
    .venv/bin/python benchmarks/zoo_costs.py --names zoo-garage-0 zoo-garage-1 --out benchmarks/results/zoo_costs_garage.json
"""
import argparse
import gc
import json
import os
import platform
import statistics
import time

from slc import session
from slc.scenes import zoo

RES, MAX_DEPTH, PASSES = (160, 90), 3, 6


def measure(name):
    t = time.perf_counter()
    job = session.Job(session.JobConfig(name, res=RES, max_depth=MAX_DEPTH))
    load = time.perf_counter() - t
    acc, _ = job.render("uniform", spp=PASSES, progress=False)
    ms = [1000 * s for s in acc.pass_seconds]
    return {"name": name, **job.lights.summary(), "load_seconds": round(load, 3),
            "first_pass_ms": round(ms[0], 1), "pass_ms": [round(m, 1) for m in ms[1:]],
            "pass_ms_median": round(statistics.median(ms[1:]), 1),
            "mean_rgb": [float(v) for v in acc.mean().reshape(-1, acc.mean().shape[-1]).mean(axis=0)[:3]]}


def table(out):
    """The cost table of docs/zoo.md."""
    lines = ["| scene | lights | load s | uniform pass ms | `tiny` right after, ms | ratio |",
             "|---|---:|---:|---:|---:|---:|"]
    for r in out["scenes"]:
        lines.append(f"| `{r['name']}` | {r['lights']:,} | {r['load_seconds']:.2f} | {r['pass_ms_median']:.0f} | "
                     f"{r['tiny_pass_ms']:.0f} | {r['pass_vs_tiny']:.2f} |")
    return "\n".join(lines) + f"\n\n{out['machine']}, load average {out['load_average']:.1f} at the end, {out['date']}.\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--scale-seeds", type=int, nargs="*", default=[0, 1, 2, 3],
                    help="seeds of zoo-scale (10^(3 + seed %% 4) lights)")
    ap.add_argument("--names", nargs="+", help="only these scenes (instead of --seeds and --scale-seeds)")
    ap.add_argument("--out", default="benchmarks/results/zoo_costs.json")
    args = ap.parse_args(argv)
    names = [n for n in zoo.names(args.seeds) if not n.startswith("zoo-scale-")]
    names += [f"zoo-scale-{s}" for s in args.scale_seeds]
    names = args.names or names
    rows = []
    for name in names:
        r = measure(name)
        gc.collect()  # a live scene's emitters, shapes and BSDFs would slow the next one's virtual calls
        r["tiny_pass_ms"] = measure("tiny")["pass_ms_median"]
        gc.collect()
        r["pass_vs_tiny"] = round(r["pass_ms_median"] / r["tiny_pass_ms"], 2)
        rows.append(r)
        print(f"{name:20s} {r['lights']:8d} lights  load {r['load_seconds']:6.2f} s  "
              f"pass {r['pass_ms_median']:6.1f} ms  (passes 2..{PASSES}: {r['pass_ms']}; tiny {r['tiny_pass_ms']})",
              flush=True)
    over = [r["name"] for r in rows if r["load_seconds"] >= 10 or r["pass_ms_median"] >= 100]
    out = {"res": list(RES), "max_depth": MAX_DEPTH, "passes": PASSES, "sampler": "uniform",
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "date": time.strftime("%Y-%m-%d %H:%M"), "load_average": os.getloadavg()[0],
           "over_budget": over, "scenes": rows}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    with open(os.path.splitext(args.out)[0] + ".md", "w") as f:
        f.write(table(out))
    print(f"over budget (load >= 10 s or pass >= 100 ms): {over or 'none'}; wrote {args.out}")


if __name__ == "__main__":
    main()
