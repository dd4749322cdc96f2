"""``certinit explain DATABASE --pair NAME1 NAME2 --out DIR [--images DIR]``: why one pair got its certificate.

Self-contained (registered by one line in main.py): the library work is :mod:`certinit.explain`; this module only
parses options, configures the ``certinit`` logger and maps errors to one-line messages and exit codes
(docs/cli.md). Never writes to the database.
"""

from __future__ import annotations

import errno
import logging
import sqlite3
import sys
from typing import Optional, Tuple

import click

EPILOG = "\n".join([
    "\b",
    "Exit codes (errors: one line on stderr, 'certinit: error: <file>: <problem>'):",
    "  0    explained (whatever the pair's status)",
    "  2    bad input: missing or unreadable database, unknown image, a pair without a verified geometry, "
    "a missing image file, bad option",
    "  3    the database is locked by another process",
    "  4    writing the output failed (disk full, I/O error)",
    "  130  interrupted (Ctrl-C)",
])


def _fail(msg: str, code: int) -> None:
    click.echo(f"certinit: error: {msg}", err=True)
    sys.exit(code)


def _setup_logging(quiet: int, verbose: int) -> None:
    obj = click.get_current_context().find_root().obj or {}
    quiet, verbose = quiet + obj.get("quiet", 0), verbose + obj.get("verbose", 0)
    level = max(logging.DEBUG, min(logging.INFO - 10 * verbose + 10 * quiet, logging.ERROR))
    log = logging.getLogger("certinit")
    log.setLevel(level)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("certinit: %(message)s" if level > logging.DEBUG
                                           else "%(asctime)s certinit %(levelname)s: %(message)s"))
    log.handlers[:] = [handler]
    log.propagate = False
    try:
        import pycolmap
        pycolmap.logging.minloglevel = 2
    except Exception:  # pragma: no cover
        pass


@click.command("explain", epilog=EPILOG)
@click.argument("database", type=click.Path(dir_okay=True, path_type=str))
@click.option("--pair", "pair", type=(str, str), required=True, metavar="NAME1 NAME2",
              help="The pair to explain (image names or ids, either order).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=str), required=True,
              help="Directory for verdict.txt, explain.json and the PNGs (created if needed).")
@click.option("--images", "images_dir", type=click.Path(path_type=str), default=None,
              help="Image directory: also draw the worst correspondences and their epipolar curves over both "
                   "images (epipolar.png; needs opencv-python-headless).")
@click.option("--worst", type=click.IntRange(1), default=10, show_default=True,
              help="Worst correspondences listed and drawn.")
@click.option("--time-limit", type=click.FloatRange(0, min_open=True), default=None,
              help="Seconds for the re-certification (default: the pair's stored setting, else 60).")
@click.option("--threads", type=click.IntRange(1), default=None, help="Engine threads (default: all cores).")
@click.option("--max-outliers", type=click.IntRange(min=0), default=None,
              help="K: when the pair's UB is above tau, also find the certified largest set of its matches that some "
                   "pose fits within tau (poses violating at most K; docs/method.md 10) and name the removed matches "
                   "and their errors (default: the pair's stored setting, else none).")
@click.option("--no-plots", is_flag=True, help="Write verdict.txt and explain.json only (no matplotlib).")
@click.option("--no-region-sample", is_flag=True,
              help="Skip sampling the region's boundary (faster; the proven extents are still reported).")
@click.option("-q", "--quiet", count=True, help="Less output (repeatable).")
@click.option("-v", "--verbose", count=True, help="More output (repeatable).")
def explain(database: str, pair: Tuple[str, str], out_dir: str, images_dir: Optional[str], worst: int,
            time_limit: Optional[float], threads: Optional[int], max_outliers: Optional[int], no_plots: bool,
            no_region_sample: bool, quiet: int, verbose: int) -> None:
    """Explain one pair's certificate: its verdict (OPTIMAL / AMBIGUOUS / INCONSISTENT and why), the search
    phases (cubes and volume), the certified region in two views, the error profile and, with --images, the worst
    correspondences with their epipolar curves. The pair is certified again in memory with its stored settings;
    the database is only read."""
    _setup_logging(quiet, verbose)
    from certinit.colmap.reader import ProjectError
    from certinit.colmap.access import sqlite_error
    from certinit.errors import CertinitError

    try:
        if not no_plots:
            from certinit.explain.plots import NEEDS_MATPLOTLIB
            from certinit.plotting import pyplot
            pyplot(NEEDS_MATPLOTLIB)  # fail early (exit 2) when matplotlib is missing
        from certinit.explain import explain_pair, write_outputs
        if images_dir is not None:
            import os
            if not os.path.isdir(images_dir):
                raise CertinitError(f"{images_dir}: not a directory (--images)")
        ex = explain_pair(database, pair[0], pair[1], time_limit_s=time_limit, threads=threads,
                          region_sample=not no_region_sample, max_outliers=max_outliers)
        if images_dir is not None:
            from certinit.explain.plots import check_images
            check_images((ex.name1, ex.name2), images_dir)
        paths = write_outputs(ex, out_dir, images_dir=images_dir, plots=not no_plots, worst=worst)
    except ProjectError as e:
        _fail(str(e), e.exit_code)
    except CertinitError as e:
        _fail(str(e), 2)
    except sqlite3.Error as e:
        err = sqlite_error(database, e, "reading")
        _fail(str(err), getattr(err, "exit_code", 2))
    except OSError as e:
        code = 4 if e.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT) else 2
        _fail(f"{e.filename or out_dir}: {e.strerror or e}", code)
    except KeyboardInterrupt:
        click.echo("certinit: interrupted", err=True)
        sys.exit(130)
    if quiet == 0:
        click.echo(ex.text(worst), nl=False)
        click.echo(f"wrote {len(paths)} file(s) to {out_dir}: " + ", ".join(ex.files), err=True)
    sys.exit(0)
