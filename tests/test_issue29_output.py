"""Issue 29, what the tools print about real projects (``/work/shared/data``, beside the repository), through the
command line in a subprocess: no number for a region that was never bounded (item 3); ``report`` has a section for
every status with its own distributions, and ``report``/``certify --dry-run`` give every pair's account (item 4).

The projects are unpacked into a temporary directory; the shared files are never written. Only a few cheap pairs
are certified (``--pair``): each status and each kind of row is there, and each test stays fast."""

from __future__ import annotations

import csv
import json
import re
import sqlite3
import subprocess
from pathlib import Path

import pytest

from colmap_helpers import cli, copy_db, table_rows

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

#: fountain pairs, each cheap (< 1.1 s): the row each one gets with the defaults
FOUNTAIN_PAIRS = {
    ("0002.jpg", "0007.jpg"): ("OPTIMAL", "refined"),                  # written by certinit
    ("0004.jpg", "0009.jpg"): ("OPTIMAL", "colmap_outside_region"),    # COLMAP's row kept, not certified
    ("0000.jpg", "0009.jpg"): ("OPTIMAL", "colmap"),                   # COLMAP's row kept as certified
    ("0002.jpg", "0008.jpg"): ("AMBIGUOUS", None),
    ("0001.jpg", "0008.jpg"): ("AMBIGUOUS", None),                     # its region reaches just past 2°
    ("0002.jpg", "0010.jpg"): ("INCONSISTENT", None),
}
KERMIT_PAIRS = (("kermit000.jpg", "kermit001.jpg"), ("kermit004.jpg", "kermit005.jpg"))  # AMBIGUOUS, INCONSISTENT

#: a number of degrees at or near 180: what an unbounded extent used to print as
ONE_EIGHTY = re.compile(r"(?<![\d.])(179\.9\d*|180(\.0+)?)\s*(°|deg)")


def _pair_args(pairs):
    return [a for p in pairs for a in ("--pair", *p)]


@pytest.fixture(scope="module")
def projects(tmp_path_factory):
    d = tmp_path_factory.mktemp("projects29")
    for name in ("real-projects.tar.xz", "gt-projects.tar.xz"):
        if not (SHARED / name).exists():
            pytest.skip(f"{SHARED / name} not found (the shared data lives beside the repository)")
        subprocess.run(["tar", "xJf", str(SHARED / name), "-C", str(d)], check=True)
    return d


@pytest.fixture(scope="module")
def fountain(projects, tmp_path_factory):
    """The fountain database with FOUNTAIN_PAIRS certified (written)."""
    db = copy_db(projects / "strecha_fountain_p11" / "database.db",
                 tmp_path_factory.mktemp("fountain") / "database.db")
    r = cli("certify", db, "--no-progress", "-q", *_pair_args(FOUNTAIN_PAIRS))
    assert r.returncode == 0, r.stderr
    return db


@pytest.fixture(scope="module")
def kermit(projects, tmp_path_factory):
    db = copy_db(projects / "kermit" / "database.db", tmp_path_factory.mktemp("kermit") / "database.db")
    # the fast path: kermit000-001 stopped at its witness, its region not bounded (what these tests print)
    r = cli("certify", db, "--no-progress", "-q", "--decide-only", *_pair_args(KERMIT_PAIRS))
    assert r.returncode == 0, r.stderr
    return db


def _stored(db: Path):
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    con.row_factory = sqlite3.Row
    try:
        return {(r["image_name1"], r["image_name2"]): dict(r)
                for r in con.execute("SELECT * FROM certinit_certificates")}
    finally:
        con.close()


