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
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Deque, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .._version import __version__
from ..bounds_view import BoundsInPixels, extent_bounded, fmt_extent
from ..colmap import writer as dbw
from ..colmap.reader import (BearingCache, ColmapProject, PairCorrespondences, PairSelectionError, check_database,
                             pair_correspondences, read_project)
from ..colmap.pairs import PairSelection, PairSpec, select_pairs
from .pool import RATE_WINDOW, eta_seconds, run_jobs
from .certificate_row import to_write as to_write  # re-exported: certinit.runner.project.to_write (benchmarks/dask.py)
from ..refined_pose import RefinedPose
from ..written_pose import StoredPoseCheck, WriteChoice, check_stored
from ..written_pose import choose as choose_written_pose

logger = logging.getLogger("certinit")

#: status groups used for counts and exit codes
CERTIFIED = "certified"
AMBIGUOUS = "ambiguous"
INCONSISTENT = "inconsistent"
GAP_NOT_REACHED = "gap_not_reached"
FAILED = "failed"
SKIPPED = "skipped"
GROUPS = (CERTIFIED, AMBIGUOUS, INCONSISTENT, GAP_NOT_REACHED, FAILED, SKIPPED)
#: a pair's cost for sizing Dask tasks: correspondences + this (RANSAC start, setup; in correspondences)
PAIR_COST_OFFSET = 50
#: --write choices: only pinned-down optimal poses (default), or every engine result (the old behaviour)
WRITE_PINNED = "pinned"
WRITE_ALL = "all"


def _version() -> str:
    return __version__


@dataclass(frozen=True)
class SearchSettings:
    """The search settings that certify (:class:`CertifySettings`) and audit (:class:`~certinit.audit.AuditSettings`)
    share, the first fields of both, and the JSON key stored with every row (``key``: sorted, compact).
    ``min_inliers`` and ``tol_px`` are in both too, but each class declares them: they stand at different places
    in the two field orders, which ``as_dict`` and so the JSON outputs keep."""

    gap_tol: float = 0.01  #: relative gap of the certificates
    gap_abs: float = 1e-6  #: absolute gap (rad); ~float32 keypoint precision, avoids chasing 1% of ~0
    time_limit_s: float = 60.0  #: per pair (audit: per item)

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def key(self) -> str:
        return dbw.settings_json(self.as_dict())


@dataclass(frozen=True)
class CertifySettings(SearchSettings):
    """Everything that changes a pair's result.  Two runs with equal settings give
    the same certificate, so a pair certified with equal settings is not redone."""

    mode: str = "default"
    max_cubes: Optional[int] = None
    min_inliers: int = 15
    tol_px: float = 1e-2
    source: str = "inliers"
    ransac_max_error_px: float = 4.0
    max_error_px: Optional[float] = 4.0  # τ: the verification threshold (COLMAP's default), pixels; None: no test
    region_factor: float = 1.5
    max_rotation_extent_deg: float = 2.0
    max_translation_extent_deg: float = 10.0
    stop_if_ambiguous: bool = True
    write: str = WRITE_PINNED
    refine: bool = True  # write the refined pose (certinit/refined_pose.py) instead of the L∞ one
    demote: Optional[str] = None
    """``"inconsistent"``: store every INCONSISTENT pair's row as COLMAP's DEGENERATE (only its config changes;
    ``restore`` puts it back), so COLMAP's mappers leave the pair out. None (default): leave such rows alone."""

    def key(self) -> str:
        d = self.as_dict()
        if d.get("demote") is None:
            d.pop("demote", None)  # the key of every run before --demote existed: their pairs stay done
        return dbw.settings_json(d)


