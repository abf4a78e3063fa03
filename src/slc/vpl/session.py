"""One ``slc vpl`` run from a frozen ``VplRun``: frames of a ``pipeline.Renderer``, their images and vpl.json.

Writes to ``out``: ``indirect_raw`` (indirect light before filtering, the interleave pattern
visible), ``indirect_filtered``, ``final`` (direct + albedo x indirect) and ``reference`` (the
exact VPL sum), each as EXR and PNG, and ``vpl.json`` (its keys: docs/vpl.md, "Outputs"). With
``frames`` > 1 the spot light sweeps and ``animation.gif`` shows the frames, each with new xi
(and its flicker). Bad input is one ``InputError`` before anything is rendered or written.
"""
from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from slc import args as A
from slc import fileio, metrics, ranges, scenes
from slc.errors import InputError
from slc.vpl import pipeline, rsm

#: Rough bytes per pixel of all frame buffers (G-buffer, reordered copies, images, reference).
BYTES_PER_PIXEL = 600


@dataclass(frozen=True)
class VplRun:
    scene: str                            # built-in name or scene file with a spot light
    settings: pipeline.Settings
    out: str                              # output directory
    res: Optional[tuple[int, int]] = None  # None: the scene's own film size
    frames: int = 1                       # new xi each; > 1: the spot light sweeps by ``sweep``
    sweep: float = 25.0                   # degrees (0: a static scene)
    warmup: int = 1                       # untimed frames first (JIT compilation)
    reference: bool = True                # the exact VPL sum (its cost is pixels x VPLs)
    progress: bool = True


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


def renderer_for(run: VplRun) -> pipeline.Renderer:
    """The checked renderer of ``run``: an InputError for bad settings or too little memory."""
    s = run.settings
    rsm.rsm_resolution(s.vpls)  # validates the VPL count before any work
    if not math.isfinite(run.sweep):
        raise InputError(f"--sweep must be a finite angle in degrees, got {run.sweep}")
    try:
        ranges.alpha_from_tolerance(1.0, s.tolerance, s.exposure)
    except ValueError as e:
        raise InputError(str(e)) from None
    if run.res is not None:
        A.check_resolution(*run.res, BYTES_PER_PIXEL, "VPL render")
    renderer = pipeline.Renderer(scenes.load(run.scene, run.res), s)
    A.check_resolution(renderer.width, renderer.height, BYTES_PER_PIXEL, "VPL render")
    _check_memory(renderer, s.vpls)
    return renderer


def render_files(run: VplRun) -> dict[str, Any]:
    """Render ``run``'s frames and write its images and vpl.json; -> the JSON's dict."""
    from tqdm import tqdm
    s = run.settings
    renderer = renderer_for(run)
    out = run.out.rstrip("/") or "."
    fileio.check_writable(f"{out}/vpl.json")
    exposure = s.exposure

    def spot_at(k):
        a = math.radians(run.sweep) * math.sin(2 * math.pi * k / run.frames) if run.frames > 1 else 0.0
        return renderer.spot.swept(a)

    steps = run.warmup + run.frames * (2 if run.reference else 1)
    bar = tqdm(total=steps, desc=f"vpl {s.method}", unit="step", disable=not run.progress)
    for k in range(run.warmup):
        renderer.frame(spot_at(0), index=run.frames + k)
        bar.update()
    records, finals, first = [], [], None
    for k in range(run.frames):
        f = renderer.frame(spot_at(k), index=k)
        bar.update()
        err = None
        if run.reference:
            ref_indirect, ref_final = renderer.exact(spot_at(k))
            err = metrics.rmse(f.final, ref_final, exposure)
            bar.update()
        if first is None:
            first = (f, ref_final if run.reference else None)
        finals.append(f.final)
        records.append({"frame": k, "timings_ms": f.timings_ms, "rmse": err, "vpls": f.vpls,
                        "lights_per_pixel": f.lights_per_pixel, "list_entries_per_pixel": f.list_per_pixel})
    bar.close()

    f, ref_final = first
    images = {name: _write(out, name, img, exposure)
              for name, img in (("indirect_raw", f.raw), ("indirect_filtered", f.filtered), ("final", f.final))}
    if ref_final is not None:
        images["reference"] = _write(out, "reference", ref_final, exposure)
    if run.frames > 1:
        fileio.write_bytes(f"{out}/animation.gif", _gif(finals, exposure), ".gif")
        images["animation"] = "animation.gif"

    def mean(key):
        vals = [r[key] for r in records]
        return None if any(v is None for v in vals) else float(np.mean(vals))

    timings = {k: float(np.mean([r["timings_ms"][k] for r in records])) for k in records[0]["timings_ms"]}
    info = {
        "scene": run.scene, "vpls": records[0]["vpls"], "rsm_resolution": renderer.rsm_res,
        "candidate_rsm_resolution": renderer.candidate_rsm_res if s.resample else None,
        "method": s.method, "culling": s.culling, "interleave": s.interleave,
        "denoise": s.denoise, "denoiser": s.denoiser, "vpl_shadows": s.vpl_shadows, "xi": s.xi,
        "resample": s.resample,
        "width": renderer.width, "height": renderer.height, "tolerance": s.tolerance, "exposure": exposure,
        "seed": s.seed, "min_distance": renderer.min_distance_value, "clamp_scale": f.clamp_scale,
        "timings_ms": timings, "rmse": mean("rmse"), "rmse_of": "final image x exposure vs the exact VPL sum",
        "lights_per_pixel": mean("lights_per_pixel"), "list_entries_per_pixel": mean("list_entries_per_pixel"),
        "flicker": pipeline.flicker(finals, exposure),
        "flicker_of": "mean |final_k - final_(k-1)| x exposure" + ("" if run.sweep == 0 else
                                                                     ", includes the spot light's motion (--sweep)"),
        "frames": records if run.frames > 1 else None, "images": images,
    }
    fileio.write_json(f"{out}/vpl.json", info)
    return info
