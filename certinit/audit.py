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
database's keypoints (:func:`certinit.colmap_io.keypoint_bearings`, the certify path's validation). Angles are
radians; pixel values are ``tan(angle) · f`` with ``f`` the mean focal length of the camera(s) involved.

**Ratio.** ``ratio = max(model_error, a) / max(LB, a)`` with ``a = gap_abs`` (1e-6 rad by default, about
0.001 px at f = 1000): 1 means the model is as good as any pose can be (up to the certificate's gap; LB is below
the true optimum by at most the gap, so the ratio never flatters the model), and an error below ``a`` on both
sides counts as optimal instead of dividing by a vanishing bound.

**Rotation region (pairs).** The near-optimal rotation region is ``{R : min over translations of the L∞ error
with rotation R ≤ τ}``, ``τ = UB · (1 + region_tol)`` (default ``region_tol`` 0.1). The model's rotation is
*inside* when a pose with that rotation reaching τ is known: the model's own pose, or the witness of the engine's
fixed-rotation optimum (an exact, achieved cost, reported as ``rotation_best_rad``). It is *outside* when the
engine's relaxed cube test (Lemma 5 of docs/method.md, at half-side 0) proves that no translation reaches τ with
that rotation. Otherwise the verdict is ``None`` (undecided). The certificate's surviving cubes are reported
too (``in_survivor_cube``), but a certificate that reached its gap has none: it excluded every rotation at level
``UB − gap`` and so does not localise the near-optimal rotations; this is why the verdict does not rely on them.
**Images** get the same verdict over camera centres (:func:`camera_rotation_region_verdict`).

Logging goes to the ``certinit`` logger only (nothing here prints).
"""

from __future__ import annotations

import collections
import csv
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Deque, Dict, Iterable, List, Optional, Sequence, Set, Tuple, Union

import numpy as np

from . import audit_store
from ._version import __version__
from .camera_pose import certify_camera_pose
from .bounds_view import BoundsInPixels
from .colmap_io import (CERTIFIABLE_CONFIGS, BearingCache, ColmapProject, PairSelectionError, ProjectError,
                        check_database, image_ids_from_pair_id, keypoint_bearings, pair_correspondences,
                        pair_id_from_image_ids, read_project)
from .pairs import read_pairs_file, resolve_image
from .pool import RATE_WINDOW, eta_seconds, run_jobs
from .relative_pose import certify_relative_pose

logger = logging.getLogger("certinit")

PAIR, IMAGE = "pair", "image"
#: ratio thresholds of the summary buckets (model error / lower bound)
BUCKETS = (("within_1pct", 1.01), ("within_10pct", 1.10), ("within_2x", 2.0))
#: every bucket of :func:`bucket_of`, narrowest first
BUCKET_NAMES = ("within_1pct", "within_10pct", "within_2x", "above_2x", "not_audited")
ENGINE_STATUSES = ("OPTIMAL", "TIME_LIMIT", "CUBE_LIMIT", "RESOLUTION_LIMIT")
MIN_CAMERA_POSE_OBSERVATIONS = 4


class ModelError(ProjectError, ValueError):
    """The model directory is missing or unreadable, or disagrees with the database."""

    exit_code = 2


@dataclass(frozen=True)
class AuditSettings:
    """Settings that change an audit's numbers (stored as JSON in every audit row)."""

    gap_tol: float = 0.01  #: relative gap of the certificates
    gap_abs: float = 1e-6  #: absolute gap (rad); also the floor of the ratio
    time_limit_s: float = 60.0  #: per item
    min_inliers: int = 15  #: pairs: minimum verified inlier matches (and valid correspondences)
    region_tol: float = 0.1  #: rotation region threshold τ = UB·(1 + region_tol)
    tol_px: float = 1e-2  #: keypoint round-trip tolerance of the bearings
    bound: str = "first"  #: camera pose: "first" or "zeroth" order bound

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    def key(self) -> str:
        return json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------
