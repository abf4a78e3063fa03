"""Figures people would rather look at than read: convergence curves."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from slc import fileio# noqa: E402


def convergence(curves, path, title=""):
    """Log-log RMSE against render time; ``curves`` maps a label to [(seconds, rmse), ...]."""
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=120)
    for label, pts in curves.items():
        pts = [(t, e) for t, e in pts if t > 0 and e > 0]
        if pts:
            ax.loglog(*zip(*pts), marker=".", label=label)
    ax.set_xlabel("render time [s]")
    ax.set_ylabel("RMSE")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fileio.write_figure(path, fig)
    plt.close(fig)
