//! Branch-and-bound over angle-axis rotation cubes (docs/method.md §7).
//!
//! Cubes are processed in batches; within a batch every cube is tested in parallel at the same level and the
//! upper bound only changes between batches, so the result does not depend on the number of threads.
//! Order: breadth-first by depth ("phases"), switching to deepest-first while the number of live cubes is above
//! `max_alive` (bounded memory for weakly constrained data).

use crate::bnb::queue::{bounding_pass, phase_mut, Batch, CubeQueue};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::{cmp_f64, max_error};
pub use crate::bnb::{PhaseStats, Status};
use crate::geometry::*;
use crate::relpose::coupled::{self, CoupledOutcome, CoupledScratch};
use crate::relpose::cube_test::{test, Cuts, Data, Outcome, PrunedBy, Scratch, TestConfig};
use crate::relpose::fixed_rotation::{exact_errors, fixed_rotation_optimum_active};
use crate::relpose::initial::initial_estimate;
use crate::relpose::region::{self, Extents, RegionSpec, Witness};
use crate::relpose::region_stage::{
    inherit, live_extents, restore_settled, settled_extents, violated_first, Settled, REGION_MAX_LIVE, SETTLE_RADIUS,
};
use rayon::prelude::*;
use std::time::Instant;

/// Rounds of lazy exact-hull cuts for the cubes the LP and the coupled test both keep.
const LAZY_ROUNDS: u32 = 4;

#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// Stop when UB − LB ≤ max(gap_abs, gap_rel·UB) (radians / fraction).
    pub gap_rel: f64,
    pub gap_abs: f64,
    pub time_limit_s: f64,
    /// Budget of cube tests in the search proper.
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first.
    pub max_alive: usize,
    pub batch_size: usize,
    /// Paper's algorithm: √3σ bound, first correspondence as pivot, natural order, lune cuts, no lazy cuts.
    pub paper: bool,
    /// Cubes with half-side below this are not split further (reported as unresolved).
    pub min_half_side: f64,
    /// Number of initial cubes per axis over [−π, π]³.
    pub initial_divisions: usize,
    /// Deterministic seed of the fixed random part of the constraint order.
    pub seed: u64,
    /// Ablation switches of default mode (each measured in benchmarks/ablation.py); ignored in paper mode.
    pub point_dependent: bool,
    pub directional: bool,
    pub strip_test: bool,
    /// Correspondences used per cube (a prefix of the error-sorted order).
    pub max_constraints: usize,
    /// Pivot: the best-separated of the first `pivot_scan` constraining correspondences (1 = the first).
    pub pivot_scan: usize,
    /// The directional margin tightens the cuts of the first `directional_prefix` correspondences of the order.
    pub directional_prefix: usize,
    /// Cubes the LP keeps get the coupled first-order test (docs/method.md §3.4) when their half-side is at most
    /// `coupled_max_half` (0 = never).
    pub coupled_max_half: f64,
    /// c: the coupled test also runs on kept cubes of half-side ≤ √(c·level) (capped; 0 = only `coupled_max_half`).
    pub coupled_level_scale: f64,
    /// τ (radians): decide first whether any pose fits every correspondence within τ; a search that prunes
    /// every cube at level τ ends with `Status::Inconsistent` (LB ≥ τ). None: no such decision.
    pub consistency_level: Option<f64>,
    /// k: the certified pose region is computed at level L = k·UB (docs/method.md §8); values below 1 turn the
    /// region stage off.
    pub region_factor: f64,
    /// Region thresholds (radians): a pose of cost ≤ L farther than these from the returned pose is a witness
    /// of ambiguity; a region within both is pinned down.
    pub max_rotation_extent: f64,
    pub max_translation_extent: f64,
    /// End with `Status::Ambiguous` as soon as a witness is found (else optimise to the gap regardless).
    pub stop_if_ambiguous: bool,
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            gap_rel: 0.01,
            gap_abs: 0.0,
            time_limit_s: 60.0,
            max_cubes: 2_000_000_000,
            max_alive: 4_000_000,
            batch_size: 16384,
            paper: false,
            min_half_side: 1e-11,
            initial_divisions: 4,
            seed: 0x5eed,
            point_dependent: true,
            directional: true,
            strip_test: false,
            max_constraints: 64,
            pivot_scan: 1,
            directional_prefix: 8,
            coupled_max_half: 1e-2,
            coupled_level_scale: 1.0 / 0.75,
            consistency_level: None,
            region_factor: 0.0,
            max_rotation_extent: 2f64.to_radians(),
            max_translation_extent: 10f64.to_radians(),
            stop_if_ambiguous: false,
        }
    }
}

