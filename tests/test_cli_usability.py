"""Issue 12: what a new user meets on the command line — help with exit codes, option spellings, -v before the
command, the progress line on a terminal and Ctrl-C, reconstruct -v, short reprs, audit plots through the CLI's
own import order."""

from __future__ import annotations

import collections
import json
import os
import pty
import re
import select
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from certinit.runner.pool import eta_seconds, rate_per_second
from colmap_helpers import cli, copy_db

from make_sample import make_project

try:
    from certinit_cli.main import main as cli_main
    from certinit_cli.progress import format_duration
except ImportError:  # pragma: no cover - the CLI is not installed: its source
    from main import main as cli_main  # type: ignore[no-redef]
    from progress import format_duration  # type: ignore[no-redef]

FAST = ["--gap-tol", "0.05", "--write", "all", "--extent-max-cubes", "5000"]


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    d = tmp_path_factory.mktemp("usability")
    db = Path(make_project(str(d), rigs=2, frames=2, points=60, seed=1, write_gt=True))
    (d / "images").mkdir()
    return db, d / "gt", d / "images"


@pytest.mark.parametrize("command", [[], ["certify"], ["report"], ["restore"], ["reconstruct"], ["audit"]])
def test_every_help_lists_the_exit_codes(command):
    out = CliRunner().invoke(cli_main, [*command, "--help"]).output
    assert "Exit codes" in out and "certinit: error: <file>: <problem>" in out
    codes = {int(m) for m in re.findall(r"^\s+(\d+)\s{2,}", out.split("Exit codes")[1], re.M)}
    assert {0, 2, 3, 4} <= codes, out
    if command and command[0] in ("certify", "reconstruct", "audit"):
        assert {1, 130} <= codes


def test_option_spellings_old_and_new_and_verbosity_before_the_command(project, tmp_path):
    db = copy_db(project[0], tmp_path / "database.db")
    # canonical names in help, old spellings hidden
    h = CliRunner().invoke(cli_main, ["certify", "--help"]).output
    assert "--gap-tol" in h and not re.search(r"--gap\b(?!-)", h)
    h = CliRunner().invoke(cli_main, ["audit", "--help"]).output
    assert "DATABASE" in h and "--database" not in h and "--plots-worst" in h
    for cmd in ("certify", "audit"):  # the same absolute-gap semantics (> 0) and default
        h = " ".join(CliRunner().invoke(cli_main, [cmd, "--help"]).output.split())
        assert "--gap-abs FLOAT RANGE Absolute gap tolerance in radians, > 0" in h and "[default: 1e-06; x>0]" in h
        assert CliRunner().invoke(cli_main, [cmd, str(db), "--model", "x", "--gap-abs", "0"][:2 + 2 * (cmd == "audit")]
                                  + ["--gap-abs", "0"]).exit_code == 2
    # -v before the command, and the deprecated --gap still works
    r = cli("-v", "certify", db, "--no-progress", "--gap", "0.05", "--pair", 1, 2)
    assert r.returncode == 0, r.stderr
    assert " DEBUG: pair " in r.stderr
    con = sqlite3.connect(db)
    (settings,), = con.execute("SELECT settings FROM certinit_certificates").fetchall()
    con.close()
    assert json.loads(settings)["gap_tol"] == 0.05
    r = cli("audit", "--database", db, "--model", project[1], "--dry-run", "--pairs", "none", "--images", "none")
    assert r.returncode == 0, r.stderr


def test_eta_and_rate():
    started = 0.0
    done = collections.deque([10.0, 20.0], maxlen=20)  # two items in 20 s: 0.1 items/s
    assert rate_per_second(2, started, done) == pytest.approx(0.1)
    assert eta_seconds(2, 5, started, done, now=20.0) == pytest.approx(30.0)
    assert eta_seconds(2, 5, started, done, now=25.0) == pytest.approx(25.0)  # counts down between completions
    assert eta_seconds(2, 5, started, done, now=90.0) == 0.0
    assert eta_seconds(5, 5, started, done, now=20.0) == 0.0
    assert eta_seconds(0, 5, started, collections.deque(), 1.0) is None
    window = collections.deque([float(t) for t in range(100, 120)], maxlen=20)  # the recent rate: 1 item/s
    assert rate_per_second(60, started, window) == pytest.approx(1.0)
    assert format_duration(65) == "1 min 05 s" and format_duration(None) == "?"


