"""Start-up cost of the ``auto`` light sampler: wall time of ``samplers.make('auto', ...)`` per
scene (the pilot's camera rays, the tolerance, the variance proxies and the chosen sampler's
build), median of ``--reps`` after one warm-up, and what it chose; beside it the builds of the
``slc`` and ``bvh`` samplers alone (what ``auto`` no longer builds when it picks another). Compare
checkouts by running this with each one's sources, back to back.

    python benchmarks/slc_auto_setup.py --scenes building-5k,building-59k,room-5k,dim-room
"""
import argparse
import time

import numpy as np

from slc import integrators  # noqa: F401
from slc import fileio, samplers, scenes
from slc.backend import dr, mi
from slc.lights import LightSet


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="building-5k,building-59k,room-5k,dim-room", help="built-in scenes")
    ap.add_argument("--reps", type=int, default=3, help="timed constructions per scene (median)")
    ap.add_argument("--res", default="160x90", help="film size (the pilot's grid follows its aspect)")
    ap.add_argument("--out", default="benchmarks/results/slc_auto_setup.json")
    a = ap.parse_args()
    res = tuple(map(int, a.res.split("x")))
    rows = []
    for name in a.scenes.split(","):
        scene = scenes.load(name, res)
        lights = LightSet(scene)
        times = {"auto": [], "slc": [], "bvh": []}
        for r in range(a.reps + 1):
            for kind, ts in times.items():
                t0 = time.perf_counter()
                ls = samplers.make(kind, lights, scene=scene)
                dr.sync_thread()
                if r:
                    ts.append(time.perf_counter() - t0)
                if kind == "auto":
                    chosen = ls.stats()["chosen"]
        row = {"scene": name, "lights": lights.num_lights, "chosen": chosen,
               **{f"{k}_setup_s": float(np.median(v)) for k, v in times.items()}}
        print(f"{name:13s} auto {row['auto_setup_s']:7.3f} s -> {chosen}; slc {row['slc_setup_s']:.3f} s,"
              f" bvh {row['bvh_setup_s']:.3f} s", flush=True)
        rows.append(row)
        fileio.write_json(a.out, {"reps": a.reps, "variant": mi.variant(), "rows": rows})


if __name__ == "__main__":
    main()