@dataclass
class AuditItem(BoundsInPixels):
    """One audited pair or image. Angles in radians, ``*_px`` = tan(angle)·focal_px, ``*_deg`` in degrees."""

    kind: str  #: "pair" or "image"
    item_id: int  #: pair id (stored order) or image id
    image_id1: int
    name1: str
    image_id2: Optional[int] = None  #: pairs only
    name2: Optional[str] = None
    status: str = "FAILED"  #: OPTIMAL | TIME_LIMIT | CUBE_LIMIT | RESOLUTION_LIMIT | SKIPPED | FAILED
    reason: Optional[str] = None
    num_used: int = 0  #: correspondences (pairs) or 2D-3D observations (images) audited
    num_dropped: int = 0
    model_error_rad: Optional[float] = None  #: L∞ error of the model's pose on the same data
    lower_bound_rad: Optional[float] = None  #: certified: no pose does better
    upper_bound_rad: Optional[float] = None  #: achieved by the certificate's pose
    focal_px: Optional[float] = None
    rotation_best_rad: Optional[float] = None  #: best known error with the model's rotation
    region_threshold_rad: Optional[float] = None  #: τ
    rotation_in_region: Optional[bool] = None  #: see the module docstring; None = undecided
    rotation_to_optimum_deg: Optional[float] = None  #: angle between the model's and the certified rotation
    translation_to_optimum_deg: Optional[float] = None  #: pairs: angle between the translation directions
    centre_to_optimum: Optional[float] = None  #: images: distance of the camera centres (model units)
    num_survivors: Optional[int] = None
    in_survivor_cube: Optional[bool] = None  #: None when the certificate has no survivors
    optimum_pose: Any = None  #: pycolmap.Rigid3d: cam2_from_cam1 (unit t) or cam_from_world
    model_pose: Any = None  #: pycolmap.Rigid3d: the model's cam2_from_cam1 (unit t) or cam_from_world
    cubes: Optional[int] = None
    seconds: float = 0.0
    certificate: Any = None  #: the engine certificate (not stored; used by plots)
    rays: Any = None  #: (rays1, rays2) or (points3D, rays), kept only for plots

    @property
    def label(self) -> str:
        return self.name1 if self.kind == IMAGE else f"{self.name1} {self.name2}"

    @property
    def audited(self) -> bool:
        return self.status in ENGINE_STATUSES and self.model_error_rad is not None

    @property
    def excess_rad(self) -> Optional[float]:
        err, lb = self.model_error_rad, self.lower_bound_rad
        if not self.audited or err is None or lb is None:  # audited implies err is not None
            return None
        return err - lb

    @property
    def model_error_px(self) -> Optional[float]:
        return self.px(self.model_error_rad)

    @property
    def excess_px(self) -> Optional[float]:
        err_px, lb_px = self.px(self.model_error_rad), self.px(self.lower_bound_rad)
        if self.excess_rad is None or err_px is None or lb_px is None:  # both px set iff excess and focal are
            return None
        return err_px - lb_px

    ratio_floor_rad: float = 1e-6

    @property
    def ratio(self) -> Optional[float]:
        """model_error / LB with both floored at ``ratio_floor_rad`` (= gap_abs)."""
        err, lb = self.model_error_rad, self.lower_bound_rad
        if not self.audited or err is None or lb is None:  # audited implies err is not None
            return None
        a = self.ratio_floor_rad
        return max(err, a) / max(lb, a)

    def row(self, model_path: str, settings_key: str, version: str) -> Dict[str, Any]:
        """The ``certinit_audit`` row (also the CSV row)."""
        q = t = None
        if self.optimum_pose is not None:
            x, y, z, w = (float(v) for v in self.optimum_pose.rotation.quat)
            q = (w, x, y, z) if w >= 0 else (-w, -x, -y, -z)
            t = [float(v) for v in self.optimum_pose.translation]

        def b(v):
            return None if v is None else int(bool(v))

        return dict(
            kind=self.kind, item_id=self.item_id, image_id1=self.image_id1, image_id2=self.image_id2,
            image_name1=self.name1, image_name2=self.name2, model_path=model_path, status=self.status,
            reason=self.reason, num_used=self.num_used, num_dropped=self.num_dropped,
            model_error_rad=self.model_error_rad, lower_bound_rad=self.lower_bound_rad,
            upper_bound_rad=self.upper_bound_rad, gap_rad=self.gap_rad, excess_rad=self.excess_rad,
            ratio=self.ratio, focal_px=self.focal_px, model_error_px=self.model_error_px,
            lower_bound_px=self.lower_bound_px, upper_bound_px=self.upper_bound_px, excess_px=self.excess_px,
            rotation_best_rad=self.rotation_best_rad, region_threshold_rad=self.region_threshold_rad,
            rotation_in_region=b(self.rotation_in_region), rotation_to_optimum_deg=self.rotation_to_optimum_deg,
            translation_to_optimum_deg=self.translation_to_optimum_deg, centre_to_optimum=self.centre_to_optimum,
            num_survivors=self.num_survivors, in_survivor_cube=b(self.in_survivor_cube),
            opt_qw=q[0] if q else None, opt_qx=q[1] if q else None, opt_qy=q[2] if q else None,
            opt_qz=q[3] if q else None, opt_tx=t[0] if t else None, opt_ty=t[1] if t else None,
            opt_tz=t[2] if t else None, cubes=self.cubes, seconds=self.seconds, settings=settings_key,
            certinit_version=version)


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


def bucket_of(item: AuditItem) -> str:
    """The narrowest summary bucket of an item: within 1 % / 10 % / 2× of optimal, above 2×, or not audited."""
    r = item.ratio
    if r is None:
        return "not_audited"
    for name, lim in BUCKETS:
        if r <= lim:
            return name
    return "above_2x"


@dataclass
class AuditResult:
    database: str
    model: str
    settings: AuditSettings
    pairs: List[AuditItem]
    images: List[AuditItem]
    excluded_pairs: Dict[str, int]  #: reason -> number of candidate pairs not audited
    elapsed_s: float
    rows_written: int = 0
    interrupted: bool = False

    @property
    def items(self) -> List[AuditItem]:
        return self.pairs + self.images

    def exceeding(self, ratio: float) -> List[AuditItem]:
        """Audited items whose ratio is above ``ratio``."""
        return [it for it in self.items if it.ratio is not None and it.ratio > ratio]

    def summary(self, *, worst: int = 10) -> Dict[str, Any]:
        return summarize(self, worst=worst)


# --------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------
def _rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(np.asarray(Ra) @ np.asarray(Rb).T) - 1.0) * 0.5
    return math.degrees(math.acos(max(-1.0, min(1.0, float(c)))))


