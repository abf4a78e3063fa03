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


def pass_variance(total, total_sq, n):
    """The variance of one pass's pixel value, estimated per pixel and RGB channel from the sums of
    ``n`` >= 2 passes' values and their squares, averaged over the image (unbiased per pixel)."""
    total, total_sq = np.asarray(total, np.float64)[..., :3], np.asarray(total_sq, np.float64)[..., :3]
    return float((np.maximum(total_sq - total ** 2 / n, 0.0) / (n - 1)).mean())


def rmse_at_1s(pixel_variance, pass_seconds):
    """The RMSE of an unbiased sampler after one second of passes: sqrt(variance of a pass x its seconds)."""
    return float(np.sqrt(pixel_variance * pass_seconds))
