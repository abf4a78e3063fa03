"""The talk's VPL results table on both built-in VPL scenes: stage times, RMSE and flicker of none /
slc / clamp, with the default (dithered) and the paper's (independent) xi, and both denoisers.

Per scene and VPL count: the exact VPL sum (every VPL, no culling, no interleaving) is the
reference; every row renders a warm-up frame (JIT compilation) and then --frames timed frames with
new xi, all rows round-robin, frame by frame (``experiments.vpl_frames``), so that a change of
machine load hits every row alike: compare rows within one run. The JSON holds median stage
timings, the RMSE of the final image (mean over frames), flicker (mean |change| of the final image
from frame to frame; the scene is static, so it is what new xi alone does), lights per pixel, and
the ratios of the issue's goals. clamp's range is calibrated so that it shades as many lights per
pixel as slc with the paper's xi (equal work). ``--sweep`` adds slc rows at other tolerances. In a
scene with glossy VPLs every slc row bounds their lobes by ellipsoids (the default), and the row
``slc_dithered_sphere`` by the sphere of each lobe's peak range instead.

    .venv/bin/python benchmarks/vpl_table.py --res 1920x1152 --out benchmarks/results/vpl_table.json
"""
import argparse
import os
import sys
from dataclasses import replace

from slc import experiments, fileio
from slc.values import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import pipeline, reference

#: Rows beside experiments.VPL_METHODS: label -> (method, xi, denoiser); the talk's rows use the
#: separable denoiser (the default), these the 81-tap one, to measure its error next to its time.
FULL_DENOISER_ROWS = {"none_full_denoiser": ("none", "dithered", "full"),
                      "slc_dithered_full_denoiser": ("slc", "dithered", "full")}
#: The row of scenes with glossy VPLs that bounds their lobes by spheres: label -> (method, xi, denoiser, bound).
SPHERE_ROWS = {"slc_dithered_sphere": ("slc", "dithered", "separable", "sphere")}


def ratios(M):
    """The issue's goals per row: speed-ups over none, RMSE over none's, clamp's RMSE over it."""
    def sh(k):
        return M[k]["timings_ms"]["shading"]

    def tot(k):
        return M[k]["timings_ms"]["total"]

    def err(k):
        return M[k]["rmse"]
    out = {}
    for label in ("slc_dithered", "slc"):  # the default, then the paper's xi
        out[label] = {"shading_none_over_this": sh("none") / sh(label), "total_none_over_this": tot("none") / tot(label),
                      "rmse_this_over_none": err(label) / err("none"), "rmse_clamp_over_this": err("clamp") / err(label),
                      "culling_ms": M[label]["timings_ms"]["culling"], "denoise_ms": M[label]["timings_ms"]["denoise"]}
    if "slc_dithered_sphere" in M:
        lists = lambda k: M[k]["list_entries_per_pixel"]  # noqa: E731
        out["glossy_bounds"] = {"lists_sphere_over_ellipsoid": lists("slc_dithered_sphere") / lists("slc_dithered"),
                                "shading_sphere_over_ellipsoid": sh("slc_dithered_sphere") / sh("slc_dithered"),
                                "rmse_sphere_over_ellipsoid": err("slc_dithered_sphere") / err("slc_dithered")}
    if "slc_dithered_full_denoiser" in M:
        out["full_denoiser"] = {f"{k}_{q}_full_over_separable": f(f"{k}_full_denoiser") / f(k)
                                for k in ("none", "slc_dithered")
                                for q, f in (("rmse", err), ("denoise_ms", lambda x: M[x]["timings_ms"]["denoise"]))}
    return out


