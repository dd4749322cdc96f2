"""Writing certified two-view geometries and certificates into a COLMAP database.

Design (see docs/database.md):

* All writes use Python's ``sqlite3`` inside one real SQLite transaction per batch
  (``BEGIN IMMEDIATE`` ... ``COMMIT``, ``ROLLBACK`` on any error), and only while
  no ``pycolmap.Database`` is open on the file in this process (pycolmap bundles
  its own SQLite; two copies in one process do not see each other's locks).
  ``pycolmap.DatabaseTransaction`` is not used because it never rolls back.
* Blobs are written in COLMAP's format: inlier matches ``uint32 (rows, 2)``,
  E/F ``float64 3x3`` row-major, ``qvec`` ``float64[4]`` = (w, x, y, z) and ``tvec``
  ``float64[3]`` of ``cam2_from_cam1`` in the stored pair order
  ``image_id1 < image_id2``; H, camera1, camera2 NULL.
* Before the first overwrite of a ``two_view_geometries`` row its raw column
  values (every column, any type, byte for byte) are copied into
  ``certinit_backup`` in the same transaction; :func:`restore` copies them back
  and drops the certinit tables.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import logging
import os
import sqlite3
import struct
from dataclasses import dataclass
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from .reader import ColmapProject, DatabaseError, DatabaseLockedError, check_database
from .byte_copy import copy_path, ensure_byte_copy, restore_bytes
from ..certificate import CertificateStatus
from ..rotations import quat_wxyz_from_matrix
from .access import connect_read, file_uri, is_locked_error, sqlite_error

logger = logging.getLogger("certinit")

CERT_TABLE = "certinit_certificates"
# Written by `certinit audit` (certinit/colmap/audit_table.py); named here so that restore can drop it.
AUDIT_TABLE = "certinit_audit"
BACKUP_TABLE = "certinit_backup"

TVG_COLUMNS = ("pair_id", "rows", "cols", "data", "config", "F", "E", "H", "qvec", "tvec",
               "camera1", "camera2")

#: (name, SQL type) of every column of the certificate table.
CERT_COLUMNS: Tuple[Tuple[str, str], ...] = (
    ("pair_id", "INTEGER PRIMARY KEY NOT NULL"),
    ("image_id1", "INTEGER NOT NULL"),
    ("image_id2", "INTEGER NOT NULL"),
    ("image_name1", "TEXT"),
    ("image_name2", "TEXT"),
    ("camera_id1", "INTEGER"),
    ("camera_id2", "INTEGER"),
    ("status", "TEXT NOT NULL"),
    ("reason", "TEXT"),
    ("num_input", "INTEGER"),
    ("num_used", "INTEGER"),
    ("num_dropped", "INTEGER"),
    ("dropped_json", "TEXT"),
    ("upper_bound_rad", "REAL"),
    ("lower_bound_rad", "REAL"),
    ("gap_rad", "REAL"),
    ("focal_px", "REAL"),
    ("upper_bound_px", "REAL"),
    ("lower_bound_px", "REAL"),
    ("gap_px", "REAL"),
    ("initial_upper_bound_rad", "REAL"),
    ("qw", "REAL"), ("qx", "REAL"), ("qy", "REAL"), ("qz", "REAL"),
    ("tx", "REAL"), ("ty", "REAL"), ("tz", "REAL"),
    ("cubes", "INTEGER"),
    ("seconds", "REAL"),
    ("threads", "INTEGER"),
    ("geometry_written", "INTEGER NOT NULL"),
    ("previous_config", "INTEGER"),
    ("previous_num_inliers", "INTEGER"),
    ("input_sha1", "TEXT"),
    ("geometry_sha1", "TEXT"),
    ("settings", "TEXT NOT NULL"),
    ("certinit_version", "TEXT"),
    ("created_at", "TEXT"),
    # The certified pose region (docs/method.md §8) and the decision it supports (docs/database.md).
    ("max_error_px", "REAL"),
    ("region_level_rad", "REAL"),
    ("rotation_extent_deg", "REAL"),
    ("translation_extent_deg", "REAL"),
    ("region_pinned", "INTEGER"),
    ("ambiguous", "INTEGER"),
    ("witness_cost_rad", "REAL"),
    ("wqw", "REAL"), ("wqx", "REAL"), ("wqy", "REAL"), ("wqz", "REAL"),
    ("wtx", "REAL"), ("wty", "REAL"), ("wtz", "REAL"),
    # The pose the row holds after certinit (docs/database.md, "The written pose"; certinit/written_pose.py).
    ("written_pose", "TEXT"),
    ("geometry_certified", "INTEGER"),
    ("written_max_error_rad", "REAL"),
    ("written_cost", "REAL"),
    ("written_rms_residual_rad", "REAL"),
    ("lsq_residual", "TEXT"),
    ("lsq_scale_rad", "REAL"),
    ("lsq_dof", "REAL"),
    ("rqw", "REAL"), ("rqx", "REAL"), ("rqy", "REAL"), ("rqz", "REAL"),
    ("rtx", "REAL"), ("rty", "REAL"), ("rtz", "REAL"),
    ("refined_max_error_rad", "REAL"),
    ("refined_cost", "REAL"),
    ("refined_rms_residual_rad", "REAL"),
    ("colmap_max_error_rad", "REAL"),
    ("colmap_cost", "REAL"),
    ("colmap_rms_residual_rad", "REAL"),
    ("colmap_rotation_from_linf_deg", "REAL"),
    ("colmap_translation_from_linf_deg", "REAL"),
    # The extent stage (docs/method.md §8.6): how far poses of error ≤ L were found, beside the proven bounds.
    ("rotation_extent_achieved_deg", "REAL"),
    ("translation_extent_achieved_deg", "REAL"),
    ("rotation_extent_capped", "INTEGER"),
    ("translation_extent_capped", "INTEGER"),
    ("extents_complete", "INTEGER"),
    # UB − LB met the gap tolerance (OPTIMAL always; AMBIGUOUS unless the search stopped at its witness).
    ("gap_reached", "INTEGER"),
    # The outlier search (certify --max-outliers, docs/method.md §10): the largest set some pose fits within τ.
    ("outlier_status", "TEXT"),
    ("max_outliers", "INTEGER"),
    ("outliers", "INTEGER"),
    ("kept", "INTEGER"),
    ("max_inliers_bound", "INTEGER"),
    ("removed_json", "TEXT"),
    ("outlier_seconds", "REAL"),
    ("oqw", "REAL"), ("oqx", "REAL"), ("oqy", "REAL"), ("oqz", "REAL"),
    ("otx", "REAL"), ("oty", "REAL"), ("otz", "REAL"),
    ("kept_status", "TEXT"),
    ("kept_upper_bound_px", "REAL"),
    ("kept_lower_bound_px", "REAL"),
)
CERT_COLUMN_NAMES = tuple(c for c, _ in CERT_COLUMNS)


#: TwoViewGeometryConfiguration.CALIBRATED
CALIBRATED = 2

#: camera models whose calibration matrix maps normalised image coordinates to
#: pixels exactly (no distortion), so F = K2^-T E K1^-1 is meaningful.
PINHOLE_MODELS = frozenset({"SIMPLE_PINHOLE", "PINHOLE"})
#: perspective distortion models that are pinhole-like when every distortion
#: coefficient is exactly zero (index of the first distortion parameter).
ZERO_DISTORTION_MODELS = {"SIMPLE_RADIAL": 3, "RADIAL": 3, "OPENCV": 4, "FULL_OPENCV": 4}


# --------------------------------------------------------------------------------------
# encoding
# --------------------------------------------------------------------------------------
def is_pinhole_like(camera) -> bool:
    name = camera.model_name
    if name in PINHOLE_MODELS:
        return True
    k = ZERO_DISTORTION_MODELS.get(name)
    return k is not None and bool(np.all(np.asarray(camera.params)[k:] == 0.0))


def skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def essential_from_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """E = [t]x R (COLMAP's convention: x2^T E x1 = 0 for x2 = R x1 + t)."""
    return skew(np.asarray(t, float)) @ np.asarray(R, float)


def fundamental_from_essential(E: np.ndarray, camera1, camera2) -> Optional[np.ndarray]:
    """F = K2^-T E K1^-1 when both cameras are pinhole-like, else None."""
    if not (is_pinhole_like(camera1) and is_pinhole_like(camera2)):
        return None
    K1 = np.asarray(camera1.calibration_matrix(), float)
    K2 = np.asarray(camera2.calibration_matrix(), float)
    return np.linalg.inv(K2).T @ E @ np.linalg.inv(K1)


def _blob_f64(a: Optional[np.ndarray]) -> Optional[bytes]:
    if a is None:
        return None
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


@dataclass
class GeometryRow:
    """A two_view_geometries row in COLMAP's blob format (stored order)."""

    rows: int
    cols: int
    data: bytes
    config: int
    F: Optional[bytes]
    E: Optional[bytes]
    H: Optional[bytes]
    qvec: Optional[bytes]
    tvec: Optional[bytes]
    camera1: Optional[bytes] = None
    camera2: Optional[bytes] = None

    def values(self) -> Tuple[Any, ...]:
        return (self.rows, self.cols, self.data, self.config, self.F, self.E, self.H, self.qvec,
                self.tvec, self.camera1, self.camera2)


DEGENERATE = 1


@dataclass(frozen=True)
class ConfigUpdate:
    """A geometry write that changes only the row's ``config`` (``certify --demote``: COLMAP's row as it was, its
    config DEGENERATE); backed up and restored like any written geometry."""

    config: int

    def columns(self) -> Dict[str, Any]:
        return {"config": self.config}


def encode_geometry(matches: np.ndarray, R: np.ndarray, t: np.ndarray, camera1, camera2) -> GeometryRow:
    """CALIBRATED geometry for pose ``x2 = R x1 + t`` (``|t| = 1``) and inlier matches."""
    m = np.ascontiguousarray(np.asarray(matches).reshape(-1, 2), dtype="<u4")
    E = essential_from_pose(R, t)
    F = fundamental_from_essential(E, camera1, camera2)
    return GeometryRow(rows=int(m.shape[0]), cols=2, data=m.tobytes(), config=CALIBRATED,
                       F=_blob_f64(F), E=_blob_f64(E), H=None,
                       qvec=_blob_f64(quat_wxyz_from_matrix(R)), tvec=_blob_f64(np.asarray(t, float)))


def row_sha1(values: Sequence[Any]) -> str:
    """Type-exact hash of a row's column values (NULL, int, float, text, blob differ)."""
    h = hashlib.sha1()
    for v in values:
        if v is None:
            h.update(b"N")
        elif isinstance(v, bool) or isinstance(v, int):
            h.update(b"I" + str(int(v)).encode() + b";")
        elif isinstance(v, float):
            h.update(b"R" + struct.pack("<d", v))
        elif isinstance(v, str):
            b = v.encode("utf-8")
            h.update(b"T" + str(len(b)).encode() + b":" + b)
        else:
            b = bytes(v)
            h.update(b"B" + str(len(b)).encode() + b":" + b)
    return h.hexdigest()


# --------------------------------------------------------------------------------------
# connections
# --------------------------------------------------------------------------------------
def connect(path: str, *, readonly: bool = False, timeout_s: float = 5.0) -> sqlite3.Connection:
    """A stdlib sqlite3 connection in autocommit mode (transactions are explicit). ``readonly``: one that
    leaves no ``-wal``/``-shm`` behind (:func:`certinit.colmap.access.connect_read`).

    Never call this while a ``pycolmap.Database`` is open on the same file."""
    if readonly:
        return connect_read(path, timeout_s=timeout_s)
    uri = file_uri(path, "mode=rw")
    try:
        con = sqlite3.connect(uri, uri=True, timeout=timeout_s, isolation_level=None)
    except sqlite3.Error as e:
        raise DatabaseError(f"{path}: cannot open database ({e})") from None
    return con


def table_exists(con: sqlite3.Connection, name: str) -> bool:
    return con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name=?", (name,)).fetchone() is not None


def _create_tables(con: sqlite3.Connection) -> None:
    cols = ", ".join(f"{n} {t}" for n, t in CERT_COLUMNS)
    con.execute(f"CREATE TABLE IF NOT EXISTS {CERT_TABLE} ({cols})")
    # A table made by an earlier certinit gains the columns added since (NULL for its old rows).
    have = {r[1] for r in con.execute(f"PRAGMA table_info({CERT_TABLE})")}
    for name, sql_type in CERT_COLUMNS:
        if name not in have:
            con.execute(f"ALTER TABLE {CERT_TABLE} ADD COLUMN {name} {sql_type.replace('NOT NULL', '')}")
    # Backup columns are declared WITHOUT a type: SQLite then applies no type
    # affinity and keeps every value (NULL/INTEGER/REAL/TEXT/BLOB) exactly as copied.
    tvg_cols = [r[1] for r in con.execute("PRAGMA table_info(two_view_geometries)")]
    data_cols = ", ".join(f'"{c}"' for c in tvg_cols if c != "pair_id")
    con.execute(f"CREATE TABLE IF NOT EXISTS {BACKUP_TABLE} (pair_id INTEGER PRIMARY KEY NOT NULL, "
                f"{data_cols}, certinit_row_sha1 TEXT, certinit_backed_up_at TEXT)")


def _tvg_columns(con: sqlite3.Connection) -> List[str]:
    return [r[1] for r in con.execute("PRAGMA table_info(two_view_geometries)")]


# --------------------------------------------------------------------------------------
# reading state
# --------------------------------------------------------------------------------------
def read_state(path: str) -> Tuple[Dict[int, Dict[str, Any]], Dict[int, str]]:
    """(certificates by pair id, sha1 of every current two_view_geometries row)."""
    con = connect(path, readonly=True)
    try:
        certs: Dict[int, Dict[str, Any]] = {}
        if table_exists(con, CERT_TABLE):
            con.row_factory = sqlite3.Row
            for r in con.execute(f"SELECT * FROM {CERT_TABLE}"):
                certs[int(r["pair_id"])] = dict(r)
            con.row_factory = None
        cols = _tvg_columns(con)
        qcols = ", ".join(f'"{c}"' for c in cols)
        hashes = {int(r[0]): row_sha1(r[1:]) for r in
                  con.execute(f"SELECT {qcols} FROM two_view_geometries")}
    except sqlite3.OperationalError as e:
        if is_locked_error(e):
            raise DatabaseLockedError(f"{path}: database is locked by another process") from None
        raise DatabaseError(f"{path}: {e}") from None
    finally:
        con.close()
    return certs, hashes


def current_certificates(path: str) -> Dict[int, Dict[str, Any]]:
    """Stored certificates with an engine result whose pose is still the database's current geometry (pair id ->
    row): a row that COLMAP (or someone) rewrote since certinit wrote it has a stale certificate."""
    certs, hashes = read_state(path)
    out = {}
    for pid, c in certs.items():
        if CertificateStatus.of(c.get("status")) is None or c.get("qw") is None:
            continue
        if (c.get("geometry_written") or c.get("geometry_certified")) and hashes.get(pid) != c.get("geometry_sha1"):
            continue  # COLMAP (or someone) rewrote the row since: the stored certificate is stale
        out[pid] = c
    return out


def backed_up_poses(path: str) -> Dict[int, Optional[Tuple[np.ndarray, np.ndarray]]]:
    """COLMAP's own stored pose of every pair whose current row certinit wrote (pair id -> cam2_from_cam1 (R, t),
    or None when COLMAP's row had none): read from ``certinit_backup``, the row the written one replaced."""
    from ..rotations import matrix_from_quat_wxyz

    con = connect(path, readonly=True)
    out: Dict[int, Optional[Tuple[np.ndarray, np.ndarray]]] = {}
    try:
        if not (table_exists(con, BACKUP_TABLE) and table_exists(con, CERT_TABLE)):
            return out
        rows = con.execute(f"SELECT b.pair_id, b.qvec, b.tvec FROM {BACKUP_TABLE} b JOIN {CERT_TABLE} c "
                           "ON b.pair_id = c.pair_id WHERE c.geometry_written = 1").fetchall()
    finally:
        con.close()
    for pid, qb, tb in rows:
        pose = None
        if isinstance(qb, bytes) and isinstance(tb, bytes) and len(qb) == 32 and len(tb) == 24:
            q = np.frombuffer(qb, "<f8")
            t = np.frombuffer(tb, "<f8").copy()
            if np.isfinite(q).all() and np.isfinite(t).all() and np.linalg.norm(q) > 0 and np.linalg.norm(t) > 0:
                pose = (matrix_from_quat_wxyz([float(v) for v in q]), t)
        out[int(pid)] = pose
    return out


def use_colmaps_own_poses(project: ColmapProject, database: str) -> None:
    """The stored pose a certificate is compared with is COLMAP's own: for a row certinit wrote earlier, the pose of
    the row it replaced (``certinit_backup``), not certinit's. Sets ``TwoViewRecord.stored_pose`` in place."""
    for pid, pose in backed_up_poses(database).items():
        rec = project.geometries.get(pid)
        if rec is not None:
            rec.stored_pose = pose


def backed_up_configs(path: str) -> Dict[int, int]:
    """COLMAP's own ``config`` of every pair whose current row certinit wrote (pair id -> config): read from
    ``certinit_backup``, the row the written one replaced (certinit writes CALIBRATED; COLMAP's may have been
    UNCALIBRATED, PLANAR, ...)."""
    con = connect(path, readonly=True)
    try:
        if not (table_exists(con, BACKUP_TABLE) and table_exists(con, CERT_TABLE)):
            return {}
        rows = con.execute(f"SELECT b.pair_id, b.config FROM {BACKUP_TABLE} b JOIN {CERT_TABLE} c "
                           "ON b.pair_id = c.pair_id WHERE c.geometry_written = 1").fetchall()
    finally:
        con.close()
    return {int(pid): int(cfg) for pid, cfg in rows if isinstance(cfg, int)}


def stored_certificate(database: str, pair_id: int) -> Optional[Dict[str, Any]]:
    """The pair's ``certinit_certificates`` row (read-only), or None."""
    con = connect_read(database)
    try:
        has = con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='certinit_certificates'"
                          ).fetchone()
        if not has:
            return None
        con.row_factory = sqlite3.Row
        r = con.execute("SELECT * FROM certinit_certificates WHERE pair_id = ?", (int(pair_id),)).fetchone()
        return dict(r) if r is not None else None
    finally:
        con.close()


