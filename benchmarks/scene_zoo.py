"""Every light sampler on the scene collection (``slc.scenes.zoo``): the table defaults are chosen on.

Per scene, ``slc_equal_time.measure_scene`` measures auto's candidates round robin: uniform, power,
bvh, bvh-k (the light BVH with as many light samples per vertex as slc's k), slc and slc-cosine (slc
with ``--range-shape cosine``, measured by auto where some light is one-sided)
(rmse@1s = sqrt(variance of one pass x seconds per pass), no reference needed: every sampler is
unbiased). ``auto``'s pilot is then run as ``slc render --time T`` runs it (``render.choose`` with
T = --auto-seconds): it measures the candidates, keeps some of their passes in the image (weights w_t
fixed before each pass), and the rest of the budget renders its choice. With v_c and t_c each
sampler's variance of one pass and seconds per pass from the round robin, the image's variance is

    Var = sum over pilot passes in the image of w_t^2 v_c(t)  +  (1 - W)^2 v_chosen / M,

W = sum w_t, M = (T - P) / t_chosen the passes of the choice in the time the pilot leaves, P = sum over
candidates of (its pilot passes x its median pass time): the pilot's whole time, without the kernel
compilation that the round robin's warm-up passes leave out of the other samplers' figures too. Its
rmse@1s is sqrt(Var T); with no pilot pass in the image that is rmse@1s(chosen) / sqrt(1 - P / T).
Per scene every sampler's ratio to the best of uniform / power / bvh / bvh-k is printed, then the median and
the worst case over scenes.

    python benchmarks/scene_zoo.py                      # 2 seeds of every kind -> benchmarks/results/scene_zoo.json
    python benchmarks/scene_zoo.py --scenes zoo-office-0 street --seconds 2 --out out/zoo.json
"""
import argparse
import importlib.util
import os
import sys

import numpy as np
from tqdm import tqdm

from slc import fileio, render
from slc.backend import dr, mi
from slc.errors import InputError
from slc.experiments import Spec
from slc.scenes import zoo
from slc.samplers import auto as auto_candidates
from slc.session import Job
from slc.values import resolution

_here = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("slc_equal_time", os.path.join(_here, "slc_equal_time.py"))
equal_time = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(equal_time)

BASELINES = ("uniform", "power", "bvh", "bvh-k")
SAMPLERS = BASELINES + ("slc", "slc-cosine")  # auto's candidates (``samplers.auto.CANDIDATES``), by name
OUT = os.path.join("benchmarks", "results", "scene_zoo.json")


def measure_auto(scene: str, depth: int, res: tuple, seconds: float, rows: dict, seed: int = 0) -> dict:
    """``auto``'s choice for a ``seconds`` budget, as ``slc render --time --seed SEED`` makes it; its
    rmse@1s from its choice's round-robin figure and the share of the budget its pilot takes (the
    module docstring)."""
    job = Job(equal_time.experiments.job_config(scene, res, depth, seed=seed))
    integ = job.integrator("auto")
    with render.graceful_stop() as stop:
        render.choose(job.scene, integ, job.config.seed, 1, seconds, render.Accumulation(), False, stop)
    if stop["stop"]:
        raise KeyboardInterrupt
    stats = integ.light_sampler.stats()
    chosen, pilot = stats["chosen"], stats["pilot"]
    warm = sum(m["passes"] * m["pass_seconds"] for m in pilot.values())
    spent = sum((m["passes"] - m["passes_in_image"]) * m["pass_seconds"] for m in pilot.values())
    v = {n: rows[n]["pixel_variance"] for n in pilot}
    t_chosen = rows[chosen]["pass_ms"] / 1000
    main = max(seconds - warm, 0.01 * seconds) / t_chosen
    W = sum(m["image_weight"] for m in pilot.values())
    var = sum(m["image_weight_sq"] * v[n] for n, m in pilot.items()) + (1 - W) ** 2 * rows[chosen]["pixel_variance"] / main
    return {"sampler": "auto", "chosen": chosen, "pilot_seconds": stats["pilot_seconds"], "pilot_warm_seconds": warm,
            "pilot_share": spent / seconds, "pilot_image_weight": W,
            "pilot_passes_in_image": sum(m["passes_in_image"] for m in pilot.values()), "pilot": pilot,
            "rmse_at_1s": float(np.sqrt(var * seconds))}


def summarize(row: dict) -> dict:
    """Each sampler's rmse@1s over the best baseline's and over the best of all, for one scene."""
    r = {x["sampler"]: x["rmse_at_1s"] for x in row["results"]}
    best_base = min(r[b] for b in BASELINES)
    best_all = min(r[s] for s in SAMPLERS)
    return {"vs_best_baseline": {s: v / best_base for s, v in r.items()},
            "vs_best": {s: v / best_all for s, v in r.items()},
            "best_baseline": min(BASELINES, key=lambda b: r[b])}


