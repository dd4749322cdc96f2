"""Pieces shared by every certificate certinit issues: the status enum, search statistics and the bounds'
derived quantities (gap, relative gap, pixel equivalents). Angles are radians."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import certinit._core as _core


class CertificateStatus(enum.Enum):
    """How the search ended."""

    OPTIMAL = "optimal"
    """Every rotation cube was pruned: UB − LB is within the gap tolerance."""
    TIME_LIMIT = "time_limit"
    """The time limit ended the search; the bounds are valid but the gap may exceed the tolerance."""
    CUBE_LIMIT = "cube_limit"
    """The cube budget ended the search; the bounds are valid, the gap may exceed the tolerance."""
    RESOLUTION_LIMIT = "resolution_limit"
    """Some cube reached the smallest size without being decided; the bounds are valid."""
    INCONSISTENT = "inconsistent"
    """Proven: no pose fits every used correspondence within the consistency level τ (LB ≥ τ)."""
    AMBIGUOUS = "ambiguous"
    """A witness: a pose of exactly recomputed error ≤ the region level lies beyond a region threshold from the
    returned one. The bounds are certified as for OPTIMAL; the gap is closed (the certificate's ``gap_reached``)
    unless the search was told to stop at the first witness (``stop_if_ambiguous``, ``certify --decide-only``)."""
    NUMERICAL_ERROR = "numerical_error"
    """The exact error of the returned pose is not a number: nothing is certified (the lower bound is 0)."""

    @property
    def gap_reached(self) -> bool:
        """The status itself says the gap was closed (OPTIMAL). An AMBIGUOUS certificate says it in its own
        ``gap_reached`` field."""
        return self is CertificateStatus.OPTIMAL

    @property
    def is_final(self) -> bool:
        """A decision (optimal, inconsistent or ambiguous), not a limit that ended the search."""
        return self in (CertificateStatus.OPTIMAL, CertificateStatus.INCONSISTENT, CertificateStatus.AMBIGUOUS)

    @property
    def is_limit(self) -> bool:
        """A limit (time, cubes, resolution) ended the search: the bounds are valid, the gap may be wider."""
        return self in (CertificateStatus.TIME_LIMIT, CertificateStatus.CUBE_LIMIT, CertificateStatus.RESOLUTION_LIMIT)

    @classmethod
    def of(cls, name: Optional[str]) -> Optional["CertificateStatus"]:
        """The status a row stores as ``name`` (its ``status`` column, the member's name), or None for a row
        without an engine result (:data:`SKIPPED_STATUS`, :data:`FAILED_STATUS`) and for anything else."""
        return cls.__members__.get(name) if isinstance(name, str) else None


#: names of the final statuses (decisions), as stored in the database: OPTIMAL, INCONSISTENT, AMBIGUOUS
FINAL_STATUS_NAMES = tuple(s.name for s in CertificateStatus if s.is_final)
#: names of every status with an engine result (a pose and bounds), as stored: the decisions, the limits, then
#: NUMERICAL_ERROR
ENGINE_STATUS_NAMES = (FINAL_STATUS_NAMES + tuple(s.name for s in CertificateStatus if s.is_limit)
                       + (CertificateStatus.NUMERICAL_ERROR.name,))
#: the statuses of a row without an engine result (a certificate or audit row, as stored): not certified
SKIPPED_STATUS = "SKIPPED"
FAILED_STATUS = "FAILED"
#: every status a certificate row can hold, as stored, in the reports' order
ALL_STATUS_NAMES = ENGINE_STATUS_NAMES + (SKIPPED_STATUS, FAILED_STATUS)


@dataclass(frozen=True)
class PhaseStats:
    """Counts for one subdivision depth (a "phase" of the breadth-first search)."""

    depth: int
    half_side_rad: float
    tested: int
    pruned_strip: int
    pruned_lp: int
    pruned_lazy: int
    survived: int
    seconds: float
    examined_pruned: int = 0
    """Correspondences examined in pruned cubes (summed); with ``examined_feasible`` the cost driver."""
    examined_feasible: int = 0
    pruned_coupled: int = 0
    """Cubes the LP kept and the coupled first-order test pruned (docs/method.md §3.4)."""
    split_untested: int = 0
    """Cubes kept and split without a test (coarse depths where the test pruned nothing; not in ``tested``)."""

    @classmethod
    def from_engine(cls, p: _core.Phase) -> "PhaseStats":
        """From one phase of the native engine's result."""
        return cls(depth=p.depth, half_side_rad=p.half_side_rad, tested=p.tested, pruned_strip=p.pruned_strip,
                   pruned_lp=p.pruned_lp, pruned_lazy=p.pruned_lazy, survived=p.survived, seconds=p.seconds,
                   examined_pruned=p.examined_pruned, examined_feasible=p.examined_feasible,
                   pruned_coupled=p.pruned_coupled, split_untested=p.split_untested)


@dataclass(frozen=True)
class CoupledTestStats:
    """The coupled first-order test's work in a relative-pose search (docs/method.md §3.4) and its rare
    fallbacks; a fallback only keeps a cube the test could not decide."""

    tests: int
    pruned: int
    pruned_by_prefix: int
    """Pruned by the LP of the first correspondences alone (counted in ``pruned`` too)."""
    shrink_tests: int
    """Tests whose chart box was shrunk by the LP's own bound and solved again (Lemma 8′)."""
    shrink_pruned: int
    box_unproven: int
    """Tests that kept the cube because no chart box could be proven to hold the feasible set."""
    box_fallbacks: int
    """Box sides the clipping cuts alone could not prove (every cut was used)."""
    unverified_certificates: int
    """Infeasibility certificates the exact check rejected (the cube was kept)."""
    zeroth_order_fallbacks: int
    """Correspondences whose first-order rows failed their check (their zeroth-order cuts were used)."""
    correspondences: int = 0
    """Correspondences whose first-order rows were tried (``zeroth_order_fallbacks`` of them fell back)."""

    @classmethod
    def from_engine(cls, c: _core.CoupledStats) -> "CoupledTestStats":
        """From the native engine's counters."""
        return cls(tests=c.tests, pruned=c.pruned, pruned_by_prefix=c.pruned_by_prefix,
                   shrink_tests=c.shrink_tests, shrink_pruned=c.shrink_pruned, box_unproven=c.box_unproven,
                   box_fallbacks=c.box_fallbacks, unverified_certificates=c.unverified_certificates,
                   zeroth_order_fallbacks=c.zeroth_order_fallbacks, correspondences=c.correspondences)


@dataclass(frozen=True)
class SearchStats:
    cubes_tested: int
    phases: list[PhaseStats]
    initial_upper_bound_rad: float
    initial_seconds: float
    search_seconds: float
    upper_bound_improvements: int
    one_d_solves: int
    lower_bound_from_bounding_pass: bool
    coupled: CoupledTestStats | None = None
    """The relative pose's coupled test (None for the camera pose, which has none)."""
    coupled_by_depth: list[CoupledTestStats] = field(default_factory=list)
    """The same per depth of the cubes tested (index = depth, as ``phases[k].depth``; empty for the camera pose)."""

    @classmethod
    def from_engine(cls, out: _core.SearchResult) -> "SearchStats":
        """From the result object the native engine returns (relative or camera pose; the camera pose has no
        1-D solves: 0)."""
        return cls(
            cubes_tested=int(out.cubes_tested), phases=[PhaseStats.from_engine(p) for p in out.phases],
            initial_upper_bound_rad=float(out.initial_upper), initial_seconds=float(out.initial_seconds),
            search_seconds=float(out.search_seconds), upper_bound_improvements=int(out.upper_improvements),
            one_d_solves=int(out.one_d_solves) if isinstance(out, _core.RelativePoseResult) else 0,
            lower_bound_from_bounding_pass=bool(out.lower_from_bounding_pass),
            coupled=(CoupledTestStats.from_engine(out.coupled) if isinstance(out, _core.RelativePoseResult)
                     else None),
            coupled_by_depth=([CoupledTestStats.from_engine(c) for c in out.coupled_by_depth]
                              if isinstance(out, _core.RelativePoseResult) else []),
        )

    @property
    def pruned_by_strip_share(self) -> float:
        """Share of all pruned cubes that the paper's early-exit strip test alone pruned."""
        pruned = sum(p.pruned_strip + p.pruned_lp + p.pruned_lazy + p.pruned_coupled for p in self.phases)
        return sum(p.pruned_strip for p in self.phases) / pruned if pruned else 0.0

    @property
    def remaining_volume(self) -> list[float]:
        """Rotation volume (cubic radians, angle-axis) left alive after each phase."""
        return [p.survived * (2.0 * p.half_side_rad) ** 3 for p in self.phases]


class CertifiedBounds:
    """Mixin for certificates with ``upper_bound_rad`` and ``lower_bound_rad`` (radians)."""

    upper_bound_rad: float
    lower_bound_rad: float

    @property
    def gap_rad(self) -> float:
        return self.upper_bound_rad - self.lower_bound_rad

    @property
    def relative_gap(self) -> float:
        return self.gap_rad / self.upper_bound_rad if self.upper_bound_rad > 0 else 0.0

    @staticmethod
    def _px(angle_rad: float, focal_px: float) -> float:
        return math.tan(angle_rad) * focal_px

    def upper_bound_px(self, focal_px: float) -> float:
        """Upper bound as a distance on an image plane of focal length ``focal_px`` (tan(angle)·f)."""
        return self._px(self.upper_bound_rad, focal_px)

    def lower_bound_px(self, focal_px: float) -> float:
        return self._px(self.lower_bound_rad, focal_px)

    def gap_px(self, focal_px: float) -> float:
        return self.upper_bound_px(focal_px) - self.lower_bound_px(focal_px)
