"""The initial-pair chooser ranks candidates by the proven extents of their certified regions (issue 32, "Use the
numbers", item 3): the tightest candidate that passes COLMAP's other criteria is chosen, also when none is within
the extent thresholds (the reason and the log say so, with the extents); COLMAP's own initialisation only when no
candidate has a bounded region.

Projects: copies of sample_data/database.db (6 images, 15 verified pairs of 131-150 inliers, three camera models).
The expected rankings are computed here from the stored certificate rows; the regions the chooser ranks by are
checked against the independent closed-form error (tests/oracles.py): a pose found in the region costs ≤ L and lies
beyond the thresholds, so "none within" is a fact, not only the chooser's word.
"""

from __future__ import annotations

import itertools
import logging
import math
import shutil
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

import oracles as O
from certinit import pair_bearings
from certinit.bounds_view import extent_bounded
from certinit.certificate import CertificateStatus
from certinit.colmap.writer import read_certificates
from certinit.reconstruct import NoInitialPairError, choose_initial_pair, reconstruct
from certinit.runner.pair import CertifySettings
from certinit.runner.project import certify_project

from colmap_helpers import cli

pycolmap.logging.minloglevel = 2
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "database.db"
#: COLMAP's criteria loosened for the sample project (its pairs triangulate at a few degrees, 131-150 inliers):
#: every pair passes them, so the extents alone decide
LOOSE = dict(min_inliers=10, min_tri_angle_deg=1.0)
#: in-memory certification as the chooser's own settings do it (to the gap past a witness, the extent stage on),
#: with a 1 s extent budget to keep the stored fixture short (its rows are read back as they are)
QUICK = CertifySettings(gap_tol=0.05, time_limit_s=20.0, stop_if_ambiguous=False, bound_extents=True,
                        extent_time_limit_s=1.0)
#: the same with a budget the extent stage ends well within on the pairs below (1.5-3.3 s each when measured): their
#: extents are complete, so the same in every run, whatever the machine's load
FULL = CertifySettings(**{**QUICK.as_dict(), "time_limit_s": 60.0, "extent_time_limit_s": 40.0})
#: four pairs (image ids) whose extent stages complete quickly; (1, 2) is a forward motion (|t_z| 0.97)
FOUR = [(2, 4), (2, 3), (1, 3), (1, 2)]


def _copy(tmp: Path, name: str = "database.db") -> str:
    tmp.mkdir(parents=True, exist_ok=True)
    dst = tmp / name
    shutil.copyfile(SAMPLE, dst)
    return str(dst)


def _norm_sum(c, rot_th: float, tr_th: float) -> float:
    return c["rotation_extent_deg"] / rot_th + c["translation_extent_deg"] / tr_th


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """The sample project certified to the gap with the extent stage, region thresholds so wide that no pair is
    AMBIGUOUS: the rows store their proven extents (database path, rows by pair id). With the 1 s extent budget a
    loaded machine may leave a region not bounded; the test below counts such a pair among the rejected ones."""
    db = _copy(tmp_path_factory.mktemp("stored"))
    s = CertifySettings(**{**QUICK.as_dict(), "max_rotation_extent_deg": 60.0, "max_translation_extent_deg": 120.0})
    certify_project(db, settings=s, workers=2, log_every_s=float("inf"))
    rows = {r["pair_id"]: r for r in read_certificates(db)}
    assert len(rows) == 15 and not any(r["ambiguous"] for r in rows.values())
    return db, rows


def _bounded(r) -> bool:
    return extent_bounded(r["rotation_extent_deg"]) and extent_bounded(r["translation_extent_deg"])


