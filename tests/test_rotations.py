"""certinit.rotations: the one quaternion convention (w, x, y, z), w ≥ 0, of every stored rotation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from certinit.rotations import matrix_from_quat_wxyz, quat_wxyz_from_matrix, rotation_exp


def test_round_trip_and_sign():
    Rs = Rotation.random(200, random_state=0).as_matrix()
    for R in Rs:
        q = quat_wxyz_from_matrix(R)
        assert q.shape == (4,) and q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        assert np.allclose(matrix_from_quat_wxyz(q), R, atol=1e-12)
        assert np.allclose(matrix_from_quat_wxyz(-q), R, atol=1e-12)  # either sign is the same rotation


def test_known_values():
    assert np.allclose(quat_wxyz_from_matrix(np.eye(3)), [1, 0, 0, 0])
    Rz = Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()  # 90° about z: (cos 45°, 0, 0, sin 45°)
    assert np.allclose(quat_wxyz_from_matrix(Rz), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    assert np.allclose(matrix_from_quat_wxyz([0, 1, 0, 0]), np.diag([1.0, -1.0, -1.0]))  # 180° about x


def test_agrees_with_scipy():
    # The conversions go through pycolmap; scipy's Rotation is the independent implementation they must match,
    # on random rotations and on the hard cases (identity, angles near and at 180°, non-unit quaternions).
    rng = np.random.default_rng(3)
    rotvecs = [rng.normal(size=3) * rng.uniform(0, np.pi) for _ in range(500)]
    rotvecs += [np.zeros(3), np.array([1e-12, 0, 0]), np.array([np.pi, 0, 0]), np.array([0, 0, -np.pi]),
                np.array([0.0, np.pi - 1e-9, 0.0]), np.pi / np.sqrt(3) * np.ones(3)]
    for v in rotvecs:
        R = Rotation.from_rotvec(v).as_matrix()
        assert np.allclose(rotation_exp(v), R, atol=1e-12)
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        q = np.array([w, x, y, z])
        q_ours = quat_wxyz_from_matrix(R)
        # the same rotation (at 180° the sign of w = 0 is a convention): equal up to sign, w ≥ 0
        assert q_ours[0] >= 0 and min(np.abs(q_ours - q).max(), np.abs(q_ours + q).max()) < 1e-12
        assert np.allclose(matrix_from_quat_wxyz(2.5 * q), R, atol=1e-12)
