"""Plots of ``certinit explain`` (:mod:`certinit.explain`; they draw :mod:`certinit.explain.report`'s record).
matplotlib is imported only inside the plotting functions (the ``plot`` extra), OpenCV (``opencv-python-headless``)
only inside :func:`draw_epipolar`, which runs only when the user gives the images.

* ``phases.png``: cubes tested and surviving per subdivision phase, and the rotation volume left (cubic radians
  of angle-axis space), log scale — the paper's Fig. 5 for this pair;
* ``region.png``: the certified region in two views of the rotation offsets ω = log(R · R*ᵀ) (degrees; R* the
  certified cam2_from_cam1 rotation), the proven extent as a circle, the sampled boundary poses and the witness;
  and the baseline directions of those poses (degrees from the certified one);
* ``errors.png``: the exact error of every used correspondence under the certified pose, sorted, in pixels
  (tan(angle)·f), against LB, UB, L and τ;
* ``epipolar.png`` (with ``--images``): both images side by side, the worst correspondences marked and, for each,
  its epipolar curve under the certified pose in the other image (the curve is the projection of the epipolar
  plane through each camera's own model, so lens distortion bends it; the error is an angle, not the distance to
  that curve in pixels).
"""

from __future__ import annotations

import math
import os
from typing import Any, List, Tuple

import numpy as np

from ..errors import CertinitError
from ..plotting import pyplot
from .report import DEFAULT_WORST, PairExplanation
from ..rotations import rotation_log


#: the message when matplotlib is missing (``certinit explain`` without ``--no-plots``)
NEEDS_MATPLOTLIB = "explain's plots need matplotlib: pip install 'certinit[plot]' (or pass --no-plots)"


def _save(plt, fig, path: str, title: str) -> str:
    """Title, layout, write ``path`` (110 dpi) and close the figure; returns ``path``."""
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _title(ex: PairExplanation) -> str:
    return f"{ex.name1} – {ex.name2}: {ex.status}"


def plot_phases(ex: PairExplanation, path: str) -> str:
    """Cubes (tested, surviving) and remaining rotation volume (rad³) per phase, log scale."""
    plt = pyplot(NEEDS_MATPLOTLIB)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    d = [p.depth for p in ex.phases]
    tested = [max(p.tested, 0) for p in ex.phases]
    surv = [p.survived for p in ex.phases]
    vol = [p.volume_rad3 for p in ex.phases]
    a.semilogy(d, [max(t, 1e-1) for t in tested], "o-", label="tested")
    a.semilogy(d, [max(s, 1e-1) for s in surv], "s-", label="surviving")
    a.set_xlabel("phase (subdivision depth)")
    a.set_ylabel("cubes")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    pos = [v for v in vol if v > 0]
    floor = (min(pos) / 10) if pos else 1e-12
    b.semilogy(d, [v if v > 0 else floor for v in vol], "o-", color="C2")
    b.set_xlabel("phase (subdivision depth)")
    b.set_ylabel("remaining rotation volume (rad³)")
    b.grid(True, which="both", alpha=0.3)
    if any(v == 0 for v in vol):
        b.text(0.98, 0.95, "0 = every cube pruned (drawn at the floor)", transform=b.transAxes, ha="right",
               va="top", fontsize=8)
    return _save(plt, fig, path, _title(ex) + f" — {ex.cubes} cubes, {ex.seconds:.2f} s")


