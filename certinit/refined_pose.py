"""The pose certinit writes: a robust least-squares refinement on all used inliers, kept inside the certified region.

The L∞-optimal pose is the centre of what the worst few inliers allow; it proves the bounds, it is not the most
likely pose. On real pairs with ground truth it is ~5× further from the truth than COLMAP's own estimate
(docs/benchmarks.md, "The written pose"). What is written back is therefore this refinement:

* the residual r_i is the Sampson error on the normalised image plane of perspective cameras (keypoint noise lives
  on the image plane; COLMAP refines on it too), or, for bearings far off the optical axis (fisheye, 360°), the exact
  per-correspondence angular error (``_core.exact_errors``, the error whose maximum the certificate bounds);
* the cost is the negative log-likelihood of a Student-t noise model fitted to the residuals by maximum likelihood
  after a plain least-squares pass (scipy.stats.t.fit, zero mean): Σ ν log(1 + r_i²/(ν s²)). SIFT inliers within a
  4 px threshold have heavy tails on real images (fitted ν ≈ 2–6), where a plain sum of squares lets the worst few
  inliers pull the pose, the L∞ pose's own weakness in a milder form; on Gaussian noise the fit gives a large ν and
  the cost is least squares itself, with its efficiency. The noise model is data, not a tuning constant;
* it starts from the L∞ pose and from every other pose given (COLMAP's stored one, the RANSAC start) and keeps the
  lowest cost;
* it is constrained to the certified region at level L: its exact L∞ error is at most L. A start whose optimum lies
  above L is pulled back along the geodesic towards the L∞ pose (error UB ≤ L) to the last point at level L, then
  polished on the boundary (a penalty on errors above L, then pulled back to L) towards the constrained minimum.
  Every pose of error ≤ L lies within the proven extents (docs/method.md §8); :func:`refine_in_region` checks
  that too, after the fact, and falls back to the L∞ pose if anything fails.

Frames as pycolmap: ``x2 = R x1 + t``, ``cam2_from_cam1``, unit ``t``; the engine's pose is (R, c) with the unit
camera-2 centre ``c = −Rᵀt`` in camera 1's frame. Angles are radians unless a name says ``_deg``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple

import numpy as np

import certinit._core as _core

logger = logging.getLogger("certinit")

#: 1 / Φ⁻¹(3/4): the median of |N(0, σ²)| is σ / 1.4826.
MAD_TO_SIGMA = 1.4826
#: correspondences within this share of L at a pulled-back pose are the boundary polish's constraints
ACTIVE_SHARE = 0.5
#: forward-difference step of the penalty rows' Jacobian (radians; ~√ε of the chart's unit)
FD_STEP = 1.5e-8
#: weights of the boundary polish's penalty on errors above L, one least-squares run each
PENALTY_WEIGHTS = (1e2, 1e4, 1e6)
#: bearings further than this from the optical axis (fisheye, 360° cameras) have no image-plane residual
MAX_PLANE_ANGLE_DEG = 75.0
#: degrees of freedom of the fitted noise model are kept in [1, MAX_DOF]: 1 is the Cauchy law; above ~100 the t law
#: is Gaussian to within the precision any pair's residuals can tell
MIN_DOF, MAX_DOF = 1.0, 1000.0
#: iterations of the pull-back bisection along the geodesic (2⁻³⁰ of the way: far below any keypoint precision)
PULL_BACK_STEPS = 30
#: ``RefinedPose.start`` when no refinement beat the L∞ pose itself
UNREFINED = "none"


@dataclass(frozen=True)
class NoiseModel:
    """A zero-mean Student-t law of the residuals: ``dof`` ν, ``scale_rad`` s (radians: focal lengths on the image
    plane, or angle)."""

    dof: float
    scale_rad: float

    def mean_loss(self, r: np.ndarray) -> float:
        """Mean of ν log(1 + (r/s)²/ν), the negative log-likelihood up to constants (dimensionless, ≈ (r/s)² for
        small r)."""
        z = (np.asarray(r, float) / self.scale_rad) ** 2
        return float(np.mean(self.dof * np.log1p(z / self.dof)))

    def scipy_loss(self, z: np.ndarray) -> np.ndarray:
        """The loss as scipy's ``least_squares`` takes it (ρ, ρ′, ρ″ of z = (r/s)²)."""
        d = self.dof
        w = 1.0 / (1.0 + z / d)
        return np.vstack([d * np.log1p(z / d), w, -w * w / d])


