"""Reading a COLMAP project (database) for certification.

All COLMAP data is read through ``pycolmap`` (``pycolmap.Database``).  The only
direct SQLite access in this module is :func:`check_database`, a read-only
pre-flight check that runs *before* pycolmap opens the file (``Database.open``
creates missing files and missing tables, so it must never see a file that is
not already a COLMAP database) and is closed before pycolmap opens it (two SQLite
copies in one process must never have the same file open at once, see
``pycolmap-4.2-notes.md``).

Conventions
-----------
* A pair is always handled in COLMAP's stored order ``image_id1 < image_id2``;
  ``matches[:, 0]`` indexes keypoints of ``image_id1``.
* Keypoints are in COLMAP pixel convention (upper-left image corner is (0, 0)).
* Bearings are unit vectors in each camera's frame, obtained through the camera's
  own model (``Camera.cam_ray_from_img``) and validated by a pixel round trip.
"""

from __future__ import annotations

import logging
import os
import sqlite3
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Dict, Iterable, Optional, Tuple

import numpy as np

from .access import connect_read, is_locked_error, is_writable, pycolmap_snapshot
from ..errors import DatabaseError, DatabaseLockedError, ProjectError
from ..errors import DatabaseWriteError as DatabaseWriteError  # re-exported: certinit.colmap.reader.DatabaseWriteError

if TYPE_CHECKING:  # pycolmap is imported lazily at run time (see read_project)
    import pycolmap

logger = logging.getLogger("certinit")

#: pycolmap.TwoViewGeometryConfiguration values (kept as ints so this module can
#: be imported without touching pycolmap's enum machinery).
CONFIG_NAMES = {
    0: "UNDEFINED", 1: "DEGENERATE", 2: "CALIBRATED", 3: "UNCALIBRATED", 4: "PLANAR",
    5: "PANORAMIC", 6: "PLANAR_OR_PANORAMIC", 7: "WATERMARK", 8: "MULTIPLE", 9: "CALIBRATED_RIG",
}
#: Configurations whose inlier matches describe a single relative pose of two
#: cameras and are therefore certified by default.
CERTIFIABLE_CONFIGS = frozenset({2, 3, 4, 5, 6})

#: Fisheye-type models: ``cam_ray_from_img`` is silently wrong beyond 90 degrees.
FISHEYE_MODELS = frozenset({
    "OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "THIN_PRISM_FISHEYE",
    "RAD_TAN_THIN_PRISM_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE", "FOV", "EUCM",
})

REQUIRED_TABLES = {
    "cameras": {"camera_id", "model", "width", "height", "params", "prior_focal_length"},
    "images": {"image_id", "name", "camera_id"},
    "keypoints": {"image_id", "rows", "cols", "data"},
    "two_view_geometries": {"pair_id", "rows", "cols", "data", "config", "F", "E", "H", "qvec", "tvec"},
}

MAX_IMAGE_ID = 2147483647


class PairSelectionError(ProjectError, ValueError):
    """A requested pair or a pairs-file line is invalid."""

    exit_code = 2


# --------------------------------------------------------------------------------------
# pair ids
# --------------------------------------------------------------------------------------
def pair_id_from_image_ids(image_id1: int, image_id2: int) -> int:
    """COLMAP's pair id (``2147483647 * min + max``)."""
    a, b = (int(image_id1), int(image_id2))
    if a > b:
        a, b = b, a
    return MAX_IMAGE_ID * a + b


def image_ids_from_pair_id(pair_id: int) -> Tuple[int, int]:
    pair_id = int(pair_id)
    return pair_id // MAX_IMAGE_ID, pair_id % MAX_IMAGE_ID


