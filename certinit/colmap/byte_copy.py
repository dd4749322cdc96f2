"""The byte copy of a database taken before certinit first writes into it, so that ``certinit restore`` can give
the file back byte for byte (docs/database.md, "Restore").

Restoring rows alone gives every table back exactly, but not the file: SQLite keeps the pages of the dropped
certinit tables on its freelist, rows land on other pages, and the header's change counter, schema cookie and
writer version change. So the first write (``certify`` or ``audit``, while the file has no certinit table) first
copies the file to ``<database>.certinit-before``; ``restore`` replaces the file by that copy when, after the
rows are put back, every table's schema and rows equal the copy's (nothing else changed the database since).
"""

from __future__ import annotations

import logging
import os
import shutil
import sqlite3
from itertools import zip_longest

from .access import has_live_journal, connect_read

logger = logging.getLogger("certinit")

SUFFIX = ".certinit-before"


def copy_path(path: str) -> str:
    return os.fspath(path) + SUFFIX


def _has_certinit_tables(con: sqlite3.Connection) -> bool:
    return con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name LIKE 'certinit_%'").fetchone() \
        is not None


def ensure_byte_copy(path: str) -> None:
    """Before the first certinit write: copy the file beside it (atomically, with its times). Not when certinit
    tables already exist (the copy of the first run stays), nor when a non-empty ``-wal``/``-journal`` means
    the file alone is not the database (then restore gives the rows back only)."""
    con = connect_read(path, timeout_s=5.0)
    try:
        if _has_certinit_tables(con):
            return
    finally:
        con.close()
    if has_live_journal(path):
        logger.debug("%s: not keeping a byte copy (the file has a live journal)", path)
        return
    dst = copy_path(path)
    tmp = dst + ".tmp"
    try:
        shutil.copyfile(path, tmp)
        shutil.copystat(path, tmp)
        os.replace(tmp, dst)
    except OSError as e:  # no room for the copy: restore will still give every row back
        logger.warning("%s: no byte copy kept for restore (%s); restore will give the rows back, not the bytes",
                       path, e.strerror or e)
        try:
            os.unlink(tmp)
        except OSError:
            pass


def _same_content(a: str, b: str) -> bool:
    """Every table's schema and rows (exact types, in rowid order) equal."""
    ca, cb = connect_read(a), connect_read(b)
    try:
        q = "SELECT type, name, sql FROM sqlite_master WHERE name NOT LIKE 'sqlite_%' ORDER BY type, name"
        sa, sb = ca.execute(q).fetchall(), cb.execute(q).fetchall()
        if sa != sb:
            return False
        for kind, name, _ in sa:
            if kind != "table":
                continue
            sel = f'SELECT * FROM "{name}" ORDER BY rowid'
            for ra, rb in zip_longest(ca.execute(sel), cb.execute(sel)):
                if ra != rb or (ra is not None and [type(v) for v in ra] != [type(v) for v in rb]):
                    return False
        return True
    finally:
        ca.close()
        cb.close()


def restore_bytes(path: str) -> bool:
    """After the rows were restored: put the byte copy back if nothing else changed the database; True when the
    file is now byte-identical to the one before the first certinit write."""
    src = copy_path(path)
    if not os.path.exists(src):
        return False
    if has_live_journal(path):
        logger.warning("%s: another process has the database open; rows restored, %s kept", path, src)
        return False
    if not _same_content(path, src):
        logger.warning("%s: the database changed since certinit's first write (not only certinit's tables); "
                       "rows restored, the byte copy %s is left as it was", path, src)
        return False
    os.replace(src, path)
    return True
