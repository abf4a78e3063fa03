"""``slc compare``: the parsed arguments as a ``session.CompareRun``, then ``session.compare``.

Every sampler renders the same scene for the same wall-clock time in this process; the RMSE of
its running mean against the reference is recorded at log-spaced moments for the convergence
plot. Writes DIR/compare.json, DIR/<sampler>.exr/.png, DIR/reference.exr (when rendered) and
DIR/convergence.png; with ``--denoise`` also DIR/<sampler>-denoised.exr/.png and each sampler's
denoised RMSE. With ``--workers`` / ``--scheduler`` the passes run on a Dask cluster, whose
workers then share the equal time.
"""
from slc import session
from slc.commands.render import job_config, where
from slc.errors import InputError
from slc.samplers import SAMPLERS


def parse_samplers(text: str) -> tuple[str, ...]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in SAMPLERS]
    if not names or unknown:
        raise InputError(f"unknown sampler {', '.join(unknown) or repr(text)}; choose from {', '.join(sorted(SAMPLERS))}")
    return tuple(names)


def run(args) -> None:
    session.compare(session.CompareRun(
        job=job_config(args), samplers=parse_samplers(args.samplers), seconds=args.time, out=args.out,
        reference=args.reference, reference_sampler=args.reference_sampler, reference_spp=args.reference_spp,
        progress=not args.quiet, where=where(args)))
