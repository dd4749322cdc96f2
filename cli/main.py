"""``certinit`` command line (click).  Thin layer over the certinit library.

Exit codes (also in docs/cli.md and in every ``--help``):

* 0  success: every processed pair got a final status (OPTIMAL, AMBIGUOUS, INCONSISTENT) or was skipped with a reason
* 1  finished, but some pairs ended at a time/cube/resolution limit or failed (audit: --fail-above exceeded, or
     some items failed)
* 2  bad input: missing file, read-only database, not SQLite, not a COLMAP database, no verified pairs, bad pair
     or pairs file, bad option
* 3  the database is locked by another process (nothing written)
* 4  a write failed (disk full, I/O error): the transaction was rolled back, earlier batches are kept
* 5  the Dask scheduler (--scheduler, --scheduler-file) cannot be reached or was lost: earlier batches are kept
* 130 interrupted (Ctrl-C); everything finished before the interrupt is committed
"""

from __future__ import annotations

import errno
import logging
import sqlite3
import sys
from typing import Optional, Tuple, Union

import click
from certinit.audit import AuditSettings
from certinit.reconstruct import CHOOSER_SETTINGS
from certinit.runner.pair import CertifySettings, SearchSettings

#: the defaults of certify's options: the runner's settings, whose defaults are the engine's
#: (``certinit._core.RelativePoseSettings``) but for the absolute gap and τ in pixels (certinit/runner/pair.py)
CERTIFY_DEFAULTS = CertifySettings()
#: the search settings certify and audit share (gap_tol, gap_abs, time_limit_s)
SEARCH_DEFAULTS = SearchSettings()
#: the defaults of audit's own options
AUDIT_DEFAULTS = AuditSettings()

try:
    from .cluster_opts import EXIT_CLUSTER, EXIT_CLUSTER_LINE, dask_client, with_cluster_options
    from .progress import BarAwareHandler, ProgressLine
except ImportError:  # run as a script (python cli/main.py): its directory is on sys.path
    from cluster_opts import (EXIT_CLUSTER, EXIT_CLUSTER_LINE, dask_client,  # type: ignore[no-redef, import-not-found]
                              with_cluster_options)
    from progress import BarAwareHandler, ProgressLine  # type: ignore[no-redef, import-not-found]

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT, EXIT_LOCKED, EXIT_WRITE_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130

_EXIT_LINES = {
    0: "done",
    1: "done, but some pairs ended at a limit (TIME_LIMIT, CUBE_LIMIT, RESOLUTION_LIMIT) or FAILED",
    2: "bad input: missing, unreadable or read-only file, not a COLMAP database, bad option",
    3: "the database is locked by another process; nothing was written",
    4: "a write failed (disk full, I/O error); the database keeps every earlier commit",
    EXIT_CLUSTER: EXIT_CLUSTER_LINE,
    130: "interrupted (Ctrl-C); what finished is saved, run the same command to continue",
}


def exit_help(*codes: int, **special: str) -> str:
    """The 'Exit codes' epilog of a command's --help (``special``: ``c1="..."`` overrides a line)."""
    lines = ["\b", "Exit codes (errors: one line on stderr, 'certinit: error: <file>: <problem>'):"]
    for c in codes:
        lines.append(f"  {c:<4} {special.get(f'c{c}', _EXIT_LINES[c])}")
    return "\n".join(lines)


#: the handler the progress line registers with, so log records never land on the drawn line
_HANDLER = BarAwareHandler(sys.stderr)


def _progress(enabled: bool, describe, unit: str) -> ProgressLine:
    bar = ProgressLine(enabled, describe, unit=unit)
    if enabled:
        _HANDLER.bar = bar
    return bar


def _close_progress(bar: ProgressLine) -> None:
    bar.close()
    _HANDLER.bar = None


def _check_outputs(json_out, csv_out) -> None:
    """Refuse two outputs on stdout before any work is done (exit 2)."""
    if json_out == "-" and csv_out == "-":
        _fail("--json - and --csv - would both write to stdout; send one of them to a file", EXIT_BAD_INPUT)


def _write_json_csv(json_out, json_text, csv_out, write_csv) -> None:
    """Write ``json_text()`` to ``json_out`` and ``write_csv(file)`` to ``csv_out`` ("-" = stdout; None = skip)."""
    _check_outputs(json_out, csv_out)
    for out, write in ((json_out, lambda fh: fh.write(json_text() + "\n")), (csv_out, write_csv)):
        if not out:
            continue
        if out == "-":
            write(sys.stdout)
            continue
        try:
            with open(out, "w", newline="", encoding="utf-8") as fh:
                write(fh)
        except OSError as e:
            code = EXIT_WRITE_FAILED if e.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT) else EXIT_BAD_INPUT
            _fail(f"{out}: cannot write: {e.strerror or e}", code)


