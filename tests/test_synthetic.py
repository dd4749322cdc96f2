"""certinit.synthetic: ground truth consistency, pixel-noise conversion, visibility, outliers, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from certinit.synthetic import (
    MOTIONS,
    backproject_perspective,
    make_problem,
    perspective_pair,
    project_perspective,
    spherical_pair,
)


def _ang(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


@pytest.mark.parametrize("kind", list(MOTIONS) + ["360"])
def test_noise_free_geometry_and_frames(kind):
    kw = {"noise_rad": 0.0} if kind == "360" else {"noise_px": 0.0}
    p = make_problem(kind, 200, seed=3, **kw)
    assert p.rays1.shape == p.rays2.shape == (200, 3) and p.points.shape == (200, 3)
    assert np.allclose(np.linalg.norm(p.rays1, axis=1), 1, atol=1e-15)
    assert np.allclose(np.linalg.norm(p.rays2, axis=1), 1, atol=1e-15)
    assert np.allclose(p.R @ p.R.T, np.eye(3), atol=1e-14) and np.linalg.det(p.R) > 0
    assert np.allclose(p.t, -p.R @ p.c)
    X = p.points
    assert np.max(_ang(p.rays1, X)) <= 1e-12
    x2 = X @ p.R.T + p.t  # cam2_from_cam1 applied to the points
    assert np.max(_ang(p.rays2, x2)) <= 1e-12
    assert np.max(_ang(p.rays2, (X - p.c) @ p.R.T)) <= 1e-12  # = R (X - c)
    if kind == "pure_rotation":
        assert np.linalg.norm(p.c) == 0 and np.all(p.t_unit == 0)
    else:
        assert np.linalg.norm(p.c) == pytest.approx(1.0)
        assert np.linalg.norm(p.t_unit) == pytest.approx(1.0)
        pose = p.rigid3d()
        assert np.allclose(pose.rotation.matrix(), p.R) and np.allclose(pose.translation, p.t_unit)
    if kind != "360":
        # in front of both cameras and inside both images
        assert np.all(X[:, 2] > 0) and np.all(x2[:, 2] > 0)
        w, h = p.meta["width_px"], p.meta["height_px"]
        for pts in (X, x2):
            px = project_perspective(pts, p.focal_px, w, h)
            assert np.all((px >= 0) & (px <= [w, h]))
    if kind == "facing":
        # camera 2 looks back at camera 1: its optical axis points along -z of camera 1
        assert (p.R.T @ np.array([0, 0, 1.0]))[2] < -0.9


def test_pixel_noise_is_in_pixels():
    """Noisy bearings re-projected to pixels differ from the noise-free projection by N(0, σ²) per coordinate."""
    p = perspective_pair(4000, noise_px=0.5, seed=1, fov_deg=60, focal_px=800)
    w, h = p.meta["width_px"], p.meta["height_px"]
    assert w == pytest.approx(2 * 800 * np.tan(np.pi / 6))
    d1 = project_perspective(p.rays1, 800, w, h) - project_perspective(p.points, 800, w, h)
    x2 = p.points @ p.R.T + p.t
    d2 = project_perspective(p.rays2, 800, w, h) - project_perspective(x2, 800, w, h)
    for d in (d1, d2):
        assert np.std(d) == pytest.approx(0.5, rel=0.05)
        assert abs(np.mean(d)) < 0.03
    # round trip of the projection helpers
    px = np.array([[0.0, 0.0], [w / 2, h / 2], [w, h]])
    assert np.allclose(project_perspective(backproject_perspective(px, 800, w, h), 800, w, h), px)


def test_spherical_noise_and_coverage():
    p = spherical_pair(5000, noise_rad=1e-3, seed=2)
    e1 = _ang(p.rays1, p.points)
    # tangent-plane Gaussian with σ per coordinate: the angle is Rayleigh with mean σ·√(π/2)
    assert np.mean(e1) == pytest.approx(1e-3 * np.sqrt(np.pi / 2), rel=0.05)
    assert np.min(p.rays1[:, 2]) < -0.99 and np.max(p.rays1[:, 2]) > 0.99  # whole sphere
    assert np.sum(p.rays1[:, 2] < 0) > 2000


@pytest.mark.parametrize("kind", ["sideways", "360"])
def test_outliers(kind):
    p = make_problem(kind, 100, seed=4, outlier_ratio=0.2)
    assert np.sum(~p.inliers) == 20
    if kind == "360":
        true2 = (p.points - p.c) @ p.R.T
        e = _ang(p.rays2, true2)
        assert np.all(e[~p.inliers] > 1e-3)
    else:
        w, h = p.meta["width_px"], p.meta["height_px"]
        x2 = p.points @ p.R.T + p.t
        d = np.linalg.norm(project_perspective(p.rays2, p.focal_px, w, h) - project_perspective(x2, p.focal_px, w, h),
                           axis=1)
        assert np.all(d[~p.inliers] > 1.0 - 1e-9)


def test_deterministic_by_seed():
    a = make_problem("general", 50, seed=7)
    b = make_problem("general", 50, seed=7)
    c = make_problem("general", 50, seed=8)
    assert np.array_equal(a.rays1, b.rays1) and np.array_equal(a.rays2, b.rays2) and np.array_equal(a.R, b.R)
    assert not np.array_equal(a.rays1, c.rays1)


def test_tiny_baseline_and_bad_args():
    p = perspective_pair(30, motion="pure_rotation", baseline=1e-4, noise_px=0.0, seed=1)
    assert np.linalg.norm(p.c) == pytest.approx(1e-4)
    assert np.linalg.norm(p.c_unit) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        perspective_pair(0)
    with pytest.raises(ValueError):
        perspective_pair(10, fov_deg=200)
    with pytest.raises(ValueError):
        make_problem("nope", 10)


def test_clustered_and_collinear_points():
    """patch: image-1 points inside a patch of that fraction of the image; line_width_px: within that many
    pixels of one line."""
    p = perspective_pair(200, fov_deg=60.0, patch=0.125, noise_px=0.0, seed=4)
    w, h = p.meta["width_px"], p.meta["height_px"]
    px1 = project_perspective(p.points, p.focal_px, w, h)
    span = px1.max(axis=0) - px1.min(axis=0)
    assert np.all(span <= 0.125 * np.array([w, h]) + 1e-6)
    q = perspective_pair(200, fov_deg=60.0, line_width_px=2.0, noise_px=0.0, seed=4)
    px1 = project_perspective(q.points, q.focal_px, w, h)
    centred = px1 - px1.mean(axis=0)
    normal = np.linalg.svd(centred)[2][1]  # the direction of least spread
    assert np.max(np.abs(centred @ normal)) <= 4.0 + 1e-6
    with pytest.raises(ValueError):
        perspective_pair(10, patch=0.0)
