//! Rotation uncertainty over an angle-axis cube (docs/method.md §5).
//!
//! For a cube with centre r̄ and half-side σ and any rotation R = exp([r]×) in it, the angle
//! ∠(Rᵀp, R̄ᵀp) must be bounded for every camera-2 bearing p:
//! - paper bound: ≤ d∠(R, R̄) ≤ |r − r̄| ≤ √3·σ (Lemma 3.2);
//! - point-dependent bound: ∠ = 2·asin(|p × vec(q_R ⊗ q̄*)|); the quaternion map is expanded to first order
//!   (vec(q_R ⊗ q̄*) = J_l(r̄)δ/2 + E, δ = r − r̄) with the rigorous remainder
//!   |E| ≤ (|δ|²/8)·C((|r̄| + |δ|)/2) ([`exp_second_derivative_bound`]), and the first-order term is a convex
//!   function of δ, so its maximum over the cube is at a vertex. The result is min(point bound, √3·σ).

use crate::geometry::*;

/// C(m) ≥ |D²exp[x](d, d)| for every pure quaternion x with |x| ≤ m and unit d, exp(x) = (cos|x|, sinc|x|·x)
/// (docs/method.md §3.2): the scalar part's second derivative is a convex combination of −cos|x| and
/// −sinc|x| (≤ 1); the vector part's is 2s'(n·d)d + [|x|s''(n·d)² + s'(1 − (n·d)²)]n with s = sinc, and
/// s' = −∫₀¹ t sin(|x|t) dt, s'' = −∫₀¹ t² cos(|x|t) dt give |s'| ≤ min(|x|/3, 1/2), ||x|s''| ≤ |x|/3, so it is
/// at most min(2m/3, 1) + m/3. Never above the power series' termwise bound e^m (1 + m² ≤ e^{2m}), and ~2.7×
/// below it at m = π/2, the far side of the rotation ball.
pub fn exp_second_derivative_bound(m: f64) -> f64 {
    let v = (2.0 * m / 3.0).min(1.0) + m / 3.0;
    (1.0 + v * v).sqrt()
}

/// Per-cube precomputation for the point-dependent bound.
#[derive(Clone, Copy, Debug)]
pub struct CubeRotationBound {
    /// √3σ (radians): the paper's bound on the rotation angle between any rotation of the cube and its centre.
    pub sqrt3_sigma: f64,
    /// J_l(r̄)·δ_k/2 for the four vertex directions δ_k = σ(±1, ±1, 1) (the other four are their negatives).
    h: [V3; 4],
    remainder: f64,
    /// Use the point-dependent bound (docs/method.md §3.2); false: √3σ for every point (the paper's).
    pub point_dependent: bool,
    /// sin/cos of √3σ, and sin(√3σ/2), for the trigonometry-free path.
    sc_sqrt3: (f64, f64),
    half_sin_sqrt3: f64,
    /// For the directional margin (docs/method.md §5.3): J_l(r̄), σ and the second-order remainder κ.
    pub jl: M3,
    /// σ, the cube's half-side (radians).
    pub sigma: f64,
    /// κ, the bound on the second-order remainder of the directional margin.
    pub kappa: f64,
    h2: [f64; 4],
}