def measure(scene_name, a):
    scene = load(scene_name, a.res)
    out = {"scene": scene_name, "counts": []}
    for n in [int(x) for x in a.vpls.split(",")]:
        base = pipeline.Settings(vpls=n, tolerance=a.tolerance)
        exact = reference.exact(pipeline.Renderer(scene, base), scene_name, stride=a.reference_stride)
        ref_final = exact.final
        entry = {"vpls_requested": n, "reference_seconds": exact.seconds, "reference_cached": exact.cached,
                 "methods": {}}
        print(f"{scene_name} {n} VPLs: reference {exact.seconds:.1f} s{' (cached)' * exact.cached}",
              file=sys.stderr, flush=True)
        ellipsoid = base.bound
        rows = {label: (method, xi, "separable", ellipsoid) for label, (method, xi) in experiments.VPL_METHODS.items()}
        rows.update({k: v + (ellipsoid,) for k, v in FULL_DENOISER_ROWS.items()} if a.denoisers else {})
        for tol in [float(x) for x in a.sweep.split(",") if x]:  # clamp recalibrated to each tolerance
            rows.update({f"slc_{xi}_eps{tol:g}": ("slc", xi, "separable", ellipsoid) for xi in pipeline.XI})
            rows[f"clamp_eps{tol:g}"] = ("clamp", "dithered", "separable", ellipsoid)
        if pipeline.Renderer(scene, base).materials.glossy:
            rows.update(SPHERE_ROWS)
        runs = {}
        for label, (method, xi, den, bound) in rows.items():
            tol = float(label.split("_eps")[1]) if "_eps" in label else a.tolerance
            runs[label] = (pipeline.Renderer(scene, replace(base, xi=xi, denoiser=den, tolerance=tol, bound=bound)),
                           method)
        measured = experiments.vpl_frames(runs, a.frames, ref_final, base.exposure, stride=a.reference_stride)
        for label, (first, m) in measured.items():
            entry["methods"][label] = m
            print(f"  {label:28s} shading {m['timings_ms']['shading']:8.1f}  culling {m['timings_ms']['culling']:6.1f}"
                  f"  denoise {m['timings_ms']['denoise']:6.1f}  total {m['timings_ms']['total']:8.1f} ms"
                  f"  rmse {m['rmse']:.5f}  flicker {m['flicker'] or 0:.2e}  lights/px {m['lights_per_pixel']:.1f}",
                  file=sys.stderr, flush=True)
            if a.images and label in experiments.VPL_METHODS:
                d = os.path.join(a.images, scene_name)
                fileio.write_png(f"{d}/final_{n}_{label}.png", first.final)
                fileio.write_png(f"{d}/indirect_raw_{n}_{label}.png", first.raw)
                fileio.write_png(f"{d}/indirect_filtered_{n}_{label}.png", first.filtered)
        if a.images:
            fileio.write_png(os.path.join(a.images, scene_name, f"final_{n}_reference.png"), ref_final)
        entry["ratios"] = ratios(entry["methods"])
        out["counts"].append(entry)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room,vpl-house,vpl-room-glossy,vpl-house-glossy")
    ap.add_argument("--res", type=resolution, default=(1920, 1152))
    ap.add_argument("--vpls", default="65536", help="RSM texel counts, comma-separated")
    ap.add_argument("--frames", type=int, default=3, help="timed frames per row (new xi each)")
    ap.add_argument("--tolerance", type=float, default=pipeline.Settings().tolerance)
    ap.add_argument("--sweep", default="0.0005",
                    help="extra tolerances for slc rows (both xi), comma-separated (default 0.0005: the talk's)")
    ap.add_argument("--no-denoisers", dest="denoisers", action="store_false",
                    help="skip the rows with the 81-tap denoiser")
    ap.add_argument("--reference-stride", type=int, default=1,
                    help="exact sum (and RMSE) on every s-th pixel of every s-th row only: s^2 times cheaper (default 1)")
    ap.add_argument("--out", default="benchmarks/results/vpl_table.json")
    ap.add_argument("--images", default="out/vpl-images", help="PNG directory for benchmarks/vpl_figures.py ('' for none)")
    a = ap.parse_args()
    result = {"width": a.res[0], "height": a.res[1], "tolerance": a.tolerance, "reference_stride": a.reference_stride, "threads": dr.thread_count(),
              "variant": mi.variant(), "frames": a.frames, "load_average_start": os.getloadavg(), "scenes": []}
    for name in a.scenes.split(","):
        result["scenes"].append(measure(name, a))
        result["load_average_end"] = os.getloadavg()
        fileio.write_json(a.out, result)  # after every scene: a partial table survives an interruption
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
