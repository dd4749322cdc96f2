"""One pair: the settings that change a pair's result (:class:`CertifySettings`, and :class:`SearchSettings`, which
audit shares), the pair's result (:class:`PairResult`: status, bounds, pose, region, the write policy's decision)
and certifying one pair's correspondences (:func:`certify_correspondences`, :func:`certify_pair`)."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Dict, Optional, Tuple

import numpy as np

from ..certificate import FAILED_STATUS, SKIPPED_STATUS, CertificateStatus
from ..bounds_view import BoundsInPixels, extent_bounded, fmt_extent
from ..colmap import writer as dbw
from ..colmap.reader import ColmapProject, PairCorrespondences
from ..outlier_set import OutlierSet
from ..refined_pose import RefinedPose
from ..relative_pose import DEFAULTS as ENGINE_DEFAULTS
from ..relative_pose import relative_pose_settings
from ..written_pose import StoredPoseCheck, WriteChoice, check_stored
from ..written_pose import choose as choose_written_pose

#: status groups used for counts and exit codes
CERTIFIED = "certified"
AMBIGUOUS = "ambiguous"
INCONSISTENT = "inconsistent"
GAP_NOT_REACHED = "gap_not_reached"
FAILED = "failed"
SKIPPED = "skipped"
GROUPS = (CERTIFIED, AMBIGUOUS, INCONSISTENT, GAP_NOT_REACHED, FAILED, SKIPPED)
#: --write choices: only pinned-down optimal poses (default), or every engine result (the old behaviour)
WRITE_PINNED = "pinned"
WRITE_ALL = "all"

#: the absolute gap (radians) of a COLMAP project's pairs: ~float32 keypoint precision (~0.001 px at f = 1000), so
#: the search does not chase 1 % of ~0. The engine's own default (``ENGINE_DEFAULTS.gap_abs``, 1e-9) is for
#: bearings of any origin (``certinit.certify_relative_pose``); certify and audit keep this one, and it is in every
#: stored settings key
PROJECT_GAP_ABS_RAD = 1e-6
#: τ of certify (pixels): COLMAP's own verification threshold (``max_error`` of its two-view geometry options)
COLMAP_MAX_ERROR_PX = 4.0


@dataclass(frozen=True)
class SearchSettings:
    """The search settings that certify (:class:`CertifySettings`) and audit (:class:`~certinit.audit.AuditSettings`)
    share, the first fields of both, and the JSON key stored with every row (``key``: sorted, compact).
    ``min_inliers`` and ``tol_px`` are in both too, but each class declares them: they stand at different places
    in the two field orders, which ``as_dict`` and so the JSON outputs keep."""

    gap_tol: float = ENGINE_DEFAULTS.gap_tol  #: relative gap of the certificates
    gap_abs: float = PROJECT_GAP_ABS_RAD  #: absolute gap (rad); ~float32 keypoint precision, avoids chasing 1% of ~0
    time_limit_s: float = ENGINE_DEFAULTS.time_limit_s  #: per pair (audit: per item)

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def key(self) -> str:
        return dbw.settings_json(self.as_dict())


@dataclass(frozen=True)
class CertifySettings(SearchSettings):
    """Everything that changes a pair's result.  Two runs with equal settings give
    the same certificate, so a pair certified with equal settings is not redone.

    The engine's settings of a pair (:meth:`relative_pose_settings`) are these at the pair's focal length; their
    defaults are the engine's (``ENGINE_DEFAULTS``, ``certinit._core.RelativePoseSettings``) but for ``gap_abs``
    (:data:`PROJECT_GAP_ABS_RAD`) and τ, which certify gives in pixels (``max_error_px``)."""

    mode: str = ENGINE_DEFAULTS.mode
    max_cubes: Optional[int] = ENGINE_DEFAULTS.max_cubes
    min_inliers: int = 15
    tol_px: float = 1e-2
    source: str = "inliers"
    ransac_max_error_px: float = COLMAP_MAX_ERROR_PX
    max_error_px: Optional[float] = COLMAP_MAX_ERROR_PX  # τ, pixels; None: no test
    region_factor: float = ENGINE_DEFAULTS.region_factor
    max_rotation_extent_deg: float = ENGINE_DEFAULTS.max_rotation_extent_deg
    max_translation_extent_deg: float = ENGINE_DEFAULTS.max_translation_extent_deg
    stop_if_ambiguous: bool = ENGINE_DEFAULTS.stop_if_ambiguous  # True: certify --decide-only
    bound_extents: bool = ENGINE_DEFAULTS.bound_extents  # the extent stage (docs/method.md §8.6)
    extent_time_limit_s: Optional[float] = ENGINE_DEFAULTS.extent_time_limit_s  # its budget per pair, seconds
    extent_max_cubes: Optional[int] = ENGINE_DEFAULTS.extent_max_cubes  # its cube budget per pair: binds first
    write: str = WRITE_PINNED
    refine: bool = True  # write the refined pose (certinit/refined_pose.py) instead of the L∞ one
    demote: Optional[str] = None
    """``"inconsistent"``: store every INCONSISTENT pair's row as COLMAP's DEGENERATE (only its config changes;
    ``restore`` puts it back), so COLMAP's mappers leave the pair out. None (default): leave such rows alone."""
    max_outliers: Optional[int] = None
    """K (``certify --max-outliers``): for every pair whose UB is above τ (INCONSISTENT, or a limit above τ), the
    certified largest set of its matches that some pose fits within τ, among poses violating at most K
    (docs/method.md §10): the removed matches, their errors and the kept set's certificate in the row's ``outlier_*``
    / ``kept_*`` columns. None (default): no outlier search."""
    repair: bool = False
    """With ``max_outliers`` (``certify --repair``): write such a pair back (reversibly, ``restore``) with its kept
    matches and the kept set's certified pose when the kept set is proven maximal (outlier search OPTIMAL) and its
    certificate is OPTIMAL, within τ and pinned down (the same policy as every written pair); ``written_pose``
    ``repaired``."""

    def max_error_rad(self, focal_px: float) -> Optional[float]:
        """τ in radians at focal length ``focal_px`` (pixels): atan2(max_error_px, f), the one conversion; None
        without τ."""
        return None if self.max_error_px is None else math.atan2(self.max_error_px, focal_px)

    def relative_pose_settings(self, focal_px: float) -> Any:
        """The engine's settings (``certinit._core.RelativePoseSettings``, checked) of a pair at focal length
        ``focal_px`` (pixels): τ converted here, the rest as they are. Raises :class:`~certinit.InputError`."""
        return relative_pose_settings(
            gap_tol=self.gap_tol, gap_abs=self.gap_abs, time_limit_s=self.time_limit_s, mode=self.mode,
            max_cubes=self.max_cubes, max_error_rad=self.max_error_rad(focal_px), region_factor=self.region_factor,
            max_rotation_extent_deg=self.max_rotation_extent_deg,
            max_translation_extent_deg=self.max_translation_extent_deg, stop_if_ambiguous=self.stop_if_ambiguous,
            bound_extents=self.bound_extents, extent_time_limit_s=self.extent_time_limit_s,
            extent_max_cubes=self.extent_max_cubes)

    def validate(self) -> None:
        """Raise :class:`~certinit.InputError` for a setting the engine rejects (checked at a focal length of one
        pixel, where τ in radians is largest)."""
        from ..errors import InputError

        if self.max_error_px is not None and not self.max_error_px > 0:
            raise InputError(f"max_error_px must be positive pixels or None, got {self.max_error_px!r}")
        self.relative_pose_settings(1.0)

    def key(self) -> str:
        d = self.as_dict()
        if d.get("demote") is None:
            d.pop("demote", None)  # the key of every run before --demote existed: their pairs stay done
        if d.get("max_outliers") is None:
            d.pop("max_outliers", None)  # likewise before --max-outliers
        if not d.get("repair"):
            d.pop("repair", None)
        if not d.get("bound_extents"):
            # likewise the key of every run before the extent stage (its budget matters only with it): a
            # --decide-only run counts those rows as done, since it computes what they hold
            d.pop("bound_extents", None)
            d.pop("extent_time_limit_s", None)
            d.pop("extent_max_cubes", None)
        return dbw.settings_json(d)

    @classmethod
    def from_stored(cls, stored: Dict[str, Any]) -> "CertifySettings":
        """The settings a row's stored key (:meth:`key`, parsed) stands for; unknown keys are ignored. A key
        without ``bound_extents`` is one that :meth:`key` left it out of: the extent stage was off."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in stored.items() if k in names}
        if "gap" in stored and "gap_tol" not in stored:
            kw["gap_tol"] = stored["gap"]  # the key's spelling before --gap-tol
        kw.setdefault("bound_extents", False)
        return cls(**kw)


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
    above_max_error: bool = False  # UB above τ: the engine settings' decision (RelativePoseSettings.above_max_error)
    region_level_rad: Optional[float] = None
    rotation_extent_deg: Optional[float] = None
    translation_extent_deg: Optional[float] = None
    region_pinned: bool = False
    rotation_extent_achieved_deg: Optional[float] = None  # the extent stage (docs/method.md §8.6); None: not run
    translation_extent_achieved_deg: Optional[float] = None
    rotation_extent_capped: bool = False
    translation_extent_capped: bool = False
    extents_complete: Optional[bool] = None
    gap_reached: bool = False  # UB − LB met the tolerance (OPTIMAL; AMBIGUOUS unless stopped at its witness)
    ambiguous: bool = False
    witness_rotation: Optional[np.ndarray] = None
    witness_translation: Optional[np.ndarray] = None
    witness_cost_rad: Optional[float] = None
    refined: Optional[RefinedPose] = None  # the robust least-squares pose inside the region (None: none)
    stored_check: Optional[StoredPoseCheck] = None  # the row's stored pose measured the same way
    written_pose: Optional[str] = None  # set when the certificate row is made: what the row holds (written_pose.py)
    refine_seconds: float = 0.0  # of ``seconds``: the refinement's part
    outliers: Optional[OutlierSet] = None  # the outlier search (``--max-outliers``; docs/method.md §10); None: not run
    kept_status: Optional[str] = None  # the kept set's certificate: status, bounds (radians)
    kept_upper_bound_rad: Optional[float] = None
    kept_lower_bound_rad: Optional[float] = None
    kept_rotation: Optional[np.ndarray] = None  # the kept set's certified (L∞) pose, unit translation
    kept_translation: Optional[np.ndarray] = None
    kept_region_pinned: bool = False
    kept_above_max_error: bool = True

    @property
    def removed_matches(self) -> Optional[np.ndarray]:
        """(K, 2) keypoint indices (stored order) of the matches the outlier search removed, or None."""
        if self.outliers is None or self.matches is None:
            return None
        return np.asarray(self.matches)[self.outliers.removed]

    def take_outliers(self, cert: Any) -> None:
        """Keep the outlier search of ``cert`` (a certificate computed with ``max_outliers``) and its kept set's
        certificate's status and bounds."""
        self.outliers = cert.outliers
        if cert.outliers is not None and cert.outliers.kept_count >= 5:
            self.kept_status = cert.status.name
            self.kept_upper_bound_rad = float(cert.upper_bound_rad)
            self.kept_lower_bound_rad = float(cert.lower_bound_rad)
            self.kept_rotation = np.asarray(cert.rotation, float)
            t = np.asarray(cert.translation, float)
            self.kept_translation = t / max(float(np.linalg.norm(t)), 1e-300)
            self.kept_region_pinned = bool(cert.region_pinned)
            self.kept_above_max_error = bool(cert.above_max_error)

    def repair_decision(self, settings: "CertifySettings") -> Tuple[bool, str]:
        """(write this pair back with its kept matches (``certify --repair``)?, why (not)): only when the kept set
        is proven maximal and its own certificate passes the write policy (OPTIMAL, UB within τ, pinned down)."""
        o = self.outliers
        if not settings.repair or o is None:
            return False, "no repair"
        if o.status is not CertificateStatus.OPTIMAL or not o.complete:
            return False, f"not repaired: the kept set is not proven maximal ({o.status.name})"
        if self.kept_status != CertificateStatus.OPTIMAL.name or self.matches is None or self.kept_rotation is None:
            return False, f"not repaired: the kept set's certificate is {self.kept_status}"
        if self.kept_above_max_error or not self.kept_region_pinned:
            return False, "not repaired: the kept set's region is not pinned down within τ"
        return True, (f"repaired: written with the {o.kept_count} kept matches of {self.num_used} and their certified "
                      f"pose ({o.outlier_count} removed, proven: no pose fits more than {o.max_inliers_bound} within "
                      f"{settings.max_error_px:g} px; certinit restore undoes it)")

    @property
    def certificate_status(self) -> Optional[CertificateStatus]:
        """``status`` as the enum; None for a pair without an engine result (SKIPPED, FAILED)."""
        return CertificateStatus.of(self.status)

    @property
    def group(self) -> str:
        st = self.certificate_status
        if st is CertificateStatus.OPTIMAL:
            return CERTIFIED
        if st is CertificateStatus.AMBIGUOUS:
            return AMBIGUOUS
        if st is CertificateStatus.INCONSISTENT:
            return INCONSISTENT
        if st is not None:
            return GAP_NOT_REACHED
        return SKIPPED if self.status == SKIPPED_STATUS else FAILED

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
            if math.isfinite(cert.rotation_extent_achieved_deg):
                self.rotation_extent_achieved_deg = float(cert.rotation_extent_achieved_deg)
                self.translation_extent_achieved_deg = float(cert.translation_extent_achieved_deg)
                self.rotation_extent_capped = bool(cert.rotation_extent_capped)
                self.translation_extent_capped = bool(cert.translation_extent_capped)
                self.extents_complete = bool(cert.extents_complete)
        self.ambiguous = bool(cert.ambiguous)
        self.gap_reached = bool(cert.gap_reached)
        self.above_max_error = bool(cert.above_max_error)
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
        st = self.certificate_status
        if st is None or self.rotation is None:
            return False, self.reason
        if st is CertificateStatus.NUMERICAL_ERROR:
            # The pose's exact error is not a number: nothing is certified, not even under --write all.
            return False, "numerical error: the returned pose's exact error is not a number"
        if settings.write == WRITE_ALL:
            return True, self.reason
        px = self.px
        if st is CertificateStatus.INCONSISTENT:
            return False, (f"inconsistent: no pose fits all {self.num_used} correspondences within "
                           f"{settings.max_error_px:g} px (LB {_fmt_px(px(self.lower_bound_rad))})")
        if st is CertificateStatus.AMBIGUOUS or self.ambiguous:
            level = f"L = {_fmt_px(px(self.region_level_rad))} ({settings.region_factor:g}×UB)"
            if self.rotation_extent_achieved_deg is not None and self.translation_extent_achieved_deg is not None:
                # the extent stage's numbers: how far the region reaches (found), and its proven bounds
                return False, (f"ambiguous: poses of error ≤ {level} reach "
                               f"{_fmt_reach(self.rotation_extent_achieved_deg, self.rotation_extent_capped)} / "
                               f"{_fmt_reach(self.translation_extent_achieved_deg, self.translation_extent_capped)} "
                               f"(rotation / baseline direction; proven {_fmt_bound(self.rotation_extent_deg)} / "
                               f"{_fmt_bound(self.translation_extent_deg)}), beyond the thresholds "
                               f"{settings.max_rotation_extent_deg:g}° / {settings.max_translation_extent_deg:g}°")
            wc = px(self.witness_cost_rad) if self.witness_cost_rad is not None else None
            fits = f"{_fmt_px(wc)} ≤ L = " if wc is not None and math.isfinite(wc) else "within L = "
            return False, (f"ambiguous: a pose {_fmt_deg(self.witness_rotation_deg)} / "
                           f"{_fmt_deg(self.witness_translation_deg)} away (rotation / baseline direction) fits "
                           f"at {fits}{_fmt_px(px(self.region_level_rad))} ({settings.region_factor:g}×UB)")
        if st is not CertificateStatus.OPTIMAL:
            return False, self.reason
        if self.above_max_error:  # decided by the engine's settings, at the τ in radians the pair was certified at
            return False, f"UB {_fmt_px(px(self.upper_bound_rad))} above τ = {settings.max_error_px:g} px"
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