# ------------------------------------------------------------------------------------------------------------
# item 3: "not bounded", never 180
# ------------------------------------------------------------------------------------------------------------
def test_an_unbounded_region_is_never_printed_as_a_number(kermit, fountain, tmp_path):
    stored = _stored(kermit)
    assert stored[KERMIT_PAIRS[0]]["rotation_extent_deg"] == 180.0  # the table's value for "not bounded"
    rep = cli("report", kermit)
    assert rep.returncode == 0, rep.stderr
    assert not ONE_EIGHTY.search(rep.stdout), rep.stdout
    assert "region not bounded" in rep.stdout
    for db, pair in ((kermit, KERMIT_PAIRS[0]), (fountain, ("0002.jpg", "0008.jpg"))):
        ex = cli("explain", db, "--pair", *pair, "--out", tmp_path / pair[0], "--no-plots", "--no-region-sample")
        assert ex.returncode == 0, ex.stderr
        assert not ONE_EIGHTY.search(ex.stdout), ex.stdout
        if db == kermit:  # stopped at its witness (--decide-only); the fountain pair's region is bounded
            assert "not bounded" in ex.stdout
    assert not ONE_EIGHTY.search(cli("report", fountain).stdout)


def test_reconstruct_names_an_unbounded_region_in_words(kermit, tmp_path):
    """kermit000-001 is stored AMBIGUOUS, its region not bounded (certify stopped it at its witness): the
    fallback's reasons used to say "certified region extends 180.000 deg > 2 deg". Now the chooser certifies it again
    in memory, to the gap with the extent stage, and uses it with its proven extents, saying that they exceed the
    thresholds; no 180 anywhere."""
    (tmp_path / "images").mkdir()
    r = cli("reconstruct", kermit, tmp_path / "images", tmp_path / "out", "--init-pair", *KERMIT_PAIRS[0], "-v",
            "--single-model")
    assert r.returncode in (0, 1), r.stderr
    assert not ONE_EIGHTY.search(r.stdout + r.stderr), r.stderr
    assert "(in memory; 1 of them stored without a bounded region)" in r.stderr
    assert r.stdout.startswith(f"incremental mapping (certified initial pair {' '.join(KERMIT_PAIRS[0])}, region "), \
        r.stdout
    assert "the tightest candidate: none is within the 2 deg / 10 deg thresholds" in r.stdout


def test_the_certificates_repr_says_not_bounded(kermit):
    import dataclasses

    import certinit

    from certinit.runner.pair import CertifySettings

    cert = certinit.certify_pair(kermit, *KERMIT_PAIRS[0],
                                 settings=CertifySettings(stop_if_ambiguous=True, bound_extents=False))
    assert cert.status.name == "AMBIGUOUS" and cert.rotation_extent_deg == 180.0
    text = repr(cert)
    assert "region not bounded/not bounded" in text and "180" not in text, text
    assert "region 1.50°/not bounded" in repr(dataclasses.replace(cert, rotation_extent_deg=1.5))


# ------------------------------------------------------------------------------------------------------------
# item 4: report's sections, distributions per status, the per-pair account
# ------------------------------------------------------------------------------------------------------------
def _sections(text: str):
    """Section header lines "STATUS (n): ..." -> the lines under it, up to the next blank line."""
    out, cur = {}, None
    for ln in text.splitlines():
        m = re.match(r"^([A-Z_]+) \((\d+)\): ", ln)
        if m:
            cur = m.group(1)
            out[cur] = [ln]
        elif not ln.strip():
            cur = None
        elif cur:
            out[cur].append(ln)
    return out


