"""``slc vpl SCENE``: real-time VPL global illumination with stochastic light culling.

Writes to --out: ``indirect_raw`` (indirect light before filtering, the 8 x 8 interleave pattern
visible), ``indirect_filtered``, ``final`` (direct + albedo x indirect) and ``reference`` (the
exact VPL sum), each as EXR and PNG, and ``vpl.json`` (DESIGN section 5). With --frames F > 1 the
spot light sweeps and ``animation.gif`` shows the frames, each with new xi (and its flicker).
"""
import argparse
import io
import math
import os

import numpy as np

from slc import args as A
from slc import fileio, metrics, ranges, scenes
from slc.errors import InputError
from slc.vpl import denoise, pipeline, rsm

#: Rough bytes per pixel of all frame buffers (G-buffer, reordered copies, images, reference).
BYTES_PER_PIXEL = 600


def add_arguments(p):
    d = pipeline.Settings()
    p.add_argument("scene", help="built-in scene (e.g. vpl-room) or a Mitsuba XML / OBJ / glTF file with a spot light")
    p.add_argument("--vpls", type=A.positive_int, default=d.vpls,
                   help="number of RSM texels = VPLs (a square: 1024, 4096, 16384, 65536)")
    p.add_argument("--method", choices=pipeline.METHODS, default=d.method,
                   help="slc: random ranges, 1/p weight; none: every VPL of the pixel's subset; "
                        "clamp: fixed ranges, no reweighting (biased)")
    p.add_argument("--culling", choices=pipeline.CULLING, default=d.culling,
                   help="how light lists are built: screen tiles, depth-sliced clusters, or none (brute force)")
    p.add_argument("--res", type=A.resolution, default=None, help="image size WIDTHxHEIGHT (default: the scene's own)")
    p.add_argument("--tolerance", type=A.positive_float, default=d.tolerance,
                   help="epsilon_max: largest error one VPL may add, in display units")
    p.add_argument("--exposure", type=A.positive_float, default=d.exposure,
                   help="camera exposure E: scales the PNGs and the light ranges")
    p.add_argument("--seed", type=A.seed, default=d.seed, help="seed of the per-frame xi")
    p.add_argument("--no-interleave", action="store_true", help="switch 8x8 interleaved sampling off")
    p.add_argument("--no-denoise", action="store_true", help="switch the geometry-aware filter off")
    p.add_argument("--denoiser", choices=denoise.MODES, default=d.denoiser,
                   help="separable: a horizontal and a vertical 9-tap pass with edge-avoiding path weights; "
                        "full: the 9x9 (81-tap) cross-bilateral filter (about 9x slower; RMSE within 1 %% of "
                        "separable in both built-in VPL scenes)")
    p.add_argument("--vpl-shadows", action="store_true",
                   help="trace a shadow ray per shaded VPL (off: VPLs unoccluded, as in the talk's real-time demo)")
    p.add_argument("--tile", type=A.positive_int, default=d.tile, help="tile size in sub-image pixels (tiled culling)")
    p.add_argument("--cluster-tile", type=A.positive_int, default=d.cluster_tile,
                   help="tile size in sub-image pixels of a cluster (clustered culling)")
    p.add_argument("--slices", type=A.positive_int, default=d.slices, help="view-space depth slices (clustered culling)")
    p.add_argument("--xi", choices=pipeline.XI, default=d.xi,
                   help="dithered: each xi uniform, but laid on a rotated dither lattice over the RSM so that "
                        "the survivors among neighbouring VPLs are stratified (unbiased, lower error at the same "
                        "cost); independent: one independent uniform xi per VPL (the paper's)")
    p.add_argument("--resample", action="store_true",
                   help="importance resampling: draw the VPLs from an RSM with 4x the texels in proportion to "
                        "what the camera sees of each (the reference is then the finer RSM's exact sum)")
    p.add_argument("--clamp-scale", type=A.positive_float, default=None,
                   help="clamp: range = scale x threshold range (default: chosen so that clamp shades as many "
                        "lights per pixel as slc, i.e. equal shading time)")
    p.add_argument("--min-distance", type=A.positive_float, default=None,
                   help="VPL distance clamp l_min of the 1/l^2 term, scene units (default: "
                        f"{pipeline.MIN_DISTANCE_FRACTION} x the scene's bounding-box diagonal)")
    p.add_argument("--frames", type=A.positive_int, default=1,
                   help="frames (new xi each); more than 1 sweeps the spot light by --sweep, writes animation.gif "
                        "and reports flicker (mean |change of the final image| from frame to frame)")
    p.add_argument("--sweep", type=float, default=25.0,
                   help="animation: spot light sweep amplitude in degrees (0: a static scene, so that flicker "
                        "is the change that new xi alone makes)")
    p.add_argument("--warmup", type=A.nonnegative_int, default=1,
                   help="untimed frames first, so timings exclude JIT compilation")
    p.add_argument("--no-reference", action="store_true",
                   help="skip the exact VPL sum (its cost is pixels x VPLs; rmse is then null)")
    p.add_argument("--out", default="out/vpl", help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _settings(args):
    return pipeline.Settings(
        vpls=args.vpls, method=args.method, culling=args.culling, interleave=not args.no_interleave,
        tile=args.tile, cluster_tile=args.cluster_tile, slices=args.slices, tolerance=args.tolerance,
        exposure=args.exposure, seed=args.seed, vpl_shadows=args.vpl_shadows, min_distance=args.min_distance,
        clamp_scale=args.clamp_scale, denoise=not args.no_denoise, denoiser=args.denoiser, xi=args.xi,
        resample=args.resample)


def _write(out, name, img, exposure):
    fileio.write_exr(f"{out}/{name}.exr", img)
    fileio.write_png(f"{out}/{name}.png", img, exposure)
    return f"{name}.exr"


def _gif(frames, exposure, fps=10):
    from PIL import Image
    ims = [Image.fromarray(fileio.tonemap(f, exposure)) for f in frames]
    buf = io.BytesIO()
    ims[0].save(buf, format="GIF", save_all=True, append_images=ims[1:], duration=int(1000 / fps), loop=0)
    return buf.getvalue()


def _check_memory(renderer, vpls):
    """Refuse a VPL count that cannot fit in memory at this resolution, before rendering anything."""
    w, h = renderer.width, renderer.height
    need = w * h * BYTES_PER_PIXEL + pipeline.memory_bytes(w, h, renderer.s)
    have = int(os.environ.get("SLC_MEMORY_LIMIT", 0)) or A.available_memory()  # env: for tests
    if need > have:
        raise InputError(f"--vpls {vpls} at {w}x{h} needs about {need / 2**30:.1f} GiB for this VPL render "
                         f"but only {have / 2**30:.1f} GiB is available")


def run(args):
    from tqdm import tqdm
    rsm.rsm_resolution(args.vpls)  # validates --vpls before any work
    if not math.isfinite(args.sweep):
        raise InputError(f"--sweep must be a finite angle in degrees, got {args.sweep}")
    try:
        ranges.alpha_from_tolerance(1.0, args.tolerance, args.exposure)
    except ValueError as e:
        raise InputError(str(e)) from None
    if args.res is not None:
        A.check_resolution(*args.res, BYTES_PER_PIXEL, "VPL render")
    scene = scenes.load(args.scene, args.res)
    renderer = pipeline.Renderer(scene, _settings(args))
    A.check_resolution(renderer.width, renderer.height, BYTES_PER_PIXEL, "VPL render")
    _check_memory(renderer, args.vpls)
    out = args.out.rstrip("/") or "."
    fileio.check_writable(f"{out}/vpl.json")
    exposure = args.exposure

    def spot_at(k):
        a = math.radians(args.sweep) * math.sin(2 * math.pi * k / args.frames) if args.frames > 1 else 0.0
        return renderer.spot.swept(a)

    steps = args.warmup + args.frames * (1 if args.no_reference else 2)
    bar = tqdm(total=steps, desc=f"vpl {args.method}", unit="step", disable=args.quiet)
    for k in range(args.warmup):
        renderer.frame(spot_at(0), index=args.frames + k)
        bar.update()
    records, finals, first = [], [], None
    for k in range(args.frames):
        f = renderer.frame(spot_at(k), index=k)
        bar.update()
        err = None
        if not args.no_reference:
            ref_indirect, ref_final = renderer.exact(spot_at(k))
            err = metrics.rmse(f.final, ref_final, exposure)
            bar.update()
        if first is None:
            first = (f, None if args.no_reference else ref_final)
        finals.append(f.final)
        records.append({"frame": k, "timings_ms": f.timings_ms, "rmse": err, "vpls": f.vpls,
                        "lights_per_pixel": f.lights_per_pixel, "list_entries_per_pixel": f.list_per_pixel})
    bar.close()

    f, ref_final = first
    images = {name: _write(out, name, img, exposure)
              for name, img in (("indirect_raw", f.raw), ("indirect_filtered", f.filtered), ("final", f.final))}
    if ref_final is not None:
        images["reference"] = _write(out, "reference", ref_final, exposure)
    if args.frames > 1:
        fileio.write_bytes(f"{out}/animation.gif", _gif(finals, exposure), ".gif")
        images["animation"] = "animation.gif"

    def mean(key):
        vals = [r[key] for r in records]
        return None if any(v is None for v in vals) else float(np.mean(vals))

    timings = {k: float(np.mean([r["timings_ms"][k] for r in records])) for k in records[0]["timings_ms"]}
    fileio.write_json(f"{out}/vpl.json", {
        "scene": args.scene, "vpls": records[0]["vpls"], "rsm_resolution": renderer.rsm_res,
        "candidate_rsm_resolution": renderer.candidate_rsm_res if args.resample else None,
        "method": args.method, "culling": args.culling, "interleave": not args.no_interleave,
        "denoise": not args.no_denoise, "denoiser": args.denoiser, "vpl_shadows": args.vpl_shadows, "xi": args.xi,
        "resample": args.resample,
        "width": renderer.width, "height": renderer.height, "tolerance": args.tolerance, "exposure": exposure,
        "seed": args.seed, "min_distance": renderer.min_distance_value, "clamp_scale": f.clamp_scale,
        "timings_ms": timings, "rmse": mean("rmse"), "rmse_of": "final image x exposure vs the exact VPL sum",
        "lights_per_pixel": mean("lights_per_pixel"), "list_entries_per_pixel": mean("list_entries_per_pixel"),
        "flicker": pipeline.flicker(finals, exposure),
        "flicker_of": "mean |final_k - final_(k-1)| x exposure" + ("" if args.sweep == 0 else
                                                                     ", includes the spot light's motion (--sweep)"),
        "frames": records if args.frames > 1 else None, "images": images,
    })


def main(argv=None):
    """Stand-alone entry (``python -m slc.vpl.command``) with the same one-line error handling."""
    import sys
    p = argparse.ArgumentParser(prog="slc vpl", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(p)
    try:
        run(p.parse_args(argv))
    except InputError as e:
        sys.stderr.write(f"slc: {e}\n")
        sys.exit(2)


if __name__ == "__main__":
    main()
