//! What both searches report besides their pose: the certified bounds, the final status, and the work done.

use crate::bnb::search::LoopOutcome;
use crate::bnb::{max_error, PhaseStats, Status};
use crate::geometry::V3;
use std::time::Instant;

/// The part of a search's result that does not depend on the problem (`relpose::search::SearchResult` and
/// `abspose::search::PoseResult` each embed one beside their pose and their own counters).
#[derive(Clone, Debug)]
pub struct SearchSummary {
    /// Exact L∞ cost of the returned pose, radians (the upper bound).
    pub upper: f64,
    /// Certified: no pose has a cost below this, radians.
    pub lower: f64,
    /// The final status.
    pub status: Status,
    /// Exact per-correspondence errors of the returned pose, radians.
    pub errors: Vec<f64>,
    /// Counts per depth.
    pub phases: Vec<PhaseStats>,
    /// Live cubes at the end (angle-axis centre, half-side): the rotation region not yet excluded.
    pub survivors: Vec<(V3, f64)>,
    /// Cost of the initial estimate, radians, and the seconds it took.
    pub initial_upper: f64,
    /// Seconds of the initial estimate.
    pub initial_seconds: f64,
    /// Seconds after the initial estimate.
    pub search_seconds: f64,
    /// Cube tests run.
    pub cubes_tested: u64,
    /// Times the search lowered the upper bound.
    pub upper_improvements: u32,
    /// The lower bound comes from the bounding pass over the live cubes.
    pub lower_from_bounding_pass: bool,
}

impl SearchSummary {
    /// The summary of a search that started at `start`: the loop's outcome, and the exact errors of the pose it
    /// returns (their maximum is the upper bound; a NaN among them certifies nothing, `LoopOutcome::final_bounds`).
    pub fn new(
        out: LoopOutcome,
        errors: Vec<f64>,
        (initial_upper, initial_seconds): (f64, f64),
        upper_improvements: u32,
        start: Instant,
    ) -> Self {
        let upper = max_error(&errors);
        let (status, lower) = out.final_bounds(upper);
        SearchSummary {
            upper,
            lower,
            status,
            errors,
            phases: out.phases,
            survivors: out.survivors,
            initial_upper,
            initial_seconds,
            search_seconds: start.elapsed().as_secs_f64() - initial_seconds,
            cubes_tested: out.cubes_tested,
            upper_improvements,
            lower_from_bounding_pass: out.lower_from_bounding_pass,
        }
    }
}
