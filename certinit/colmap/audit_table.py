"""The ``certinit_audit`` table: audit results stored beside the certificates (docs/database.md).

One row per audited item, keyed by ``(kind, item_id)``: ``kind = 'pair'`` with ``item_id`` = COLMAP's pair id
(stored order ``image_id1 < image_id2``), or ``kind = 'image'`` with ``item_id`` = the image id. Re-auditing an
item replaces its row. COLMAP's own tables are never touched.

Writes go through :func:`certinit.colmap.writer.write_transaction` (one ``BEGIN IMMEDIATE`` … ``COMMIT`` per
batch on Python's ``sqlite3``, ``ROLLBACK`` on any error) and happen only while no ``pycolmap.Database`` is open on
the file in this process (pycolmap bundles its own SQLite; see ``pycolmap-4.2-notes.md`` §2).
"""

from __future__ import annotations

import sqlite3
from typing import Any, Dict, List, Sequence, Tuple

from . import writer as dbw
from .byte_copy import ensure_byte_copy
from .reader import DatabaseError, DatabaseLockedError, check_database
from .access import is_locked_error

AUDIT_TABLE = dbw.AUDIT_TABLE

#: (name, SQL type) of every column; units in docs/database.md.
AUDIT_COLUMNS: Tuple[Tuple[str, str], ...] = (
    ("kind", "TEXT NOT NULL"),
    ("item_id", "INTEGER NOT NULL"),
    ("image_id1", "INTEGER"),
    ("image_id2", "INTEGER"),
    ("image_name1", "TEXT"),
    ("image_name2", "TEXT"),
    ("model_path", "TEXT"),
    ("status", "TEXT NOT NULL"),
    ("reason", "TEXT"),
    ("num_used", "INTEGER"),
    ("num_dropped", "INTEGER"),
    ("model_error_rad", "REAL"),
    ("lower_bound_rad", "REAL"),
    ("upper_bound_rad", "REAL"),
    ("gap_rad", "REAL"),
    ("excess_rad", "REAL"),
    ("ratio", "REAL"),
    ("focal_px", "REAL"),
    ("model_error_px", "REAL"),
    ("lower_bound_px", "REAL"),
    ("upper_bound_px", "REAL"),
    ("excess_px", "REAL"),
    ("rotation_best_rad", "REAL"),
    ("region_threshold_rad", "REAL"),
    ("rotation_in_region", "INTEGER"),
    ("rotation_to_optimum_deg", "REAL"),
    ("translation_to_optimum_deg", "REAL"),
    ("centre_to_optimum", "REAL"),
    ("num_survivors", "INTEGER"),
    ("in_survivor_cube", "INTEGER"),
    ("opt_qw", "REAL"), ("opt_qx", "REAL"), ("opt_qy", "REAL"), ("opt_qz", "REAL"),
    ("opt_tx", "REAL"), ("opt_ty", "REAL"), ("opt_tz", "REAL"),
    ("cubes", "INTEGER"),
    ("seconds", "REAL"),
    ("settings", "TEXT NOT NULL"),
    ("certinit_version", "TEXT"),
    ("created_at", "TEXT"),
    # issue 29: certify's verdict beside the audit's, and the match that sets a pair's model error
    ("certificate_status", "TEXT"),
    ("certify_max_error_px", "REAL"),
    ("worst_match_index", "INTEGER"),
    ("worst_keypoint1", "INTEGER"),
    ("worst_keypoint2", "INTEGER"),
    ("worst_error_rad", "REAL"),
    ("next_worst_error_rad", "REAL"),
    ("worst_error_px", "REAL"),
    ("next_worst_error_px", "REAL"),
)
AUDIT_COLUMN_NAMES = tuple(c for c, _ in AUDIT_COLUMNS)


def _create_table(con: sqlite3.Connection) -> None:
    cols = ", ".join(f"{n} {t}" for n, t in AUDIT_COLUMNS)
    con.execute(f"CREATE TABLE IF NOT EXISTS {AUDIT_TABLE} ({cols}, PRIMARY KEY (kind, item_id))")
    # A table made by an earlier certinit gains the columns added since (NULL for its old rows).
    have = {r[1] for r in con.execute(f"PRAGMA table_info({AUDIT_TABLE})")}
    for name, sql_type in AUDIT_COLUMNS:
        if name not in have:
            con.execute(f"ALTER TABLE {AUDIT_TABLE} ADD COLUMN {name} {sql_type.replace('NOT NULL', '')}")


def write_audit_rows(path: str, rows: Sequence[Dict[str, Any]], *, timeout_s: float = 5.0) -> int:
    """Insert or replace audit rows (dicts keyed by :data:`AUDIT_COLUMN_NAMES`; missing keys are NULL) in one
    transaction: all or nothing. Returns the number of rows written."""
    if not rows:
        return 0
    now = dbw.utc_now()
    ensure_byte_copy(path)  # the first certinit write keeps the file's bytes for restore
    with dbw.write_transaction(path, timeout_s, "audit write") as con:
        _create_table(con)
        for r in rows:
            r = dict(r)
            r.setdefault("created_at", now)
            unknown = set(r) - set(AUDIT_COLUMN_NAMES)
            if unknown:
                raise ValueError(f"unknown audit column(s): {', '.join(sorted(unknown))}")
            names = [c for c in AUDIT_COLUMN_NAMES if c in r]
            con.execute(f"INSERT OR REPLACE INTO {AUDIT_TABLE} ({', '.join(names)}) VALUES "
                        f"({', '.join('?' * len(names))})", [r[c] for c in names])
    return len(rows)


def read_audit(path: str) -> List[Dict[str, Any]]:
    """Every row of ``certinit_audit`` (pairs first, then images, by id); empty if the table does not exist."""
    check_database(path, for_writing=False)
    con = dbw.connect(path, readonly=True)
    try:
        if not dbw.table_exists(con, AUDIT_TABLE):
            return []
        con.row_factory = sqlite3.Row
        return [dict(r) for r in con.execute(
            f"SELECT * FROM {AUDIT_TABLE} ORDER BY CASE kind WHEN 'pair' THEN 0 ELSE 1 END, item_id")]
    except sqlite3.OperationalError as e:
        if is_locked_error(e):
            raise DatabaseLockedError(f"{path}: database is locked by another process") from None
        raise DatabaseError(f"{path}: {e}") from None
    finally:
        con.close()