/// Largest half-side of the cubes the LP keeps that get the coupled first-order test. Its validity terms are of
/// second order in the cube's radius (≈ 1.5·half², docs/method.md §3.4), so it can only prune where that is below
/// the level: the configured limit, raised to √(c·level) for large levels (measured in
/// benchmarks/hard_geometry.py: a 10 %-outlier pair at UB ≈ 0.17 rad, points clustered in a quarter of the
/// image), capped where the test costs more than it prunes, and only in searches that keep many cubes alive.
/// Efficiency only: the test is sound at any size.
const COUPLED_HALF_CAP: f64 = 0.05;
/// The limit is raised only while this many cubes are live (a search the LP alone handles well never gets
/// there: the easy problems of benchmarks/relpose.py keep < 2·10⁴; deterministic, it depends on counts only).
const COUPLED_RAISE_MIN_LIVE: usize = 50_000;
/// ... or at levels this large (radians; 8 px at f = 800 px), where the zeroth-order test's slack of order ε is
/// far above the gap and the coupled test is what prunes (measured: a 10 %-outlier pair at 0.17 rad, 10× faster).
const COUPLED_RAISE_MIN_LEVEL: f64 = 1e-2;

fn coupled_half_limit(opts: &SearchOptions, level: f64, live: usize) -> f64 {
    if opts.paper || opts.coupled_max_half <= 0.0 {
        return 0.0;
    }
    if opts.coupled_level_scale <= 0.0 || (live < COUPLED_RAISE_MIN_LIVE && level < COUPLED_RAISE_MIN_LEVEL) {
        return opts.coupled_max_half;
    }
    opts.coupled_max_half
        .max((opts.coupled_level_scale * level.max(0.0)).sqrt().min(COUPLED_HALF_CAP))
}

/// The certified pose region of a search (docs/method.md §8).
#[derive(Clone, Copy, Debug)]
pub struct RegionResult {
    /// L (radians): every pose of L∞ error ≤ L has a rotation within `extents.rotation` of the returned pose's
    /// and a centre direction within `extents.translation` of its.
    pub level: f64,
    pub extents: Extents,
    /// Both extents within their thresholds (decided by the search, before any gap closing).
    pub pinned: bool,
    pub witness: Option<Witness>,
}

#[derive(Clone, Debug)]
pub struct SearchResult {
    /// Camera-2 rotation R (v' ∝ R(X − t)) and unit centre t of the best pose found.
    pub r: M3,
    pub t: V3,
    /// Exact L∞ cost of (r, t), radians.
    pub upper: f64,
    /// Certified: no pose has cost below this, radians.
    pub lower: f64,
    pub status: Status,
    pub errors: Vec<f64>,
    pub phases: Vec<PhaseStats>,
    /// Live cubes at the end (centre, half-side) — the rotation region not yet excluded.
    pub survivors: Vec<(V3, f64)>,
    pub initial_upper: f64,
    pub initial_seconds: f64,
    pub search_seconds: f64,
    pub cubes_tested: u64,
    pub upper_improvements: u32,
    pub one_d_solves: u64,
    pub lower_from_bounding_pass: bool,
    /// The region (None when the region stage was off or the pair was proven inconsistent).
    pub region: Option<RegionResult>,
}

pub fn test_config(paper: bool) -> TestConfig {
    test_config_for(&SearchOptions {
        paper,
        ..Default::default()
    })
}

pub fn test_config_for(opts: &SearchOptions) -> TestConfig {
    if opts.paper {
        TestConfig {
            cuts: Cuts::Lune,
            lazy_rounds: 0,
            strip_test: true,
            smart_pivot: false,
            max_constraints: usize::MAX,
            directional: false,
            tips: false,
            pivot_scan: 1,
            directional_prefix: 0,
        }
    } else {
        TestConfig {
            cuts: Cuts::Hull,
            // Lazy exact cuts pruned almost nothing in the search (measured) and cost a full pass per survivor.
            lazy_rounds: 0,
            // Measured: the strip test prunes nothing the incremental LP would not (same cube counts), at ~5–25 %
            // of the time; off by default in default mode, kept in paper mode.
            strip_test: opts.strip_test,
            smart_pivot: opts.pivot_scan > 1,
            pivot_scan: opts.pivot_scan.max(1),
            // Measured (benchmarks/ablation.py): tightening only the first 8 correspondences of the order keeps
            // most of the cube reduction at a fraction of its cost.
            directional_prefix: opts.directional_prefix,
            // Only the hardest correspondences (error-sorted order, plus the ones that pruned most recently) are
            // used per cube: a subset of the constraints is still a valid relaxation (docs/method.md §4).
            max_constraints: opts.max_constraints.max(1),
            directional: opts.directional,
            tips: true,
        }
    }
}

