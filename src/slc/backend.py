"""The single place that picks the Mitsuba variant and the thread count, and how numpy data and
packed records are laid out in Dr.Jit memory (``upload``, ``records``, ``shifted``, ``with_slack``).

``cuda_ad_rgb`` when a CUDA GPU works, else ``llvm_ad_rgb``; ``SLC_VARIANT`` overrides and
``SLC_THREADS`` sets the CPU thread count. Every other module does ``from slc.backend import mi, dr``.
"""
import os

import drjit as dr
import numpy as np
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


def upload(cls, values):
    """``cls(values)`` from a numpy array placed at a 64-byte boundary first. The kernels that read
    an array are compiled for the alignment Dr.Jit sees for its memory, so an array uploaded anew
    every pass (SLC's ranges) or frame (the VPLs) at whatever alignment numpy gave it recompiled
    those kernels now and then (``tests/test_kernels.py`` caught it); ``dr.copy`` did not help."""
    values = np.ascontiguousarray(values)
    buf = np.empty(values.nbytes + 64, np.uint8)
    start = -buf.ctypes.data % 64
    aligned = buf[start:start + values.nbytes].view(values.dtype)
    aligned[...] = values.ravel()
    return cls(aligned)


def columns(cls, values):
    """The k columns of an (N, k) numpy array as k ``cls`` arrays: one ``upload`` of the rows as they
    are, split on the device (numpy's strided column copies cost several times more)."""
    values = np.ascontiguousarray(values)
    n, k = values.shape
    flat, i = upload(cls, values.ravel()), dr.arange(mi.UInt32, n) * k
    return tuple(dr.gather(cls, flat, i + c) for c in range(k))


def records(floats, pad=0):
    """Up to eight mi.Float arrays as one array of 4-float records (8-float ones for more than
    four; missing values 0), with ``pad`` zero records before and after: one packet gather
    (``dr.gather(mi.Vector4f, ...)``, ``dr.gather(mi.ArrayXf, ..., shape=(8, n))``) then reads a
    record from one or two cache lines, where separate arrays cost a gather each (and a scalar gather
    is several times slower than a packet one on a CPU). Only the padding is zeroed: a zero-filled
    array that is then overwritten costs twice the writes."""
    n, size = dr.width(floats[0]), 4 if len(floats) <= 4 else 8
    record = mi.Vector4f if size == 4 else mi.ArrayXf
    out = dr.empty(mi.Float, size * (n + 2 * pad))
    if pad:  # first, so that the records' scatter stays pending and joins the kernel that evaluates them
        k = dr.arange(mi.UInt32, 2 * pad)
        dr.scatter(out, record(*[mi.Float(0.0)] * size), dr.select(k < pad, k, k + n))
    dr.scatter(out, record(*(list(floats) + [mi.Float(0.0)] * (size - len(floats)))), dr.arange(mi.UInt32, n) + pad)
    return out


def shifted(x, start, width):
    """``x[start : start + width]`` (vectors component by component). On the CPU it is a view of x's
    memory: no copy, and a kernel reads it with vector loads, where a gather at ``arange + start``
    costs ~20x as much on this CPU (scalar gathers are slow here, docs/architecture.md). Elsewhere
    (CUDA) a gather, which is cheap there."""
    if dr.depth_v(x) > 1:
        return type(x)(*(shifted(c, start, width) for c in x))
    if not 0 <= start <= start + width <= dr.width(x):
        raise IndexError(f"lanes {start}..{start + width} of an array of {dr.width(x)}")
    if dr.backend_v(x) == dr.JitBackend.LLVM:
        return type(x)(np.asarray(x)[start:start + width])  # the view keeps x's memory alive
    return dr.gather(type(x), x, dr.arange(mi.UInt32, width) + start)


def with_slack(x, pad, have=0):
    """``x`` (``have`` lanes of slack, then its n lanes, then ``have`` more) with ``pad`` lanes of
    slack on both sides: a view when it has them, else a copy with ``pad`` zero (False) lanes before
    and after (one masked gather). Neighbours up to ``pad`` lanes away are then ``shifted`` views."""
    if dr.depth_v(x) > 1:
        return type(x)(*(with_slack(c, pad, have) for c in x))
    n = dr.width(x) - 2 * have
    if have >= pad:
        return shifted(x, have - pad, n + 2 * pad)
    i = dr.arange(mi.Int32, n + 2 * pad) - (pad - have)
    return dr.gather(type(x), x, mi.UInt32(dr.maximum(i, 0)), (i >= have) & (i < n + have))
