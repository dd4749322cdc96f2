"""``certinit report --plots DIR``: the certified regions' extents as a user would rather see them than read them.

``extents.png``: for every pair with a region, its proven rotation and baseline-direction extents (the certificate's
bounds) against the extents poses were actually found at (the extent stage, ``certify --extents``), by status, with
the diagonal (proven = reached) and the tolerance (10 %, or 0.25° / 1°) the stage stops at; pairs whose region was
bounded without the stage are drawn at the foot of the panel (their reached extent is unknown). Degrees, log scale.
"""

from __future__ import annotations

import os
from typing import Any, Dict, List, Sequence

from ..bounds_view import extent_bounded
from ..plotting import pyplot

#: the extent stage's tolerance (relpose/extent_stage.rs): proven ≤ reached + max(10 %, absolute), degrees
_TOLERANCE_DEG = {"rotation": 0.25, "translation": 1.0}
_COLOURS = {"OPTIMAL": "tab:green", "AMBIGUOUS": "tab:orange"}


def write_report_plots(rows: Sequence[Dict[str, Any]], directory: str) -> List[str]:
    """Write ``extents.png`` into ``directory`` (created if missing) from certificate rows
    (:func:`certinit.read_certificates`); returns the paths written (none when no row has a bounded region)."""
    with_region = [r for r in rows if extent_bounded(r.get("rotation_extent_deg"))
                   or extent_bounded(r.get("translation_extent_deg"))]
    if not with_region:
        return []
    plt = pyplot()
    os.makedirs(directory, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, kind, label in ((axes[0], "rotation", "rotation"), (axes[1], "translation", "baseline direction")):
        proven_key, reached_key = f"{kind}_extent_deg", f"{kind}_extent_achieved_deg"
        pts = [(r[reached_key], r[proven_key], r["status"]) for r in with_region
               if r.get(reached_key) is not None and extent_bounded(r.get(proven_key))]
        bare = [r[proven_key] for r in with_region
                if r.get(reached_key) is None and extent_bounded(r.get(proven_key))]
        values = [v for p in pts for v in p[:2] if v > 0] + [v for v in bare if v > 0]
        lo = max(min(values, default=0.01) / 2, 1e-3)
        hi = max(values, default=1.0) * 2
        for status in sorted({p[2] for p in pts}):
            xs = [max(p[0], lo) for p in pts if p[2] == status]
            ys = [max(p[1], lo) for p in pts if p[2] == status]
            ax.scatter(xs, ys, s=14, color=_COLOURS.get(status, "tab:gray"), label=f"{status} ({len(xs)})")
        if bare:
            ax.scatter([lo] * len(bare), [max(v, lo) for v in bare], s=14, marker="<", color="tab:blue",
                       label=f"no extent stage ({len(bare)}): proven only")
        grid = [lo * (hi / lo) ** (k / 50) for k in range(51)]
        ax.plot(grid, grid, color="black", lw=0.8, label="proven = reached")
        a = _TOLERANCE_DEG[kind]
        ax.plot(grid, [g + max(0.1 * g, a) for g in grid], color="black", lw=0.8, ls="--",
                label=f"tolerance (10 % or {a:g}°)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.yaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel(f"{label}: farthest pose found with error ≤ L [deg]")
        ax.set_ylabel(f"{label}: proven extent [deg]")
        ax.set_title(f"{label} extent of the certified region")
        ax.legend(fontsize=7, loc="upper left")
    n = len(with_region)
    fig.suptitle(f"{n} pair{'s' if n != 1 else ''} with a bounded region", fontsize=10)
    fig.tight_layout()
    path = os.path.join(directory, "extents.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]
