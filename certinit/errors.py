"""Exceptions raised by certinit's public API. Messages are one line and name the offending input.

The COLMAP-project errors (:class:`ProjectError` and the database's) are also importable from
:mod:`certinit.colmap.reader`, where they were defined first."""


from contextlib import contextmanager
from typing import Iterator

import certinit._core as _core


class CertinitError(Exception):
    """Base class of certinit's own errors."""


class InputError(CertinitError, ValueError):
    """Bad input: wrong shape, non-finite or zero values, inconsistent arrays."""


@contextmanager
def engine_input() -> Iterator[None]:
    """``with engine_input(): _core.f(...)``: the engine's typed input error (``certinit._core.InputError``)
    re-raised as :class:`InputError`, with the engine's one-line message."""
    try:
        yield
    except _core.InputError as e:
        raise InputError(str(e)) from None


class TooFewCorrespondencesError(InputError):
    """Fewer correspondences than the relative pose needs (5)."""


class ExplainError(CertinitError):
    """A one-line problem with one pair's input (unknown image, the same image twice, no verified geometry, too few
    correspondences: :func:`certinit.colmap.pairs.read_pair`) or with explain's (a missing image file)."""


class ProjectError(CertinitError):
    """Base of the COLMAP-project errors the CLI reports as one line (``exit_code``)."""

    exit_code = 2


class DatabaseError(ProjectError, ValueError):
    """The file is missing, not SQLite, not a COLMAP database, or unreadable."""

    exit_code = 2


class DatabaseLockedError(ProjectError):
    """Another process holds a lock on the database."""

    exit_code = 3


class DatabaseWriteError(ProjectError):
    """Writing failed in the storage (disk full, I/O error); the transaction was rolled back."""

    exit_code = 4
