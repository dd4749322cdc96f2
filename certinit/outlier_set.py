"""The certified largest consistent set of a pair (docs/method.md §10): which correspondences some calibrated pose
fits within τ, the most of them, with a proof that no pose fits more (or the best bound a budget reached).

Frames follow pycolmap: ``cam2_from_cam1`` maps camera-1 coordinates to camera-2 coordinates, x2 = R x1 + t with
|t| = 1. Angles are radians; indices are rows of the rays given to :func:`certinit.certify_relative_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

import certinit._core as _core
from .certificate import CertificateStatus


@dataclass(frozen=True)
class OutlierSet:
    """What the outlier search proved (``certify_relative_pose(..., max_outliers=K)``).

    ``cam2_from_cam1`` fits every correspondence of ``kept`` within τ (``tau_rad``; each exact error, recomputed
    with points in front of both cameras, is in ``errors_rad``), and no pose fits more than ``max_inliers_bound``
    correspondences within τ. ``status``: OPTIMAL when ``len(kept) == max_inliers_bound`` (the count is the
    maximum), INCONSISTENT when no pose fits all but ``max_outliers`` of them (then the bound is below
    N − max_outliers), or the limit that ended the search (the bound still holds, only looser)."""

    status: CertificateStatus
    kept: np.ndarray
    """Indices (ascending) of the correspondences with exact error ≤ τ at ``cam2_from_cam1``."""
    removed: np.ndarray
    """Indices (ascending) of the others: the matches that break the pair at τ."""
    max_inliers_bound: int
    """Proven: no relative pose fits more than this many correspondences within τ."""
    cam2_from_cam1: Any  # pycolmap.Rigid3d, unit translation
    rotation: np.ndarray
    translation: np.ndarray
    errors_rad: np.ndarray
    """(N,) exact errors (radians) of every correspondence at ``cam2_from_cam1``."""
    tau_rad: float
    max_outliers: Optional[int]
    """The cap K given (poses violating more than K were not searched for)."""
    cubes_tested: int
    initial_count: int
    """Correspondences the start (8-point samples scored at τ, polished) fitted."""
    elapsed_s: float
    """Seconds of the outlier search (the kept set's certificate not included)."""
    bound_from_bounding_pass: bool = False

    @property
    def kept_count(self) -> int:
        return int(self.kept.shape[0])

    @property
    def outlier_count(self) -> int:
        """Correspondences removed (violated at τ by the returned pose)."""
        return int(self.removed.shape[0])

    @property
    def complete(self) -> bool:
        """The kept count is proven maximal (``kept_count == max_inliers_bound``)."""
        return self.kept_count == self.max_inliers_bound

    @property
    def num_correspondences(self) -> int:
        return int(self.errors_rad.shape[0])

    @classmethod
    def from_engine(cls, out: _core.OutlierResult, tau_rad: float, max_outliers: Optional[int]) -> "OutlierSet":
        import pycolmap

        rot = np.asarray(out.R, dtype=np.float64)
        translation = -rot @ np.asarray(out.c, dtype=np.float64)
        return cls(
            status=CertificateStatus(out.status),
            kept=np.asarray(out.kept, dtype=np.int64), removed=np.asarray(out.removed, dtype=np.int64),
            max_inliers_bound=int(out.max_count_bound),
            cam2_from_cam1=pycolmap.Rigid3d(pycolmap.Rotation3d(rot), translation), rotation=rot,
            translation=translation, errors_rad=np.asarray(out.errors, dtype=np.float64), tau_rad=float(tau_rad),
            max_outliers=max_outliers, cubes_tested=int(out.cubes_tested), initial_count=int(out.initial_count),
            elapsed_s=float(out.seconds), bound_from_bounding_pass=bool(out.bound_from_bounding_pass),
        )

    def __repr__(self) -> str:
        return (f"OutlierSet({self.status.name}, kept {self.kept_count} of {self.num_correspondences}, "
                f"bound {self.max_inliers_bound}, removed {self.removed.tolist()}, {self.elapsed_s:.2f} s)")