def _levels(quiet: int, verbose: int) -> Tuple[int, int]:
    """-q/-v of the command plus those given before it (``certinit -v certify``)."""
    obj = click.get_current_context().find_root().obj or {}
    return quiet + obj.get("quiet", 0), verbose + obj.get("verbose", 0)


def _setup_logging(quiet: int, verbose: int) -> None:
    level = logging.INFO - 10 * verbose + 10 * quiet
    level = max(logging.DEBUG, min(level, logging.ERROR))
    log = logging.getLogger("certinit")
    log.setLevel(level)
    _HANDLER.setFormatter(logging.Formatter("certinit: %(message)s" if level > logging.DEBUG
                                            else "%(asctime)s certinit %(levelname)s: %(message)s"))
    _HANDLER.setStream(sys.stderr)  # the stderr of this invocation (click's test runner swaps it)
    log.handlers[:] = [_HANDLER]
    log.propagate = False
    try:
        import pycolmap
        pycolmap.logging.minloglevel = 2  # glog: errors only
    except Exception:  # pragma: no cover
        pass


def _fail(msg: str, code: int) -> "None":
    click.echo(f"certinit: error: {msg}", err=True)
    sys.exit(code)


def _run(fn, database: Optional[str] = None):
    """Map library errors to one-line messages and exit codes."""
    from certinit.colmap.reader import ProjectError
    from certinit.colmap.access import sqlite_error
    from certinit.errors import CertinitError
    try:
        return fn()
    except ProjectError as e:
        _fail(str(e), e.exit_code)
    except CertinitError as e:
        _fail(str(e), EXIT_BAD_INPUT)
    except sqlite3.Error as e:  # an SQLite error the library did not classify: still one line, the right code
        err = sqlite_error(database or "database", e, "database access")
        _fail(str(err), getattr(err, "exit_code", EXIT_BAD_INPUT))
    except OSError as e:
        if e.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT):
            _fail(f"{e.filename or database}: write failed: {e.strerror}", EXIT_WRITE_FAILED)
        raise
    except KeyboardInterrupt:
        # on its own line: the progress line was closed (newline) before this
        click.echo("certinit: interrupted; finished pairs are saved, run the same command to continue", err=True)
        sys.exit(EXIT_INTERRUPTED)


verbosity = [
    click.option("-q", "--quiet", count=True, help="Less output (repeatable)."),
    click.option("-v", "--verbose", count=True, help="More output (repeatable)."),
]


def _verbosity(f):
    for o in reversed(verbosity):
        f = o(f)
    return f


@click.group(context_settings={"help_option_names": ["-h", "--help"]},
             epilog=exit_help(0, 1, 2, 3, 4, 5, 130))
@click.version_option(package_name="certinit", prog_name="certinit")
@click.option("-q", "--quiet", count=True, help="Less output (repeatable; also after the command).")
@click.option("-v", "--verbose", count=True, help="More output (repeatable; also after the command).")
@click.pass_context
def main(ctx: click.Context, quiet: int, verbose: int) -> None:
    """Certified L-infinity relative poses for the verified pairs of a COLMAP database."""
    ctx.obj = {"quiet": quiet, "verbose": verbose}


GAP_ABS_HELP = ("Absolute gap tolerance in radians, > 0: stop when UB - LB <= max(gap_abs, gap_tol * UB); "
                "1e-6 rad is ~0.001 px at f = 1000, the precision of float32 keypoints.")
GAP_TOL_HELP = "Relative gap tolerance: stop when UB - LB <= max(gap_abs, gap_tol * UB)."


@main.command(epilog=exit_help(0, 1, 2, 3, 4, 5, 130))
@click.argument("database", type=click.Path(dir_okay=True, path_type=str))
@click.option("--min-inliers", type=click.IntRange(0), default=CERTIFY_DEFAULTS.min_inliers, show_default=True,
              help="Only pairs with at least this many verified inlier matches (also the minimum after "
                   "dropping invalid points).")
@click.option("--pairs", "pairs_file", type=click.Path(path_type=str),
              help="Pairs file, one 'name1 name2' per line (COLMAP/hloc format).")
@click.option("--pair", "pair", type=(str, str), multiple=True, metavar="NAME1 NAME2",
              help="Certify this pair (image names or ids); repeatable.")
@click.option("--gap-tol", type=click.FloatRange(0, 1, min_open=True), default=CERTIFY_DEFAULTS.gap_tol,
              show_default=True,
              help=GAP_TOL_HELP)
@click.option("--gap", "gap_alias", type=click.FloatRange(0, 1, min_open=True), default=None, hidden=True,
              help="Deprecated spelling of --gap-tol.")
@click.option("--gap-abs", type=click.FloatRange(0, min_open=True), default=CERTIFY_DEFAULTS.gap_abs, show_default=True,
              help=GAP_ABS_HELP)
@click.option("--time-limit", type=click.FloatRange(0, min_open=True), default=CERTIFY_DEFAULTS.time_limit_s,
              show_default=True,
              help="Per-pair time limit in seconds.")