def test_ranking_follows_the_proven_extents_within_the_thresholds_first(stored, caplog):
    """On stored extents (nothing certified again), for thresholds that put every pair within, none within, and
    a mix where a pair beyond a threshold has the smaller extent sum than one within: the candidates come in the
    order computed here from the stored rows, within-both first, and the first one is chosen."""
    db, rows = stored
    # COLMAP's criteria come first: four of the sample's pairs are forward motions (|t_z| > 0.95), rejected whatever
    # their extents (among them some of the tightest regions)
    first = choose_initial_pair(db, certify_missing=False, candidates=None, **LOOSE)
    fwd = {c.pair_id for c in first.ranking if c.rejected and c.rejected.startswith("forward motion")}
    assert len(fwd) == 4 and all(c.forward_motion > 0.95 for c in first.ranking if c.pair_id in fwd)
    ok = [p for p in rows if p not in fwd and _bounded(rows[p])]
    assert len(ok) >= 8, "too few bounded regions to rank (an overloaded machine?)"
    ext = {p: (rows[p]["rotation_extent_deg"], rows[p]["translation_extent_deg"]) for p in ok}
    rot = sorted(e[0] for e in ext.values())
    tr = sorted(e[1] for e in ext.values())
    # a mixed case: some pair beyond a threshold ranks after a pair within that has a larger normalised sum
    mixed = None
    for R, T in itertools.product(rot[1:-1], tr[1:-1]):
        within = [p for p, (a, b) in ext.items() if a <= R and b <= T]
        beyond = [p for p in ext if p not in within]
        if within and beyond and min(_norm_sum(rows[p], R, T) for p in beyond) < \
                max(_norm_sum(rows[p], R, T) for p in within):
            mixed = (R + 1e-9, T + 1e-9)
            break
    assert mixed is not None
    cases = [(2 * rot[-1], 2 * tr[-1]), (0.5 * rot[0], 0.5 * tr[0]), mixed]
    for R, T in cases:
        with caplog.at_level(logging.INFO, logger="certinit"):
            caplog.clear()
            ch = choose_initial_pair(db, certify_missing=False, candidates=None, max_rotation_extent_deg=R,
                                     max_translation_extent_deg=T, **LOOSE)
        assert all(c.source == "database" for c in ch.ranking) and len(ch.ranking) == 15
        rejected = [c for c in ch.ranking if c.rejected is not None]
        assert {c.pair_id for c in rejected} == set(rows) - set(ok) and ch.ranking[len(ok):] == rejected
        tight_fwd = [_norm_sum(rows[p], R, T) for p in fwd if _bounded(rows[p])]
        assert tight_fwd and min(tight_fwd) < _norm_sum(rows[ch.pair_id], R, T)  # tighter, and still rejected
        expect = sorted(ok, key=lambda p: (not (ext[p][0] <= R and ext[p][1] <= T), _norm_sum(rows[p], R, T)))
        assert [c.pair_id for c in ch.ranking[:len(ok)]] == expect, (R, T)
        assert ch.pair is ch.ranking[0]
        n_within = sum(1 for p in ok if ext[p][0] <= R and ext[p][1] <= T)
        assert sum(c.beyond_thresholds is None for c in ch.ranking if c.rejected is None) == n_within
        assert ch.within_thresholds == (n_within > 0)
        msgs = [r for r in caplog.records if r.getMessage().startswith("initial pair ")]
        assert len(msgs) == 1
        if n_within:
            assert ch.reason.startswith(f"tightest certified region of {n_within} candidate(s) within the ")
            assert msgs[0].levelno == logging.INFO
        else:
            # said in the reason and in the log (a warning), with the chosen pair's extents
            text = f"{ch.pair.rotation_extent_deg:.3f} deg / {ch.pair.translation_extent_deg:.2f} deg"
            assert ch.reason.startswith(f"no candidate's certified region is within the {R:g} deg / {T:g} deg "
                                        "thresholds")
            assert text in ch.reason and text in msgs[0].getMessage() and msgs[0].levelno == logging.WARNING
            assert "none is within" in ch.describe()