def relative_pose_error(rotation: np.ndarray, translation: np.ndarray, rays1: np.ndarray,
                        rays2: np.ndarray) -> np.ndarray:
    """Exact per-correspondence L∞ errors (radians) of ``cam2_from_cam1 = (R, t)`` (x2 = R x1 + t, any |t| > 0),
    computed by the engine (``certinit._core.exact_errors`` with the unit camera-2 centre c = −Rᵀt/|t|)."""
    from . import _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    n = float(np.linalg.norm(t))
    if not n > 0 or not math.isfinite(n):
        raise ValueError("zero baseline: the relative pose has no translation direction")
    c = np.ascontiguousarray(-R.T @ t / n)
    return np.asarray(_core.exact_errors(R, c, np.ascontiguousarray(rays1, np.float64),
                                         np.ascontiguousarray(rays2, np.float64)))


def camera_pose_errors(rotation: np.ndarray, translation: np.ndarray, points3D: np.ndarray,
                       rays: np.ndarray) -> np.ndarray:
    """Per-observation angles (radians) ∠(v_i, R X_i + t) of ``cam_from_world = (R, t)``; a point behind the
    camera has an angle ≥ π/2 (never better than 90°)."""
    y = np.asarray(points3D, float) @ np.asarray(rotation, float).T + np.asarray(translation, float)
    v = np.asarray(rays, float)
    cr = np.linalg.norm(np.cross(v, y), axis=1)
    dot = np.einsum("ij,ij->i", v, y)
    return np.arctan2(cr, dot)


def best_error_with_rotation(rotation: np.ndarray, rays1: np.ndarray, rays2: np.ndarray,
                             centres: Sequence[np.ndarray] = ()) -> Tuple[float, Optional[np.ndarray]]:
    """(smallest exactly scored L∞ error found with rotation R, its unit camera-2 centre c) over the engine's
    fixed-rotation witness and the candidate centres ``centres`` (camera-1 frame). Every value is an achieved
    cost (``_core.exact_errors``), so it is an upper bound of the true best error with R; (inf, None) if none.
    The fixed-rotation bisection's own lower end is not used (it is not needed for a sound verdict)."""
    from . import _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    r1 = np.ascontiguousarray(rays1, np.float64)
    r2 = np.ascontiguousarray(rays2, np.float64)
    cands = [np.asarray(c, float) for c in centres]
    try:
        cands.append(np.asarray(_core.fixed_rotation_optimum(R, r1, r2)[2], float))
    except Exception as e:  # the witness is only one candidate
        logger.debug("fixed-rotation optimum failed: %s", e)
    best, best_c = math.inf, None
    for c in cands:
        n = float(np.linalg.norm(c))
        if not (n > 0 and math.isfinite(n)):
            continue
        c = np.ascontiguousarray(c / n)
        v = float(np.max(_core.exact_errors(R, c, r1, r2)))
        if v < best:
            best, best_c = v, c
    return best, best_c


def rotation_region_verdict(rotation: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, tau: float,
                            model_error: float, centres: Sequence[np.ndarray] = ()) -> Tuple[Optional[bool], float]:
    """(inside the region {R : best error with R ≤ τ}: True / False / None undecided, best known error with R).

    Inside: the model's own error, or an exactly scored pose with rotation R (:func:`best_error_with_rotation`:
    the fixed-rotation witness and the candidate centres, e.g. the certified one), reaches τ.
    Outside: the engine's cube test at half-side 0 (Lemma 5 of docs/method.md) proves that no translation reaches
    τ with this rotation."""
    from scipy.spatial.transform import Rotation

    from . import _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    r1 = np.ascontiguousarray(rays1, np.float64)
    r2 = np.ascontiguousarray(rays2, np.float64)
    best = min(float(model_error), best_error_with_rotation(R, r1, r2, centres)[0])
    if best <= tau:
        return True, best
    rv = Rotation.from_matrix(R).as_rotvec()
    if not _core.cube_feasible(np.ascontiguousarray(rv), 0.0, float(tau), r1, r2, False):
        return False, best
    return None, best


def camera_rotation_region_verdict(rotation: np.ndarray, points3D: np.ndarray, rays: np.ndarray, tau: float,
                                   model_error: float) -> Tuple[Optional[bool], float]:
    """Images: (is the model's rotation in {R : best error over camera centres with R ≤ τ}, best known error).

    Inside: the model's own error, or the engine's fixed-rotation optimum (an exactly scored centre), reaches τ.
    Outside: the camera-pose cube test at half-side 0 (docs/method.md §9, verified Farkas certificate) proves that
    no centre reaches τ with this rotation. Otherwise None (undecided)."""
    from scipy.spatial.transform import Rotation

    from . import _core
    R = np.ascontiguousarray(rotation, dtype=np.float64)
    X = np.ascontiguousarray(points3D, np.float64)
    v = np.ascontiguousarray(rays, np.float64)
    best = float(model_error)
    try:
        best = min(best, float(_core.camera_fixed_rotation_optimum(R, X, v)[0]))
    except Exception as e:  # the witness is only one candidate
        logger.debug("camera fixed-rotation optimum failed: %s", e)
    if best <= tau:
        return True, best
    rv = np.ascontiguousarray(Rotation.from_matrix(R).as_rotvec())
    if _core.camera_cube_test(rv, 0.0, float(tau), X, v, "first") == "pruned":
        return False, best
    return None, best


