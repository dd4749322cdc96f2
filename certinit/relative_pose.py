"""Certified L∞ relative pose for one image pair (typed wrapper of the native engine).

Frames follow pycolmap: ``cam2_from_cam1`` maps camera-1 coordinates to camera-2 coordinates,
x2 = R x1 + t with |t| = 1. Angles are radians unless a name says ``_px`` (pixels).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

import certinit._core as _core
from .certificate import CertificateStatus, CertifiedBounds, SearchStats
from .errors import InputError, TooFewCorrespondencesError, engine_input
from .inputs import check_rays
from .outlier_set import OutlierSet
from .refined_pose import RefinedPose, refine_in_region

logger = logging.getLogger("certinit")

MIN_CORRESPONDENCES = 5


@dataclass(frozen=True)
class RelativePoseCertificate(CertifiedBounds):
    """Result of :func:`certify_relative_pose`.

    ``upper_bound_rad`` is the exactly recomputed L∞ error of ``cam2_from_cam1`` (max of ``errors_rad``); no
    relative pose has an L∞ error below ``lower_bound_rad``.

    The certified pose region (docs/method.md §8): every relative pose whose L∞ error is at most
    ``region_level_rad`` (L = region_factor × UB) has a rotation within ``rotation_extent_deg`` of
    ``cam2_from_cam1``'s and a baseline direction (camera-2 centre seen from camera 1) within
    ``translation_extent_deg`` of its. Read as set membership: if every inlier's true error is at most L, the true
    pose lies in that region. ``ambiguous``: a *witness* pose (``witness``, cam2_from_cam1, exact error
    ``witness_cost_rad`` ≤ L) lies beyond a threshold — many poses fit these inliers equally well.
    """

    cam2_from_cam1: Any  # pycolmap.Rigid3d
    rotation: np.ndarray
    translation: np.ndarray
    upper_bound_rad: float
    lower_bound_rad: float
    status: CertificateStatus
    errors_rad: np.ndarray
    stats: SearchStats
    survivor_centres: np.ndarray
    survivor_half_sides: np.ndarray
    elapsed_s: float
    num_correspondences: int
    mode: str
    settings: dict = field(default_factory=dict)
    region_level_rad: float = math.nan
    """L (radians) of the region; NaN when no region was computed (region off, or INCONSISTENT)."""
    rotation_extent_deg: float = math.nan
    """Proven bound (degrees) on the rotation angle between any pose of error ≤ L and the returned one."""
    translation_extent_deg: float = math.nan
    """Proven bound (degrees) on the angle between baseline directions of any pose of error ≤ L and the returned one."""
    region_pinned: bool = False
    """Both extents within the thresholds they were searched against."""
    rotation_extent_achieved_deg: float = math.nan
    """The largest rotation angle (degrees) from ``cam2_from_cam1`` of a pose found with exact error ≤ L (the
    extent stage, ``bound_extents``): the region reaches at least this far; NaN when the stage did not run."""
    translation_extent_achieved_deg: float = math.nan
    """The same for the baseline direction (degrees)."""
    rotation_extent_capped: bool = False
    """The achieved rotation angle reached the cap: the region extends at least ``rotation_extent_cap_deg``."""
    translation_extent_capped: bool = False
    """The same for the baseline direction."""
    extents_complete: bool = False
    """The extent stage ended with each proven extent within 10 % (or 0.25° / 1°) of its achieved one, or capped;
    False when the pair's time ran out first (the proven extents then count every cube still live)."""
    extent_seconds: float = 0.0
    """Wall time of the extent stage (seconds; part of ``elapsed_s``)."""
    rotation_extent_pose: Any = None
    """The pose found at ``rotation_extent_achieved_deg`` (``pycolmap.Rigid3d`` cam2_from_cam1, unit translation;
    exact error ≤ L), or None (the stage did not run, or found no pose but the returned one)."""
    translation_extent_pose: Any = None
    """The pose found at ``translation_extent_achieved_deg``, or None."""
    ambiguous: bool = False
    """A witness lies beyond a threshold: the status is AMBIGUOUS (or a limit ended the search after it)."""
    witness: Any = None  # pycolmap.Rigid3d (cam2_from_cam1, unit translation) or None
    witness_cost_rad: float = math.nan
    consistency_level_rad: Optional[float] = None
    """τ (radians) the pair was tested against, or None."""
    above_max_error: bool = False
    """``upper_bound_rad`` is above τ (``consistency_level_rad``): decided by the engine's
    ``RelativePoseSettings.above_max_error``, the one place that decides it (False without τ)."""
    gap_reached: bool = False
    """UB − LB met the gap tolerance: always for OPTIMAL; for AMBIGUOUS unless the search stopped at its witness
    (``stop_if_ambiguous``); never at a limit or for INCONSISTENT."""
    refine_seconds: float = 0.0
    """Wall time of the refinement (seconds; not in ``elapsed_s``, the engine's)."""
    refined: Optional[RefinedPose] = None
    """The most accurate pose the certificate vouches for (:mod:`certinit.refined_pose`): a robust least-squares
    refinement on all correspondences, its exact L∞ error at most ``region_level_rad`` and so inside the certified
    region. None where there is no region (INCONSISTENT, region off) or ``refine=False``."""
    outliers: Optional[OutlierSet] = None
    """With ``max_outliers``: the certified largest consistent set (:class:`certinit.outlier_set.OutlierSet`). This
    certificate's bounds, errors, region and refined pose are then about the kept correspondences only
    (``outliers.kept``, in that order; ``num_correspondences`` is their count), unless fewer than 5 were kept (then
    they are about all of them, as without ``max_outliers``)."""

    @property
    def refined_cam2_from_cam1(self) -> Any:
        """``pycolmap.Rigid3d`` (unit translation) of :attr:`refined`, or None: the pose to use as an estimate;
        ``cam2_from_cam1`` is the L∞ optimum that the bounds are about."""
        return None if self.refined is None else self.refined.cam2_from_cam1

    @property
    def refined_error_rad(self) -> float:
        """Exact L∞ error (radians) of :attr:`refined_cam2_from_cam1` (≤ ``region_level_rad``); NaN if none."""
        return math.nan if self.refined is None else self.refined.max_error_rad

    def __repr__(self) -> str:
        mrad = 1e3
        gap = f"{100 * self.relative_gap:.1f} %" if self.upper_bound_rad > 0 else "0 %"
        extra = ""
        if math.isfinite(self.rotation_extent_deg):
            extra = ", region " + "/".join("not bounded" if d >= 179.99 else f"{d:.2f}°" for d in (self.rotation_extent_deg, self.translation_extent_deg))  # noqa: E501  (bounds_view.UNBOUNDED_EXTENT_DEG)
        if self.refined is not None:
            extra += f", refined L∞ {self.refined.max_error_rad * mrad:.3f} mrad"
        return (f"RelativePoseCertificate({self.status.name}, UB {self.upper_bound_rad * mrad:.3f} mrad, "
                f"LB {self.lower_bound_rad * mrad:.3f} mrad, gap {gap}{extra}, {self.num_correspondences} corr., "
                f"{self.elapsed_s:.2f} s)")


