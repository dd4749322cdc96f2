"""How certinit opens a COLMAP database file: reads that leave the file and its directory as they were,
snapshots that pycolmap reads instead of the user's file, and the mapping of SQLite errors to exit codes.

Why: pycolmap's ``Database.open`` switches the file to WAL (persistent), bumps the header's change counter and
cannot open a read-only file at all; a Python ``sqlite3`` connection with ``mode=ro`` on a WAL file leaves
``-wal``/``-shm`` files behind (a read-only connection may not delete them). So:

* :func:`connect_read` reads through a normal read-write connection when the file and its directory are
  writable (it writes nothing; the last connection to close removes ``-wal``/``-shm``), and with
  ``immutable=1`` when they are not (nobody can change a read-only file, so no locking is needed, and nothing is
  created beside it);
* :func:`pycolmap_snapshot` copies the tables pycolmap needs into a temporary database, so pycolmap never opens
  the user's file for reading (``certify``, ``certify --dry-run``, ``audit``, the initial-pair chooser).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import tempfile
from typing import Dict, Iterable, Iterator, Optional
from urllib.parse import quote

from ..errors import DatabaseError, DatabaseLockedError, DatabaseWriteError

#: COLMAP tables pycolmap reads for certinit (the others are copied as empty tables: pycolmap creates any
#: missing table on open, and descriptors or raw matches can be most of a real database's size).
SNAPSHOT_TABLES = ("cameras", "images", "rigs", "rig_sensors", "frames", "frame_data", "pose_priors", "keypoints",
                   "two_view_geometries")


def file_uri(path: str, query: str) -> str:
    """The SQLite URI of a file with its query (``mode=rw``, ``mode=ro``, ``immutable=1``)."""
    return "file:" + quote(os.path.abspath(path)) + "?" + query


def is_writable(path: str) -> bool:
    """The file can be changed in place, and SQLite can create its journal (``-wal``/``-journal``) beside it."""
    d = os.path.dirname(os.path.abspath(path))
    return os.access(path, os.W_OK) and os.access(d, os.W_OK | os.X_OK)


def has_live_journal(path: str) -> bool:
    """A non-empty ``-wal`` or ``-journal`` beside the file: committed or hot data that ``immutable=1`` would
    not see."""
    for suffix in ("-wal", "-journal"):
        try:
            if os.path.getsize(path + suffix) > 0:
                return True
        except OSError:
            pass
    return False


def read_uri(path: str) -> str:
    """The SQLite URI :func:`connect_read` opens (see the module docstring)."""
    if is_writable(path):
        return file_uri(path, "mode=rw")
    if has_live_journal(path):
        return file_uri(path, "mode=ro")
    return file_uri(path, "immutable=1")


def connect_read(path: str, *, timeout_s: float = 5.0) -> sqlite3.Connection:
    """A connection that only reads (autocommit) and leaves no ``-wal``/``-shm`` behind that was not there.

    Never call this while a ``pycolmap.Database`` is open on the same file in this process."""
    try:
        return sqlite3.connect(read_uri(path), uri=True, timeout=timeout_s, isolation_level=None)
    except sqlite3.Error as e:
        raise DatabaseError(f"{path}: cannot open database ({e})") from None


def is_locked_error(e: BaseException) -> bool:
    s = str(e).lower()
    return "locked" in s or "busy" in s


def is_write_fault(e: BaseException) -> bool:
    """SQLITE_FULL, SQLITE_IOERR and friends: the storage failed, not the input."""
    s = str(e).lower()
    return any(k in s for k in ("disk is full", "disk i/o error", "database or disk is full", "no space",
                                "out of memory"))


def sqlite_error(path: str, e: BaseException, what: str) -> Exception:
    """The one-line certinit error for an SQLite error while ``what`` (locked → 3, storage fault → 4, else 2)."""
    if is_locked_error(e):
        return DatabaseLockedError(f"{path}: database is locked by another process")
    if is_write_fault(e):
        return DatabaseWriteError(f"{path}: {what} failed ({e}); the transaction was rolled back, earlier "
                                  "batches are kept; fix the storage and run the same command to continue")
    if "readonly" in str(e).lower() or "read-only" in str(e).lower():
        return DatabaseError(f"{path}: database is read-only")
    return DatabaseError(f"{path}: {what} failed ({e})")


def _camera_param_counts() -> Dict[int, int]:
    """COLMAP camera model id → number of parameters (pycolmap's own models)."""
    import pycolmap
    out = {}
    for m in pycolmap.CameraModelId.__members__.values():
        if int(m.value) >= 0:
            out[int(m.value)] = len(pycolmap.Camera.create_from_model_id(0, m, 1.0, 1, 1).params)
    return out


def check_blobs(con: sqlite3.Connection, path: str, *, raw_matches: bool = False) -> None:
    """Raise a one-line :class:`DatabaseError` naming the row when a blob pycolmap would read does not have the
    size its row declares, or a camera has an unknown model: pycolmap would fail with a C++ check (a traceback)
    or, for the camera model, silently mis-read it."""
    def fail(what: str, got: int, want: str) -> None:
        raise DatabaseError(f"{path}: {what}: {got} byte(s) stored, {want}; the database is corrupt")

    counts = _camera_param_counts()
    for cid, model, params in con.execute("SELECT camera_id, model, length(params) FROM cameras"):
        if model not in counts:
            raise DatabaseError(f"{path}: camera {cid}: unknown camera model id {model!r}")
        if (params or 0) != 8 * counts[model]:
            fail(f"camera {cid} params", params or 0, f"{counts[model]} float64 expected")
    for iid, name, rows, cols, n in con.execute(
            "SELECT k.image_id, i.name, k.rows, k.cols, length(k.data) FROM keypoints k "
            "LEFT JOIN images i ON i.image_id = k.image_id WHERE ifnull(length(k.data), 0) != k.rows * k.cols * 4 "
            "OR (k.rows > 0 AND k.cols NOT IN (2, 4, 6))"):
        fail(f"keypoints of image {iid} ({name})", n or 0, f"rows × cols × 4 = {rows} × {cols} × 4 expected "
             "(cols 2, 4 or 6)")
    geometry_checks = [("data", "rows * cols * 4"), ("F", "72"), ("E", "72"), ("H", "72"), ("qvec", "32"),
                       ("tvec", "24")]
    for col, size in geometry_checks:
        cond = (f"ifnull(length(data), 0) != {size} OR (rows > 0 AND cols != 2)" if col == "data"
                else f'"{col}" IS NOT NULL AND length("{col}") != {size}')
        row = con.execute(f'SELECT pair_id, length("{col}"), rows, cols FROM two_view_geometries WHERE {cond} '
                          "LIMIT 1").fetchone()
        if row is not None:
            pid = int(row[0])
            pair = f"pair {pid // 2147483647} {pid % 2147483647}"
            fail(f"two_view_geometries {col} of {pair}", row[1] or 0,
                 f"{row[2]} × 2 uint32 expected" if col == "data" else f"{size} expected")
    if raw_matches:
        row = con.execute("SELECT pair_id, length(data), rows FROM matches WHERE ifnull(length(data), 0) != "
                          "rows * cols * 4 OR (rows > 0 AND cols != 2) LIMIT 1").fetchone()
        if row is not None:
            fail(f"matches of pair {row[0] // 2147483647} {row[0] % 2147483647}", row[1] or 0,
                 f"{row[2]} × 2 uint32 expected")


@contextlib.contextmanager
def pycolmap_snapshot(path: str, *, extra_tables: Iterable[str] = (), lock_timeout_s: float = 5.0,
                      tmp_dir: Optional[str] = None) -> Iterator[str]:
    """A temporary COLMAP database with the schema of ``path`` and the rows of :data:`SNAPSHOT_TABLES` (and
    ``extra_tables``), read in one read transaction; removed on exit. pycolmap opens this copy, never the
    user's file (the module docstring says why)."""
    d = tempfile.mkdtemp(prefix="certinit-snap-", dir=tmp_dir)
    snap = os.path.join(d, "database.db")
    try:
        src = connect_read(path, timeout_s=lock_timeout_s)
        try:
            try:
                src.execute("BEGIN")  # one consistent state of every table
                check_blobs(src, path, raw_matches="matches" in set(extra_tables))
                schema = src.execute("SELECT name, sql FROM sqlite_master WHERE type='table' AND sql IS NOT NULL "
                                     "AND name NOT LIKE 'sqlite_%' AND name NOT LIKE 'certinit_%'").fetchall()
                version = src.execute("PRAGMA user_version").fetchone()[0]
                dst = sqlite3.connect(snap, isolation_level=None)
                try:
                    for _name, sql in schema:
                        dst.execute(sql)
                    dst.execute(f"PRAGMA user_version = {int(version)}")
                finally:
                    dst.close()
                src.execute("ATTACH DATABASE ? AS snap", (snap,))
                wanted = set(SNAPSHOT_TABLES) | set(extra_tables)
                for name, _sql in schema:
                    if name in wanted:
                        src.execute(f'INSERT INTO snap."{name}" SELECT * FROM main."{name}"')
                src.execute("COMMIT")
                src.execute("DETACH DATABASE snap")
            except sqlite3.Error as e:
                if is_write_fault(e):  # the temporary directory is full, not the user's database
                    raise DatabaseWriteError(f"{path}: cannot make a temporary copy for reading in {d} "
                                             f"({e})") from None
                raise sqlite_error(path, e, "reading") from None
        finally:
            src.close()
        yield snap
    finally:
        shutil.rmtree(d, ignore_errors=True)