def _in_survivor_cube(rotation: np.ndarray, centres: np.ndarray, half_sides: np.ndarray) -> Optional[bool]:
    """Whether the angle-axis vector of ``rotation`` lies in one of the cubes (None: no cubes). Angle-axis
    vectors of angle π have two representatives; both are tried."""
    centres = np.asarray(centres, float).reshape(-1, 3)
    h = np.asarray(half_sides, float).reshape(-1)
    if centres.shape[0] == 0:
        return None
    from scipy.spatial.transform import Rotation
    rv = Rotation.from_matrix(np.asarray(rotation, float)).as_rotvec()
    cands = [rv]
    ang = float(np.linalg.norm(rv))
    if ang > math.pi - 1e-6:
        cands.append(-rv)
    for r in cands:
        if np.any(np.all(np.abs(centres - r[None, :]) <= h[:, None] * (1 + 1e-12) + 1e-15, axis=1)):
            return True
    return False


# --------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------
def load_model(model_path: str):
    """``pycolmap.Reconstruction`` of a model directory (binary or text); one-line :class:`ModelError`."""
    import pycolmap
    model_path = os.fspath(model_path)
    if not os.path.exists(model_path):
        raise ModelError(f"{model_path}: no such model directory")
    if not os.path.isdir(model_path):
        raise ModelError(f"{model_path}: not a directory (expected a COLMAP model such as sparse/0)")
    for base in ("cameras", "images", "points3D"):
        if not any(os.path.isfile(os.path.join(model_path, base + ext)) for ext in (".bin", ".txt")):
            raise ModelError(f"{model_path}: not a COLMAP model (no {base}.bin or {base}.txt)")
    try:
        return pycolmap.Reconstruction(model_path)
    except Exception as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ModelError(f"{model_path}: cannot read the model ({why})") from None


def _match_model_to_database(rec, project: ColmapProject, model_path: str) -> List[int]:
    """Registered image ids of the model, after checking each one against the database (same id, same name,
    same number of keypoints as the model's points2D). Raises :class:`ModelError` naming the first mismatch."""
    db_names = project.name_to_id
    reg = sorted(int(i) for i in rec.reg_image_ids())
    for iid in reg:
        img = rec.images[iid]
        dbimg = project.images.get(iid)
        if dbimg is None or dbimg.name != img.name:
            other = db_names.get(img.name)
            if other is None:
                raise ModelError(f"{model_path}: image {img.name!r} (id {iid}) of the model is not in the database "
                                 f"{project.path}")
            raise ModelError(f"{model_path}: image {img.name!r} has id {iid} in the model but id {other} in the "
                             f"database {project.path}")
        n_model = len(img.points2D)
        n_db = project.keypoints.get(iid, np.zeros((0, 2))).shape[0]
        if n_model and n_model != n_db:
            raise ModelError(f"{model_path}: image {img.name!r} has {n_model} points2D in the model but {n_db} "
                             f"keypoints in the database")
    return reg


# --------------------------------------------------------------------------------------
# selection
# --------------------------------------------------------------------------------------
SelectionSpec = Union[None, str, Sequence[Any]]


def parse_pairs_spec(spec: SelectionSpec) -> Optional[List[Tuple[str, Optional[str]]]]:
    """``None``/``"all"``: every pair; ``"none"``: no pair; an existing file: a ``name1 name2`` pairs file;
    otherwise comma-separated items, each ``"NAME1 NAME2"`` (one pair) or ``"NAME"`` (every pair with that
    image). Names or ids. A sequence of such items (strings or 2-tuples) is accepted too."""
    if spec is None:
        return None
    if isinstance(spec, str):
        s = spec.strip()
        if s.lower() == "all":
            return None
        if s.lower() == "none" or s == "":
            return []
        if os.path.isfile(s):
            return [(a, b) for _no, a, b in read_pairs_file(s)]
        parts = [p for p in s.split(",")]
    else:
        parts = list(spec)
    out: List[Tuple[str, Optional[str]]] = []
    for p in parts:
        if isinstance(p, (tuple, list)):
            toks = [str(x) for x in p]
        else:
            toks = str(p).split()
        if len(toks) == 1:
            out.append((toks[0], None))
        elif len(toks) == 2:
            out.append((toks[0], toks[1]))
        else:
            raise PairSelectionError(f"--pairs: bad item {p!r} (expected 'NAME1 NAME2' or 'NAME', comma "
                                     f"separated, or 'all', 'none' or a pairs file)")
    return out


def parse_images_spec(spec: SelectionSpec) -> Optional[List[str]]:
    """``None``/``"all"``: every registered image; ``"none"``: none; an existing file: one name per line
    (``#`` comments); otherwise comma-separated image names or ids. A sequence of names/ids is accepted too."""
    if spec is None:
        return None
    if isinstance(spec, str):
        s = spec.strip()
        if s.lower() == "all":
            return None
        if s.lower() == "none" or s == "":
            return []
        if os.path.isfile(s):
            with open(s, encoding="utf-8") as fh:
                return [ln.strip() for ln in fh if ln.strip() and not ln.strip().startswith("#")]
        return [p.strip() for p in s.split(",") if p.strip()]
    return [str(x) for x in spec]