def has_certinit_tables(path: str) -> bool:
    """True if the database has certinit's tables (a backup to restore)."""
    con = connect(path, readonly=True)
    try:
        return bool(con.execute("SELECT count(*) FROM sqlite_master WHERE type='table' AND name IN (?, ?)",
                                (CERT_TABLE, BACKUP_TABLE)).fetchone()[0])
    finally:
        con.close()


def read_certificates(path: str) -> List[Dict[str, Any]]:
    """All rows of ``certinit_certificates`` (empty list if the table does not exist)."""
    check_database(path, for_writing=False)
    return sorted(read_state(path)[0].values(), key=lambda r: r["pair_id"])


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
@dataclass
class PairWrite:
    """What to store for one pair: a certificate row, and optionally a geometry."""

    cert: Dict[str, Any]  # keys: CERT_COLUMN_NAMES (missing ones -> NULL)
    geometry: Optional[Union[GeometryRow, "ConfigUpdate"]] = None


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@contextlib.contextmanager
def write_transaction(path: str, timeout_s: float, what: str) -> Iterator[sqlite3.Connection]:
    """One ``BEGIN IMMEDIATE`` transaction on its own connection: COMMIT when the block ends, ROLLBACK on any
    error. SQLite errors become one line (:func:`certinit.colmap.access.sqlite_error`: locked 3, storage 4, else 2)."""
    con = connect(path, timeout_s=timeout_s)
    try:
        try:
            con.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as e:
            if is_locked_error(e):
                raise DatabaseLockedError(f"{path}: database is locked by another process") from None
            raise DatabaseError(f"{path}: cannot start a write transaction ({e})") from None
        try:
            yield con
            con.execute("COMMIT")
        except BaseException:
            try:
                con.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            raise
    except sqlite3.Error as e:
        # locked → exit 3; disk full / I/O error → exit 4 (SQLite rolled the transaction back: the file holds
        # every earlier commit and nothing of this one); anything else → exit 2
        raise sqlite_error(path, e, what) from None
    finally:
        con.close()


