//! `certify`: the whole relative-pose certification (docs/method.md §5, §7): the initial estimate, the staged
//! search of `relpose::staged` on the shared loop `bnb::search`, then the final bounds and the region moved to the
//! final pose.

use crate::bnb::search::{search, LoopOutcome, LoopSettings};
use crate::bnb::{PhaseStats, SearchSummary};
use crate::geometry::*;
use crate::relpose::coupled::CoupledCounters;
use crate::relpose::cube_test::{Data, Scratch, TestConfig};
use crate::relpose::extent_stage::{ExtentOptions, ExtentResult, UNBOUNDED_BUDGET_FACTOR};
use crate::relpose::fixed_rotation::exact_errors;
use crate::relpose::initial::initial_estimate;
use crate::relpose::region::{self, Extents, RegionSpec};
use crate::relpose::search::{test_config_for, Ordering, RegionResult, SearchOptions, SearchResult, LAZY_ROUNDS};
use crate::relpose::settings::{above_max_error, RelativePoseSettings, SettingsError};
use crate::relpose::staged::{add_at_depth, StagedSearch};
use std::time::Instant;

/// Certify the relative pose of `data` under `settings` (checked first), from the candidate rotations `initial`
/// (camera-2 rotations of cam2_from_cam1; none: the search's own start): the entry point.
pub fn certify_relative_pose(
    data: &Data,
    initial: &[M3],
    settings: &RelativePoseSettings,
) -> Result<SearchResult, SettingsError> {
    settings.validate()?;
    Ok(certify(data, initial, &settings.search_options()))
}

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
        opts.consistency_level,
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
    let configs = (cfg, cfg_fine, cfg_lazy, cfg_filter);
    let mut problem = staged(data, opts, start, configs, ordering, (st.r, st.t, st.cost), scratch);
    // A pair that reaches its limit still gets its three numbers within it: the search proper stops at 90 % of the
    // limit less the extent stage's share (at most 10 % of the limit), the bounding pass has the next 10 %, the extent
    // stage the rest (the limit is the caller's wall-clock budget for the whole certificate).
    let extent_reserve = if opts.bound_extents && !opts.paper {
        opts.extent_time_limit_s.min(0.1 * opts.time_limit_s).max(0.0)
    } else {
        0.0
    };
    // No limit (∞) keeps none: ∞ − ∞ would be NaN.
    let extent_reserve = if extent_reserve.is_finite() {
        extent_reserve
    } else {
        0.0
    };
    let settings = LoopSettings {
        gap_rel: opts.gap_rel,
        gap_abs: opts.gap_abs,
        time_limit_s: 0.9 * opts.time_limit_s - extent_reserve,
        max_cubes: opts.max_cubes,
        max_alive: opts.max_alive,
        batch_size: opts.batch_size,
        min_len: 32,
        initial_divisions: opts.initial_divisions,
        min_half_side: opts.min_half_side,
    };
    let mut out = search(&mut problem, &settings, start);
    let StagedSearch {
        best_r,
        best_t,
        mut region_result,
        region_ref,
        mut ordering,
        mut scratch,
        upper_improvements,
        coupled_totals,
        region_frontier,
        ..
    } = problem;
    // Every worker scratch is dropped with the search loop's batches: the totals are complete here.
    let mut coupled_by_depth = coupled_totals.lock().map(|t| t.clone()).unwrap_or_default();
    if let Some(reg) = region_result.as_mut() {
        rebase_region(reg, region_ref, &best_r, best_t, opts);
    }
    // A region that is not pinned down, bounded at the level and around the pose of its time, while the gap stage
    // has since lowered the UB or moved the best pose: bound it again around the final pose, at k × the final UB
    // (docs/method.md §8.4). The first search's bounds and pose stand; only the region changes.
    let errors = exact_errors(data, &best_r, best_t);
    let ub = crate::bnb::max_error(&errors);
    let redo = match &region_result {
        Some(reg) => {
            let moved = region_ref.is_some_and(|(r, t)| r != best_r || t != best_t);
            out.status == crate::bnb::Status::Optimal
                && !opts.paper
                && !reg.pinned
                && reg.witness.is_none()
                && (moved || opts.region_factor * ub < reg.level)
                && start.elapsed().as_secs_f64() < 0.5 * opts.time_limit_s
                && out.cubes_tested < opts.max_cubes
        }
        None => false,
    };
    if redo {
        let opts2 = SearchOptions {
            consistency_level: None,
            stop_after_region: true,
            ..opts.clone()
        };
        let order2 = Ordering::new(n, opts.seed, opts.paper, Some(&errors));
        let mut second = staged(data, &opts2, start, configs, order2, (best_r, best_t, ub), scratch);
        let settings2 = LoopSettings {
            max_cubes: opts.max_cubes - out.cubes_tested,
            ..settings
        };
        // It starts from the first region stage's live cubes: everything else was pruned at a level ≥ the first
        // region's, which is ≥ k × the final UB.
        second.start_cubes = region_frontier.clone();
        let out2 = search(&mut second, &settings2, start);
        add_work(&mut out, &out2);
        if let Ok(t) = second.coupled_totals.lock() {
            for (d, c) in t.iter().enumerate() {
                add_at_depth(&mut coupled_by_depth, d, c);
            }
        }
        // It scores no upper-bound candidates (`stop_after_region`), so its best pose is the final one: its region
        // is bounded around it and needs no rebasing.
        let decided = matches!(out2.status, crate::bnb::Status::Optimal | crate::bnb::Status::Ambiguous);
        if let (true, Some(reg2)) = (decided, second.region_result.take()) {
            debug_assert!(second.ub == ub && second.best_r == best_r);
            region_result = Some(reg2);
        }
        ordering = second.ordering;
        scratch = second.scratch;
    }
    if let Some(reg) = region_result.as_mut() {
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
    if let Some(reg) = region_result.as_mut() {
        let consistent = !above_max_error(ub, opts.consistency_level);
        if opts.bound_extents && !opts.paper && consistent && out.status != crate::bnb::Status::NumericalError {
            let mut third = staged(data, opts, start, configs, ordering, (best_r, best_t, ub), scratch);
            let cubes_left = opts.max_cubes.saturating_sub(out.cubes_tested);
            let eo = ExtentOptions {
                level: reg.level,
                rotation_cap: opts.rotation_extent_cap,
                translation_cap: opts.translation_extent_cap,
                time_limit_s: (opts.time_limit_s - start.elapsed().as_secs_f64())
                    .min(opts.extent_time_limit_s)
                    .max(0.0),
                max_cubes: cubes_left.min(opts.extent_max_cubes),
                max_cubes_unbounded: cubes_left.min(opts.extent_max_cubes.saturating_mul(UNBOUNDED_BUDGET_FACTOR)),
            };
            // The frontier's cubes hold every pose of cost ≤ its region's level, which is ≥ this level (the first
            // region's level is k × an earlier, larger UB; a second region's, k × the final UB).
            let seeds: Vec<region::Witness> = reg.witness.into_iter().collect();
            let ext = third.bound_extents(&eo, region_frontier, &seeds);
            apply_extents(reg, ext, opts, &best_r, best_t);
            let totals = third.coupled_totals.lock().map(|t| t.clone()).unwrap_or_default();
            for (d, c) in totals.iter().enumerate() {
                add_at_depth(&mut coupled_by_depth, d, c);
            }
        }
    }
    // AMBIGUOUS means one thing whichever stage found the witness and whether or not the search went on to the gap:
    // a pose of cost ≤ L lies beyond a threshold. The bounds stay what the search proved; `gap_reached` says whether
    // the gap was closed (always, when the search did not stop at the witness and no limit ended it).
    let gap_reached = out.status == crate::bnb::Status::Optimal;
    if gap_reached && region_result.as_ref().is_some_and(|r| r.witness.is_some()) {
        out.status = crate::bnb::Status::Ambiguous;
    }
    // Last, so that search_seconds includes the probes above.
    let one_d_solves = out.work;
    // A NaN error is never dropped from the maximum (the summary's upper bound).
    let summary = SearchSummary::new(out, errors, (initial_upper, initial_seconds), upper_improvements, start);
    let mut coupled = CoupledCounters::default();
    for c in &coupled_by_depth {
        coupled.add(c);
    }
    SearchResult {
        r: best_r,
        t: normalize(best_t),
        summary,
        one_d_solves,
        coupled,
        coupled_by_depth,
        region: region_result,
        gap_reached,
    }
}

