"""Synthetic two-view bearing correspondences with ground truth.

Frames and conventions (the same as ``docs/api-contract.md`` and pycolmap):

* Camera 1 is the identity at the origin. A 3-D point ``X`` (camera-1 frame, same length unit as the
  baseline) is seen along the unit bearing ``v = X / |X|``.
* Camera 2 has rotation ``R`` (= ``cam2_from_cam1.rotation``) and centre ``c`` (camera-1 frame), so
  ``x_cam2 = R x_cam1 + t`` with ``t = -R c``; camera 2 sees ``X`` along ``v' = R (X - c) / |X - c|``.
* The baseline ``|c|`` is 1 unless stated otherwise (``motion="pure_rotation"`` uses ``baseline=0`` by
  default, then ``c = t = 0``).
* Perspective cameras look along their own +z axis. ``fov_deg`` is the *horizontal* field of view;
  the image is ``width = 2 f tan(fov/2)`` by ``height = aspect * width`` pixels, principal point at the
  image centre. Pixel noise (``noise_px``, standard deviation per image coordinate, in pixels) is added on the
  image plane and the noisy pixel is back-projected to a unit bearing, so the angular noise is about
  ``noise_px / focal_px`` radians near the image centre and smaller towards the edges.
* 360° cameras see the whole sphere; their noise is given in radians (``noise_rad``, standard deviation per
  tangent-plane coordinate).

Every generator is deterministic given its ``seed`` (``numpy.random.default_rng(seed)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "TwoViewProblem",
    "perspective_pair",
    "spherical_pair",
    "make_problem",
    "project_perspective",
    "backproject_perspective",
    "random_rotation",
    "MOTIONS",
]

MOTIONS = ("sideways", "forward", "pure_rotation", "planar", "facing", "general")


@dataclass(frozen=True)
class TwoViewProblem:
    """A set of bearing correspondences with its ground truth.

    Attributes:
        rays1: (N, 3) float64 unit bearings in camera 1 (noisy, outliers included).
        rays2: (N, 3) float64 unit bearings in camera 2, same order.
        R: (3, 3) true rotation of cam2_from_cam1.
        t: (3,) true translation of cam2_from_cam1 (``t = -R c``), same length unit as ``points``.
        c: (3,) true centre of camera 2 in the camera-1 frame; ``|c|`` is the baseline (0 for a pure rotation).
        points: (N, 3) the true 3-D points in the camera-1 frame (outlier rows keep the point whose camera-1
            observation is kept; their camera-2 bearing is replaced by a random one).
        inliers: (N,) bool, False for correspondences made into outliers.
        focal_px: focal length in pixels used for the pixel noise (None for 360° data).
        fov_deg: horizontal field of view in degrees (360 for spherical data).
        noise_px: pixel noise standard deviation (perspective) or None.
        noise_rad: angular noise standard deviation (spherical) or the approximate angular equivalent
            ``noise_px / focal_px`` (perspective).
        meta: generator name and parameters.
    """

    rays1: np.ndarray
    rays2: np.ndarray
    R: np.ndarray
    t: np.ndarray
    c: np.ndarray
    points: np.ndarray
    inliers: np.ndarray
    focal_px: Optional[float]
    fov_deg: float
    noise_px: Optional[float]
    noise_rad: float
    meta: Dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of correspondences."""
        return int(self.rays1.shape[0])

    @property
    def c_unit(self) -> np.ndarray:
        """Unit centre ``c/|c|`` (the engine's convention); zeros for a zero baseline."""
        nc = float(np.linalg.norm(self.c))
        return self.c / nc if nc > 0 else np.zeros(3)

    @property
    def t_unit(self) -> np.ndarray:
        """Unit translation ``-R c/|c|`` (pycolmap's unit-norm convention); zeros for a zero baseline."""
        return -self.R @ self.c_unit

    def rigid3d(self):
        """The true cam2_from_cam1 as a ``pycolmap.Rigid3d`` with unit translation (zero if no baseline)."""
        import pycolmap

        return pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(self.R, dtype=np.float64)), self.t_unit.copy())


# ----------------------------------------------------------------------------------------------- helpers
def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_rotation(rng: np.random.Generator, angle_rad: float) -> np.ndarray:
    """A rotation matrix by exactly ``angle_rad`` radians about a uniformly random axis."""
    axis = _unit(rng.normal(size=3))
    return Rotation.from_rotvec(axis * angle_rad).as_matrix()


