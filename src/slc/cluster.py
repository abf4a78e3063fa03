"""Progressive passes on a Dask cluster (``--workers N`` locally, ``--scheduler ADDRESS`` remotely).

Passes are independent and pass p's seeds depend only on (seed, p), so any process can render any
pass. The driver hands out blocks of consecutive pass indices, lowest first, at most two per
worker in flight (one renders while the next waits, hiding the round trip). A worker loads the
scene and builds its light sampler once (``_CACHE``, keyed by the job's fingerprint), renders a
block with ``render.render_passes`` and returns its float64 sum, kept-pass counts and per-pass
means. The driver merges blocks in pass order only (one that finishes early waits for those
before it), so the accumulation always holds passes 0..P-1: checkpoints and resume work as in one
process, and the sum does not depend on which worker finished first. A block whose worker is lost
is rendered again, by Dask's own rescheduling or, once Dask gives up on it, resubmitted by the
driver; each block is merged once, so nothing is lost and nothing counted twice. With ``--time``
no block is handed out after the deadline; blocks in flight finish.
"""
import json
import logging
import math
import os
import threading
import time
from collections import deque
from contextlib import nullcontext
from dataclasses import replace

import numpy as np

from slc import render, scenes
from slc.errors import InputError

#: Seconds to wait for a scheduler given with --scheduler.
CONNECT_TIMEOUT = 5
#: Adaptive blocks aim at this many seconds of worker time (the overhead per block is ~ms).
BLOCK_SECONDS = 1.0
MAX_BLOCK = 64
#: Blocks in flight per worker.
IN_FLIGHT = 2
#: A block that killed this many rounds of Dask retries is given up (it crashes workers).
MAX_RESUBMITS = 2

_CACHE = {}  # in a worker process: job fingerprint without the sampler -> (Job, {sampler: integrator})
_CACHE_SIZE = 2
_LOCK = threading.Lock()


