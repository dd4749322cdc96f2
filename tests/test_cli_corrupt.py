"""Issue 12: corrupt rows of a COLMAP database (blobs shorter or longer than their row says, unknown camera
models) are one-line errors naming the row, exit 2, before anything is written — not pycolmap's C++ check
failures as tracebacks. (Bad keypoint values and match indices past the keypoints are SKIPPED pairs:
tests/test_colmap_project.py.)"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from colmap_helpers import cli, copy_db, file_bytes, tiny_project


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    return tiny_project(tmp_path_factory.mktemp("corrupt"))


def _corrupt(db: Path, kind: str) -> None:
    con = sqlite3.connect(db)
    pid, data = con.execute("SELECT pair_id, data FROM two_view_geometries ORDER BY pair_id LIMIT 1").fetchone()
    if kind == "truncated_keypoints":
        (kp,) = con.execute("SELECT data FROM keypoints WHERE image_id = 1").fetchone()
        con.execute("UPDATE keypoints SET data = ? WHERE image_id = 1", (kp[: len(kp) // 2 + 3],))
    elif kind == "wrong_keypoint_shape":
        con.execute("UPDATE keypoints SET cols = 3, rows = rows * 2 WHERE image_id = 2")
    elif kind == "truncated_inliers":
        con.execute("UPDATE two_view_geometries SET data = ? WHERE pair_id = ?", (data[: len(data) // 2 + 1], pid))
    elif kind == "rows_past_the_blob":
        con.execute("UPDATE two_view_geometries SET rows = rows + 50 WHERE pair_id = ?", (pid,))
    elif kind == "short_qvec":
        con.execute("UPDATE two_view_geometries SET qvec = ? WHERE pair_id = ?", (b"\0" * 24, pid))
    elif kind == "unknown_camera_model":
        con.execute("UPDATE cameras SET model = 99 WHERE camera_id = 1")
    elif kind == "short_camera_params":
        con.execute("UPDATE cameras SET params = substr(params, 1, 16) WHERE camera_id = 1")
    con.commit()
    con.close()


NEEDLE = {"truncated_keypoints": "keypoints of image 1", "wrong_keypoint_shape": "keypoints of image 2",
          "truncated_inliers": "two_view_geometries data of pair", "rows_past_the_blob": "two_view_geometries data",
          "short_qvec": "two_view_geometries qvec", "unknown_camera_model": "unknown camera model id 99",
          "short_camera_params": "camera 1 params"}


@pytest.mark.parametrize("kind", sorted(NEEDLE))
def test_corrupt_row_is_a_one_line_error_and_nothing_is_written(kind, original, tmp_path):
    db = copy_db(original, tmp_path / "database.db")
    _corrupt(db, kind)
    before = file_bytes(db)
    # (--dry-run reads through the same snapshot and its checks)
    r = cli("certify", db, "-q", "--no-progress")
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(err) == 1, r.stderr
    assert err[0].startswith(f"certinit: error: {db}: ") and NEEDLE[kind] in err[0], err[0]
    assert file_bytes(db) == before


@pytest.mark.parametrize("content, needle", [
    (b"\xff\xfe\x00garbage\n", "pairs.txt:1: not UTF-8 text"),
    (b"# ok\n\na.png b.png\x00\n", "pairs.txt:3: a NUL byte"),
    (b"only_one_name.png\n", "pairs.txt:1: expected 'name1 name2'"),
])
def test_corrupt_pairs_file_is_a_one_line_error(content, needle, original, tmp_path):
    db = copy_db(original, tmp_path / "database.db")
    pf = tmp_path / "pairs.txt"
    pf.write_bytes(content)
    before = file_bytes(db)
    r = cli("certify", db, "-q", "--no-progress", "--pairs", pf)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(err) == 1 and needle in err[0], r.stderr
    assert file_bytes(db) == before
