"""Audit an existing COLMAP reconstruction against certified optimal L∞ bounds (``certinit audit``).

For a model (``sparse/0``) and the database it was built from:

* **pairs**: for every pair of registered images with at least ``min_inliers`` verified inlier matches in the
  database, the model's relative pose ``cam2_from_cam1 = cam_from_world(image2) · cam_from_world(image1)⁻¹``
  (stored order ``image_id1 < image_id2``) is scored by its exact L∞ error on the pair's verified matches
  (``certinit._core.exact_errors``: the smallest angle by which both bearings must move to meet at a point in
  front of both cameras, the translation's scale being irrelevant) and compared with the certified interval
  [LB, UB] of :func:`certinit.certify_relative_pose` on the same bearings, started from the model's pose;
* **images**: for every registered image, the model's ``cam_from_world`` is scored by its L∞ error on the
  image's observations of 3-D points of the model (max over observations of ∠(v, R X + t)) and compared with
  the certified interval of :func:`certinit.certify_camera_pose` on the same observations.

Bearings are unit rays through each image's camera **as stored in the model** (refined intrinsics), from the
database's keypoints (:func:`certinit.colmap.reader.keypoint_bearings`, the certify path's validation). Angles are
radians; pixel values are ``tan(angle) · f`` with ``f`` the mean focal length of the camera(s) involved.

**Ratio.** ``ratio = max(model_error, a) / max(LB, a)`` with ``a = gap_abs`` (1e-6 rad by default, about
0.001 px at f = 1000): 1 means the model is as good as any pose can be (up to the certificate's gap; LB is below
the true optimum by at most the gap, so the ratio never flatters the model), and an error below ``a`` on both
sides counts as optimal instead of dividing by a vanishing bound.

**Rotation region (pairs).** The near-optimal rotation region is ``{R : min over translations of the L∞ error
with rotation R ≤ L_R}``, the region level ``L_R = UB · (1 + region_tol)`` (default ``region_tol`` 0.1; not
certify's τ, ``--max-error-px``). The model's rotation is
*inside* when a pose with that rotation reaching L_R is known: the model's own pose, or the witness of the engine's
fixed-rotation optimum (an exact, achieved cost, reported as ``rotation_best_rad``). It is *outside* when the
engine's relaxed cube test (Lemma 5 of docs/method.md, at half-side 0) proves that no translation reaches L_R with
that rotation. Otherwise the verdict is ``None`` (undecided). The certificate's surviving cubes are reported
too (``in_survivor_cube``), but a certificate that reached its gap has none: it excluded every rotation at level
``UB − gap`` and so does not localise the near-optimal rotations; this is why the verdict does not rely on them.
**Images** get the same verdict over camera centres (:func:`camera_rotation_region_verdict`).

**Modules.** This module is the runner (:func:`audit_reconstruction`, :class:`AuditProgress`); :mod:`certinit.audit`
re-exports the audit's public names from the modules that own them: :mod:`certinit.audit.item` (settings, the
per-item record and the per-item work), :mod:`certinit.audit.verdicts` (exact errors, region verdicts),
:mod:`certinit.audit.model` (model loading and checks, pair and image selection), :mod:`certinit.audit.report` (the
result, summary, table, JSON, CSV), :mod:`certinit.audit.plots`; the ``certinit_audit`` table is
:mod:`certinit.colmap.audit_table`'s.

Logging goes to the ``certinit`` logger only (nothing here prints).
"""

from __future__ import annotations

import collections
import functools
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Deque, Dict, List, Optional, Tuple

import numpy as np

from ..certificate import FAILED_STATUS
from ..colmap import audit_table
from .._version import __version__
from .item import (BUCKET_NAMES, IMAGE, PAIR,
                   AuditItem, AuditSettings, audit_image, audit_pair, bucket_of)
from .model import (SelectionSpec, match_model_to_database, select_audit_images, select_audit_pairs,
                    image_observations, load_model)
from .report import AuditResult
from ..colmap.reader import (BearingCache, ColmapProject, check_database, image_ids_from_pair_id, pair_correspondences,
                             read_project)