impl CubeRotationBound {
    /// The bound of the cube with angle-axis `centre` and `half_side` (radians).
    pub fn new(centre: V3, half_side: f64, point_dependent: bool) -> Self {
        let s3 = 3f64.sqrt() * half_side;
        let j = left_jacobian(centre);
        let mut h = [[0.0; 3]; 4];
        let dirs = [[1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [-1.0, 1.0, 1.0], [-1.0, -1.0, 1.0]];
        for k in 0..4 {
            h[k] = scale(mat_vec(&j, scale(dirs[k], half_side)), 0.5);
        }
        let dmax = s3;
        // Taylor's theorem along s ↦ exp((r̄ + sδ)/2): |E| ≤ ½·¼|δ|²·sup|D²exp| over the segment (|x| ≤ m).
        let remainder = dmax * dmax / 8.0 * exp_second_derivative_bound((norm(centre) + dmax) / 2.0);
        // Rounding allowance: the bound is used as an outer radius, so round it up generously.
        CubeRotationBound {
            sqrt3_sigma: s3,
            h,
            remainder: remainder * (1.0 + 1e-12) + 1e-15,
            point_dependent,
            sc_sqrt3: s3.sin_cos(),
            half_sin_sqrt3: if s3 < std::f64::consts::PI {
                (0.5 * s3).sin()
            } else {
                1.0
            },
            jl: j,
            h2: [dot(h[0], h[0]), dot(h[1], h[1]), dot(h[2], h[2]), dot(h[3], h[3])],
            sigma: half_side,
            // |Q_Lᵀp − p − p×ω| ≤ (1−w)|ω| + 2|E| + 2|q_v|² with |q_v| ≤ √3σ/2, |ω| ≤ √3σ, 1−w ≤ |q_v|².
            kappa: ((0.75 * half_side * half_side) * s3 + 2.0 * remainder + 1.5 * half_side * half_side) * (1.0 + 1e-9)
                + 1e-15,
        }
    }

    /// Upper bound (radians) on ∠(Rᵀp, R̄ᵀp) over the cube, for a unit vector p.
    #[inline(always)]
    pub fn radius(&self, p: V3) -> f64 {
        if !self.point_dependent {
            return self.sqrt3_sigma;
        }
        let mut m2 = 0.0f64;
        for k in 0..4 {
            let c = cross(p, self.h[k]);
            m2 = m2.max(dot(c, c));
        }
        let s = m2.sqrt() * (1.0 + 1e-12) + self.remainder;
        if s >= 1.0 {
            return self.sqrt3_sigma;
        }
        (2.0 * s.asin()).min(self.sqrt3_sigma)
    }
}

impl CubeRotationBound {
    /// Upper bound (radians) on the rotation distance d∠(R, R̄) over the cube: d∠ = 2·asin|vec(q_R ⊗ q̄*)| and
    /// |vec(q_R ⊗ q̄*)| ≤ max over vertices |J_l(r̄)δ/2| + |E| (convex first-order term, docs/method.md §5), never
    /// above √3σ (Lemma 3.2). Used by the first-order camera-pose bound (docs/method.md §9).
    pub fn rotation_distance_bound(&self) -> f64 {
        let m2 = self.h2.iter().cloned().fold(0.0, f64::max);
        let s = m2.sqrt() * (1.0 + 1e-12) + 1e-18 + self.remainder;
        if s >= 1.0 {
            return self.sqrt3_sigma;
        }
        (2.0 * s.asin() * (1.0 + 1e-12)).min(self.sqrt3_sigma)
    }
}

impl CubeRotationBound {
    /// (sin ρ, cos ρ) of the same radius as [`radius`](Self::radius), without trigonometric calls;
    /// None when ρ ≥ π/2 (the correspondence then constrains nothing).
    #[inline(always)]
    pub fn sin_cos_radius(&self, p: V3) -> Option<(f64, f64)> {
        let s = if self.point_dependent {
            // |p × h|² = |h|² − (p·h)² for unit p (clamped at 0 against rounding; the 1e-12 factor covers it).
            let mut m2 = 0.0f64;
            for k in 0..4 {
                let d = dot(p, self.h[k]);
                m2 = m2.max(self.h2[k] - d * d);
            }
            m2.max(0.0).sqrt() * (1.0 + 1e-12) + 1e-18 + self.remainder
        } else {
            f64::INFINITY
        };
        if s >= self.half_sin_sqrt3 {
            // The √3σ bound is the smaller one.
            if self.sqrt3_sigma >= std::f64::consts::FRAC_PI_2 {
                return None;
            }
            return Some(self.sc_sqrt3);
        }
        // ρ = 2 asin(s): sin ρ = 2s√(1−s²), cos ρ = 1 − 2s²; ρ ≥ π/2 ⟺ s² ≥ 1/2.
        let s2 = s * s;
        if s2 >= 0.5 {
            return None;
        }
        Some((2.0 * s * (1.0 - s2).sqrt(), 1.0 - 2.0 * s2))
    }
}

/// Test helper: offset number k of a cube of half-side σ — its 8 vertices first, then uniform interior points.
#[cfg(test)]
pub(crate) fn cube_offset(rng: &mut rand_chacha::ChaCha8Rng, sigma: f64, k: usize) -> V3 {
    use rand::Rng;
    if sigma <= 0.0 {
        return [0.0; 3];
    }
    if k < 8 {
        let s = |bit: usize| if k & bit == 0 { sigma } else { -sigma };
        [s(1), s(2), s(4)]
    } else {
        [
            rng.gen_range(-sigma..sigma),
            rng.gen_range(-sigma..sigma),
            rng.gen_range(-sigma..sigma),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The remainder E = vec(q(r̄ + δ) ⊗ q̄*) − J_l(r̄)δ/2, computed from exact quaternions, never exceeds the bound,
    /// up to |r̄| = π and half-sides of 0.5; and C(m) bounds finite-difference second derivatives of exp.
    #[test]
    fn quaternion_remainder_holds_on_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let quat = |r: V3| -> [f64; 4] {
            let a = norm(r) / 2.0;
            let s = if a > 0.0 { a.sin() / (2.0 * a) } else { 0.5 };
            [a.cos(), r[0] * s, r[1] * s, r[2] * s]
        };
        let mut worst = 0.0f64;
        for it in 0..4000 {
            let dir = normalize([
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ]);
            let rn = if it % 4 == 0 {
                3.0 + 0.14 * rng.gen::<f64>()
            } else {
                rng.gen_range(0.0..std::f64::consts::PI)
            };
            let c = scale(dir, rn);
            let sigma = 10f64.powf(rng.gen_range(-4.0..-0.3));
            let b = CubeRotationBound::new(c, sigma, true);
            let qb = quat(c);
            let conj = [qb[0], -qb[1], -qb[2], -qb[3]];
            for k in 0..16 {
                let d = cube_offset(&mut rng, sigma, k);
                let q = quat(add(c, d));
                // vector part of q ⊗ conj
                let v = [
                    q[0] * conj[1] + q[1] * conj[0] + q[2] * conj[3] - q[3] * conj[2],
                    q[0] * conj[2] - q[1] * conj[3] + q[2] * conj[0] + q[3] * conj[1],
                    q[0] * conj[3] + q[1] * conj[2] - q[2] * conj[1] + q[3] * conj[0],
                ];
                let lin = scale(mat_vec(&b.jl, d), 0.5);
                let e = norm(sub(v, lin));
                assert!(e <= b.remainder, "|E| {e} > {} at |r̄| {rn}, σ {sigma}", b.remainder);
                worst = worst.max(e / b.remainder);
            }
        }
        // Not vacuous: some samples come within a factor of 4 of the bound.
        assert!(worst > 0.25, "{worst}");
        // C(m) against central second differences of exp along random lines (|x| ≤ m).
        for _ in 0..20000 {
            let m = rng.gen_range(0.0..1.7);
            let x = scale(
                normalize([
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                ]),
                m * rng.gen::<f64>().sqrt().min(0.999),
            );
            let d = normalize([
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ]);
            let h = 1e-4;
            // exp(x) = q(2x) in the helper's convention
            let (a, z, bq) = (
                quat(scale(sub(x, scale(d, h)), 2.0)),
                quat(scale(x, 2.0)),
                quat(scale(add(x, scale(d, h)), 2.0)),
            );
            let dd: f64 = (0..4)
                .map(|i| ((a[i] - 2.0 * z[i] + bq[i]) / (h * h)).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(
                dd <= exp_second_derivative_bound(m) * (1.0 + 1e-4) + 1e-5,
                "{dd} > C({m})"
            );
        }
    }

    /// Sampled rotations in the cube (vertices, edges and interior) never move p by more than the bound.
    #[test]
    fn point_bound_holds_on_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut gain = 0.0;
        let mut count = 0.0;
        for _ in 0..300 {
            let c = [
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-2.5..2.5),
            ];
            if norm(c) > 3.1 {
                continue;
            }
            let sigma = 10f64.powf(rng.gen_range(-6.0..-0.5));
            let b = CubeRotationBound::new(c, sigma, true);
            let rc = rotation_from_rotvec(c);
            for _ in 0..20 {
                let p = normalize([
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                ]);
                let rad = b.radius(p);
                // The trigonometry-free form describes the same radius.
                if let Some((sr, cr)) = b.sin_cos_radius(p) {
                    assert!(
                        (sr.atan2(cr) - rad).abs() <= 1e-12 * (1.0 + rad),
                        "{} vs {}",
                        sr.atan2(cr),
                        rad
                    );
                } else {
                    assert!(rad >= std::f64::consts::FRAC_PI_2 * (1.0 - 1e-12));
                }
                gain += rad / b.sqrt3_sigma;
                count += 1.0;
                let ubar = mat_t_vec(&rc, p);
                for k in 0..40 {
                    let d = cube_offset(&mut rng, sigma, k);
                    let r = rotation_from_rotvec(add(c, d));
                    let u = mat_t_vec(&r, p);
                    let ang = angle(u, ubar);
                    assert!(
                        ang <= rad * (1.0 + 1e-9) + 1e-15,
                        "angle {} > bound {} (σ={})",
                        ang,
                        rad,
                        sigma
                    );
                }
            }
        }
        assert!(
            gain / count < 0.95,
            "point-dependent bound should be tighter on average: {}",
            gain / count
        );
    }
}