def _select_pairs(project: ColmapProject, registered: Sequence[int], spec, min_inliers: int
                  ) -> Tuple[List[int], Dict[str, int]]:
    reg = set(registered)
    excluded: Dict[str, int] = {}

    def excl(reason: str) -> None:
        excluded[reason] = excluded.get(reason, 0) + 1

    items = parse_pairs_spec(spec)
    if items is None:
        candidates = sorted(project.geometries)
    else:
        cand: Set[int] = set()
        for a, b in items:
            i1 = resolve_image(project, a, where="--pairs")
            if b is None:
                cand.update(p for p in project.geometries if i1 in image_ids_from_pair_id(p))
                continue
            i2 = resolve_image(project, b, where="--pairs")
            if i1 == i2:
                raise PairSelectionError(f"--pairs: {a!r} and {b!r} are the same image")
            cand.add(pair_id_from_image_ids(i1, i2))
        candidates = sorted(cand)
    out = []
    for pid in candidates:
        i1, i2 = image_ids_from_pair_id(pid)
        rec = project.geometries.get(pid)
        if i1 not in reg or i2 not in reg:
            excl("image not registered in the model")
        elif rec is None:
            excl("no two-view geometry")
        elif rec.config not in CERTIFIABLE_CONFIGS:
            excl(f"config {rec.config_name}")
        elif rec.num_inliers < min_inliers:
            excl(f"fewer than {min_inliers} inliers")
        else:
            out.append(pid)
    return out, excluded


def _select_images(project: ColmapProject, registered: Sequence[int], spec) -> List[int]:
    names = parse_images_spec(spec)
    if names is None:
        return list(registered)
    reg = set(registered)
    out = []
    for tok in names:
        iid = resolve_image(project, tok, where="--images")
        if iid not in reg:
            raise PairSelectionError(f"--images: image {project.images[iid].name!r} is not registered in the model")
        out.append(iid)
    return sorted(set(out))


# --------------------------------------------------------------------------------------
# one item
# --------------------------------------------------------------------------------------
def _engine_failure(item: AuditItem, e: BaseException, t0: float) -> AuditItem:
    from .errors import InputError, TooFewCorrespondencesError
    if isinstance(e, TooFewCorrespondencesError):
        item.status = "SKIPPED"
        item.reason = str(e)
    elif isinstance(e, InputError):
        item.status, item.reason = "FAILED", f"bad input: {e}"
    else:
        item.status, item.reason = "FAILED", f"{type(e).__name__}: {e}".splitlines()[0]
    item.seconds = time.perf_counter() - t0
    return item


def _check_consistency(item: AuditItem) -> None:
    """A model error below the certified lower bound would be an engine bug: never report it as optimal."""
    lb, me = item.lower_bound_rad, item.model_error_rad
    if lb is not None and me is not None and me < lb * (1 - 1e-9) - 1e-12:
        logger.error("%s %s: the model's error %.6e rad is below the certified lower bound %.6e rad; "
                     "this is an engine bug, the item is marked FAILED", item.kind, item.label, me, lb)
        item.reason = f"inconsistent: model error {me:.6e} < lower bound {lb:.6e} (engine bug)"
        item.status = "FAILED"


def audit_pair(pc, model_pose, settings: AuditSettings, *, focal_px: Optional[float],
               threads: Optional[int] = 1, keep_data: bool = False) -> AuditItem:
    """Audit one pair: ``pc`` its :class:`~certinit.colmap_io.PairCorrespondences` (stored order), ``model_pose``
    the model's ``cam2_from_cam1`` (pycolmap.Rigid3d, any translation scale). Never raises for per-pair
    problems (they end up in ``status``/``reason``)."""
    import pycolmap

    item = AuditItem(kind=PAIR, item_id=int(pc.pair_id), image_id1=int(pc.image_id1), name1=pc.name1,
                     image_id2=int(pc.image_id2), name2=pc.name2, num_used=pc.num_used,
                     num_dropped=pc.num_dropped, focal_px=focal_px, ratio_floor_rad=settings.gap_abs)
    t0 = time.perf_counter()
    if pc.error is not None:
        item.status, item.reason = "SKIPPED", pc.error
        return item
    need = max(5, int(settings.min_inliers))
    if pc.num_used < need:
        item.status = "SKIPPED"
        item.reason = f"too few valid correspondences ({pc.num_used} < {need}; {pc.num_dropped} dropped)"
        return item
    R = np.asarray(model_pose.rotation.matrix(), float)
    t = np.asarray(model_pose.translation, float).copy()
    n = float(np.linalg.norm(t))
    if not (n > 1e-12 and math.isfinite(n)):
        item.status, item.reason = "FAILED", "the model's two cameras have the same centre (zero baseline)"
        return item
    item.model_pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R), t / n)
    try:
        item.model_error_rad = float(np.max(relative_pose_error(R, t, pc.rays1, pc.rays2)))
        cert = certify_relative_pose(
            pc.rays1, pc.rays2, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs,
            time_limit_s=settings.time_limit_s, threads=threads, initial_pose=item.model_pose)
    except Exception as e:  # engine failure: reported per item, the run goes on
        return _engine_failure(item, e, t0)
    _take_certificate(item, cert, R, cert.cam2_from_cam1)
    to = np.asarray(cert.translation, float)
    if np.linalg.norm(to) > 1e-12:
        cosang = float(to @ (t / n)) / float(np.linalg.norm(to))
        item.translation_to_optimum_deg = math.degrees(math.acos(max(-1.0, min(1.0, cosang))))
    tau = float(cert.upper_bound_rad) * (1.0 + settings.region_tol)  # = item.upper_bound_rad, set above
    item.region_threshold_rad = tau
    try:
        c_opt = -np.asarray(cert.rotation, float).T @ to  # the certified camera-2 centre (camera-1 frame)
        item.rotation_in_region, item.rotation_best_rad = rotation_region_verdict(
            R, pc.rays1, pc.rays2, tau, item.model_error_rad, centres=[c_opt, -R.T @ (t / n)])
    except Exception as e:  # pragma: no cover - defensive: the verdict stays undecided
        logger.debug("rotation region verdict failed for %s: %s", item.label, e)
    _check_consistency(item)
    if keep_data:
        item.certificate = cert
        item.rays = (pc.rays1, pc.rays2)
    item.seconds = time.perf_counter() - t0
    return item


