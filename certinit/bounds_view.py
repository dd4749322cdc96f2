"""Shared read-only views of a pair's certified bounds (radians) and their pixel equivalents."""

from __future__ import annotations

import math
from typing import Optional


class BoundsInPixels:
    """Mixin for records with ``upper_bound_rad``, ``lower_bound_rad`` (radians, None when unknown) and
    ``focal_px`` (pixels, None when the cameras have no focal length)."""

    upper_bound_rad: Optional[float]
    lower_bound_rad: Optional[float]
    focal_px: Optional[float]

    @property
    def gap_rad(self) -> Optional[float]:
        if self.upper_bound_rad is None or self.lower_bound_rad is None:
            return None
        return self.upper_bound_rad - self.lower_bound_rad

    def px(self, angle_rad: Optional[float]) -> Optional[float]:
        """An angle as a distance on the image plane of focal length ``focal_px``: tan(angle)·f, pixels."""
        if angle_rad is None or self.focal_px is None:
            return None
        return math.tan(angle_rad) * self.focal_px

    @property
    def upper_bound_px(self) -> Optional[float]:
        return self.px(self.upper_bound_rad)

    @property
    def lower_bound_px(self) -> Optional[float]:
        return self.px(self.lower_bound_rad)