@dataclass
class PairResult(BoundsInPixels):
    pair_id: int
    image_id1: int
    image_id2: int
    name1: str
    name2: str
    status: str  # OPTIMAL | AMBIGUOUS | INCONSISTENT | TIME_LIMIT | CUBE_LIMIT | RESOLUTION_LIMIT | SKIPPED | FAILED
    reason: Optional[str] = None
    num_input: int = 0
    num_used: int = 0
    dropped: Dict[str, int] = field(default_factory=dict)
    upper_bound_rad: Optional[float] = None
    lower_bound_rad: Optional[float] = None
    initial_upper_bound_rad: Optional[float] = None
    focal_px: Optional[float] = None
    rotation: Optional[np.ndarray] = None
    translation: Optional[np.ndarray] = None
    cubes: Optional[int] = None
    seconds: float = 0.0
    threads: Optional[int] = None
    matches: Optional[np.ndarray] = None  # used matches (stored order)
    max_error_px: Optional[float] = None
    region_level_rad: Optional[float] = None
    rotation_extent_deg: Optional[float] = None
    translation_extent_deg: Optional[float] = None
    region_pinned: bool = False
    ambiguous: bool = False
    witness_rotation: Optional[np.ndarray] = None
    witness_translation: Optional[np.ndarray] = None
    witness_cost_rad: Optional[float] = None
    refined: Optional[RefinedPose] = None  # the robust least-squares pose inside the region (None: none)
    stored_check: Optional[StoredPoseCheck] = None  # the row's stored pose measured the same way
    written_pose: Optional[str] = None  # set when the certificate row is made: what the row holds (written_pose.py)
    refine_seconds: float = 0.0  # of ``seconds``: the refinement's part

    @property
    def group(self) -> str:
        if self.status == "OPTIMAL":
            return CERTIFIED
        if self.status == "AMBIGUOUS":
            return AMBIGUOUS
        if self.status == "INCONSISTENT":
            return INCONSISTENT
        if self.status in dbw.ENGINE_STATUSES:
            return GAP_NOT_REACHED
        return SKIPPED if self.status == "SKIPPED" else FAILED

    def take_certificate(self, cert: Any) -> None:
        """Fill the engine's fields from a :class:`certinit.RelativePoseCertificate` (status, reason when not
        final, bounds in radians, pose with unit translation, region, witness, cubes)."""
        self.status = cert.status.name
        if not cert.status.is_final:
            self.reason = f"gap not reached ({cert.status.value})"
        if math.isfinite(cert.region_level_rad):
            self.region_level_rad = float(cert.region_level_rad)
            self.rotation_extent_deg = float(cert.rotation_extent_deg)
            self.translation_extent_deg = float(cert.translation_extent_deg)
            self.region_pinned = bool(cert.region_pinned)
        self.ambiguous = bool(cert.ambiguous)
        if cert.witness is not None:
            self.witness_rotation = np.asarray(cert.witness.rotation.matrix(), float)
            self.witness_translation = np.asarray(cert.witness.translation, float)
            self.witness_cost_rad = float(cert.witness_cost_rad)
        self.upper_bound_rad = float(cert.upper_bound_rad)
        self.lower_bound_rad = float(cert.lower_bound_rad)
        self.initial_upper_bound_rad = float(cert.stats.initial_upper_bound_rad)
        self.rotation = np.asarray(cert.rotation, float)
        t = np.asarray(cert.translation, float)
        n = float(np.linalg.norm(t))
        self.translation = t / n if n > 1e-12 else np.zeros(3)
        self.cubes = int(cert.stats.cubes_tested)
        self.refined = cert.refined
        self.refine_seconds = float(cert.refine_seconds)

    def geometry_decision(self, settings: "CertifySettings") -> Tuple[bool, Optional[str]]:
        """(write a CALIBRATED geometry?, why not / what was written). Default policy: only an OPTIMAL pair
        whose UB is within τ and whose certified region lies inside both thresholds (docs/database.md)."""
        if self.status not in dbw.ENGINE_STATUSES or self.rotation is None:
            return False, self.reason
        if self.status == "NUMERICAL_ERROR":
            # The pose's exact error is not a number: nothing is certified, not even under --write all.
            return False, "numerical error: the returned pose's exact error is not a number"
        if settings.write == WRITE_ALL:
            return True, self.reason
        px = self.px
        if self.status == "INCONSISTENT":
            return False, (f"inconsistent: no pose fits all {self.num_used} correspondences within "
                           f"{settings.max_error_px:g} px (LB {_fmt_px(px(self.lower_bound_rad))})")
        if self.status == "AMBIGUOUS" or self.ambiguous:
            wc = px(self.witness_cost_rad) if self.witness_cost_rad is not None else None
            fits = f"{_fmt_px(wc)} ≤ L = " if wc is not None and math.isfinite(wc) else "within L = "
            return False, (f"ambiguous: a pose {_fmt_deg(self.witness_rotation_deg)} / "
                           f"{_fmt_deg(self.witness_translation_deg)} away (rotation / baseline direction) fits "
                           f"at {fits}{_fmt_px(px(self.region_level_rad))} ({settings.region_factor:g}×UB)")
        if self.status != "OPTIMAL":
            return False, self.reason
        ub_px = px(self.upper_bound_rad)  # set for every engine result (certify_pair always has a focal length)
        if settings.max_error_px is not None and ub_px is not None and ub_px > settings.max_error_px:
            return False, f"UB {_fmt_px(ub_px)} above τ = {settings.max_error_px:g} px"
        if not self.region_pinned:
            return False, (f"region not pinned down: rotation {_fmt_bound(self.rotation_extent_deg)}, baseline "
                           f"direction {_fmt_bound(self.translation_extent_deg)} (thresholds "
                           f"{settings.max_rotation_extent_deg:g}° / {settings.max_translation_extent_deg:g}°)")
        return True, None

    def measure_stored_pose(self, pc: PairCorrespondences) -> None:
        """Measure the row's stored pose as the refinement measured its own (``stored_check``), when both exist."""
        if (self.refined is not None and pc.stored_pose is not None and self.rotation is not None
                and self.translation is not None):
            self.stored_check = check_stored(pc.stored_pose, pc.rays1, pc.rays2, self.refined, self.rotation,
                                             self.translation)

    def written_pose_choice(self) -> WriteChoice:
        """Which pose the row holds if the write policy passes this pair (:func:`certinit.written_pose.choose`)."""
        inf = math.inf
        return choose_written_pose(
            self.refined, self.stored_check, level_rad=inf if self.region_level_rad is None else self.region_level_rad,
            rotation_extent_deg=inf if self.rotation_extent_deg is None else self.rotation_extent_deg,
            translation_extent_deg=inf if self.translation_extent_deg is None else self.translation_extent_deg,
            focal_px=self.focal_px or 1.0)

    @property
    def witness_rotation_deg(self) -> Optional[float]:
        if self.witness_rotation is None or self.rotation is None:
            return None
        c = (np.trace(self.rotation.T @ self.witness_rotation) - 1.0) / 2.0
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))

    @property
    def witness_translation_deg(self) -> Optional[float]:
        """Angle between the baseline directions (camera-2 centres in camera 1) of the pose and the witness."""
        if self.witness_rotation is None or self.rotation is None or self.translation is None:
            return None
        a = -self.rotation.T @ self.translation
        b = -self.witness_rotation.T @ self.witness_translation
        na, nb = np.linalg.norm(a), np.linalg.norm(b)
        if na < 1e-12 or nb < 1e-12:
            return None
        return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / (na * nb))))))