def test_report_has_a_section_for_every_status_with_its_own_distributions(fountain):
    r = cli("report", fountain)
    assert r.returncode == 0, r.stderr
    sec = _sections(r.stdout)
    assert set(sec) == {"OPTIMAL", "AMBIGUOUS", "INCONSISTENT"}, r.stdout
    opt = "\n".join(sec["OPTIMAL"])
    # what the OPTIMAL rows hold: written, kept as certified, kept not certified, each counted
    assert "1 written (refined)" in opt and "1 COLMAP's row kept as certified" in opt
    assert "1 COLMAP's row kept, not certified" in opt
    for name in ("0002.jpg 0007.jpg", "0004.jpg 0009.jpg", "0000.jpg 0009.jpg"):
        assert name in opt  # every OPTIMAL pair listed (3 < --worst 10), written or not and why
    amb = "\n".join(sec["AMBIGUOUS"])
    # AMBIGUOUS pairs close their gap by default: their own gap and lower-bound distributions
    assert "relative gap" in amb and "lower bound [px]" in amb and "lower bounds certified, the gap closed" in amb
    assert "relative gap" in opt and "lower bound [px]" in opt
    assert "relative gap" not in "\n".join(sec["INCONSISTENT"])
    # the largest-UB list is of written geometries: it does not repeat the INCONSISTENT list
    tail = r.stdout.split("with the largest upper bound:")[-1]
    assert "0002.jpg 0010.jpg" not in tail and "0002.jpg 0007.jpg" in tail
    assert r.stdout.count("0002.jpg 0010.jpg") == 1


def test_report_json_and_csv_give_every_pairs_account(fountain, tmp_path):
    r = cli("report", fountain, "--json", "-")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    per = {(p["image_name1"], p["image_name2"]): p for p in s["per_pair"]}
    assert set(per) == set(FOUNTAIN_PAIRS)
    for pair, (status, pose) in FOUNTAIN_PAIRS.items():
        p = per[pair]
        assert p["status"] == status and p["written_pose"] == pose, (pair, p)
        assert p["geometry_written"] == (pose == "refined")
        assert (p["why_not_written"] is None) == p["geometry_written"]
        if status == "AMBIGUOUS":
            assert p["region"] in ("not bounded", "partly bounded", "bounded")
        if p["region"] == "not bounded":
            assert p["rotation_extent_deg"] is None and p["translation_extent_deg"] is None
    assert per[("0002.jpg", "0010.jpg")]["region"] == "none"
    assert per[("0004.jpg", "0009.jpg")]["row"] == "COLMAP's row, kept as stored, not certified"
    # distributions per status, none mixing them
    assert set(s["distributions"]) == {"OPTIMAL", "AMBIGUOUS", "INCONSISTENT"}
    assert "relative_gap" in s["distributions"]["AMBIGUOUS"]  # its gap closed, as the OPTIMAL pairs'
    assert s["distributions"]["OPTIMAL"]["upper_bound_px"]["count"] == 3
    c = tmp_path / "r.csv"
    assert cli("report", fountain, "--csv", c).returncode == 0
    rows = list(csv.DictReader(c.open()))
    assert len(rows) == len(FOUNTAIN_PAIRS)
    assert {r["row"] for r in rows} >= {"written by certinit: the refined pose", "COLMAP's row, not written"}


def test_certify_dry_run_lists_every_selected_pair_and_writes_nothing(projects, fountain, tmp_path):
    db = copy_db(projects / "strecha_fountain_p11" / "database.db", tmp_path / "database.db")
    before = table_rows(db)
    out, c = tmp_path / "dry.json", tmp_path / "dry.csv"
    r = cli("certify", db, "--dry-run", "--no-progress", "--json", out, "--csv", c, *_pair_args(FOUNTAIN_PAIRS))
    assert r.returncode == 0, r.stderr
    assert table_rows(db) == before
    s = json.loads(out.read_text())
    assert s["dry_run"] is True and s["pairs"] == len(FOUNTAIN_PAIRS)
    per = {(p["image_name1"], p["image_name2"]): p for p in s["per_pair"]}
    assert set(per) == set(FOUNTAIN_PAIRS)
    # the dry run's account is the real run's: the same status, pose and decision per pair
    real = {(p["image_name1"], p["image_name2"]): p
            for p in json.loads(cli("report", fountain, "--json", "-").stdout)["per_pair"]}
    for pair in FOUNTAIN_PAIRS:
        for k in ("status", "written_pose", "geometry_written", "row", "region"):
            assert per[pair][k] == real[pair][k], (pair, k, per[pair][k], real[pair][k])
        assert per[pair]["upper_bound_px"] == pytest.approx(real[pair]["upper_bound_px"], rel=1e-6)
    assert "would write 1 geometry" in r.stdout
    assert len(list(csv.DictReader(c.open()))) == len(FOUNTAIN_PAIRS)
    # --json - : the account alone on stdout, the summary line on stderr
    r2 = cli("certify", db, "--dry-run", "--no-progress", "--json", "-", "--pair", "0002.jpg", "0010.jpg")
    assert r2.returncode == 0, r2.stderr
    assert json.loads(r2.stdout)["per_pair"][0]["status"] == "INCONSISTENT"
    assert "would write 0 geometries" in r2.stderr


