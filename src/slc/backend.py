"""The single place that picks the Mitsuba variant and the thread count.

``cuda_ad_rgb`` when a CUDA GPU works, else ``llvm_ad_rgb``; ``SLC_VARIANT`` overrides and
``SLC_THREADS`` sets the CPU thread count. Every other module does ``from slc.backend import mi, dr``.
"""
import os

import drjit as dr
import mitsuba as mi

_CANDIDATES = ("cuda_ad_rgb", "llvm_ad_rgb")


def _try(variant: str) -> bool:
    try:
        mi.set_variant(variant)
        # A variant can be selected while its JIT backend is unusable: force one kernel.
        dr.eval(mi.Float(1.0) + 1.0)
        return True
    except Exception:  # noqa: BLE001 - any failure means "not this variant"
        return False


def init(variant: str | None = None, threads: int | str | None = None) -> str:
    """Select the variant (once) and return its name."""
    if mi.variant() is not None and variant in (None, mi.variant()):
        return mi.variant()
    wanted = variant or os.environ.get("SLC_VARIANT")
    if wanted:
        if not _try(wanted):
            raise RuntimeError(f"Mitsuba variant {wanted!r} is not usable on this machine")
    elif not any(_try(v) for v in _CANDIDATES):
        raise RuntimeError("neither cuda_ad_rgb nor llvm_ad_rgb works; is libLLVM >= 16 installed?")
    threads = threads or os.environ.get("SLC_THREADS")
    if threads:
        dr.set_thread_count(int(threads))
    return mi.variant()


init()