@dataclass(frozen=True)
class PoseCost:
    """What a pose costs on one pair's correspondences.

    ``max_error_rad``: its exact L∞ angular error (the certificate's error, radians); ``residual``: the
    refinement's residual, ``"sampson"`` (image plane, :func:`sampson_residuals`) or ``"angular"`` (the exact
    errors); ``rms_residual_rad``: that residual's root mean square (radians: focal lengths on the image plane);
    ``robust_cost``: its mean loss under the fitted noise model (:class:`NoiseModel`, dimensionless), the
    least-squares cost that ranks poses; ``scale_rad``, ``dof``: that model."""

    max_error_rad: float
    rms_residual_rad: float
    robust_cost: float
    scale_rad: float
    residual: str
    dof: float = math.inf

    @property
    def noise(self) -> NoiseModel:
        return NoiseModel(self.dof, self.scale_rad)

    @property
    def rms_error_rad(self) -> float:
        return self.rms_residual_rad


@dataclass(frozen=True)
class RefinedPose:
    """The refined pose (``cam2_from_cam1``: ``rotation``, unit ``translation``) with its exact costs.

    ``source``: ``"refined"`` (the refinement moved it) or ``"linf"`` (no start did better than the L∞ pose);
    ``pulled_back``: the refinement's optimum lay above the level L and was pulled back to it; ``start``: the start
    the kept optimum came from (``"L∞ pose"``, ``"plain least squares"``, ``"start 0"`` for the first given start, …;
    ``"none"`` when ``source == "linf"``)."""

    rotation: np.ndarray
    translation: np.ndarray
    cost: PoseCost
    source: str
    start: str
    pulled_back: bool
    level_rad: float
    rotation_from_linf_deg: float
    translation_from_linf_deg: float

    @property
    def max_error_rad(self) -> float:
        return self.cost.max_error_rad

    @property
    def cam2_from_cam1(self) -> Any:
        import pycolmap
        return pycolmap.Rigid3d(pycolmap.Rotation3d(np.asarray(self.rotation, float)),
                                np.asarray(self.translation, float))


def centre_of(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit camera-2 centre in camera 1's frame, ``−Rᵀt/|t|`` (the engine's ``c``)."""
    c = -np.asarray(R, float).T @ np.asarray(t, float)
    n = float(np.linalg.norm(c))
    return c / n if n > 0 else c


def exact_errors(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """Exact per-correspondence angular errors (radians) of ``x2 = R x1 + t`` (the engine's definition)."""
    return np.asarray(_core.exact_errors(np.ascontiguousarray(R, dtype=np.float64),
                                         np.ascontiguousarray(centre_of(R, t)), rays1, rays2))


def sampson_residuals(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
    """Signed Sampson residuals of ``E = [t]× R`` on the normalised image plane (z = 1) of both cameras:
    x₂ᵀEx₁ / ‖(Ex₁)₁,₂, (Eᵀx₂)₁,₂‖, the first-order distance (in focal lengths: radians at the image centre) of the
    correspondence from the epipolar constraint. Keypoint noise lives on the image plane, so this is the
    maximum-likelihood residual of perspective cameras (COLMAP refines on it too)."""
    x1 = rays1 / rays1[:, 2:3]
    x2 = rays2 / rays2[:, 2:3]
    t = np.asarray(t, float)
    E = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ np.asarray(R, float)
    Ex1 = x1 @ E.T
    Etx2 = x2 @ E
    num = np.einsum("ij,ij->i", x2, Ex1)
    den = np.sqrt(Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2)
    return num / np.maximum(den, 1e-300)


def uses_image_plane(rays1: np.ndarray, rays2: np.ndarray) -> bool:
    """True when every bearing of both cameras is within ``MAX_PLANE_ANGLE_DEG`` of its optical axis: the
    residual is then the image-plane Sampson error; otherwise (fisheye, 360°) the exact angular error."""
    zmin = math.cos(math.radians(MAX_PLANE_ANGLE_DEG))
    return bool(np.all(rays1[:, 2] > zmin) and np.all(rays2[:, 2] > zmin))


def residuals(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, plane: bool) -> np.ndarray:
    """The refinement's residuals: Sampson on the image plane (``plane``) or exact angular errors (radians)."""
    return sampson_residuals(R, t, rays1, rays2) if plane else exact_errors(R, t, rays1, rays2)


def pose_cost(R: np.ndarray, t: np.ndarray, rays1: np.ndarray, rays2: np.ndarray, noise: NoiseModel,
              plane: bool) -> PoseCost:
    """:class:`PoseCost` of one pose (exact errors and residuals recomputed)."""
    e = exact_errors(R, t, rays1, rays2)
    r = residuals(R, t, rays1, rays2, plane)
    kind = "sampson" if plane else "angular"
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(r))):
        return PoseCost(math.inf, math.inf, math.inf, noise.scale_rad, kind, noise.dof)
    return PoseCost(float(np.max(e)), float(np.sqrt(np.mean(r * r))), noise.mean_loss(r), noise.scale_rad, kind,
                    noise.dof)