def _fmt_px(v: Optional[float]) -> str:
    return "?" if v is None else f"{v:.2f} px"


def _fmt_deg(v: Optional[float]) -> str:
    return "?" if v is None else f"{v:.2f}°"


def _fmt_num(v: Optional[float], fmt: str = ".3f") -> str:
    return "?" if v is None else format(v, fmt)


def _fmt_bound(v: Optional[float]) -> str:
    """``≤ 1.23°`` for a region's extent, or ``not bounded`` / ``not computed`` (never 180°)."""
    return f"≤ {fmt_extent(v)}" if extent_bounded(v) else fmt_extent(v)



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
        out = {k: 0 for k in ("refined", "linf", "colmap", "colmap_outside_region", "demoted")}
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
# one pair
# --------------------------------------------------------------------------------------
def use_colmaps_own_poses(project: ColmapProject, database: str) -> None:
    """The stored pose a certificate is compared with is COLMAP's own: for a row certinit wrote earlier, the pose of
    the row it replaced (``certinit_backup``), not certinit's. Sets ``TwoViewRecord.stored_pose`` in place."""
    for pid, pose in dbw.backed_up_poses(database).items():
        rec = project.geometries.get(pid)
        if rec is not None:
            rec.stored_pose = pose


def pair_focal_px(project: ColmapProject, image_id1: int, image_id2: int) -> float:
    """Focal length used for pixel conversions: mean of both cameras' mean focal lengths."""
    f1 = float(project.camera_of(image_id1).mean_focal_length())
    f2 = float(project.camera_of(image_id2).mean_focal_length())
    return 0.5 * (f1 + f2)


