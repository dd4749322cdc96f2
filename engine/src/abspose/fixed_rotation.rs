//! The best camera centre for one fixed rotation: the L∞ triangulation of C (an intersection of second-order
//! cones at each level, docs/method.md §9.1), by bisection on the level over lazy SOCPs; every level's point is
//! scored by its exact cost.

use crate::abspose::data::{cost, exact_errors, PoseData};
use crate::abspose::lazy::{lazy_solve, Lazy};
use crate::abspose::socp::AngleConstraint;
use crate::bnb::{cmp_f64, max_error};
use crate::geometry::*;
use std::f64::consts::FRAC_PI_2;

/// Best centre for the fixed cam_from_world rotation `r` (L∞ triangulation by bisection on the level), starting from
/// `c0` (in the frame of `d.x`); `order`: observations tried first; stops when the bracket is within `rel_tol` of
/// the level. Returns (exact cost, radians; centre C in the frame of `d.x`); the cost is recomputed exactly from
/// the centre, and is never above that of `c0`.
pub fn fixed_rotation_optimum(d: &PoseData, r: &M3, c0: V3, order: &[u32], rel_tol: f64) -> (f64, V3) {
    let w: Vec<V3> = d.v.iter().map(|&v| mat_t_vec(r, v)).collect();
    let mut best_c = c0;
    let mut best = cost(d, r, c0);
    // Bisection on the level: `top` is the lowest level clarabel found satisfiable, `best` the exact cost of the
    // best centre seen (clarabel's point may exceed its level by its tolerance; the cost is what counts).
    let (mut lo, mut top) = (0.0, best.min(FRAC_PI_2 - 1e-6));
    let mut hint: Vec<u32> = order.to_vec();
    for _ in 0..60 {
        if top - lo <= rel_tol * top + 1e-15 {
            break;
        }
        let mid = 0.5 * (lo + top);
        let cons: Vec<Option<AngleConstraint>> =
            d.x.iter()
                .zip(&w)
                .map(|(&x, &w)| Some(AngleConstraint { w, x, alpha: mid }))
                .collect();
        let mut used = 0;
        match lazy_solve(&cons, &hint, 8, None, &mut used) {
            Lazy::Feasible { c, .. } => {
                top = mid;
                let errs = exact_errors(d, r, c);
                let e = max_error(&errs);
                if e < best {
                    best = e;
                    best_c = c;
                }
                // Hardest constraints at the new centre first, for the next round.
                hint = order.to_vec();
                hint.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
            }
            _ => lo = mid,
        }
    }
    (best, best_c)
}