def overall(rows: list) -> dict:
    """Median and worst case over scenes of every sampler's ratio to the best baseline (and auto's to
    the best of all)."""
    out = {}
    for s in SAMPLERS + ("auto",):
        v = np.array([row["summary"]["vs_best_baseline"][s] for row in rows])
        out[s] = {"median": float(np.median(v)), "worst": float(v.max()), "best": float(v.min())}
    a = np.array([row["summary"]["vs_best"]["auto"] for row in rows])
    out["auto"].update(median_vs_best=float(np.median(a)), worst_vs_best=float(a.max()))
    return out


def table(rows: list, summary: dict) -> str:
    head = ("| scene | lights | " + " | ".join(SAMPLERS)
            + " | auto (pick, pilot passes not in the image: share of the time) | auto ÷ best of all |")
    lines = [head, "|---|---:|" + "---:|" * (len(SAMPLERS) + 2),
             ]
    for row in rows:
        v, auto = row["summary"]["vs_best_baseline"], next(x for x in row["results"] if x["sampler"] == "auto")
        lines.append(f"| {row['scene']} | {row['lights']} | " + " | ".join(f"{v[s]:.2f}" for s in SAMPLERS)
                     + f" | {v['auto']:.2f} ({auto['chosen']}, {100 * auto['pilot_share']:.0f} %) "
                     f"| {row['summary']['vs_best']['auto']:.2f} |")
    for key in ("median", "worst"):
        lines.append(f"| **{key}** | | " + " | ".join(f"**{summary[s][key]:.2f}**" for s in SAMPLERS)
                     + f" | **{summary['auto'][key]:.2f}** | **{summary['auto'][key + '_vs_best']:.2f}** |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=None,
                    help="scenes, SCENE@DEPTH overrides --max-depth (default: every zoo kind with --seeds)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="zoo seeds (default: %(default)s)")
    ap.add_argument("--res", type=resolution, default=(160, 90), help="WxH (default: 160x90)")
    ap.add_argument("--max-depth", type=int, default=3, help="path vertices (default: %(default)s)")
    ap.add_argument("--seconds", type=float, default=4.0,
                    help="round-robin seconds per sampler and scene (default: %(default)s)")
    ap.add_argument("--passes", type=int, default=16, help="at least this many passes per sampler (default: %(default)s)")
    ap.add_argument("--auto-seconds", type=float, default=60.0,
                    help="the --time budget auto's pilot plans for (default: %(default)s)")
    ap.add_argument("--out", default=OUT, help="JSON path (default: %(default)s); the Markdown table goes beside it")
    a = ap.parse_args(argv)
    res = a.res
    if a.passes < 2 or a.seconds < 0 or a.auto_seconds <= 0:
        raise InputError("--passes must be >= 2, --seconds >= 0 and --auto-seconds > 0")
    todo = [equal_time.parse_scene(s, a.max_depth) for s in (a.scenes or zoo.names(tuple(a.seeds)))]
    for scene, _ in todo:
        equal_time.check_scene(scene)
    fileio.check_writable(a.out)
    specs = [Spec(s, *auto_candidates.resolve(s)) for s in SAMPLERS]  # each result named by its candidate
    head = {"res": list(res), "seconds_per_sampler": a.seconds, "min_passes": a.passes, "auto_seconds": a.auto_seconds,
            "hide_emitters": True, "variant": mi.variant(), "threads": dr.thread_count(), "samplers": list(SAMPLERS)}
    rows = []
    for scene, depth in tqdm(todo, desc="scenes", unit="scene"):
        row = equal_time.measure_scene(scene, depth, specs, res, a.seconds, a.passes, 0, progress=False)
        by = {r["sampler"]: r for r in row["results"]}
        row["results"].append(measure_auto(scene, depth, res, a.auto_seconds, by))
        row["summary"] = summarize(row)
        rows.append(row)
        fileio.write_json(a.out, {**head, "scenes": rows, "summary": overall(rows)})
        tqdm.write(table(rows[-1:], overall(rows[-1:])).split("\n")[2])
    summary = overall(rows)
    fileio.write_json(a.out, {**head, "scenes": rows, "summary": summary})
    md = table(rows, summary)
    fileio.write_bytes(os.path.splitext(a.out)[0] + ".md", (md + "\n").encode())
    print(md)


if __name__ == "__main__":
    try:
        main()
    except InputError as e:
        sys.stderr.write(f"scene_zoo: {e}\n")
        sys.exit(2)