def certify_correspondences(pc: PairCorrespondences, settings: CertifySettings, *, focal_px: float,
                            threads: Optional[int], refine: Optional[bool] = None):
    """The certificate of one pair's correspondences under ``settings``: RANSAC start, τ and the region
    thresholds converted at the pair's focal length (pixels → radians). ``refine`` (default ``settings.refine``):
    also the refined pose, started from the row's stored one too (:func:`refine_pair`). Raises the API's input
    errors."""
    from ..relative_pose import certify_relative_pose, ransac_relative_pose

    import pycolmap

    init = ransac_relative_pose(pc.rays1, pc.rays2, math.atan2(settings.ransac_max_error_px, focal_px))
    tau = None if settings.max_error_px is None else math.atan2(settings.max_error_px, focal_px)
    stored = [] if pc.stored_pose is None else [pycolmap.Rigid3d(pycolmap.Rotation3d(pc.stored_pose[0]),
                                                                 pc.stored_pose[1])]
    return certify_relative_pose(
        pc.rays1, pc.rays2, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs,
        time_limit_s=settings.time_limit_s, threads=threads, initial_pose=init, mode=settings.mode,
        max_cubes=settings.max_cubes, max_error_rad=tau, region_factor=settings.region_factor,
        max_rotation_extent_deg=settings.max_rotation_extent_deg,
        max_translation_extent_deg=settings.max_translation_extent_deg, stop_if_ambiguous=settings.stop_if_ambiguous,
        refine=settings.refine if refine is None else refine, refine_from=stored)


def refine_pair(cert: Any, pc: PairCorrespondences) -> Any:
    """``cert`` with its refined pose (:func:`certinit.relative_pose.refine_certificate`), started from the row's
    stored pose too."""
    import pycolmap

    from ..relative_pose import refine_certificate

    stored = [] if pc.stored_pose is None else [pycolmap.Rigid3d(pycolmap.Rotation3d(pc.stored_pose[0]),
                                                                 pc.stored_pose[1])]
    return refine_certificate(cert, pc.rays1, pc.rays2, refine_from=stored)


def certify_pair(pc: PairCorrespondences, settings: CertifySettings, *, focal_px: float,
                 threads: Optional[int]) -> PairResult:
    """Certify one pair's correspondences; never raises for per-pair problems."""
    from ..errors import InputError, TooFewCorrespondencesError

    res = PairResult(pair_id=pc.pair_id, image_id1=pc.image_id1, image_id2=pc.image_id2, name1=pc.name1,
                     name2=pc.name2, status="FAILED", num_input=pc.num_input, num_used=pc.num_used,
                     dropped=dict(pc.dropped), focal_px=focal_px, threads=threads, matches=pc.matches)
    t0 = time.perf_counter()
    if pc.error is not None:
        res.status, res.reason = "SKIPPED", pc.error
        return res
    need = max(5, int(settings.min_inliers))
    if pc.num_used < need:
        res.status = "SKIPPED"
        res.reason = (f"too few valid correspondences ({pc.num_used} < {need}; "
                      f"{pc.num_dropped} of {pc.num_input} dropped)")
        return res
    try:
        res.max_error_px = settings.max_error_px
        # the refinement only where the write policy may write the pose: it costs up to a few tenths of a second
        # a pair, and AMBIGUOUS pairs (most of a narrow-field project) are never written by default
        cert = certify_correspondences(pc, settings, focal_px=focal_px, threads=threads, refine=False)
    except TooFewCorrespondencesError as e:
        res.status, res.reason = "SKIPPED", str(e)
        res.seconds = time.perf_counter() - t0
        return res
    except InputError as e:
        res.status, res.reason = "FAILED", f"bad input: {e}"
        res.seconds = time.perf_counter() - t0
        return res
    except Exception as e:  # engine failure: reported per pair, the run goes on
        res.status, res.reason = "FAILED", f"{type(e).__name__}: {e}".splitlines()[0]
        res.seconds = time.perf_counter() - t0
        return res
    res.take_certificate(cert)
    if settings.refine and res.geometry_decision(settings)[0]:
        cert = refine_pair(cert, pc)
        res.take_certificate(cert)
    res.measure_stored_pose(pc)
    res.seconds = time.perf_counter() - t0
    return res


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
    t_start = time.perf_counter()
    database = os.fspath(database)
    check_database(database, for_writing=not dry_run)
    project = read_project(database, check=False, raw_matches=(settings.source == "matches"))
    if not project.geometries:
        raise PairSelectionError(f"{database}: no verified image pairs (two_view_geometries is empty); run COLMAP's "
                                 "feature matching with geometric verification first (e.g. pycolmap.match_exhaustive)")
    use_colmaps_own_poses(project, database)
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
        if c is not None and not overwrite and c.get("settings") == key and c.get("status") != "FAILED":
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
                              name2=project.images[i2].name, status="FAILED", reason=why)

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
