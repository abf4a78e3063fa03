"""The exact VPL sum (the reference of every method's RMSE), computed once per input and kept on disk.

Its cost is pixels x VPLs (minutes at 1920x1152 and 65,536 RSM texels), so ``slc vpl`` computes it
only on request and every caller (``slc vpl --reference`` / ``--compare``, ``slc reproduce``, the
benchmarks) reads it through this cache: a second method, run or benchmark on the same input pays
nothing. The key is everything the sum depends on (``key``); the method, culling, interleaving,
denoiser, tolerance, xi and seed do not change it (the RSM and the G-buffer are deterministic).
An entry is an EXR (the final image: direct + albedo x the exact sum) and a JSON beside it with its
key and the SHA-256 of its pixels; an entry that does not read back whole and equal is computed again.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from slc import fileio, scenes
from slc.backend import dr, mi
from slc.errors import InputError

#: Bumped when an entry's layout changes (the code that computes the sum is keyed by its source).
FORMAT = 1
#: The modules whose code computes the exact sum: an edit of any of them changes the key.
MODULES = ("slc.vpl.pipeline", "slc.vpl.rsm", "slc.vpl.gbuffer", "slc.vpl.materials", "slc.vpl.shade", "slc.vpl.tiles",
           "slc.vpl.ellipsoid", "slc.vpl.resample")


@dataclass(frozen=True)
class Reference:
    final: np.ndarray   # (H, W, 3) float32: direct + albedo x the exact VPL sum
    cached: bool        # read from the cache, not computed by this call
    seconds: float      # what computing it took (in this call, or in the run that cached it)
    path: str           # the entry's EXR


#: Samples per kernel of ``path_at_centres`` (its wavefront's memory).
PATH_LANES = 1 << 23


def path_at_centres(scene, spp, seed=1):
    """Mitsuba's own ``path`` (max_depth 3: direct light and one bounce, what the VPL sum converges
    to) through the pixel centres, the G-buffer's rays (a box-filtered film would differ at every
    edge): the independent reference that the VPL renderer is checked against. (H, W, 3) float64,
    in kernels of at most PATH_LANES samples (batch j seeded seed + j)."""
    sensor = scene.sensors()[0]
    w, h = (int(x) for x in sensor.film().crop_size())
    integrator = mi.load_dict({"type": "path", "max_depth": 3})
    per = max(1, min(spp, PATH_LANES // (w * h)))
    total = np.zeros((h, w, 3))
    for j, first in enumerate(range(0, spp, per)):
        n = min(per, spp - first)
        idx = dr.arange(mi.UInt32, w * h * n) // n
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f((mi.Float(idx % w) + 0.5) / w, (mi.Float(idx // w) + 0.5) / h),
                                   mi.Point2f(0.5))
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed + j, w * h * n)
        radiance, _, _ = integrator.sample(scene, sampler, mi.RayDifferential3f(ray))
        total += np.asarray(radiance, np.float64).T.reshape(h, w, n, 3).sum(2)
    return total / spp


def cache_dir(cache: Optional[str] = None) -> str:
    """``cache``, else ``$SLC_CACHE/vpl``, else ``$XDG_CACHE_HOME/slc/vpl``, else ``~/.cache/slc/vpl``."""
    if cache:
        return cache
    if os.environ.get("SLC_CACHE"):
        return os.path.join(os.environ["SLC_CACHE"], "vpl")
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "slc", "vpl")


def check_cache(cache: Optional[str] = None) -> str:
    """The cache directory, or an InputError now (before any rendering) when it cannot be written."""
    d = cache_dir(cache)
    try:
        fileio.check_writable(os.path.join(d, "entry.exr"))
    except InputError as e:
        raise InputError(f"reference cache (--cache DIR or SLC_CACHE): {e}") from None
    return d


def _value_hash(value) -> str:
    a = np.asarray(value)
    if a.dtype == object:
        return hashlib.sha256(repr(value).encode()).hexdigest()
    return hashlib.sha256(f"{a.dtype}{a.shape}".encode() + np.ascontiguousarray(a).tobytes()).hexdigest()


def scene_fingerprint(scene) -> str:
    """SHA-256 of every parameter Mitsuba exposes (meshes, transforms, materials, textures, emitters,
    sensor): covers what a scene file references (meshes, images) and built-in scenes whose
    generating code changed. Mitsuba's traversal order varies between loads and unnamed objects are
    named by their address, so each object's parameters are hashed apart and the objects sorted."""
    params, objects = mi.traverse(scene), {}
    for k in params.keys():
        top, _, rest = k.partition(".")
        objects.setdefault(top, []).append((re.sub(r"object_\d+", "object", rest), _value_hash(params[k])))
    parts = sorted((re.sub(r"object_\d+", "object", top), repr(sorted(v))) for top, v in objects.items())
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def _source(arg) -> dict:
    """A scene file by absolute path and content hash; a built-in by name."""
    if scenes.is_builtin(arg):
        return {"builtin": arg}
    path = os.path.abspath(arg)
    with open(path, "rb") as f:
        return {"file": path, "sha256": hashlib.sha256(f.read()).hexdigest()}