#: every setting of a relative-pose certificate at the engine's default (``certinit._core.RelativePoseSettings``,
#: engine/src/relpose/settings.rs): the keywords of :func:`certify_relative_pose`, the runner's ``CertifySettings``
#: and the CLI read their defaults from it, and the engine checks every value
DEFAULTS = _core.RelativePoseSettings()

#: the extent stage's default cube budget per pair (the engine's ``DEFAULT_EXTENT_MAX_CUBES``): up to ~7 s of one
#: core, within the 10 s time budget, so that on an idle machine the cubes, not the clock, end it (docs/benchmarks.md)
EXTENT_MAX_CUBES: int = DEFAULTS.extent_max_cubes or 0

#: angular inlier threshold (radians) of the RANSAC start when the caller gives no initial pose
RANSAC_START_MAX_ERROR_RAD = 1e-2


def ransac_relative_pose(rays1: np.ndarray, rays2: np.ndarray, max_error_rad: float, *, seed: int = 0,
                         refine: bool = True) -> Any:
    """cam2_from_cam1 (``pycolmap.Rigid3d``) from pycolmap's 5-point RANSAC on rays (angular threshold
    ``max_error_rad``, at least 100 trials, seeded), refined on its inliers when ``refine`` (and pycolmap has
    ``refine_relative_pose``); None if the estimator fails. The one RANSAC start of certinit: a bad estimate
    only costs search time, never soundness."""
    import pycolmap

    opts = pycolmap.RANSACOptions()
    opts.max_error = float(max_error_rad)  # radians: the ray overload's threshold is angular
    opts.random_seed = int(seed)
    opts.min_num_trials = 100
    try:
        r = pycolmap.estimate_relative_pose(rays1, rays2, opts)
    except Exception as e:  # pragma: no cover - defensive: a bad estimate only costs time
        logger.debug("estimate_relative_pose failed: %s", e)
        return None
    if not r or r.get("cam2_from_cam1") is None:
        return None
    pose = r["cam2_from_cam1"]
    refine_fn = getattr(pycolmap, "refine_relative_pose", None) if refine else None
    if refine_fn is not None:
        try:
            rr = refine_fn(pose, rays1, rays2, np.asarray(r["inlier_mask"], bool))
            if rr and rr.get("cam2_from_cam1") is not None:
                pose = rr["cam2_from_cam1"]
        except Exception as e:  # pragma: no cover
            logger.debug("refine_relative_pose failed: %s", e)
    return pose


