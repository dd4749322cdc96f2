"""The Dask options of ``certinit certify`` and ``certinit audit`` (issue 14): connecting to an existing cluster.

``--scheduler ADDRESS`` / ``--scheduler-file FILE`` follow Dask's own conventions (``dask scheduler``,
``dask worker``, dask-jobqueue, any deployment). ``distributed`` is imported only when one of them is given.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Any, Iterator, Optional

import click

#: exit code of a Dask scheduler that cannot be reached or was lost (committed batches are kept)
EXIT_CLUSTER = 5
EXIT_CLUSTER_LINE = ("the Dask scheduler cannot be reached or was lost (--scheduler/--scheduler-file); "
                     "committed batches are kept, run the same command to continue")

cluster_options = [
    click.option("--scheduler", "scheduler", metavar="ADDRESS", default=None,
                 help="Run on the Dask cluster of this scheduler (e.g. tcp://host:8786; needs "
                      "pip install 'certinit[dask]'). This process reads the database, ships the bearings in "
                      "tasks of ~--task-seconds of work and writes every result itself; workers never open the "
                      "database. --workers is then the tasks in flight per worker thread, --threads defaults to 1."),
    click.option("--scheduler-file", "scheduler_file", type=click.Path(dir_okay=False, path_type=str),
                 default=None, help="Like --scheduler, with the address read from a Dask scheduler file "
                                    "(dask scheduler --scheduler-file FILE)."),
    click.option("--scheduler-timeout", type=click.FloatRange(0, min_open=True), default=10.0, show_default=True,
                 help="Seconds to wait for the Dask scheduler (and for --scheduler-file to appear)."),
    click.option("--task-seconds", type=click.FloatRange(0, min_open=True), default=2.0, show_default=True,
                 help="With a Dask scheduler: seconds of engine work per task (measured as the run goes)."),
]


def with_cluster_options(f):
    for o in reversed(cluster_options):
        f = o(f)
    return f


def _quiet_dask_logging(verbose: int) -> None:
    """distributed's own log lines (reconnect tracebacks, worker restarts) only with -v: its loggers set their
    own levels (dask config), so every one of them is set."""
    level = logging.WARNING if verbose > 0 else logging.CRITICAL
    for name in ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]:
        logging.getLogger(name).setLevel(level)


@contextlib.contextmanager
def dask_client(scheduler: Optional[str], scheduler_file: Optional[str], timeout_s: float,
                verbose: int) -> Iterator[Any]:
    """A ``distributed.Client`` for the options (closed at the end), or None without them."""
    if scheduler is None and scheduler_file is None:
        yield None
        return
    if scheduler is not None and scheduler_file is not None:
        raise click.UsageError("--scheduler and --scheduler-file are mutually exclusive")
    from certinit.runner.cluster import close_quietly, connect, require_distributed

    require_distributed()  # one line (exit 2) when missing: pip install 'certinit[dask]'
    _quiet_dask_logging(verbose)
    client = connect(scheduler, scheduler_file, timeout_s=timeout_s)
    _quiet_dask_logging(verbose)  # loggers created while connecting
    try:
        yield client
    finally:
        close_quietly(client)