# ------------------------------------------------------------------------------------------------------------
# item 8: one pair from Python in one call
# ------------------------------------------------------------------------------------------------------------
def test_certify_pair_gives_the_clis_status_and_bounds(fountain, kermit):
    import certinit
    from certinit.runner.pair import CertifySettings

    stored = {**_stored(fountain), **_stored(kermit)}
    decide_only = CertifySettings(stop_if_ambiguous=True, bound_extents=False)  # the kermit fixture's certify
    for db, pair, settings in ((fountain, ("0002.jpg", "0007.jpg"), None), (fountain, ("0002.jpg", "0010.jpg"), None),
                               (kermit, KERMIT_PAIRS[0], decide_only)):
        cert = certinit.certify_pair(db, pair[1], pair[0], settings=settings)  # either order
        row = stored[pair]
        assert cert.status.name == row["status"], pair
        assert cert.upper_bound_rad == pytest.approx(row["upper_bound_rad"], rel=1e-9, abs=1e-12)
        assert cert.lower_bound_rad == pytest.approx(row["lower_bound_rad"], rel=1e-9, abs=1e-12)


def test_pair_bearings_are_the_pairs_unit_rays_and_used_matches(fountain):
    import numpy as np
    import pycolmap

    import certinit

    b = certinit.pair_bearings(fountain, "0007.jpg", "0002.jpg")
    assert (b.name1, b.name2) == ("0002.jpg", "0007.jpg") and b.image_id1 < b.image_id2  # stored order
    assert b.rays1.shape == b.rays2.shape == (b.num_used, 3) and b.matches.shape == (b.num_used, 2)
    assert np.allclose(np.linalg.norm(b.rays1, axis=1), 1) and np.allclose(np.linalg.norm(b.rays2, axis=1), 1)
    assert b.num_used + sum(b.dropped.values()) == b.num_input and b.config == "CALIBRATED"
    assert b.focal_px == pytest.approx(0.5 * (b.focal_px1 + b.focal_px2)) and b.focal_px1 > 100
    with pycolmap.Database.open(str(fountain)) as db:
        cam = db.read_camera(db.read_image(b.image_id1).camera_id)
        kp = db.read_keypoints(b.image_id1)
    # ray k is keypoint matches[k, 0] of image 1 through its camera
    r = cam.cam_ray_from_img(kp[b.matches[:, 0].astype(int), :2])
    r = np.c_[r, np.ones(len(r))] if r.shape[1] == 2 else r
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    assert np.allclose(r, b.rays1, atol=1e-9)
    assert np.allclose(b.points1_px, kp[b.matches[:, 0].astype(int), :2])
    with pytest.raises(certinit.CertinitError, match="ghost.jpg"):
        certinit.pair_bearings(fountain, "ghost.jpg", "0002.jpg")


