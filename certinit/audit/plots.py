"""Plots of an audit (``certinit audit --plots DIR``); needs matplotlib (the ``plot`` extra).

* one PNG for each of the ``worst`` items with the largest ratio (a real project has thousands of items): the
  model's L∞ error next to the certified LB and UB as labelled bars (pixels when the camera has a focal length,
  else milliradians); for pairs also
  - the surviving rotation region: angle-axis offsets (degrees) of the certificate's surviving cube centres
    from the certified rotation, ``log(R_cube · R*ᵀ)``, projected on two planes, with the model's rotation
    marked (a certificate that reached its gap has no survivors; the panel says so), and
  - the best known error along the geodesic from the certified rotation (s = 0) to the model's rotation
    (s = 1): at each rotation the smaller of the engine's fixed-rotation witness cost (exact, achieved) and,
    at s = 1, the model's own error, with the region level UB·(1 + region_tol) and LB marked;
* ``summary.png``: model error against LB for every item (log-log, lines for ratios 1, 1.1 and 2) and the
  histogram of ratios.
"""

from __future__ import annotations

import math
import os
import re
from typing import List, Optional, Tuple

import numpy as np

from ..plotting import pyplot
from .item import PAIR, AuditItem
from .report import AuditResult, worst_first

#: per-item PNGs written by default (``certinit audit --plots-worst``)
DEFAULT_PLOTS_WORST = 12


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def item_filename(it: AuditItem) -> str:
    if it.kind == PAIR:
        return f"pair_{it.image_id1}_{it.image_id2}_{_safe(it.name1)}__{_safe(it.name2 or '')}.png"
    return f"image_{it.image_id1}_{_safe(it.name1)}.png"


def _unit(it: AuditItem):
    if it.focal_px:
        f = float(it.focal_px)
        return (lambda a: math.tan(a) * f), "px"
    return (lambda a: a * 1e3), "mrad"


def geodesic_profile(it: AuditItem, num: int = 25, s_max: float = 1.25) -> Optional[np.ndarray]:
    """(num, 2) array of (s, best known error in rad) along R(s) = exp(s·log(R_model R*ᵀ)) R* for a pair item
    kept with ``keep_data``; None otherwise."""
    if it.kind != PAIR or it.certificate is None or it.rays is None or it.model_pose is None:
        return None
    from scipy.spatial.transform import Rotation

    Ro = np.asarray(it.certificate.rotation, float)
    Rm = np.asarray(it.model_pose.rotation.matrix(), float)
    w = Rotation.from_matrix(Rm @ Ro.T).as_rotvec()
    r1, r2 = (np.ascontiguousarray(a, np.float64) for a in it.rays)
    from .verdicts import best_error_with_rotation
    c_opt = -Ro.T @ np.asarray(it.certificate.translation, float)
    out = []
    prev = None
    for s in np.linspace(-0.25, s_max, num):
        R = np.ascontiguousarray(Rotation.from_rotvec(s * w).as_matrix() @ Ro)
        cands = [c_opt] + ([prev] if prev is not None else [])
        best, prev = best_error_with_rotation(R, r1, r2, cands)
        out.append((s, best))
    return np.array(out)


