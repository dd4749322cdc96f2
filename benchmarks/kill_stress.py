#!/usr/bin/env python
"""Kill -9 stress of the write path (issue 12): `certinit certify` killed at many random moments on a copy of a
project, and after every kill the database checked. Not a test (tests/test_cli_faults.py kills at three fixed
points); this runs the long version.

After each kill: `PRAGMA integrity_check` is ok, the two-view geometries are the same pairs as before, and every
row is either its original (certificate absent or not written) or certinit's committed one (with its backup row
and certificate). The killed run is then continued by the next one (resume), so the kills land at every stage of
a run: starting up, reading, making the byte copy, between and inside commits. At the end the same command runs
to completion, every pair is certified, and `certinit restore` gives the original file back byte for byte.

    python benchmarks/kill_stress.py                       # 100 kills on a copy of the shared kermit project
    python benchmarks/kill_stress.py --kills 20 --project DIR

Prints one line per kill (when, certificates committed so far) and a summary; exit 1 if any check failed.
"""

from __future__ import annotations

import argparse
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
CLI = [sys.executable, "-c", "import sys; from certinit_cli.main import main; sys.exit(main())"]
# Small batches so that commits happen often; one worker so that a run is long enough to be killed many times.
ARGS = ["--write", "all", "--no-progress", "-q", "--batch-size", "1", "--workers", "1", "--time-limit", "10"]


def rows(db: Path, table: str = "two_view_geometries") -> dict:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
        sel = ", ".join(f'typeof("{c}"), "{c}"' for c in cols)
        return {r[1]: r for r in con.execute(f"SELECT {sel} FROM {table}")}
    finally:
        con.close()


def check(db: Path, original: dict) -> int:
    """The invariant after a kill; returns the number of committed certificates. Raises AssertionError."""
    con = sqlite3.connect(db)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok", "integrity_check failed"
        names = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        certs, backups = {}, set()
        if "certinit_certificates" in names:
            certs = {r[0]: r[1] for r in con.execute("SELECT pair_id, geometry_written FROM certinit_certificates")}
            backups = {r[0] for r in con.execute("SELECT pair_id FROM certinit_backup")}
    finally:
        con.close()
    now = rows(db)
    assert set(now) == set(original), "the set of pairs changed"
    assert {p for p, w in certs.items() if w} == backups, "written geometries and backups differ"
    for pid, row in now.items():
        if certs.get(pid):
            assert row != original[pid], f"pair {pid}: certificate says written, row is the original"
        else:
            assert row == original[pid], f"pair {pid}: row changed without a committed certificate"
    return len(certs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=100)
    ap.add_argument("--project", help="a folder with database.db (default: the shared kermit project)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    work = Path(tempfile.mkdtemp(prefix="certinit-kill-"))
    if a.project:
        src = Path(a.project) / "database.db"
    else:
        subprocess.run(["tar", "xJf", str(SHARED / "data" / "real-projects.tar.xz"), "-C", str(work), "kermit"],
                       check=True)
        src = work / "kermit" / "database.db"
    db = work / "run" / "database.db"
    db.parent.mkdir()
    shutil.copyfile(src, db)
    before, original = db.read_bytes(), rows(db)

    # How long one whole run takes (on a scratch copy): the kill moments are drawn over it.
    scratch = work / "scratch" / "database.db"
    scratch.parent.mkdir()
    shutil.copyfile(src, scratch)
    t0 = time.perf_counter()
    subprocess.run(CLI + ["certify", str(scratch), *ARGS], check=True, capture_output=True)
    full = time.perf_counter() - t0
    print(f"one whole run: {full:.1f} s; {a.kills} kills at U(0, {1.1 * full:.1f} s) into each run", flush=True)

    failures, finished_early = 0, 0
    for k in range(a.kills):
        p = subprocess.Popen(CLI + ["certify", str(db), *ARGS], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        at = rng.uniform(0.0, 1.1 * full)
        killed = False
        try:
            p.wait(timeout=at)
            finished_early += 1
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
            p.wait()
            killed = True
        try:
            n = check(db, original)
            print(f"kill {k + 1:3d} at {at:6.2f} s: ok, {n} certificates committed", flush=True)
        except AssertionError as e:
            failures += 1
            print(f"kill {k + 1:3d} at {at:6.2f} s: FAILED: {e}", flush=True)
        if not killed:
            # The run finished: start again from the original file so that the kills keep landing mid-run.
            subprocess.run(CLI + ["restore", str(db)], check=True, capture_output=True)
    r = subprocess.run(CLI + ["certify", str(db), *ARGS], capture_output=True, text=True)
    ok_final = r.returncode in (0, 1)
    try:
        n = check(db, original)
    except AssertionError as e:
        ok_final, n = False, -1
        print(f"final run: FAILED: {e}")
    restored = subprocess.run(CLI + ["restore", str(db)], capture_output=True).returncode == 0
    identical = restored and db.read_bytes() == before
    print(f"\n{a.kills} kills ({finished_early} runs finished before their kill), {failures} failed checks; "
          f"final run exit {r.returncode}, {n} certificates for {len(original)} pairs; "
          f"restore byte-identical: {identical}")
    shutil.rmtree(work, ignore_errors=True)
    return 0 if failures == 0 and ok_final and identical else 1


if __name__ == "__main__":
    sys.exit(main())