def angle_between_rotations_deg(A: np.ndarray, B: np.ndarray) -> float:
    c = (np.trace(np.asarray(A, float).T @ np.asarray(B, float)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def angle_between_baselines_deg(Ra: np.ndarray, ta: np.ndarray, Rb: np.ndarray, tb: np.ndarray) -> float:
    """Angle between the baseline directions (camera-2 centres seen from camera 1) of two poses, degrees."""
    a, b = centre_of(Ra, ta), centre_of(Rb, tb)
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


class PoseChart:
    """Local coordinates around a pose: x[:3] an angle-axis left perturbation of R, x[3:] a tangent step of the unit
    centre (renormalised)."""

    def __init__(self, R: np.ndarray, t: np.ndarray):
        from .rotations import rotation_exp
        self._exp = rotation_exp
        self.R = np.asarray(R, float)
        self.c = centre_of(R, t)
        a = np.eye(3)[int(np.argmin(np.abs(self.c)))]
        b1 = np.cross(self.c, a)
        self.b1 = b1 / np.linalg.norm(b1)
        self.b2 = np.cross(self.c, self.b1)

    def pose(self, x: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        R = self._exp(x[:3]) @ self.R
        c = self.c + x[3] * self.b1 + x[4] * self.b2
        c = c / np.linalg.norm(c)
        return R, -R @ c

    def sampson_jacobian(self, x: np.ndarray, rays1: np.ndarray, rays2: np.ndarray) -> np.ndarray:
        """(N, 5) derivatives of :func:`sampson_residuals` at ``pose(x)`` with respect to x, in closed form.

        With R(x) = exp(ω)R₀, a step dω moves R by [φ]×R, φ = J_l(ω)dω (the left Jacobian of SO(3)); the centre
        c = v/|v|, v = c₀ + a b₁ + b b₂, moves by dc = (I − ccᵀ)(b₁da + b₂db)/|v|. Then t = −Rc moves by
        dt = [Rc]×φ − R dc and E = [t]×R by dE = [dt]×R + [t]×[φ]×R. The Sampson residual r = x₂ᵀEx₁/d,
        d² = (Ex₁)₁² + (Ex₁)₂² + (Eᵀx₂)₁² + (Eᵀx₂)₂², moves by dr = (x₂ᵀdEx₁ − r dd)/d with
        dd = ((Ex₁)₁(dEx₁)₁ + (Ex₁)₂(dEx₁)₂ + (Eᵀx₂)₁(dEᵀx₂)₁ + (Eᵀx₂)₂(dEᵀx₂)₂)/d."""
        w = np.asarray(x[:3], float)
        R, t = self.pose(x)
        v = self.c + x[3] * self.b1 + x[4] * self.b2
        nv = float(np.linalg.norm(v))
        c = v / nv
        P = (np.eye(3) - np.outer(c, c)) / nv
        E = _skew(t) @ R
        x1 = rays1 / rays1[:, 2:3]
        x2 = rays2 / rays2[:, 2:3]
        Ex1 = x1 @ E.T
        Etx2 = x2 @ E
        num = np.einsum("ij,ij->i", x2, Ex1)
        d = np.sqrt(Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2)
        d = np.maximum(d, 1e-300)
        r = num / d
        Jl = _left_jacobian(w)
        Rc = R @ c
        cols = []
        for k in range(5):
            if k < 3:
                phi = Jl[:, k]
                dR = _skew(phi) @ R
                dt = np.cross(Rc, phi)
            else:
                dc = P @ (self.b1 if k == 3 else self.b2)
                dR = np.zeros((3, 3))
                dt = -R @ dc
            dE = _skew(dt) @ R + _skew(t) @ dR
            dEx1 = x1 @ dE.T  # rows dE x₁
            dEtx2 = x2 @ dE  # rows dEᵀ x₂
            dnum = np.einsum("ij,ij->i", x2, dEx1)
            dd = (Ex1[:, 0] * dEx1[:, 0] + Ex1[:, 1] * dEx1[:, 1] + Etx2[:, 0] * dEtx2[:, 0]
                  + Etx2[:, 1] * dEtx2[:, 1]) / d
            cols.append((dnum - r * dd) / d)
        return np.stack(cols, axis=1)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _left_jacobian(w: np.ndarray) -> np.ndarray:
    """J_l(ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×², θ = |ω| (series below 1e-6)."""
    th = float(np.linalg.norm(w))
    K = _skew(w)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return np.eye(3) + (1 - math.cos(th)) / th ** 2 * K + (th - math.sin(th)) / th ** 3 * (K @ K)


def _least_squares(rays1: np.ndarray, rays2: np.ndarray, R: np.ndarray, t: np.ndarray,
                   noise: Optional[NoiseModel], plane: bool) -> Tuple[np.ndarray, np.ndarray]:
    """Local minimum of Σ r_i² (``noise`` None) or of the noise model's loss from (R, t), r the :func:`residuals`,
    by scipy's trust-region least squares over :class:`PoseChart` coordinates."""
    from scipy.optimize import least_squares

    chart = PoseChart(R, t)

    def fun(x: np.ndarray) -> np.ndarray:
        return residuals(*chart.pose(x), rays1, rays2, plane)

    def jac(x: np.ndarray) -> np.ndarray:
        return chart.sampson_jacobian(x, rays1, rays2)

    kw: dict = {"loss": "linear"} if noise is None else {"loss": noise.scipy_loss, "f_scale": noise.scale_rad}
    res = least_squares(fun, np.zeros(5), jac=jac if plane else "2-point", method="trf", x_scale=1.0, **kw)
    return chart.pose(res.x)


def _geodesic(R0: np.ndarray, t0: np.ndarray, R1: np.ndarray, t1: np.ndarray,
              s: float) -> Tuple[np.ndarray, np.ndarray]:
    """The pose a fraction s of the way from (R0, t0) to (R1, t1): rotation along the geodesic, unit centre slerped."""
    from .rotations import rotation_exp
    R = rotation_exp(s * _log(R1 @ R0.T)) @ R0
    c0, c1 = centre_of(R0, t0), centre_of(R1, t1)
    om = math.atan2(float(np.linalg.norm(np.cross(c0, c1))), float(c0 @ c1))
    if om < 1e-12:
        c = c0
    else:
        c = (math.sin((1 - s) * om) * c0 + math.sin(s * om) * c1) / math.sin(om)
    c = c / np.linalg.norm(c)
    return R, -R @ c


def _log(R: np.ndarray) -> np.ndarray:
    """Angle-axis vector of a rotation matrix (radians): θ = atan2(|w|, (tr R − 1)/2), w = vee(R − Rᵀ)/2, exact
    for angles below 3 rad (the pull-back's paths are far shorter); :func:`certinit.rotations.rotation_log`
    beyond, where w loses its precision."""
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sn = float(np.linalg.norm(w))
    th = math.atan2(sn, 0.5 * (float(np.trace(R)) - 1.0))
    if th > 3.0:
        from .rotations import rotation_log
        return rotation_log(R)
    return w * (th / sn) if sn > 1e-300 else w


def _pull_back(rays1: np.ndarray, rays2: np.ndarray, R0: np.ndarray, t0: np.ndarray, R1: np.ndarray, t1: np.ndarray,
               level_rad: float) -> Tuple[np.ndarray, np.ndarray]:
    """The furthest pose along the geodesic from the feasible (R0, t0) towards (R1, t1) found at exact error ≤ L
    (bisection; the error need not be monotone along the path, so only poses checked feasible are returned). The
    bisection watches the correspondences within ``ACTIVE_SHARE`` of L at either end (the others are far from L all
    along such short paths), and its result is checked against every one; if that check fails, it runs again on
    all of them."""
    e0, e1 = exact_errors(R0, t0, rays1, rays2), exact_errors(R1, t1, rays1, rays2)
    watch = np.flatnonzero((e0 >= ACTIVE_SHARE * level_rad) | (e1 >= ACTIVE_SHARE * level_rad))
    for idx in (watch, None):
        r1, r2 = (rays1, rays2) if idx is None else (rays1[idx], rays2[idx])
        lo, hi = 0.0, 1.0
        best = (R0, t0)
        for _ in range(PULL_BACK_STEPS):
            mid = 0.5 * (lo + hi)
            P = _geodesic(R0, t0, R1, t1, mid)
            if r1.shape[0] == 0 or float(np.max(exact_errors(*P, r1, r2))) <= level_rad:
                lo, best = mid, P
            else:
                hi = mid
        if idx is None or float(np.max(exact_errors(*best, rays1, rays2))) <= level_rad:
            return best
    return R0, t0  # not reached: the full-set pass returns


def _polish_on_boundary(rays1: np.ndarray, rays2: np.ndarray, R: np.ndarray, t: np.ndarray, level_rad: float,
                        noise: NoiseModel, plane: bool) -> Tuple[np.ndarray, np.ndarray]:
    """A pulled-back pose lies on the level set's boundary but is not the constrained minimum. Minimise the robust
    cost plus a quadratic penalty on every error above L (``PENALTY_WEIGHTS``, increasing) by the same trust-region
    least squares, over the correspondences within ``ACTIVE_SHARE`` of L at the start (the others cannot reach L in
    the small moves this makes; the result is checked against every one), then pull back to exact feasibility.
    Returns the start itself unless a pose checked feasible and cheaper is found. (SLSQP was tried first: on the same
    inputs its result changed from call to call within one process, and the written pose must be reproducible.)"""
    from scipy.optimize import least_squares

    e0 = exact_errors(R, t, rays1, rays2)
    active = np.flatnonzero(e0 >= ACTIVE_SHARE * level_rad)
    if active.size == 0:
        return R, t
    r1a, r2a = rays1[active], rays2[active]
    n = rays1.shape[0]
    start_cost = noise.mean_loss(residuals(R, t, rays1, rays2, plane))
    Rc, tc = R, t
    for w in PENALTY_WEIGHTS:
        chart = PoseChart(Rc, tc)

        def fun(x: np.ndarray, chart: PoseChart = chart, w: float = w) -> np.ndarray:
            Rx, tx = chart.pose(x)
            over = np.maximum(exact_errors(Rx, tx, r1a, r2a) - level_rad, 0.0)
            return np.concatenate([residuals(Rx, tx, rays1, rays2, plane), math.sqrt(w) * over])

        def jac(x: np.ndarray, chart: PoseChart = chart, w: float = w) -> np.ndarray:
            # the residuals' Jacobian in closed form, the penalty rows' by forward differences (few rows)
            top = chart.sampson_jacobian(x, rays1, rays2)
            base = exact_errors(*chart.pose(x), r1a, r2a)
            low = np.empty((active.size, 5))
            for k in range(5):
                xk = x.copy()
                xk[k] += FD_STEP
                low[:, k] = (exact_errors(*chart.pose(xk), r1a, r2a) - base) / FD_STEP
            low *= math.sqrt(w) * (base > level_rad)[:, None]
            return np.vstack([top, low])

        def loss(z: np.ndarray) -> np.ndarray:
            out = np.vstack([z, np.ones_like(z), np.zeros_like(z)])  # the penalty rows: plain squares
            out[:, :n] = noise.scipy_loss(z[:n])
            return out

        res = least_squares(fun, np.zeros(5), jac=jac if plane else "2-point", method="trf", loss=loss,
                            f_scale=noise.scale_rad)
        Rc, tc = chart.pose(res.x)
    if not float(np.max(exact_errors(Rc, tc, rays1, rays2))) <= level_rad:
        Rc, tc = _pull_back(rays1, rays2, R, t, Rc, tc, level_rad)
    if noise.mean_loss(residuals(Rc, tc, rays1, rays2, plane)) < start_cost:
        return Rc, tc
    return R, t


def fit_noise(r: np.ndarray) -> NoiseModel:
    """The zero-mean Student-t law of the residuals by maximum likelihood (scipy.stats.t.fit), ν kept in
    [MIN_DOF, MAX_DOF], s floored at 1e-9 rad (exact data); a Cauchy law at the MAD scale if the fit fails."""
    from scipy import stats

    r = np.asarray(r, float)
    mad = max(MAD_TO_SIGMA * float(np.median(np.abs(r))), 1e-9)
    try:
        with np.errstate(all="ignore"):
            dof, _, scale = stats.t.fit(r / mad, floc=0.0)
        dof, scale = float(dof), float(scale) * mad
        if not (math.isfinite(dof) and math.isfinite(scale) and scale > 0):
            raise ValueError("no finite t fit")
    except (ValueError, RuntimeError, FloatingPointError):
        return NoiseModel(MIN_DOF, mad)
    return NoiseModel(min(max(dof, MIN_DOF), MAX_DOF), max(scale, 1e-9))


def noise_model(rays1: np.ndarray, rays2: np.ndarray, R: np.ndarray, t: np.ndarray,
                plane: bool) -> Tuple[NoiseModel, Tuple[np.ndarray, np.ndarray]]:
    """(the fitted noise model, the plain least-squares pose its residuals were taken at, from (R, t))."""
    P = _least_squares(rays1, rays2, R, t, None, plane)
    r = residuals(*P, rays1, rays2, plane)
    if not np.all(np.isfinite(r)):
        P, r = (R, t), residuals(R, t, rays1, rays2, plane)
    return fit_noise(r), P


def refine_in_region(rays1: np.ndarray, rays2: np.ndarray, R: np.ndarray, t: np.ndarray, level_rad: float, *,
                     starts: Sequence[Tuple[np.ndarray, np.ndarray]] = (),
                     rotation_extent_deg: float = math.inf,
                     translation_extent_deg: float = math.inf) -> RefinedPose:
    """The robust least-squares pose within the certified region at ``level_rad`` (module docstring).

    ``(R, t)``: the L∞-optimal pose (cam2_from_cam1, its exact error ≤ ``level_rad``); ``starts``: other poses to
    start from (COLMAP's stored one, RANSAC's); ``rotation_extent_deg`` / ``translation_extent_deg``: the proven
    extents of the region around (R, t), checked after the fact (inf: not bounded). Never raises for a bad start:
    a start whose refinement fails is skipped, and the L∞ pose itself is the fallback (``source == "linf"``).
    ``rays1``/``rays2``: (N, 3) unit bearings of the used correspondences."""
    R = np.asarray(R, float)
    t = np.asarray(t, float) / max(float(np.linalg.norm(t)), 1e-300)
    r1 = np.ascontiguousarray(rays1, dtype=np.float64)
    r2 = np.ascontiguousarray(rays2, dtype=np.float64)
    plane = uses_image_plane(r1, r2)
    noise, plain = noise_model(r1, r2, R, t, plane)
    linf_cost = pose_cost(R, t, r1, r2, noise, plane)
    best: Tuple[PoseCost, np.ndarray, np.ndarray, str, bool] = (linf_cost, R, t, UNREFINED, False)
    cands = [("L∞ pose", R, t), ("plain least squares", plain[0], plain[1])]
    cands += [(f"start {k}", np.asarray(a, float), np.asarray(b, float)) for k, (a, b) in enumerate(starts)]
    for name, R0, t0 in cands:
        try:
            Ro, to = _least_squares(r1, r2, R0, t0, noise, plane)
            pulled = False
            if not float(np.max(exact_errors(Ro, to, r1, r2))) <= level_rad:
                Ro, to = _pull_back(r1, r2, R, t, Ro, to, level_rad)
                Ro, to = _polish_on_boundary(r1, r2, Ro, to, level_rad, noise, plane)
                pulled = True
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as e:  # a degenerate start: skip it
            logger.debug("refinement from %s failed: %s", name, e)
            continue
        cost = pose_cost(Ro, to, r1, r2, noise, plane)
        if cost.max_error_rad <= level_rad and cost.robust_cost < best[0].robust_cost:
            best = (cost, Ro, to / np.linalg.norm(to), name, pulled)
    cost, Rb, tb, start, pulled = best
    drot = angle_between_rotations_deg(R, Rb)
    dtra = angle_between_baselines_deg(R, t, Rb, tb)
    if start != UNREFINED and not (cost.max_error_rad <= level_rad and drot <= rotation_extent_deg
                                and dtra <= translation_extent_deg):
        # Cannot happen unless the region proof fails: every pose of error ≤ L lies within the extents.
        logger.error("refined pose outside the certified region (error %.3g rad vs L %.3g, %.3f° / %.3f° vs "
                     "%.3f° / %.3f°): the L∞ pose is kept", cost.max_error_rad, level_rad, drot, dtra,
                     rotation_extent_deg, translation_extent_deg)
        cost, Rb, tb, start, pulled, drot, dtra = linf_cost, R, t, UNREFINED, False, 0.0, 0.0
    return RefinedPose(rotation=Rb, translation=tb, cost=cost, source="linf" if start == UNREFINED else "refined",
                       start=start, pulled_back=pulled, level_rad=float(level_rad), rotation_from_linf_deg=drot,
                       translation_from_linf_deg=dtra)
