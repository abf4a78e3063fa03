"""How often ``auto``'s pilot picks well: its choice repeated on the scenes of a zoo run.

One zoo run (``scene_zoo.py``) shows one draw of each scene's pilot, a random choice. This runs the
pilot of ``slc render --time T`` again, ``--repeats`` times per scene (seeds 1, 2, ...) and per
setting of the pilot (``CAP:SHARE``: ``render.MAX_PILOT_PASSES``, the most pilot passes of one
candidate, and ``render.PILOT_SHARE``, the share of T its passes may waste), and scores each choice
with the zoo run's round robin figures (``scene_zoo.measure_auto``: the pilot's own cost counted):
auto's rmse@1s ÷ the best of all candidates on that scene. The settings alternate within a repeat,
so a change in the machine's load hits them alike.

    python benchmarks/auto_pilot.py --zoo benchmarks/results/scene_zoo.json --settings 16:0.05 64:0.1 --repeats 2
"""
import argparse
import importlib.util
import json
import os
import sys

import numpy as np
from tqdm import tqdm

from slc import fileio, render
from slc.errors import InputError

_here = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location("scene_zoo", os.path.join(_here, "scene_zoo.py"))
zoo_run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(zoo_run)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--zoo", required=True, help="a scene_zoo.py JSON: its scenes and round-robin figures")
    ap.add_argument("--scenes", nargs="+", default=None, help="a subset of its scenes (default: all)")
    ap.add_argument("--settings", nargs="+", default=[f"{render.MAX_PILOT_PASSES}:{render.PILOT_SHARE}"],
                    help="pilot settings CAP:SHARE, each measured: most pilot passes per candidate and the "
                         "share of the budget its passes may waste (default: %(default)s)")
    ap.add_argument("--repeats", type=int, default=2, help="pilots per scene and setting (default: %(default)s)")
    ap.add_argument("--auto-seconds", type=float, default=None,
                    help="the --time budget the pilot plans for (default: the zoo run's)")
    ap.add_argument("--out", required=True, help="JSON path")
    a = ap.parse_args(argv)
    try:
        with open(a.zoo) as f:
            zoo = json.load(f)
        rows = {r["scene"]: r for r in zoo["scenes"]}
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"cannot read the zoo run {a.zoo}: {e}") from None
    try:
        settings = {s: (int(s.split(":")[0]), float(s.split(":")[1])) for s in a.settings}
    except (ValueError, IndexError):
        raise InputError(f"--settings must be CAP:SHARE pairs, got {' '.join(a.settings)}") from None
    if a.repeats < 1 or any(c < render.MIN_PILOT_PASSES or not 0 < f < 0.5 for c, f in settings.values()):
        raise InputError(f"--repeats must be >= 1, every cap >= {render.MIN_PILOT_PASSES} and every share in (0, 0.5)")
    names = a.scenes or list(rows)
    if any(n not in rows for n in names):
        raise InputError(f"scenes not in {a.zoo}: {', '.join(n for n in names if n not in rows)}")
    fileio.check_writable(a.out)
    seconds, res = a.auto_seconds or zoo["auto_seconds"], tuple(zoo["res"])
    out = {"zoo": a.zoo, "auto_seconds": seconds, "res": list(res), "settings": list(settings), "repeats": a.repeats, "scenes": []}
    for name in tqdm(names, desc="scenes", unit="scene"):
        row = rows[name]
        by = {r["sampler"]: r for r in row["results"] if r["sampler"] != "auto"}
        best = min(r["rmse_at_1s"] for r in by.values())
        runs = {s: [] for s in settings}
        for rep in range(a.repeats):
            for s in (list(settings) if rep % 2 == 0 else list(settings)[::-1]):
                render.MAX_PILOT_PASSES, render.PILOT_SHARE = settings[s]
                got = zoo_run.measure_auto(name, row["max_depth"], res, seconds, by, seed=1 + rep)
                runs[s].append({"chosen": got["chosen"], "vs_best": got["rmse_at_1s"] / best,
                                "pilot_seconds": got["pilot_seconds"], "pilot_share": got["pilot_share"],
                                "passes": {n: m["passes"] for n, m in got["pilot"].items()}})
        out["scenes"].append({"scene": name, "runs": runs})
        fileio.write_json(a.out, out)
        tqdm.write(f"{name}: " + "  ".join(f"{c}: " + ", ".join(f"{r['vs_best']:.2f} ({r['chosen']})" for r in v)
                                           for c, v in runs.items()))
    summary = {}
    for c in settings:
        v = np.array([r["vs_best"] for s in out["scenes"] for r in s["runs"][c]])
        t = np.array([r["pilot_seconds"] for s in out["scenes"] for r in s["runs"][c]])
        summary[c] = {"median_vs_best": float(np.median(v)), "worst_vs_best": float(v.max()),
                      "mean_vs_best": float(v.mean()), "above_1.1": int((v > 1.1).sum()), "choices": int(v.size),
                      "median_pilot_seconds": float(np.median(t))}
        print(f"{c}: auto ÷ best of all median {summary[c]['median_vs_best']:.3f}, mean {summary[c]['mean_vs_best']:.3f}, "
              f"worst {summary[c]['worst_vs_best']:.2f}, {summary[c]['above_1.1']} of {v.size} above 1.1; "
              f"pilot {summary[c]['median_pilot_seconds']:.1f} s on the median scene")
    out["summary"] = summary
    fileio.write_json(a.out, out)


if __name__ == "__main__":
    try:
        main()
    except InputError as e:
        sys.stderr.write(f"auto_pilot: {e}\n")
        sys.exit(2)
