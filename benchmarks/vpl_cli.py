"""Wall time of ``slc vpl`` as a user runs it: the default run (no exact sum), then ``--reference``
with an empty cache (computes the exact VPL sum), the other methods with ``--reference`` (read it
from the cache) and ``--compare``. Each is its own process, so the times include start-up, scene
set-up, the JIT's warm-up frame and writing the images.

    .venv/bin/python benchmarks/vpl_cli.py --res 1920x1152 --vpls 65536 --out benchmarks/results/vpl_cli.json
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from slc import fileio

RUNS = (("default", ["--method", "slc"]), ("reference_cold", ["--method", "slc", "--reference"]),
        ("reference_none_cached", ["--method", "none", "--reference"]),
        ("reference_clamp_cached", ["--method", "clamp", "--reference"]), ("compare_cached", ["--compare"]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="vpl-room")
    ap.add_argument("--res", default="1920x1152")
    ap.add_argument("--vpls", default="65536")
    ap.add_argument("--out", default="benchmarks/results/vpl_cli.json")
    a = ap.parse_args()
    slc = os.path.join(os.path.dirname(sys.executable), "slc")
    result = {"scene": a.scene, "res": a.res, "vpls": int(a.vpls), "cpus": os.cpu_count(), "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in RUNS:
            out = os.path.join(tmp, name)
            cmd = [slc, "vpl", a.scene, "--vpls", a.vpls, "--res", a.res, "--out", out, "--quiet",
                   "--cache", os.path.join(tmp, "cache"), *extra]
            load = os.getloadavg()[0]
            t = time.perf_counter()
            subprocess.run(cmd, check=True)
            wall = time.perf_counter() - t
            with open(os.path.join(out, "compare.json" if "--compare" in extra else "vpl.json")) as f:
                info = json.load(f)
            per = info["methods"] if "--compare" in extra else {info["method"]: info}
            result["runs"][name] = {
                "argv": cmd[1:], "wall_seconds": wall, "load_average_1min_before": load,
                "frame_ms": {m: x["timings_ms"]["total"] for m, x in per.items()},
                "rmse": {m: x["rmse"] for m, x in per.items()},
                "reference_cached": next(iter(per.values()))["reference_cached"],
                "reference_seconds": next(iter(per.values()))["reference_seconds"]}
            print(f"{name:24s} {wall:7.1f} s  (load {load:.1f})", file=sys.stderr, flush=True)
    fileio.write_json(a.out, result)
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
