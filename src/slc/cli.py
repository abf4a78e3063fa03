"""The ``slc`` command: scenes, render, compare, vpl, reproduce. Bad input -> one line on stderr, exit 2."""
import argparse
import logging
import sys

from slc import values as A
from slc.errors import InputError


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (``slc: error: ...``) with exit code 2."""

    def error(self, message):
        sys.stderr.write(f"slc: error: {message} (see {self.prog} --help)\n")
        sys.exit(2)


class _HELP(argparse.ArgumentDefaultsHelpFormatter):
    """Show every default, except "None" (those options say in words what happens when unset)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _add_render_options(p):
    """Options shared by render and compare (one place, so both read them the same way)."""
    from slc.samplers import SAMPLERS, all_options
    p.add_argument("scene", help="built-in scene name (see `slc scenes`) or a Mitsuba XML, OBJ or glTF file")
    p.add_argument("--res", type=A.resolution, default=None,
                   help="image size WIDTHxHEIGHT (default: the scene's own)")
    p.add_argument("--max-depth", type=A.positive_int, default=None,
                   help="maximum path length in vertices (1: emitters only, 2: direct light); default: "
                        "the scene file's integrator max_depth, else 5")
    p.add_argument("--rr-depth", type=A.positive_int, default=5, help="path depth where Russian roulette starts")
    p.add_argument("--hide-emitters", action=argparse.BooleanOptionalAction, default=None,
                   help="camera rays that hit a light see black (as Mitsuba's hide_emitters): removes the "
                        "pixel-coverage noise of small visible lights, which no light sampler affects; "
                        "default: the scene file's integrator hide_emitters, else shown")
    experimental = p.add_argument_group("experimental sampler options",
                                        "modes that measurement did not make defaults (docs/slc.md), kept to compare")
    for opt, owners in all_options().values():  # each sampler's declared options (samplers.base.Option)
        (experimental if opt.experimental else p).add_argument(
            opt.flag, type=opt.type, default=opt.default, choices=opt.choices, help=f"[{', '.join(owners)}] {opt.help}")
    p.add_argument("--seed", type=A.seed, default=0, help="random seed (passes and light ranges)")
    p.add_argument("--spp-per-pass", type=A.positive_int, default=1, help="samples per pixel in one pass")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_cluster_options(p)
    return SAMPLERS


def _add_cluster_options(p):
    """Where passes run (Dask, see docs/distributed.md) and the denoised output."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=A.positive_int, default=None, metavar="N",
                   help="render passes on a local Dask cluster of N worker processes, each with cores/N "
                        "Dr.Jit threads (default: in this process, no Dask)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="render passes on the running Dask cluster at ADDRESS (e.g. tcp://head:8786); "
                        "its workers need slc and the scene file at the same path")
    p.add_argument("--denoise", action="store_true",
                   help="also write OUT-denoised.exr/.png: Intel Open Image Denoise (pyoidn) guided by the "
                        "first-hit albedo and normal that the same passes accumulate")


def _build_parser():
    from slc.samplers import SAMPLERS
    ap = _Parser(prog="slc", description="Stochastic light culling (Tokuyoshi & Harada 2016) on Mitsuba 3.")
    ap.add_argument("-v", "--verbose", action="store_true", help="log what is done (light counts, files)")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("scenes", help="list the built-in scenes and their light counts", formatter_class=_HELP)

    p = sub.add_parser("render", help="progressive path tracing of one scene with one light sampler",
                       formatter_class=_HELP)
    _add_render_options(p)
    p.add_argument("--sampler", choices=sorted(SAMPLERS), default="auto",
                   help="light sampler for next-event estimation (slc: stochastic light culling; auto: pilot "
                        "passes of each of --candidates measure its error per second, and the best renders the "
                        "image; with --time every candidate's passes from the third on join the image at inverse-variance "
                        "weights, and those not in it or less precise than the best's take at most 5%% of the time; "
                        "with --spp 4 passes per candidate, not in the image)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--spp", type=A.positive_int, default=None, help="samples per pixel (default 16 when --time is not given)")
    g.add_argument("--time", type=A.positive_float, default=None, help="render for this many seconds instead of --spp")
    p.add_argument("--out", default=None, help="output EXR (a tonemapped PNG is written beside it); default out/SCENE-SAMPLER.exr")
    p.add_argument("--json", default=None, help="statistics JSON; default: the --out path with .json")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint (sum, passes, seeds, parameters), rewritten atomically every --checkpoint-every "
                        "passes and at the end; default: the --out path with .ckpt.npz")
    p.add_argument("--checkpoint-every", type=A.nonnegative_int, default=16, metavar="N",
                   help="passes between checkpoints (0: only at the end)")
    p.add_argument("--resume", action="store_true",
                   help="continue from --checkpoint (refused if written with other parameters); "
                        "--spp then counts all samples, --time only the seconds added")

    p = sub.add_parser("compare", help="equal-time comparison of light samplers against a reference",
                       formatter_class=_HELP)
    _add_render_options(p)
    p.add_argument("--samplers", default="uniform,power", help="comma-separated samplers to compare")
    p.add_argument("--time", type=A.positive_float, default=10.0, help="seconds of rendering per sampler")
    p.add_argument("--reference", default=None,
                   help="reference EXR; when missing it is rendered with --reference-sampler for --reference-spp")
    p.add_argument("--reference-sampler", choices=sorted(SAMPLERS), default="power", help="sampler for a rendered reference")
    p.add_argument("--reference-spp", type=A.positive_int, default=1024, help="samples per pixel of a rendered reference")
    p.add_argument("--out", default="out/compare", help="output directory")

    from slc.commands import vpl as vpl_command
    p = sub.add_parser("vpl", help="real-time VPL global illumination with stochastic light culling",
                       formatter_class=_HELP)
    vpl_command.add_arguments(p)

    from slc.commands import reproduce
    p = sub.add_parser("reproduce", help="the talk's result slides measured again, as DIR/report.md",
                       formatter_class=_HELP)
    reproduce.add_arguments(p)
    return ap


def cmd_scenes(args):
    from slc import scenes
    from slc.lights import LightSet
    for name, b in scenes.BUILTINS.items():
        n = LightSet(scenes.load(name, (8, 8))).num_lights
        print(f"{name:14s} {n:7d} lights  {b.description}")
    print("\nprocedural scenes zoo-<kind>-<seed> (seed: a non-negative integer; 160x90 unless --res):")
    for kind, k in scenes.zoo.KINDS.items():
        print(f"{'zoo-' + kind + '-<seed>':22s} {k.description}")


def main(argv=None):
    ap = _build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="slc: %(message)s")
    try:
        if args.command == "scenes":
            return cmd_scenes(args)
        if args.command == "render":
            from slc.commands import render
            return render.run(args)
        if args.command == "compare":
            from slc.commands import compare
            return compare.run(args)
        if args.command == "vpl":
            from slc.commands import vpl as vpl_command
            return vpl_command.run(args)
        if args.command == "reproduce":
            from slc.commands import reproduce
            return reproduce.run(args)
    except InputError as e:
        sys.stderr.write(f"slc: {e}\n")
        sys.exit(2)
    except KeyboardInterrupt:
        sys.stderr.write("slc: interrupted\n")
        sys.exit(130)


if __name__ == "__main__":
    sys.exit(main())