@click.option("--max-error-px", type=click.FloatRange(0, min_open=True), default=CERTIFY_DEFAULTS.max_error_px,
              show_default=True,
              help="τ, the verification threshold (COLMAP's default 4 px): a pair whose inliers provably fit no "
                   "calibrated pose within τ is INCONSISTENT.")
@click.option("--region-factor", type=click.FloatRange(1), default=CERTIFY_DEFAULTS.region_factor, show_default=True,
              help="The certified pose region holds every pose of L-infinity error <= this factor times the "
                   "optimum.")
@click.option("--max-rotation-extent-deg", type=click.FloatRange(0, 180, min_open=True),
              default=CERTIFY_DEFAULTS.max_rotation_extent_deg,
              show_default=True, help="A pose of the region farther than this in rotation makes the pair AMBIGUOUS.")
@click.option("--max-translation-extent-deg", type=click.FloatRange(0, 180, min_open=True),
              default=CERTIFY_DEFAULTS.max_translation_extent_deg,
              show_default=True,
              help="A pose of the region whose baseline direction is farther than this makes the pair AMBIGUOUS.")
@click.option("--write", "write", type=click.Choice(["pinned", "all"]), default=CERTIFY_DEFAULTS.write,
              show_default=True,
              help="Geometries written back: 'pinned' = only OPTIMAL pairs with UB <= tau and a region inside both "
                   "thresholds (every other pair keeps its COLMAP row); 'all' = every engine result.")
@click.option("--threads", type=click.IntRange(1), default=None,
              help="Engine threads per pair (default: 1 for small pairs, all cores for big ones; 1 with a Dask "
                   "scheduler).")
@click.option("--workers", type=click.IntRange(1), default=2, show_default=True,
              help="Pairs certified at the same time (with a Dask scheduler: tasks in flight per worker thread).")
@click.option("--batch-size", type=click.IntRange(1), default=32, show_default=True,
              help="Pairs per database transaction.")
@click.option("--demote", type=click.Choice(["inconsistent"]), default=None,
              help="Store every INCONSISTENT pair's row as COLMAP's DEGENERATE (only its config changes), so COLMAP's "
                   "mappers leave it out; 'certinit restore' puts it back. Off by default (docs/benchmarks.md: "
                   "whether leaving them out helps).")
@click.option("--max-outliers", type=click.IntRange(min=0), default=None,
              help="K: for every pair whose UB is above --max-error-px (INCONSISTENT, or a limit above tau), find the "
                   "certified largest set of its matches that some pose fits within tau, among poses violating at "
                   "most K (docs/method.md 10): the removed matches and their errors, the proven bound and the kept "
                   "set's certificate go to the row's outlier_*/kept_* columns (report and explain name them).")
@click.option("--repair", is_flag=True,
              help="With --max-outliers: write such a pair back (reversibly: 'certinit restore') with its kept matches "
                   "and the kept set's certified pose, when the kept set is proven maximal and its certificate is "
                   "OPTIMAL, within tau and pinned down (written_pose 'repaired').")
@click.option("--extents/--no-extents", default=CERTIFY_DEFAULTS.bound_extents, show_default=True,
              help="Bound every pair's certified region to within 10 % (or 0.25 deg / 1 deg) of poses found in it "
                   "(the extent stage, docs/method.md 8.6): proven and achieved extents, AMBIGUOUS pairs too. It "
                   "costs up to --extent-time-limit per pair (docs/benchmarks.md); --no-extents keeps the bounds "
                   "the search itself proved (an AMBIGUOUS region then stays not bounded).")
@click.option("--extent-time-limit", type=click.FloatRange(min=0), default=CERTIFY_DEFAULTS.extent_time_limit_s,
              show_default=True,
              help="The extent stage's budget per pair, seconds (within --time-limit); where it ends the stage, the "
                   "proven extents still hold, only looser (extents_complete 0).")
@click.option("--extent-max-cubes", type=click.IntRange(min=0), default=CERTIFY_DEFAULTS.extent_max_cubes,
              show_default=True,
              help="The extent stage's cube budget per pair. Unlike the time budget it ends the stage at the same "
                   "point on every machine, so the extents are reproducible; where it ends the stage, the proven "
                   "extents still hold, only looser (extents_complete 0). While an extent is not bounded yet (and "
                   "not past its cap) the stage goes on, up to 4 times the budget.")
@click.option("--decide-only", is_flag=True,
              help="The fast path: stop a pair at its first witness of ambiguity (AMBIGUOUS, its lower bound not "
                   "closed, often 0) and skip the extent stage (implies --no-extents). A verdict, not a certificate.")
@click.option("--dry-run", is_flag=True, help="Certify but write nothing (with --json/--csv: see which pairs would "
                                             "be written, and why not).")