#: the CLI with every pair after the first held until SIGINT arrives (at most 60 s): an interrupt test whose run
#: cannot end before the signal lands, on any machine (6 small pairs finish at 10 pairs/s otherwise)
HELD_CLI = """
import signal, sys, threading
import certinit.runner.project as project
arrived, calls, certify_pair = threading.Event(), [], project.certify_pair
def on_sigint(signum, frame):
    arrived.set()
    raise KeyboardInterrupt
signal.signal(signal.SIGINT, on_sigint)
def held(*args, **kw):
    calls.append(1)
    if len(calls) > 1:
        arrived.wait(60)
    return certify_pair(*args, **kw)
project.certify_pair = held
from certinit_cli.main import main
sys.exit(main())
"""


def _run_on_a_terminal(args, interrupt_after: str = "", timeout: float = 120.0):
    """Run the CLI with stderr on a pseudo-terminal; returns (exit code, everything written to it). With
    ``interrupt_after``, send SIGINT once that text has appeared; the pairs after the first then wait for it
    (:data:`HELD_CLI`)."""
    master, slave = pty.openpty()
    code = HELD_CLI if interrupt_after else "import sys; from certinit_cli.main import main; sys.exit(main())"
    cmd = [sys.executable, "-c", code]
    p = subprocess.Popen(cmd + [str(a) for a in args], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=slave, close_fds=True)
    os.close(slave)
    out, sent, t0 = b"", False, time.time()
    while time.time() - t0 < timeout:
        r, _, _ = select.select([master], [], [], 0.2)
        if r:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        if interrupt_after and not sent and interrupt_after.encode() in out:
            p.send_signal(signal.SIGINT)
            sent = True
        if p.poll() is not None and not r:
            break
    os.close(master)
    return p.wait(timeout=30), out.decode(errors="replace")


def test_progress_line_on_a_terminal_shows_rate_and_eta_and_ctrl_c_on_its_own_line(project, tmp_path):
    db = copy_db(project[0], tmp_path / "database.db")
    code, out = _run_on_a_terminal(["certify", db, *FAST, "--workers", "1"])
    assert code == 0, out
    assert re.search(r"\] 6/6 pairs · [0-9.]+ pairs/s · ETA 0 s · opt 5", out), out
    db2 = copy_db(project[0], tmp_path / "db2.db")
    code, out = _run_on_a_terminal(["certify", db2, *FAST, "--workers", "1", "--overwrite", "-v"],
                                   interrupt_after="] 1/6 pairs")
    assert code == 130, out
    lines = out.replace("\r\n", "\n").split("\n")
    msg = [ln for ln in lines if "certinit: interrupted; finished pairs are saved" in ln]
    # the message starts its own line: nothing of the progress line before it
    assert len(msg) == 1 and msg[0].split("\r")[-1].lstrip("\x1b[K").startswith("certinit: interrupted"), out
    # debug log lines never share a line with the progress line
    assert all("pairs/s" not in ln.split("\r")[-1] for ln in lines if " DEBUG: " in ln.split("\r")[-1])


def test_reconstruct_verbose_prints_the_ranking_once(project, tmp_path):
    db = copy_db(project[0], tmp_path / "database.db")
    r = cli("-v", "reconstruct", db, project[2], tmp_path / "out", "--min-inliers", "10", "--min-tri-angle", "1")
    assert r.returncode in (0, 1), r.stderr
    cand = [ln.split("initial-pair candidate ", 1)[-1].strip() for ln in (r.stdout + r.stderr).splitlines()
            if ", score " in ln]
    assert cand and len(cand) == len(set(cand)), cand


def test_reprs_are_one_short_line(project, tmp_path):
    from certinit import choose_initial_pair, certify_project
    from certinit.runner.pair import CertifySettings

    db = copy_db(project[0], tmp_path / "database.db")
    res = certify_project(str(db), settings=CertifySettings(gap_tol=0.05), dry_run=True)
    ch = choose_initial_pair(str(db), min_inliers=10, min_tri_angle_deg=1.0, settings=CertifySettings(gap_tol=0.05))
    for obj, start in ((res, "ProjectResult(database.db, 6 pair(s)"), (ch, "InitialPairChoice(")):
        text = repr(obj)
        assert "\n" not in text and len(text) < 250 and text.startswith(start), text
    assert len(res.results) == 6 and ch.ranking  # the full data stays accessible


