"""``slc compare``: equal-time runs of several light samplers against one reference.

Every sampler renders the same scene for the same wall-clock time in this process; the RMSE of
its running mean against the reference is recorded at log-spaced moments for the convergence
plot. Writes DIR/compare.json, DIR/<sampler>.exr/.png, DIR/reference.exr (when rendered) and
DIR/convergence.png; with ``--denoise`` also DIR/<sampler>-denoised.exr/.png and each sampler's
denoised RMSE. With ``--workers`` / ``--scheduler`` the passes run on a Dask cluster, whose
workers then share the equal time.
"""
import os

from slc import fileio, metrics, oidn, plots
from slc.commands.render import Job, connect, sampler_stats, write_denoised, write_image
from slc.errors import InputError
from slc.samplers import SAMPLERS


def parse_samplers(text):
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in SAMPLERS]
    if not names or unknown:
        raise InputError(f"unknown sampler {', '.join(unknown) or repr(text)}; choose from {', '.join(sorted(SAMPLERS))}")
    return names


def reference(job, args, out_dir):
    """The reference image: read from --reference, or rendered once and saved."""
    if args.reference:
        ref = fileio.read_exr(args.reference)
        if ref.shape[:2] != job.size[::-1]:
            raise InputError(f"reference {args.reference} is {ref.shape[1]}x{ref.shape[0]}, "
                             f"the render is {job.size[0]}x{job.size[1]}")
        return ref, args.reference
    path = os.path.join(out_dir, "reference.exr")
    acc, _ = job.render(args.reference_sampler, spp=args.reference_spp, progress=not args.quiet)
    if acc.interrupted:
        raise InputError("interrupted while rendering the reference: nothing written")
    write_image(path, acc.mean(), args.exposure)
    return acc.mean(), path


def equal_time(job, name, seconds, ref, progress=True):
    """Render ``name`` for ``seconds``; -> (Accumulation, [(seconds, rmse), ...])."""
    curve, next_pass = [], [1]

    def on_pass(acc):
        if acc.passes >= next_pass[0]:
            curve.append((acc.seconds, metrics.rmse(acc.mean(), ref)))
            next_pass[0] = max(acc.passes + 1, int(acc.passes * 1.25))

    acc, integ = job.render(name, seconds=seconds, progress=progress, on_pass=on_pass)
    if acc.passes and (not curve or curve[-1][0] != acc.seconds):
        curve.append((acc.seconds, metrics.rmse(acc.mean(), ref)))
    return acc, integ, curve


def run(args):
    names = parse_samplers(args.samplers)
    out_dir = args.out
    fileio.check_writable(os.path.join(out_dir, "compare.json"))
    if args.denoise:
        oidn.require()
    with connect(args) as cluster:
        _run(args, names, out_dir, Job(args, cluster))


def _run(args, names, out_dir, job):
    ref, ref_path = reference(job, args, out_dir)
    results, curves = [], {}
    for name in names:
        acc, integ, curve = equal_time(job, name, args.time, ref, progress=not args.quiet)
        if acc.passes == 0:
            continue
        write_image(os.path.join(out_dir, f"{name}.exr"), acc.mean(), args.exposure)
        results.append({"sampler": name, "spp": acc.spp, "seconds": acc.seconds, "rmse": curve[-1][1],
                        "passes_per_second": acc.passes / acc.seconds, "curve": curve,
                        "pass_mean_rel_std": acc.pass_mean_rel_std(), "passes_per_worker": acc.workers,
                        "sampler_stats": sampler_stats(integ)})
        curves[name] = curve
        line = f"{name:10s} {acc.spp:6d} spp in {acc.seconds:6.1f} s   RMSE {curve[-1][1]:.5f}"
        if args.denoise:
            denoised, _ = write_denoised(os.path.join(out_dir, f"{name}.exr"), acc.mean(), args.exposure)
            results[-1]["rmse_denoised"] = metrics.rmse(denoised, ref)
            line += f"   denoised {results[-1]['rmse_denoised']:.5f}"
        print(line)
        if acc.interrupted:
            break
    plots.convergence(curves, os.path.join(out_dir, "convergence.png"),
                      title=f"{args.scene}: RMSE vs time ({job.lights.num_lights} lights)")
    fileio.write_json(os.path.join(out_dir, "compare.json"),
                  {"scene": args.scene, "reference": ref_path, "width": job.size[0], "height": job.size[1],
                   "max_depth": args.max_depth, "hide_emitters": args.hide_emitters,
                   "lights": job.lights.num_lights, "time_per_sampler": args.time, "denoise": args.denoise,
                   "workers": job.cluster.workers if job.cluster is not None else 0, "results": results})