# --------------------------------------------------------------------------------------
# pre-flight check (stdlib sqlite3, read only, closed before pycolmap opens the file)
# --------------------------------------------------------------------------------------
def check_database(path: str, *, for_writing: bool = True, lock_timeout_s: float = 0.0) -> None:
    """Raise a one-line :class:`DatabaseError` / :class:`DatabaseLockedError` unless ``path`` is an existing,
    unlocked COLMAP database (``for_writing``: one this process may write). Writes nothing, and leaves no
    ``-wal``/``-shm`` behind (:func:`certinit.colmap.access.connect_read`)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise DatabaseError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise DatabaseError(f"{path}: not a file")
    try:
        with open(path, "rb") as fh:
            header = fh.read(16)
    except OSError as e:
        raise DatabaseError(f"{path}: cannot read: {e.strerror or e}") from None
    if header != b"SQLite format 3\x00":
        raise DatabaseError(f"{path}: not an SQLite database")
    if for_writing and not is_writable(path):
        # SQLite would fall back to reading, or (WAL) write into -wal/-shm beside an immutable file
        where = "file" if not os.access(path, os.W_OK) else "directory (SQLite needs its journal beside the file)"
        raise DatabaseError(f"{path}: database is read-only (the {where} cannot be written)")
    con = connect_read(path, timeout_s=lock_timeout_s)
    try:
        try:
            rows = con.execute("SELECT name FROM sqlite_master WHERE type='table'").fetchall()
        except sqlite3.OperationalError as e:
            if is_locked_error(e):
                raise DatabaseLockedError(f"{path}: database is locked by another process") from None
            raise DatabaseError(f"{path}: not a readable SQLite database ({e})") from None
        except sqlite3.DatabaseError as e:
            raise DatabaseError(f"{path}: not an SQLite database ({e})") from None
        tables = {r[0] for r in rows}
        missing = sorted(set(REQUIRED_TABLES) - tables)
        if missing:
            raise DatabaseError(f"{path}: not a COLMAP database (missing table(s) {', '.join(missing)})")
        for table, cols in REQUIRED_TABLES.items():
            have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
            if not cols <= have:
                raise DatabaseError(
                    f"{path}: not a COLMAP database (table {table} lacks column(s) "
                    f"{', '.join(sorted(cols - have))})")
        if for_writing:
            try:
                con.execute("BEGIN IMMEDIATE")
                con.execute("ROLLBACK")
            except sqlite3.OperationalError as e:
                if is_locked_error(e):
                    raise DatabaseLockedError(f"{path}: database is locked by another process") from None
                if "readonly" in str(e) or "read-only" in str(e):
                    raise DatabaseError(f"{path}: database is read-only") from None
                raise DatabaseError(f"{path}: cannot lock database for writing ({e})") from None
    finally:
        con.close()


# --------------------------------------------------------------------------------------
# project model
# --------------------------------------------------------------------------------------
@dataclass
class TwoViewRecord:
    """One row of ``two_view_geometries`` as read by pycolmap (stored order)."""

    pair_id: int
    image_id1: int
    image_id2: int
    config: int
    inlier_matches: np.ndarray  # uint32 (M, 2)
    #: the stored cam2_from_cam1 (R, t) of the row (qvec/tvec), or None when it has none
    stored_pose: Optional[Tuple[np.ndarray, np.ndarray]] = None

    @property
    def num_inliers(self) -> int:
        return int(self.inlier_matches.shape[0])

    @property
    def config_name(self) -> str:
        return CONFIG_NAMES.get(int(self.config), str(self.config))


@dataclass
class ColmapProject:
    """Cameras, images, verified geometries and (optionally) keypoints of a database."""

    path: str
    cameras: Dict[int, pycolmap.Camera]  # camera_id -> camera
    images: Dict[int, pycolmap.Image]  # image_id -> image
    geometries: Dict[int, TwoViewRecord]  # pair_id -> record
    keypoints: Dict[int, np.ndarray] = field(default_factory=dict)  # image_id -> float64 (N, 2)
    raw_matches: Dict[int, np.ndarray] = field(default_factory=dict)  # pair_id -> uint32 (M, 2)

    @property
    def name_to_id(self) -> Dict[str, int]:
        return {img.name: iid for iid, img in self.images.items()}

    def camera_of(self, image_id: int) -> pycolmap.Camera:
        return self.cameras[self.images[image_id].camera_id]


def _stored_pose(pose: Any) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(R, t) of a stored ``cam2_from_cam1`` when it is a usable pose (finite, t ≠ 0), else None."""
    if pose is None:
        return None
    R = np.asarray(pose.rotation.matrix(), float)
    t = np.asarray(pose.translation, float)
    if not (np.isfinite(R).all() and np.isfinite(t).all()) or float(np.linalg.norm(t)) == 0.0:
        return None
    return R, t