@click.option("--json", "json_out", type=click.Path(path_type=str, allow_dash=True),
              help="Write every selected pair's account as JSON to FILE ('-' = stdout): status, bounds, extents, "
                   "whether its geometry is (with --dry-run: would be) written, which pose, and why not.")
@click.option("--csv", "csv_out", type=click.Path(path_type=str, allow_dash=True),
              help="The same per pair as CSV (every certificate column, then region, row, why_not_written).")
@click.option("--overwrite", is_flag=True,
              help="Re-certify pairs already certified with the same settings.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@with_cluster_options
@_verbosity
def certify(database: str, min_inliers: int, pairs_file: Optional[str], pair: Tuple[Tuple[str, str], ...],
            gap_tol: float, gap_alias: Optional[float], gap_abs: float, time_limit: float, max_error_px: float,
            region_factor: float,
            max_rotation_extent_deg: float, max_translation_extent_deg: float, write: str,
            threads: Optional[int], workers: int, batch_size: int, demote: Optional[str],
            max_outliers: Optional[int], repair: bool, extents: bool, extent_time_limit: float, extent_max_cubes: int,
            decide_only: bool, dry_run: bool, json_out: Optional[str], csv_out: Optional[str], overwrite: bool,
            no_progress: bool, scheduler: Optional[str],
            scheduler_file: Optional[str], scheduler_timeout: float, task_seconds: float, quiet: int,
            verbose: int) -> None:
    """Certify every verified pair of DATABASE and write the pinned-down geometries and every certificate back.

    Each pair ends OPTIMAL (the certified optimum, its region pinned down), AMBIGUOUS (the certified optimum too,
    but poses beyond a region threshold fit as well: its region's extents say how far), INCONSISTENT (no calibrated
    pose fits within --max-error-px), or at a limit. Every status but INCONSISTENT carries a certified lower bound
    and, with the extent stage (default), the bounded extents of its region."""
    _check_outputs(json_out, csv_out)
    if repair and max_outliers is None:
        raise click.UsageError("--repair needs --max-outliers K (the outlier search whose kept matches it writes)")
    quiet, verbose = _levels(quiet, verbose)
    _setup_logging(quiet, verbose)
    if gap_alias is not None:
        gap_tol = gap_alias
    from certinit.runner.pair import AMBIGUOUS, CERTIFIED, FAILED, GAP_NOT_REACHED, INCONSISTENT, SKIPPED
    from certinit.runner.project import certify_project

    settings = CertifySettings(gap_tol=gap_tol, gap_abs=gap_abs, time_limit_s=time_limit, min_inliers=min_inliers,
                               max_error_px=max_error_px, region_factor=region_factor,
                               max_rotation_extent_deg=max_rotation_extent_deg,
                               max_translation_extent_deg=max_translation_extent_deg, write=write, demote=demote,
                               max_outliers=max_outliers, repair=repair, bound_extents=extents and not decide_only,
                               extent_time_limit_s=extent_time_limit, extent_max_cubes=extent_max_cubes,
                               stop_if_ambiguous=decide_only)
    progress = _progress(not no_progress and quiet == 0 and sys.stderr.isatty(), lambda c: (
        f"opt {c[CERTIFIED]} amb {c[AMBIGUOUS]} inc {c[INCONSISTENT]} at a limit {c[GAP_NOT_REACHED]} "
        f"fail {c[FAILED]} skip {c[SKIPPED]}"), unit="pairs")

    def go():
        try:
            with dask_client(scheduler, scheduler_file, scheduler_timeout, verbose) as client:
                return certify_project(database, settings=settings, pairs=list(pair) if pair else None,
                                       pairs_file=pairs_file, workers=workers, threads=threads, dry_run=dry_run,
                                       overwrite=overwrite, batch_size=batch_size, progress=progress,
                                       log_every_s=float("inf") if progress.enabled else 5.0, client=client,
                                       task_seconds=task_seconds)
        finally:
            _close_progress(progress)

    res = _run(go, database)
    c = res.counts()
    what = "would write" if dry_run else "wrote"
    wp = res.written_pose_counts()
    geometries = (wp["refined"] + wp["linf"] + wp["repaired"] if dry_run
                  else res.geometries_written - wp["demoted"])
    kept = []
    if wp["colmap"]:
        kept.append(f"{wp['colmap']} kept as stored (certified: COLMAP's pose is inside the region and fits as well)")
    if wp["colmap_outside_region"]:
        kept.append(f"{wp['colmap_outside_region']} kept as stored, not certified (COLMAP's pose fits better but lies "
                    "outside the region)")
    staged = [r for r in res.results if r.extents_complete is not None]
    if staged:
        done = sum(1 for r in staged if r.extents_complete)
        capped = sum(1 for r in staged if r.rotation_extent_capped or r.translation_extent_capped)
        kept.append(f"extents of {plural(len(staged), 'pair')}: {done} within the tolerance or capped "
                    f"({capped} capped), {len(staged) - done} ended by a budget (their proven extents hold, "
                    "looser)")
    if wp["repaired"]:
        kept.append(f"{wp['repaired']} repaired (written with their kept matches, --repair)")
    if wp["demoted"]:
        kept.append(f"{wp['demoted']} INCONSISTENT {'row' if wp['demoted'] == 1 else 'rows'} "
                    f"{'would be ' if dry_run else ''}demoted to DEGENERATE (--demote inconsistent)")
    click.echo(f"{plural(len(res.results), 'pair')} processed in {res.elapsed_s:.1f} s "
               f"({res.pairs_per_second:.2f} pairs/s): optimal {c[CERTIFIED]}, ambiguous {c[AMBIGUOUS]}, "
               f"inconsistent {c[INCONSISTENT]}, at a limit {c[GAP_NOT_REACHED]}, failed {c[FAILED]}, "
               f"skipped {c[SKIPPED]}; {len(res.already_done)} already done; {what} "
               f"{plural(geometries, 'geometry', 'geometries')}" + "".join(f"; {k}" for k in kept),
               err=quiet > 0 or json_out == "-" or csv_out == "-")
    if json_out or csv_out:
        from certinit.runner import report as rep
        rows = res.certificate_rows
        _write_json_csv(json_out, lambda: rep.to_json(rep.pairs_account(rows, dry_run=dry_run)), csv_out,
                        lambda fh: rep.write_csv(rows, fh))
    sys.exit(EXIT_INCOMPLETE if (c[GAP_NOT_REACHED] or c[FAILED]) else EXIT_OK)


@main.command(epilog=exit_help(0, 2, 3, 4, c0="done (also when there are no certificates yet)",
                                c2="bad input: missing or unreadable file, not a COLMAP database, bad option (a "
                                   "read-only file works: report only reads)",
                                c4="writing --json/--csv failed (disk full, I/O error)"))
@click.argument("database", type=click.Path(dir_okay=True, path_type=str))
@click.option("--json", "json_out", type=click.Path(path_type=str, allow_dash=True),
              help="Write the summary as JSON to FILE ('-' = stdout).")
@click.option("--csv", "csv_out", type=click.Path(path_type=str, allow_dash=True),
              help="Write every certificate row as CSV to FILE ('-' = stdout).")
@click.option("--worst", type=click.IntRange(0), default=10, show_default=True,
              help="Number of worst pairs to list.")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False, path_type=str),
              help="Write extents.png into DIR: every pair's proven extents against the farthest poses found in "
                   "its region (certify --extents), by status.")