def test_audit_plots_through_the_cli_are_complete_pngs(project, tmp_path):
    """Issue 12 item 1: the CLI imports pycolmap (whose extension carries its own zlib) before matplotlib; with
    pillow 13 / matplotlib 3.11 the reported SIGABRT does not reproduce, this keeps the CLI's real path tested."""
    pytest.importorskip("matplotlib")
    PIL = pytest.importorskip("PIL.Image")
    db = copy_db(project[0], tmp_path / "database.db")
    plots = tmp_path / "plots"
    r = cli("audit", db, "--model", project[1], "--dry-run", "--no-progress", "--plots", plots, "--plots-worst", "2",
            "--images", "none", "--gap-tol", "0.05")
    assert r.returncode in (0, 1), r.stderr  # 1: a pair's ratio; no crash (a signal would be negative)
    pngs = sorted(plots.glob("*.png"))
    assert len(pngs) == 3 and (plots / "summary.png") in pngs, pngs  # 2 worst items + the summary
    for p in pngs:
        data = p.read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82"), p
        with PIL.open(p) as im:
            im.load()  # decodes every row: a truncated file raises
            assert im.size[0] > 400


# --------------------------------------------------------------------------------------
# Issue 29: every printed line true, and printed once
# --------------------------------------------------------------------------------------
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "real-projects.tar.xz"
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    if not SHARED.exists():
        pytest.skip(f"{SHARED} not found (the shared data lives beside the repository)")
    d = tmp_path_factory.mktemp("real29")
    subprocess.run(["tar", "xJf", str(SHARED), "-C", str(d)], check=True)
    return d


def _no_line_twice(r: subprocess.CompletedProcess) -> None:
    """No line on both stdout and stderr, none twice on one of them."""
    out, err = r.stdout.splitlines(), r.stderr.splitlines()
    both = [ln for ln in out if ln and any(ln in e for e in err)]
    assert not both, both
    for lines in (out, err):
        dup = [ln for ln, n in collections.Counter(lines).items() if ln and n > 1]
        assert not dup, dup


def test_global_summary_counts_as_certified_only_the_geometries_certinit_wrote(real, tmp_path):
    """bundler_et: certify writes 1 of its 31 pairs (the others AMBIGUOUS or INCONSISTENT keep COLMAP's row); the
    global summary says 1 certified by certinit, 30 COLMAP's own, and warns about the 30."""
    db = copy_db(real / "bundler_et" / "database.db", tmp_path / "database.db")
    c = cli("certify", db, "--no-progress", "--extent-max-cubes", "5000")  # the counts are checked, not the extents
    assert c.returncode == 0, c.stderr
    assert "wrote 1 geometry" in c.stdout and "geometries" not in c.stdout, c.stdout
    con = sqlite3.connect(db)
    written = con.execute("SELECT count(*) FROM certinit_certificates WHERE geometry_written = 1").fetchone()[0]
    pairs = con.execute("SELECT count(*) FROM certinit_certificates").fetchone()[0]
    con.close()
    assert written == 1 and pairs == 31
    (tmp_path / "images").mkdir()
    r = cli("reconstruct", db, tmp_path / "images", tmp_path / "out", "--mapper", "global")
    assert r.returncode == 0, r.stderr
    assert f"relative poses of 31 pairs: {written} certified by certinit, {31 - written} COLMAP's own" in r.stdout
    assert f"(certified poses for {written} of 31 pairs)" in r.stdout, r.stdout
    assert f"{31 - written} of 31 pairs are not certified (28 AMBIGUOUS, 2 INCONSISTENT)" in r.stderr, r.stderr
    assert "certified init)" not in r.stdout + r.stderr
    _no_line_twice(r)


def test_global_mapping_on_colmap_poses_is_not_called_certified(real, tmp_path):
    """kermit: every pair is AMBIGUOUS or INCONSISTENT, certinit writes none; the model is COLMAP's (issue 29: the
    summary said "43 certified ... (certified init)")."""
    db = copy_db(real / "kermit" / "database.db", tmp_path / "database.db")
    (tmp_path / "images").mkdir()
    # Certified first at the tests' extent budget (reconstruct certifies only the pairs without a certificate, at
    # the default 50 000 cubes, which take a minute here); the statuses do not depend on it.
    assert cli("certify", db, "--extent-max-cubes", "5000", "-q").returncode == 0
    r = cli("reconstruct", db, tmp_path / "images", tmp_path / "out", "--mapper", "global")
    assert r.returncode == 0, r.stderr
    assert "global mapping (COLMAP's own two-view geometries: certinit certified none of them)" in r.stdout
    assert "relative poses of 43 pairs: 0 certified by certinit, 43 COLMAP's own" in r.stdout, r.stdout
    assert "43 of 43 pairs are not certified (40 AMBIGUOUS, 3 INCONSISTENT)" in r.stderr, r.stderr
    assert "certified init)" not in r.stdout + r.stderr
    _no_line_twice(r)


