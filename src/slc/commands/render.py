"""``slc render``: the parsed arguments as a ``session.RenderRun``, then ``session.render_files``.

Every output path is checked before the scene loads (nothing is created on bad input). The
accumulation is checkpointed every ``--checkpoint-every`` passes and at the end; ``--resume``
continues from the checkpoint. SIGINT / SIGTERM stop after the pass in flight, the checkpoint,
image and JSON are then written with every finished pass, and the exit code is 128 + the signal.
``--workers`` / ``--scheduler`` render the passes on a Dask cluster (``slc.cluster``), ``--denoise``
also writes OUT-denoised.exr/.png (``slc.oidn``).
"""
import signal
import sys

import numpy as np

from slc import samplers, session

#: Samples per pixel when neither --spp nor --time is given.
DEFAULT_SPP = 16


def job_config(args) -> session.JobConfig:
    """The ``JobConfig`` of ``slc render`` / ``slc compare`` arguments (every declared sampler option)."""
    return session.JobConfig(
        scene=args.scene, res=args.res, max_depth=args.max_depth, rr_depth=args.rr_depth,
        hide_emitters=args.hide_emitters, options={name: getattr(args, name) for name in samplers.all_options()},
        seed=args.seed, spp_per_pass=args.spp_per_pass, denoise=bool(args.denoise))


def where(args) -> session.Where:
    return session.Where(workers=args.workers, scheduler=args.scheduler)


def run(args) -> int:
    spp = DEFAULT_SPP if args.spp is None and args.time is None else args.spp
    acc, stats = session.render_files(session.RenderRun(
        job=job_config(args), sampler=args.sampler, spp=spp, seconds=args.time, out=args.out, json=args.json,
        checkpoint=args.checkpoint, checkpoint_every=args.checkpoint_every, resume=args.resume,
        progress=not args.quiet, where=where(args)))
    if stats is None:
        sys.stderr.write(f"slc: stopped by {acc.interrupted} before the first pass finished: nothing written\n")
        return 128 + signal.Signals[acc.interrupted].value
    print(f"{stats['image']}: {acc.spp} spp in {acc.seconds:.1f} s, mean {np.round(stats['mean_rgb'], 4).tolist()}"
          + (f" (stopped by {acc.interrupted})" if acc.interrupted else ""))
    return 128 + signal.Signals[acc.interrupted].value if acc.interrupted else 0