@_verbosity
def report(database: str, json_out: Optional[str], csv_out: Optional[str], worst: int,
           plots_dir: Optional[str], quiet: int, verbose: int) -> None:
    """Summarize the certificates stored in DATABASE (reads only: the file and its directory stay as they were)."""
    _check_outputs(json_out, csv_out)
    quiet, verbose = _levels(quiet, verbose)
    _setup_logging(quiet, verbose)
    from certinit.runner import report as rep
    from certinit.colmap.writer import read_certificates

    rows = _run(lambda: read_certificates(database), database)
    s = rep.summarize(rows, worst=worst)
    _write_json_csv(json_out, lambda: rep.to_json(s), csv_out, lambda fh: rep.write_csv(rows, fh))
    if not rows:
        click.echo(f"{database}: no certificates (run 'certinit certify' first)", err=True)
    elif json_out != "-" and csv_out != "-" and quiet == 0:
        click.echo(rep.format_text(s))
    if plots_dir and rows:
        from certinit.runner.report_plots import write_report_plots

        paths = _run(lambda: write_report_plots(rows, plots_dir), plots_dir)
        if quiet == 0:
            click.echo(f"wrote {len(paths)} plot(s) to {plots_dir}" if paths
                       else "no plot written: no pair has a bounded region", err=True)


@main.command(epilog=exit_help(0, 2, 3, 4, c0="done (also when there was nothing to restore)",
                                c4="the write failed (disk full, I/O error); rolled back, nothing changed"))
@click.argument("database", type=click.Path(dir_okay=True, path_type=str))
@click.option("--keep-audit", is_flag=True, help="Keep the certinit_audit table (the results of 'certinit audit').")
@_verbosity
def restore(database: str, keep_audit: bool, quiet: int, verbose: int) -> None:
    """Put back every two-view geometry certinit replaced and drop the certinit tables."""
    quiet, verbose = _levels(quiet, verbose)
    _setup_logging(quiet, verbose)
    from certinit.colmap.writer import restore as do_restore

    res = _run(lambda: do_restore(database, keep_audit=keep_audit), database)
    if quiet == 0:
        click.echo(restore_line(database, res))


def plural(n: int, noun: str, many: Optional[str] = None) -> str:
    """``1 geometry``, ``2 geometries``: ``many`` is the plural when it is not ``noun + 's'``."""
    return f"{n} {noun if n == 1 else (many or noun + 's')}"


