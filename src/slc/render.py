"""Progressive rendering: passes of a few samples per pixel, accumulated in float64.

A pass is one ``mi.render`` call with its own seed; before it the light sampler gets
``begin_pass`` (stochastic light culling draws new ranges and refits its tree there). Passes are
independent, so their mean converges to the expectation whatever the per-pass correlation.
The loop stops after ``spp`` samples or ``seconds``, or at SIGINT / SIGTERM after the pass in
flight; the caller then writes what finished. Pass ``i`` always gets the same seeds (from the
seed and ``i``), so continuing an accumulation of P passes from a checkpoint renders passes P, P+1,
... exactly as an uninterrupted run would; ``render_passes`` renders any list of pass indices the
same way (a Dask worker's block, see ``slc.cluster``), and ``Accumulation.merge`` adds such a block.
"""
from __future__ import annotations

import math
import os
import signal
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional, Sequence, Union

import numpy as np
from tqdm import tqdm

from slc import metrics
from slc.backend import dr, mi

#: Share of a ``seconds`` budget that ``auto``'s pilot passes take (all candidates together).
PILOT_SHARE = 0.05
#: Pilot passes per candidate: at least MIN (two for a variance, one more to time after compilation);
#: exactly PILOT_PASSES for a render of a number of samples; at most MAX.
MIN_PILOT_PASSES, PILOT_PASSES, MAX_PILOT_PASSES = 3, 4, 16
#: Candidates whose pilot rmse@1s is within this factor of the best get more pilot passes (a few
#: passes can underestimate a heavy-tailed sampler's rmse@1s by 2x and more: docs/auto.md).
CONTENTION = 3.0
#: The first pilot pass index: far above any image pass, below 2^31 with every seed's offset.
PILOT_INDEX = 1 << 30

#: ``graceful_stop``'s state: ``stop`` (the first signal's name, or None) and ``in_pass``.
StopState = dict