def read_project(path: str, *, keypoints_for: Optional[Iterable[int]] = None,
                 with_keypoints: bool = True, raw_matches: bool = False,
                 check: bool = True) -> ColmapProject:
    """Read a COLMAP database through pycolmap.

    ``keypoints_for``: image ids whose keypoints are loaded (default: every image
    that appears in a two-view geometry).  ``raw_matches=True`` also loads the raw
    (unverified) ``matches`` table.  pycolmap reads a temporary snapshot of the
    file (:func:`certinit.colmap.access.pycolmap_snapshot`), removed on return.
    """
    import pycolmap

    path = os.fspath(path)
    if check:
        check_database(path, for_writing=False)
    # pycolmap reads a snapshot: its open would switch the user's file to WAL, change its header, and fail on a
    # read-only file (certinit/colmap/access.py)
    with pycolmap_snapshot(path, extra_tables=("matches",) if raw_matches else ()) as snap, \
            pycolmap.Database.open(snap) as db:
        cameras = {c.camera_id: c for c in db.read_all_cameras()}
        images = {i.image_id: i for i in db.read_all_images()}
        ids, tvgs = db.read_two_view_geometries()
        geometries: Dict[int, TwoViewRecord] = {}
        for pid, g in zip(ids, tvgs):
            i1, i2 = image_ids_from_pair_id(pid)
            geometries[int(pid)] = TwoViewRecord(
                pair_id=int(pid), image_id1=i1, image_id2=i2, config=int(g.config),
                inlier_matches=np.ascontiguousarray(g.inlier_matches, dtype=np.uint32).reshape(-1, 2),
                stored_pose=_stored_pose(g.cam2_from_cam1))
        keypoints: Dict[int, np.ndarray] = {}
        if with_keypoints:
            if keypoints_for is None:
                wanted = sorted({i for r in geometries.values() for i in (r.image_id1, r.image_id2)})
            else:
                wanted = sorted({int(i) for i in keypoints_for})
            for iid in wanted:
                if iid not in images:
                    continue
                kp = db.read_keypoints(iid)
                if kp.size == 0:
                    keypoints[iid] = np.zeros((0, 2), np.float64)
                else:
                    keypoints[iid] = np.ascontiguousarray(kp[:, :2], dtype=np.float64)
        raw: Dict[int, np.ndarray] = {}
        if raw_matches:
            mids, mats = db.read_all_matches()
            raw = {int(p): np.ascontiguousarray(m, np.uint32).reshape(-1, 2) for p, m in zip(mids, mats)}
    return ColmapProject(path=path, cameras=cameras, images=images, geometries=geometries,
                         keypoints=keypoints, raw_matches=raw)


# --------------------------------------------------------------------------------------
# bearings
# --------------------------------------------------------------------------------------
#: reason codes of invalid points (index into REASONS; 0 = valid)
REASONS = ("valid", "non_finite_keypoint", "outside_image", "unprojection_failed",
           "round_trip", "fisheye_beyond_90deg")


@dataclass
class BearingResult:
    rays: np.ndarray  # float64 (N, 3); rows of invalid points are NaN
    code: np.ndarray  # int8 (N,): 0 valid, else index into REASONS

    @property
    def valid(self) -> np.ndarray:
        return self.code == 0

    @property
    def reasons(self) -> Dict[str, int]:
        c = np.bincount(self.code.astype(np.int64), minlength=len(REASONS))
        return {REASONS[i]: int(c[i]) for i in range(1, len(REASONS)) if c[i]}


