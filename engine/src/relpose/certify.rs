//! `certify`: the whole relative-pose certification (docs/method.md §5, §7): the initial estimate, the staged
//! search of `relpose::staged` on the shared loop `bnb::search`, then the final bounds and the region moved to the
//! final pose.

use crate::bnb::search::{search, LoopSettings};
use crate::bnb::SearchSummary;
use crate::geometry::*;
use crate::relpose::cube_test::{Data, Scratch, TestConfig};
use crate::relpose::fixed_rotation::exact_errors;
use crate::relpose::initial::initial_estimate;
use crate::relpose::region::{self, RegionSpec};
use crate::relpose::search::{test_config_for, Ordering, SearchOptions, SearchResult, LAZY_ROUNDS};
use crate::relpose::staged::StagedSearch;
use std::time::Instant;

/// Run the whole certification: initial estimate, the staged branch-and-bound (`relpose::staged` on the shared
/// loop `bnb::search`), final bounds.
pub fn certify(data: &Data, initial: &[M3], opts: &SearchOptions) -> SearchResult {
    let start = Instant::now();
    let n = data.v.len();
    let mut scratch = Scratch::new();
    let st = initial_estimate(
        data,
        initial,
        &Ordering::new(n, opts.seed, opts.paper, None).order,
        &mut scratch,
    );
    let init_errors = exact_errors(data, &st.r, st.t);
    let ordering = Ordering::new(n, opts.seed, opts.paper, Some(&init_errors));
    let initial_seconds = start.elapsed().as_secs_f64();
    let initial_upper = st.cost;
    let cfg = test_config_for(opts);
    let cfg_fine = if opts.paper {
        cfg
    } else {
        TestConfig { tips: false, ..cfg }
    };
    // For the cubes both the LP and the coupled test keep: exact-hull separation of the LP's witness (lazy cuts).
    let cfg_lazy = TestConfig {
        lazy_rounds: LAZY_ROUNDS,
        ..cfg_fine
    };
    // The upper-bound candidates' filter: the plain LP at a fixed rotation.
    let cfg_filter = TestConfig { lazy_rounds: 0, ..cfg };
    let mut problem = StagedSearch::new(
        data,
        opts,
        start,
        cfg,
        cfg_fine,
        cfg_lazy,
        cfg_filter,
        ordering,
        (st.r, st.t, st.cost),
        scratch,
    );
    let settings = LoopSettings {
        gap_rel: opts.gap_rel,
        gap_abs: opts.gap_abs,
        // The search proper stops at 90 % of the time limit: the rest is the bounding pass's (the limit is the
        // caller's wall-clock budget for the whole certificate).
        time_limit_s: 0.9 * opts.time_limit_s,
        max_cubes: opts.max_cubes,
        max_alive: opts.max_alive,
        batch_size: opts.batch_size,
        min_len: 32,
        initial_divisions: opts.initial_divisions,
        min_half_side: opts.min_half_side,
    };
    let out = search(&mut problem, &settings, start);
    let StagedSearch {
        best_r,
        best_t,
        mut region_result,
        region_ref,
        ordering,
        mut scratch,
        upper_improvements,
        coupled_totals,
        ..
    } = problem;
    // Every worker scratch is dropped with the search loop's batches: the totals are complete here.
    let coupled = coupled_totals.lock().map(|t| *t).unwrap_or_default();
    // The region was bounded around the best pose of its time; the gap search may have moved the best pose since:
    // the triangle inequality moves the extents with it, and a witness counts only while it is still far.
    if let Some(reg) = region_result.as_mut() {
        if let Some((r_ref, t_ref)) = region_ref {
            let dr = rotation_distance(&r_ref, &best_r);
            let dt = angle(normalize(t_ref), normalize(best_t));
            if dr > 0.0 || dt > 0.0 {
                reg.extents.rotation = (reg.extents.rotation + dr).min(std::f64::consts::PI);
                reg.extents.translation = (reg.extents.translation + dt).min(std::f64::consts::PI);
                reg.pinned = reg.extents.rotation <= opts.max_rotation_extent
                    && reg.extents.translation <= opts.max_translation_extent;
            }
        }
        let spec = RegionSpec {
            level: reg.level,
            max_rotation: opts.max_rotation_extent,
            max_translation: opts.max_translation_extent,
        };
        if let Some(w) = reg.witness {
            if !region::is_far(&w, &best_r, best_t, &spec) {
                // The best pose moved towards the witness: look again around the final pose (cheap probes).
                reg.witness = region::translation_witness(data, &best_r, best_t, &spec)
                    .or_else(|| region::valley_witness(data, &best_r, best_t, &spec, &ordering.order, &mut scratch));
            }
        }
    }
    // Last, so that search_seconds includes the probes above.
    let one_d_solves = out.work;
    // A NaN error is never dropped from the maximum (the summary's upper bound).
    let summary = SearchSummary::new(
        out,
        exact_errors(data, &best_r, best_t),
        (initial_upper, initial_seconds),
        upper_improvements,
        start,
    );
    SearchResult {
        r: best_r,
        t: normalize(best_t),
        summary,
        one_d_solves,
        coupled,
        region: region_result,
    }
}