def test_no_candidate_within_the_thresholds_still_gets_the_tightest_certified_pair(tmp_path):
    """Thresholds no pair meets (0.2° / 0.5°; the sample's regions are 0.7-6° wide): every candidate is certified in
    memory to the gap with the extent stage (to completion: the same extents in every run) and kept; the tightest
    by its proven extents is chosen and seeds the map.
    The region really is beyond the thresholds: the extent stage's farthest pose costs ≤ L by the independent
    closed-form error and lies farther than the threshold (and within the proven extent)."""
    db = _copy(tmp_path / "p")
    R_TH, T_TH = 0.2, 0.5
    opts = dict(pairs=FOUR, max_rotation_extent_deg=R_TH, max_translation_extent_deg=T_TH, **LOOSE)
    ch = choose_initial_pair(db, settings=FULL, **opts)
    assert len(ch.ranking) == 4 and all(c.source == "certified" for c in ch.ranking)
    assert all(c.certificate.extents_complete for c in ch.ranking)
    ok = [c for c in ch.ranking if c.rejected is None]
    assert len(ok) == 3 and all(c.region_bounded and c.beyond_thresholds for c in ok) and not ch.within_thresholds
    assert ch.ranking[3].rejected.startswith("forward motion")  # COLMAP's criterion, whatever its extents
    assert {ch.ranking[3].image_id1, ch.ranking[3].image_id2} == {1, 2}
    sums = [c.rotation_extent_deg / R_TH + c.translation_extent_deg / T_TH for c in ok]
    assert sums == sorted(sums) and ch.pair is ch.ranking[0]
    assert "no candidate's certified region is within the 0.2 deg / 0.5 deg thresholds" in ch.reason
    c = ch.pair
    cert = c.certificate
    # AMBIGUOUS (or OPTIMAL with the flag, the engine before it reports AMBIGUOUS for a pair certified to the gap)
    assert c.is_ambiguous and CertificateStatus.of(c.status) in (CertificateStatus.OPTIMAL,
                                                                   CertificateStatus.AMBIGUOUS)
    assert cert.rotation_extent_deg == c.rotation_extent_deg and cert.translation_extent_deg == c.translation_extent_deg
    b = pair_bearings(db, c.image_id1, c.image_id2)
    R0 = np.asarray(cert.rotation)
    c0 = O.pose_to_rc(R0, np.asarray(cert.translation))[1]
    pose = cert.rotation_extent_pose
    R = np.asarray(pose.rotation.matrix())
    cc = O.pose_to_rc(R, np.asarray(pose.translation))[1]
    assert O.cost_dual(R, cc / np.linalg.norm(cc), b.rays1, b.rays2) <= cert.region_level_rad * (1 + 1e-9)
    far = math.degrees(Rotation.from_matrix(R0.T @ R).magnitude())
    assert R_TH < far <= c.rotation_extent_deg + 1e-9
    far_t = math.degrees(float(O.angle(O.unit(c0), O.unit(cc))))
    assert far_t <= c.translation_extent_deg + 1e-9
    # reconstruct seeds with it and names it, with its extents, in the summary
    images = tmp_path / "images"
    images.mkdir()
    o = pycolmap.IncrementalPipelineOptions()
    o.extract_colors, o.random_seed, o.num_threads = False, 0, 1
    res = reconstruct(db, images, tmp_path / "out", options=o, settings=FULL, choose_options=opts, strict=True)
    assert res.choice.pair_id == c.pair_id and res.num_registered == 6
    assert res.summary().startswith(
        f"incremental mapping (certified initial pair {c.name1} {c.name2}, region {c.rotation_extent_deg:.3f} deg / "
        f"{c.translation_extent_deg:.2f} deg (rotation / baseline direction), the tightest candidate: none is within "
        f"the 0.2 deg / 0.5 deg thresholds; UB {c.upper_bound_px:.2f} px, {c.status}): 6/6 images registered")


def test_colmap_fallback_only_when_no_candidate_has_a_bounded_region(tmp_path):
    """Stored certificates of certify's fast path (--decide-only) at thresholds no pair meets stop at the first
    witness: AMBIGUOUS, region not bounded. Read as they are (certify_missing=False) no candidate has a bounded
    region, so reconstruct falls back to COLMAP's own initialisation and says why; allowed to certify, the chooser
    certifies them again in memory (to the gap, with extents) and a certified pair is chosen after all."""
    db = _copy(tmp_path / "p")
    tight = CertifySettings(gap_tol=0.05, time_limit_s=20.0, max_rotation_extent_deg=0.01,
                            max_translation_extent_deg=0.05, stop_if_ambiguous=True, bound_extents=False)
    certify_project(db, settings=tight, workers=2, log_every_s=float("inf"))
    rows = read_certificates(db)
    assert {r["status"] for r in rows} == {"AMBIGUOUS"}
    assert not any(extent_bounded(r["rotation_extent_deg"]) for r in rows)
    opts = dict(candidates=4, max_rotation_extent_deg=0.2, max_translation_extent_deg=0.5, **LOOSE)
    with pytest.raises(NoInitialPairError) as e:
        choose_initial_pair(db, certify_missing=False, **opts)
    assert e.value.summary == "of 4 candidate(s): 4 without a bounded certified region"
    # in words, never the table's 180
    assert "no bounded certified region (AMBIGUOUS: rotation not bounded, baseline direction not bounded)" in \
        str(e.value) and "180" not in str(e.value)
    images = tmp_path / "images"
    images.mkdir()
    o = pycolmap.IncrementalPipelineOptions()
    o.extract_colors, o.random_seed, o.num_threads = False, 0, 1
    res = reconstruct(db, images, tmp_path / "out", options=o, certify_missing=False, choose_options=opts)
    assert res.choice is None and res.num_registered == 6
    assert res.summary().startswith("incremental mapping (COLMAP's own initialisation: no certified initial pair "
                                    "(of 4 candidate(s): 4 without a bounded certified region)): 6/6 images")
    # certified again in memory: bounded regions, a certified pair (beyond the thresholds, so said)
    ch = choose_initial_pair(db, settings=FULL, **{**opts, "candidates": None, "pairs": FOUR})
    assert all(c.source == "certified" and c.stored_status == "AMBIGUOUS" and c.region_bounded
               for c in ch.ranking)
    assert not ch.within_thresholds and ch.pair.rejected is None and "is within the 0.2 deg / 0.5 deg" in ch.reason