def _image_size(fov_deg: float, focal_px: float, aspect: float) -> Tuple[float, float]:
    width = 2.0 * focal_px * np.tan(np.deg2rad(fov_deg) / 2.0)
    return width, aspect * width


def project_perspective(x_cam: np.ndarray, focal_px: float, width: float, height: float) -> np.ndarray:
    """Pinhole projection of (N,3) camera-frame points to (N,2) pixels; principal point at the image centre."""
    return np.c_[focal_px * x_cam[:, 0] / x_cam[:, 2] + width / 2, focal_px * x_cam[:, 1] / x_cam[:, 2] + height / 2]


def backproject_perspective(px: np.ndarray, focal_px: float, width: float, height: float) -> np.ndarray:
    """Inverse of :func:`project_perspective`: (N,2) pixels to (N,3) unit bearings (z > 0)."""
    return _unit(np.c_[(px[:, 0] - width / 2) / focal_px, (px[:, 1] - height / 2) / focal_px, np.ones(len(px))])


def _in_image(px: np.ndarray, z: np.ndarray, width: float, height: float) -> np.ndarray:
    return (z > 1e-9) & (px[:, 0] >= 0) & (px[:, 0] <= width) & (px[:, 1] >= 0) & (px[:, 1] <= height)


def _random_line(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """A line through a random point of the middle half of the box [lo, hi] (pixels) in a random direction:
    (point, unit direction). (Through the middle: a line clipping a corner of image 1 may leave no point that
    image 2 sees.)"""
    a = rng.uniform(0.0, np.pi)
    q = 0.25 * (hi - lo)
    return rng.uniform(lo + q, hi - q), np.array([np.cos(a), np.sin(a)])


def _tangent_noise(rng: np.random.Generator, rays: np.ndarray, sigma: float) -> np.ndarray:
    """Perturb unit rays by isotropic Gaussian noise of std ``sigma`` rad per tangent coordinate."""
    if sigma <= 0:
        return rays.copy()
    g = rng.normal(size=rays.shape) * sigma
    g -= np.sum(g * rays, axis=1, keepdims=True) * rays  # tangent part
    ang = np.linalg.norm(g, axis=1, keepdims=True)
    d = np.where(ang > 0, g / np.where(ang > 0, ang, 1.0), 0.0)
    return _unit(np.cos(ang) * rays + np.sin(ang) * d)


def _motion(rng: np.random.Generator, motion: str, baseline: Optional[float], rotation_deg: Optional[float]):
    """Camera-2 rotation and centre for a named motion (perspective cameras looking along +z)."""
    if motion in ("sideways", "planar"):  # "planar" differs in the scene (points on a plane), not the motion
        b = 1.0 if baseline is None else baseline
        rot = 5.0 if rotation_deg is None else rotation_deg
        c = np.array([b, 0.0, 0.0])
        R = random_rotation(rng, np.deg2rad(rot))
    elif motion == "forward":
        b = 1.0 if baseline is None else baseline
        rot = 3.0 if rotation_deg is None else rotation_deg
        c = np.array([0.0, 0.0, b])
        R = random_rotation(rng, np.deg2rad(rot))
    elif motion == "pure_rotation":
        b = 0.0 if baseline is None else baseline
        rot = 10.0 if rotation_deg is None else rotation_deg
        d = _unit(rng.normal(size=3))
        c = b * d
        R = random_rotation(rng, np.deg2rad(rot))
    elif motion == "facing":
        # camera 2 stands in front of camera 1 and looks back at it: its optical axis is -z of camera 1.
        b = 1.0 if baseline is None else baseline
        rot = 3.0 if rotation_deg is None else rotation_deg
        c = np.array([0.0, 0.0, b])
        R = random_rotation(rng, np.deg2rad(rot)) @ Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix()
    elif motion == "general":
        b = 1.0 if baseline is None else baseline
        rot = 15.0 if rotation_deg is None else rotation_deg
        d = _unit(rng.normal(size=3) * np.array([1.0, 1.0, 0.5]))
        c = b * d
        R = random_rotation(rng, np.deg2rad(rot))
    else:
        raise ValueError(f"unknown motion {motion!r}; expected one of {MOTIONS}")
    return R, c


# -------------------------------------------------------------------------------------------- generators
def perspective_pair(
    n: int,
    *,
    fov_deg: float = 60.0,
    focal_px: float = 800.0,
    noise_px: float = 0.5,
    motion: str = "sideways",
    outlier_ratio: float = 0.0,
    seed: int = 0,
    depth_range: Optional[Tuple[float, float]] = None,
    baseline: Optional[float] = None,
    rotation_deg: Optional[float] = None,
    aspect: float = 0.75,
    plane_tilt_deg: float = 20.0,
    patch: float = 1.0,
    line_width_px: Optional[float] = None,
) -> TwoViewProblem:
    """Two perspective cameras with the same intrinsics (horizontal FOV ``fov_deg``, focal ``focal_px`` px).

    Points are drawn uniformly over image 1 at depths ``depth_range`` (camera-1 z, in baselines) and kept
    only when they project inside image 2 and lie in front of both cameras; sampling repeats until ``n``
    points are visible in both images. Pixel noise N(0, noise_px²) is added to both pixel coordinates of both
    observations, then the pixels are back-projected to unit bearings.

    Args:
        n: number of correspondences (>= 1).
        fov_deg: horizontal field of view, degrees (< 180).
        focal_px: focal length, pixels.
        noise_px: pixel noise standard deviation, pixels (0 = noise free).
        motion: "sideways" (centre along +x), "forward" (+z), "pure_rotation" (zero or tiny baseline, set
            by ``baseline``), "planar" (sideways motion, all points on one tilted plane), "facing" (camera 2
            at +z looking back at camera 1; points between them) or "general".
        outlier_ratio: fraction of correspondences whose camera-2 bearing is replaced by the bearing of a
            uniformly random pixel of image 2 (at least 1 px away from the true one).
        seed: random seed.
        depth_range: camera-1 depth range of the points; default (4, 10), (0.25, 0.75)·baseline for
            "facing", (4, 10) for "pure_rotation" (baseline is then 0 or tiny).
        baseline: |c|; default 1 (0 for "pure_rotation").
        rotation_deg: rotation angle of camera 2 about a random axis (on top of the 180° turn for "facing").
        aspect: image height / width.
        plane_tilt_deg: tilt of the scene plane about the x axis for motion="planar".
        patch: side of the image-1 region the points are drawn from, as a fraction of the image width and
            height (1 = the whole image; 0.25 = a quarter-side patch at a random place in the image):
            points clustered in part of the image.
        line_width_px: if given, points are drawn within this many pixels (half-width) of a random line
            through image 1: nearly collinear image points.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    if not 0 < fov_deg < 180:
        raise ValueError("fov_deg must be in (0, 180)")
    if not 0 < patch <= 1:
        raise ValueError("patch must be in (0, 1]")
    rng = np.random.default_rng(seed)
    R, c = _motion(rng, motion, baseline, rotation_deg)
    b = float(np.linalg.norm(c))
    width, height = _image_size(fov_deg, focal_px, aspect)
    if depth_range is None:
        depth_range = (0.25 * max(b, 1e-12), 0.75 * max(b, 1e-12)) if motion == "facing" else (4.0, 10.0)
    t = -R @ c
    # Drawn only when asked for: the default problems keep the random streams they always had.
    lo = rng.uniform(0.0, 1.0 - patch, size=2) * [width, height] if patch < 1.0 else np.zeros(2)
    hi = lo + patch * np.array([width, height])
    line = None if line_width_px is None else (*_random_line(rng, lo, hi), float(line_width_px))
    pts = np.zeros((0, 3))
    tries = 0
    while len(pts) < n:
        tries += 1
        if tries > 10000:
            raise RuntimeError("could not generate enough mutually visible points; widen the FOV or depth range")
        m = max(4 * (n - len(pts)), 64)
        px1 = rng.uniform(lo, hi, size=(m, 2))
        if line is not None:
            p0, direction, half_width_px = line
            along = rng.uniform(-1.0, 1.0, size=m) * np.linalg.norm(hi - lo)
            across = rng.uniform(-1.0, 1.0, size=m) * half_width_px
            px1 = p0 + along[:, None] * direction + across[:, None] * np.array([-direction[1], direction[0]])
            px1 = px1[np.all((px1 >= lo) & (px1 <= hi), axis=1)]
        d1 = backproject_perspective(px1, focal_px, width, height)
        if motion == "planar":
            # plane through (0,0,zc) with normal tilted about x: points satisfy nrm·X = nrm·(0,0,zc)
            zc = 0.5 * (depth_range[0] + depth_range[1])
            tilt = np.deg2rad(plane_tilt_deg)
            nrm = np.array([0.0, np.sin(tilt), np.cos(tilt)])
            lam = (nrm[2] * zc) / (d1 @ nrm)
            X = d1 * lam[:, None]
            X = X[(lam > 0) & (X[:, 2] >= depth_range[0] * 0.5) & (X[:, 2] <= depth_range[1] * 2)]
        else:
            z = rng.uniform(depth_range[0], depth_range[1], size=len(d1))
            X = d1 / d1[:, 2:3] * z[:, None]
        x2 = X @ R.T + t
        ok = _in_image(project_perspective(x2, focal_px, width, height), x2[:, 2], width, height)
        # keep points clearly in front of both cameras
        ok &= X[:, 2] > 1e-3 * max(b, 1.0)
        ok &= x2[:, 2] > 1e-3 * max(b, 1.0)
        pts = np.vstack([pts, X[ok]])
    pts = pts[:n]
    x2 = pts @ R.T + t
    px1 = project_perspective(pts, focal_px, width, height) + rng.normal(0.0, noise_px, size=(n, 2)) * (noise_px > 0)
    px2 = project_perspective(x2, focal_px, width, height) + rng.normal(0.0, noise_px, size=(n, 2)) * (noise_px > 0)
    inliers = np.ones(n, dtype=bool)
    n_out = int(round(outlier_ratio * n))
    if n_out > 0:
        idx = rng.choice(n, size=n_out, replace=False)
        for i in idx:
            while True:
                q = rng.uniform([0.0, 0.0], [width, height])
                if np.linalg.norm(q - px2[i]) > 1.0:
                    break
            px2[i] = q
        inliers[idx] = False
    rays1 = backproject_perspective(px1, focal_px, width, height)
    rays2 = backproject_perspective(px2, focal_px, width, height)
    meta = dict(generator="perspective_pair", n=n, fov_deg=fov_deg, focal_px=focal_px, noise_px=noise_px,
                motion=motion, patch=patch, line_width_px=line_width_px, outlier_ratio=outlier_ratio, seed=seed,
                depth_range=tuple(depth_range),
                baseline=b, width_px=width, height_px=height)
    return TwoViewProblem(rays1=rays1, rays2=rays2, R=R, t=t, c=c, points=pts, inliers=inliers,
                          focal_px=focal_px, fov_deg=fov_deg, noise_px=noise_px, noise_rad=noise_px / focal_px,
                          meta=meta)


def spherical_pair(
    n: int,
    *,
    noise_rad: float = 0.5 / 800.0,
    outlier_ratio: float = 0.0,
    seed: int = 0,
    distance_range: Tuple[float, float] = (2.0, 8.0),
    baseline: float = 1.0,
    rotation_deg: float = 30.0,
    min_distance_to_cam2: float = 0.5,
) -> TwoViewProblem:
    """Two 360° cameras: bearings over the whole sphere.

    Points are drawn with uniformly random directions from camera 1 at distances ``distance_range`` (in
    baselines) and kept when they are at least ``min_distance_to_cam2`` from camera 2. Camera 2's centre is a
    random direction times ``baseline``; its rotation is ``rotation_deg`` about a random axis. Noise: isotropic
    tangent-plane Gaussian, ``noise_rad`` radians per coordinate, on both bearings. Outliers: camera-2
    bearing replaced by a uniformly random direction at least 1 mrad away from the true one.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, np.deg2rad(rotation_deg))
    c = _unit(rng.normal(size=3)) * baseline
    t = -R @ c
    pts = np.zeros((0, 3))
    while len(pts) < n:
        m = 2 * (n - len(pts)) + 16
        X = _unit(rng.normal(size=(m, 3))) * rng.uniform(*distance_range, size=(m, 1))
        X = X[np.linalg.norm(X - c, axis=1) >= min_distance_to_cam2 * max(baseline, 1e-12)]
        pts = np.vstack([pts, X])
    pts = pts[:n]
    rays1 = _tangent_noise(rng, _unit(pts), noise_rad)
    rays2 = _tangent_noise(rng, _unit((pts - c) @ R.T), noise_rad)
    inliers = np.ones(n, dtype=bool)
    n_out = int(round(outlier_ratio * n))
    if n_out > 0:
        idx = rng.choice(n, size=n_out, replace=False)
        for i in idx:
            while True:
                q = _unit(rng.normal(size=3))
                if np.arccos(np.clip(q @ rays2[i], -1, 1)) > 1e-3:
                    break
            rays2[i] = q
        inliers[idx] = False
    meta = dict(generator="spherical_pair", n=n, noise_rad=noise_rad, outlier_ratio=outlier_ratio, seed=seed,
                distance_range=tuple(distance_range), baseline=baseline, rotation_deg=rotation_deg)
    return TwoViewProblem(rays1=rays1, rays2=rays2, R=R, t=t, c=c, points=pts, inliers=inliers, focal_px=None,
                          fov_deg=360.0, noise_px=None, noise_rad=noise_rad, meta=meta)