def _pose_arrays(pose: Any) -> Optional[tuple]:
    """(R, t) of a ``pycolmap.Rigid3d`` if finite with t ≠ 0, else None (a start that cannot be used)."""
    R = np.asarray(pose.rotation.matrix(), float)
    t = np.asarray(pose.translation, float)
    if R.shape != (3, 3) or not (np.isfinite(R).all() and np.isfinite(t).all()) or np.linalg.norm(t) == 0:
        return None
    return R, t


def refine_certificate(cert: RelativePoseCertificate, rays1: np.ndarray, rays2: np.ndarray, *,
                       refine_from: Sequence[Any] = ()) -> RelativePoseCertificate:
    """``cert`` with :attr:`~RelativePoseCertificate.refined` (and ``refine_seconds``) filled in: the robust
    least-squares pose inside its certified region (:func:`certinit.refined_pose.refine_in_region`), started from
    the L∞ pose, the plain least-squares pose and every ``refine_from`` pose (``pycolmap.Rigid3d`` cam2_from_cam1,
    e.g. COLMAP's stored one). ``rays1``/``rays2``: the (N, 3) unit bearings ``cert`` was computed on. Unchanged when
    the certificate has no region (INCONSISTENT, region off) or its pose's error is not a number."""
    if not (math.isfinite(cert.region_level_rad) and np.all(np.isfinite(cert.errors_rad))):
        return cert
    t0 = time.perf_counter()
    # not the RANSAC start: it is not reproducible across concurrent runs, and the written pose must be
    starts = [s for s in (_pose_arrays(p) for p in refine_from) if s is not None]
    refined = refine_in_region(
        np.ascontiguousarray(rays1, np.float64), np.ascontiguousarray(rays2, np.float64), cert.rotation,
        cert.translation, cert.region_level_rad, starts=starts, rotation_extent_deg=cert.rotation_extent_deg,
        translation_extent_deg=cert.translation_extent_deg)
    return dataclasses.replace(cert, refined=refined, refine_seconds=time.perf_counter() - t0)


