"""Error metrics against a reference image."""
import numpy as np

#: Rec. 709 luminance weights of linear RGB: one definition for lights, VPLs and metrics.
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def rmse(img, ref, exposure=1.0):
    """Root-mean-square error over every pixel and RGB channel, in linear radiance x ``exposure``."""
    a, b = np.asarray(img, np.float64)[..., :3] * exposure, np.asarray(ref, np.float64)[..., :3] * exposure
    if a.shape != b.shape:
        raise ValueError(f"image {a.shape[:2]} and reference {b.shape[:2]} differ in size")
    return float(np.sqrt(np.mean((a - b) ** 2)))
