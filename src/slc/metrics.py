"""Error metrics against a reference image."""
import numpy as np


def rmse(img, ref):
    """Root-mean-square error over every pixel and RGB channel, in linear radiance."""
    a, b = np.asarray(img, np.float64)[..., :3], np.asarray(ref, np.float64)[..., :3]
    if a.shape != b.shape:
        raise ValueError(f"image {a.shape[:2]} and reference {b.shape[:2]} differ in size")
    return float(np.sqrt(np.mean((a - b) ** 2)))
