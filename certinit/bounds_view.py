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


#: An extent (degrees) at or above this bounds nothing: 180° is every rotation angle and every angle between
#: directions. The engine reports π for a region it never bounded (the search stopped at a witness, or a cube it
#: could not analyse); the tools then say "not bounded", never a number.
UNBOUNDED_EXTENT_DEG = 179.99

NOT_BOUNDED = "not bounded"


def extent_bounded(deg: Optional[float]) -> bool:
    """True when ``deg`` (a region's proven extent, degrees) is a bound that says something (finite, < 180°)."""
    return deg is not None and math.isfinite(deg) and deg < UNBOUNDED_EXTENT_DEG


def fmt_extent(deg: Optional[float], fmt: str = ".2f", *, unit: str = "°", missing: str = "not computed") -> str:
    """A region's extent for a printed line: ``"1.23°"``, ``"not bounded"`` (180° or more: the region was never
    bounded), or ``missing`` (None or NaN: no region was computed)."""
    if deg is None or not math.isfinite(deg):
        return missing
    if deg >= UNBOUNDED_EXTENT_DEG:
        return NOT_BOUNDED
    return f"{format(deg, fmt)}{unit}"
