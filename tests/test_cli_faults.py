"""Issue 12: the command line on databases it cannot or may not change — read-only, locked, a disk that fills
during write-back — through the CLI in a subprocess (exit codes, one-line errors, nothing lost, nothing left
beside the file)."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from colmap_helpers import cli, copy_db, file_bytes, table_rows, tables

from make_sample import make_project

FAST = ["--gap-tol", "0.05", "--write", "all", "--no-progress", "--extent-max-cubes", "5000"]


def _certify_in_process(db: Path) -> None:
    """Setup only (the CLI's own path is what the tests then exercise): the library, no interpreter start."""
    from certinit.runner.pair import CertifySettings
    from certinit.runner.project import certify_project
    certify_project(str(db), settings=CertifySettings(gap_tol=0.05, write="all"))


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """(database, ground-truth model dir) of a 4-image project; copy before use."""
    d = tmp_path_factory.mktemp("faults")
    db = Path(make_project(str(d), rigs=2, frames=2, points=60, seed=1, write_gt=True))
    return db, d / "gt"


def _listing(d: Path):
    return sorted(os.listdir(d))


def _one_error_line(r: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code, (r.returncode, r.stderr)
    assert len(err) == 1 and err[0].startswith("certinit: error: "), r.stderr
    for n in needles:
        assert n in err[0], err[0]
    return err[0]


# --------------------------------------------------------------------------------------
# read-only databases
# --------------------------------------------------------------------------------------
def _make_read_only(how: str, src: Path, tmp: Path):
    """(path, undo) of a read-only copy of ``src``: the file immutable (chattr +i) or on a read-only mount."""
    if how == "chattr":
        db = copy_db(src, tmp / "ro" / "database.db")
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(db)]).returncode != 0:
            pytest.skip("chattr +i not permitted here")
        return db, lambda: subprocess.run(["chattr", "-i", str(db)])
    mnt = tmp / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("mount not permitted here")
    db = copy_db(src, mnt / "database.db")
    subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
    return db, lambda: subprocess.run(["umount", "-l", str(mnt)])


@pytest.mark.parametrize("how", ["chattr", "ro_mount"])
def test_read_only_database_one_line_errors_and_reads_work(how, project, tmp_path):
    src, gt = project
    db, undo = _make_read_only(how, src, tmp_path)
    try:
        before, listing = file_bytes(db), _listing(db.parent)
        for args in (["certify", db, *FAST], ["restore", db], ["audit", db, "--model", gt, "--no-progress"],
                     ["reconstruct", db, tmp_path, tmp_path / "out"]):
            _one_error_line(cli(*args), 2, str(db), "read-only")
        r = cli("certify", db, "--dry-run", "-q", *FAST)
        assert r.returncode == 0 and "would write 6 geometries" in r.stderr, r.stderr
        r = cli("audit", db, "--model", gt, "--dry-run", "--no-progress", "--pairs", "none", "--images", "none", "-q")
        assert r.returncode == 0, r.stderr
        r = cli("report", db)
        assert r.returncode == 0 and "no certificates" in r.stderr, r.stderr
        assert file_bytes(db) == before and _listing(db.parent) == listing  # no -wal/-shm left
    finally:
        undo()


# --------------------------------------------------------------------------------------
# locked databases
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("journal", ["wal", "delete"])
def test_locked_database(journal, project, tmp_path):
    db = copy_db(project[0], tmp_path / "database.db")
    con = sqlite3.connect(db)
    con.execute(f"PRAGMA journal_mode={journal}")
    con.close()
    rows = table_rows(db)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sqlite3, sys, time; c = sqlite3.connect(sys.argv[1], isolation_level=None); "
        "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(60)"), str(db)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        for args in (["certify", db, *FAST], ["restore", db]):
            _one_error_line(cli(*args), 3, "locked")
        dry, rep = cli("certify", db, "--dry-run", "-q", *FAST), cli("report", db)
        if journal == "wal":  # readers are not blocked by a WAL writer: the last committed state is read
            assert dry.returncode == 0 and rep.returncode == 0, (dry.stderr, rep.stderr)
        else:
            _one_error_line(dry, 3, "locked")
            _one_error_line(rep, 3, "locked")
    finally:
        holder.kill()
        holder.wait()
    assert table_rows(db) == rows and "certinit_certificates" not in tables(db)


