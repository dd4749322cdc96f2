"""Which pose a certified pair's database row holds after certinit: the refined one, COLMAP's own, or the L∞ one.

A user's database never gets worse (docs/database.md, "The written pose"). For a pair the write policy passes:

* ``refined`` is written when it fits the inliers better in least squares than the row's stored pose (or the row
  has none): the robust least-squares pose inside the certified region (:mod:`certinit.refined_pose`);
* ``colmap``: COLMAP's stored pose is inside the certified region (exact L∞ error ≤ L, within the proven extents)
  and fits at least as well: the row is kept byte for byte, and recorded as certified;
* ``colmap_outside_region``: COLMAP's stored pose fits better but lies *outside* the region: the least-squares
  evidence says the region is set by a few worst inliers, not by the bulk. Replacing the row would make it worse
  by certinit's own measure, so it is kept as it was and recorded as **not** certified (the reason says why);
* ``linf``: no refinement (``refine=False``, or no region): the L∞-optimal pose, as before.

Poses are compared by the same robust least-squares cost on the same correspondences
(:class:`certinit.refined_pose.PoseCost`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .refined_pose import (PoseCost, RefinedPose, angle_between_baselines_deg, angle_between_rotations_deg,
                           pose_cost)

#: costs within this relative difference are a tie (the refinement's own convergence tolerance is ~1e-8): a tie
#: keeps the stored row, byte for byte
COST_TIE_REL = 1e-6

REFINED = "refined"
COLMAP = "colmap"
LINF = "linf"
#: the row kept as COLMAP stored it, not certified (its pose fits better but lies outside the region)
COLMAP_OUTSIDE = "colmap_outside_region"


@dataclass(frozen=True)
class StoredPoseCheck:
    """The row's stored pose measured against a certificate: its costs (same scale and residual as the
    refinement) and its distances from the L∞ pose (degrees)."""

    cost: PoseCost
    rotation_from_linf_deg: float
    translation_from_linf_deg: float

    def in_region(self, level_rad: float, rotation_extent_deg: float, translation_extent_deg: float) -> bool:
        """Exact L∞ error ≤ L and within both proven extents."""
        return (self.cost.max_error_rad <= level_rad and self.rotation_from_linf_deg <= rotation_extent_deg
                and self.translation_from_linf_deg <= translation_extent_deg)


def check_stored(pose: tuple, rays1: np.ndarray, rays2: np.ndarray, refined: RefinedPose, linf_rotation: np.ndarray,
                 linf_translation: np.ndarray) -> StoredPoseCheck:
    """Measure the row's stored pose ``(R, t)`` as the refinement measured its own (same residual and scale)."""
    R, t = np.asarray(pose[0], float), np.asarray(pose[1], float)
    cost = pose_cost(R, t, np.ascontiguousarray(rays1, np.float64), np.ascontiguousarray(rays2, np.float64),
                     refined.cost.noise, refined.cost.residual == "sampson")
    return StoredPoseCheck(cost=cost, rotation_from_linf_deg=angle_between_rotations_deg(linf_rotation, R),
                           translation_from_linf_deg=angle_between_baselines_deg(linf_rotation, linf_translation,
                                                                                 R, t))


@dataclass(frozen=True)
class WriteChoice:
    """``pose``: ``"refined"``, ``"linf"`` (a new row is written), ``"colmap"`` (the stored row kept, certified) or
    ``"colmap_outside_region"`` (the stored row kept, not certified); ``reason``: why, in words (None when the
    refined pose is written)."""

    pose: str
    reason: Optional[str]

    @property
    def writes_row(self) -> bool:
        return self.pose in (REFINED, LINF)

    @property
    def certified(self) -> bool:
        return self.pose != COLMAP_OUTSIDE


def _px(angle_rad: float, focal_px: float) -> str:
    return f"{math.tan(angle_rad) * focal_px:.2f} px"


def choose(refined: Optional[RefinedPose], stored: Optional[StoredPoseCheck], *, level_rad: float,
           rotation_extent_deg: float, translation_extent_deg: float, focal_px: float) -> WriteChoice:
    """The :class:`WriteChoice` for a pair whose certificate passed the write policy (module docstring)."""
    if refined is None:
        return WriteChoice(LINF, "the L∞-optimal pose (no refinement)")
    if stored is None:
        return WriteChoice(REFINED, None)
    c_s, c_r = stored.cost.robust_cost, refined.cost.robust_cost
    if not c_s <= c_r * (1.0 + COST_TIE_REL):
        return WriteChoice(REFINED, None)
    if stored.in_region(level_rad, rotation_extent_deg, translation_extent_deg):
        return WriteChoice(COLMAP, f"COLMAP's stored pose is inside the certified region (L∞ "
                                   f"{_px(stored.cost.max_error_rad, focal_px)} ≤ L = {_px(level_rad, focal_px)}) "
                                   f"and fits as well in least squares (cost {c_s:.4f} ≤ {c_r:.4f}): kept as stored")
    return WriteChoice(COLMAP_OUTSIDE,
                       f"COLMAP's stored pose fits the inliers better in least squares (cost {c_s:.4f} < {c_r:.4f}) "
                       f"but lies outside the certified region (L∞ {_px(stored.cost.max_error_rad, focal_px)} vs "
                       f"L = {_px(level_rad, focal_px)}, {stored.rotation_from_linf_deg:.2f}° / "
                       f"{stored.translation_from_linf_deg:.2f}° from the L∞ pose): a few worst inliers set the "
                       "region; the row is kept as it was, not certified")
