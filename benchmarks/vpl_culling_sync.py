"""What the culling stage saves by not reading list sizes back to the host: slc frames with the
current ``tiles._lists`` (index arrays sized from the largest subset) against the same lists
preceded by the read-back that the earlier version sized its arrays with (one sum kernel and a
host sync per pyramid level), frames interleaved in one process so that machine load hits both.

    .venv/bin/python benchmarks/vpl_culling_sync.py --out benchmarks/results/vpl_culling_sync.json
"""
import argparse
import os

import numpy as np

from slc import fileio
from slc.values import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import pipeline, tiles

LISTS = tiles._lists


def read_back_lists(bins, lights, cand, most):
    """``tiles._lists`` after reading the level's padded candidate total back to the host."""
    count = dr.select(bins.lo.x <= bins.hi.x, cand.count, 0)
    int(dr.sum((count + (tiles.STEP - 1)) // tiles.STEP * tiles.STEP)[0])
    return LISTS(bins, lights, cand, most)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room,vpl-house")
    ap.add_argument("--res", type=resolution, default=(1920, 1152))
    ap.add_argument("--vpls", type=int, default=65536)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--out", default="benchmarks/results/vpl_culling_sync.json")
    a = ap.parse_args()
    out = {"width": a.res[0], "height": a.res[1], "vpls_requested": a.vpls, "frames": a.frames,
           "threads": dr.thread_count(), "variant": mi.variant(), "load_average_start": os.getloadavg(), "scenes": []}
    variants = {"read_back": read_back_lists, "no_read_back": LISTS}
    for name in a.scenes.split(","):
        r = pipeline.Renderer(load(name, a.res), pipeline.Settings(vpls=a.vpls))
        ms, finals = {k: [] for k in variants}, {}
        for k in range(a.frames + 1):  # k = 0: warm-up
            for label, f in variants.items():
                tiles._lists = f
                frame = r.frame(index=k)
                finals[label] = frame.final
                if k:
                    ms[label].append(frame.timings_ms)
        tiles._lists = LISTS
        med = {label: {s: float(np.median([m[s] for m in v])) for s in v[0]} for label, v in ms.items()}
        entry = {"scene": name, "stages_ms": med, "same_image": bool(np.array_equal(*finals.values())),
                 "culling_saved_ms": med["read_back"]["culling"] - med["no_read_back"]["culling"]}
        print(name, {label: round(m["culling"], 1) for label, m in med.items()}, "same image", entry["same_image"])
        out["scenes"].append(entry)
    out["load_average_end"] = os.getloadavg()
    fileio.write_json(a.out, out)


if __name__ == "__main__":
    main()