def _unwrite_geometry(con: sqlite3.Connection, pid: int, data_cols: List[str], qdata: str) -> None:
    """A pair that gets no geometry now keeps COLMAP's row: one certinit wrote earlier (still as written, by its
    sha1) is put back from the backup, byte for byte. A row someone else rewrote since is left alone."""
    prev = con.execute(f"SELECT geometry_sha1, geometry_written FROM {CERT_TABLE} WHERE pair_id=?",
                       (pid,)).fetchone()
    if prev is None or not prev[1]:
        return
    backup = con.execute(f"SELECT {qdata} FROM {BACKUP_TABLE} WHERE pair_id=?", (pid,)).fetchone()
    cur = con.execute(f"SELECT {qdata} FROM two_view_geometries WHERE pair_id=?", (pid,)).fetchone()
    if backup is None or cur is None or row_sha1(cur) != prev[0]:
        return
    con.execute(f"UPDATE two_view_geometries SET {', '.join(f'{chr(34)}{c}{chr(34)}=?' for c in data_cols)} "
                "WHERE pair_id=?", (*backup, pid))
    con.execute(f"DELETE FROM {BACKUP_TABLE} WHERE pair_id=?", (pid,))


def write_batch(path: str, writes: Sequence[PairWrite], *, timeout_s: float = 5.0) -> int:
    """Write one batch in a single transaction; returns the number of geometries written.

    All or nothing: any error rolls the whole batch back.  A database locked by
    another process for longer than ``timeout_s`` raises :class:`DatabaseLockedError`.
    """
    if not writes:
        return 0
    n_geo = 0
    ensure_byte_copy(path)  # the first certinit write keeps the file's bytes for restore (certinit/colmap/byte_copy.py)
    with write_transaction(path, timeout_s, "write") as con:
        _create_tables(con)
        tvg_cols = _tvg_columns(con)
        data_cols = [c for c in tvg_cols if c != "pair_id"]
        qdata = ", ".join(f'"{c}"' for c in data_cols)
        now = utc_now()
        for w in writes:
            cert = dict(w.cert)
            pid = int(cert["pair_id"])
            cert.setdefault("created_at", now)
            if w.geometry is not None:
                cur = con.execute(f'SELECT {qdata} FROM two_view_geometries WHERE pair_id=?',
                                  (pid,)).fetchone()
                if cur is None:
                    raise DatabaseError(f"pair {pid} vanished from two_view_geometries during the run")
                cur_sha = row_sha1(cur)
                prev = con.execute(f"SELECT geometry_sha1, geometry_written FROM {CERT_TABLE} "
                                   "WHERE pair_id=?", (pid,)).fetchone()
                has_backup = con.execute(f"SELECT 1 FROM {BACKUP_TABLE} WHERE pair_id=?",
                                         (pid,)).fetchone() is not None
                ours = prev is not None and prev[1] and prev[0] == cur_sha
                if not has_backup or not ours:
                    # first overwrite, or someone (e.g. COLMAP) rewrote the row since: keep it
                    con.execute(f"INSERT OR REPLACE INTO {BACKUP_TABLE} (pair_id, {qdata}, "
                                f"certinit_row_sha1, certinit_backed_up_at) VALUES "
                                f"(?, {', '.join('?' * len(data_cols))}, ?, ?)",
                                (pid, *cur, cur_sha, now))
                g = w.geometry
                new = g.columns() if isinstance(g, ConfigUpdate) else dict(zip(
                    ("rows", "cols", "data", "config", "F", "E", "H", "qvec", "tvec", "camera1", "camera2"),
                    g.values()))
                sets = [c for c in data_cols if c in new]
                cur_map = dict(zip(data_cols, cur))
                res = con.execute(
                    f"UPDATE two_view_geometries SET {', '.join(f'{chr(34)}{c}{chr(34)}=?' for c in sets)} "
                    "WHERE pair_id=?", (*[new[c] for c in sets], pid))
                if res.rowcount != 1:
                    raise DatabaseError(f"pair {pid}: update of two_view_geometries failed")
                after = {**cur_map, **{c: new[c] for c in sets}}
                cert["geometry_sha1"] = row_sha1([after[c] for c in data_cols])
                cert["geometry_written"] = 1
                n_geo += 1
            else:
                cert.setdefault("geometry_written", 0)
                _unwrite_geometry(con, pid, data_cols, qdata)
                if cert.get("geometry_certified"):
                    # the row kept as stored is what the certificate vouches for: its hash tells it stale later
                    kept = con.execute(f"SELECT {qdata} FROM two_view_geometries WHERE pair_id=?", (pid,)).fetchone()
                    cert["geometry_sha1"] = None if kept is None else row_sha1(kept)
            names = [c for c in CERT_COLUMN_NAMES if c in cert]
            con.execute(f"INSERT OR REPLACE INTO {CERT_TABLE} ({', '.join(names)}) VALUES "
                        f"({', '.join('?' * len(names))})", [cert[c] for c in names])
    return n_geo


