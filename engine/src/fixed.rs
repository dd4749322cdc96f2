//! Fixed-rotation problems: exact errors of a pose, and the smallest level a rotation reaches
//! (bisection on the exact-witness LP test).

use crate::feasibility::{test, Cuts, Data, Outcome, Scratch, TestConfig};
use crate::geometry::*;
use crate::lens::exact_error;
use rayon::prelude::*;

/// Exact per-correspondence errors (radians) of the pose (R, t): camera 2 has rotation R and centre t.
pub fn exact_errors(data: &Data, r: &M3, t: V3) -> Vec<f64> {
    let t = normalize(t);
    (0..data.v.len())
        .into_par_iter()
        .with_min_len(64)
        .map(|i| exact_error(data.v[i], mat_t_vec(r, data.vp[i]), t))
        .collect()
}

/// L∞ cost of a pose: the largest exact error.
pub fn exact_cost(data: &Data, r: &M3, t: V3) -> f64 {
    exact_errors(data, r, t).into_iter().fold(0.0, f64::max)
}

pub const WITNESS_CFG: TestConfig = TestConfig { cuts: Cuts::Hull, lazy_rounds: 60, strip_test: false, smart_pivot: true, max_constraints: usize::MAX };

#[derive(Clone, Copy, Debug)]
pub struct FixedOptimum {
    /// Every level below `lo` was proven unreachable for this rotation (`lo_certified`), radians.
    pub lo: f64,
    pub lo_certified: bool,
    /// A verified witness epipole reaches `hi` (its exact cost is ≤ hi up to the cap inflation).
    pub hi: f64,
    pub t: V3,
}

/// Smallest level reachable with rotation R, to relative precision `rel_tol`, searching below `upper`
/// (None: the trivial bound max ∠(v, u)/2). Returns None if nothing below `upper` was found.
pub fn fixed_rotation_optimum(
    data: &Data,
    r: &M3,
    upper: Option<f64>,
    rel_tol: f64,
    order: &[u32],
    scratch: &mut Scratch,
) -> Option<FixedOptimum> {
    let trivial = (0..data.v.len()).map(|i| 0.5 * angle(data.v[i], mat_t_vec(r, data.vp[i]))).fold(0.0, f64::max);
    let mut hi = trivial;
    let mut t_best = [0.0, 0.0, 1.0];
    let mut found = true;
    if let Some(u) = upper {
        if u < trivial {
            hi = u;
            found = false;
        }
    }
    let mut lo = 0.0;
    let mut lo_certified = true;
    for _ in 0..100 {
        if hi - lo <= rel_tol * hi + 1e-15 {
            break;
        }
        let mid = if !found && lo == 0.0 { hi * (1.0 - 0.25 * rel_tol.max(1e-6)) } else { 0.5 * (lo + hi) };
        match test(data, r, None, mid, order, &WITNESS_CFG, scratch) {
            Outcome::Feasible { t, verified: true } => {
                hi = mid;
                t_best = t;
                found = true;
            }
            Outcome::Feasible { verified: false, .. } => {
                lo = mid;
                lo_certified = false;
            }
            Outcome::Pruned { .. } => {
                lo = mid;
                if !found {
                    return None;
                }
            }
        }
    }
    if !found {
        return None;
    }
    Some(FixedOptimum { lo, lo_certified, hi, t: t_best })
}