def test_a_fallback_to_colmaps_initialisation_is_named_and_its_reason_printed_once(real, tmp_path):
    """kermit with a 10 ms time limit: every candidate ends TIME_LIMIT without a bounded region, so COLMAP's own
    initialisation runs; the summary says so and why. (With the default time limit the chooser uses kermit's
    tightest certified pair: tests/test_issue29_output.py, docs/benchmarks.md.)"""
    db = copy_db(real / "kermit" / "database.db", tmp_path / "database.db")
    (tmp_path / "images").mkdir()
    r = cli("reconstruct", db, tmp_path / "images", tmp_path / "out", "--time-limit", "0.01")
    assert r.returncode == 0, r.stderr
    summary = [ln for ln in r.stdout.splitlines() if ln.startswith("incremental mapping")]
    assert len(summary) == 1 and r.stdout.strip() == summary[0], r.stdout
    assert summary[0].startswith("incremental mapping (COLMAP's own initialisation: no certified initial pair "
                                 "(of 10 candidate(s): 10 without a bounded certified region)): 11/11 images"), summary
    assert "certified init)" not in r.stdout + r.stderr and "initial pair kermit" not in r.stdout
    # the long rejection text (every candidate and why), once in all
    assert (r.stdout + r.stderr).count("no initial pair among 10 candidate(s) passes") == 1, r.stderr
    assert "images registered" not in r.stderr  # the summary: on stdout only
    _no_line_twice(r)


def test_restore_says_what_it_did(tmp_path):
    """Never certified: nothing to restore; certified and audited, --keep-audit: rows back, the audit kept, not
    byte-identical; then restore: the audit dropped and the file byte for byte as before."""
    orig = SAMPLE / "database.db"
    db = copy_db(orig, tmp_path / "database.db")
    r = cli("restore", db)
    assert r.returncode == 0 and r.stdout.strip() == (
        f"{db}: nothing to restore: no certinit tables (never certified, or restored already)"), r.stdout
    assert cli("certify", db, "--pair", "1", "2", "--no-progress", "-q").returncode == 0
    assert cli("audit", db, "--model", SAMPLE / "gt", "--pairs", "1 2", "--images", "none", "--no-progress",
               "-q").returncode == 0
    r = cli("restore", db, "--keep-audit")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ("restored 1 two-view geometry; dropped certinit_backup, certinit_certificates; "
                                "certinit_audit kept (--keep-audit), so the file is not byte for byte as before")
    r = cli("restore", db, "--keep-audit")
    assert "nothing to restore" in r.stdout and "certinit_audit kept (--keep-audit)" in r.stdout, r.stdout
    r = cli("restore", db)
    assert r.stdout.strip() == ("restored 0 two-view geometries; dropped certinit_audit; the file is byte for byte "
                                "as before certinit's first write"), r.stdout
    assert db.read_bytes() == orig.read_bytes()
    r = cli("restore", db)
    assert "nothing to restore" in r.stdout and "byte for byte" not in r.stdout


def test_restore_without_the_byte_copy_does_not_claim_the_bytes(tmp_path):
    db = copy_db(SAMPLE / "database.db", tmp_path / "database.db")
    assert cli("certify", db, "--pair", "1", "2", "--no-progress", "-q").returncode == 0
    os.unlink(str(db) + ".certinit-before")
    r = cli("restore", db)
    assert r.stdout.strip() == ("restored 1 two-view geometry; dropped certinit_backup, certinit_certificates; no "
                                "byte copy to put back: the rows are as before, the file's bytes are not"), r.stdout


# ------------------------------------------------------------------------------------------------------------
# issue 29 item 9: the smaller leftovers
# ------------------------------------------------------------------------------------------------------------
REPO = Path(__file__).resolve().parents[1]


