"""The talk's VPL results table: shading time and RMSE of none / slc / clamp, and equal-time images.

For each VPL count: the exact VPL sum (every VPL, no culling, no interleaving) is the reference;
each method renders a warm-up frame (JIT compilation) and then --frames timed frames with new xi;
the JSON holds median stage timings, RMSE of the final image (mean over frames) and lights per pixel,
and the ratios the talk reports. clamp's range is calibrated so that it shades as many lights per
pixel as slc (equal work); its measured shading time is in the JSON next to slc's. A tolerance
sweep at the largest count shows the speed / error trade-off of epsilon_max for both xi modes.

    .venv/bin/python benchmarks/vpl_table.py --res 1920x1152 --out benchmarks/results/vpl_table.json
"""
import argparse
import sys
import time
from dataclasses import replace

from slc import experiments, io
from slc.args import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import pipeline


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="vpl-room")
    ap.add_argument("--res", type=resolution, default=(1920, 1152))
    ap.add_argument("--vpls", default="1024,4096,16384,65536")
    ap.add_argument("--frames", type=int, default=3, help="timed frames per method (new xi each)")
    ap.add_argument("--tolerance", type=float, default=0.0005)
    ap.add_argument("--sweep", default="0.002,0.0002,0.0001", help="extra tolerances at the largest count")
    ap.add_argument("--out", default="benchmarks/results/vpl_table.json")
    ap.add_argument("--images", default="out/vpl-images",
                    help="PNG directory for benchmarks/vpl_figures.py ('' for none)")
    a = ap.parse_args()
    scene = load(a.scene, a.res)
    counts = [int(x) for x in a.vpls.split(",")]
    result = {"scene": a.scene, "width": a.res[0], "height": a.res[1], "tolerance": a.tolerance,
              "threads": dr.thread_count(), "variant": mi.variant(), "frames": a.frames, "counts": []}
    for n in counts:
        base = pipeline.Settings(vpls=n, tolerance=a.tolerance)
        r = pipeline.Renderer(scene, base)
        t = time.perf_counter()
        ref_indirect, ref_final = r.exact()
        entry = {"vpls_requested": n, "reference_seconds": time.perf_counter() - t, "methods": {}}
        print(f"{n} VPLs: reference {entry['reference_seconds']:.1f} s", file=sys.stderr, flush=True)
        imgs = {"reference": ref_final}
        runs = {label: (pipeline.Renderer(scene, replace(base, xi=xi)), method)
                for label, (method, xi) in experiments.VPL_METHODS.items()}
        for label, (first, m) in experiments.vpl_frames(runs, a.frames, ref_final, base.exposure).items():
            entry["methods"][label] = m
            imgs[label] = first
            print(f"  {label:15s} shading {m['timings_ms']['shading']:8.1f} ms  total {m['timings_ms']['total']:8.1f} ms"
                  f"  rmse {m['rmse']:.5f}  lights/px {m['lights_per_pixel']:.1f}", file=sys.stderr, flush=True)
        M = entry["methods"]
        entry["ratios"] = {
            "shading_none_over_slc": M["none"]["timings_ms"]["shading"] / M["slc"]["timings_ms"]["shading"],
            "rmse_slc_over_none": M["slc"]["rmse"] / M["none"]["rmse"],
            "rmse_slc_dithered_over_none": M["slc_dithered"]["rmse"] / M["none"]["rmse"],
            "rmse_clamp_over_slc": M["clamp"]["rmse"] / M["slc"]["rmse"],
            "rmse_clamp_over_slc_dithered": M["clamp"]["rmse"] / M["slc_dithered"]["rmse"],
            "shading_clamp_over_slc": M["clamp"]["timings_ms"]["shading"] / M["slc"]["timings_ms"]["shading"],
        }
        tols = [float(x) for x in a.sweep.split(",") if x]
        if n == counts[-1] and tols:
            sweep = []
            runs = {(tol, xi): (pipeline.Renderer(scene, replace(base, tolerance=tol, xi=xi)), "slc")
                    for tol in tols for xi in pipeline.XI}
            runs["none"] = (pipeline.Renderer(scene, base), "none")  # same-load timing baseline
            measured = experiments.vpl_frames(runs, a.frames, ref_final, base.exposure)
            none_ms = measured.pop("none")[1]["timings_ms"]["shading"]
            for (tol, xi), (_, m) in measured.items():
                sweep.append({"tolerance": tol, "xi": xi, **m,
                              "shading_none_over_slc": none_ms / m["timings_ms"]["shading"],
                              "rmse_slc_over_none": m["rmse"] / M["none"]["rmse"]})
                print(f"  tol {tol} {xi}: shading {m['timings_ms']['shading']:.1f} ms rmse {m['rmse']:.5f}",
                      file=sys.stderr, flush=True)
            entry["tolerance_sweep"] = sweep
        result["counts"].append(entry)
        if a.images:
            d = a.images
            io.write_png(f"{d}/final_{n}_reference.png", imgs["reference"])
            for label in experiments.VPL_METHODS:
                io.write_png(f"{d}/final_{n}_{label}.png", imgs[label].final)
                if n == counts[-1]:
                    io.write_png(f"{d}/indirect_raw_{n}_{label}.png", imgs[label].raw)
                    io.write_png(f"{d}/indirect_filtered_{n}_{label}.png", imgs[label].filtered)
        io.write_json(a.out, result)  # after every count: a partial table survives an interruption
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