/// A staged search with the certification's four test configurations (cube test, fine, lazy, the candidates' filter).
fn staged<'a>(
    data: &'a Data,
    opts: &'a SearchOptions,
    start: Instant,
    (cfg, cfg_fine, cfg_lazy, cfg_filter): (TestConfig, TestConfig, TestConfig, TestConfig),
    ordering: Ordering,
    best: (M3, V3, f64),
    scratch: Scratch,
) -> StagedSearch<'a> {
    StagedSearch::new(
        data, opts, start, cfg, cfg_fine, cfg_lazy, cfg_filter, ordering, best, scratch,
    )
}

/// The extent stage's bounds into the region (both are bounds at the same level around the same pose, so the smaller
/// holds); its proven bounds may pin the region down, and an achieved pose beyond a threshold is a witness.
fn apply_extents(reg: &mut RegionResult, ext: ExtentResult, opts: &SearchOptions, best_r: &M3, best_t: V3) {
    reg.extents = Extents {
        rotation: reg.extents.rotation.min(ext.proven.rotation),
        translation: reg.extents.translation.min(ext.proven.translation),
    };
    if reg.witness.is_none() {
        reg.witness = [ext.rotation_pose, ext.translation_pose]
            .into_iter()
            .flatten()
            .find(|w| {
                let spec = RegionSpec {
                    level: reg.level,
                    max_rotation: opts.max_rotation_extent,
                    max_translation: opts.max_translation_extent,
                };
                w.cost <= reg.level && region::is_far(w, best_r, best_t, &spec)
            });
    }
    reg.pinned = reg.witness.is_none()
        && reg.extents.rotation <= opts.max_rotation_extent
        && reg.extents.translation <= opts.max_translation_extent;
    reg.extent = Some(ext);
}

