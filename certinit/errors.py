"""Exceptions raised by certinit's public API. Messages are one line and name the offending input."""


class CertinitError(Exception):
    """Base class of certinit's own errors."""


class InputError(CertinitError, ValueError):
    """Bad input: wrong shape, non-finite or zero values, inconsistent arrays."""


class TooFewCorrespondencesError(InputError):
    """Fewer correspondences than the relative pose needs (5)."""