def test_cli_reconstruct_names_the_certified_pair_and_its_extents(tmp_path):
    """The command line's extent thresholds reach the chooser; the summary on stdout names the pair used, its
    extents and that none is within the thresholds; the warning on stderr says the same."""
    db = _copy(tmp_path / "p")
    images = tmp_path / "images"
    images.mkdir()
    r = cli("reconstruct", db, images, tmp_path / "out", "--candidates", "3", "--min-inliers", "10",
            "--min-tri-angle", "1", "--max-rotation-extent-deg", "0.2", "--max-translation-extent-deg", "0.5",
            "--time-limit", "20")
    assert r.returncode == 0, r.stderr
    out = r.stdout.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("incremental mapping (certified initial pair "), r.stdout
    assert "the tightest candidate: none is within the 0.2 deg / 0.5 deg thresholds" in out[0]
    assert "6/6 images registered" in out[0]
    assert "no candidate's certified region is within the 0.2 deg / 0.5 deg thresholds" in r.stderr


def test_status_ambiguous_and_the_ambiguous_flag_rank_the_same(stored, tmp_path):
    """A pair certified to the gap whose region exceeds a threshold is OPTIMAL with ``ambiguous`` set today, and
    AMBIGUOUS in the engine to come: either way it stays a candidate, ranked after those within the thresholds, even
    when its extents alone would put it first."""
    import sqlite3

    db, rows = stored
    ok = [p for p in rows if _bounded(rows[p])]
    R, T = 100.0, 170.0  # every bounded region within: only the witness can put a pair beyond
    base = choose_initial_pair(db, certify_missing=False, candidates=None, max_rotation_extent_deg=R,
                               max_translation_extent_deg=T, **LOOSE)
    passing = [c.pair_id for c in base.ranking if c.rejected is None]
    assert len(passing) >= 3 and all(c.beyond_thresholds is None for c in base.ranking if c.rejected is None)
    top, second = passing[0], passing[1]
    assert top in ok and second in ok
    copy = str(tmp_path / "database.db")
    shutil.copyfile(db, copy)
    con = sqlite3.connect(copy)
    con.execute("UPDATE certinit_certificates SET status = 'AMBIGUOUS' WHERE pair_id = ?", (top,))
    con.execute("UPDATE certinit_certificates SET ambiguous = 1 WHERE pair_id = ?", (second,))
    con.commit()
    con.close()
    ch = choose_initial_pair(copy, certify_missing=False, candidates=None, max_rotation_extent_deg=R,
                             max_translation_extent_deg=T, **LOOSE)
    by = {c.pair_id: c for c in ch.ranking}
    for pid, status in ((top, "AMBIGUOUS"), (second, "OPTIMAL")):
        c = by[pid]
        assert c.status == status and c.is_ambiguous and c.rejected is None and c.region_bounded
        assert c.beyond_thresholds == f"{status}: a witness pose far from the certified one fits as well"
    n = len(passing)
    assert [c.pair_id for c in ch.ranking[:n]] == passing[2:] + [top, second]
    assert ch.pair_id == passing[2] and ch.within_thresholds