def _fmt_reach(deg: float, capped: bool) -> str:
    """How far poses of the region were found: ``4.10°``, or ``≥ 30.00°`` where the cap stopped the stage."""
    return f"≥ {deg:.2f}°" if capped else f"{deg:.2f}°"


def _fmt_bound(v: Optional[float]) -> str:
    """``≤ 1.23°`` for a region's extent, or ``not bounded`` / ``not computed`` (never 180°)."""
    return f"≤ {fmt_extent(v)}" if extent_bounded(v) else fmt_extent(v)


# --------------------------------------------------------------------------------------
# one pair
# --------------------------------------------------------------------------------------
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
    from ..relative_pose import certify_with_settings, ransac_relative_pose

    import pycolmap

    engine_settings = settings.relative_pose_settings(focal_px)
    init = ransac_relative_pose(pc.rays1, pc.rays2, math.atan2(settings.ransac_max_error_px, focal_px))
    stored = [] if pc.stored_pose is None else [pycolmap.Rigid3d(pycolmap.Rotation3d(pc.stored_pose[0]),
                                                                 pc.stored_pose[1])]
    return certify_with_settings(pc.rays1, pc.rays2, engine_settings, threads=threads, initial_pose=init,
                                 refine=settings.refine if refine is None else refine, refine_from=stored)


