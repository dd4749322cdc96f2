"""Certifying every selected pair of a COLMAP project and writing the results back.

:func:`certify_project` is the library entry point behind ``certinit certify``:

1. pre-flight check of the file (one-line errors, nothing written);
2. read cameras, images, keypoints and verified inlier matches through pycolmap
   (the pycolmap database is closed again before anything else touches the file);
3. select pairs (:mod:`certinit.colmap.pairs`), skip pairs already certified with the same
   settings (resume) unless ``overwrite``;
4. certify pairs in parallel on a thread pool (2 workers by default; the engine
   releases the GIL).  Small pairs run the engine single-threaded, big pairs
   (more than ``big_pair`` correspondences) with all cores.  Each pair starts from
   ``pycolmap.estimate_relative_pose`` on the rays (angular RANSAC threshold)
   refined by ``pycolmap.refine_relative_pose``;
5. write results in batches, one SQLite transaction per batch
   (:mod:`certinit.colmap.writer`), so an interrupted run leaves a consistent
   database and the next run continues.

Progress is reported through the ``certinit`` logger and an optional callback.
"""

from __future__ import annotations

import collections
import functools
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Deque, Dict, List, Optional, Sequence

from ..certificate import FAILED_STATUS
from ..colmap import writer as dbw
from ..colmap.reader import BearingCache, PairSelectionError, check_database, pair_correspondences, read_project
from ..colmap.pairs import PairSelection, PairSpec, select_pairs
from .pool import RATE_WINDOW, eta_seconds, run_jobs
from .certificate_row import to_write
from .pair import (AMBIGUOUS, CERTIFIED, FAILED, GAP_NOT_REACHED, GROUPS, INCONSISTENT, SKIPPED, CertifySettings,
                   PairResult, certify_pair, pair_focal_px)

logger = logging.getLogger("certinit")

#: a pair's cost for sizing Dask tasks: correspondences + this (RANSAC start, setup; in correspondences)
PAIR_COST_OFFSET = 50


def _fmt_num(v: Optional[float], fmt: str = ".3f") -> str:
    return "?" if v is None else format(v, fmt)


@dataclass
class Progress:
    total: int
    done: int = 0
    counts: Dict[str, int] = field(default_factory=lambda: {g: 0 for g in GROUPS})
    started: float = field(default_factory=time.perf_counter)
    last: Optional[PairResult] = None
    completions: Deque[float] = field(default_factory=lambda: collections.deque(maxlen=RATE_WINDOW))

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    @property
    def eta_s(self) -> Optional[float]:
        return eta_seconds(self.done, self.total, self.started, self.completions, time.perf_counter())

    def line(self) -> str:
        eta = self.eta_s
        c = self.counts
        return (f"pairs {self.done}/{self.total}: optimal {c[CERTIFIED]}, ambiguous {c[AMBIGUOUS]}, "
                f"inconsistent {c[INCONSISTENT]}, at a limit {c[GAP_NOT_REACHED]}, failed {c[FAILED]}, "
                f"skipped {c[SKIPPED]}; "
                f"elapsed {self.elapsed:.1f} s" + (f", ETA {eta:.1f} s" if eta is not None else ""))


@dataclass
class ProjectResult:
    database: str
    settings: CertifySettings
    selection: PairSelection
    results: List[PairResult]
    already_done: List[int]  # pair ids skipped because certified with the same settings
    geometries_written: int
    elapsed_s: float
    dry_run: bool
    interrupted: bool = False
    certificate_rows: List[Dict[str, Any]] = field(default_factory=list)
    """Every selected pair's ``certinit_certificates`` row, in the selection's order: the row this run made (a dry
    run: the row it would have written, ``geometry_written`` = would be written, ``created_at`` None) or, for a
    pair already done, the stored one. The per-pair account of ``certify --json/--csv``
    (:func:`certinit.runner.report.pair_record`)."""

    def written_pose_counts(self) -> Dict[str, int]:
        """Pairs by what their row holds after this run (docs/database.md, "The written pose"): ``refined``,
        ``linf`` (rows written), ``colmap`` (kept, certified), ``colmap_outside_region`` (kept, not certified)."""
        out = {k: 0 for k in ("refined", "linf", "colmap", "colmap_outside_region", "demoted", "repaired")}
        for r in self.results:
            if r.written_pose in out:
                out[r.written_pose] += 1
        return out

    def counts(self) -> Dict[str, int]:
        c = {g: 0 for g in GROUPS}
        for r in self.results:
            c[r.group] += 1
        return c

    @property
    def pairs_per_second(self) -> float:
        return len(self.results) / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    def __repr__(self) -> str:
        # one line: every pair's result stays in .results
        c = self.counts()
        n = self.geometries_written
        wrote = "dry run" if self.dry_run else f"{n} geometr{'y' if n == 1 else 'ies'} written"
        return (f"ProjectResult({os.path.basename(self.database)}, {len(self.results)} pair(s): optimal "
                f"{c[CERTIFIED]}, ambiguous {c[AMBIGUOUS]}, inconsistent {c[INCONSISTENT]}, at a limit "
                f"{c[GAP_NOT_REACHED]}, failed {c[FAILED]}, skipped {c[SKIPPED]}; {len(self.already_done)} already "
                f"done; {wrote}; {self.elapsed_s:.1f} s" + ("; interrupted" if self.interrupted else "") + ")")


