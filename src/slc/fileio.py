"""Atomic output: EXR (linear), PNG (tonemapped sRGB), JSON. Nothing is ever half-written.

Each writer writes to a temporary file in the target directory and renames it over the target
(``os.replace`` is atomic on POSIX), so an interrupted run leaves either the old file or the new.
"""
import json
import os
import tempfile

import numpy as np

from slc.backend import mi
from slc.errors import InputError


def ensure_writable_dir(path):
    """Create the directory of ``path`` (or ``path`` itself when it is a directory) or fail clearly."""
    d = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(d, exist_ok=True)
    except OSError as e:
        raise InputError(f"cannot create output directory {d}: {e.strerror}") from None
    if not os.access(d, os.W_OK):
        raise InputError(f"output directory {d} is not writable")
    return d


def check_writable(path):
    """Fail now, not after hours of rendering, when ``path`` can't be written; create nothing."""
    if os.path.isdir(path):
        raise InputError(f"cannot write {path}: it is a directory")
    d = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(d):
        d = os.path.dirname(d)
    if not os.path.isdir(d):
        raise InputError(f"cannot write {path}: {d} is not a directory")
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(f"cannot write {path}: directory {d} is not writable")


def _atomic(path, write, suffix):
    d = ensure_writable_dir(path)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def tonemap(img, exposure=1.0):
    """Linear RGB -> 8-bit sRGB after scaling by the exposure (clamped, no curve beyond sRGB)."""
    x = np.clip(np.nan_to_num(np.asarray(img, np.float64)[..., :3] * exposure), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (srgb * 255.0 + 0.5).astype(np.uint8)


def write_exr(path, img):
    arr = np.ascontiguousarray(np.asarray(img, np.float32)[..., :3])
    _atomic(path, lambda t: mi.Bitmap(arr, pixel_format=mi.Bitmap.PixelFormat.RGB).write(t), ".exr")


def write_png(path, img, exposure=1.0):
    arr = tonemap(img, exposure)
    _atomic(path, lambda t: mi.Bitmap(arr, pixel_format=mi.Bitmap.PixelFormat.RGB).write(t), ".png")


def write_json(path, obj):
    def w(t):
        with open(t, "w") as f:
            json.dump(obj, f, indent=2, allow_nan=False)
            f.write("\n")
    _atomic(path, w, ".json")


def write_bytes(path, data, suffix=""):
    def w(t):
        with open(t, "wb") as f:
            f.write(data)
    _atomic(path, w, suffix)


def read_exr(path):
    """Read an EXR (or any format mi.Bitmap reads) as float32 RGB, or fail with InputError."""
    if not os.path.isfile(path):
        raise InputError(f"image not found: {path}")
    try:
        bmp = mi.Bitmap(path).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, False)
    except Exception as e:  # noqa: BLE001 - mi.Bitmap raises RuntimeError with a long message
        raise InputError(f"cannot read image {path}: {str(e).splitlines()[0]}") from None
    return np.array(bmp, dtype=np.float32)


def write_figure(path, fig):
    """A matplotlib figure as PNG, atomically."""
    _atomic(path, lambda t: fig.savefig(t, format="png"), ".png")