def store_as_degenerate(path: str, pair_ids: Sequence[int]) -> None:
    """Set the ``two_view_geometries`` config of ``pair_ids`` to DEGENERATE in one transaction, nothing else: on a
    temporary copy that COLMAP's mappers then read (``reconstruct --drop inconsistent``; no backup, no
    certificate rows). Never call this while a ``pycolmap.Database`` is open on the file."""
    con = sqlite3.connect(path)
    try:
        with con:
            con.executemany("UPDATE two_view_geometries SET config = ? WHERE pair_id = ?",
                            [(DEGENERATE, pid) for pid in pair_ids])
    finally:
        con.close()


@dataclass
class RestoreResult:
    """What :func:`restore` did."""

    rows: int  #: two_view_geometries rows put back from ``certinit_backup``
    tables_dropped: Tuple[str, ...]  #: certinit tables dropped
    audit_kept: bool  #: ``keep_audit`` and the database has a ``certinit_audit`` table (kept)
    bytes_restored: bool  #: the byte copy replaced the file: byte for byte as before certinit's first write
    byte_copy: Optional[str] = None  #: the byte copy left beside the database (not put back), if any

    @property
    def nothing_done(self) -> bool:
        return not (self.rows or self.tables_dropped or self.bytes_restored)


def restore(path: str, *, timeout_s: float = 5.0, keep_audit: bool = False) -> RestoreResult:
    """Put every backed-up two_view_geometries row back byte for byte and drop the
    certinit tables (``certinit_backup``, ``certinit_certificates`` and, unless ``keep_audit``,
    ``certinit_audit``), in one transaction.  Then, if nothing but certinit changed the database, the byte
    copy taken before the first write replaces the file (:mod:`certinit.colmap.byte_copy`): byte-identical.
    Returns a :class:`RestoreResult` (rows restored, tables dropped, whether the bytes came back)."""
    check_database(path, for_writing=True)
    dropped: List[str] = []
    with write_transaction(path, timeout_s, "restore") as con:
        n = 0
        if table_exists(con, BACKUP_TABLE):
            tvg_cols = _tvg_columns(con)
            bk_cols = {r[1] for r in con.execute(f"PRAGMA table_info({BACKUP_TABLE})")}
            data_cols = [c for c in tvg_cols if c != "pair_id"]
            missing = [c for c in data_cols if c not in bk_cols]
            if missing:
                raise DatabaseError(f"{path}: {BACKUP_TABLE} lacks column(s) {', '.join(missing)}; "
                                    "two_view_geometries changed schema since the backup")
            qdata = ", ".join(f'"{c}"' for c in data_cols)
            rows = con.execute(f"SELECT pair_id, {qdata} FROM {BACKUP_TABLE}").fetchall()
            for r in rows:
                pid, vals = r[0], r[1:]
                res = con.execute(
                    f"UPDATE two_view_geometries SET {', '.join(f'{chr(34)}{c}{chr(34)}=?' for c in data_cols)} "
                    "WHERE pair_id=?", (*vals, pid))
                if res.rowcount == 0:
                    con.execute(f"INSERT INTO two_view_geometries (pair_id, {qdata}) VALUES "
                                f"(?, {', '.join('?' * len(data_cols))})", (pid, *vals))
                n += 1
            con.execute(f"DROP TABLE {BACKUP_TABLE}")
            dropped.append(BACKUP_TABLE)
        if table_exists(con, CERT_TABLE):
            con.execute(f"DROP TABLE {CERT_TABLE}")
            dropped.append(CERT_TABLE)
        if not keep_audit and table_exists(con, AUDIT_TABLE):
            con.execute(f"DROP TABLE {AUDIT_TABLE}")
            dropped.append(AUDIT_TABLE)
        audit_kept = table_exists(con, AUDIT_TABLE)
    restored_bytes = not audit_kept and restore_bytes(path)
    if restored_bytes:
        logger.debug("%s: byte copy put back, the file is as before certinit's first write", path)
    left = copy_path(path)
    return RestoreResult(rows=n, tables_dropped=tuple(dropped), audit_kept=audit_kept, bytes_restored=restored_bytes,
                         byte_copy=left if os.path.exists(left) else None)


def settings_json(settings: Dict[str, Any]) -> str:
    return json.dumps(settings, sort_keys=True, separators=(",", ":"))