# --------------------------------------------------------------------------------------
# many pairs
# --------------------------------------------------------------------------------------
def certify_project(database: str, *, settings: Optional[CertifySettings] = None,
                    pairs: Optional[Sequence[PairSpec]] = None, pairs_file: Optional[str] = None,
                    workers: int = 2, threads: Optional[int] = None, big_pair: int = 2000,
                    dry_run: bool = False, overwrite: bool = False, batch_size: int = 32,
                    batch_seconds: float = 2.0, lock_timeout_s: float = 5.0,
                    progress: Optional[Callable[[Progress], None]] = None,
                    log_every_s: float = 5.0, client: Any = None,
                    task_seconds: Optional[float] = None) -> ProjectResult:
    """Certify the selected pairs of a COLMAP database and (unless ``dry_run``) write
    geometries and certificates back.  See the module docstring.

    ``threads``: engine threads per pair. ``None`` (default) = 1 for pairs with at most
    ``big_pair`` correspondences, all cores for bigger ones.  ``workers``: pairs in flight.
    Raises :class:`~certinit.colmap.reader.ProjectError` subclasses (one-line message) for bad
    input; per-pair problems end up in the results (SKIPPED / FAILED).

    ``client``: a ``distributed.Client``; the pairs are then certified on its Dask cluster
    (:mod:`certinit.runner.cluster`): this process reads the database, ships the bearings in tasks of
    about ``task_seconds`` seconds of work (default 2 s) and writes every result back itself;
    ``workers`` is then the number of tasks in flight per worker thread of the cluster, and
    ``threads`` defaults to 1 for every pair (the Dask worker threads are the parallelism).
    A lost scheduler raises :class:`~certinit.runner.cluster.ClusterError` after the finished pairs
    are committed.
    """
    settings = settings or CertifySettings()
    settings.validate()  # the engine's checks, once for the run (not once per pair)
    t_start = time.perf_counter()
    database = os.fspath(database)
    check_database(database, for_writing=not dry_run)
    project = read_project(database, check=False, raw_matches=(settings.source == "matches"))
    if not project.geometries:
        raise PairSelectionError(f"{database}: no verified image pairs (two_view_geometries is empty); run COLMAP's "
                                 "feature matching with geometric verification first (e.g. pycolmap.match_exhaustive)")
    dbw.use_colmaps_own_poses(project, database)
    selection = select_pairs(project, min_inliers=settings.min_inliers, pairs=pairs, pairs_file=pairs_file)
    logger.info("%s: %d images, %d two-view geometries; %s", database, len(project.images),
                len(project.geometries), selection.summary())
    certs, hashes = dbw.read_state(database)
    key = settings.key()
    todo: List[int] = []
    already: List[int] = []
    for pid in selection.pair_ids:
        c = certs.get(pid)
        # A FAILED pair is always retried: its failure may not come back (a killed worker, memory, an error fixed
        # since); SKIPPED ones are decided by the input alone.
        if c is not None and not overwrite and c.get("settings") == key and c.get("status") != FAILED_STATUS:
            kept_sha = c.get("geometry_written") or c.get("geometry_certified")
            expect = c.get("geometry_sha1") if kept_sha else c.get("input_sha1")
            if expect is not None and hashes.get(pid) == expect:
                already.append(pid)
                continue
        todo.append(pid)
    if already:
        logger.info("%d pair(s) already certified with the same settings: not redone (use --overwrite)",
                    len(already))
    # Largest pairs first (stable, by verified inliers): a long pair started last leaves the other workers idle
    # (bundler_et: its 509-inlier pair, 1.2 s of a 2 s run, started 8th from last).
    todo.sort(key=lambda p: -project.geometries[p].num_inliers)
    cache = BearingCache(project, tol_px=settings.tol_px)
    prog = Progress(total=len(todo))
    results: List[PairResult] = []
    pending_writes: List[dbw.PairWrite] = []
    made: List[dbw.PairWrite] = []  # every row made, for ProjectResult.certificate_rows
    written = 0
    last_flush = time.perf_counter()
    last_log = time.perf_counter()
    logged_at = [0]  # pairs done when the progress line was last logged (a list: assigned inside handle())
    interrupted = False

    def flush() -> None:
        nonlocal written, last_flush, pending_writes
        if pending_writes and not dry_run:
            written += dbw.write_batch(database, pending_writes, timeout_s=lock_timeout_s)
            logger.debug("committed a batch of %d pair(s)", len(pending_writes))
        pending_writes = []
        last_flush = time.perf_counter()

    def handle(r: PairResult) -> None:
        nonlocal last_log
        results.append(r)
        pw = to_write(project, r, settings, hashes.get(r.pair_id))
        pending_writes.append(pw)
        made.append(pw)
        prog.done += 1
        prog.completions.append(time.perf_counter())
        prog.counts[r.group] += 1
        prog.last = r
        if r.group in (FAILED, SKIPPED):
            logger.warning("pair %s %s: %s: %s", r.name1, r.name2, r.status.lower(), r.reason)
        else:
            logger.debug("pair %s %s: %s UB %.3g LB %.3g rad (%s / %s px at f = %s px; %d corr., %.2f s)", r.name1,
                         r.name2, r.status, r.upper_bound_rad, r.lower_bound_rad, _fmt_num(r.upper_bound_px),
                         _fmt_num(r.lower_bound_px), _fmt_num(r.focal_px, ".1f"), r.num_used, r.seconds)
        if progress is not None:
            progress(prog)
        now = time.perf_counter()
        if now - last_log >= log_every_s:
            logger.info(prog.line())
            last_log = now
            logged_at[0] = sum(prog.counts.values())
        if len(pending_writes) >= batch_size or now - last_flush >= batch_seconds:
            flush()

    def on_interrupt() -> None:
        nonlocal interrupted
        interrupted = True
        logger.warning("interrupted: saving the %d finished pair(s) not yet written", len(pending_writes))

    sizes: Dict[int, int] = {}  # pair id -> correspondences, for sizing the Dask tasks

    def jobs():
        # Reading a pair's correspondences and bearings happens here, in the main thread; certifying in a worker.
        for pid in todo:
            pc = pair_correspondences(project, pid, cache, source=settings.source)
            small = pc.num_used <= big_pair or client is not None  # on a cluster: 1 engine thread per pair
            nthreads = threads if threads is not None else (1 if small else None)
            focal = pair_focal_px(project, pc.image_id1, pc.image_id2)
            sizes[pid] = pc.num_used
            yield pid, functools.partial(certify_pair, pc, settings, focal_px=focal, threads=nthreads)

    if client is None:
        run_jobs(jobs(), workers=workers, handle=lambda _pid, r: handle(r), flush=flush, on_interrupt=on_interrupt)
    else:
        from .cluster import TASK_SECONDS, run_jobs_on_client

        def killed(pid: int, why: str) -> PairResult:
            i1, i2 = project.geometries[pid].image_id1, project.geometries[pid].image_id2
            return PairResult(pair_id=pid, image_id1=i1, image_id2=i2, name1=project.images[i1].name,
                              name2=project.images[i2].name, status=FAILED_STATUS, reason=why)

        run_jobs_on_client(client, jobs(), handle=lambda _pid, r: handle(r), flush=flush, on_interrupt=on_interrupt,
                           cost=lambda pid: PAIR_COST_OFFSET + sizes.pop(pid, 0),
                           total_cost=sum(PAIR_COST_OFFSET + project.geometries[p].num_inliers for p in todo),
                           on_killed=killed, in_flight_per_thread=workers,
                           task_seconds=TASK_SECONDS if task_seconds is None else task_seconds)
    elapsed = time.perf_counter() - t_start
    if todo and math.isfinite(log_every_s) and logged_at[0] != sum(prog.counts.values()):
        logger.info(prog.line())  # the final state, unless the periodic line just showed it
    by_pid: Dict[int, Dict[str, Any]] = {pid: dict(certs[pid]) for pid in already}
    for pw in made:  # a row with a geometry is one certinit writes (a dry run: would write)
        row = dict(pw.cert)
        row["geometry_written"] = int(pw.geometry is not None)
        by_pid[int(row["pair_id"])] = row
    rows = [by_pid[pid] for pid in selection.pair_ids if pid in by_pid]
    return ProjectResult(database=database, settings=settings, selection=selection, results=results,
                         already_done=already, geometries_written=written, elapsed_s=elapsed,
                         dry_run=dry_run, interrupted=interrupted, certificate_rows=rows)
