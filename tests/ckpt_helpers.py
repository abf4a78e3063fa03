"""Helpers shared by the tests that watch a render's checkpoint from outside the process."""
import numpy as np


def passes_in(ckpt):
    """Passes held by the checkpoint at ``ckpt``; 0 while it is not written yet."""
    try:
        with np.load(ckpt) as z:
            return int(z["passes"])
    except (OSError, ValueError, KeyError):  # not written yet
        return 0
