"""``certinit explain`` (issue 15) through the command line in a subprocess, on a copy of sample_data: an OPTIMAL
pair with plots, with images (epipolar.png), an INCONSISTENT pair explained with its stored settings, bad pair
names and a missing image as one-line errors (exit 2), the database untouched, no plotting library imported with
--no-plots; and a smoke run of benchmarks/paper_figures.py --quick."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
N1, N2 = "camera000001_frame000000.png", "camera000001_frame000001.png"  # OPTIMAL, region pinned (sample_data)
N3 = "camera000002_frame000000.png"


def run_cli(*args, timeout=120) -> subprocess.CompletedProcess:
    """The repository's command line (cli/main.py as a script: the source tree, not an installed copy)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, str(ROOT / "cli" / "main.py"), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


def sha1(p: Path) -> str:
    return hashlib.sha1(Path(p).read_bytes()).hexdigest()


def one_error(r: subprocess.CompletedProcess, *needles: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("certinit: error: "), r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A copy of sample_data with pair (N1, N3) certified at τ = 0.5 px (INCONSISTENT: the sample's noise is
    0.5 px with 2–4 px outliers) and pair (N1, N2) not certified."""
    from certinit import CertifySettings, certify_project

    d = tmp_path_factory.mktemp("explain")
    db = d / "database.db"
    shutil.copy(ROOT / "sample_data" / "database.db", db)
    res = certify_project(str(db), settings=CertifySettings(max_error_px=0.5, time_limit_s=20),
                          pairs=[(N1, N3)], workers=1)
    assert [r.status for r in res.results] == ["INCONSISTENT"]
    return db


def test_explain_optimal_without_images(project, tmp_path):
    before = sha1(project)
    out = tmp_path / "out"
    r = run_cli("explain", project, "--pair", N2, N1, "--out", out)
    assert r.returncode == 0, r.stderr
    assert sha1(project) == before  # never writes to the database
    for f in ("verdict.txt", "explain.json", "phases.png", "region.png", "errors.png"):
        assert (out / f).stat().st_size > 0, f
    assert not (out / "epipolar.png").exists()
    j = json.loads((out / "explain.json").read_text())
    assert j["status"] == "OPTIMAL" and j["image_name1"] == N1 and j["image_name2"] == N2  # stored order
    assert j["settings_source"] == "defaults" and j["stored"] is None
    assert j["lower_bound_rad"] <= j["upper_bound_rad"]
    assert abs(max(j["errors_rad"]) - j["upper_bound_rad"]) < 1e-12
    assert j["phases"][0]["depth"] == 0
    assert all(p["tested"] - p["pruned"] + p["untested"] == p["survived"] for p in j["phases"])
    assert j["region_pinned"] and j["geometry_written_now"]
    # the sampled region poses are achieved poses of error <= L: inside the proven extents
    rs = j["region_sample"]
    assert rs["num_points"] > 10
    assert 0 < rs["max_rotation_deg"] <= j["rotation_extent_deg"] + 1e-6
    assert rs["max_baseline_deg"] <= j["translation_extent_deg"] + 1e-6
    assert len(j["worst"]) == 10 and j["worst"][0]["error_rad"] == max(j["errors_rad"])
    assert r.stdout.startswith(f"pair {N1} {N2}") and "OPTIMAL: the certified L-infinity optimum" in r.stdout
    assert "explain never writes" in (out / "verdict.txt").read_text()


def test_explain_with_images_and_stored_inconsistent(project, tmp_path):
    import cv2

    images = tmp_path / "images"
    images.mkdir()
    rng = np.random.default_rng(0)
    for name in (N1, N3):
        cv2.imwrite(str(images / name), (rng.random((768, 1024, 3)) * 80 + 60).astype(np.uint8))
    before = sha1(project)
    out = tmp_path / "out"
    r = run_cli("explain", project, "--pair", N1, N3, "--out", out, "--images", images, "--worst", "5")
    assert r.returncode == 0, r.stderr
    assert sha1(project) == before
    j = json.loads((out / "explain.json").read_text())
    # explained with the settings stored with the certificate (τ = 0.5 px), not certify's defaults
    assert j["settings_source"] == "stored certificate" and j["settings"]["max_error_px"] == 0.5
    assert j["status"] == "INCONSISTENT" and j["stored"]["status"] == "INCONSISTENT" and j["agrees_with_stored"]
    assert j["lower_bound_rad"] >= j["max_error_rad"]
    assert "proven: no calibrated relative pose fits" in j["verdict"] and not j["geometry_written_now"]
    img = cv2.imread(str(out / "epipolar.png"))
    assert img.shape == (768, 2048, 3)
    assert len(j["worst"]) == 5


def test_explain_bad_input(project, tmp_path):
    out = tmp_path / "out"
    one_error(run_cli("explain", project, "--pair", N1, "nope.png", "--out", out), "unknown image 'nope.png'")
    one_error(run_cli("explain", project, "--pair", N1, N1, "--out", out), "same image twice")
    one_error(run_cli("explain", tmp_path / "missing.db", "--pair", N1, N2, "--out", out), "missing.db", "no such file")
    one_error(run_cli("explain", project, "--pair", N1, N2, "--out", out, "--images", tmp_path / "nodir"),
              "nodir", "not a directory")
    # a pair whose geometry is not a verified relative pose (DEGENERATE = 1), on a copy
    db = tmp_path / "degenerate.db"
    shutil.copy(project, db)
    con = sqlite3.connect(db)
    con.execute("UPDATE two_view_geometries SET config = 1 WHERE pair_id = ?", (2147483647 * 1 + 2,))
    con.commit()
    con.close()
    one_error(run_cli("explain", db, "--pair", N1, N2, "--out", out), N1, N2, "DEGENERATE")
    # an image missing from --images: one line naming the file
    images = tmp_path / "images"
    images.mkdir()
    one_error(run_cli("explain", project, "--pair", N1, N2, "--out", out, "--images", images, "--no-plots",
                      "--no-region-sample"), str(images / N1), "image not found")


def test_explain_library_imports_no_plotting_library(project, tmp_path):
    code = (
        "import sys\n"
        "from certinit.explain import explain_pair, write_outputs\n"
        f"ex = explain_pair({str(project)!r}, {N1!r}, {N2!r}, region_sample=False)\n"
        f"paths = write_outputs(ex, {str(tmp_path / 'o')!r}, plots=False)\n"
        "assert [p.rsplit('/', 1)[1] for p in paths] == ['verdict.txt', 'explain.json'], paths\n"
        "bad = [m for m in ('matplotlib', 'cv2') if m in sys.modules]\n"
        "assert not bad, bad\n"
        "print(ex.status)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "OPTIMAL"


def test_paper_figures_quick(tmp_path):
    """A smoke run of the figures benchmark at tiny sizes: every figure and every figures.json key."""
    out = tmp_path / "figs"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "paper_figures.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    j = json.loads((out / "figures.json").read_text())
    assert set(j["minimal_cases"]) == {"3", "4", "5"}
    for k in ("3", "4", "5"):
        assert "dimension" in j["minimal_cases"][k]
    assert len(j["fig09"]["N"]) == len(j["fig09"]["seconds"]) > 0
    assert "zeroth_over_first_cubes" in j["fig10"]
    assert {row["correspondences"] for row in j["notre_dame"]["rows"]} >= {29}
    pngs = sorted(p.name[:5] for p in out.glob("fig*.png"))
    assert pngs == ["fig05", "fig06", "fig07", "fig08", "fig09", "fig10", "fig11"]


def test_explain_help_lists_the_exit_codes():
    r = run_cli("explain", "--help")
    assert r.returncode == 0
    assert "--pair NAME1 NAME2" in r.stdout and "--images" in r.stdout and "Exit codes" in r.stdout
    assert "certinit: error: <file>: <problem>" in r.stdout


# ------------------------------------------------------------------------------------------------------------
# issue 29 item 7, through the command line on a real project (/work/shared/data, beside the repository)
# ------------------------------------------------------------------------------------------------------------
SHARED = ROOT.parent / "shared" / "data" / "real-projects.tar.xz"
K_INC = ("kermit004.jpg", "kermit005.jpg")  # COLMAP stored it UNCALIBRATED; certify proves it INCONSISTENT


@pytest.fixture(scope="module")
def kermit_rewritten(tmp_path_factory):
    """kermit with K_INC certified under --write all: certinit rewrote its UNCALIBRATED row as CALIBRATED."""
    if not SHARED.exists():
        pytest.skip(f"{SHARED} not found")
    d = tmp_path_factory.mktemp("kermit_explain")
    subprocess.run(["tar", "xJf", str(SHARED), "-C", str(d), "kermit/database.db"], check=True)
    db = d / "kermit" / "database.db"
    r = run_cli("certify", db, "--write", "all", "--pair", *K_INC, "-q", "--no-progress")
    assert r.returncode == 0, r.stderr
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        assert con.execute("SELECT geometry_written, previous_config FROM certinit_certificates").fetchone() == (1, 3)
    finally:
        con.close()
    return db


def test_explain_shows_colmaps_own_config_and_no_certified_pose_for_an_inconsistent_pair(kermit_rewritten, tmp_path):
    import certinit

    out = tmp_path / "out"
    r = run_cli("explain", kermit_rewritten, "--pair", *K_INC, "--out", out, "--no-plots", "--no-region-sample")
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[0]
    assert "COLMAP config UNCALIBRATED" in first, first  # COLMAP's, from certinit_backup, not certinit's CALIBRATED
    assert json.loads((out / "explain.json").read_text())["config"] == "UNCALIBRATED"
    assert certinit.pair_bearings(kermit_rewritten, *K_INC).config == "UNCALIBRATED"  # the API says the same
    assert r.stdout.startswith("pair ") and "INCONSISTENT:" in r.stdout
    assert "certified pose" not in r.stdout, r.stdout  # it has none
    assert "error under the best pose found" in r.stdout


def test_explain_phase_table_is_explained_and_adds_up(kermit_rewritten, tmp_path):
    out = tmp_path / "out"
    r = run_cli("explain", kermit_rewritten, "--pair", *K_INC, "--out", out, "--no-plots", "--no-region-sample")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("phase "))
    assert lines[i].split() == ["phase", "half-side(rad)", "tested", "pruned", "untested", "survived",
                                "volume(rad^3)"]
    rows = []
    for ln in lines[i + 1:]:
        if not ln.strip() or not ln.strip()[0].isdigit():
            break
        rows.append([float(v) for v in ln.split()])
    assert rows and any(r_[4] > 0 for r_ in rows)  # kermit's depth 2: cubes split untested (survived > tested)
    for depth, _half, tested, pruned, untested, survived, _vol in rows:
        assert tested - pruned + untested == survived, (depth, tested, pruned, untested, survived)
    words = lines[i + 1 + len(rows)]
    assert "untested: cubes split without a test" in words and "survived = tested − pruned + untested" in words


def test_explain_region_sampling_reports_progress_on_stderr(project, tmp_path):
    r = run_cli("explain", project, "--pair", N2, N1, "--out", tmp_path / "out", "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "certinit: sampling the region's boundary: " in r.stderr
    assert "certinit: region sample: " in r.stderr and "boundary poses in" in r.stderr
    assert "certinit:" not in r.stdout  # progress through the logger (stderr), never on the report
    q = run_cli("explain", project, "--pair", N2, N1, "--out", tmp_path / "q", "--no-plots", "-q")
    assert "certinit: region sample" not in q.stderr + q.stdout


def test_epipolar_png_numbers_points_by_the_match_index_the_text_lists(project, tmp_path, monkeypatch):
    """The labels drawn are "#k" with k the match index verdict.txt lists (it was the rank 1, 2, ...)."""
    import cv2

    from certinit import explain as X
    from certinit.explain import plots as XP

    images = tmp_path / "images"
    images.mkdir()
    for name in (N1, N3):
        cv2.imwrite(str(images / name), np.full((768, 1024, 3), 90, np.uint8))
    ex = X.explain_pair(str(project), N1, N3, region_sample=False)
    drawn = []
    real_put = cv2.putText

    def put(img, text, *a, **k):
        drawn.append(text)
        return real_put(img, text, *a, **k)

    monkeypatch.setattr(cv2, "putText", put)
    XP.draw_epipolar(ex, str(images), str(tmp_path / "epipolar.png"), worst=5)
    listed = [w["index"] for w in ex.worst(5)]
    labels = [t.split(":")[0] for t in drawn if t.startswith("#")]
    assert labels == [f"#{i}" for i in listed for _ in (1, 2)], (labels, listed)  # each point in both images
    text = ex.text(5)
    for i in listed:
        assert f"  #{i} " in text
