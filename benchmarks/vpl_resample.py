"""Does importance resampling of VPLs lower the error? Plain RSM VPLs against resampled ones.

At each VPL count N (an R x R RSM), the reference is the exact sum over the VPLs of the finer
2R x 2R RSM (every candidate the resampling draws from; a closer approximation of the one-bounce
indirect light than the R x R sum). Both ways make about the same number of VPLs: the plain R x R
RSM's lit texels, or as many drawn from the candidates by camera importance (``slc.vpl.resample``).
Every row of the VPL table (none, slc, slc with dithered xi) runs both ways, round-robin, frame by
frame (``experiments.vpl_frames``), so the RMSEs and the stage times see the same machine load.

    .venv/bin/python benchmarks/vpl_resample.py --res 1920x1152 --vpls 1024,4096,16384,65536 \
        --out benchmarks/results/vpl_resample.json
"""
import argparse
import sys
from dataclasses import replace

from slc import experiments, fileio
from slc.values import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import pipeline, reference, resample


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="vpl-room")
    ap.add_argument("--res", type=resolution, default=(1920, 1152))
    ap.add_argument("--vpls", default="1024,4096,16384")
    ap.add_argument("--frames", type=int, default=4, help="timed frames per configuration (new xi and draw each)")
    ap.add_argument("--out", default="benchmarks/results/vpl_resample.json")
    a = ap.parse_args()
    scene = load(a.scene, a.res)
    labels = [k for k in experiments.VPL_METHODS if k != "clamp"]
    result = {"scene": a.scene, "width": a.res[0], "height": a.res[1], "threads": dr.thread_count(),
              "variant": mi.variant(), "frames": a.frames, "candidates_per_vpl": resample.CANDIDATES,
              "camera_points": resample.CAMERA_POINTS, "flux_share": resample.FLUX_SHARE, "counts": []}
    for n in [int(x) for x in a.vpls.split(",")]:
        base = pipeline.Settings(vpls=n)
        exact = reference.exact(pipeline.Renderer(scene, replace(base, resample=True)), a.scene)
        entry = {"vpls_requested": n, "reference_seconds": exact.seconds, "reference_cached": exact.cached,
                 "methods": {}}
        print(f"{n} VPLs: reference (finer RSM) {exact.seconds:.1f} s{' (cached)' * exact.cached}",
              file=sys.stderr, flush=True)
        runs = {f"{label}{'_resampled' if rs else ''}":
                (pipeline.Renderer(scene, replace(base, xi=xi, resample=rs)), method)
                for rs in (False, True) for label, (method, xi) in experiments.VPL_METHODS.items() if label in labels}
        for label, (_, m) in experiments.vpl_frames(runs, a.frames, exact.final, base.exposure).items():
            entry["methods"][label] = m
            print(f"  {label:24s} rmse {m['rmse']:.5f}  rsm {m['timings_ms']['rsm']:7.1f} ms  shading "
                  f"{m['timings_ms']['shading']:7.1f} ms  VPLs {m['vpls']}", file=sys.stderr, flush=True)
        M = entry["methods"]
        entry["rmse_resampled_over_plain"] = {k: M[f"{k}_resampled"]["rmse"] / M[k]["rmse"] for k in labels}
        result["counts"].append(entry)
        fileio.write_json(a.out, result)  # after every count: a partial table survives an interruption
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
