"""Running the jobs of ``certify_project`` / ``audit_reconstruction`` on an existing Dask cluster.

:func:`run_jobs_on_client` is the cluster twin of :func:`certinit.runner.pool.run_jobs`: the same ``(key, work)`` jobs,
the same ``handle(key, result)`` / ``flush()`` / ``on_interrupt()`` in the calling (main) thread, so batch commits,
resume and progress are unchanged. The differences:

* the client (this process) reads the database and prepares each job (bearings); a job's ``work`` is a
  picklable ``functools.partial`` of a top-level certinit function over plain numpy arrays and settings.
  Jobs are packed into **tasks** of about ``task_seconds`` of engine work each (Dask's advice for large graphs:
  not one 50 ms pair per task), sized by each job's estimated cost (``cost(key)``, e.g. correspondences) times
  the measured worker seconds per cost unit; until the first task is back, tasks hold one job. Near the end
  tasks shrink so every worker thread still gets some;
* a task (:func:`run_batch`) runs on a Dask worker and returns plain results; workers never open the database,
  the client writes every result itself (SQLite has one writer);
* at most ``in_flight_per_thread`` × (worker threads of the cluster) tasks are in flight (memory stays bounded);
* faults: a worker that dies mid-task has its tasks rerun elsewhere by the scheduler (the engine is
  deterministic: the certificates do not change). A task that killed more than
  ``distributed.scheduler.allowed-failures`` workers comes back as ``KilledWorker`` — so does an innocent task
  that was queued on the same workers. Its jobs are then quarantined: rerun one job per task, each alone on the
  cluster (nothing else in flight), so a job that still kills its worker is the culprit for certain; it is handed
  to ``on_killed(key, why)`` (certify: a FAILED pair with the reason). A lost scheduler raises
  :class:`ClusterError` (one line, CLI exit code 5) after the finished results are flushed.

``distributed`` is imported only here, and only inside the functions that need it: the local path never
imports it (``pip install "certinit[dask]"`` installs it).
"""

from __future__ import annotations

import collections
import json
import logging
import os
import time
import uuid
from concurrent.futures import CancelledError
from typing import Any, Callable, Deque, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

from .._version import __version__
from ..colmap.reader import ProjectError

logger = logging.getLogger("certinit")

#: seconds of engine work per Dask task (Dask's advice: tasks of ~1 s and more keep its overhead small)
TASK_SECONDS = 2.0
#: tasks in flight per worker thread of the cluster (one running, one queued)
IN_FLIGHT_PER_THREAD = 2
#: jobs per task at most (bounds the payload of a task)
MAX_JOBS_PER_TASK = 500
#: seconds between refreshes of the cluster's thread count (workers may join or leave)
NTHREADS_REFRESH_S = 5.0
#: seconds to wait for the scheduler (connect) by default
CONNECT_TIMEOUT_S = 10.0

Job = Tuple[Any, Callable[[], Any]]  # (key: hashable and orderable, work)


class ClusterError(ProjectError):
    """The Dask scheduler cannot be reached or was lost, or a Dask worker cannot run certinit's tasks.
    Everything finished before is committed; the same command continues (resume)."""

    exit_code = 5


class ClusterSetupError(ProjectError, ValueError):
    """Bad cluster options: ``distributed`` missing, bad scheduler address or scheduler file."""

    exit_code = 2


def require_distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterSetupError("a Dask scheduler needs the 'distributed' package: "
                                "pip install 'certinit[dask]'") from None
    return distributed


