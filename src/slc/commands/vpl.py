"""``slc vpl SCENE``: real-time VPL global illumination with stochastic light culling.

The parsed arguments become a ``vpl.session.VplRun`` (its outputs and vpl.json: docs/vpl.md,
"Outputs"); ``vpl.session.render_files`` renders and writes them.
"""
import argparse

from slc import values as A
from slc.errors import InputError
from slc.vpl import denoise, interleave, pictures, pipeline
from slc.vpl import session as vpl_session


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
    p.add_argument("--no-interleave", action="store_true", help=f"switch {interleave.PERIOD}x{interleave.PERIOD} interleaved sampling off")
    p.add_argument("--no-denoise", action="store_true", help="switch the geometry-aware filter off")
    p.add_argument("--denoiser", choices=denoise.MODES, default=d.denoiser,
                   help="separable: a horizontal and a vertical 9-tap pass with edge-avoiding path weights; "
                        "full: the 9x9 (81-tap) cross-bilateral filter (about 40x slower on a CPU; RMSE within 1 %% of "
                        "separable in both built-in VPL scenes)")
    p.add_argument("--vpl-shadows", action="store_true",
                   help="trace a shadow ray per shaded VPL (off: VPLs unoccluded, as in the talk's real-time demo)")
    p.add_argument("--tile", type=A.positive_int, default=None,
                   help=f"tile size in sub-image pixels (tiled culling) (default: {pipeline.TILE}, or "
                        f"{pipeline.GLOSSY_TILE} in a scene with glossy materials)")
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
    p.add_argument("--glossy-bound", choices=pipeline.BOUNDS, default=d.bound,
                   help="what bounds the range of a VPL on a glossy (GGX or Beckmann) surface, whose reflected "
                        "lobe points one way: an ellipsoid about the lobe, or the sphere of its peak range")
    p.add_argument("--clamp-scale", type=A.positive_float, default=None,
                   help="clamp: range = scale x threshold range (default: chosen so that clamp shades as many "
                        "lights per pixel as slc, i.e. equal shading time)")
    p.add_argument("--min-distance", type=A.positive_float, default=None,
                   help="VPL distance clamp l_min of the 1/l^2 term, scene units (default: "
                        f"{pipeline.MIN_DISTANCE_FRACTION} x the scene's bounding-box diagonal)")
    p.add_argument("--frames", type=A.positive_int, default=1,
                   help="frames (new xi each); more than 1 sweeps the spot light by --sweep and reports flicker "
                        "(mean |change of the final image| from frame to frame)")
    p.add_argument("--sweep", type=float, default=25.0,
                   help="animation: spot light sweep amplitude in degrees (0: a static scene, so that flicker "
                        "is the change that new xi alone makes)")
    p.add_argument("--warmup", type=A.nonnegative_int, default=1,
                   help="untimed frames first, so timings exclude JIT compilation")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--gif", dest="animation", action="store_const", const="gif",
                   help=f"write the final frames as animation.gif (at most {pictures.GIF_WIDTH} pixels wide), "
                        "labelled with the method and each frame's ms; needs --frames 2 or more")
    g.add_argument("--video", dest="animation", action="store_const", const="mp4",
                   help="the same as animation.mp4 at full size, through an ffmpeg executable on PATH")
    p.add_argument("--reference", action=argparse.BooleanOptionalAction, default=False,
                   help="compute the exact VPL sum (every VPL at every pixel: its cost is pixels x VPLs, minutes at "
                        "1920x1152 and 65,536 VPLs; cached, see --cache), write reference.exr and the RMSE against "
                        "it; without it rmse is null")
    p.add_argument("--compare", action="store_true",
                   help="render none, slc and clamp alike (round-robin frames) and write compare.png (their final "
                        "images, ms per frame and RMSE beside the exact sum) and compare.json; ignores --method")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="directory of cached exact VPL sums, keyed by scene, resolution, VPL count, spot light "
                        "and code (default: $SLC_CACHE/vpl, else $XDG_CACHE_HOME/slc/vpl, else ~/.cache/slc/vpl)")
    p.add_argument("--out", default="out/vpl", help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def settings(args) -> pipeline.Settings:
    return pipeline.Settings(
        vpls=args.vpls, method=args.method, culling=args.culling, interleave=not args.no_interleave,
        tile=args.tile, cluster_tile=args.cluster_tile, slices=args.slices, tolerance=args.tolerance,
        exposure=args.exposure, seed=args.seed, vpl_shadows=args.vpl_shadows, min_distance=args.min_distance,
        clamp_scale=args.clamp_scale, denoise=not args.no_denoise, denoiser=args.denoiser, xi=args.xi,
        resample=args.resample, bound=args.glossy_bound)


def run(args) -> None:
    vpl_session.render_files(vpl_session.VplRun(
        scene=args.scene, settings=settings(args), out=args.out, res=args.res, frames=args.frames,
        sweep=args.sweep, warmup=args.warmup, reference=args.reference, compare=args.compare,
        animation=args.animation, cache=args.cache, progress=not args.quiet))


def main(argv=None):
    """Stand-alone entry (``python -m slc.commands.vpl``) with the same one-line error handling."""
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