@dataclass
class Accumulation:
    """Running sum of pass images; ``mean()`` is the estimate so far.

    A pixel whose pass value is NaN or Inf is dropped from that pass (a bug guard: one bad sample
    must not blacken or whiten a pixel for good); ``good`` counts each pixel's kept passes and is
    its divisor, and ``nonfinite`` counts the dropped pixel-passes (each holds ``spp_per_pass``
    samples; with one sample per pass and the box filter it is the number of bad samples).
    ``pass_means`` holds each pass's image mean m_p (over kept pixels and RGB); the pass swing is
    their relative standard deviation s(m) / mean(m). Channels after RGB are AOVs (``--denoise``).
    """
    total: Optional[np.ndarray] = None       # (H, W, C) float64 sum of kept pass values
    good: Optional[np.ndarray] = None        # (H, W) passes kept per pixel
    passes: int = 0
    spp: int = 0
    seconds: float = 0.0
    nonfinite: int = 0
    pass_seconds: list = field(default_factory=list)
    kernels_compiled: list = field(default_factory=list)  # JIT kernels compiled in each pass
    pass_means: list = field(default_factory=list)
    workers: dict = field(default_factory=dict)  # passes per Dask worker in this run (not checkpointed)
    interrupted: Optional[str] = None        # signal name when a signal ended the run
    chosen: Optional[str] = None             # the sampler ``auto`` chose for these passes (checkpointed)
    pilot_total: Optional[np.ndarray] = None   # (H, W, C) sum of w_t x pilot pass t in the image (``add_pilot``)
    pilot_weight: Optional[np.ndarray] = None  # (H, W) sum of w_t over the pilot passes kept per pixel
    pilot_passes: int = 0                      # pilot passes in the image (not in ``passes``: no pass index)

    def _kept(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the pass with its non-finite pixels zeroed, the mask of its finite pixels)."""
        img = np.asarray(img, np.float64)
        ok = np.all(np.isfinite(img), axis=-1)
        if not ok.all():
            self.nonfinite += int(np.count_nonzero(~ok))
            img = np.where(ok[..., None], img, 0.0)
        return img, ok

    def add(self, img: np.ndarray, spp: int, seconds: float, compiled: int) -> None:
        img, ok = self._kept(img)
        if self.total is None:
            self.total, self.good = np.zeros_like(img), np.zeros(ok.shape, np.uint32)
        self.total += img
        self.good += ok
        self.passes += 1
        self.spp += spp
        self.seconds += seconds
        self.pass_seconds.append(seconds)
        self.kernels_compiled.append(compiled)
        self.pass_means.append(float(img[ok][:, :3].mean()) if ok.any() else 0.0)

    def merge(self, block: Accumulation) -> None:
        """Add ``block``, the accumulation of the passes that follow this one's (its ``seconds``
        are not added: with workers in parallel the caller counts wall-clock time)."""
        if self.total is None:
            self.total, self.good = np.zeros_like(block.total), np.zeros_like(block.good)
        self.total += block.total
        self.good += block.good
        self.passes += block.passes
        self.spp += block.spp
        self.nonfinite += block.nonfinite
        self.pass_seconds += block.pass_seconds
        self.kernels_compiled += block.kernels_compiled
        self.pass_means += block.pass_means

    def add_pilot(self, img: np.ndarray, weight: float, spp: int) -> None:
        """A pilot pass in the image with ``weight``, fixed before the pass was rendered (``choose``)."""
        img, ok = self._kept(img)
        if self.pilot_total is None:
            self.pilot_total, self.pilot_weight = np.zeros_like(img), np.zeros(ok.shape, np.float64)
        self.pilot_total += weight * img
        self.pilot_weight += weight * ok
        self.pilot_passes += 1
        self.spp += spp

    def mean(self) -> np.ndarray:
        """The image: the mean of the passes, or with pilot passes (weights w_t, W = sum w_t per
        pixel) sum_t w_t I_t + (1 - W) x the mean of the passes; a pixel that no pass but the
        pilot's kept (an interrupted pilot) is their weighted mean."""
        if self.pilot_total is None:
            return self.total / np.maximum(self.good, 1)[..., None]
        W = self.pilot_weight[..., None]
        alone = self.pilot_total / np.maximum(W, 1e-300)
        if self.total is None:
            return alone
        return np.where(self.good[..., None] > 0,
                        self.pilot_total + (1.0 - W) * self.total / np.maximum(self.good, 1)[..., None], alone)

    def pass_mean_rel_std(self) -> Optional[float]:
        """s(m) / |mean(m)| over the recorded pass means m_p; None below two passes or at mean 0."""
        m = np.asarray(self.pass_means, np.float64)
        if len(m) < 2 or m.mean() == 0:
            return None
        return float(m.std(ddof=1) / abs(m.mean()))


