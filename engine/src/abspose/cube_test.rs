//! The relaxed test of one rotation cube at one level (docs/method.md §9.2, Lemmas 9–12): the cones of every
//! observation widened by the zeroth-order radius or the first-order term g(r_D), solved as a lazy SOCP; a
//! verified infeasibility prunes the cube, a feasible point gives a candidate pose.

use crate::abspose::data::PoseData;
use crate::abspose::lazy::{lazy_solve, Lazy};
use crate::abspose::options::{BoundOrder, FIRST_ORDER_MAX_RADIUS};
use crate::abspose::socp::AngleConstraint;
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use std::f64::consts::FRAC_PI_2;

/// g(r) = asin(√((sin r − r)² + (1 − cos r)²)), the first-order model's worst angular error for a rotation of
/// angle ≤ r (radians; docs/method.md §9.2, Lemma 11), rounded up. Valid (the asin argument < 1) for r ≤ 1.2.
pub(crate) fn first_order_term(r: f64) -> f64 {
    let r = r.max(0.0);
    let s_minus = if r < 0.1 {
        let r2 = r * r;
        -r * r2 * (1.0 / 6.0 - r2 * (1.0 / 120.0 - r2 * (1.0 / 5040.0 - r2 / 362880.0)))
    } else {
        r.sin() - r
    };
    let one_minus_cos = 2.0 * (0.5 * r).sin().powi(2);
    let f = (s_minus * s_minus + one_minus_cos * one_minus_cos).sqrt();
    f.min(1.0).asin() * (1.0 + 1e-10) + 1e-300
}

/// Solve (I + \[δr\]×) C = c' for C: the centre of the pose read off a first-order solution (C', δr), in the frame
/// of the points (docs/method.md §9.2, after Lemma 12).
pub(crate) fn undo_first_order(cp: V3, dr: V3) -> V3 {
    let k = dot(dr, dr);
    scale(add(sub(cp, cross(dr, cp)), scale(dr, dot(dr, cp))), 1.0 / (1.0 + k))
}

/// Outcome of the relaxed test of one cube at one level. `used` (every variant): the number of constraints in the
/// last SOCP solved.
#[derive(Clone, Debug)]
pub enum CubeOutcome {
    /// Verified: no rotation in the cube reaches the level.
    Pruned {
        /// Constraints in the last SOCP solved.
        used: usize,
    },
    /// The relaxation is satisfiable; the pose read off its solution (a candidate upper bound) if any:
    /// (R cam_from_world, C in the frame of the data's points). None when no observation gives a constraint.
    Feasible {
        /// The candidate pose (R, C).
        candidate: Option<(M3, V3)>,
        /// Constraints in the last SOCP solved.
        used: usize,
    },
    /// Not decided (solver trouble): the cube is kept.
    Undecided {
        /// Constraints in the last SOCP solved.
        used: usize,
    },
}

/// The relaxed test of the cube (angle-axis centre r̄ = `centre`, half-side σ = `half`, radians) at level ε = `eps`
/// (radians) with the relaxation `bound` (docs/method.md §9.2). `order`: observations tried first, the first `k0`
/// of them in the first SOCP. Pruned only on a verified Farkas certificate.
pub fn cube_test(
    d: &PoseData,
    centre: V3,
    half: f64,
    eps: f64,
    bound: BoundOrder,
    order: &[u32],
    k0: usize,
) -> CubeOutcome {
    let rbar = rotation_from_rotvec(centre);
    let cb = CubeRotationBound::new(centre, half, bound == BoundOrder::First);
    let (ball, common) = match bound {
        BoundOrder::First => {
            let rd = cb.rotation_distance_bound();
            if rd <= FIRST_ORDER_MAX_RADIUS {
                (Some(rd), Some(first_order_term(rd)))
            } else {
                (None, None)
            }
        }
        BoundOrder::Zeroth => (None, Some(cb.sqrt3_sigma)),
    };
    let cons: Vec<Option<AngleConstraint>> =
        d.x.iter()
            .zip(&d.v)
            .map(|(&x, &v)| {
                let widen = match common {
                    Some(g) => g,
                    None => cb.radius(v),
                };
                // 1e-15: allowance for the rounding in w = R̄ᵀv (widening is always safe).
                let alpha = eps + widen + 1e-15;
                if alpha >= FRAC_PI_2 - 1e-9 {
                    None
                } else {
                    Some(AngleConstraint {
                        w: normalize(mat_t_vec(&rbar, v)),
                        x,
                        alpha,
                    })
                }
            })
            .collect();
    let mut used = 0;
    // A ball of radius 0 would make δr determined; treat tiny radii as first order all the same.
    match lazy_solve(&cons, order, k0, ball.map(|r| r.max(1e-300)), &mut used) {
        Lazy::VerifiedInfeasible => CubeOutcome::Pruned { used },
        Lazy::Undecided => CubeOutcome::Undecided { used },
        Lazy::Feasible { c, dr } => {
            if cons.iter().all(|c| c.is_none()) {
                return CubeOutcome::Feasible { candidate: None, used };
            }
            let (r, cc) = if ball.is_some() {
                (mat_mul(&rbar, &rotation_from_rotvec(dr)), undo_first_order(c, dr))
            } else {
                (rbar, c)
            };
            CubeOutcome::Feasible {
                candidate: Some((r, cc)),
                used,
            }
        }
    }
}