from ..runner.pool import RATE_WINDOW, eta_seconds, run_jobs

logger = logging.getLogger("certinit")


@dataclass
class AuditProgress:
    """Items done so far; ``counts`` by bucket (see :func:`bucket_of`)."""

    total: int
    done: int = 0
    counts: Dict[str, int] = field(default_factory=lambda: {k: 0 for k in BUCKET_NAMES})
    started: float = field(default_factory=time.perf_counter)
    last: Optional[AuditItem] = None
    completions: Deque[float] = field(default_factory=lambda: collections.deque(maxlen=RATE_WINDOW))

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started

    @property
    def eta_s(self) -> Optional[float]:
        return eta_seconds(self.done, self.total, self.started, self.completions, time.perf_counter())

    def line(self) -> str:
        c = self.counts
        eta = self.eta_s
        return (f"audited {self.done}/{self.total}: <=1% {c['within_1pct']}, <=10% {c['within_10pct']}, "
                f"<=2x {c['within_2x']}, >2x {c['above_2x']}, not audited {c['not_audited']}; elapsed "
                f"{self.elapsed:.1f} s" + (f", ETA {eta:.1f} s" if eta is not None else ""))


# --------------------------------------------------------------------------------------
# the whole model
# --------------------------------------------------------------------------------------
def audit_reconstruction(database: str, model: str, *, pairs: SelectionSpec = None, images: SelectionSpec = None,
                         settings: Optional[AuditSettings] = None, workers: int = 2, threads: Optional[int] = 1,
                         store: bool = True, keep_data: bool = False, batch_size: int = 32,
                         batch_seconds: float = 2.0, lock_timeout_s: float = 5.0,
                         progress: Optional[Callable[[AuditProgress], None]] = None,
                         log_every_s: float = 5.0, client: Any = None,
                         task_seconds: Optional[float] = None) -> AuditResult:
    """Audit a COLMAP model against certified L∞ optima (see the module docstring).

    Args:
        database: the COLMAP database the model was built from (keypoints, verified inlier matches).
        model: the model directory (``sparse/0``: cameras, images, points3D; binary or text).
        pairs: pair selection (:func:`parse_pairs_spec`); None = every registered pair with enough inliers.
        images: image selection (:func:`parse_images_spec`); None = every registered image.
        settings: :class:`AuditSettings`.
        workers: items audited at the same time (thread pool; the engine releases the GIL).
        threads: engine threads per item (1 by default: parallelism is across items).
        store: write the results into ``certinit_audit`` in ``database`` (batches of ``batch_size`` rows or
            ``batch_seconds``, one transaction each).
        keep_data: keep certificates and rays on the items (for plots).
        progress: called after every item with an :class:`AuditProgress`.
        client: a ``distributed.Client``: the items are audited on its Dask cluster (:mod:`certinit.runner.cluster`,
            tasks of about ``task_seconds`` seconds, default 2); this process still reads everything and writes
            every row; ``workers`` is then the tasks in flight per worker thread. A lost scheduler raises
            :class:`~certinit.runner.cluster.ClusterError` after the finished items are stored.

    Raises :class:`~certinit.colmap.reader.ProjectError` subclasses (one-line messages) for bad input, before
    anything is written.
    """
    settings = settings or AuditSettings()
    t_start = time.perf_counter()
    database = os.fspath(database)
    model = os.fspath(model)
    check_database(database, for_writing=store)
    verdicts = certify_verdicts(database)  # sqlite3, closed before pycolmap reads the file
    rec = load_model(model)
    registered_all = sorted(int(i) for i in rec.reg_image_ids())
    project = read_project(database, check=False, keypoints_for=registered_all)
    registered = match_model_to_database(rec, project, model)
    pair_ids, excluded = select_audit_pairs(project, registered, pairs, settings.min_inliers)
    image_ids = select_audit_images(project, registered, images)
    logger.info("%s: %d registered images; auditing %d pair(s) and %d image(s)%s", model, len(registered),
                len(pair_ids), len(image_ids),
                "" if not excluded else " (" + ", ".join(f"{v} {k}" for k, v in sorted(excluded.items())) + ")")
    # bearings through the model's cameras (refined intrinsics), from the database's keypoints
    mproj = ColmapProject(path=database, cameras={int(k): v for k, v in rec.cameras.items()},
                          images={i: rec.images[i] for i in registered}, geometries=project.geometries,
                          keypoints=project.keypoints)
    cache = BearingCache(mproj, tol_px=settings.tol_px)

    def focal(iid: int) -> Optional[float]:
        try:
            f = float(mproj.camera_of(iid).mean_focal_length())
        except Exception:  # a model without a focal length (e.g. equirectangular): no pixel columns
            return None
        return f if math.isfinite(f) and f > 0 else None

    # Each job is prepared in the main thread (bearings, poses: pycolmap calls that hold the GIL) and returns
    # the callable that a worker runs (the engine, which releases the GIL): a partial of a top-level function
    # over numpy arrays, Rigid3d and settings, so it also pickles for a Dask worker.
    sizes: Dict[Tuple[str, int], int] = {}  # item -> correspondences / observations, for sizing Dask tasks
    jobs: List[Tuple[Tuple[str, int], Callable[[], Callable[[], AuditItem]]]] = []
    for pid in pair_ids:
        def prep(pid=pid):
            i1, i2 = image_ids_from_pair_id(pid)
            pose = rec.images[i2].cam_from_world() * rec.images[i1].cam_from_world().inverse()
            pc = pair_correspondences(mproj, pid, cache)
            f1, f2 = focal(i1), focal(i2)
            f = None if f1 is None or f2 is None else 0.5 * (f1 + f2)
            sizes[(PAIR, pid)] = pc.num_used
            return functools.partial(audit_pair, pc, pose, settings, focal_px=f, threads=threads,
                                     keep_data=keep_data)
        jobs.append(((PAIR, pid), prep))
    for iid in image_ids:
        def prep(iid=iid):
            img = rec.images[iid]
            X, rays, dropped = image_observations(rec, iid, project.keypoints.get(iid, np.zeros((0, 2))),
                                                  mproj.camera_of(iid), tol_px=settings.tol_px)
            pose, f = img.cam_from_world(), focal(iid)
            sizes[(IMAGE, iid)] = int(X.shape[0])
            return functools.partial(audit_image, iid, img.name, pose, X, rays, settings, focal_px=f,
                                     num_dropped=dropped, threads=threads, keep_data=keep_data)
        jobs.append(((IMAGE, iid), prep))

    key = settings.key()
    version = __version__
    prog = AuditProgress(total=len(jobs))
    done: Dict[Tuple[str, int], AuditItem] = {}
    pending: List[Dict[str, Any]] = []
    written = 0
    last_flush = last_log = time.perf_counter()
    logged_at = 0

    def flush() -> None:
        nonlocal written, pending, last_flush
        if pending and store:
            written += audit_table.write_audit_rows(database, pending, timeout_s=lock_timeout_s)
        pending = []
        last_flush = time.perf_counter()

    def handle(k: Tuple[str, int], it: AuditItem) -> None:
        nonlocal last_log, logged_at
        if it.kind == PAIR and it.item_id in verdicts:
            it.certificate_status, it.certify_max_error_px = verdicts[it.item_id]
        done[k] = it
        pending.append(it.row(os.path.abspath(model), key, version))
        prog.done += 1
        prog.completions.append(time.perf_counter())
        prog.counts[bucket_of(it)] += 1
        prog.last = it
        logger.debug("%s %s: %s, model %s rad (%s px), LB %s rad (%s px), ratio %s", it.kind, it.label, it.status,
                     it.model_error_rad, _px_text(it.model_error_px), it.lower_bound_rad,
                     _px_text(it.lower_bound_px), it.ratio)
        if progress is not None:
            progress(prog)
        now = time.perf_counter()
        if len(pending) >= batch_size or now - last_flush >= batch_seconds:
            flush()
        if now - last_log >= log_every_s:
            logger.info(prog.line())
            last_log, logged_at = now, prog.done

    interrupted = False

    def on_interrupt() -> None:
        nonlocal interrupted
        interrupted = True
        logger.warning("interrupted: saving the %d finished item(s) not yet written", len(pending))

    # prep() runs in the main thread when the job is taken (reads and bearings), its result in a worker.
    prepared = ((k, prep()) for k, prep in jobs)
    if client is None:
        run_jobs(prepared, workers=workers, handle=handle, flush=flush, on_interrupt=on_interrupt,
                 thread_name="certinit-audit")
    else:
        _audit_on_cluster(client, prepared, rec, project, pair_ids, image_ids, sizes, handle=handle, flush=flush,
                          on_interrupt=on_interrupt, workers=workers, task_seconds=task_seconds)
    if jobs and math.isfinite(log_every_s) and logged_at != prog.done:
        logger.info(prog.line())
    items_p = [done[(PAIR, p)] for p in pair_ids if (PAIR, p) in done]
    items_i = [done[(IMAGE, i)] for i in image_ids if (IMAGE, i) in done]
    return AuditResult(database=database, model=model, settings=settings, pairs=items_p, images=items_i,
                       excluded_pairs=excluded, elapsed_s=time.perf_counter() - t_start, rows_written=written,
                       interrupted=interrupted)


