"""Running jobs on a Dask cluster, or one after another in this process: the one place that
imports Dask (docs/scale-out.md).

Each job is one task. A worker that dies in a task is replaced and the task run again by the
scheduler (Dask's `allowed-failures`), so a job must be a pure function of its input. A
PccodecError raised by a job is sent back as a value and raised here, typed, so that bad input
gives one line and no worker traceback. Workers report the frames they have done as events on
a topic of the run, which feed the caller's progress.
"""
from __future__ import annotations

import logging
import os
import queue
import time
import uuid
from typing import Callable, Sequence

from ..errors import InputError, PccodecError

Job = Callable[..., object]             # job(item, report) -> result
OnResult = Callable[[int, object], None]
OnProgress = Callable[[int, int], None]  # (job number, frames of it done)

# A task that kills this many workers is given up (Dask's default is 3).
ALLOWED_FAILURES = 3


class ClusterError(PccodecError):
    """The cluster cannot run the job: no Dask, no scheduler, or the scheduler went away."""


class LocalRunner:
    """Jobs one after another in this process (no workers asked for)."""

    restarted = 0

    def map(self, fn: Job, items: Sequence, on_result: OnResult,
            on_progress: OnProgress | None = None) -> None:
        for i, item in enumerate(items):
            on_result(i, fn(item, (lambda d, i=i: on_progress(i, d)) if on_progress else None))

    def close(self) -> None:
        pass


class DaskRunner:
    """Jobs as tasks of a Dask cluster: a LocalCluster of `workers` processes started here
    (loopback only), or the existing cluster at `scheduler`."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise ClusterError("--workers and --scheduler need Dask: pip install "
                               "'pccodec[distributed]'") from None
        self._cluster = None
        self.restarted = 0            # tasks started a second time (their worker was lost)
        dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES})
        try:
            if scheduler is not None:
                self.client = Client(scheduler, timeout="20s")
            else:
                if not workers or workers < 1:
                    raise InputError("--workers must be at least 1")
                # Each worker gets its share of the cores for numba's parallel kernels.
                share = max(1, (os.cpu_count() or 1) // workers)
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                             processes=True, host="127.0.0.1",
                                             dashboard_address=None,
                                             silence_logs=logging.ERROR,
                                             env={"NUMBA_NUM_THREADS": str(share)})
                self.client = Client(self._cluster)
        except (OSError, TimeoutError) as e:
            self.close()
            where = scheduler or "a local cluster"
            raise ClusterError(f"cannot connect to {where}: {e}") from None

    def map(self, fn: Job, items: Sequence, on_result: OnResult,
            on_progress: OnProgress | None = None) -> None:
        import cloudpickle
        from distributed import as_completed

        run = uuid.uuid4().hex[:12]
        # The job pickled here, by value if its module asked cloudpickle for that (a tool not
        # on the workers' path); Dask would pickle it by reference.
        blob = cloudpickle.dumps(fn)
        topic = f"pccodec-progress-{run}"
        events: queue.SimpleQueue = queue.SimpleQueue()
        self.client.subscribe_topic(topic, lambda ev: events.put(ev[1]))
        futures = {self.client.submit(_task, blob, item, topic, i, key=f"pccodec-{run}-{i}",
                                      pure=False): i for i, item in enumerate(items)}
        starts: dict[int, set] = {}
        pending = set(futures)
        ready = as_completed(futures)
        try:
            while not ready.is_empty():
                self._drain(events, starts, on_progress)
                if not ready.has_ready():
                    time.sleep(0.1)     # polled, so that Ctrl-C is seen at once
                    continue
                for fut in ready.next_batch(block=False):
                    pending.discard(fut)
                    i = futures[fut]
                    status, value = self._result(fut, i)
                    if status == "error":
                        raise value
                    on_result(i, value)
        except (OSError, TimeoutError) as e:
            raise ClusterError(f"lost the cluster ({type(e).__name__}: {e}); run again with "
                               "--resume DIR to keep the segments already done") from None
        finally:
            self._drain(events, starts, on_progress)
            self.restarted = sum(len(p) - 1 for p in starts.values() if len(p) > 1)
            for fut in pending:
                fut.cancel()
            self.client.unsubscribe_topic(topic)

    @staticmethod
    def _drain(events: queue.SimpleQueue, starts: dict[int, set],
               on_progress: OnProgress | None) -> None:
        while True:
            try:
                m = events.get_nowait()
            except queue.Empty:
                return
            if m["done"] == 0:
                starts.setdefault(m["job"], set()).add(m["pid"])
            elif on_progress:
                on_progress(m["job"], m["done"])

    def _result(self, fut, i: int):
        from concurrent.futures import CancelledError

        from distributed import KilledWorker
        try:
            return fut.result()
        except KilledWorker:
            raise ClusterError(f"task {i} was lost with {ALLOWED_FAILURES} workers in turn (out "
                               "of memory?); the run stops") from None
        except CancelledError:
            raise ClusterError("the scheduler cancelled the run (it went away?); run again "
                               "with --resume DIR to keep the segments already done") from None

    def close(self) -> None:
        for c in (getattr(self, "client", None), self._cluster):
            if c is not None:
                try:
                    c.close()
                except Exception:       # closing after a lost scheduler may fail: nothing left
                    pass


def runner(workers: int | None, scheduler: str | None) -> LocalRunner | DaskRunner:
    """The runner a run asks for: Dask only with workers or a scheduler."""
    if workers is None and scheduler is None:
        return LocalRunner()
    if workers is not None and scheduler is not None:
        raise InputError("give --workers or --scheduler, not both")
    return DaskRunner(workers, scheduler)


def _task(blob: bytes, item, topic: str, job: int):
    """Runs on a worker: the job, its progress as events, a PccodecError as a value."""
    import pickle

    from distributed import get_worker
    fn = pickle.loads(blob)
    worker, pid = get_worker(), os.getpid()

    def report(done: int) -> None:
        worker.log_event(topic, {"job": job, "done": done, "pid": pid})

    report(0)
    try:
        return "ok", fn(item, report)
    except PccodecError as e:
        return "error", e


_CACHE: dict = {}


def cached(key, make: Callable[[], object]) -> object:
    """`make()`, kept in this (worker) process for the next task with the same key; one entry,
    so a worker holds one input at a time."""
    if key not in _CACHE:
        _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]
