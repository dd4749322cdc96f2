"""Shared helpers of the COLMAP plugin tests (tests/test_colmap_*.py)."""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from make_sample import make_project  # sample_data/ is on sys.path (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]

#: settings that keep the tests fast and deterministic (no time limit is hit)
# Project mechanics (write-back, resume, restore) are tested on every pair: --write all.
#: extent_max_cubes: the extent stage ends at the same batch on every machine (the default budget can meet the time
#: budget first on a loaded one) and quickly; its own tests use the defaults
FAST = dict(gap_tol=0.05, time_limit_s=60.0, min_inliers=15, write="all", extent_max_cubes=5_000)


def tiny_project(dirpath: Path, *, seed: int = 1, rigs: int = 2, frames: int = 2, points: int = 60) -> Path:
    """A 4-image project (6 verified pairs, SIMPLE_RADIAL + OPENCV cameras)."""
    return Path(make_project(str(dirpath), rigs=rigs, frames=frames, points=points, seed=seed, write_gt=False))


def copy_db(src: Path, dst: Path) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    return dst


def table_rows(db: Path, table: str = "two_view_geometries"):
    """Every row with exact SQLite types (typeof) and values, ordered by pair_id."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
        sel = ", ".join(f'typeof("{c}"), "{c}"' for c in cols)
        return con.execute(f"SELECT {sel} FROM {table} ORDER BY pair_id").fetchall()
    finally:
        con.close()


def tables(db: Path):
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return sorted(r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'"))
    finally:
        con.close()


def db_content(db: Path):
    """Schema and every row of every table (exact types): what 'nothing written' means once
    pycolmap has opened a file (its open() bumps only the SQLite header's change counter)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        schema = con.execute("SELECT type, name, sql FROM sqlite_master ORDER BY name").fetchall()
        names = [r[1] for r in schema if r[0] == "table"]
    finally:
        con.close()
    return schema, {t: table_rows_any(db, t) for t in names}


def table_rows_any(db: Path, table: str):
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")]
        sel = ", ".join(f'typeof("{c}"), "{c}"' for c in cols)
        return con.execute(f"SELECT {sel} FROM {table} ORDER BY rowid").fetchall()
    finally:
        con.close()


def file_bytes(db: Path) -> bytes:
    return Path(db).read_bytes()


def cli(*args, timeout=300, **kw) -> subprocess.CompletedProcess:
    """Run the command line in a subprocess (``python -m certinit_cli.main`` if installed,
    else the source file)."""
    cmd = [sys.executable, "-c", "import sys; from certinit_cli.main import main; sys.exit(main())"]
    try:
        import certinit_cli  # noqa: F401
    except ImportError:
        cmd = [sys.executable, str(ROOT / "cli" / "main.py")]
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          env=env, **kw)


def popen_cli(*args, **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-c", "import sys; from certinit_cli.main import main; sys.exit(main())"]
    try:
        import certinit_cli  # noqa: F401
    except ImportError:
        cmd = [sys.executable, str(ROOT / "cli" / "main.py")]
    return subprocess.Popen(cmd + [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def set_keypoints(db: Path, image_id: int, kp: np.ndarray) -> None:
    """Overwrite an image's keypoints blob with sqlite3 (no pycolmap open meanwhile)."""
    kp = np.ascontiguousarray(kp, dtype="<f4")
    con = sqlite3.connect(db)
    con.execute("UPDATE keypoints SET rows=?, cols=?, data=? WHERE image_id=?",
                (kp.shape[0], kp.shape[1], kp.tobytes(), image_id))
    con.commit()
    con.close()


def get_keypoints(db: Path, image_id: int) -> np.ndarray:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    rows, cols, data = con.execute("SELECT rows, cols, data FROM keypoints WHERE image_id=?", (image_id,)).fetchone()
    con.close()
    return np.frombuffer(data, "<f4").reshape(rows, cols).copy()


def set_inliers(db: Path, pair_id: int, m: np.ndarray) -> None:
    m = np.ascontiguousarray(m, dtype="<u4")
    con = sqlite3.connect(db)
    con.execute("UPDATE two_view_geometries SET rows=?, cols=2, data=? WHERE pair_id=?",
                (m.shape[0], m.tobytes(), pair_id))
    con.commit()
    con.close()


def get_inliers(db: Path, pair_id: int) -> np.ndarray:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    rows, data = con.execute("SELECT rows, data FROM two_view_geometries WHERE pair_id=?", (pair_id,)).fetchone()
    con.close()
    return np.frombuffer(data, "<u4").reshape(rows, 2).copy()