# --------------------------------------------------------------------------------------
# read commands leave the file and its directory exactly as they were
# --------------------------------------------------------------------------------------
def test_read_commands_leave_file_and_directory_as_they_were(project, tmp_path):
    db = copy_db(project[0], tmp_path / "p" / "database.db")
    _certify_in_process(db)
    before, listing = file_bytes(db), _listing(db.parent)
    for args in (["report", db], ["report", db, "--json", "-"], ["certify", db, "--dry-run", "--overwrite", *FAST],
                 ["audit", db, "--model", project[1], "--dry-run", "--pairs", "none", "--images", "none",
                  "--no-progress"]):
        r = cli(*args)
        assert r.returncode == 0, (args, r.stderr)
        assert file_bytes(db) == before and _listing(db.parent) == listing, args


# --------------------------------------------------------------------------------------
# a write that fails in the storage: exit 4, a valid database, every row as before or as committed
# --------------------------------------------------------------------------------------
def _integrity(db: Path) -> str:
    con = sqlite3.connect(db)
    try:
        return con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()


def _check_nothing_lost(db: Path, original_rows) -> int:
    """Every two_view_geometries row is the original or the committed certinit row (with its backup and
    certificate); returns the number of committed certificates."""
    assert _integrity(db) == "ok"
    now = {r[1]: r for r in table_rows(db)}
    orig = {r[1]: r for r in original_rows}
    assert set(now) == set(orig)
    certs = {}
    if "certinit_certificates" in tables(db):
        con = sqlite3.connect(db)
        certs = {r[0]: r[1] for r in con.execute("SELECT pair_id, geometry_written FROM certinit_certificates")}
        backups = {r[0] for r in con.execute("SELECT pair_id FROM certinit_backup")}
        con.close()
        assert {p for p, w in certs.items() if w} == backups
    for pid, row in now.items():
        assert row == orig[pid] if not certs.get(pid) else row != orig[pid]
    return len(certs)


# A CLI run whose write connection may not grow the file past its size + LIMIT pages (SQLite's max_page_count:
# SQLITE_FULL exactly as a full disk gives it), the command line otherwise unchanged.
PAGE_LIMITED_CLI = textwrap.dedent("""
    import sys
    import certinit.colmap.writer as dbw
    LIMIT = int(sys.argv.pop(1))
    _connect = dbw.connect
    CAP = []
    def connect(path, **kw):
        con = _connect(path, **kw)
        if not kw.get("readonly"):
            if not CAP:  # a disk that fills: the file may grow by LIMIT pages in all, from its size at the first write
                CAP.append(con.execute("PRAGMA page_count").fetchone()[0] + LIMIT)
            con.execute(f"PRAGMA max_page_count = {CAP[0]}")
        return con
    dbw.connect = connect
    from certinit_cli.main import main
    sys.exit(main())
""")


def test_write_fault_page_limit_exit_4_loses_nothing(project, tmp_path):
    db = copy_db(project[0], tmp_path / "database.db")
    original = table_rows(db)
    # limit 3: the certinit tables and the first batches fit, a later batch does not
    r = subprocess.run([sys.executable, "-c", PAGE_LIMITED_CLI, "2", "certify", str(db), *FAST, "-q",
                        "--batch-size", "1", "--workers", "1"], capture_output=True, text=True, timeout=300)
    _one_error_line(r, 4, str(db), "full", "run the same command")
    assert 0 < _check_nothing_lost(db, original) < 6
    r = cli("certify", db, *FAST, "-q")  # the same command continues
    assert r.returncode == 0, r.stderr
    assert _check_nothing_lost(db, original) == 6
    assert cli("restore", db).returncode == 0 and table_rows(db) == original