/// Fixed pseudo-random permutation (splitmix64-driven Fisher–Yates), deterministic in `seed`.
fn permutation(n: usize, seed: u64) -> Vec<u32> {
    let mut p: Vec<u32> = (0..n as u32).collect();
    let mut s = seed;
    for i in (1..n).rev() {
        s = s.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        let j = (z % (i as u64 + 1)) as usize;
        p.swap(i, j);
    }
    p
}

/// Constraint order: the correspondences that pruned most cubes so far first, the rest in a fixed random order.
struct Ordering {
    base: Vec<u32>,
    kills: Vec<u64>,
    order: Vec<u32>,
    hot: usize,
}
impl Ordering {
    /// `errors`: per-correspondence errors at the initial pose; the hardest correspondences come first (they
    /// are the likeliest to prune), ties and the rest in a fixed random order.
    fn new(n: usize, seed: u64, paper: bool, errors: Option<&[f64]>) -> Self {
        let mut base: Vec<u32> = if paper {
            (0..n as u32).collect()
        } else {
            permutation(n, seed)
        };
        if let (false, Some(e)) = (paper, errors) {
            base.sort_by(|&a, &b| cmp_f64(e[b as usize], e[a as usize]));
        }
        Ordering {
            order: base.clone(),
            base,
            kills: vec![0; n],
            hot: if paper { 0 } else { 24 },
        }
    }
    fn update(&mut self, killers: &[u32]) {
        if self.hot == 0 || killers.is_empty() {
            return;
        }
        for k in self.kills.iter_mut() {
            *k -= *k >> 2; // decay: recent batches matter most
        }
        for &k in killers {
            self.kills[k as usize] += 4;
        }
        let mut top: Vec<u32> = (0..self.kills.len() as u32)
            .filter(|&i| self.kills[i as usize] > 0)
            .collect();
        top.sort_by(|&a, &b| self.kills[b as usize].cmp(&self.kills[a as usize]).then(a.cmp(&b)));
        top.truncate(self.hot);
        let mut is_top = vec![false; self.kills.len()];
        for &i in &top {
            is_top[i as usize] = true;
        }
        self.order.clear();
        self.order.extend_from_slice(&top);
        self.order
            .extend(self.base.iter().copied().filter(|&i| !is_top[i as usize]));
    }
}

