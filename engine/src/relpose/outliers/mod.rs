//! The largest set of correspondences some calibrated pose fits within τ, certified (docs/method.md §10): a
//! branch-and-bound over rotation cubes on the shared loop `bnb::search`, whose per-cube test (`k_test`) counts
//! pairwise-disjoint sets of correspondences that no pose of the cube fits within τ. The "cost" the loop minimises
//! is the number of correspondences violated at τ (outliers), an integer; a cube is pruned at level k − ½ when it
//! holds ≥ k such sets, i.e. when no pose of it violates fewer than k.
//!
//! - `k_test`: the K-outlier cube test (packing, the coupled last set, branching); `sets`: one infeasible set from one
//!   LP and its shrinking.
//! - `search`: the search problem on the shared loop and its result; `start`: its poses (the start, the candidates).
//! - `certify_with_outliers` (here) runs the search and then certifies the kept set with the normal engine.

pub mod k_test;
pub mod search;
mod sets;
mod start;
#[cfg(test)]
mod tests;

use crate::geometry::*;
use crate::relpose::certify::certify;
use crate::relpose::cube_test::Data;
use crate::relpose::fixed_rotation::subset;
use crate::relpose::search::{SearchOptions, SearchResult};
pub use search::{maximise_inliers, OutlierOptions, OutlierResult};
use std::time::Instant;

/// The outlier search and, when it kept at least 5 correspondences, the normal certificate of the kept set.
#[derive(Clone, Debug)]
pub struct OutlierCertificate {
    /// The largest consistent set found and the proven bound on any pose's count.
    pub outliers: OutlierResult,
    /// The normal engine's certificate (L∞ optimum, LB, gap, region) on the kept correspondences, in their order in
    /// `outliers.kept`; None when fewer than 5 were kept.
    pub kept_certificate: Option<SearchResult>,
}

/// Run the outlier search under `oo` from the candidate rotations `initial` (camera-2 rotations of
/// cam2_from_cam1), then certify the kept set with `opts` (τ as the consistency level), within what is left of
/// `oo.time_limit_s` + `opts.time_limit_s`.
pub fn certify_with_outliers(
    data: &Data,
    initial: &[M3],
    oo: &OutlierOptions,
    opts: &SearchOptions,
) -> OutlierCertificate {
    let start = Instant::now();
    let outliers = maximise_inliers(data, initial, oo);
    let kept_certificate = if outliers.kept.len() >= 5 {
        let sub = subset(data, &outliers.kept);
        let left = (oo.time_limit_s + opts.time_limit_s - start.elapsed().as_secs_f64()).max(0.05);
        let o = SearchOptions {
            time_limit_s: left.min(opts.time_limit_s),
            ..opts.clone()
        };
        Some(certify(&sub, &[outliers.r], &o))
    } else {
        None
    };
    OutlierCertificate {
        outliers,
        kept_certificate,
    }
}