def certify_relative_pose(
    rays1: Any,
    rays2: Any,
    *,
    gap_tol: float = DEFAULTS.gap_tol,
    gap_abs: float = DEFAULTS.gap_abs,
    time_limit_s: float = DEFAULTS.time_limit_s,
    threads: Optional[int] = None,
    initial_pose: Any = None,
    mode: str = DEFAULTS.mode,
    max_cubes: Optional[int] = DEFAULTS.max_cubes,
    max_alive_cubes: int = DEFAULTS.max_alive_cubes,
    normalize: bool = True,
    max_error_rad: Optional[float] = DEFAULTS.max_error_rad,
    region_factor: float = DEFAULTS.region_factor,
    max_rotation_extent_deg: float = DEFAULTS.max_rotation_extent_deg,
    max_translation_extent_deg: float = DEFAULTS.max_translation_extent_deg,
    stop_if_ambiguous: bool = DEFAULTS.stop_if_ambiguous,
    resolution_rad: Optional[float] = DEFAULTS.resolution_rad,
    bound_extents: bool = DEFAULTS.bound_extents,
    rotation_extent_cap_deg: float = DEFAULTS.rotation_extent_cap_deg,
    translation_extent_cap_deg: float = DEFAULTS.translation_extent_cap_deg,
    extent_time_limit_s: Optional[float] = DEFAULTS.extent_time_limit_s,
    extent_max_cubes: Optional[int] = DEFAULTS.extent_max_cubes,
    max_outliers: Optional[int] = DEFAULTS.max_outliers,
    refine: bool = True,
    refine_from: Sequence[Any] = (),
    _ablation: Optional[dict] = None,
) -> RelativePoseCertificate:
    """Globally optimal L∞ relative pose of two calibrated views, with a certified lower bound.

    Args:
        rays1: (N, 3) bearings in camera 1 (unit vectors; non-unit rows are normalised when ``normalize``).
        rays2: (N, 3) bearings in camera 2, row i matching row i of ``rays1``.
        gap_tol: stop when UB − LB ≤ max(gap_abs, gap_tol·UB) (relative, dimensionless).
        gap_abs: absolute gap tolerance in radians.
        time_limit_s: wall-clock limit of the search (seconds); on expiry the status says so and the bounds
            are still valid.
        threads: worker threads (None: all cores). Results do not depend on this number.
        initial_pose: optional ``pycolmap.Rigid3d`` estimate of cam2_from_cam1 (e.g. RANSAC); only its rotation
            is used, as a starting candidate. None: pycolmap's 5-point RANSAC on the rays supplies one.
        mode: ``"default"`` (our bounds and ordering) or ``"paper"`` (Hartley & Kahl as published).
        max_cubes: budget of cube tests (None: unlimited).
        max_alive_cubes: above this many live cubes the search goes depth-first (bounds memory).
        normalize: normalise non-unit rays (True) or reject them with :class:`InputError` (False).
        max_error_rad: τ, radians (None: no decision). Decided first: when the search proves that no pose fits
            every correspondence within τ, it stops with status INCONSISTENT (LB ≥ τ).
        region_factor: k ≥ 1; the certified pose region is bounded at level L = k·UB (0 turns it off).
        max_rotation_extent_deg, max_translation_extent_deg: thresholds (degrees) of the region: a pose of
            error ≤ L beyond either one is a witness of ambiguity (``ambiguous``); a region within both is
            ``region_pinned``.
        stop_if_ambiguous: end with status AMBIGUOUS at the first witness, the gap not closed (a decision without
            its numbers: the lower bound is what was proven by then, often 0). Off (default): the search closes
            the gap and a pair with a witness ends AMBIGUOUS with its certified lower bound (``gap_reached``).
        resolution_rad: smallest cube half-side, radians (None: 1e-11). Cubes still undecided at this size are
            not split further but kept, and reported in ``survivor_centres`` / ``survivor_half_sides`` (status
            RESOLUTION_LIMIT): with ``gap_tol=0`` and a tiny ``gap_abs`` (say 1e-15) that is the set of rotations
            not excluded at the optimum, at this resolution (e.g. the solution sets of minimal cases).
        bound_extents: after the search, bound the region's extents to within 10 % (or 0.25° in rotation, 1° in
            baseline direction) of poses found in it with exact error ≤ L (docs/method.md §8.6): the achieved
            extents ``rotation_extent_achieved_deg`` / ``translation_extent_achieved_deg`` beside the proven ones,
            also for AMBIGUOUS pairs. Within the pair's ``time_limit_s``; ``extents_complete`` says whether it ended.
            On by default: without it, a region with a witness stays "not bounded" (180°). Its cost on narrow
            fields is up to ``extent_time_limit_s`` a pair (docs/benchmarks.md, "The extent stage").
        rotation_extent_cap_deg, translation_extent_cap_deg: once a pose this far (degrees) is achieved, that
            extent is refined no further: the region reaches at least the cap (``*_extent_capped``).
        extent_time_limit_s: the extent stage's own budget, seconds (default 10), within ``time_limit_s`` (None: the
            rest of it);
        extent_max_cubes: the extent stage's cube budget (None: unlimited, within ``max_cubes``). It ends the stage
            at the same point on every machine, so the extents are reproducible where the time budget does not end
            it first; where it ends the stage, the proven extents still hold, only looser (``extents_complete``
            False). While an extent is not bounded yet (and not past its cap), the stage goes on, up to 4 times the
            budget.
        max_outliers: K (needs ``max_error_rad``): first find, certified, the largest set of correspondences some
            pose fits within τ among poses that violate at most K of them (docs/method.md §10; ``outliers``: the kept
            and removed indices, the pose that fits the kept ones, the proven bound "no pose fits more than
            ``max_inliers_bound`` within τ", status INCONSISTENT when no pose fits all but K), then certify the kept
            set as above (the returned bounds and region are the kept set's). Each of the two searches gets
            ``time_limit_s``. None (default): no outlier search.
        refine: also compute ``refined`` (the robust least-squares pose inside the certified region,
            :mod:`certinit.refined_pose`) when there is a region.
        refine_from: more ``pycolmap.Rigid3d`` cam2_from_cam1 estimates to start that refinement from (e.g.
            COLMAP's stored pose); it always starts from the L∞ pose and the plain least-squares pose.
        _ablation: benchmark-only switches of default mode ({"point_dependent", "directional", "strip_test":
            bool, "max_constraints", "pivot_scan", "directional_prefix": int, "coupled_max_half": float in radians,
            0 = no coupled test; "coupled_level_scale": float, 0 = the coupled test only below
            coupled_max_half; "coupled_shrink": int, rounds of the coupled test's box shrinking, 0 = off, and the
            other coupled_* switches of the engine's SearchOptions; "prefix_coupled_max_half": float in radians,
            the prefix's coupled test on kept cubes above the coupled depths up to this half-side, 0 = off (the
            default), with "prefix_coupled_n": int correspondences; "curvature_polarisation": "off", "plain" or
            "scaled" (the default), how the coupled test bounds its families' curvature term, docs/method.md §3.4;
            "extent_coupled_max_half": float in radians, the extent stage's coupled test up to at least this
            half-side, 0 = the search's limits}); every
            setting is sound, only speed changes
            — except the UNSOUND diagnostic probes "probe_kappa_sin_theta", "probe_eta_zero" and
            "probe_curvature_zero" (bool; benchmarks/coarse_probe.py, docs/benchmarks.md "Unsound probes"), which
            drop allowances of the coupled test without proof: with any of them true the result is NOT a
            certificate (a warning is logged), and nothing but that benchmark may set them.

    Returns:
        A :class:`RelativePoseCertificate`; the pose's angular errors are per correspondence in radians.
    """
    settings = relative_pose_settings(
        gap_tol=gap_tol, gap_abs=gap_abs, time_limit_s=time_limit_s, mode=mode, max_cubes=max_cubes,
        max_alive_cubes=max_alive_cubes, max_error_rad=max_error_rad, region_factor=region_factor,
        max_rotation_extent_deg=max_rotation_extent_deg, max_translation_extent_deg=max_translation_extent_deg,
        stop_if_ambiguous=stop_if_ambiguous, resolution_rad=resolution_rad, bound_extents=bound_extents,
        rotation_extent_cap_deg=rotation_extent_cap_deg, translation_extent_cap_deg=translation_extent_cap_deg,
        extent_time_limit_s=extent_time_limit_s, extent_max_cubes=extent_max_cubes, max_outliers=max_outliers)
    return certify_with_settings(rays1, rays2, settings, threads=threads, initial_pose=initial_pose,
                                 normalize=normalize, refine=refine, refine_from=refine_from, _ablation=_ablation)