def test_docs_do_not_cite_shared_files_as_if_in_the_repository():
    """``../shared/...`` is beside the repository, not in it: the docs say so in words instead of a path."""
    for doc in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        text = doc.read_text(encoding="utf-8")
        assert "../shared/" not in text, f"{doc.name} cites ../shared/ as a repository path"


def test_report_help_does_not_call_a_read_only_file_bad_input(project, tmp_path):
    h = cli("report", "--help").stdout
    line2 = next(ln for ln in h.splitlines() if ln.strip().startswith("2 "))
    assert "read-only file works" in line2 and "read-only file," not in line2, line2
    db = copy_db(project[0], tmp_path / "ro.db")
    os.chmod(db, 0o444)
    r = cli("report", db)  # it only reads: a read-only file is fine
    assert r.returncode == 0, r.stderr


def test_strict_help_and_docs_agree_on_time_limit():
    h = " ".join(cli("reconstruct", "--help").stdout.split())
    strict = h[h.index("--strict Fail"):][:400]
    assert "TIME_LIMIT certificate counts when its region is bounded" in strict, strict
    doc = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    row = next(ln for ln in doc.splitlines() if ln.startswith("| `--strict`"))
    assert "`TIME_LIMIT`, counts when its region is bounded" in row and "no output directory it created" in row, row
    assert "certified OPTIMAL" not in strict  # the old help: a TIME_LIMIT pair passes too


def test_a_failed_strict_run_leaves_no_output_directory(real, tmp_path):
    """kermit with a 10 ms time limit: no candidate has a bounded region, so --strict fails (exit 1) without a
    directory."""
    db = copy_db(real / "kermit" / "database.db", tmp_path / "database.db")
    (tmp_path / "images").mkdir()
    out = tmp_path / "never" / "sparse"
    r = cli("reconstruct", db, tmp_path / "images", out, "--strict", "--candidates", "1", "--time-limit", "0.01")
    assert r.returncode == 1, r.stderr
    assert "no initial pair among 1 candidate(s) passes" in r.stderr
    assert not out.exists()
    kept = tmp_path / "existing"
    kept.mkdir()
    r = cli("reconstruct", db, tmp_path / "images", kept, "--strict", "--candidates", "1", "--time-limit",
            "0.01")
    assert r.returncode == 1 and kept.is_dir()  # a directory the user made is left alone


def test_verbose_logs_pixels_beside_radians(project):
    r = cli("certify", project[0], "--dry-run", "--no-progress", "-v", "--overwrite")
    assert r.returncode in (0, 1), r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "DEBUG: pair " in ln and " rad (" in ln]
    assert lines, r.stderr
    assert all(re.search(r"rad \([\d.]+ / [\d.]+ px at f = [\d.]+ px", ln) for ln in lines), lines


def test_certify_extents_says_how_many_extents_met_the_tolerance(tmp_path):
    """``certify --extents``: the summary counts the pairs whose extents the stage refined to the tolerance (or
    capped) and those the time limit ended, and every row carries its achieved extents."""
    import shutil
    import sqlite3
    from click.testing import CliRunner
    from certinit_cli.main import main

    db = tmp_path / "database.db"
    shutil.copy(Path(__file__).resolve().parents[1] / "sample_data" / "database.db", db)
    res = CliRunner().invoke(main, ["certify", str(db), "--extents", "--extent-time-limit", "2", "--no-progress",
                                    "--pair", "camera000001_frame000000.png", "camera000002_frame000001.png"])
    assert res.exit_code == 0, res.output
    assert "extents of 1 pair: " in res.output and "ended by a budget" in res.output
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    row = con.execute("SELECT rotation_extent_deg, rotation_extent_achieved_deg, extents_complete "
                      "FROM certinit_certificates").fetchone()
    con.close()
    assert row[1] is not None and 0 <= row[1] <= row[0] and row[2] in (0, 1)


def test_the_extent_budget_default_is_the_librarys():
    """certify --extent-max-cubes defaults to the budget of the API and of CertifySettings (one number)."""
    from certinit.relative_pose import EXTENT_MAX_CUBES
    from certinit.runner.pair import CertifySettings
    from certinit_cli.main import certify

    opt = next(p for p in certify.params if p.name == "extent_max_cubes")
    assert opt.default == EXTENT_MAX_CUBES == CertifySettings().extent_max_cubes
