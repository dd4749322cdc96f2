//! How a search ended and what each depth cost: the types both searches report.

/// How a search ended. A search starts `Unsolved`; only the loop's end decides (Clarabel's `SolverStatus` design).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Status {
    /// Not decided yet (the state of a search in progress; never returned by a finished search).
    #[default]
    Unsolved,
    /// Every cube pruned: the gap tolerance is reached.
    Optimal,
    /// The wall-clock limit ended the search; the bounds are valid, the gap may exceed the tolerance.
    TimeLimit,
    /// The cube budget ended the search; the bounds are valid, the gap may exceed the tolerance.
    CubeLimit,
    /// Some cube reached `min_half_side` without being pruned (numerically undecidable at that gap).
    ResolutionLimit,
    /// Every cube was pruned at the consistency level τ: no pose fits all correspondences within τ (LB ≥ τ).
    Inconsistent,
    /// A witness of ambiguity: a pose of exact cost ≤ L beyond a region threshold from the returned one. The
    /// bounds are valid; the gap is closed unless the search stopped at the witness (`stop_if_ambiguous`).
    Ambiguous,
    /// The exact error of the returned pose is not a number (NaN input that passed the checks, or an overflow):
    /// nothing is certified; the lower bound is reported as 0.
    NumericalError,
}

impl Status {
    /// The name used at the Python boundary and in the database (`certinit.CertificateStatus` values).
    pub fn name(self) -> &'static str {
        match self {
            Status::Unsolved => "unsolved",
            Status::Optimal => "optimal",
            Status::TimeLimit => "time_limit",
            Status::CubeLimit => "cube_limit",
            Status::ResolutionLimit => "resolution_limit",
            Status::Inconsistent => "inconsistent",
            Status::Ambiguous => "ambiguous",
            Status::NumericalError => "numerical_error",
        }
    }

    /// The status a search that ran out of live cubes ends with: `Optimal`, or `ResolutionLimit` when some cube
    /// was set aside at the smallest size; a status already decided by the loop is kept.
    pub fn finish(self, any_unresolved: bool) -> Status {
        match self {
            Status::Unsolved if any_unresolved => Status::ResolutionLimit,
            Status::Unsolved => Status::Optimal,
            s => s,
        }
    }
}

/// The maximum of exact errors that never drops a NaN (`f64::max` does): a NaN error is an error.
pub fn max_error(errors: &[f64]) -> f64 {
    errors.iter().copied().fold(0.0, nan_max)
}

/// The one order of floats for sorting errors and margins: total (never panics), NaN above everything (a NaN
/// error sorts as the hardest), and −0 equal to +0 (so an order does not depend on the sign of a zero, which
/// rounding-level changes of the input flip).
pub fn cmp_f64(a: f64, b: f64) -> std::cmp::Ordering {
    fn key(x: f64) -> f64 {
        if x.is_nan() {
            f64::NAN
        } else {
            x + 0.0
        }
    }
    key(a).total_cmp(&key(b))
}

/// `f64::max` that propagates NaN (for folds over errors).
pub fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// Counts of one subdivision depth (a "phase" of the breadth-first search), shared by both searches.
#[derive(Clone, Debug, Default)]
pub struct PhaseStats {
    /// Subdivision depth (0: the initial cubes).
    pub depth: u32,
    /// Half-side of the depth's cubes, radians.
    pub half_side: f64,
    /// Cubes tested at this depth.
    pub tested: u64,
    /// Pruned by the paper's strip test.
    pub pruned_strip: u64,
    /// Pruned by the zeroth-order LP (camera pose: a verified SOCP infeasibility certificate).
    pub pruned_lp: u64,
    /// Pruned by the LP with lazy exact-hull cuts.
    pub pruned_lazy: u64,
    /// Pruned by the coupled first-order test after the LP kept them.
    pub pruned_coupled: u64,
    /// Kept (split, or alive at the end), untested splits included.
    pub survived: u64,
    /// Correspondences examined, summed over pruned / surviving cubes (the per-cube cost driver).
    pub examined_pruned: u64,
    /// The same over the kept cubes.
    pub examined_feasible: u64,
    /// Wall time of the depth's batches, seconds.
    pub seconds: f64,
    /// Cubes kept and split without a test (`CubeProblem::split_untested`; not in `tested`).
    pub split_untested: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_search_starts_unsolved_and_finishes_by_its_queue() {
        assert_eq!(Status::default(), Status::Unsolved);
        assert_eq!(Status::Unsolved.finish(false), Status::Optimal);
        assert_eq!(Status::Unsolved.finish(true), Status::ResolutionLimit);
        // a status the loop decided is kept
        for s in [
            Status::TimeLimit,
            Status::CubeLimit,
            Status::Inconsistent,
            Status::Ambiguous,
            Status::NumericalError,
        ] {
            assert_eq!(s.finish(true), s);
            assert_eq!(s.finish(false), s);
        }
    }

    #[test]
    fn a_nan_error_is_never_dropped_from_a_maximum() {
        assert_eq!(max_error(&[]), 0.0);
        assert_eq!(max_error(&[0.1, 0.3, 0.2]), 0.3);
        assert!(max_error(&[0.1, f64::NAN, 0.2]).is_nan());
        assert!(max_error(&[f64::NAN]).is_nan());
        // f64::max drops it: the trap this function exists for
        assert_eq!([0.1, f64::NAN].iter().copied().fold(0.0, f64::max), 0.1);
        assert!(nan_max(f64::NAN, 1.0).is_nan() && nan_max(1.0, f64::NAN).is_nan());
    }

    #[test]
    fn the_float_order_is_total_with_nan_last_and_signed_zeros_equal() {
        use std::cmp::Ordering::*;
        assert_eq!(cmp_f64(-0.0, 0.0), Equal);
        assert_eq!(cmp_f64(1.0, 2.0), Less);
        assert_eq!(cmp_f64(f64::NAN, f64::INFINITY), Greater);
        assert_eq!(cmp_f64(-f64::NAN, 1e300), Greater);
        let mut v = [0.3, f64::NAN, -0.0, 0.0, 0.1];
        v.sort_by(|a, b| cmp_f64(*b, *a));
        assert!(v[0].is_nan() && v[1] == 0.3 && v[2] == 0.1);
    }
}