def _take_certificate(item: AuditItem, cert, model_rotation: np.ndarray, optimum_pose) -> None:
    """Copy a certificate's bounds, status and comparison with the model's rotation onto the item."""
    item.status = cert.status.name
    if cert.status.name != "OPTIMAL":
        item.reason = f"gap not reached ({cert.status.value})"
    item.lower_bound_rad = float(cert.lower_bound_rad)
    item.upper_bound_rad = float(cert.upper_bound_rad)
    item.optimum_pose = optimum_pose
    item.cubes = int(cert.stats.cubes_tested)
    item.num_survivors = int(len(cert.survivor_half_sides))
    item.in_survivor_cube = _in_survivor_cube(model_rotation, cert.survivor_centres, cert.survivor_half_sides)
    item.rotation_to_optimum_deg = _rotation_angle_deg(model_rotation, cert.rotation)


def audit_image(image_id: int, name: str, cam_from_world, points3D: np.ndarray, rays: np.ndarray,
                settings: AuditSettings, *, focal_px: Optional[float], num_dropped: int = 0,
                threads: Optional[int] = 1, keep_data: bool = False) -> AuditItem:
    """Audit one image's pose ``cam_from_world`` (pycolmap.Rigid3d) on its observations: ``points3D`` (N, 3)
    world coordinates of the model, ``rays`` (N, 3) unit bearings in the camera frame. Never raises for
    per-image problems."""
    item = AuditItem(kind=IMAGE, item_id=int(image_id), image_id1=int(image_id), name1=name,
                     num_used=int(points3D.shape[0]), num_dropped=num_dropped, focal_px=focal_px,
                     model_pose=cam_from_world, ratio_floor_rad=settings.gap_abs)
    t0 = time.perf_counter()
    if points3D.shape[0] < MIN_CAMERA_POSE_OBSERVATIONS:
        item.status = "SKIPPED"
        item.reason = (f"too few observations of 3-D points ({points3D.shape[0]} < "
                       f"{MIN_CAMERA_POSE_OBSERVATIONS}; {num_dropped} dropped)")
        return item
    R = np.asarray(cam_from_world.rotation.matrix(), float)
    t = np.asarray(cam_from_world.translation, float).copy()
    item.model_error_rad = float(np.max(camera_pose_errors(R, t, points3D, rays)))
    try:
        cert = certify_camera_pose(
            points3D, rays, gap_tol=settings.gap_tol, gap_abs=settings.gap_abs, time_limit_s=settings.time_limit_s,
            threads=threads, initial_pose=cam_from_world, bound=settings.bound)
    except Exception as e:  # engine failure: reported per item, the run goes on
        return _engine_failure(item, e, t0)
    _take_certificate(item, cert, R, cert.cam_from_world)
    c_model = -R.T @ t
    item.centre_to_optimum = float(np.linalg.norm(c_model - np.asarray(cert.centre, float)))
    tau = float(cert.upper_bound_rad) * (1.0 + settings.region_tol)  # = item.upper_bound_rad, set above
    item.region_threshold_rad = tau
    try:
        item.rotation_in_region, item.rotation_best_rad = camera_rotation_region_verdict(
            R, points3D, rays, tau, item.model_error_rad)
    except Exception as e:  # pragma: no cover - defensive: the verdict stays undecided
        logger.debug("rotation region verdict failed for %s: %s", item.label, e)
    _check_consistency(item)
    if keep_data:
        item.certificate = cert
        item.rays = (points3D, rays)
    item.seconds = time.perf_counter() - t0
    return item


def image_observations(rec, image_id: int, keypoints: np.ndarray, camera, *, tol_px: float = 1e-2
                       ) -> Tuple[np.ndarray, np.ndarray, int]:
    """(points3D (N,3) world, rays (N,3) camera frame, dropped) of an image's observations of model points:
    keypoints with a ``point3D_id`` in the model, unprojected through ``camera`` and validated as in certify."""
    import pycolmap
    img = rec.images[image_id]
    ids = np.array([p.point3D_id for p in img.points2D], dtype=np.uint64)
    has = np.flatnonzero(ids != np.uint64(pycolmap.INVALID_POINT3D_ID))
    if has.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), 0
    pts = rec.points3D
    keep = [i for i in has if int(ids[i]) in pts]
    has = np.asarray(keep, dtype=np.int64)
    X = np.array([pts[int(ids[i])].xyz for i in has], float).reshape(-1, 3)
    xy = keypoints[has] if keypoints.shape[0] else np.array([img.points2D[int(i)].xy for i in has])
    b = keypoint_bearings(camera, xy, tol_px=tol_px)
    ok = b.valid
    return np.ascontiguousarray(X[ok]), np.ascontiguousarray(b.rays[ok]), int((~ok).sum())


# --------------------------------------------------------------------------------------
# the whole model
# --------------------------------------------------------------------------------------
def _version() -> str:
    return __version__


