"""Input checks shared by the certify functions: one-line :class:`InputError` messages naming the input."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from .errors import InputError

logger = logging.getLogger("certinit")

#: Rays whose norm differs from 1 by more than this are "not unit".
UNIT_NORM_TOLERANCE = 1e-6


def check_rays(name: str, rays: Any, normalize: bool) -> np.ndarray:
    arr = np.asarray(rays, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3), got {arr.shape}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} non-finite rows (first: row {int(np.argmax(bad))})")
    norms = np.linalg.norm(arr, axis=1)
    if (norms == 0).any():
        raise InputError(f"{name} has a zero ray at row {int(np.argmax(norms == 0))}")
    off = np.abs(norms - 1.0) > UNIT_NORM_TOLERANCE
    if off.any():
        if not normalize:
            raise InputError(f"{name} row {int(np.argmax(off))} is not a unit vector (norm {norms[off][0]:.6g})")
        logger.debug("%s: normalising %d non-unit rays", name, int(off.sum()))
    return np.ascontiguousarray(arr / norms[:, None])

