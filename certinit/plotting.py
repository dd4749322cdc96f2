"""The one way certinit's plots get matplotlib: imported on first use (never at import time, so the package
runs without it), with the non-interactive ``Agg`` backend; a missing matplotlib is a one-line
:class:`~certinit.errors.CertinitError`."""

from __future__ import annotations

from typing import Any

from .errors import CertinitError

#: the message when matplotlib is missing (``certinit audit --plots``)
NEEDS_MATPLOTLIB = "plots need matplotlib: pip install 'certinit[plot]'"


def pyplot(needs: str = NEEDS_MATPLOTLIB) -> Any:
    """``matplotlib.pyplot`` on the ``Agg`` backend; raises :class:`CertinitError` with ``needs`` (one line) when
    matplotlib is not installed."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise CertinitError(needs) from e
    return plt
