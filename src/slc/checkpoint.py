"""Checkpoints of a progressive render, so that hours of passes survive a crash, a signal or a limit.

A checkpoint is an ``.npz``: the float64 running sum, the per-pixel kept-pass counts, passes,
samples, seconds, the non-finite count, every pass seed used, each pass's image mean (for the
pass swing), the sampler ``auto`` chose (a resumed render keeps it) with the weighted sum of its
pilot passes that are in the image, and a fingerprint of each parameter that changes the image. It is written atomically
(temporary file + rename), so a crash while writing leaves the previous checkpoint whole. Resuming
from a checkpoint whose fingerprint differs is refused: the sum would mix two different images.

File scenes are fingerprinted by their content (SHA-256), not their path or time stamp; files an
XML scene refers to are not hashed.
"""
import hashlib
import io
import json
import os
import zipfile

import numpy as np

from slc import fileio, samplers, scenes
from slc.errors import InputError
from slc.render import Accumulation, pass_seed

VERSION = 4  # 2: pass_means, the denoise parameter (AOV channels in the sum); 3: chosen; 4: pilot passes

#: Parameters that change the image, in the order a mismatch reports them: every sampler option
#: declared (``samplers.all_options``) is one.
PARAMETERS = ("scene", "sampler", "width", "height", "max_depth", "rr_depth", "hide_emitters", "spp_per_pass",
              *samplers.all_options(), "seed", "denoise")


#: What ``save`` writes and ``load`` needs.
_ARRAYS = ("version", "fingerprint", "total", "good", "passes", "spp", "seconds", "nonfinite", "pass_seeds",
           "pass_means", "chosen", "pilot_total", "pilot_weight", "pilot_passes")


def scene_identity(arg):
    """A built-in's name, or a file's name and content hash."""
    if scenes.is_builtin(arg):
        return f"built-in {arg}"
    h = hashlib.sha256()
    with open(arg, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return f"file {os.path.basename(arg)} (sha256 {h.hexdigest()[:16]})"


def fingerprint(config, sampler, size):
    """The parameters that make the image of a ``session.JobConfig`` (max_depth and hide_emitters
    resolved, as ``session.Job.config``) with ``sampler`` at ``size`` what it is (not spp or time)."""
    w, h = size
    return {"scene": scene_identity(config.scene), "sampler": sampler, "width": w, "height": h,
            "max_depth": config.max_depth, "rr_depth": config.rr_depth, "hide_emitters": config.hide_emitters,
            "spp_per_pass": config.spp_per_pass,
            **{name: config.options.get(name) for name in samplers.all_options()},
            "seed": config.seed, "denoise": bool(config.denoise)}


def save(path, acc, fp):
    seeds = np.array([pass_seed(fp["seed"], i) for i in range(acc.passes)], np.int64)
    buf = io.BytesIO()
    np.savez(buf, version=VERSION, fingerprint=json.dumps(fp, sort_keys=True), total=acc.total, good=acc.good,
             passes=acc.passes, spp=acc.spp, seconds=acc.seconds, nonfinite=acc.nonfinite, pass_seeds=seeds,
             pass_means=np.array(acc.pass_means, np.float64), chosen=acc.chosen or "",
             pilot_total=np.zeros(0) if acc.pilot_total is None else acc.pilot_total,
             pilot_weight=np.zeros(0) if acc.pilot_weight is None else acc.pilot_weight,
             pilot_passes=acc.pilot_passes)
    fileio.write_bytes(path, buf.getvalue(), ".npz")


def load(path, fp):
    """The accumulation saved at ``path``, or one InputError line saying why it can't be resumed."""
    if not os.path.isfile(path):
        raise InputError(f"no checkpoint to resume from at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in _ARRAYS}
        version, theirs, passes = int(d["version"]), json.loads(str(d["fingerprint"])), int(d["passes"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(f"cannot read checkpoint {path}: {type(e).__name__}: {e}") from None
    if version != VERSION:
        raise InputError(f"checkpoint {path} has format version {version}; this slc reads {VERSION}")
    diff = [f"{k} is {theirs.get(k)!r} there but {fp[k]!r} here" for k in PARAMETERS if theirs.get(k) != fp[k]]
    if diff:
        raise InputError(f"checkpoint {path} is from another render: {'; '.join(diff)} "
                         "(run without --resume to start over)")
    total, good = d["total"], d["good"]
    if not (passes > 0 and total.shape[:2] == (fp["height"], fp["width"]) == good.shape
            and np.all(np.isfinite(total)) and np.all(good <= passes) and d["pass_means"].shape == (passes,)):
        raise InputError(f"checkpoint {path} is corrupt (inconsistent sum, counts or size)")
    pilot_total, pilot_weight = d["pilot_total"], d["pilot_weight"]
    if pilot_total.size and not (pilot_total.shape == total.shape and pilot_weight.shape == good.shape
                                 and np.all(np.isfinite(pilot_total)) and np.all((pilot_weight >= 0) & (pilot_weight < 1))):
        raise InputError(f"checkpoint {path} is corrupt (inconsistent pilot passes)")
    if not np.array_equal(d["pass_seeds"], [pass_seed(fp["seed"], i) for i in range(passes)]):
        raise InputError(f"checkpoint {path} was written by a version of slc with other pass seeds")
    return Accumulation(total=total.astype(np.float64), good=good.astype(np.uint32), passes=passes,
                        spp=int(d["spp"]), seconds=float(d["seconds"]), nonfinite=int(d["nonfinite"]),
                        pass_means=[float(m) for m in d["pass_means"]], chosen=str(d["chosen"]) or None,
                        pilot_total=pilot_total.astype(np.float64) if pilot_total.size else None,
                        pilot_weight=pilot_weight.astype(np.float64) if pilot_total.size else None,
                        pilot_passes=int(d["pilot_passes"]))
