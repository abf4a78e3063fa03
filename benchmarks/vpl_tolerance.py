"""SLC's error and speed against the tolerance epsilon_max on both built-in VPL scenes.

The measurement behind the default (``ranges.VPL_TOLERANCE``).

Per scene: the exact VPL sum (every VPL, no culling, no interleaving, no filtering) at a random
1/--sample of the pixels (an unbiased estimate of the full image's mean squared error, at 1/--sample
of the exact sum's cost: the full reference takes many minutes at 1920x1152); then none, and slc
(dithered xi) and clamp (range calibrated to slc's lights per pixel) at every tolerance, one
warm-up frame each, then --frames frames with new xi, rows round-robin, so that a change of machine
load hits every row alike: compare rows within one run (ratios); none and clamp use no random
numbers, so they render only --fixed-frames of the rounds. RMSE: final image x exposure at the
sampled pixels against the exact sum, mean over frames (slc's varies by tens of percent from frame
to frame, hence its 8 frames); times: medians.

    .venv/bin/python benchmarks/vpl_tolerance.py --res 1920x1152 --out benchmarks/results/vpl_tolerance.json
"""
import argparse
import os
from dataclasses import replace

import numpy as np

from slc import fileio
from slc.values import resolution
from slc.backend import dr, mi
from slc.scenes import load
from slc.vpl import gbuffer, pipeline, shade


def sampled_reference(r, pix, cache):
    """Final image (direct + albedo x the exact VPL sum) at pixels ``pix``, (len(pix), 3) float64;
    read from / written to the .npy file ``cache`` when given."""
    if cache and os.path.exists(cache):
        return np.load(cache)
    gb = gbuffer.render_gbuffer(r.scene)
    v = r.candidates(r.spot)
    direct = gbuffer.direct_light(r.scene, gb, r.spot)
    p = mi.UInt32(pix.astype(np.uint32))
    inf = np.full(len(v), np.inf, np.float32)
    lights = shade.LightArrays.from_numpy(v.position, v.normal, v.flux, inf, inf)
    acc = shade.shade_every_light(dr.gather(mi.Point3f, gb.position, p), dr.gather(mi.Vector3f, gb.normal, p),
                                  dr.gather(mi.Bool, gb.mask, p), lights, r.min_distance_value)
    ref = np.asarray(dr.gather(mi.Color3f, direct, p) + dr.gather(mi.Color3f, gb.albedo, p) * acc, np.float64).T
    if cache:
        os.makedirs(os.path.dirname(cache) or ".", exist_ok=True)
        np.save(cache, ref)
    return ref


def measure(name, a):
    scene = load(name, a.res)
    base = pipeline.Settings(vpls=a.vpls)
    npx = a.res[0] * a.res[1]
    pix = np.sort(np.random.default_rng(5).choice(npx, npx // a.sample, replace=False))
    cache = a.cache and os.path.join(a.cache, f"ref_{name}_{a.res[0]}x{a.res[1]}_{a.vpls}_{a.sample}.npy")
    ref = sampled_reference(pipeline.Renderer(scene, base), pix, cache) * base.exposure
    rows = {"none": ("none", base.tolerance)}
    for t in a.tolerances:
        rows.update({f"slc_eps{t:g}": ("slc", t), f"clamp_eps{t:g}": ("clamp", t)})
    renderers = {k: pipeline.Renderer(scene, replace(base, tolerance=t)) for k, (_, t) in rows.items()}
    got = {k: [] for k in rows}
    for f in [None] + list(range(a.frames)):  # None: the warm-up frame (JIT compilation)
        for k, (method, _) in rows.items():
            if f is not None and method != "slc" and f >= a.fixed_frames:
                continue  # none and clamp draw no random numbers: every frame is the same image
            fr = renderers[k].frame(index=10_000 if f is None else f, method=method)
            if f is not None:
                err = float(np.sqrt(np.mean((fr.final.reshape(-1, 3)[pix] * base.exposure - ref) ** 2)))
                got[k].append((fr, err))
    out = {}
    for k, fs in got.items():
        out[k] = {"tolerance": rows[k][1], "rmse": float(np.mean([e for _, e in fs])), "rmse_per_frame": [e for _, e in fs],
                  "timings_ms": {s: float(np.median([f.timings_ms[s] for f, _ in fs])) for s in fs[0][0].timings_ms},
                  "lights_per_pixel": float(np.mean([f.lights_per_pixel for f, _ in fs])),
                  "list_entries_per_pixel": float(np.mean([f.list_per_pixel for f, _ in fs]))}
    none = out["none"]
    for t in a.tolerances:
        s, c = out[f"slc_eps{t:g}"], out[f"clamp_eps{t:g}"]
        s["ratios"] = {"rmse_this_over_none": s["rmse"] / none["rmse"], "rmse_clamp_over_this": c["rmse"] / s["rmse"],
                       "shading_none_over_this": none["timings_ms"]["shading"] / s["timings_ms"]["shading"],
                       "total_none_over_this": none["timings_ms"]["total"] / s["timings_ms"]["total"]}
        print(name, f"eps {t:g}", {q: round(v, 2) for q, v in s["ratios"].items()},
              f"culling {s['timings_ms']['culling']:.1f} ms, list entries / px {s['list_entries_per_pixel']:.1f}", flush=True)
    return {"scene": name, "pixels_sampled": len(pix), "rows": out}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="vpl-room,vpl-house", help="comma-separated (default: both)")
    ap.add_argument("--res", type=resolution, default=(1920, 1152), help="WIDTHxHEIGHT (default 1920x1152)")
    ap.add_argument("--vpls", type=int, default=65536, help="RSM texels (default 65536)")
    ap.add_argument("--tolerances", type=lambda s: [float(x) for x in s.split(",")],
                    default=[0.0005, 0.0004, 0.00035, 0.0003, 0.00025],
                    help="epsilon_max values, comma-separated (default 0.0005,0.0004,0.00035,0.0003,0.00025)")
    ap.add_argument("--frames", type=int, default=8,
                    help="timed frames per slc row, new xi each (default 8: the error changes much from frame to frame)")
    ap.add_argument("--fixed-frames", type=int, default=2,
                    help="timed frames of none and clamp, whose image is the same every frame (default 2)")
    ap.add_argument("--sample", type=int, default=16, help="the reference covers 1/SAMPLE of the pixels (default 16)")
    ap.add_argument("--cache", default="", help="directory for the sampled references (default: none)")
    ap.add_argument("--out", default="benchmarks/results/vpl_tolerance.json", help="JSON (default %(default)s)")
    a = ap.parse_args()
    result = {"width": a.res[0], "height": a.res[1], "vpls_requested": a.vpls, "threads": dr.thread_count(),
              "variant": mi.variant(), "frames": a.frames, "fixed_frames": a.fixed_frames,
              "load_average_start": os.getloadavg(), "scenes": []}
    for name in a.scenes.split(","):
        result["scenes"].append(measure(name, a))
        result["load_average_end"] = os.getloadavg()
        fileio.write_json(a.out, result)


if __name__ == "__main__":
    main()