def plot_item(it: AuditItem, path: str) -> str:
    """Write the item's PNG to ``path``; returns ``path``."""
    plt = pyplot()
    conv, unit = _unit(it)
    pair = it.kind == PAIR and it.certificate is not None
    fig, axes = plt.subplots(1, 3 if pair else 1, figsize=(15 if pair else 6, 4.2), squeeze=False)
    ax = axes[0, 0]
    lb, ub, me = (conv(v) if v is not None else None for v in (it.lower_bound_rad, it.upper_bound_rad,
                                                               it.model_error_rad))
    level = conv(it.region_threshold_rad) if it.region_threshold_rad is not None else None
    # labelled bars, one per quantity, value written beside each: readable at a glance (a number line with
    # three markers a few percent apart was not)
    bars = [(n, v, c) for n, v, c in (("certified LB", lb, "tab:green"), ("certified UB", ub, "tab:olive"),
                                      ("region level UB(1+tol)", level, "tab:gray"), ("model", me, "tab:red"))
            if v is not None]
    if bars:
        ys = np.arange(len(bars))[::-1]
        ax.barh(ys, [max(v, 0.0) for _, v, _ in bars], color=[c for _, _, c in bars], height=0.6)
        ax.set_yticks(ys)
        ax.set_yticklabels([n for n, _, _ in bars], fontsize=8)
        top = max(v for _, v, _ in bars)
        ax.set_xlim(0.0, 1.3 * top if top > 0 else 1.0)
        for y, (_, v, _) in zip(ys, bars):
            ax.text(v + 0.02 * (top or 1.0), y, f"{v:.4g}", va="center", fontsize=8)
    else:
        ax.set_yticks([])
    ax.set_xlabel(f"L-infinity error [{unit}]")
    r = it.ratio
    ax.set_title(f"{it.kind} {it.label}\n{it.status}, ratio {r:.3f}" if r is not None else
                 f"{it.kind} {it.label}\n{it.status}", fontsize=9)
    if pair:
        cert = it.certificate
        from scipy.spatial.transform import Rotation
        Ro = np.asarray(cert.rotation, float)
        m = np.degrees(Rotation.from_matrix(np.asarray(it.model_pose.rotation.matrix()) @ Ro.T).as_rotvec())
        ax2 = axes[0, 1]
        cen = np.asarray(cert.survivor_centres, float).reshape(-1, 3)
        if cen.shape[0]:
            off = np.degrees(Rotation.from_matrix(Rotation.from_rotvec(cen).as_matrix() @ Ro.T).as_rotvec())
            ax2.scatter(off[:, 0], off[:, 1], s=6, c="tab:blue", alpha=0.5, label="survivor centres (x, y)")
            ax2.scatter(off[:, 0], off[:, 2], s=6, c="tab:cyan", alpha=0.5, label="survivor centres (x, z)")
        note = ("" if cen.shape[0] else
                "\nno surviving cubes: the gap was reached, every other rotation excluded at UB - gap")
        ax2.plot([0], [0], "g+", ms=14, mew=2, label="certified rotation")
        ax2.plot([m[0]], [m[1]], "r*", ms=12, label="model (x, y)")
        ax2.plot([m[0]], [m[2]], "rx", ms=10, label="model (x, z)")
        ax2.set_xlabel("rotation offset from the optimum, x [deg]")
        ax2.set_ylabel("y or z [deg]")
        where = ("inside" if it.rotation_in_region else "outside" if it.rotation_in_region is False
                 else "undecided")
        # the note goes into the title, not the axes: text inside the axes covered the markers
        ax2.set_title(f"rotation region; model {it.rotation_to_optimum_deg:.3f} deg from the optimum, {where}"
                      + note, fontsize=8)
        ax2.axis("equal")
        ax2.margins(0.25)
        ax2.legend(fontsize=7, loc="best", framealpha=0.8)
        ax3 = axes[0, 2]
        prof = geodesic_profile(it)
        if prof is not None:
            ok = np.isfinite(prof[:, 1])
            ax3.plot(prof[ok, 0], [conv(v) for v in prof[ok, 1]], "b.-", label="best known error with R(s)")
        if me is not None:
            ax3.plot([1.0], [me], "r^", ms=10, label="model")
        if lb is not None:
            ax3.axhline(lb, color="tab:green", ls=":", label="LB")
        if it.region_threshold_rad is not None:
            ax3.axhline(conv(it.region_threshold_rad), color="tab:gray", ls="--", label="region level")
        ax3.set_xlabel("s (0 = certified rotation, 1 = model rotation)")
        ax3.set_ylabel(f"error [{unit}]")
        ys3 = [v for ln in ax3.get_lines() for v in np.asarray(ln.get_ydata(), float) if np.isfinite(v) and v > 0]
        if ys3 and max(ys3) > 10 * min(ys3):  # log only over a decade: a narrow log range crowds its tick labels
            ax3.set_yscale("log")  # before the locators: set_yscale resets them
            _log_axis(ax3.yaxis, min(ys3), max(ys3))
        ax3.margins(y=0.12)
        ax3.legend(fontsize=7, loc="best", framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _log_axis(axis, lo: float, hi: float) -> None:
    """Log-axis ticks that do not collide: 1-2-5 per decade over at most two decades, powers of ten beyond;
    plain numbers, no minor labels (matplotlib labels the minor ticks of short log ranges, and they collide)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    decades = math.log10(hi / lo) if lo > 0 and hi > lo else 1.0
    subs = (1.0, 2.0, 5.0) if decades <= 2 else (1.0,)
    axis.set_major_locator(LogLocator(base=10, subs=subs, numticks=12))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def plot_summary(result: AuditResult, path: str) -> str:
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    rated: List[Tuple[str, float, float]] = []  # (kind, LB, model error) of the items with a ratio
    for it in result.items:
        lb, err = it.lower_bound_rad, it.model_error_rad
        if it.ratio is not None and lb is not None and err is not None:  # a ratio implies both are set
            rated.append((it.kind, lb, err))
    for kind, mk, col in (("pair", "o", "tab:blue"), ("image", "s", "tab:orange")):
        its = [(lb, err) for k, lb, err in rated if k == kind]
        if its:
            x = [max(lb, 1e-12) * 1e3 for lb, _ in its]
            y = [max(err, 1e-12) * 1e3 for _, err in its]
            a1.scatter(x, y, marker=mk, c=col, s=18, label=f"{kind}s ({len(its)})")
    lims = [v for _, lb, err in rated for v in (max(lb, 1e-12) * 1e3, max(err, 1e-12) * 1e3)]
    if lims:
        lo, hi = min(lims) / 1.5, max(lims) * 1.5
        xs = np.array([lo, hi])
        for k, ls in ((1.0, "-"), (1.1, "--"), (2.0, ":")):
            a1.plot(xs, k * xs, "k" + ls, lw=0.8, label=f"ratio {k:g}")
        a1.set_xscale("log")
        a1.set_yscale("log")
        _log_axis(a1.xaxis, lo, hi)
        _log_axis(a1.yaxis, lo, hi)
    a1.set_xlabel("certified lower bound [mrad]")
    a1.set_ylabel("model error [mrad]")
    a1.set_title("model L-infinity error vs certified lower bound", fontsize=10)
    a1.legend(fontsize=8)
    ratios = [it.ratio for it in result.items if it.ratio is not None]
    if ratios:
        a2.hist(np.log10(ratios), bins=30, color="tab:gray")
    a2.set_xlabel("log10(model error / LB)")
    a2.set_ylabel("items")
    from matplotlib.ticker import MaxNLocator
    a2.yaxis.set_major_locator(MaxNLocator(integer=True))
    for k in (1.01, 1.1, 2.0):
        a2.axvline(math.log10(k), color="k", ls=":", lw=0.8)
    a2.set_title("ratios (lines: 1 %, 10 %, 2x)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_plots(result: AuditResult, directory: str, *, worst: Optional[int] = DEFAULT_PLOTS_WORST) -> List[str]:
    """``summary.png`` and one PNG for each of the ``worst`` audited items with the largest ratio (``None``:
    every item) in ``directory`` (created). Returns the paths."""
    os.makedirs(directory, exist_ok=True)
    out = []
    items = worst_first(result.items)
    for it in items if worst is None else items[:worst]:
        out.append(plot_item(it, os.path.join(directory, item_filename(it))))
    out.append(plot_summary(result, os.path.join(directory, "summary.png")))
    return out