def make_problem(kind: str, n: int, *, seed: int = 0, **kw: Any) -> TwoViewProblem:
    """Dispatch by name: "360" / "spherical" -> :func:`spherical_pair`; any name in :data:`MOTIONS` ->
    :func:`perspective_pair` with that motion. Extra keyword arguments go to the generator."""
    if kind in ("360", "spherical"):
        return spherical_pair(n, seed=seed, **kw)
    if kind in MOTIONS:
        return perspective_pair(n, motion=kind, seed=seed, **kw)
    raise ValueError(f"unknown problem kind {kind!r}")


@dataclass(frozen=True)
class CameraPoseProblem:
    """2D–3D observations of one camera with ground truth (camera-pose problem, issue 4).

    Attributes:
        points3D: (N, 3) world points.
        rays: (N, 3) unit bearings in the camera frame (noisy; outliers included).
        R: (3, 3) true rotation of cam_from_world.
        C: (3,) true camera centre (world); x_cam = R (X − C).
        focal_px: focal length used for the pixel noise (None for 360° data).
        noise: pixel noise std (perspective) or angular noise std in radians (360°).
        inliers: (N,) bool, False for observations replaced by a random bearing.
    """

    points3D: np.ndarray
    rays: np.ndarray
    R: np.ndarray
    C: np.ndarray
    focal_px: Optional[float]
    noise: float
    inliers: np.ndarray


