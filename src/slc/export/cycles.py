"""Run Cycles on a described scene from slc's interpreter: find a Python that has ``bpy`` and run
``slc.export.blender`` in it as a subprocess (bpy 5.0.1 pins numpy < 2, slc numpy 2.4.6, so they
live in two environments; see docs/cycles.md for the two-line install).
"""
import json
import os
import subprocess
import sys
import tempfile

from slc.errors import InputError

#: Where slc's own sources are, put on the bpy interpreter's path (it has no slc installed).
SRC = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MISSING = ("Cycles needs bpy (Blender 5.0.1 as a Python module): give --blender-python or set "
           "SLC_BLENDER_PYTHON to a Python 3.11 with `pip install bpy==5.0.1` (see docs/cycles.md)")


def _has_bpy(python: str) -> bool:
    try:
        return subprocess.run([python, "-c", "import bpy"], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def find_python(explicit: str = None) -> str:
    """The interpreter to run Blender in: ``explicit``, else $SLC_BLENDER_PYTHON, else this one.
    Raises InputError (one line) when it cannot import bpy."""
    python = explicit or os.environ.get("SLC_BLENDER_PYTHON") or sys.executable
    if not _has_bpy(python):
        raise InputError(f"{python} cannot import bpy. " + MISSING)
    return python


def run(python: str, description_npz: str, jobs: list, log: str = None) -> list:
    """Render ``jobs`` (see ``slc.export.blender``) on the described scene; -> one result per job."""
    with tempfile.TemporaryDirectory() as tmp:
        jobs_path, results_path = os.path.join(tmp, "jobs.json"), os.path.join(tmp, "results.json")
        with open(jobs_path, "w") as f:
            json.dump(jobs, f)
        env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
        p = subprocess.run([python, "-m", "slc.export.blender", description_npz, jobs_path, results_path],
                           capture_output=True, text=True, env=env)
        if log:
            with open(log, "a") as f:
                f.write(p.stdout + p.stderr)
        if p.returncode != 0:
            last = (p.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"Cycles failed (exit {p.returncode}): {last}")
        with open(results_path) as f:
            return json.load(f)