# --------------------------------------------------------------------------------------
# connecting
# --------------------------------------------------------------------------------------
def scheduler_address_from_file(path: str, *, timeout_s: float = CONNECT_TIMEOUT_S) -> str:
    """The scheduler address in a Dask scheduler file (``dask scheduler --scheduler-file FILE`` writes it).
    Waits up to ``timeout_s`` seconds for the file to appear (a scheduler starting in a batch job), then raises
    :class:`ClusterError` (exit 5: the scheduler was not reached); a file that is not a scheduler file is
    :class:`ClusterSetupError` (exit 2)."""
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if time.monotonic() >= deadline:
            # the scheduler has not come up (a batch job not started yet): not reached, exit 5 as docs/cli.md says
            # for --scheduler-timeout; the same command later continues
            raise ClusterError(f"{path}: no such scheduler file (waited {timeout_s:g} s)")
        time.sleep(0.1)
    try:
        with open(path, encoding="utf-8") as fh:
            address = json.load(fh)["address"]
    except OSError as e:
        raise ClusterSetupError(f"{path}: cannot read the scheduler file: {e.strerror or e}") from None
    except (ValueError, KeyError, TypeError):
        raise ClusterSetupError(f"{path}: not a Dask scheduler file (JSON with an 'address')") from None
    if not isinstance(address, str) or not address:
        raise ClusterSetupError(f"{path}: not a Dask scheduler file (its 'address' is not a string)")
    return address