def test_disk_full_tmpfs_exit_4_loses_nothing(project, tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                      capture_output=True).returncode != 0:
        pytest.skip("mount not permitted here (the page-limit test covers the same path)")
    try:
        db = copy_db(project[0], mnt / "database.db")
        original = table_rows(db)
        st = os.statvfs(mnt)
        free = st.f_bavail * st.f_frsize
        # leave room for the -shm (32 KiB, touched when a connection opens) and a couple of WAL frames
        (mnt / "filler").write_bytes(b"\0" * max(0, free - 40 * 1024))
        # -qq: the warning that no byte copy fits either is expected here
        r = cli("certify", db, *FAST, "-qq", "--batch-size", "1", "--workers", "1")
        _one_error_line(r, 4, str(db), "full")
        (mnt / "filler").unlink()
        _check_nothing_lost(db, original)
        r = cli("certify", db, *FAST, "-q")
        assert r.returncode == 0, r.stderr
        assert _check_nothing_lost(db, original) == 6
    finally:
        subprocess.run(["umount", "-l", str(mnt)])


# --------------------------------------------------------------------------------------
# restore gives the file back byte for byte (the copy kept beside it at the first write)
# --------------------------------------------------------------------------------------
def test_restore_is_byte_identical_unless_colmap_changed_the_database(project, tmp_path):
    db = copy_db(project[0], tmp_path / "a" / "database.db")
    before, listing = file_bytes(db), _listing(db.parent)
    assert cli("certify", db, *FAST, "-q").returncode == 0
    assert (db.parent / "database.db.certinit-before").read_bytes() == before
    _certify_in_process(db)  # a second run keeps the first run's copy
    r = cli("restore", db)
    assert r.returncode == 0, r.stderr
    assert file_bytes(db) == before and _listing(db.parent) == listing
    # COLMAP (here: sqlite3) changed a table of its own after certify: the rows come back, the copy is kept
    db = copy_db(project[0], tmp_path / "b" / "database.db")
    _certify_in_process(db)
    con = sqlite3.connect(db)
    con.execute("UPDATE images SET name = name || '.renamed' WHERE image_id = 1")
    con.commit()
    con.close()
    r = cli("restore", db)
    assert r.returncode == 0 and "the database changed since" in r.stderr, r.stderr
    assert "certinit_certificates" not in tables(db) and (db.parent / "database.db.certinit-before").exists()


# --------------------------------------------------------------------------------------
# kill -9 at a few points: nothing lost, the same command finishes, restore gives the bytes back
# --------------------------------------------------------------------------------------
def _certificates(db: Path) -> int:
    from certinit.colmap.access import connect_read
    try:
        con = connect_read(str(db), timeout_s=0.1)
        try:
            return con.execute("SELECT count(*) FROM certinit_certificates").fetchone()[0]
        finally:
            con.close()
    except (sqlite3.Error, Exception):
        return 0


def test_kill_9_at_a_few_points_loses_nothing(project, tmp_path):
    import signal
    import time

    from colmap_helpers import popen_cli

    db = copy_db(project[0], tmp_path / "database.db")
    before, original = file_bytes(db), table_rows(db)
    copy = db.parent / "database.db.certinit-before"
    # just as the byte copy appears (before or during the first commit), then after 1 and 3 committed pairs
    for reached in (lambda: copy.exists(), lambda: _certificates(db) >= 1, lambda: _certificates(db) >= 3):
        p = popen_cli("certify", db, *FAST, "-q", "--batch-size", "1", "--workers", "1")
        deadline = time.time() + 120
        while p.poll() is None and time.time() < deadline and not reached():
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
        p.communicate()
        _check_nothing_lost(db, original)
    r = cli("certify", db, *FAST, "-q")
    assert r.returncode == 0, r.stderr
    assert _check_nothing_lost(db, original) == 6
    assert cli("restore", db).returncode == 0 and file_bytes(db) == before
    assert sorted(os.listdir(db.parent)) == ["database.db"]