def restore_line(database: str, res) -> str:
    """What ``restore`` did, in one line, every part of it true (a :class:`certinit.colmap.writer.RestoreResult`)."""
    if res.nothing_done:
        if res.audit_kept:
            return (f"{database}: nothing to restore: no certinit_backup or certinit_certificates table (never "
                    "certified, or restored already); certinit_audit kept (--keep-audit)")
        return f"{database}: nothing to restore: no certinit tables (never certified, or restored already)"
    parts = [f"restored {plural(res.rows, 'two-view geometry', 'two-view geometries')}",
             "dropped " + ", ".join(res.tables_dropped) if res.tables_dropped else "no certinit table to drop"]
    if res.audit_kept:
        parts.append("certinit_audit kept (--keep-audit), so the file is not byte for byte as before")
    if res.bytes_restored:
        parts.append("the file is byte for byte as before certinit's first write")
    elif res.byte_copy is not None and not res.audit_kept:
        parts.append(f"the database changed since certinit's first write, so the rows are back but not the bytes "
                     f"(the byte copy {res.byte_copy} is left as it was)")
    elif res.byte_copy is None:
        parts.append("no byte copy to put back: the rows are as before, the file's bytes are not")
    return "; ".join(parts)


@main.command(epilog=exit_help(
    0, 1, 2, 3, 4, 130, c0="every image of the database registered",
    c1="finished, but not every image registered (or no initial pair passes, with --strict)",
    c2="bad input (also a read-only database: COLMAP's mappers open it read-write)"))
@click.argument("database", type=click.Path(dir_okay=True, path_type=str))
@click.argument("images", type=click.Path(path_type=str))
@click.argument("output", type=click.Path(path_type=str))
@click.option("--mapper", type=click.Choice(["incremental", "global"]), default="incremental", show_default=True,
              help="pycolmap incremental mapping, or global mapping (GLOMAP).")
@click.option("--init", "init", type=click.Choice(["certified", "colmap"]), default="certified", show_default=True,
              help="certified: seed with the certified initial pair (incremental; COLMAP's own initialisation "
                   "when none passes, unless --strict) / map the poses certinit certified and wrote, COLMAP's own "
                   "for every other pair (global); colmap: COLMAP's own initialisation / geometries.")
@click.option("--init-pair", type=(str, str), default=None, metavar="NAME1 NAME2",
              help="Force the initial pair (image names or ids).")
@click.option("--candidates", type=click.IntRange(1), default=10, show_default=True,
              help="Initial pair: consider the N pairs with the most inliers.")
@click.option("--min-tri-angle", type=click.FloatRange(0), default=None,
              help="Initial pair: minimum median triangulation angle in degrees (default: COLMAP's 16).")
@click.option("--min-inliers", type=click.IntRange(0), default=None,
              help="Initial pair: minimum inlier matches (default: COLMAP's 100).")
@click.option("--max-rotation-extent-deg", type=click.FloatRange(0, 180, min_open=True),
              default=CERTIFY_DEFAULTS.max_rotation_extent_deg,
              show_default=True,
              help="Initial pair: candidates whose certified region lies within this rotation extent (and the baseline "
                   "one) rank first; if none does, the tightest candidate is used and the log says so.")
@click.option("--max-translation-extent-deg", type=click.FloatRange(0, 180, min_open=True),
              default=CERTIFY_DEFAULTS.max_translation_extent_deg,
              show_default=True, help="Initial pair: the same threshold for the baseline direction.")
@click.option("--time-limit", type=click.FloatRange(0, min_open=True), default=CHOOSER_SETTINGS.time_limit_s,
              show_default=True,
              help="Per-pair certification time limit in seconds (on-demand certification).")
@click.option("--single-model", is_flag=True, help="Stop after the first model (multiple_models = False).")
@click.option("--drop", type=click.Choice(["inconsistent"]), default=None,
              help="Leave the pairs whose certificate is INCONSISTENT out of the mapping (on a temporary copy, stored "
                   "as DEGENERATE; global mapping certifies the pairs without a certificate first). Off by default.")
@click.option("--strict", is_flag=True,
              help="Fail (exit 1) when no candidate passes the initial-pair criteria (COLMAP's, not INCONSISTENT, "
                   "a certified pose whose region is bounded; an AMBIGUOUS or TIME_LIMIT certificate counts when its "
                   "region is bounded). Default: fall back to COLMAP's own initialisation and say why. A failed run "
                   "leaves no output directory it created.")