@contextmanager
def graceful_stop() -> Iterator[StopState]:
    """Turn SIGINT / SIGTERM into a flag checked between passes; a second signal aborts.

    The abort is a KeyboardInterrupt (atomic writers then remove their temporary files), except
    during a pass (``state["in_pass"]``): Dr.Jit turns an exception raised inside its traced code
    into a RuntimeError with a traceback, so there the process exits at once, writing nothing.
    """
    state = {"stop": None, "in_pass": False}

    def handler(signum, frame):
        signal_arrived(state, signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def signal_arrived(state: StopState, name: str) -> None:
    """The first signal asks for a stop after the pass in flight; a second one aborts."""
    if state["stop"] is None:
        state["stop"] = name
    elif state["in_pass"]:
        os.write(2, b"slc: interrupted\n")
        os._exit(130)
    else:
        raise KeyboardInterrupt


def _compiled_kernels():
    """JIT kernels new to this process since the last call: compiled, or loaded from Dr.Jit's disk
    cache (a disk hit still means a kernel whose IR this process had not seen)."""
    return sum(1 for k in dr.kernel_history()
               if k.get("type") == dr.KernelType.JIT and (not k.get("cache_hit") or k.get("cache_disk")))


def render(scene: mi.Scene, integrator: mi.SamplingIntegrator, spp: Optional[int] = None,
           seconds: Optional[float] = None, seed: int = 0, spp_per_pass: int = 1, progress: bool = True,
           acc: Optional[Accumulation] = None, on_pass: Optional[Callable[[Accumulation], None]] = None,
           stop: Optional[StopState] = None) -> Accumulation:
    """Render passes until ``spp`` samples per pixel in all or ``seconds`` more; -> Accumulation.

    ``acc`` continues an earlier accumulation (resume: its passes count towards ``spp``);
    ``on_pass(acc)`` runs after each pass; ``stop`` is the state of a caller's ``graceful_stop``
    (so that a signal while the caller writes files is caught too), else the loop makes its own.
    """
    if (spp is None) == (seconds is None):
        raise ValueError("give exactly one of spp and seconds")
    acc = acc or Accumulation()
    target = math.ceil(spp / spp_per_pass) if spp is not None else None
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()  # clear
    with nullcontext(stop) if stop is not None else graceful_stop() as stop:
        start, first = time.perf_counter(), acc.passes
        choose(scene, integrator, seed, spp_per_pass, seconds, acc, progress, stop)  # counts towards ``seconds``
        bar = progress_bar(target, seconds, acc.passes, progress)
        while stop["stop"] is None:
            if target is not None and acc.passes >= target:
                break
            if seconds is not None and acc.passes > first and time.perf_counter() - start >= seconds:
                break  # a time limit always gets one pass
            t0 = time.perf_counter()
            stop["in_pass"] = True
            img = render_pass(scene, integrator, seed, acc.passes, spp_per_pass)
            stop["in_pass"] = False
            if integrator.should_stop():
                continue  # Mitsuba cancelled this pass on a Ctrl-C (now in ``stop``): drop it
            dt = time.perf_counter() - t0
            acc.add(img, spp_per_pass, dt, _compiled_kernels())
            advance(bar, acc, 1 if target is not None else dt)
            if on_pass:
                on_pass(acc)
    bar.close()
    acc.interrupted = stop["stop"]
    return acc


class _Pilot:
    """One candidate's pilot passes: running sums of the pass images and their squares, and times."""

    def __init__(self):
        self.s1 = self.s2 = 0.0
        self.times, self.compiled = [], []
        self.weights = []  # the image's weight of each pass (0: not in the image)
        self.units = []  # and its precision in passes of the best candidate then (``choose``; 0: not in it)

    def add(self, img: np.ndarray, seconds: float, compiled: int) -> None:
        img = np.where(np.isfinite(img), np.asarray(img, np.float64), 0.0)
        self.s1, self.s2 = self.s1 + img, self.s2 + img * img
        self.times.append(seconds)
        self.compiled.append(compiled)

    def pass_seconds(self) -> float:
        """The median time of a pass that compiled no kernel (of all passes, if each one did)."""
        return float(np.median([t for t, k in zip(self.times, self.compiled) if k == 0] or self.times))

    def spent_seconds(self) -> float:
        """What the passes that are not in the image at a full pass's precision (u < 1) would have
        cost with every kernel compiled already: what the pilot costs the image (at most)."""
        return sum(u < 1 for u in self.units) * self.pass_seconds()

    def pixel_variance(self) -> float:
        return metrics.pass_variance(self.s1, self.s2, len(self.times))

    def measured(self) -> dict:
        """What the sampler's ``choose`` gets (it adds the rmse@1s)."""
        return {"pixel_variance": self.pixel_variance(), "pass_seconds": self.pass_seconds(),
                "passes": len(self.times), "seconds": float(sum(self.times)),
                "compiling_passes": sum(1 for k in self.compiled if k),
                "passes_in_image": sum(w > 0 for w in self.weights), "image_weight": float(sum(self.weights)),
                "image_weight_sq": float(sum(w * w for w in self.weights))}


def choose(scene: mi.Scene, integrator: mi.SamplingIntegrator, seed: int, spp_per_pass: int,
           seconds: Optional[float], acc: Accumulation, progress: bool, stop: StopState) -> float:
    """Let a choosing light sampler (``auto``) choose before the image's passes; -> seconds spent.

    A resumed accumulation keeps the choice it was rendered with, a sampler that has chosen keeps
    its choice. Otherwise the candidates render pilot passes in turn (indices from ``PILOT_INDEX``,
    whose seeds the image's passes never use): MIN_PILOT_PASSES each for a ``seconds`` budget,
    PILOT_PASSES each for a number of samples. With a budget, while the pilot's passes that are not
    in the image, at their compiled-kernel times (compilation is a cost of any render), sum to less
    than ``PILOT_SHARE * seconds`` (and the pilot has taken less than half the budget), the
    candidates whose rmse@1s is within ``CONTENTION`` times the best so far render one more pass
    each (at most MAX_PILOT_PASSES): a rare bright path that a few passes miss makes a sampler look
    better than it is, so the close calls get the passes. Each one's pixel variance and median pass
    time (passes that compiled kernels left out, where others remain) go to the sampler's ``choose``.

    With a budget, the pilot passes from every candidate's third on join the image
    (``Accumulation.add_pilot``), each weighted by its precision u = min(1, v_best / v_c) in passes
    of the best so far (v: pixel variance per pass, by the passes before it): w = u / (the image's
    expected passes, counted by their u: those in it so far and the rest of the budget at the
    best's pass time), an inverse-variance weight fixed before the pass is rendered, so
    E[w I] = E[w] E[I] and the image stays unbiased whatever was chosen. Passes of u < 1 count
    towards the pilot's share (they are worth less than their time)."""
    ls = integrator.light_sampler
    if not getattr(ls, "chooses", False):  # None, or a sampler that does not choose
        return 0.0
    if acc.chosen is not None:
        ls.decide(acc.chosen)
        return 0.0
    if ls.chosen is not None:  # it chose in an earlier render (or has one candidate): it keeps that choice
        acc.chosen = ls.chosen
        return 0.0
    t_start, names = time.perf_counter(), list(ls.candidates)
    pilots = {n: _Pilot() for n in names}
    bar = tqdm(desc="pilot", unit="pass", leave=False, disable=not progress)

    def one_pass(name, weight, u):
        ls.use(name)
        p = pilots[name]
        t = time.perf_counter()
        stop["in_pass"] = True
        img = render_pass(scene, integrator, seed, PILOT_INDEX + names.index(name) * MAX_PILOT_PASSES + len(p.times),
                          spp_per_pass)
        stop["in_pass"] = False
        if not integrator.should_stop():
            p.add(img, time.perf_counter() - t, _compiled_kernels())
            p.weights.append(weight)
            p.units.append(u if weight > 0 else 0.0)
            if weight > 0:
                acc.add_pilot(img, weight, spp_per_pass)
            bar.update(1)

    def weight(name, var, est):
        """The image's weight of ``name``'s next pass, from the pixel variances and rmse@1s of the
        rounds so far (None before every candidate has its first passes, or without a budget):
        u / (the image's expected passes, each counted by its u), u = min(1, v_best / v_name) the
        pass's precision in passes of the best (at most one: a few passes can underestimate a
        variance many times over) -> (weight, u)."""
        if est is None:
            return 0.0, 0.0
        best = min(est, key=est.get)
        u = 1.0 if var[name] <= var[best] else var[best] / var[name]
        if u == 0.0:
            return 0.0, 0.0
        placed = sum(sum(p.weights) for p in pilots.values())
        left = max(seconds - (time.perf_counter() - t_start), 0.0)
        expected = sum(sum(p.units) for p in pilots.values()) + u + left / max(pilots[best].pass_seconds(), 1e-9)
        return min(u / expected, (1.0 - placed) / 2), u  # the passes after the pilot keep a weight

    first = MIN_PILOT_PASSES if seconds is not None else PILOT_PASSES
    turn, var, est = names, None, None
    while stop["stop"] is None and len(turn) > 1:
        for name in turn:  # round robin, so that the shared machine's load changes hit all alike
            one_pass(name, *weight(name, var, est))
        done = min(len(p.times) for p in pilots.values())
        if seconds is not None and done >= 2:  # a variance each: the next passes' weights
            var = {n: p.pixel_variance() for n, p in pilots.items()}
            est = {n: metrics.rmse_at_1s(var[n], p.pass_seconds()) for n, p in pilots.items()}
        if done < first:
            continue
        if (seconds is None or sum(p.spent_seconds() for p in pilots.values()) >= PILOT_SHARE * seconds
                or time.perf_counter() - t_start >= seconds / 2):
            break
        turn = [n for n in names if est[n] <= CONTENTION * min(est.values()) and len(pilots[n].times) < MAX_PILOT_PASSES]
    bar.close()
    ls.pilot_seconds = time.perf_counter() - t_start
    if stop["stop"] is None:
        acc.chosen = ls.choose({n: p.measured() for n, p in pilots.items()})
    return ls.pilot_seconds


def progress_bar(target: Optional[int], seconds: Optional[float], passes_done: int, progress: bool = True) -> tqdm:
    """One tqdm bar: passes towards ``target``, or seconds towards ``seconds``."""
    if target is not None:
        return tqdm(total=target, initial=min(passes_done, target), disable=not progress, unit="pass",
                    desc="render", leave=False)
    return tqdm(total=seconds, disable=not progress, desc="render", leave=False,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s {postfix}")


def advance(bar: tqdm, acc: Accumulation, step: Union[int, float]) -> None:
    """Move ``bar`` by ``step`` passes or seconds (never past its end) and show the samples."""
    bar.update(min(step, max(0, bar.total - bar.n)))
    bar.set_postfix_str(f"{acc.spp} spp", refresh=False)


def render_pass(scene: mi.Scene, integrator: mi.SamplingIntegrator, seed: int, index: int,
                spp_per_pass: int) -> np.ndarray:
    """Pass ``index``: its light-sampler state and sampler seed depend only on (seed, index)."""
    integrator.begin_pass(seed, index)
    with python_sigint(integrator):
        img = mi.render(scene, integrator=integrator, spp=spp_per_pass, seed=pass_seed(seed, index))
    return np.array(img)  # forces evaluation


@contextmanager
def python_sigint(integrator: mi.SamplingIntegrator) -> Iterator[None]:
    """Around one ``mi.render``: afterwards Python's SIGINT handler is back, and a Ctrl-C that
    Mitsuba caught (it then cancels the pass: ``integrator.should_stop()``) is handed to it.

    ``slc_path.render`` re-enters Mitsuba's render with the Sensor overload, which nests Mitsuba's
    own Ctrl-C handler; that one then stays installed and would swallow later signals. Only the
    main thread has signal handlers (a Dask worker's render thread has none to restore)."""
    main = threading.current_thread() is threading.main_thread()
    handler = signal.getsignal(signal.SIGINT) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, handler)
            if integrator.should_stop():
                signal.raise_signal(signal.SIGINT)


def render_passes(scene: mi.Scene, integrator: mi.SamplingIntegrator, seed: int, indices: Sequence[int],
                  spp_per_pass: int = 1) -> Accumulation:
    """The passes ``indices`` (a worker's block: no progress bar, and the driver decides when to
    stop, so a pass Mitsuba cancelled on a Ctrl-C to the whole terminal is rendered again)."""
    acc = Accumulation()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()  # clear
    for index in indices:
        t0 = time.perf_counter()
        img = render_pass(scene, integrator, seed, index, spp_per_pass)
        while integrator.should_stop():
            img = render_pass(scene, integrator, seed, index, spp_per_pass)
        acc.add(img, spp_per_pass, time.perf_counter() - t0, _compiled_kernels())
    return acc


def pass_seed(seed: int, index: int) -> int:
    """Distinct sampler seed per (seed, pass); stays a Python int so kernels are reused."""
    return (int(seed) * 1_000_003 + int(index)) & 0x7FFFFFFF
