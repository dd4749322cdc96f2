"""``certinit explain``: why one pair got the certificate it got (docs/cli.md).

The room's modules, by role: :mod:`certinit.explain.run` certifies the pair again, in memory, and fills the record
(:func:`explain_pair`, :func:`write_outputs`); :mod:`certinit.explain.report` the record (:class:`PairExplanation`,
its text and JSON); :mod:`certinit.explain.plots` draws it (matplotlib and OpenCV imported only inside its
functions). This package re-exports the public names of the first two.
"""

from .report import DEFAULT_WORST, PairExplanation, PhaseRow, RegionSample
from ..errors import ExplainError
from .run import explain_pair, rotation_angle_deg, sample_region, write_outputs

__all__ = ["DEFAULT_WORST", "PairExplanation", "PhaseRow", "RegionSample", "ExplainError", "explain_pair",
           "rotation_angle_deg", "sample_region", "write_outputs"]