@_verbosity
def reconstruct(database: str, images: str, output: str, mapper: str, init: str,
                init_pair: Optional[Tuple[str, str]], candidates: int, min_tri_angle: Optional[float],
                min_inliers: Optional[int], max_rotation_extent_deg: float, max_translation_extent_deg: float,
                time_limit: float, single_model: bool, drop: Optional[str], strict: bool, quiet: int,
                verbose: int) -> None:
    """Reconstruct DATABASE with pycolmap into OUTPUT/<model>, starting from certified geometry."""
    quiet, verbose = _levels(quiet, verbose)
    _setup_logging(quiet, verbose)
    import pycolmap
    from certinit.reconstruct import reconstruct as do_reconstruct

    if mapper == "incremental":
        # the chooser's: to the gap past a witness, with the extent stage (every candidate gets proven extents)
        settings = CertifySettings(**{**CHOOSER_SETTINGS.as_dict(), "time_limit_s": time_limit})
    else:
        # global mapping certifies the pairs without a certificate as certify would, at the chooser's looser gap
        settings = CertifySettings(gap_tol=CHOOSER_SETTINGS.gap_tol, time_limit_s=time_limit)
    opts: Union[pycolmap.IncrementalPipelineOptions, pycolmap.GlobalPipelineOptions]
    if mapper == "incremental":
        opts = pycolmap.IncrementalPipelineOptions()
        opts.extract_colors = False
        if min_tri_angle is not None:
            opts.mapper.init_min_tri_angle = min_tri_angle
        if min_inliers is not None:
            opts.mapper.init_min_num_inliers = min_inliers
    else:
        opts = pycolmap.GlobalPipelineOptions()
    if single_model:
        opts.multiple_models = False
    res = _run(lambda: do_reconstruct(database, images, output, options=opts, init=init, mapper=mapper,
                                      init_pair=init_pair,
                                      choose_options={"candidates": candidates,
                                                      "max_rotation_extent_deg": max_rotation_extent_deg,
                                                      "max_translation_extent_deg": max_translation_extent_deg},
                                      settings=settings, strict=strict, drop=drop), database)
    if quiet == 0:
        # The result, once, on stdout; diagnostics (a fallback and why, pairs not certified) were logged once on
        # stderr. With -v the ranking of the candidates is in the log (once, as the chooser judges them).
        click.echo(res.summary())
    sys.exit(EXIT_OK if res.num_registered == res.num_images else EXIT_INCOMPLETE)


@main.command(epilog=exit_help(
    0, 1, 2, 3, 4, 5, 130, c0="done: no item above --fail-above, none FAILED",
    c1="done, but some item's ratio exceeds --fail-above, or some items FAILED"))
@click.argument("database", required=False, type=click.Path(dir_okay=True, path_type=str))
@click.option("--database", "database_opt", type=click.Path(dir_okay=True, path_type=str), hidden=True,
              help="Deprecated spelling of the DATABASE argument.")
@click.option("--model", required=True, type=click.Path(path_type=str),
              help="The model directory (e.g. sparse/0; binary or text).")
@click.option("--pairs", "pairs_spec", default="all", show_default=True,
              help="Pairs to audit: 'all', 'none', a pairs file (one 'name1 name2' per line), or comma-separated "
                   "items 'NAME1 NAME2' (one pair) or 'NAME' (every pair with that image); names or ids.")
@click.option("--images", "images_spec", default="all", show_default=True,
              help="Images to audit: 'all', 'none', a file (one name per line) or comma-separated names or ids.")
@click.option("--min-inliers", type=click.IntRange(0), default=AUDIT_DEFAULTS.min_inliers, show_default=True,
              help="Pairs: at least this many verified inlier matches in the database.")
@click.option("--json", "json_out", type=click.Path(path_type=str, allow_dash=True),
              help="Write the summary (with every item) as JSON to FILE ('-' = stdout).")
@click.option("--csv", "csv_out", type=click.Path(path_type=str, allow_dash=True),
              help="Write every item with all columns as CSV to FILE ('-' = stdout).")
@click.option("--fail-above", type=click.FloatRange(1.0), default=None,
              help="Exit with code 1 when any item's ratio (model error / certified lower bound) exceeds RATIO.")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False, path_type=str),
              help="Write summary.png and a PNG for each of the --plots-worst worst items into DIR "
                   "(needs matplotlib).")
@click.option("--plots-worst", type=click.IntRange(0), default=12, show_default=True,
              help="Per-item PNGs: this many items with the largest ratio (0 = summary only).")
@click.option("--time-limit", type=click.FloatRange(0, min_open=True), default=SEARCH_DEFAULTS.time_limit_s,
              show_default=True, help="Per-item certification time limit in seconds.")
@click.option("--gap-tol", type=click.FloatRange(0, 1, min_open=True), default=SEARCH_DEFAULTS.gap_tol,
              show_default=True, help=GAP_TOL_HELP)
@click.option("--gap-abs", type=click.FloatRange(0, min_open=True), default=SEARCH_DEFAULTS.gap_abs, show_default=True,
              help=GAP_ABS_HELP + " Errors below it count as optimal in the ratio.")
