//! The local L∞ refinement of a camera pose (the upper bound's polish, docs/method.md §9): first-order rotation
//! steps in a trust region, each scored by its exact cost, then the best centre for the final rotation.

use crate::abspose::cube_test::undo_first_order;
use crate::abspose::data::{cost, exact_errors, PoseData};
use crate::abspose::fixed_rotation::fixed_rotation_optimum;
use crate::abspose::lazy::{lazy_solve, Lazy};
use crate::abspose::socp::AngleConstraint;
use crate::bnb::cmp_f64;
use crate::geometry::*;
use std::f64::consts::FRAC_PI_2;

/// Local L∞ refinement of a pose: first-order steps in rotation (an SOCP in (C', δr) with |δr| ≤ τ, solved
/// for its smallest level by bisection), each scored by its exact cost, then the best centre for the final
/// rotation. `r0` is cam_from_world, `c0` the centre in the frame of `d.x`; τ is in radians. Only improves; returns
/// (R, C, exact cost in radians), in the same frames.
pub(crate) fn refine(d: &PoseData, r0: &M3, c0: V3, order: &[u32]) -> (M3, V3, f64) {
    let (mut cst, mut c) = fixed_rotation_optimum(d, r0, c0, order, 1e-6);
    let mut r = *r0;
    let mut tau = 0.05f64;
    for _ in 0..40 {
        if tau < 1e-9 || cst <= 0.0 {
            break;
        }
        let errs = exact_errors(d, &r, c);
        let mut hint: Vec<u32> = (0..d.x.len() as u32).collect();
        hint.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
        let w: Vec<V3> = d.v.iter().map(|&v| mat_t_vec(&r, v)).collect();
        // Smallest level of the linearised problem (bisection on [0, cst]).
        let (mut lo, mut hi) = (0.0, cst.min(FRAC_PI_2 - 1e-6));
        let mut step: Option<(V3, V3)> = None;
        for _ in 0..24 {
            if hi - lo <= 1e-4 * hi {
                break;
            }
            let mid = 0.5 * (lo + hi);
            let cons: Vec<Option<AngleConstraint>> =
                d.x.iter()
                    .zip(&w)
                    .map(|(&x, &w)| Some(AngleConstraint { w, x, alpha: mid }))
                    .collect();
            let mut used = 0;
            match lazy_solve(&cons, &hint, 8, Some(tau), &mut used) {
                Lazy::Feasible { c, dr } => {
                    hi = mid;
                    step = Some((c, dr));
                }
                _ => lo = mid,
            }
        }
        let accepted = match step {
            Some((cp, dr)) => {
                let r2 = mat_mul(&r, &rotation_from_rotvec(dr));
                let c2 = undo_first_order(cp, dr);
                let e2 = cost(d, &r2, c2);
                if e2 < cst * (1.0 - 1e-9) {
                    r = r2;
                    c = c2;
                    cst = e2;
                    true
                } else {
                    false
                }
            }
            None => false,
        };
        tau = if accepted { (2.0 * tau).min(0.2) } else { 0.25 * tau };
    }
    let (e, c2) = fixed_rotation_optimum(d, &r, c, order, 1e-9);
    if e < cst {
        cst = e;
        c = c2;
    }
    (r, c, cst)
}
