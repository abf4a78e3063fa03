"""Where a VPL frame's time goes: every stage of none / slc (default settings), and light culling
split into its parts (light set-up, bins' bounds, coarse lists, lists), without the exact sum (no RMSE: see
vpl_table.py for the errors).

Per scene: one warm-up frame per row, then --frames frames, rows round-robin, so that a change of
machine load hits every row alike; then the culling parts of slc's last frame's data, timed
--frames times, with slc's shading timed beside them as the yardstick of the machine's speed.

    .venv/bin/python benchmarks/vpl_stages.py --res 1920x1152 --out benchmarks/results/vpl_stages.json
"""
import argparse
import os
import time

import numpy as np

from slc import fileio
from slc.values import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import gbuffer, interleave, pipeline, shade, tiles


def _timed(f):
    dr.sync_thread()
    t = time.perf_counter()
    out = f()
    dr.sync_thread()
    return out, 1e3 * (time.perf_counter() - t)


def culling_parts(r, frames):
    """Median ms of the light set-up (subsets, ranges, upload; xi is one of its parts), bounds,
    coarse lists (every level above the tiles), lists and slc's shading on one frame's data: the
    culling stage is the set-up, the bounds and the list levels."""
    s, il = r.s, r.il
    gb = gbuffer.render_gbuffer(r.scene)
    v = r.vpls(r.spot, gb, 0)
    pos, mask, nrm = interleave.reorder_all((gb.position, gb.mask, gb.normal), il)
    dr.eval(pos, nrm, mask)  # as in the frame: the reorder is its own stage, not part of the bounds

    def light_setup():
        return pipeline.frame_lights(v, il, s, "slc", 0)
    start, count, lights = light_setup()
    bins = r.tile_bins
    levels = [bins]  # finest first
    while levels[-1].coarse is not None:
        levels.append(levels[-1].coarse)
    ms = {k: [] for k in ("light_setup", "xi", "bounds", "coarse_lists", "lists", "shading")}
    for _ in range(frames + 1):  # the first: warm-up
        ms["light_setup"].append(_timed(light_setup)[1])
        ms["xi"].append(_timed(lambda: pipeline.frame_xi(v, s, 1))[1])
        ms["bounds"].append(_timed(lambda: tiles.bounds(bins, pos, mask))[1])
        lists, coarse_ms = None, 0.0
        for b in reversed(levels):  # as tiles.cull, one level at a time
            cand = tiles.every_light(b, start, count) if b.coarse is None else tiles.candidates(b, lists)
            lists, t = _timed(lambda: tiles._lists(b, lights, cand, tiles.most_candidates(count)))
            coarse_ms += t if b is not bins else 0.0
        ms["coarse_lists"].append(coarse_ms)
        ms["lists"].append(t)
        ms["shading"].append(_timed(lambda: shade.shade(pos, nrm, mask, bins.pixel_bin, lists, lights, float(il.phases),
                                                        r.min_distance_value))[1])
    return {k: float(np.median(x[1:])) for k, x in ms.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room,vpl-house")
    ap.add_argument("--res", type=resolution, default=(1920, 1152))
    ap.add_argument("--vpls", type=int, default=65536)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/vpl_stages.json")
    a = ap.parse_args()
    result = {"width": a.res[0], "height": a.res[1], "vpls_requested": a.vpls, "threads": dr.thread_count(),
              "variant": mi.variant(), "frames": a.frames, "load_average_start": os.getloadavg(), "scenes": []}
    for name in a.scenes.split(","):
        scene = load(name, a.res)
        rows = {m: pipeline.Renderer(scene, pipeline.Settings(vpls=a.vpls, method=m)) for m in ("none", "slc")}
        times = {m: [] for m in rows}
        for k in range(a.frames + 1):  # k = 0: warm-up
            for m, r in rows.items():
                f = r.frame(index=k)
                if k:
                    times[m].append(f.timings_ms)
        stages = {m: {s: float(np.median([t[s] for t in ts])) for s in ts[0]} for m, ts in times.items()}
        entry = {"scene": name, "stages_ms": stages, "culling_parts_ms": culling_parts(rows["slc"], a.frames),
                 "total_none_over_slc": stages["none"]["total"] / stages["slc"]["total"],
                 "shading_none_over_slc": stages["none"]["shading"] / stages["slc"]["shading"]}
        print(name, {m: {s: round(v, 1) for s, v in st.items()} for m, st in stages.items()},
              {k: round(v, 1) for k, v in entry["culling_parts_ms"].items()}, flush=True)
        result["scenes"].append(entry)
        result["load_average_end"] = os.getloadavg()
        fileio.write_json(a.out, result)


if __name__ == "__main__":
    main()