/// The region was bounded around the best pose of its time (`region_ref`); the search may have moved the best pose
/// since: the triangle inequality moves the extents with it, and pinned-ness is decided again.
fn rebase_region(reg: &mut RegionResult, region_ref: Option<(M3, V3)>, best_r: &M3, best_t: V3, opts: &SearchOptions) {
    if let Some((r_ref, t_ref)) = region_ref {
        let dr = rotation_distance(&r_ref, best_r);
        let dt = angle(normalize(t_ref), normalize(best_t));
        if dr > 0.0 || dt > 0.0 {
            reg.extents.rotation = (reg.extents.rotation + dr).min(std::f64::consts::PI);
            reg.extents.translation = (reg.extents.translation + dt).min(std::f64::consts::PI);
            reg.pinned = reg.witness.is_none()
                && reg.extents.rotation <= opts.max_rotation_extent
                && reg.extents.translation <= opts.max_translation_extent;
        }
    }
}

/// The second search's work added to the first's statistics (cubes, phases per depth).
fn add_work(out: &mut LoopOutcome, more: &LoopOutcome) {
    out.cubes_tested += more.cubes_tested;
    out.undecided += more.undecided;
    out.constraints_examined += more.constraints_examined;
    out.work += more.work;
    for ph in &more.phases {
        let d = ph.depth as usize;
        while out.phases.len() <= d {
            let k = out.phases.len();
            // `more` has a row for every depth up to its deepest (bnb::queue::phase_mut).
            out.phases.push(PhaseStats {
                depth: k as u32,
                half_side: more.phases[k].half_side,
                ..Default::default()
            });
        }
        let o = &mut out.phases[d];
        o.tested += ph.tested;
        o.pruned_strip += ph.pruned_strip;
        o.pruned_lp += ph.pruned_lp;
        o.pruned_lazy += ph.pruned_lazy;
        o.pruned_coupled += ph.pruned_coupled;
        o.survived += ph.survived;
        o.examined_pruned += ph.examined_pruned;
        o.examined_feasible += ph.examined_feasible;
        o.seconds += ph.seconds;
        o.split_untested += ph.split_untested;
    }
}
