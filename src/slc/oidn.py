"""Denoising of a finished render with Intel Open Image Denoise (the ``pyoidn`` package).

OIDN's RT filter is given the noisy HDR colour and, as guides, the first-hit albedo and normal
that the same passes accumulated (``slc_path_aov``: channels 3-5 and 6-8 of the sum), as Blender
and Cycles do. The guides are noisy too (anti-aliasing, depth of field), so OIDN prefilters them
(``clean_aux`` false). The noisy image is unbiased; the denoised one is not: it trades variance for
bias, and its RMSE against a reference measures both. ``pyoidn`` is imported only here and only
when ``--denoise`` is asked for, so rendering never depends on it.
"""
import os

import numpy as np

from slc.errors import InputError


def require():
    """Load pyoidn now (before hours of rendering), or fail with one line."""
    try:
        import pyoidn
    except (ImportError, OSError) as e:
        raise InputError(f"--denoise needs Intel Open Image Denoise, which cannot load here "
                         f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'not installed'}); "
                         "install it with pip install pyoidn, or render without --denoise") from None
    return pyoidn


def denoise(mean: np.ndarray) -> np.ndarray:
    """(H, W, 9) mean of colour, albedo and normal -> (H, W, 3) denoised colour (float32)."""
    if mean.shape[-1] != 9:
        raise ValueError(f"expected colour, albedo and normal channels, got {mean.shape[-1]} channels")
    ch = np.ascontiguousarray(np.asarray(mean, np.float32))
    color = np.maximum(ch[..., 0:3], 0.0)  # HDR input must be non-negative
    albedo = np.clip(ch[..., 3:6], 0.0, 1.0)
    normal = np.clip(ch[..., 6:9], -1.0, 1.0)
    return require().denoise(np.ascontiguousarray(color), np.ascontiguousarray(albedo),
                             np.ascontiguousarray(normal), hdr=True)


def denoised_path(path: str) -> str:
    """OUT.exr -> OUT-denoised.exr (the noisy image stays at OUT)."""
    stem, ext = os.path.splitext(path)
    return f"{stem}-denoised{ext}"
