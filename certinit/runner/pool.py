"""The worker pool shared by ``certify_project`` and ``audit_reconstruction``.

Jobs are prepared in the calling (main) thread — reading the database, building bearings — and run in worker
threads (the engine releases the GIL). Results are handed back in the main thread, so writing them needs no
locks; at most ``2·workers`` jobs are in flight, so memory stays bounded on large projects.
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from typing import Any, Callable, Deque, Dict, Hashable, Iterable, Optional, Tuple

from threadpoolctl import threadpool_limits

#: completions the rate is measured over (recent ones: the mix of pair sizes changes during a run)
RATE_WINDOW = 20


def rate_per_second(done: int, started: float, completions: Deque[float]) -> Optional[float]:
    """Items per second over the last :data:`RATE_WINDOW` completion times (from the start while fewer)."""
    if done <= 0 or not completions:
        return None
    if len(completions) >= RATE_WINDOW:
        span, n = completions[-1] - completions[0], len(completions) - 1
    else:
        span, n = completions[-1] - started, len(completions)
    return n / span if span > 0 else None


def eta_seconds(done: int, total: int, started: float, completions: Deque[float], now: float) -> Optional[float]:
    """Seconds left: the remaining items at the recent rate, less the time since the last completion (work on
    the items in flight has gone on since). ``elapsed / done × remaining`` was 10–40 s off near the end of real
    runs (pairs finish in bursts). None before the first completion."""
    if done <= 0 or not completions:
        return None
    if total <= done:
        return 0.0
    rate = rate_per_second(done, started, completions)
    if not rate:
        return None
    return max(0.0, (total - done) / rate - (now - completions[-1]))


def run_jobs(jobs: Iterable[Tuple[Hashable, Callable[[], Any]]], *, workers: int,
             handle: Callable[[Any, Any], None], flush: Callable[[], None],
             on_interrupt: Callable[[], None], thread_name: str = "certinit") -> None:
    """Run ``(key, work)`` jobs on ``workers`` threads and call ``handle(key, work())`` in the main thread.

    Advancing ``jobs`` prepares the next job (main thread). Results finished together are handled in key order.
    ``flush()`` runs after the last result. On Ctrl-C, queued jobs are cancelled, ``on_interrupt()`` and
    ``flush()`` run (so finished results are saved), and the KeyboardInterrupt is re-raised without waiting for
    the jobs still running.
    """
    workers = max(1, int(workers))
    # One BLAS thread while jobs run: numpy's products here are tiny (bearings × 3×3), and OpenBLAS's idle
    # threads spin after each of them on the cores the engine's own threads need (measured on sacre_coeur,
    # 2 cores: 6 % of the wall time; docs/benchmarks.md).
    with threadpool_limits(limits=1, user_api="blas"):
        _run_jobs(jobs, workers=workers, handle=handle, flush=flush, on_interrupt=on_interrupt,
                  thread_name=thread_name)


def _run_jobs(jobs: Iterable[Tuple[Hashable, Callable[[], Any]]], *, workers: int,
              handle: Callable[[Any, Any], None], flush: Callable[[], None],
              on_interrupt: Callable[[], None], thread_name: str) -> None:
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=thread_name)
    in_flight: Dict[Future, Any] = {}
    interrupted = False
    try:
        it = iter(jobs)
        exhausted = False
        while True:
            while not exhausted and len(in_flight) < 2 * workers:
                nxt = next(it, None)
                if nxt is None:
                    exhausted = True
                    break
                key, work = nxt
                in_flight[pool.submit(work)] = key
            if not in_flight:
                break
            done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: in_flight[f]):
                key = in_flight.pop(f)
                handle(key, f.result())
        flush()
    except KeyboardInterrupt:
        interrupted = True
        on_interrupt()
        for f in in_flight:
            f.cancel()
        flush()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=not interrupted, cancel_futures=True)