class Cluster:
    """A Dask client: on a LocalCluster of ``workers`` processes, or on the scheduler at ``scheduler``."""

    def __init__(self, workers: int = None, scheduler: str = None):
        from distributed import Client, LocalCluster
        quiet = logging.getLogger().getEffectiveLevel() > logging.INFO  # slc -v shows Dask's log
        logging.getLogger("distributed").setLevel(logging.ERROR if quiet else logging.INFO)
        self._local = None
        if workers:
            threads = max(1, (os.cpu_count() or 1) // workers)
            # One task at a time per worker (Dr.Jit parallelizes a pass); no memory limit, which would
            # pause or restart a worker holding a large scene; no dashboard (its HTTP port is any free one).
            self._local = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, memory_limit=0,
                                       scheduler_kwargs={"dashboard": False, "dashboard_address": ":0"},
                                       silence_logs=logging.ERROR if quiet else logging.INFO,
                                       env={"SLC_THREADS": str(threads)})
            self.client = Client(self._local)
        else:
            try:
                self.client = Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, ValueError, TypeError) as e:
                raise InputError(f"cannot reach the Dask scheduler at {scheduler}: "
                                 f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        self.workers = self._count_workers()

    def _count_workers(self):
        return len(self.client.nthreads())

    def close(self):
        self.client.close()
        if self._local is not None:
            self._local.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def render(self, spec: dict, spp_per_pass: int, spp: int = None, seconds: float = None, progress: bool = True,
               acc: render.Accumulation = None, on_pass=None, stop=None, block: int = None) -> render.Accumulation:
        """``render.render`` on the cluster: same arguments, same result (to float64 rounding).

        ``spec`` (see ``job_spec``) is what a worker needs to rebuild the job; ``block`` fixes the
        passes per block (default: about ``BLOCK_SECONDS`` of worker time, measured as it goes).
        ``acc.workers`` counts the passes each worker rendered in this call.
        """
        if (spp is None) == (seconds is None):
            raise ValueError("give exactly one of spp and seconds")
        acc = acc or render.Accumulation()
        acc.workers = {}
        self._prepare_workers(spec)
        target = math.ceil(spp / spp_per_pass) if spp is not None else None
        bar = render.progress_bar(target, seconds, acc.passes, progress)
        with nullcontext(stop) if stop is not None else render.graceful_stop() as stop:
            run = _Run(self, spec, acc, target, seconds, block, stop)
            while run.step():
                before = acc.passes
                run.collect(run.wait())
                render.advance(bar, acc, acc.passes - before if target is not None else run.elapsed() - bar.n)
                if on_pass and acc.passes > before:
                    on_pass(acc)
        bar.close()
        acc.interrupted = stop["stop"]
        return acc

    def _prepare_workers(self, spec):
        """Each worker present loads the scene before the clock starts (as the single process
        does); workers that join later load it with their first block, and one that leaves
        meanwhile is not waited for."""
        from distributed import wait
        pending = {self.client.submit(_prepare, spec, workers=[w], allow_other_workers=False, pure=False): w
                   for w in self.client.nthreads()}
        while pending:
            try:
                wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                pass
            alive = set(self.client.nthreads())
            for fut, worker in list(pending.items()):
                if fut.status == "error" and not _worker_lost(fut.exception()):
                    fut.result()  # a job the workers cannot load: its error, one line for an InputError
                if fut.done() or worker not in alive:
                    fut.cancel()
                    del pending[fut]


class _Run:
    """The driver's state during one ``Cluster.render``: what is handed out, in flight, finished."""

    def __init__(self, cluster, spec, acc, target, seconds, block, stop):
        self.cluster, self.spec, self.acc, self.target, self.seconds = cluster, spec, acc, target, seconds
        self.block, self.stop = block, stop
        self.start, self.base_seconds, self.first = time.perf_counter(), acc.seconds, acc.passes
        self.next_index = acc.passes
        self.retry = deque()      # blocks to render again, lowest first
        self.in_flight = {}       # future -> (indices, resubmits)
        self.done = {}            # first index -> finished block not yet merged
        self.per_pass = None      # worker seconds per pass, from the last block
        self.workers, self.workers_checked = max(1, cluster.workers), self.start  # none yet: wait for one

    def elapsed(self):
        return time.perf_counter() - self.start

    def _open(self):
        """May a new block be handed out? (Blocks to render again always are.)"""
        if self.stop["stop"] is not None:
            return False
        if self.target is not None:
            return self.next_index < self.target
        return self.next_index == self.first or self.elapsed() < self.seconds  # a time limit gets one pass

    def _size(self):
        if self.block:
            n = self.block
        elif self.per_pass is None:
            n = 1
        else:
            n = min(MAX_BLOCK, max(1, round(BLOCK_SECONDS / max(self.per_pass, 1e-6))))
            if self.seconds is not None:  # two blocks queue per worker: each gets half the time left
                left = self.seconds - self.elapsed()
                n = min(n, max(1, int(left / (IN_FLIGHT * max(self.per_pass, 1e-6)))))
        if self.target is not None:  # the tail is shared among the workers
            left = self.target - self.next_index
            n = min(n, left, max(1, math.ceil(left / self.workers)))
        return n

    def step(self):
        """Hand out blocks up to the in-flight limit; False when nothing is left to wait for."""
        if time.perf_counter() - self.workers_checked > 2.0:  # workers may come and go
            self.workers, self.workers_checked = max(1, self.cluster._count_workers()), time.perf_counter()
        while len(self.in_flight) < IN_FLIGHT * self.workers and (self.retry or self._open()):
            if self.retry:
                indices, resubmits = self.retry.popleft()
            else:
                n = self._size()
                indices, resubmits = list(range(self.next_index, self.next_index + n)), 0
                self.next_index += n
            self._submit(indices, resubmits)
        return bool(self.in_flight)

    def _submit(self, indices, resubmits):
        fut = self.cluster.client.submit(_render_block, self.spec, indices, pure=False)
        self.in_flight[fut] = (indices, resubmits)

    def wait(self):
        from distributed import wait
        try:
            return wait(list(self.in_flight), timeout=0.2, return_when="FIRST_COMPLETED").done
        except TimeoutError:  # look at signals and the deadline again
            return ()

    def collect(self, finished):
        """Store finished blocks, requeue lost ones, merge what now follows the accumulation."""
        for fut in finished:
            indices, resubmits = self.in_flight.pop(fut)
            if fut.status == "finished":
                name, block = fut.result()
                self.done[indices[0]] = block
                self.acc.workers[name] = self.acc.workers.get(name, 0) + block.passes
                self.per_pass = float(np.median(block.pass_seconds))
                continue
            exc = fut.exception() if fut.status == "error" else None
            if exc is not None and not _worker_lost(exc):
                fut.result()  # raises the worker's exception (an InputError stays one line)
            if resubmits >= MAX_RESUBMITS:
                raise InputError(f"passes {indices[0]}-{indices[-1]} were lost with their workers "
                                 f"{resubmits + 1} times: giving up ({type(exc).__name__})")
            self.retry.append((indices, resubmits + 1))
            self.retry = deque(sorted(self.retry))
        while self.acc.passes in self.done:
            self.acc.merge(self.done.pop(self.acc.passes))
        self.acc.seconds = self.base_seconds + self.elapsed()


def _worker_lost(exc):
    """Exceptions that mean the worker (or the connection to it) died, not the block."""
    from distributed import KilledWorker
    from distributed.comm.core import CommClosedError
    return isinstance(exc, (KilledWorker, CommClosedError, OSError))


def job_spec(job_class, config, sampler: str, fingerprint: dict) -> dict:
    """What a worker needs to rebuild the job: the class that builds it (``session.Job``, pickled by
    name, so that this layer needs no import of the one above), its ``session.JobConfig`` (a scene
    file by absolute path: the workers must see the same file there) and the fingerprint it must
    reproduce."""
    if not scenes.is_builtin(config.scene):
        config = replace(config, scene=os.path.abspath(config.scene))
    return {"job_class": job_class, "config": config, "sampler": sampler, "fingerprint": fingerprint}


def _worker_job(spec):
    """This worker's (Job, integrator) for ``spec``: the scene is loaded once per scene and options,
    the light sampler built once per sampler, and both kept for later blocks."""
    fp = spec["fingerprint"]
    key = json.dumps({k: v for k, v in fp.items() if k != "sampler"}, sort_keys=True)
    if key not in _CACHE:
        while len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = spec["job_class"](spec["config"]), {}
    job, integrators = _CACHE[key]
    if fp["sampler"] not in integrators:
        from slc import checkpoint
        mine = checkpoint.fingerprint(job.config, fp["sampler"], job.size)
        if mine != fp:
            diff = "; ".join(f"{k} is {v!r} here" for k, v in mine.items() if fp.get(k) != v)
            raise InputError(f"a worker sees another render than the driver: {diff}")
        integrators[fp["sampler"]] = job.integrator(fp["sampler"])
    return job, integrators[fp["sampler"]]


def _prepare(spec):
    """Runs on a worker before a render's clock starts: load the scene, build the sampler."""
    with _LOCK:
        _worker_job(spec)


def _render_block(spec, indices):
    """Runs on a worker: -> (worker name, Accumulation of the passes ``indices``). One block at a
    time per process (a worker started with several threads would share the integrator)."""
    from distributed import get_worker
    with _LOCK:
        job, integ = _worker_job(spec)
        acc = render.render_passes(job.scene, integ, spec["fingerprint"]["seed"], indices, job.config.spp_per_pass)
    return str(get_worker().name), acc