#: the settings whose values :func:`relative_pose_settings` takes as integers (the others: floats, bools, the mode)
_INTEGER_SETTINGS = ("max_cubes", "max_alive_cubes")
_BOOL_SETTINGS = ("stop_if_ambiguous", "bound_extents")


def relative_pose_settings(**settings: Any) -> _core.RelativePoseSettings:
    """The engine's settings (:data:`DEFAULTS`) with ``settings`` (the keywords of :func:`certify_relative_pose`)
    instead, checked by the engine; raises :class:`InputError` naming the first setting out of its range. Numbers
    are taken as Python numbers first (``max_cubes``, ``max_alive_cubes`` by ``int``; ``extent_max_cubes`` must be
    an integer), as the engine keeps them."""
    given = {}
    for name, value in settings.items():
        if value is None or name in ("mode", "extent_max_cubes", "max_outliers"):
            given[name] = value
        elif name in _INTEGER_SETTINGS:
            given[name] = int(value)
        elif name in _BOOL_SETTINGS:
            given[name] = bool(value)
        else:
            given[name] = float(value)
    with engine_input():
        return _core.RelativePoseSettings(**given)


def certify_with_settings(rays1: Any, rays2: Any, settings: _core.RelativePoseSettings, *,
                          threads: Optional[int] = None, initial_pose: Any = None, normalize: bool = True,
                          refine: bool = True, refine_from: Sequence[Any] = (),
                          _ablation: Optional[dict] = None) -> RelativePoseCertificate:
    """:func:`certify_relative_pose` with its settings as one object (``certinit._core.RelativePoseSettings``, e.g.
    from :func:`relative_pose_settings`); the other arguments as there."""
    if threads is not None and threads < 1:
        raise InputError("threads must be ≥ 1 or None")
    r1 = check_rays("rays1", rays1, normalize)
    r2 = check_rays("rays2", rays2, normalize)
    if r1.shape[0] != r2.shape[0]:
        raise InputError(f"rays1 has {r1.shape[0]} rows but rays2 has {r2.shape[0]}")
    if r1.shape[0] < MIN_CORRESPONDENCES:
        raise TooFewCorrespondencesError(
            f"{r1.shape[0]} correspondences given; the relative pose needs at least {MIN_CORRESPONDENCES}"
        )
    init = np.zeros((0, 3, 3))
    if initial_pose is not None:
        rot = np.asarray(initial_pose.rotation.matrix(), dtype=np.float64)
        if rot.shape != (3, 3) or not np.isfinite(rot).all():
            raise InputError("initial_pose has an invalid rotation")
        init = rot[None]
    else:
        start = ransac_relative_pose(r1, r2, RANSAC_START_MAX_ERROR_RAD, refine=False)
        if start is not None:
            init = np.asarray(start.rotation.matrix(), dtype=np.float64)[None]
    probes = sorted(k for k, v in (_ablation or {}).items() if str(k).startswith("probe_") and v)
    if probes:
        logger.warning("UNSOUND probes %s are on: the bounds and status of this search are not a certificate", probes)
    if settings.max_outliers is not None:
        return _certify_with_outliers(r1, r2, init, settings, threads=threads, refine=refine,
                                      refine_from=refine_from)
    t0 = time.perf_counter()
    with engine_input():
        out = _core.certify(r1, r2, np.ascontiguousarray(init), settings, threads, _ablation)
    elapsed = time.perf_counter() - t0
    return _certificate(out, r1, r2, settings, elapsed, refine=refine, refine_from=refine_from)