/// Run the whole certification: initial estimate, branch-and-bound, final bounds.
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
    let mut ordering = Ordering::new(n, opts.seed, opts.paper, Some(&init_errors));
    let initial_seconds = start.elapsed().as_secs_f64();
    let (mut best_r, mut best_t, mut ub) = (st.r, st.t, st.cost);
    let initial_upper = ub;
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

    let mut queue = CubeQueue::new(opts.initial_divisions, opts.min_half_side);
    let mut phases: Vec<PhaseStats> = vec![];
    let mut cubes_tested: u64 = 0;
    let mut eps_min_used = f64::INFINITY;
    let mut status = Status::Unsolved;
    let mut upper_improvements = 0;
    let mut one_d = 0u64;
    // Stages (docs/method.md §8): decide the consistency level τ, then the region at L = k·UB, then the gap.
    let region_on = opts.region_factor >= 1.0;
    let spec_of = |ub: f64| RegionSpec {
        level: opts.region_factor * ub,
        max_rotation: opts.max_rotation_extent,
        max_translation: opts.max_translation_extent,
    };
    let mut stage = match opts.consistency_level {
        Some(tau) if ub > tau => Stage::Consistency,
        _ if region_on => Stage::Region,
        _ => Stage::Optimise,
    };
    let mut region_result: Option<RegionResult> = None;
    // The best pose at which the translation probes last ran (they run again when it changes).
    let mut probed: Option<f64> = None;
    // The search proper stops at 90 % of the time limit: the rest is the bounding pass's (the limit is the caller's
    // wall-clock budget for the whole certificate).
    let search_limit = 0.9 * opts.time_limit_s;
    // The pose the region was bounded around.
    let mut region_ref: Option<(M3, V3)> = None;
    // Region stage: survivors within both thresholds, set aside until the region is decided.
    let mut settled: Vec<Settled> = vec![];
    // Region stage: per depth, the largest translation bound of an unsettled survivor (relative to `anchor`,
    // π when unbounded); every live cube below it inherits that bound (docs/method.md §8).
    let mut inherited: Vec<Option<f64>> = vec![];
    let anchor = best_t;

    loop {
        if queue.alive() == 0 {
            if stage == Stage::Consistency {
                // Every cube pruned at τ: no pose reaches τ.
                status = Status::Inconsistent;
            } else if stage == Stage::Region && settled.is_empty() {
                // Nothing reaches L ≥ UB although the best pose does: only rounding can do this; the region is
                // then the best pose alone, which the bookkeeping below reports as pinned with zero extents.
                region_result = Some(RegionResult {
                    level: spec_of(ub).level,
                    extents: Extents {
                        rotation: 0.0,
                        translation: 0.0,
                    },
                    pinned: true,
                    witness: None,
                });
            }
            break;
        }
        if start.elapsed().as_secs_f64() > search_limit {
            status = Status::TimeLimit;
            break;
        }
        if cubes_tested >= opts.max_cubes {
            status = Status::CubeLimit;
            break;
        }
        let Batch {
            depth: d,
            half,
            cubes: batch,
        } = match queue.next_batch(opts.max_alive, opts.batch_size) {
            Some(b) => b,
            None => break,
        };
        let eps = match stage {
            Stage::Consistency => opts.consistency_level.unwrap_or(ub),
            Stage::Region => spec_of(ub).level,
            Stage::Optimise => ub - opts.gap_abs.max(opts.gap_rel * ub),
        };
        if eps <= 0.0 && stage == Stage::Optimise {
            // UB is within the gap of 0, and no pose has a negative error: LB = 0 closes the gap.
            eps_min_used = 0.0;
            queue.clear();
            continue;
        }
        eps_min_used = eps_min_used.min(eps);
        let t0 = Instant::now();
        let order = &ordering.order;
        // Past the time limit the remaining cubes of the batch are left untested (kept alive, which is safe).
        let limit = search_limit;
        let in_region = stage == Stage::Region;
        let fixed_level = stage != Stage::Optimise && n > cfg.max_constraints;
        let coupled_half = coupled_half_limit(opts, eps, queue.alive() + batch.len());
        let results: Vec<Option<CubeResult>> = batch
            .par_iter()
            .with_min_len(32)
            .map_init(
                || (Scratch::new(), CoupledScratch::new()),
                |(s, cs), &c| {
                    if start.elapsed().as_secs_f64() > limit {
                        return None;
                    }
                    let rbar = rotation_from_rotvec(c);
                    let bound = CubeRotationBound::new(c, half, !opts.paper && opts.point_dependent);
                    // Cheirality tips of non-pivot correspondences only prune at coarse levels (measured: +1–3 % cubes
                    // without them at depth ≥ 7, at a third less work per correspondence).
                    let o = if half < 1e-2 {
                        test(data, &rbar, Some(&bound), eps, order, &cfg_fine, s)
                    } else {
                        test(data, &rbar, Some(&bound), eps, order, &cfg, s)
                    };
                    // Counters of the cube test itself (the candidate scoring below reuses the scratch).
                    let (od, ex) = (s.one_d_solves, s.examined);
                    s.one_d_solves = 0;
                    let mut cand = None;
                    let mut bounds = None;
                    let o = match o {
                        Outcome::Feasible { .. } if half <= coupled_half => {
                            // The cube test just built the zeroth-order system (its chart and cuts): reuse it.
                            let outcome = match &s.chart {
                                Some(ch) if s.lp.cons.len() >= 4 => coupled::test_system(
                                    data,
                                    &rbar,
                                    &bound,
                                    eps,
                                    order,
                                    &cfg_fine,
                                    ch,
                                    &s.lp.cons[4..],
                                    cs,
                                ),
                                _ => CoupledOutcome::Kept { s: None },
                            };
                            match outcome {
                                CoupledOutcome::Pruned => Outcome::Pruned {
                                    by: PrunedBy::Coupled,
                                    killer: u32::MAX,
                                },
                                CoupledOutcome::Kept { s: sv } => {
                                    // The polyhedral cuts leave a slack of order ε² per correspondence (relative: ε),
                                    // which exceeds the gap tolerance for large errors; the lazy exact-hull cuts
                                    // remove it. Only for the few cubes everything else keeps.
                                    let lazy = test(data, &rbar, Some(&bound), eps, order, &cfg_lazy, s);
                                    if let Outcome::Pruned { by, killer } = lazy {
                                        return Some((
                                            Outcome::Pruned {
                                                by: if by == PrunedBy::Lp { PrunedBy::Lazy } else { by },
                                                killer,
                                            },
                                            od,
                                            ex,
                                            None,
                                            None,
                                        ));
                                    }
                                    // Fixed-level stages reach rotations far from the best pose, where the correspondences
                                    // that matter need not be in the constraint prefix (sorted at the best pose): those
                                    // the LP's epipole violates at the centre go first in a second test.
                                    if fixed_level {
                                        if let Outcome::Feasible { t, .. } = lazy {
                                            let checked = if in_region { 256 } else { usize::MAX };
                                            if let Some(first) = violated_first(data, &rbar, t, eps, order, checked) {
                                                if let Outcome::Pruned { killer, .. } =
                                                    test(data, &rbar, Some(&bound), eps, &first, &cfg_lazy, s)
                                                {
                                                    return Some((
                                                        Outcome::Pruned {
                                                            by: PrunedBy::Lazy,
                                                            killer,
                                                        },
                                                        od,
                                                        ex,
                                                        None,
                                                        None,
                                                    ));
                                                }
                                            }
                                        }
                                    }
                                    if in_region {
                                        bounds = Some(region::kept_cube_bounds(c, half, s, cs, &best_r, best_t));
                                    }
                                    // The coupled LP's most feasible rotation is a good upper-bound candidate.
                                    // (Scored after the batch, a bounded number of them: the exact fixed-rotation optimum
                                    // costs ~30 cube tests at N ≈ 1000, and flat valleys keep many cubes.)
                                    cand = sv.map(|sv| add(c, scale(sv, half)));
                                    o
                                }
                            }
                        }
                        o => {
                            if in_region && matches!(o, Outcome::Feasible { .. }) {
                                bounds = Some(region::kept_cube_bounds(c, half, s, cs, &best_r, best_t));
                            }
                            o
                        }
                    };
                    s.one_d_solves = 0;
                    Some((o, od, ex, cand, bounds))
                },
            )
            .collect();
        queue.put_back(
            d,
            batch
                .iter()
                .zip(results.iter())
                .filter(|(_, r)| r.is_none())
                .map(|(c, _)| *c),
        );
        let (batch, results): (Vec<V3>, Vec<CubeResult>) = batch
            .iter()
            .zip(results)
            .filter_map(|(c, r)| r.map(|r| (*c, r)))
            .unzip();
        cubes_tested += batch.len() as u64;
        let ph = phase_mut(&mut phases, d, queue.half0);
        let mut killers = vec![];
        let mut survivors: Vec<V3> = vec![];
        let mut survivor_bounds: Vec<Option<region::CubeBounds>> = vec![];
        let mut lp_points: Vec<V3> = vec![];
        for (cube, (o, od, ex, cand, cb)) in batch.iter().zip(results.iter()) {
            if let Some(rv) = cand {
                lp_points.push(*rv);
            }
            one_d += od;
            match o {
                Outcome::Pruned { .. } => ph.examined_pruned += ex,
                Outcome::Feasible { .. } => ph.examined_feasible += ex,
            }
            ph.tested += 1;
            match o {
                Outcome::Pruned { by, killer } => {
                    if *killer != u32::MAX {
                        killers.push(*killer);
                    }
                    match by {
                        PrunedBy::Strip => ph.pruned_strip += 1,
                        PrunedBy::Lp => ph.pruned_lp += 1,
                        PrunedBy::Lazy => ph.pruned_lazy += 1,
                        PrunedBy::Coupled => ph.pruned_coupled += 1,
                    }
                }
                Outcome::Feasible { .. } => {
                    ph.survived += 1;
                    survivors.push(*cube);
                    survivor_bounds.push(*cb);
                }
            }
        }
        ph.seconds += t0.elapsed().as_secs_f64();
        ordering.update(&killers);

        // Upper-bound candidates from the coupled LPs: the fixed-rotation test at the UB on the constraint prefix
        // first (a rotation it proves unable to reach the UB cannot improve it), then the exact fixed-rotation optimum
        // for a bounded, evenly spread number of the rest.
        let mut lp_candidate: Option<(V3, V3, f64)> = None;
        if !lp_points.is_empty() {
            let order = &ordering.order;
            let passing: Vec<V3> = lp_points
                .par_iter()
                .map_init(Scratch::new, |s, &rv| {
                    matches!(
                        test(data, &rotation_from_rotvec(rv), None, ub, order, &cfg_filter, s),
                        Outcome::Feasible { .. }
                    )
                    .then_some(rv)
                })
                .filter_map(|x| x)
                .collect();
            let budget = (40_000 / n.max(1)).clamp(8, 256);
            let stride = (passing.len() / budget).max(1);
            let picks: Vec<V3> = passing.iter().step_by(stride).take(budget).copied().collect();
            lp_candidate = picks
                .par_iter()
                .map_init(Scratch::new, |s, &rv| {
                    fixed_rotation_optimum_active(data, &rotation_from_rotvec(rv), Some(ub), 1e-6, order, s)
                        .filter(|opt| opt.hi < ub)
                        .map(|opt| (rv, opt.t, opt.hi))
                })
                .filter_map(|x| x)
                .min_by(|a, b| a.2.total_cmp(&b.2));
        }

        // Upper bound from survivors' centres: a cheap filter (the cube test without rotation uncertainty, on the
        // hardest correspondences, at a level that would be a real improvement), then the active-set
        // fixed-rotation optimum, scored by exact errors, for the first few that pass.
        if !survivors.is_empty() {
            // Below the UB only: the consistency and region levels can lie above it.
            let target = if eps < ub { ub - 0.25 * (ub - eps) } else { ub };
            let stride = (survivors.len() / 2048).max(1);
            let order = &ordering.order;
            let fcfg = TestConfig { lazy_rounds: 0, ..cfg };
            let picks: Vec<usize> = (0..survivors.len()).step_by(stride).collect();
            let cands: Vec<usize> = picks
                .par_iter()
                .map_init(Scratch::new, |s, &k| {
                    let r = rotation_from_rotvec(survivors[k]);
                    match test(data, &r, None, target, order, &fcfg, s) {
                        Outcome::Feasible { .. } => Some(k),
                        _ => None,
                    }
                })
                .filter_map(|x| x)
                .collect();
            // Small problems can afford to score many candidates (cost ∝ N per candidate).
            let budget = (40_000 / n.max(1)).clamp(8, 2048);
            let order = &ordering.order;
            let scored: Vec<(usize, f64, V3)> = cands
                .iter()
                .take(budget)
                .copied()
                .collect::<Vec<_>>()
                .par_iter()
                .map_init(Scratch::new, |s, &k| {
                    let r = rotation_from_rotvec(survivors[k]);
                    fixed_rotation_optimum_active(data, &r, Some(target), 1e-7, order, s).map(|o| (k, o.hi, o.t))
                })
                .filter_map(|x| x)
                .collect();
            let (mut from_lp, mut from_centre) = (false, false);
            if let Some((rv, t, hi)) = lp_candidate {
                if hi < ub {
                    ub = hi;
                    best_r = rotation_from_rotvec(rv);
                    best_t = t;
                    from_lp = true;
                }
            }
            for (k, hi, t) in scored {
                if hi < ub {
                    ub = hi;
                    best_r = rotation_from_rotvec(survivors[k]);
                    best_t = t;
                    from_centre = true;
                }
            }
            if from_lp || from_centre {
                upper_improvements += 1;
            }
            // A new best from a survivor's centre is polished locally (on its hardest correspondences); one from
            // the coupled LP is already the linearised problem's best point in its cube (measured: polishing it
            // costs ~10 ms and gains nothing). Then the constraint order is re-sorted by the new best pose's errors.
            if from_centre {
                let e = exact_errors(data, &best_r, best_t);
                let mut idx: Vec<usize> = (0..n).collect();
                idx.sort_by(|&a, &b| cmp_f64(e[b], e[a]));
                idx.truncate(96);
                let sub = crate::relpose::fixed_rotation::subset(data, &idx);
                let (r2, _, _) = crate::relpose::initial::pattern_search(&sub, best_r, best_t, ub, &mut scratch);
                let hint: Vec<u32> = idx.iter().map(|&i| i as u32).collect();
                if let Some(opt) = fixed_rotation_optimum_active(data, &r2, Some(ub), 1e-7, &hint, &mut scratch) {
                    if opt.hi < ub {
                        ub = opt.hi;
                        best_r = r2;
                        best_t = opt.t;
                    }
                }
            }
            if from_lp || from_centre {
                let e = exact_errors(data, &best_r, best_t);
                let kills = std::mem::take(&mut ordering.kills);
                ordering = Ordering::new(n, opts.seed, opts.paper, Some(&e));
                ordering.kills = kills;
            }
        }

        // Region stage (docs/method.md §8): survivors whose bounds are within both thresholds are settled (set
        // aside: their inside needs no finer tiling for the decision); the others are subdivided, and witnesses of
        // ambiguity are looked for among them (and, once per best pose, in translation at the best rotation).
        let mut witness: Option<Witness> = None;
        if stage == Stage::Region {
            let spec = spec_of(ub);
            let mut unsettled: Vec<V3> = vec![];
            let mut far: Vec<(f64, V3, V3)> = vec![];
            for (c, cb) in survivors.iter().zip(survivor_bounds.iter()) {
                match cb {
                    Some(b) if b.rotation <= spec.max_rotation => match b.translation {
                        // Settled only at a resolution that leaves the reported extents informative (a cube's
                        // radius at most 1/8 of the rotation threshold), not merely within the thresholds.
                        region::CubeTranslation::Within(a)
                            if a <= spec.max_translation && b.radius <= SETTLE_RADIUS * spec.max_rotation =>
                        {
                            settled.push(Settled {
                                centre: *c,
                                depth: d,
                                half,
                                translation: a,
                                t_ref: best_t,
                            });
                        }
                        tr => {
                            let a = if let region::CubeTranslation::Within(a) = tr {
                                a
                            } else {
                                std::f64::consts::PI
                            };
                            // Only a box reaching past the threshold can hold a translation witness.
                            if let (Some(corner), true) = (b.far_corner, a > spec.max_translation) {
                                far.push((a, *c, corner));
                            }
                            inherit(&mut inherited, d, a + angle(normalize(best_t), normalize(anchor)));
                            unsettled.push(*c);
                        }
                    },
                    Some(b) => {
                        let a = if let region::CubeTranslation::Within(a) = b.translation {
                            a
                        } else {
                            std::f64::consts::PI
                        };
                        inherit(&mut inherited, d, a + angle(normalize(best_t), normalize(anchor)));
                        unsettled.push(*c);
                    }
                    None => {
                        inherit(&mut inherited, d, std::f64::consts::PI);
                        unsettled.push(*c);
                    }
                }
            }
            if probed != Some(ub) {
                probed = Some(ub);
                witness = region::translation_witness(data, &best_r, best_t, &spec)
                    .or_else(|| region::valley_witness(data, &best_r, best_t, &spec, &ordering.order, &mut scratch));
            }
            let budget = (20_000 / n.max(1)).clamp(4, 64);
            if witness.is_none() && !unsettled.is_empty() {
                let fcfg = TestConfig { lazy_rounds: 0, ..cfg };
                witness =
                    region::centre_witness(data, &unsettled, &best_r, best_t, &spec, &ordering.order, &fcfg, budget);
            }
            if witness.is_none() && !far.is_empty() {
                far.sort_by(|a, b| b.0.total_cmp(&a.0));
                let order = &ordering.order;
                let (r_ref, t_ref) = (best_r, best_t);
                witness = far
                    .par_iter()
                    .take(budget / 2 + 1)
                    .map_init(Scratch::new, |s, &(_, c, corner)| {
                        region::translation_witness_toward(
                            data,
                            &rotation_from_rotvec(c),
                            corner,
                            t_ref,
                            &spec,
                            order,
                            s,
                        )
                    })
                    .collect::<Vec<_>>()
                    .into_iter()
                    .flatten()
                    .find(|w| region::is_far(w, &r_ref, t_ref, &spec));
            }
            survivors = unsettled;
        }
        queue.subdivide(d, &survivors);
        if stage == Stage::Region {
            let spec = spec_of(ub);
            let decided = if let Some(w) = witness {
                Some((
                    live_extents(&queue.live_cubes(), queue.half0, &inherited, anchor, &best_r, best_t),
                    Some(w),
                ))
            } else if queue.alive() == 0 {
                // Every cube pruned or settled: the region is the settled cubes.
                Some((
                    Extents {
                        rotation: 0.0,
                        translation: 0.0,
                    },
                    None,
                ))
            } else if queue.alive() > REGION_MAX_LIVE && 3f64.sqrt() * half <= SETTLE_RADIUS * spec.max_rotation {
                // Too wide to tile at the resolution the thresholds need, and no witness yet: undecided. (At
                // coarser cubes many live cubes are only the relaxation's slack, as in any search.)
                Some((
                    live_extents(&queue.live_cubes(), queue.half0, &inherited, anchor, &best_r, best_t),
                    None,
                ))
            } else {
                None
            };
            if let Some((ext, w)) = decided {
                let se = settled_extents(&settled, &best_r, best_t);
                let ext = ext.max(se);
                let pinned =
                    w.is_none() && ext.rotation <= spec.max_rotation && ext.translation <= spec.max_translation;
                region_result = Some(RegionResult {
                    level: spec.level,
                    extents: ext,
                    pinned,
                    witness: w,
                });
                region_ref = Some((best_r, best_t));
                restore_settled(&mut queue, &mut settled);
                if w.is_some() && opts.stop_if_ambiguous {
                    status = Status::Ambiguous;
                    break;
                }
                stage = Stage::Optimise;
            }
        }
        if stage == Stage::Consistency {
            if let Some(tau) = opts.consistency_level {
                if ub <= tau {
                    // Consistent. The cubes pruned so far were pruned at τ: still valid at any lower level, but not
                    // at a region level above τ, where the search starts again.
                    let next = if region_on {
                        spec_of(ub).level
                    } else {
                        ub - opts.gap_abs.max(opts.gap_rel * ub)
                    };
                    if next > tau {
                        queue = CubeQueue::new(opts.initial_divisions, opts.min_half_side);
                        eps_min_used = f64::INFINITY;
                    }
                    stage = if region_on { Stage::Region } else { Stage::Optimise };
                }
            }
        }
    }
    if region_on && region_result.is_none() && stage == Stage::Region {
        // Stopped by a limit before the region was decided: its extents over what is still alive.
        let live = queue.live_cubes();
        let spec = spec_of(ub);
        let ext = live_extents(&live, queue.half0, &inherited, anchor, &best_r, best_t);
        let se = settled_extents(&settled, &best_r, best_t);
        let ext = ext.max(se);
        region_result = Some(RegionResult {
            level: spec.level,
            extents: ext,
            pinned: false,
            witness: None,
        });
        region_ref = Some((best_r, best_t));
    }

    // Settled cubes are live: they go back before anything reads the queue (the LB's bounding pass needs them).
    restore_settled(&mut queue, &mut settled);
    // Survivors: live cubes (not yet tested at their level) and unresolved ones.
    let (survivors, any_unresolved) = queue.into_survivors();
    status = status.finish(any_unresolved);
    let eps_final = ub - opts.gap_abs.max(opts.gap_rel * ub);
    if !eps_min_used.is_finite() {
        eps_min_used = eps_final;
    }
    // Lower bound: every pruned cube was pruned at a level ≥ eps_min_used. Live cubes need their own bound.
    let mut lower = eps_min_used.min(ub);
    let mut lower_from_bounding_pass = false;
    if !survivors.is_empty() {
        let order = &ordering.order;
        let point_dependent = !opts.paper && opts.point_dependent;
        // An early stop (ambiguous) keeps the bounding pass short: its LB is not what such a pair is about.
        // The bounding pass runs inside the time limit: it gets what the search left (at least 0.05 s).
        let left = (opts.time_limit_s - start.elapsed().as_secs_f64()).max(0.05);
        let budget = if status == Status::Ambiguous {
            (0.02 * opts.time_limit_s).clamp(0.2, 2.0).min(left)
        } else {
            left.min((0.1 * opts.time_limit_s).max(0.5))
        };
        lower = bounding_pass(&survivors, lower, budget, |c, half, level| {
            let bound = CubeRotationBound::new(c, half, point_dependent);
            let o = test(
                data,
                &rotation_from_rotvec(c),
                Some(&bound),
                level,
                order,
                &cfg,
                &mut Scratch::new(),
            );
            matches!(o, Outcome::Pruned { .. })
        });
        lower_from_bounding_pass = true;
    }
    let errors = exact_errors(data, &best_r, best_t);
    // A NaN error is never dropped from the maximum.
    let upper = max_error(&errors);
    if upper.is_nan() {
        status = Status::NumericalError;
    }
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
            ..spec_of(ub)
        };
        if let Some(w) = reg.witness {
            if !region::is_far(&w, &best_r, best_t, &spec) {
                // The best pose moved towards the witness: look again around the final pose (cheap probes).
                reg.witness = region::translation_witness(data, &best_r, best_t, &spec)
                    .or_else(|| region::valley_witness(data, &best_r, best_t, &spec, &ordering.order, &mut scratch));
            }
        }
    }
    SearchResult {
        r: best_r,
        t: normalize(best_t),
        upper,
        lower: if upper.is_nan() { 0.0 } else { lower.min(upper).max(0.0) },
        status,
        errors,
        phases,
        survivors,
        initial_upper,
        initial_seconds,
        search_seconds: start.elapsed().as_secs_f64() - initial_seconds,
        cubes_tested,
        upper_improvements,
        one_d_solves: one_d,
        lower_from_bounding_pass,
        region: region_result,
    }
}

/// Per-cube result of a batch: outcome, LP solves, correspondences examined, an upper-bound candidate rotation
/// (the coupled LP's most feasible point, a rotation vector) and, in the region stage, the kept cube's bounds.
type CubeResult = (Outcome, u64, u64, Option<V3>, Option<region::CubeBounds>);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Consistency,
    Region,
    Optimise,
}
