//! Small fixed-size vector and rotation helpers. Plain `[f64; 3]` arrays keep the per-cube hot path free of
//! allocation and of generic-matrix overhead; nalgebra is used only where a real decomposition (SVD) is needed.

/// A 3-vector (a point, a direction, an angle-axis rotation vector).
pub type V3 = [f64; 3];
/// A 3×3 matrix, row-major (`m[row][col]`); a rotation acts as `mat_vec(m, x)`.
pub type M3 = [[f64; 3]; 3];

/// a · b
#[inline(always)]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// a × b
#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// |a|, the Euclidean norm.
#[inline(always)]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// s a
#[inline(always)]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
/// a + b
#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// a − b
#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// s a + b
#[inline(always)]
pub fn axpy(s: f64, a: V3, b: V3) -> V3 {
    [s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2]]
}
/// a / |a| (NaN for the zero vector).
#[inline(always)]
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    scale(a, 1.0 / n)
}
/// Angle between two vectors in radians, accurate for tiny and near-π angles (atan2 of |a×b| and a·b).
#[inline(always)]
pub fn angle(a: V3, b: V3) -> f64 {
    norm(cross(a, b)).atan2(dot(a, b))
}
/// Some unit vector perpendicular to the unit vector `a`.
pub fn any_perpendicular(a: V3) -> V3 {
    let c = if a[0].abs() < 0.6 {
        [1.0, 0.0, 0.0]
    } else if a[1].abs() < 0.6 {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    normalize(cross(a, c))
}

/// m v
#[inline(always)]
pub fn mat_vec(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
/// mᵀ v
#[inline(always)]
pub fn mat_t_vec(m: &M3, v: V3) -> V3 {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}
/// a b
pub fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}
/// aᵀ
pub fn transpose(a: &M3) -> M3 {
    [
        [a[0][0], a[1][0], a[2][0]],
        [a[0][1], a[1][1], a[2][1]],
        [a[0][2], a[1][2], a[2][2]],
    ]
}
/// The identity matrix.
pub fn identity() -> M3 {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}
/// [a]×, the cross-product matrix: skew(a) v = a × v.
pub fn skew(a: V3) -> M3 {
    [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]
}

/// Rodrigues: the rotation exp([r]×) of angle |r| (radians) about r/|r|.
pub fn rotation_from_rotvec(r: V3) -> M3 {
    let th2 = dot(r, r);
    let th = th2.sqrt();
    // Series for small angles keeps full precision where (1-cos)/θ² cancels.
    let (a, b) = if th < 1e-4 {
        (
            1.0 - th2 / 6.0 + th2 * th2 / 120.0,
            0.5 - th2 / 24.0 + th2 * th2 / 720.0,
        )
    } else {
        (th.sin() / th, (1.0 - th.cos()) / th2)
    };
    let k = skew(r);
    let k2 = mat_mul(&k, &k);
    let mut m = identity();
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] += a * k[i][j] + b * k2[i][j];
        }
    }
    m
}

/// Angle-axis vector of a rotation matrix (|r| ≤ π), robust near 0 and π via the quaternion.
pub fn rotvec_from_rotation(m: &M3) -> V3 {
    let q = quat_from_rotation(m);
    let (w, v) = (q[0], [q[1], q[2], q[3]]);
    let s = norm(v);
    if s < 1e-300 {
        return [0.0; 3];
    }
    let th = 2.0 * s.atan2(w);
    scale(v, th / s)
}

/// Unit quaternion (w, x, y, z) with w ≥ 0 of a rotation matrix (Shepperd's method).
pub fn quat_from_rotation(m: &M3) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sgn = if q[0] < 0.0 { -1.0 } else { 1.0 };
    [sgn * q[0] / n, sgn * q[1] / n, sgn * q[2] / n, sgn * q[3] / n]
}

/// Left Jacobian of SO(3): J_l(φ) = Σ_k [φ]×^k/(k+1)!, so that exp(φ+δ) = exp(J_l(φ)δ + O(|δ|²)) exp(φ).
pub fn left_jacobian(phi: V3) -> M3 {
    let th2 = dot(phi, phi);
    let th = th2.sqrt();
    let (a, b) = if th < 1e-4 {
        (
            0.5 - th2 / 24.0 + th2 * th2 / 720.0,
            1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0,
        )
    } else {
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    let k = skew(phi);
    let k2 = mat_mul(&k, &k);
    let mut m = identity();
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] += a * k[i][j] + b * k2[i][j];
        }
    }
    m
}

/// Angle of the rotation aᵀb (the angle metric d∠ of the paper), radians in [0, π].
pub fn rotation_distance(a: &M3, b: &M3) -> f64 {
    let m = mat_mul(&transpose(a), b);
    norm(rotvec_from_rotation(&m))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn rotvec_roundtrip_and_jacobian() {
        for r in [
            [0.1, -0.2, 0.3],
            [1e-9, 0.0, 2e-9],
            [3.0, 0.5, -0.2],
            [0.0, 0.0, std::f64::consts::PI - 2.65e-6], // just below π (a near-π rotation, not π itself)
        ] {
            let m = rotation_from_rotvec(r);
            let r2 = rotvec_from_rotation(&m);
            let m2 = rotation_from_rotvec(r2);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((m[i][j] - m2[i][j]).abs() < 1e-12);
                }
            }
            // Finite-difference check of the left Jacobian: exp(r+hδ)exp(r)ᵀ ≈ exp(h J_l δ).
            let j = left_jacobian(r);
            for d in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.4, 0.5]] {
                let h = 1e-6;
                let m_plus = rotation_from_rotvec(axpy(h, d, r));
                let w = rotvec_from_rotation(&mat_mul(&m_plus, &transpose(&m)));
                let jd = mat_vec(&j, d);
                for k in 0..3 {
                    assert!((w[k] / h - jd[k]).abs() < 1e-5, "{:?} {:?}", w, jd);
                }
            }
        }
    }
}