def _certify_with_outliers(r1: np.ndarray, r2: np.ndarray, init: np.ndarray, settings: _core.RelativePoseSettings, *,
                           threads: Optional[int], refine: bool,
                           refine_from: Sequence[Any]) -> RelativePoseCertificate:
    """The outlier search, then the certificate of the kept set (the engine's ``certify_outliers``); fewer than 5
    kept: the certificate of all correspondences, as without ``max_outliers``."""
    t0 = time.perf_counter()
    with engine_input():
        out = _core.certify_outliers(r1, r2, np.ascontiguousarray(init), settings, threads)
    elapsed = time.perf_counter() - t0
    assert settings.max_error_rad is not None  # the engine's check: max_outliers needs τ
    found = OutlierSet.from_engine(out, settings.max_error_rad, settings.max_outliers)
    logger.debug("outlier search: %r", found)
    if out.kept_certificate is None:
        cert = certify_with_settings(r1, r2, settings.replace(max_outliers=None), threads=threads,
                                     initial_pose=found.cam2_from_cam1, refine=refine, refine_from=refine_from)
    else:
        k = found.kept
        cert = _certificate(out.kept_certificate, r1[k], r2[k], settings, elapsed - found.elapsed_s, refine=refine,
                            refine_from=refine_from)
    return dataclasses.replace(cert, outliers=found)