def audit_reconstruction(database: str, model: str, *, pairs: SelectionSpec = None, images: SelectionSpec = None,
                         settings: Optional[AuditSettings] = None, workers: int = 2, threads: Optional[int] = 1,
                         store: bool = True, keep_data: bool = False, batch_size: int = 32,
                         batch_seconds: float = 2.0, lock_timeout_s: float = 5.0,
                         progress: Optional[Callable[[AuditProgress], None]] = None,
                         log_every_s: float = 5.0) -> AuditResult:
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

    Raises :class:`~certinit.colmap_io.ProjectError` subclasses (one-line messages) for bad input, before
    anything is written.
    """
    settings = settings or AuditSettings()
    t_start = time.perf_counter()
    database = os.fspath(database)
    model = os.fspath(model)
    check_database(database, for_writing=store)
    rec = load_model(model)
    registered_all = sorted(int(i) for i in rec.reg_image_ids())
    project = read_project(database, check=False, keypoints_for=registered_all)
    registered = _match_model_to_database(rec, project, model)
    pair_ids, excluded = _select_pairs(project, registered, pairs, settings.min_inliers)
    image_ids = _select_images(project, registered, images)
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
    # the callable that a worker runs (the engine, which releases the GIL).
    jobs: List[Tuple[Tuple[str, int], Callable[[], Callable[[], AuditItem]]]] = []
    for pid in pair_ids:
        def prep(pid=pid):
            i1, i2 = image_ids_from_pair_id(pid)
            pose = rec.images[i2].cam_from_world() * rec.images[i1].cam_from_world().inverse()
            pc = pair_correspondences(mproj, pid, cache)
            f1, f2 = focal(i1), focal(i2)
            f = None if f1 is None or f2 is None else 0.5 * (f1 + f2)
            return lambda: audit_pair(pc, pose, settings, focal_px=f, threads=threads, keep_data=keep_data)
        jobs.append(((PAIR, pid), prep))
    for iid in image_ids:
        def prep(iid=iid):
            img = rec.images[iid]
            X, rays, dropped = image_observations(rec, iid, project.keypoints.get(iid, np.zeros((0, 2))),
                                                  mproj.camera_of(iid), tol_px=settings.tol_px)
            pose, f = img.cam_from_world(), focal(iid)
            return lambda: audit_image(iid, img.name, pose, X, rays, settings, focal_px=f, num_dropped=dropped,
                                       threads=threads, keep_data=keep_data)
        jobs.append(((IMAGE, iid), prep))

    key = settings.key()
    version = _version()
    prog = AuditProgress(total=len(jobs))
    done: Dict[Tuple[str, int], AuditItem] = {}
    pending: List[Dict[str, Any]] = []
    written = 0
    last_flush = last_log = time.perf_counter()
    logged_at = 0

    def flush() -> None:
        nonlocal written, pending, last_flush
        if pending and store:
            written += audit_store.write_audit_rows(database, pending, timeout_s=lock_timeout_s)
        pending = []
        last_flush = time.perf_counter()

    def handle(k: Tuple[str, int], it: AuditItem) -> None:
        nonlocal last_log, logged_at
        done[k] = it
        pending.append(it.row(os.path.abspath(model), key, version))
        prog.done += 1
        prog.completions.append(time.perf_counter())
        prog.counts[bucket_of(it)] += 1
        prog.last = it
        logger.debug("%s %s: %s, model %s rad, LB %s rad, ratio %s", it.kind, it.label, it.status,
                     it.model_error_rad, it.lower_bound_rad, it.ratio)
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
    run_jobs(((k, prep()) for k, prep in jobs), workers=workers, handle=handle, flush=flush,
             on_interrupt=on_interrupt, thread_name="certinit-audit")
    if jobs and math.isfinite(log_every_s) and logged_at != prog.done:
        logger.info(prog.line())
    items_p = [done[(PAIR, p)] for p in pair_ids if (PAIR, p) in done]
    items_i = [done[(IMAGE, i)] for i in image_ids if (IMAGE, i) in done]
    return AuditResult(database=database, model=model, settings=settings, pairs=items_p, images=items_i,
                       excluded_pairs=excluded, elapsed_s=time.perf_counter() - t_start, rows_written=written,
                       interrupted=interrupted)


# --------------------------------------------------------------------------------------
# summary, table, files
# --------------------------------------------------------------------------------------
def _item_summary(it: AuditItem) -> Dict[str, Any]:
    return {"kind": it.kind, "item_id": it.item_id, "name": it.label, "image_name1": it.name1,
            "image_name2": it.name2, "status": it.status, "ratio": it.ratio, "model_error_rad": it.model_error_rad,
            "lower_bound_rad": it.lower_bound_rad, "upper_bound_rad": it.upper_bound_rad,
            "excess_rad": it.excess_rad, "model_error_px": it.model_error_px, "lower_bound_px": it.lower_bound_px,
            "upper_bound_px": it.upper_bound_px, "excess_px": it.excess_px,
            "rotation_in_region": it.rotation_in_region, "rotation_best_rad": it.rotation_best_rad,
            "region_threshold_rad": it.region_threshold_rad, "rotation_to_optimum_deg": it.rotation_to_optimum_deg,
            "reason": it.reason}


def _counts(items: Sequence[AuditItem]) -> Dict[str, int]:
    """Cumulative counts: within_1pct ⊆ within_10pct ⊆ within_2x; above_2x; not_audited."""
    c = {"audited": 0, "within_1pct": 0, "within_10pct": 0, "within_2x": 0, "above_2x": 0, "not_audited": 0}
    for it in items:
        r = it.ratio
        if r is None:
            c["not_audited"] += 1
            continue
        c["audited"] += 1
        for name, lim in BUCKETS:
            if r <= lim:
                c[name] += 1
        if r > 2.0:
            c["above_2x"] += 1
    return c


def _region_counts(items: Sequence[AuditItem]) -> Dict[str, int]:
    return {"inside": sum(1 for it in items if it.rotation_in_region is True),
            "outside": sum(1 for it in items if it.rotation_in_region is False),
            "undecided": sum(1 for it in items if it.audited and it.rotation_in_region is None)}


def worst_first(items: Iterable[AuditItem]) -> List[AuditItem]:
    """The items that have a ratio, largest ratio first (stable: equal ratios keep their order)."""
    rated: List[Tuple[float, AuditItem]] = []
    for it in items:
        r = it.ratio
        if r is not None:
            rated.append((r, it))
    rated.sort(key=lambda p: -p[0])
    return [it for _, it in rated]


def summarize(result: AuditResult, *, worst: int = 10) -> Dict[str, Any]:
    """JSON-able summary: counts (cumulative buckets), the worst items by ratio, every item."""
    ranked = worst_first(result.items)
    return {
        "database": result.database,
        "model": result.model,
        "settings": result.settings.as_dict(),
        "elapsed_s": result.elapsed_s,
        "counts": {"pairs": _counts(result.pairs), "images": _counts(result.images),
                   "all": _counts(result.items)},
        # pairs (as before) and, separately, images
        "rotation_in_region": _region_counts(result.pairs),
        "image_rotation_in_region": _region_counts(result.images),
        "excluded_pairs": dict(result.excluded_pairs),
        "by_status": {s: sum(1 for it in result.items if it.status == s)
                      for s in sorted({it.status for it in result.items})},
        "worst": [_item_summary(it) for it in ranked[:max(0, worst)]],
        "not_audited": [_item_summary(it) for it in result.items if it.ratio is None],
        "items": [_item_summary(it) for it in result.items],
    }


def to_json(summary: Dict[str, Any]) -> str:
    def default(o):
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        if isinstance(o, np.bool_):
            return bool(o)
        raise TypeError(type(o).__name__)
    return json.dumps(summary, indent=2, default=default, allow_nan=True)


def write_csv(result: AuditResult, fh) -> None:
    """Every item with every ``certinit_audit`` column (header first)."""
    w = csv.writer(fh)
    w.writerow(audit_store.AUDIT_COLUMN_NAMES)
    key, version = result.settings.key(), _version()
    for it in result.items:
        r = it.row(os.path.abspath(result.model), key, version)
        w.writerow(["" if r.get(c) is None else r.get(c) for c in audit_store.AUDIT_COLUMN_NAMES])


def _fmt(v: Optional[float], fmt: str, none: str = "-") -> str:
    return none if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def format_table(result: AuditResult, *, worst: int = 10) -> str:
    """The terminal summary: counts, then the worst items (ratio, model error vs [LB, UB] in px and mrad)."""
    s = summarize(result, worst=worst)
    lines = []
    for kind in ("pairs", "images"):
        c = s["counts"][kind]
        n = c["audited"] + c["not_audited"]
        if n == 0:
            continue
        lines.append(f"{kind}: {c['audited']} audited: within 1% of optimal {c['within_1pct']}, within 10% "
                     f"{c['within_10pct']}, within 2x {c['within_2x']}, above 2x {c['above_2x']}"
                     + (f"; {c['not_audited']} not audited" if c["not_audited"] else ""))
    for kind, items, rr in (("pair", result.pairs, s["rotation_in_region"]),
                            ("image", result.images, s["image_rotation_in_region"])):
        if items:
            lines.append(f"{kind} rotations in the near-optimal region (tau = UB*(1+{result.settings.region_tol:g})): "
                         f"inside {rr['inside']}, outside {rr['outside']}, undecided {rr['undecided']}")
    ranked = worst_first(result.items)[:worst]
    if ranked:
        lines.append(f"worst {len(ranked)} by ratio (model error / certified lower bound):")
        w = max(len(it.label) for it in ranked)
        lines.append(f"  {'kind':<5} {'item':<{w}} {'ratio':>8} {'model px':>9} {'LB px':>8} {'UB px':>8} "
                     f"{'model mrad':>10} {'rot deg':>8} {'region':>7} status")
        for it in ranked:
            reg = {True: "in", False: "out", None: "-"}[it.rotation_in_region]
            lines.append(f"  {it.kind:<5} {it.label:<{w}} {_fmt(it.ratio, '8.3f'):>8} "
                         f"{_fmt(it.model_error_px, '9.3f'):>9} {_fmt(it.lower_bound_px, '8.3f'):>8} "
                         f"{_fmt(it.upper_bound_px, '8.3f'):>8} "
                         f"{_fmt(None if it.model_error_rad is None else it.model_error_rad * 1e3, '10.4f'):>10} "
                         f"{_fmt(it.rotation_to_optimum_deg, '8.3f'):>8} {reg:>7} {it.status}")
    bad = [it for it in result.items if it.ratio is None]
    if bad:
        lines.append(f"not audited ({len(bad)}):")
        for it in bad[:worst]:
            lines.append(f"  {it.kind} {it.label}: {it.status}: {it.reason}")
    if result.excluded_pairs:
        lines.append("pairs not selected: " + ", ".join(f"{v} {k}" for k, v in sorted(result.excluded_pairs.items())))
    return "\n".join(lines)