def certify_with_settings_outliers(pc: PairCorrespondences, settings: CertifySettings, *, focal_px: float,
                                   threads: Optional[int], start: Any) -> Any:
    """The outlier search of one pair (``settings.max_outliers``, τ at the pair's focal length) from the pose
    ``start`` (the pair's certificate's), then the kept set's certificate; no refinement."""
    from ..relative_pose import certify_with_settings

    if settings.max_outliers is None:
        raise ValueError("certify_with_settings_outliers needs settings.max_outliers")
    engine_settings = settings.relative_pose_settings(focal_px).replace(max_outliers=int(settings.max_outliers))
    return certify_with_settings(pc.rays1, pc.rays2, engine_settings, threads=threads, initial_pose=start,
                                 refine=False)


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
                     name2=pc.name2, status=FAILED_STATUS, num_input=pc.num_input, num_used=pc.num_used,
                     dropped=dict(pc.dropped), focal_px=focal_px, threads=threads, matches=pc.matches)
    t0 = time.perf_counter()
    if pc.error is not None:
        res.status, res.reason = SKIPPED_STATUS, pc.error
        return res
    need = max(5, int(settings.min_inliers))
    if pc.num_used < need:
        res.status = SKIPPED_STATUS
        res.reason = (f"too few valid correspondences ({pc.num_used} < {need}; "
                      f"{pc.num_dropped} of {pc.num_input} dropped)")
        return res
    try:
        res.max_error_px = settings.max_error_px
        # the refinement only where the write policy may write the pose: it costs up to a few tenths of a second
        # a pair, and AMBIGUOUS pairs (most of a narrow-field project) are never written by default
        cert = certify_correspondences(pc, settings, focal_px=focal_px, threads=threads, refine=False)
    except TooFewCorrespondencesError as e:
        res.status, res.reason = SKIPPED_STATUS, str(e)
        res.seconds = time.perf_counter() - t0
        return res
    except InputError as e:
        res.status, res.reason = FAILED_STATUS, f"bad input: {e}"
        res.seconds = time.perf_counter() - t0
        return res
    except Exception as e:  # engine failure: reported per pair, the run goes on
        res.status, res.reason = FAILED_STATUS, f"{type(e).__name__}: {e}".splitlines()[0]
        res.seconds = time.perf_counter() - t0
        return res
    res.take_certificate(cert)
    if settings.max_outliers is not None and res.above_max_error:
        # the matches that break the pair: the largest set some pose fits within τ (docs/method.md §10)
        try:
            ocert = certify_with_settings_outliers(pc, settings, focal_px=focal_px, threads=threads,
                                                   start=cert.cam2_from_cam1)
            res.take_outliers(ocert)
        except Exception as e:  # the pair's own certificate stands; the row says why the search is missing
            why = f"outlier search failed: {type(e).__name__}: {e}".splitlines()[0]
            res.reason = f"{res.reason}; {why}" if res.reason else why
    if settings.refine and res.geometry_decision(settings)[0]:
        cert = refine_pair(cert, pc)
        res.take_certificate(cert)
    res.measure_stored_pose(pc)
    res.seconds = time.perf_counter() - t0
    return res
