"""Progressive rendering: passes of a few samples per pixel, accumulated in float64.

A pass is one ``mi.render`` call with its own seed; before it the light sampler gets
``begin_pass`` (stochastic light culling draws new ranges and refits its tree there). Passes are
independent, so their mean converges to the expectation whatever the per-pass correlation.
The loop stops after ``spp`` samples or ``seconds``, or at SIGINT / SIGTERM after the pass in
flight; the caller then writes what finished.
"""
import math
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from slc.backend import dr, mi


@dataclass
class Accumulation:
    """Running sum of pass images; ``mean()`` is the estimate so far."""
    total: np.ndarray = None
    passes: int = 0
    spp: int = 0
    seconds: float = 0.0
    nonfinite: int = 0                       # samples dropped because they were NaN/Inf
    pass_seconds: list = field(default_factory=list)
    kernels_compiled: list = field(default_factory=list)  # JIT kernels compiled in each pass
    interrupted: str = None                  # signal name when a signal ended the run

    def add(self, img, spp, seconds, compiled):
        img = np.asarray(img, np.float64)
        bad = ~np.isfinite(img)
        if bad.any():
            self.nonfinite += int(np.any(bad, axis=-1).sum())
            img = np.where(bad, 0.0, img)
        self.total = img if self.total is None else self.total + img
        self.passes += 1
        self.spp += spp
        self.seconds += seconds
        self.pass_seconds.append(seconds)
        self.kernels_compiled.append(compiled)

    def mean(self):
        return self.total / max(self.passes, 1)


@contextmanager
def graceful_stop():
    """Turn SIGINT / SIGTERM into a flag checked between passes (a second signal aborts)."""
    state = {"stop": None}

    def handler(signum, frame):
        if state["stop"] is not None:
            raise KeyboardInterrupt
        state["stop"] = signal.Signals(signum).name

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _compiled_kernels():
    """JIT kernels compiled (not taken from the cache) since the last call."""
    return sum(1 for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT and not k.get("cache_hit"))


def render(scene, integrator, spp=None, seconds=None, seed=0, spp_per_pass=1, progress=True,
           acc=None, on_pass=None):
    """Render passes until ``spp`` samples per pixel or ``seconds`` of rendering; -> Accumulation.

    ``acc`` continues an earlier accumulation (resume); ``on_pass(acc)`` runs after each pass.
    """
    if (spp is None) == (seconds is None):
        raise ValueError("give exactly one of spp and seconds")
    acc = acc or Accumulation()
    target = math.ceil(spp / spp_per_pass) if spp is not None else None
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()  # clear
    bar = tqdm(total=target, disable=not progress, unit="pass", desc="render", leave=False) if target is not None \
        else tqdm(total=seconds, disable=not progress, desc="render", leave=False,
                  bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s {postfix}")
    with graceful_stop() as stop:
        start, done = time.perf_counter(), 0
        while stop["stop"] is None:
            if target is not None and done >= target:
                break
            if seconds is not None and time.perf_counter() - start >= seconds:
                break
            t0 = time.perf_counter()
            index = acc.passes
            integrator.begin_pass(seed, index)
            img = mi.render(scene, integrator=integrator, spp=spp_per_pass, seed=_pass_seed(seed, index))
            img = np.array(img)  # forces evaluation
            dt = time.perf_counter() - t0
            acc.add(img, spp_per_pass, dt, _compiled_kernels())
            done += 1
            bar.update(1 if target is not None else min(dt, max(0.0, seconds - bar.n)))
            bar.set_postfix_str(f"{acc.spp} spp", refresh=False)
            if on_pass:
                on_pass(acc)
    bar.close()
    acc.interrupted = stop["stop"]
    return acc


def _pass_seed(seed, index):
    """Distinct sampler seed per (seed, pass); stays a Python int so kernels are reused."""
    return (int(seed) * 1_000_003 + int(index)) & 0x7FFFFFFF