@click.option("--region-tol", type=click.FloatRange(0), default=AUDIT_DEFAULTS.region_tol, show_default=True,
              help="Pairs: the near-optimal rotation region is {R : best error with R <= UB * (1 + region_tol)}.")
@click.option("--workers", type=click.IntRange(1), default=2, show_default=True,
              help="Items audited at the same time (with a Dask scheduler: tasks in flight per worker thread).")
@click.option("--threads", type=click.IntRange(1), default=1, show_default=True,
              help="Engine threads per item.")
@click.option("--worst", type=click.IntRange(0), default=10, show_default=True,
              help="Number of worst items listed.")
@click.option("--dry-run", is_flag=True, help="Audit and print, but write nothing into the database.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@with_cluster_options
@_verbosity
def audit(database: Optional[str], database_opt: Optional[str], model: str, pairs_spec: str, images_spec: str,
          min_inliers: int, json_out: Optional[str], csv_out: Optional[str], fail_above: Optional[float],
          plots_dir: Optional[str], plots_worst: int, time_limit: float, gap_tol: float, gap_abs: float,
          region_tol: float, workers: int, threads: int, worst: int, dry_run: bool, no_progress: bool,
          scheduler: Optional[str], scheduler_file: Optional[str], scheduler_timeout: float, task_seconds: float,
          quiet: int, verbose: int) -> None:
    """Audit the poses of an existing COLMAP model (--model) built from DATABASE against certified
    L-infinity optima."""
    if database is None or database_opt is not None:
        if database is not None and database_opt is not None and database != database_opt:
            raise click.UsageError("DATABASE given twice (argument and --database) with different values")
        database = database or database_opt
    if database is None:
        raise click.UsageError("Missing argument 'DATABASE'.")
    _check_outputs(json_out, csv_out)
    quiet, verbose = _levels(quiet, verbose)
    _setup_logging(quiet, verbose)
    from certinit import audit as aud
    from certinit.certificate import FAILED_STATUS

    settings = aud.AuditSettings(gap_tol=gap_tol, gap_abs=gap_abs, time_limit_s=time_limit,
                                 min_inliers=min_inliers, region_tol=region_tol)
    progress = _progress(not no_progress and quiet == 0 and sys.stderr.isatty(), lambda c: (
        f"<=1% {c['within_1pct']} <=10% {c['within_10pct']} <=2x {c['within_2x']} "
        f">2x {c['above_2x']} not audited {c['not_audited']}"), unit="items")

    def go():
        if plots_dir:
            from certinit.plotting import pyplot
            pyplot()  # fail early (exit 2) when matplotlib is missing
        try:
            with dask_client(scheduler, scheduler_file, scheduler_timeout, verbose) as client:
                return aud.audit_reconstruction(database, model, pairs=pairs_spec, images=images_spec,
                                                settings=settings, workers=workers, threads=threads,
                                                store=not dry_run, keep_data=bool(plots_dir), progress=progress,
                                                log_every_s=float("inf") if progress.enabled else 5.0,
                                                client=client, task_seconds=task_seconds)
        finally:
            _close_progress(progress)

    res = _run(go, database)
    to_stdout = json_out == "-" or csv_out == "-"
    _write_json_csv(json_out, lambda: aud.to_json(res.summary(worst=worst)), csv_out,
                    lambda fh: aud.write_csv(res, fh))
    if plots_dir:
        from certinit.audit.plots import write_plots
        paths = _run(lambda: write_plots(res, plots_dir, worst=plots_worst), plots_dir)
        if quiet == 0:
            click.echo(f"wrote {len(paths)} plot(s) to {plots_dir}", err=True)
    if quiet == 0:
        text = aud.format_table(res, worst=worst)
        stored = "not stored (--dry-run)" if dry_run else f"{res.rows_written} row(s) stored in certinit_audit"
        text += (f"\n{len(res.items)} item(s) in {res.elapsed_s:.1f} s; {stored}")
        click.echo(text, err=to_stdout)
    failed = [it for it in res.items if it.status == FAILED_STATUS]
    bad = res.exceeding(fail_above) if fail_above is not None else []
    if bad and quiet < 2:
        click.echo(f"certinit: {len(bad)} item(s) above ratio {fail_above:g}: "
                   + ", ".join(it.label for it in sorted(bad, key=lambda it: -it.ratio)[:10]), err=True)
    if failed and quiet < 2:
        click.echo(f"certinit: {len(failed)} item(s) FAILED: " + ", ".join(it.label for it in failed[:10]), err=True)
    sys.exit(EXIT_INCOMPLETE if bad or failed else EXIT_OK)


try:  # certinit explain (issue 15): its own module
    from .explain_cmd import explain as _explain
except ImportError:  # run as a script (python cli/main.py)
    from explain_cmd import explain as _explain  # type: ignore[no-redef, import-not-found]
main.add_command(_explain)

if __name__ == "__main__":  # pragma: no cover
    main()