def _certificate(out: _core.RelativePoseResult, r1: np.ndarray, r2: np.ndarray, settings: _core.RelativePoseSettings,
                 elapsed: float, *, refine: bool, refine_from: Sequence[Any]) -> RelativePoseCertificate:
    """The typed certificate of an engine result on the rays ``r1``, ``r2`` (refined when ``refine``)."""
    import pycolmap

    rot = np.asarray(out.R)
    centre = np.asarray(out.c)
    translation = -rot @ centre
    pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rot), translation)
    stats = SearchStats.from_engine(out)
    surv = np.asarray(out.survivors).reshape(-1, 4)
    region = out.region
    region_fields: dict = {}
    if region is not None:
        def as_pose(w: Any) -> Any:
            if w is None:
                return None
            wr = np.asarray(w.R)
            return pycolmap.Rigid3d(pycolmap.Rotation3d(wr), -wr @ np.asarray(w.c))

        w = region.witness
        witness = as_pose(w)
        region_fields = dict(
            region_level_rad=float(region.level), rotation_extent_deg=math.degrees(region.rotation_extent),
            translation_extent_deg=math.degrees(region.translation_extent), region_pinned=bool(region.pinned),
            ambiguous=w is not None, witness=witness,
            witness_cost_rad=float(w.cost) if w is not None else math.nan,
        )
        if region.rotation_achieved is not None and region.translation_achieved is not None:
            region_fields.update(
                rotation_extent_achieved_deg=math.degrees(region.rotation_achieved),
                translation_extent_achieved_deg=math.degrees(region.translation_achieved),
                rotation_extent_capped=bool(region.rotation_capped),
                translation_extent_capped=bool(region.translation_capped),
                extents_complete=bool(region.extents_complete), extent_seconds=float(region.extent_seconds),
                rotation_extent_pose=as_pose(region.rotation_pose),
                translation_extent_pose=as_pose(region.translation_pose),
            )
    cert = RelativePoseCertificate(
        cam2_from_cam1=pose, rotation=rot, translation=translation,
        upper_bound_rad=float(out.upper), lower_bound_rad=float(out.lower),
        status=CertificateStatus(out.status), errors_rad=np.asarray(out.errors), stats=stats,
        survivor_centres=surv[:, :3].copy(), survivor_half_sides=surv[:, 3].copy(), elapsed_s=elapsed,
        num_correspondences=int(r1.shape[0]), mode=settings.mode, settings=settings.as_dict(),
        consistency_level_rad=settings.max_error_rad, above_max_error=settings.above_max_error(float(out.upper)),
        gap_reached=bool(out.gap_reached), **region_fields,
    )
    if refine:
        cert = refine_certificate(cert, r1, r2, refine_from=refine_from)
    logger.debug(
        "certified %d correspondences: UB %.3e LB %.3e (%s) in %.3f s, %d cubes",
        cert.num_correspondences, cert.upper_bound_rad, cert.lower_bound_rad, cert.status.value, elapsed,
        stats.cubes_tested,
    )
    return cert