# ------------------------------------------------------------------------------------------------------------
# INCONSISTENT made actionable (options, off by default): certify --demote, reconstruct --drop
# ------------------------------------------------------------------------------------------------------------
def test_demote_inconsistent_then_restore_is_byte_identical(projects, tmp_path):
    db = copy_db(projects / "kermit" / "database.db", tmp_path / "database.db")
    before_bytes = db.read_bytes()
    before = {r[1]: r for r in table_rows(db)}
    r = cli("certify", db, "--demote", "inconsistent", "--no-progress", *_pair_args(KERMIT_PAIRS))
    assert r.returncode == 0, r.stderr
    assert "wrote 0 geometries;" in r.stdout
    assert "; 1 INCONSISTENT row demoted to DEGENERATE (--demote inconsistent)" in r.stdout
    after = {r_[1]: r_ for r_ in table_rows(db)}
    st = _stored(db)
    inc = st[KERMIT_PAIRS[1]]
    assert inc["status"] == "INCONSISTENT" and inc["written_pose"] == "demoted"
    pid = inc["pair_id"]
    changed = [i for i, (a, b) in enumerate(zip(before[pid], after[pid])) if a != b]
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    cols = [c[1] for c in con.execute("PRAGMA table_info(two_view_geometries)")]
    config = con.execute("SELECT config FROM two_view_geometries WHERE pair_id = ?", (pid,)).fetchone()[0]
    con.close()
    assert config == 1 and {cols[i // 2] for i in changed} == {"config"}  # only the config: DEGENERATE
    assert all(after[p] == before[p] for p in before if p != pid)  # every other row as it was
    rep = json.loads(cli("report", db, "--json", "-").stdout)
    assert rep["demoted"] == 1 and rep["geometries_written"] == 0
    rec = next(p for p in rep["per_pair"] if p["pair_id"] == pid)
    assert rec["row"].startswith("COLMAP's row, stored as DEGENERATE") and not rec["geometry_written"]
    res = cli("restore", db)
    assert res.returncode == 0 and "byte for byte" in res.stdout, res.stdout
    assert db.read_bytes() == before_bytes


def test_reconstruct_drop_inconsistent_leaves_them_out_and_says_how_many(kermit, tmp_path):
    """kermit with one stored INCONSISTENT certificate: --drop leaves it out on a temporary copy; the user's
    database is not changed; off by default."""
    before = table_rows(kermit)
    (tmp_path / "images").mkdir()
    r = cli("reconstruct", kermit, tmp_path / "images", tmp_path / "out", "--init", "colmap", "--drop",
            "inconsistent", "--single-model")
    assert r.returncode in (0, 1), r.stderr
    assert "1 INCONSISTENT pair left out (--drop inconsistent, on a temporary copy)" in r.stdout, r.stdout
    assert table_rows(kermit) == before
    h = " ".join(cli("reconstruct", "--help").stdout.split())
    assert "--drop [inconsistent]" in h and "Off by default" in h


def test_report_plots_draw_the_proven_against_the_reached_extents(tmp_path):
    """``report --plots``' extents.png from certificate rows: pairs with the extent stage and without it, an
    unbounded region left out (never drawn at 180°), nothing written when no pair has a bounded region."""
    pytest.importorskip("matplotlib")
    from certinit.runner.report_plots import write_report_plots

    rows = [
        {"status": "OPTIMAL", "rotation_extent_deg": 1.2, "translation_extent_deg": 0.8,
         "rotation_extent_achieved_deg": 1.1, "translation_extent_achieved_deg": 0.5},
        {"status": "AMBIGUOUS", "rotation_extent_deg": 9.0, "translation_extent_deg": 6.0,
         "rotation_extent_achieved_deg": 8.2, "translation_extent_achieved_deg": 5.1},
        {"status": "OPTIMAL", "rotation_extent_deg": 0.9, "translation_extent_deg": 2.0},
        {"status": "AMBIGUOUS", "rotation_extent_deg": 180.0, "translation_extent_deg": 180.0},
    ]
    paths = write_report_plots(rows, str(tmp_path / "plots"))
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["extents.png"]
    assert (tmp_path / "plots" / "extents.png").stat().st_size > 10_000
    assert write_report_plots(rows[3:], str(tmp_path / "none")) == []
