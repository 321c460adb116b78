"""Campaigns: independent jobs run on local worker processes or a Dask cluster, results merged.

A campaign is a list of :class:`Job` s (a unique key, a seed, JSON parameters) and one
module-level function ``fn(job) -> dict``. :func:`run_campaign` runs every job once and
returns one row per job, in job order: ``fn``'s dict with ``"key"`` and ``"seed"`` added,
or ``{"key", "seed", "error": {"type", "message"}}`` for a job that raised. A row depends
only on its job, never on the engine, the number of workers or the order the jobs finish
in, so a campaign is repeated exactly from its keys, seeds and parameters (what
:func:`write_report` stores).

Engines:

* ``workers=0``: every job in this process, one after the other (for debugging: a
  breakpoint in ``fn`` works; the rows are the same).
* ``workers=N`` (default ``os.cpu_count()``): ``N`` local worker processes
  (:class:`concurrent.futures.ProcessPoolExecutor`) started with ``spawn``, not ``fork``:
  the parent has imported Pinocchio, ProxSuite and NumPy's BLAS, whose thread pools and
  locks a forked child would inherit in whatever state they were in (a deadlock risk that
  Python 3.12 warns about), as well as the parent's signal handlers and open sockets (a
  Meshcat server). A spawned worker is a fresh interpreter that imports what the job
  needs, the same on Linux, macOS and Windows, and the same way a Dask worker starts.
  Each worker is given ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
  ``OPENBLAS_NUM_THREADS`` = 1 (unless already set), as Dask gives its workers: one job
  per core, no oversubscription. Workers ignore SIGINT; the parent owns Ctrl-C.
* ``scheduler="tcp://host:port"``: the workers of a running Dask distributed cluster
  (``pip install 'wbqp[cluster]'``). Every worker must be able to import wbqp and the
  module of ``fn`` (checked before the jobs are sent: a task that a worker cannot
  unpickle would hang, not fail). The cluster's addresses are the caller's choice; wbqp
  starts no server.

Failures: a job that raises gives its error row and the campaign goes on. A local worker
that dies (a crash in a compiled library, ``os._exit``, the out-of-memory killer) breaks
its pool: the jobs it and its siblings were running are run again, each alone in a fresh
worker, the others in a fresh pool; a job that kills its worker again, alone, gets an
error row of type ``WorkerDied``. On a Dask cluster the scheduler retries the task on
another worker and its ``KilledWorker`` becomes the error row. KeyboardInterrupt (or any
exception) in the parent cancels the pending jobs, terminates the local workers (Dask:
cancels the tasks) and propagates.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import numbers
import os
import pickle
import signal
import time
import traceback
import uuid
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ClusterUnavailable, InvalidInput

__all__ = ["CampaignInfo", "CampaignResults", "Job", "run_campaign"]

START_METHOD = "spawn"
"""Start method of the local worker processes (see the module docstring)."""

WORKER_ENVIRON = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
"""Environment of a local worker, where the parent has not set these (Dask's defaults)."""

CONNECT_TIMEOUT_S = 5.0
"""Seconds to wait for a Dask scheduler (and for its first worker) before giving up."""

CLUSTER_EXTRA = "wbqp[cluster]"
"""The extra that installs Dask distributed."""

PACKAGES = ("wbqp", "numpy", "pin", "proxsuite", "qpsolvers", "daqp", "pybullet", "distributed")
"""Packages whose versions :func:`write_report` records (those installed)."""

Row = dict[str, Any]
JobFunction = Callable[["Job"], Mapping[str, Any]]


@dataclass(frozen=True)
class Job:
    """One independent unit of a campaign.

    Attributes:
        key: Unique, human-readable name (``"object_exchange/sensor_noise/3"``).
        seed: The job's seed (reports print it, so that a run can be repeated).
        params: JSON-serialisable parameters. They are stored as their JSON round trip
            (tuples become lists, keys strings), so ``fn`` sees exactly what a report
            records; a value JSON cannot hold (an array, NaN) raises
            :class:`~wbqp.errors.InvalidInput`.
    """

    key: str
    seed: int
    params: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key:
            raise InvalidInput(f"Job.key must be a non-empty string, got {self.key!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise InvalidInput(f"Job {self.key!r}: seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        if not isinstance(self.params, Mapping):
            raise InvalidInput(f"Job {self.key!r}: params must be a mapping, got {self.params!r}")
        try:
            text = json.dumps(dict(self.params), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(
                f"Job {self.key!r}: params must be JSON-serialisable (strings, finite "
                f"numbers, booleans, None, lists and dicts): {exc}"
            ) from None
        object.__setattr__(self, "params", json.loads(text))


@dataclass(frozen=True)
class CampaignInfo:
    """How a campaign ran: engine, concurrency, times (nothing a row depends on).

    Attributes:
        engine: ``"in-process"``, ``"processes"`` (local workers) or ``"dask"``.
        slots: Jobs that could run at the same time (worker processes, Dask threads).
        jobs: Number of jobs.
        scheduler: The Dask scheduler's address, else ``None``.
        wall_time_s: Wall time of the whole campaign (s).
        job_seconds: Per job, in job order, the wall time of ``fn`` in its worker (s);
            ``None`` where no time came back (the worker died).
    """

    engine: str
    slots: int
    jobs: int
    scheduler: str | None
    wall_time_s: float
    job_seconds: tuple[float | None, ...]

    @property
    def concurrent(self) -> bool:
        """Whether jobs may have run at the same time (and shared the cores)."""
        return self.slots > 1 and self.jobs > 1

    def describe(self) -> str:
        """Where the jobs ran and whether concurrently (``"on 2 local worker ..."``)."""
        at_once = "jobs ran concurrently" if self.concurrent else "one job at a time"
        if self.engine == "in-process":
            return "in the calling process, one job at a time"
        if self.engine == "processes":
            plural = "es" if self.slots != 1 else ""
            return f"on {self.slots} local worker process{plural} ({START_METHOD}), {at_once}"
        return f"on the Dask cluster at {self.scheduler} ({self.slots} worker threads), {at_once}"

    def as_dict(self) -> dict[str, Any]:
        """The fields, ``concurrent`` and ``describe()`` as JSON-ready values."""
        return {
            "engine": self.engine,
            "slots": self.slots,
            "jobs": self.jobs,
            "scheduler": self.scheduler,
            "concurrent": self.concurrent,
            "description": self.describe(),
            "wall_time_s": self.wall_time_s,
            "job_seconds": list(self.job_seconds),
        }


class CampaignResults(list[Row]):
    """The rows of :func:`run_campaign` (a list, in job order) and how they were made.

    Attributes:
        info: The :class:`CampaignInfo` (engine, concurrency, times).
    """

    def __init__(self, rows: Sequence[Row], info: CampaignInfo) -> None:
        super().__init__(rows)
        self.info = info


def run_campaign(
    fn: JobFunction,
    jobs: Sequence[Job],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    *,
    timeout_s: float = CONNECT_TIMEOUT_S,
    desc: str = "jobs",
) -> CampaignResults:
    """Run every job once and return the rows in job order.

    Args:
        fn: A module-level function of one :class:`Job` returning a dict (pickled by
            reference: workers import its module). Its result must depend only on the job
            (seed every random generator from ``job.seed``).
        jobs: The jobs (unique keys).
        workers: Local worker processes; ``None``: ``os.cpu_count()``; ``0``: in this
            process. Must be ``None`` when ``scheduler`` is given.
        scheduler: Address of a Dask distributed scheduler (``"tcp://127.0.0.1:8786"``):
            the cluster's workers run the jobs.
        progress: A tqdm bar over finished jobs (stderr).
        timeout_s: Seconds to wait for the Dask scheduler and its first worker.
        desc: Label of the progress bar.

    Returns:
        A :class:`CampaignResults`: per job ``{"key", "seed", **fn(job)}``, or
        ``{"key", "seed", "error": {"type", "message", "where"}}`` when ``fn`` raised
        (``where``: the innermost frame, ``file:line in function``) or its worker died;
        ``.info`` says how the campaign ran.

    Raises:
        InvalidInput: on a duplicate key, a bad ``workers``, ``workers`` with
            ``scheduler``, or (local workers) an ``fn`` that cannot be pickled by reference.
        ClusterUnavailable: with ``scheduler``, when dask is not installed, no scheduler
            (or no worker) answers at the address within ``timeout_s``, or a worker cannot
            import wbqp or ``fn``'s module.
    """
    jobs = list(jobs)
    _check(fn, jobs, workers, scheduler)
    started = time.perf_counter()
    rows: list[Row | None] = [None] * len(jobs)
    seconds: list[float | None] = [None] * len(jobs)
    bar = _bar(progress, len(jobs), desc)
    try:
        if scheduler is not None:
            engine = "dask"
            slots = _run_dask(fn, jobs, scheduler, timeout_s, rows, seconds, bar)
        elif workers == 0:
            engine, slots = "in-process", 1
            for i, job in enumerate(jobs):
                rows[i], seconds[i] = _call(fn, job)
                bar.update()
        else:
            engine = "processes"
            wanted = (os.cpu_count() or 1) if workers is None else int(workers)
            slots = min(wanted, max(len(jobs), 1))
            _run_local(fn, jobs, slots, rows, seconds, bar)
    finally:
        bar.close()
    info = CampaignInfo(
        engine=engine,
        slots=slots,
        jobs=len(jobs),
        scheduler=scheduler,
        wall_time_s=time.perf_counter() - started,
        job_seconds=tuple(seconds),
    )
    assert all(row is not None for row in rows)
    return CampaignResults([row for row in rows if row is not None], info)


def _check(fn: JobFunction, jobs: list[Job], workers: int | None, scheduler: str | None) -> None:
    if not callable(fn):
        raise InvalidInput(f"fn must be a function of a Job, got {fn!r}")
    bad = [j for j in jobs if not isinstance(j, Job)]
    if bad:
        raise InvalidInput(f"jobs must be Job instances, got {bad[0]!r}")
    counts = Counter(j.key for j in jobs)
    duplicates = sorted(k for k, n in counts.items() if n > 1)
    if duplicates:
        raise InvalidInput(f"job keys must be unique; repeated: {', '.join(duplicates)}")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler:
            raise InvalidInput(
                f"scheduler must be an address like 'tcp://host:8786', got {scheduler!r}"
            )
        if workers is not None:
            raise InvalidInput(
                f"workers={workers!r} with scheduler={scheduler!r}: workers counts local "
                "processes; a scheduler's cluster has its own (pass workers=None)"
            )
        return
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 0
    ):
        raise InvalidInput(f"workers must be None or an integer >= 0, got {workers!r}")
    if workers != 0 and jobs:
        try:
            pickle.dumps(fn)
        except Exception as exc:
            raise InvalidInput(
                f"fn {getattr(fn, '__qualname__', fn)!r} cannot be sent to worker processes: "
                f"it must be a module-level function (picklable by reference) ({exc}); "
                "workers=0 runs it in this process"
            ) from None


class _NoBar:
    def update(self, count: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(show: bool, total: int, desc: str) -> Any:
    if not show:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="job", leave=False)


def _call(fn: JobFunction, job: Job) -> tuple[Row, float]:
    """Run one job; its row (or error row) and the seconds ``fn`` took."""
    start = time.perf_counter()
    try:
        result = fn(job)
        if not isinstance(result, Mapping):
            raise TypeError(f"the job function returned a {type(result).__name__}, not a dict")
        row: Row = {"key": job.key, "seed": job.seed}
        row.update((k, v) for k, v in result.items() if k not in row)
    except (Exception, SystemExit) as exc:  # not KeyboardInterrupt: that stops the campaign
        row = _error_row(job, exc)
    return row, time.perf_counter() - start


def _error_row(job: Job, exc: BaseException, type_name: str | None = None) -> Row:
    error = {"type": type_name or type(exc).__name__, "message": str(exc)}
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        last = frames[-1]
        error["where"] = f"{Path(last.filename).name}:{last.lineno} in {last.name}"
    return {"key": job.key, "seed": job.seed, "error": error}


# --- local worker processes -------------------------------------------------------------

_STARTED: Any = None  # in a worker: the shared flags "job i has started"


def _init_worker(started: Any) -> None:
    """Initializer of a local worker: Ctrl-C is the parent's; note where the flags are."""
    global _STARTED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STARTED = started


def _pool_call(fn: JobFunction, index: int, job: Job) -> tuple[Row, float]:
    _STARTED[index] = 1
    return _call(fn, job)


@contextlib.contextmanager
def _worker_environ() -> Iterator[None]:
    """:data:`WORKER_ENVIRON` where unset, for the processes spawned inside the block."""
    added = {k: v for k, v in WORKER_ENVIRON.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


def _run_local(
    fn: JobFunction,
    jobs: list[Job],
    slots: int,
    rows: list[Row | None],
    seconds: list[float | None],
    bar: Any,
) -> None:
    """Every job on ``slots`` spawned workers; a dead worker's jobs re-run (module doc)."""
    queue = list(range(len(jobs)))
    while queue:
        unstarted, suspects = _pool_round(fn, jobs, queue, slots, rows, seconds, bar)
        for i in suspects:  # each alone: if it dies again, the death is its own
            _pool_round(fn, jobs, [i], 1, rows, seconds, bar)
            if rows[i] is None:
                rows[i] = _died_row(jobs[i])
                bar.update()
        if not suspects:  # the pool broke before any job started: it will again
            for i in unstarted:
                rows[i] = _died_row(jobs[i], "a worker process died before the job started")
                bar.update()
            return
        queue = unstarted


def _died_row(job: Job, message: str | None = None) -> Row:
    text = message or (
        "the worker process running this job died (a crash in compiled code, os._exit, a "
        "signal such as the out-of-memory killer's), also when the job ran alone"
    )
    return {"key": job.key, "seed": job.seed, "error": {"type": "WorkerDied", "message": text}}


def _pool_round(
    fn: JobFunction,
    jobs: list[Job],
    indices: list[int],
    slots: int,
    rows: list[Row | None],
    seconds: list[float | None],
    bar: Any,
) -> tuple[list[int], list[int]]:
    """Run ``indices`` on one pool; if it breaks, the unfinished jobs (not started, started)."""
    context = multiprocessing.get_context(START_METHOD)
    started = context.RawArray("b", len(jobs))
    executor = ProcessPoolExecutor(
        max_workers=min(slots, len(indices)),
        mp_context=context,
        initializer=_init_worker,
        initargs=(started,),
    )
    try:
        with _worker_environ():  # workers spawn as jobs are submitted
            futures: dict[Future[tuple[Row, float]], int] = {
                executor.submit(_pool_call, fn, i, jobs[i]): i for i in indices
            }
        for future in as_completed(futures):
            i = futures[future]
            try:
                rows[i], seconds[i] = future.result()
            except BrokenProcessPool:
                continue
            except Exception as exc:  # the result could not be sent back (not picklable)
                rows[i] = _error_row(jobs[i], exc)
            bar.update()
    except BaseException:
        _terminate(executor)
        raise
    executor.shutdown(wait=True)
    unfinished = [i for i in indices if rows[i] is None]
    return [i for i in unfinished if not started[i]], [i for i in unfinished if started[i]]


def _terminate(executor: ProcessPoolExecutor) -> None:
    """Cancel the pending jobs and end the workers now (not after their current job)."""
    terminate = getattr(executor, "terminate_workers", None)  # Python 3.14

    def workers() -> list[Any]:
        return list((getattr(executor, "_processes", None) or {}).values())

    processes = workers()
    executor.shutdown(wait=False, cancel_futures=True)
    if terminate is not None:
        terminate()
    processes += [w for w in workers() if w not in processes]  # spawned meanwhile
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5.0)
    multiprocessing.active_children()  # reaps the ended ones


# --- Dask distributed -------------------------------------------------------------------


def _run_dask(
    fn: JobFunction,
    jobs: list[Job],
    address: str,
    timeout_s: float,
    rows: list[Row | None],
    seconds: list[float | None],
    bar: Any,
) -> int:
    """Every job as a task of the cluster at ``address``; returns its number of threads."""
    try:
        import distributed
    except ImportError as exc:
        raise ClusterUnavailable(
            f"scheduler {address!r} given, but dask.distributed is not installed "
            f"(pip install '{CLUSTER_EXTRA}')"
        ) from exc
    try:
        client = distributed.Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterUnavailable(
            f"no Dask scheduler answered at {address!r} within {timeout_s:g} s "
            f"({type(exc).__name__}: {exc})"
        ) from None
    futures: list[Any] = []
    try:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ClusterUnavailable(
                f"the Dask scheduler at {address!r} has no worker (waited {timeout_s:g} s)"
            ) from exc
        _check_workers_import(client, address, fn)
        slots = sum(client.nthreads().values())
        token = uuid.uuid4().hex[:8]
        keys = [f"wbqp-{token}-{i}-{job.key}" for i, job in enumerate(jobs)]
        futures = client.map(_call, [fn] * len(jobs), jobs, key=keys, pure=False)
        index = {future.key: i for i, future in enumerate(futures)}
        finished = distributed.as_completed(
            futures, loop=client.loop, with_results=True, raise_errors=False
        )
        for future, result in finished:  # results fetched in batches
            i = index[future.key]
            if isinstance(result, BaseException):  # KilledWorker, a task not unpickled
                rows[i] = _error_row(jobs[i], result)
            else:
                rows[i], seconds[i] = result
            bar.update()
    except BaseException:
        if futures:
            with contextlib.suppress(Exception):
                client.cancel(futures, force=True)
        raise
    finally:
        client.close()
    return slots


def _check_workers_import(client: Any, address: str, fn: JobFunction) -> None:
    """Every worker imports wbqp and ``fn``'s module (else a task would hang, not fail)."""
    import importlib

    modules = sorted({__name__, getattr(fn, "__module__", None) or "__main__"} - {"__main__"})
    for module in modules:  # a __main__ function travels by value (cloudpickle)
        answers = client.run(importlib.import_module, module, on_error="return")
        failed = {w: a for w, a in answers.items() if isinstance(a, BaseException)}
        if failed:
            worker, exc = next(iter(failed.items()))
            raise ClusterUnavailable(
                f"{len(failed)} of the {len(answers)} workers of the Dask scheduler at "
                f"{address!r} cannot import {module!r} ({worker}: {type(exc).__name__}: "
                f"{exc}): install it on every worker"
            )