def connect(scheduler: Optional[str] = None, scheduler_file: Optional[str] = None, *,
            timeout_s: float = CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` on the scheduler at ``scheduler`` (e.g. ``tcp://host:8786``) or the one named in
    ``scheduler_file`` (exactly one of them). Raises :class:`ClusterError` (exit 5) when the scheduler does not
    answer within ``timeout_s`` seconds, :class:`ClusterSetupError` (exit 2) for bad options."""
    if (scheduler is None) == (scheduler_file is None):
        raise ClusterSetupError("give either a scheduler address or a scheduler file, not both")
    distributed = require_distributed()
    address = scheduler if scheduler is not None else scheduler_address_from_file(str(scheduler_file),
                                                                                  timeout_s=timeout_s)
    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend
    try:  # before Client(): a client that failed on a bad address hangs 20 s in __del__
        get_backend(parse_address(address)[0])
    except ValueError as e:  # unknown scheme, unparsable address
        raise ClusterSetupError(f"{address}: not a Dask scheduler address: {one_line(e)}") from None
    for attempt in (_probe, lambda a, t: distributed.Client(a, timeout=t, set_as_default=False)):
        try:
            client = attempt(address, timeout_s)
        except ValueError as e:  # e.g. a port out of range
            raise ClusterSetupError(f"{address}: not a Dask scheduler address: {one_line(e)}") from None
        except (OSError, TimeoutError) as e:
            why = f"no answer within {timeout_s:g} s" if "timed out" in str(e).lower() else one_line(e)
            raise ClusterError(f"{address}: cannot reach the Dask scheduler ({why})") from None
    return client


def _probe(address: str, timeout_s: float) -> None:
    """Raise what connecting to ``address`` raises (OSError, ValueError), in a thread of its own (its own event
    loop). Done before ``Client()``: a client whose connection failed hangs up to its timeout in ``__del__`` and
    prints a traceback there."""
    import asyncio
    import threading

    from distributed.comm import connect as comm_connect
    from distributed.security import Security

    failure: List[BaseException] = []

    async def go() -> None:
        comm = await comm_connect(address, timeout=timeout_s, **Security().get_connection_args("client"))
        await comm.close()

    def run() -> None:
        try:
            asyncio.run(go())
        except BaseException as e:  # handed to the caller's thread
            failure.append(e)

    t = threading.Thread(target=run, name="certinit-dask-probe", daemon=True)
    t.start()
    t.join()
    if failure:
        raise failure[0]


def one_line(e: BaseException) -> str:
    """``Type: message``, first line only."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0]}" if text else type(e).__name__


def close_quietly(client: Any, timeout_s: float = 2.0) -> None:
    """Close a client whose scheduler may be gone, without raising or waiting long."""
    try:
        client.close(timeout=timeout_s)
    except Exception as e:  # the scheduler is gone: nothing left to close cleanly
        logger.debug("closing the Dask client: %s", one_line(e))


# --------------------------------------------------------------------------------------
# the task (runs on a worker)
# --------------------------------------------------------------------------------------
def run_batch(works: Sequence[Callable[[], Any]]) -> Tuple[str, float, List[Any]]:
    """Run the jobs of one task on a Dask worker: (certinit version of the worker, seconds of work, results in
    job order). Top-level, so Dask pickles it by reference: a worker needs certinit installed, nothing else."""
    t0 = time.perf_counter()
    out = [w() for w in works]
    return __version__, time.perf_counter() - t0, out


# --------------------------------------------------------------------------------------
# sizing the tasks
# --------------------------------------------------------------------------------------
class TaskSizer:
    """Packs jobs into tasks of about ``task_seconds`` seconds: estimated seconds of a job = its cost × the
    measured worker seconds per cost unit (cumulative over the tasks back so far)."""

    def __init__(self, task_seconds: float = TASK_SECONDS, *, total_cost: Optional[float] = None,
                 max_jobs: int = MAX_JOBS_PER_TASK):
        self.task_seconds = float(task_seconds)
        self.max_jobs = max(1, int(max_jobs))
        self.remaining_cost = total_cost  # cost not yet submitted (None: unknown)
        self._seconds = 0.0
        self._cost = 0.0

    @property
    def seconds_per_unit(self) -> Optional[float]:
        """Measured worker seconds per cost unit; None before the first task is back."""
        return self._seconds / self._cost if self._cost > 0 else None

    def observe(self, cost: float, seconds: float) -> None:
        """A task of total ``cost`` took ``seconds`` on its worker."""
        self._cost += max(0.0, cost)
        self._seconds += max(0.0, seconds)

    def submitted(self, cost: float) -> None:
        if self.remaining_cost is not None:
            self.remaining_cost = max(0.0, self.remaining_cost - cost)

    def target_cost(self, threads: int) -> float:
        """Cost of the next task: ``task_seconds`` of work, less near the end (every thread still gets about
        two tasks of what is left); 0 (= one job) before any measurement."""
        rate = self.seconds_per_unit
        if rate is None or rate <= 0:
            return 0.0
        seconds = self.task_seconds
        if self.remaining_cost is not None:
            seconds = min(seconds, self.remaining_cost * rate / (2 * max(1, threads)))
        return seconds / rate


# --------------------------------------------------------------------------------------
# the runner (client side)
# --------------------------------------------------------------------------------------
class _Task:
    __slots__ = ("jobs", "costs", "alone")

    def __init__(self, jobs: List[Job], costs: List[float], alone: bool = False):
        self.jobs, self.costs = jobs, costs
        self.alone = alone  # a quarantined job: runs with nothing else in flight


def cluster_threads(client: Any) -> int:
    """Worker threads of the cluster now (0 while no worker is connected)."""
    return int(sum(client.nthreads().values()))


def run_jobs_on_client(client: Any, jobs: Iterable[Job], *, handle: Callable[[Any, Any], None],
                       flush: Callable[[], None], on_interrupt: Callable[[], None],
                       cost: Callable[[Any], float] = lambda _key: 1.0, total_cost: Optional[float] = None,
                       on_killed: Optional[Callable[[Any, str], Any]] = None,
                       task_seconds: float = TASK_SECONDS, in_flight_per_thread: int = IN_FLIGHT_PER_THREAD,
                       max_jobs_per_task: int = MAX_JOBS_PER_TASK, unit: str = "pair(s)",
                       name: str = "certinit") -> None:
    """Run ``(key, work)`` jobs on the Dask cluster of ``client`` and call ``handle(key, work())`` in the calling
    thread (see the module docstring). ``cost(key)``: a job's estimated cost (any unit, e.g. correspondences),
    ``total_cost``: the sum over all jobs when known (smaller tasks near the end). ``on_killed(key, why)``: the
    result of a job that kept killing its worker (None: raise :class:`ClusterError`). ``flush()`` runs after
    the last result, on Ctrl-C (then the KeyboardInterrupt is re-raised) and before a :class:`ClusterError`."""
    distributed = require_distributed()
    from distributed.scheduler import KilledWorker

    address = getattr(getattr(client, "scheduler", None), "address", None) or "the Dask scheduler"
    sizer = TaskSizer(task_seconds, total_cost=total_cost, max_jobs=max_jobs_per_task)
    in_flight: Dict[Any, _Task] = {}
    retry: Deque[_Task] = collections.deque()  # quarantined jobs, in job order
    completed = distributed.as_completed(loop=client.loop)
    it: Iterator[Job] = iter(jobs)
    exhausted = False
    threads, threads_at, waiting_logged = 0, -float("inf"), False
    handled = 0

    def lost(why: str) -> ClusterError:
        return ClusterError(f"{address}: lost the Dask scheduler ({why}); {handled} {unit} finished before "
                            "are saved, run the same command to continue")

    def refresh_threads() -> int:
        nonlocal threads, threads_at, waiting_logged
        if time.monotonic() - threads_at >= NTHREADS_REFRESH_S:
            try:
                threads = cluster_threads(client)
            except (OSError, TimeoutError) as e:
                raise lost(one_line(e)) from None
            threads_at = time.monotonic()
            if threads == 0 and not waiting_logged:
                logger.warning("%s: no Dask workers yet; tasks wait on the scheduler until workers join", address)
                waiting_logged = True
        return threads

    def next_task() -> Optional[_Task]:
        nonlocal exhausted
        if retry:  # quarantine: one suspect job at a time, alone on the cluster
            return retry.popleft() if not in_flight else None
        target = sizer.target_cost(max(1, threads))
        task = _Task([], [])
        while not exhausted and len(task.jobs) < sizer.max_jobs:
            job = next(it, None)
            if job is None:
                exhausted = True
                break
            task.jobs.append(job)
            task.costs.append(float(cost(job[0])))
            if sum(task.costs) >= target:
                break
        return task if task.jobs else None

    def submit(task: _Task) -> None:
        key = f"{name}-{len(task.jobs)}-{uuid.uuid4().hex}"
        fut = client.submit(run_batch, [w for _, w in task.jobs], key=key, pure=False)
        if not task.alone:
            sizer.submitted(sum(task.costs))
        in_flight[fut] = task
        completed.add(fut)

    def results_of(fut: Any, task: _Task) -> Optional[List[Any]]:
        """The task's results, or None when its jobs were queued again (split) / handed to on_killed."""
        try:
            worker_version, seconds, results = fut.result()
        except KilledWorker as e:
            if not task.alone:
                logger.warning("a task of %d %s was on Dask workers that kept dying; rerunning them one at a "
                               "time, alone on the cluster", len(task.jobs), unit)
                retry.extend(_Task([j], [c], alone=True) for j, c in zip(task.jobs, task.costs))
                return None
            why = f"the Dask worker running it died every time ({one_line(e)})"
            if on_killed is None:
                raise ClusterError(f"{task.jobs[0][0]}: {why}") from None
            return [on_killed(task.jobs[0][0], why)]
        except CancelledError as e:
            raise lost(getattr(e, "reason", None) or "its tasks were cancelled") from None
        except (OSError, TimeoutError) as e:
            raise lost(one_line(e)) from None
        except Exception as e:  # the task failed on the worker (not per job: certify_pair never raises)
            raise ClusterError(f"{address}: a Dask task failed on its worker: {one_line(e)}") from e
        if worker_version != __version__:
            raise ClusterError(f"{address}: a Dask worker runs certinit {worker_version}, this client "
                               f"{__version__}: install the same certinit on every worker")
        sizer.observe(sum(task.costs), seconds)
        return list(results)

    try:
        while True:
            limit = max(1, in_flight_per_thread) * max(1, refresh_threads())
            while len(in_flight) < (1 if retry else limit):
                task = next_task()
                if task is None:
                    break
                submit(task)
            if not in_flight:
                break
            fut = next(completed)
            task = in_flight.pop(fut)
            results = results_of(fut, task)
            if results is None:
                continue
            for (key, _), r in sorted(zip(task.jobs, results), key=lambda kr: kr[0][0]):
                handle(key, r)
                handled += 1
        flush()
    except KeyboardInterrupt:
        on_interrupt()
        _cancel(client, in_flight)
        flush()
        raise
    except ClusterError:
        _cancel(client, in_flight)
        flush()
        raise


def _cancel(client: Any, in_flight: Dict[Any, _Task]) -> None:
    try:
        client.cancel(list(in_flight), force=True)
    except Exception as e:  # the scheduler is gone: nothing to cancel
        logger.debug("cancelling the Dask tasks: %s", one_line(e))