def keypoint_bearings(camera, xy: np.ndarray, *, tol_px: float = 1e-2) -> BearingResult:
    """Unit bearings of pixel positions through ``camera``'s own model, vectorised.

    A point is invalid (code != 0, ray NaN) when its pixel position is not finite,
    lies outside the image ``[0, width] x [0, height]``, unprojection fails
    (non-finite or non-unit ray), or re-projecting the ray does not return to the
    pixel within ``tol_px``.  The round trip catches fisheye points beyond 90
    degrees (pycolmap unprojects them to a wrong, forward-facing ray; these are
    reported as ``fisheye_beyond_90deg``) and distortion models used outside their
    invertible range (``round_trip``).
    """
    xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    n = xy.shape[0]
    rays = np.full((n, 3), np.nan)
    code = np.zeros(n, np.int8)
    if n == 0:
        return BearingResult(rays, code)
    finite = np.isfinite(xy).all(axis=1)
    code[~finite] = 1
    with np.errstate(invalid="ignore"):
        inside = (xy >= 0).all(axis=1) & (xy[:, 0] <= camera.width) & (xy[:, 1] <= camera.height)
    code[finite & ~inside] = 2
    idx = np.flatnonzero(code == 0)
    if idx.size:
        sub = xy[idx]
        r = np.asarray(camera.cam_ray_from_img(sub), dtype=np.float64).reshape(-1, 3)
        good = np.asarray(np.isfinite(r).all(axis=1))  # asarray: numpy types .all(axis) as bool | array
        nrm = np.linalg.norm(np.where(good[:, None], r, 1.0), axis=1)
        good &= np.abs(nrm - 1.0) < 1e-6
        safe = np.where(good[:, None], r, np.array([0.0, 0.0, 1.0]))
        back = np.asarray(camera.img_from_cam(safe, check_cheirality=False), dtype=np.float64)
        err = np.linalg.norm(back - sub, axis=1)
        rt_fail = good & ~(np.isfinite(err) & (err < tol_px))
        sub_code = np.zeros(idx.size, np.int8)
        sub_code[~good] = 3
        sub_code[rt_fail] = 5 if camera.model_name in FISHEYE_MODELS else 4
        code[idx] = sub_code
        ok = sub_code == 0
        rays[idx[ok]] = r[ok] / nrm[ok, None]
    return BearingResult(rays, code)


# --------------------------------------------------------------------------------------
# correspondences of a pair
# --------------------------------------------------------------------------------------
@dataclass
class PairCorrespondences:
    pair_id: int
    image_id1: int
    image_id2: int
    name1: str
    name2: str
    camera_id1: int
    camera_id2: int
    config: int
    num_input: int  # matches read from the database
    matches: np.ndarray  # uint32 (K, 2) used matches (stored order)
    rays1: np.ndarray  # float64 (K, 3)
    rays2: np.ndarray  # float64 (K, 3)
    dropped: Dict[str, int]  # reason -> count
    error: Optional[str] = None  # per-pair error (e.g. matches index past keypoints); no rays then
    #: the pose the database row holds now (COLMAP's, or COLMAP's from certinit's backup), cam2_from_cam1 (R, t)
    stored_pose: Optional[Tuple[np.ndarray, np.ndarray]] = None

    @property
    def num_used(self) -> int:
        return int(self.matches.shape[0])

    @property
    def num_dropped(self) -> int:
        return int(sum(self.dropped.values()))


class BearingCache:
    """Per-image bearing cache (each image's keypoints are unprojected once)."""

    def __init__(self, project: ColmapProject, tol_px: float = 1e-2):
        self.project = project
        self.tol_px = tol_px
        self._cache: Dict[int, BearingResult] = {}

    def get(self, image_id: int) -> BearingResult:
        res = self._cache.get(image_id)
        if res is None:
            kp = self.project.keypoints.get(image_id)
            if kp is None:
                kp = np.zeros((0, 2))
            res = keypoint_bearings(self.project.camera_of(image_id), kp, tol_px=self.tol_px)
            self._cache[image_id] = res
        return res


def dedupe_matches(matches: np.ndarray) -> Tuple[np.ndarray, int, int]:
    """Drop duplicate correspondences, keeping first occurrences (stable).

    Returns ``(kept, n_exact, n_conflict)``: ``n_exact`` repeated identical rows,
    ``n_conflict`` rows reusing a keypoint of image 1 or image 2 already used by an
    earlier row (COLMAP's correspondence graph requires one-to-one inliers).
    """
    m = np.asarray(matches).reshape(-1, 2)
    if m.shape[0] == 0:
        return m.astype(np.uint32), 0, 0
    keys = m[:, 0].astype(np.uint64) << np.uint64(32) | m[:, 1].astype(np.uint64)
    _, first = np.unique(keys, return_index=True)
    exact_keep = np.zeros(m.shape[0], bool)
    exact_keep[first] = True
    n_exact = int((~exact_keep).sum())
    keep = exact_keep.copy()
    for col in (0, 1):
        idx = np.flatnonzero(keep)
        _, f = np.unique(m[idx, col], return_index=True)
        k = np.zeros(idx.shape[0], bool)
        k[f] = True
        keep[idx[~k]] = False
    n_conflict = int(exact_keep.sum() - keep.sum())
    return np.ascontiguousarray(m[keep]).astype(np.uint32), n_exact, n_conflict