def _code() -> dict:
    import importlib
    h = hashlib.sha256()
    for name in MODULES:
        with open(importlib.import_module(name).__file__, "rb") as f:
            h.update(f.read())
    return {"sha256": h.hexdigest(), "mitsuba": mi.__version__, "drjit": dr.__version__, "variant": mi.variant()}


def key(renderer, scene_arg, spot) -> dict:
    """Everything the exact sum of ``renderer`` (a ``pipeline.Renderer``) under ``spot`` depends on."""
    s = renderer.s
    return {"format": FORMAT, "scene": _source(scene_arg), "scene_parameters": scene_fingerprint(renderer.scene),
            "width": renderer.width, "height": renderer.height, "rsm_resolution": renderer.candidate_rsm_res,
            "spot": {"position": spot.position.tolist(), "frame": np.asarray(spot.frame).tolist(),
                     "cutoff": spot.cutoff, "beam_width": spot.beam_width, "intensity": spot.intensity.tolist()},
            "min_distance": renderer.min_distance_value, "vpl_shadows": s.vpl_shadows, "code": _code()}


def _digest(k) -> str:
    return hashlib.sha256(json.dumps(k, sort_keys=True).encode()).hexdigest()[:32]


def _pixels_sha(img) -> str:
    return hashlib.sha256(np.ascontiguousarray(img, np.float32).tobytes()).hexdigest()


def _read(stem, k, shape) -> Optional[tuple[np.ndarray, float]]:
    """The entry's image and compute seconds, or None when it is missing, partial or not this key's."""
    try:
        with open(stem + ".json") as f:
            meta = json.load(f)
        if meta.get("key") != k:
            return None
        img = fileio.read_exr(stem + ".exr")
    except (OSError, ValueError, InputError):
        return None
    if img.shape != shape or not np.all(np.isfinite(img)) or _pixels_sha(img) != meta.get("pixels_sha256"):
        return None
    return img, float(meta.get("seconds", 0.0))


def exact(renderer, scene_arg, spot=None, cache: Optional[str] = None, progress=True, stride=1) -> Reference:
    """The final image with the exact VPL sum for ``renderer`` under ``spot`` (default: the scene's):
    read from the cache directory (``cache_dir(cache)``) or computed (a tqdm bar over pixel rows
    when ``progress``) and stored there. ``stride`` > 1: on every stride-th pixel only
    (``pipeline.Renderer.exact``)."""
    spot = spot or renderer.spot
    k = key(renderer, scene_arg, spot)
    if stride != 1:
        k["stride"] = stride
    stem = os.path.join(cache_dir(cache), _digest(k))
    shape = (len(range(stride // 2, renderer.height, stride)), len(range(stride // 2, renderer.width, stride)), 3)
    hit = _read(stem, k, shape)
    if hit is not None:
        return Reference(hit[0], True, hit[1], stem + ".exr")
    from tqdm import tqdm
    with tqdm(total=shape[0] * shape[1], desc="exact VPL sum", unit="px", unit_scale=True,
              leave=False, disable=not progress) as bar:
        t = time.perf_counter()
        _, final = renderer.exact(spot, on_pixels=bar.update, stride=stride)
        seconds = time.perf_counter() - t
    final = np.ascontiguousarray(final, np.float32)
    fileio.write_exr(stem + ".exr", final)
    fileio.write_json(stem + ".json", {"key": k, "pixels_sha256": _pixels_sha(final), "seconds": seconds})
    return Reference(final, False, seconds, stem + ".exr")