def plot_region(ex: PairExplanation, path: str) -> str:
    """Two views of the rotation offsets of the region's sampled boundary (degrees) and its baseline directions."""
    plt = pyplot(NEEDS_MATPLOTLIB)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    reg = ex.region
    ext = ex.rotation_extent_deg if ex.rotation_extent_deg is not None else float("nan")
    w_off = None
    if ex.witness_rotation is not None:
        w_off = np.degrees(rotation_log(ex.witness_rotation @ ex.rotation.T))
    if reg is None or len(reg.costs_rad) == 0:
        for ax in axes:
            ax.text(0.5, 0.5, "no region (INCONSISTENT, or the region stage was off)" if reg is None
                    else "no sampled pose reached L", transform=ax.transAxes, ha="center", va="center")
            ax.set_axis_off()
    else:
        off = np.degrees(reg.rotation_offsets_rad)
        px = ex.px
        for ax, (i, j) in zip(axes[:2], ((0, 1), (0, 2))):
            sc = ax.scatter(off[:, i], off[:, j], c=[px(c) for c in reg.costs_rad], s=12, cmap="viridis")
            ax.plot([0], [0], "r+", ms=12, mew=2, label="certified rotation")
            if math.isfinite(ext) and ext < 90:  # an unbounded region (search stopped at a witness) is 180°
                th = np.linspace(0, 2 * np.pi, 200)
                ax.plot(ext * np.cos(th), ext * np.sin(th), "k--", lw=1, label=f"proven extent {ext:.3f}°")
            if w_off is not None:
                ax.plot([w_off[i]], [w_off[j]], "m*", ms=12, label="witness")
            ax.set_xlabel(f"ω{'xyz'[i]} (deg)")
            ax.set_ylabel(f"ω{'xyz'[j]} (deg)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        fig.colorbar(sc, ax=axes[1], label="exact L∞ error (px)")
        ax = axes[2]
        # baseline directions: offsets from the certified direction in a tangent frame (degrees)
        c0 = -ex.rotation.T @ np.asarray(ex.translation, float)
        c0 = c0 / max(np.linalg.norm(c0), 1e-15)
        e1 = np.cross(c0, [0.0, 0.0, 1.0] if abs(c0[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c0, e1)
        bd = reg.baseline_dirs
        ang = np.degrees(np.arctan2(bd @ e1, bd @ c0)), np.degrees(np.arctan2(bd @ e2, bd @ c0))
        ax.scatter(ang[0], ang[1], s=12, c="C1")
        ax.plot([0], [0], "r+", ms=12, mew=2, label="certified baseline")
        te = ex.translation_extent_deg
        if te is not None and math.isfinite(te) and te < 90:
            th = np.linspace(0, 2 * np.pi, 200)
            ax.plot(te * np.cos(th), te * np.sin(th), "k--", lw=1, label=f"proven extent {te:.3f}°")
        ax.set_xlabel("baseline offset, tangent axis 1 (deg)")
        ax.set_ylabel("tangent axis 2 (deg)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    lv = ex.px(ex.region_level_rad)
    level = f" — region at L = {lv:.2f} px (sampled boundary poses)" if lv is not None else ""
    return _save(plt, fig, path, _title(ex) + level)


def plot_errors(ex: PairExplanation, path: str) -> str:
    """Sorted exact errors (px) of the used correspondences, with LB, UB, L and τ."""
    plt = pyplot(NEEDS_MATPLOTLIB)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    e = np.array([ex.px(float(v)) for v in ex.errors_rad])
    order = np.argsort(-e)
    a.plot(np.arange(1, len(e) + 1), e[order], ".-", ms=3)
    for val, lab, sty in ((ex.lower_bound_rad, "LB", "g--"), (ex.upper_bound_rad, "UB", "b-"),
                          (ex.region_level_rad, "L (region)", "m:"), (ex.max_error_rad, "τ", "r-.")):
        v = ex.px(val)
        if v is not None:
            a.axhline(v, ls=sty[1:], color=sty[0], lw=1, label=f"{lab} {v:.2f} px")
    a.set_xlabel("correspondence rank (worst first)")
    a.set_ylabel(f"error under {ex.pose_words} (px)")
    a.legend(fontsize=8)
    a.grid(True, alpha=0.3)
    b.hist(e, bins=min(40, max(5, len(e) // 4)), color="C0")
    ub = ex.px(ex.upper_bound_rad)
    if ub is not None:
        b.axvline(ub, color="b", lw=1)
    b.set_xlabel("error (px)")
    b.set_ylabel("correspondences")
    n_at = int(np.sum(ex.errors_rad >= ex.upper_bound_rad * (1 - 1e-6)))
    return _save(plt, fig, path, _title(ex) + f" — {n_at} correspondence(s) at UB (the L∞ optimum's active set)")


# ----------------------------------------------------------------------------------------------
# epipolar curves over the images
# ----------------------------------------------------------------------------------------------
def epipolar_curve(camera: Any, normal: np.ndarray, *, samples: int = 720) -> List[np.ndarray]:
    """Pixel polylines of the epipolar plane with unit ``normal`` (in this camera's frame) seen through
    ``camera``'s own model (distortion included): the rays of the plane in front of the camera, projected, split
    where they leave the image."""
    n = np.asarray(normal, float)
    n = n / max(np.linalg.norm(n), 1e-15)
    a = np.cross(n, [0.0, 0.0, 1.0])
    if np.linalg.norm(a) < 1e-9:
        a = np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    th = np.linspace(-np.pi, np.pi, samples)
    rays = np.cos(th)[:, None] * a + np.sin(th)[:, None] * b
    front = rays[:, 2] > 1e-3
    xy = np.full((samples, 2), np.nan)
    if front.any():
        xy[front] = np.asarray(camera.img_from_cam(rays[front], check_cheirality=False), float)
    w, h = float(camera.width), float(camera.height)
    m = 0.25 * max(w, h)
    ok = front & np.isfinite(xy).all(axis=1) & (xy[:, 0] > -m) & (xy[:, 0] < w + m) & (xy[:, 1] > -m) \
        & (xy[:, 1] < h + m)
    out, cur = [], []
    for i in range(samples):
        if ok[i]:
            cur.append(xy[i])
        elif cur:
            out.append(np.array(cur))
            cur = []
    if cur:
        out.append(np.array(cur))
    return [c for c in out if len(c) >= 2]


def _load_image(images_dir: str, name: str, camera: Any):
    import cv2
    p = os.path.join(images_dir, name)
    if not os.path.isfile(p):
        raise CertinitError(f"{p}: image not found (--images {images_dir})")
    img = cv2.imread(p, cv2.IMREAD_COLOR)
    if img is None:
        raise CertinitError(f"{p}: not an image OpenCV can read")
    if img.shape[1] != int(camera.width) or img.shape[0] != int(camera.height):
        raise CertinitError(f"{p}: {img.shape[1]}x{img.shape[0]} pixels, but its camera is "
                            f"{int(camera.width)}x{int(camera.height)}: not the image the keypoints come from")
    return img


def _check_cv2() -> None:
    try:
        import cv2  # noqa: F401
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise CertinitError("--images needs OpenCV: pip install opencv-python-headless") from e


def check_images(ex_or_names: Tuple[str, str], images_dir: str) -> None:
    """Fail early (one line) when OpenCV is missing or an image file is not in ``images_dir``."""
    _check_cv2()
    if not os.path.isdir(images_dir):
        raise CertinitError(f"{images_dir}: not a directory (--images)")
    for name in ex_or_names:
        p = os.path.join(images_dir, name)
        if not os.path.isfile(p):
            raise CertinitError(f"{p}: image not found (--images {images_dir})")


def draw_epipolar(ex: PairExplanation, images_dir: str, path: str, *, worst: int = DEFAULT_WORST) -> str:
    """Both images side by side; the ``worst`` correspondences marked (numbered ``#k`` by their match index k, as
    verdict.txt lists them) and each one's epipolar
    curve under the certified cam2_from_cam1 drawn in the other image. Written with OpenCV."""
    _check_cv2()
    import cv2

    img1 = _load_image(images_dir, ex.name1, ex.camera1)
    img2 = _load_image(images_dir, ex.name2, ex.camera2)
    R = np.asarray(ex.rotation, float)
    t = np.asarray(ex.translation, float)
    c = -R.T @ t  # camera-2 centre in the camera-1 frame
    r1 = np.asarray(ex.camera1.cam_ray_from_img(ex.points1_px), float).reshape(-1, 3)
    r2 = np.asarray(ex.camera2.cam_ray_from_img(ex.points2_px), float).reshape(-1, 3)
    h = max(img1.shape[0], img2.shape[0])
    canvas = np.zeros((h, img1.shape[1] + img2.shape[1], 3), np.uint8)
    canvas[:img1.shape[0], :img1.shape[1]] = img1
    canvas[:img2.shape[0], img1.shape[1]:] = img2
    dx = img1.shape[1]
    scale = max(1, int(round(max(canvas.shape[:2]) / 1000)))
    palette = [(0, 0, 255), (0, 165, 255), (0, 255, 255), (0, 255, 0), (255, 255, 0), (255, 0, 0), (255, 0, 255),
               (128, 0, 255), (0, 128, 255), (255, 128, 0)]
    for rank, i in enumerate(ex.worst_order[:worst]):
        col = palette[rank % len(palette)]
        # epipolar plane in camera 2: through its centre, containing t (camera-1 centre) and R r1
        n2 = np.cross(t, R @ r1[i])
        # in camera 1: containing c (camera-2 centre) and Rᵀ r2
        n1 = np.cross(c, R.T @ r2[i])
        for curve in epipolar_curve(ex.camera2, n2):
            pts = np.round(curve + [dx, 0]).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(canvas, [pts], False, col, scale, cv2.LINE_AA)
        for curve in epipolar_curve(ex.camera1, n1):
            pts = np.round(curve).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(canvas, [pts], False, col, scale, cv2.LINE_AA)
        p1 = tuple(int(round(v)) for v in ex.points1_px[i])
        p2 = tuple(int(round(v)) for v in ex.points2_px[i] + [dx, 0])
        for p in (p1, p2):
            cv2.circle(canvas, p, 6 * scale, col, 2 * scale, cv2.LINE_AA)
            e_px = ex.px(float(ex.errors_rad[i]))
            # numbered by the match index that verdict.txt lists ("#12"), not by rank
            label = f"#{int(i)}: {e_px:.2f}px" if e_px is not None else f"#{int(i)}"
            cv2.putText(canvas, label, (p[0] + 8 * scale, p[1] - 8 * scale), cv2.FONT_HERSHEY_SIMPLEX,
                        0.5 * scale, col, scale, cv2.LINE_AA)
    cv2.putText(canvas, f"{ex.status}  UB {ex.px(ex.upper_bound_rad) or 0:.2f}px  worst {worst} correspondences "
                f"(#match index, as in verdict.txt) and their epipolar curves ({ex.pose_words})", (10, 24 * scale),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.6 * scale, (255, 255, 255), scale, cv2.LINE_AA)
    if not cv2.imwrite(path, canvas):
        raise CertinitError(f"{path}: cannot write the image")
    return path