def pair_correspondences(project: ColmapProject, pair_id: int, cache: BearingCache, *,
                         source: str = "inliers") -> PairCorrespondences:
    """Valid, de-duplicated correspondences (with bearings) of one pair.

    ``source="inliers"`` uses the verified inlier matches of ``two_view_geometries``;
    ``source="matches"`` the raw ``matches`` table (needs ``read_project(raw_matches=True)``).
    Never raises for bad data: a per-pair problem is returned in ``error``.
    """
    rec = project.geometries.get(pair_id)
    i1, i2 = image_ids_from_pair_id(pair_id)
    img1, img2 = project.images.get(i1), project.images.get(i2)
    empty3 = np.zeros((0, 3))
    base: Dict[str, Any] = dict(pair_id=int(pair_id), image_id1=i1, image_id2=i2,
                name1=img1.name if img1 else f"<image {i1}>", name2=img2.name if img2 else f"<image {i2}>",
                camera_id1=img1.camera_id if img1 else -1, camera_id2=img2.camera_id if img2 else -1,
                config=rec.config if rec else 0, stored_pose=rec.stored_pose if rec else None)
    if source == "inliers":
        m = rec.inlier_matches if rec is not None else np.zeros((0, 2), np.uint32)
    elif source == "matches":
        m = project.raw_matches.get(pair_id, np.zeros((0, 2), np.uint32))
    else:
        raise ValueError(f"unknown source {source!r}")
    if img1 is None or img2 is None:
        return PairCorrespondences(**base, num_input=int(m.shape[0]), matches=np.zeros((0, 2), np.uint32),
                                   rays1=empty3, rays2=empty3, dropped={},
                                   error=f"image id {i1 if img1 is None else i2} does not exist")
    b1, b2 = cache.get(i1), cache.get(i2)
    n1, n2 = b1.valid.shape[0], b2.valid.shape[0]
    if m.shape[0] and (int(m[:, 0].max()) >= n1 or int(m[:, 1].max()) >= n2):
        bad1, bad2 = int((m[:, 0] >= n1).sum()), int((m[:, 1] >= n2).sum())
        side = (f"{img1.name} has {n1} keypoints, max index {int(m[:, 0].max())}" if bad1
                else f"{img2.name} has {n2} keypoints, max index {int(m[:, 1].max())}")
        return PairCorrespondences(**base, num_input=int(m.shape[0]), matches=np.zeros((0, 2), np.uint32),
                                   rays1=empty3, rays2=empty3, dropped={},
                                   error=f"{bad1 + bad2} match(es) index past the keypoint arrays ({side})")
    dropped: Dict[str, int] = {}
    mm, n_exact, n_conflict = dedupe_matches(m)
    if n_exact:
        dropped["duplicate"] = n_exact
    if n_conflict:
        dropped["duplicate_keypoint"] = n_conflict
    v = b1.valid[mm[:, 0]] & b2.valid[mm[:, 1]] if mm.shape[0] else np.zeros(0, bool)
    if mm.shape[0] and not v.all():
        # attribute each dropped correspondence to one reason (image 1's point first)
        c1, c2 = b1.code[mm[~v, 0]], b2.code[mm[~v, 1]]
        c = np.where(c1 != 0, c1, c2)
        for k, cnt in zip(*np.unique(c, return_counts=True)):
            dropped[REASONS[int(k)]] = dropped.get(REASONS[int(k)], 0) + int(cnt)
    mm = mm[v]
    return PairCorrespondences(**base, num_input=int(m.shape[0]), matches=np.ascontiguousarray(mm, np.uint32),
                               rays1=np.ascontiguousarray(b1.rays[mm[:, 0]]),
                               rays2=np.ascontiguousarray(b2.rays[mm[:, 1]]), dropped=dropped)