def certify_verdicts(database: str) -> Dict[int, Tuple[str, Optional[float]]]:
    """pair id -> (status, τ in px) of every ``certinit_certificates`` row still current for its pair: the pair's
    ``two_view_geometries`` row is the one certify saw (not written) or wrote (its sha1). Empty without the table."""
    from ..colmap import writer as dbw
    certs, hashes = dbw.read_state(database)
    out: Dict[int, Tuple[str, Optional[float]]] = {}
    for pid, c in certs.items():
        expect = c.get("geometry_sha1") if c.get("geometry_written") else c.get("input_sha1")
        if c.get("status") and expect is not None and hashes.get(pid) == expect:
            tau = c.get("max_error_px")
            out[pid] = (str(c["status"]), None if tau is None else float(tau))
    return out


def _audit_on_cluster(client: Any, prepared, rec, project: ColmapProject, pair_ids: List[int],
                      image_ids: List[int], sizes: Dict[Tuple[str, int], int], *, handle, flush, on_interrupt,
                      workers: int, task_seconds: Optional[float]) -> None:
    """The audit's jobs on a Dask client (:func:`certinit.runner.cluster.run_jobs_on_client`): costs are correspondences
    / observations (+ a fixed part per item); an item that kept killing its worker is FAILED."""
    from ..runner.cluster import TASK_SECONDS, run_jobs_on_client

    offset = 50  # per item, in correspondences: the setup and the start

    def killed(k: Tuple[str, int], why: str) -> AuditItem:
        kind, ident = k
        if kind == PAIR:
            i1, i2 = image_ids_from_pair_id(ident)
            return AuditItem(kind=PAIR, item_id=ident, image_id1=i1, name1=rec.images[i1].name, image_id2=i2,
                             name2=rec.images[i2].name, status=FAILED_STATUS, reason=why)
        return AuditItem(kind=IMAGE, item_id=ident, image_id1=ident, name1=rec.images[ident].name,
                         status=FAILED_STATUS, reason=why)

    total = sum(offset + project.geometries[p].num_inliers for p in pair_ids if p in project.geometries)
    total += sum(offset + int(rec.images[i].num_points3D) for i in image_ids)
    run_jobs_on_client(client, prepared, handle=handle, flush=flush, on_interrupt=on_interrupt,
                       cost=lambda k: offset + sizes.pop(k, 0), total_cost=float(total), on_killed=killed,
                       in_flight_per_thread=workers, unit="item(s)", name="certinit-audit",
                       task_seconds=TASK_SECONDS if task_seconds is None else task_seconds)


def _px_text(v: Optional[float]) -> str:
    """Pixels for a -v log line (``?`` without a focal length)."""
    return "?" if v is None else f"{v:.3f}"