def camera_pose_problem(n: int, *, seed: int = 0, kind: str = "perspective", fov_deg: float = 60.0,
                        focal_px: float = 800.0, noise_px: float = 0.5, noise_rad: float = 6e-4,
                        depth: Tuple[float, float] = (2.0, 6.0), outliers: int = 0) -> CameraPoseProblem:
    """A random camera (uniform rotation, centre ~ N(0, I)) seeing ``n`` points at depths ``depth`` (world
    units): inside a ``fov_deg`` square field of view with ``noise_px`` pixel noise (``kind="perspective"``),
    or all around with ``noise_rad`` angular noise (``kind="360"``). The first ``outliers`` bearings are random."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=rng).as_matrix()
    C = rng.normal(size=3)
    if kind == "perspective":
        width, height = _image_size(fov_deg, focal_px, 1.0)
        px = rng.uniform([0.0, 0.0], [width, height], size=(n, 2))
        d = backproject_perspective(px, focal_px, width, height)
        noisy = backproject_perspective(px + rng.normal(scale=noise_px, size=px.shape), focal_px, width, height)
        f, noise = focal_px, noise_px
    elif kind == "360":
        d = _unit(rng.normal(size=(n, 3)))
        noisy = _tangent_noise(rng, d, noise_rad)
        f, noise = None, noise_rad
    else:
        raise ValueError(f"kind must be 'perspective' or '360', got {kind!r}")
    x_cam = d * rng.uniform(depth[0], depth[1], size=(n, 1))
    points = x_cam @ R + C  # rows Rᵀ x_cam + C
    inliers = np.ones(n, dtype=bool)
    inliers[:outliers] = False
    noisy[:outliers] = _unit(rng.normal(size=(outliers, 3)) + (d[:outliers] if kind == "perspective" else 0) * 2)
    return CameraPoseProblem(points, noisy, R, C, f, noise, inliers)
