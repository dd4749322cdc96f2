//! The staged relative-pose search as a problem of the shared branch-and-bound loop (`bnb::search`): the cube
//! test (zeroth order, coupled, lazy exact cuts, violated-first re-test), the upper bound from the kept cubes, and
//! the stages of docs/method.md §7–§8 — consistency at τ, the certified region at L = k·UB (settled cubes,
//! witnesses of ambiguity), then the gap — through the loop's hooks.

use crate::bnb::queue::CubeQueue;
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::search::{gap_level, BatchReport, Control, CubeProblem, PruneKind, Tested, Verdict};
use crate::bnb::{cmp_f64, Status};
use crate::geometry::*;
use crate::relpose::coupled::{CoupledCounters, CoupledProbe, CoupledScratch};
use crate::relpose::cube_test::{test, Data, Outcome, PrunedBy, Scratch, TestConfig};
use crate::relpose::depth_usage::{DepthUsage, RETEST_MAX_N, SPLIT_MIN_HALF, SPLIT_TRIAL};
use crate::relpose::fixed_rotation::{exact_errors, fixed_rotation_optimum_active};
use crate::relpose::region::{self, Extents, RegionSpec};
use crate::relpose::region_cubes::{live_extents, restore_settled, settled_extents, Settled};
use crate::relpose::search::{coupled_half_limit, Ordering, RegionResult, SearchOptions, Stage, LARGE_ERROR_LEVEL};
use rayon::prelude::*;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Per-cube result: outcome, LP solves, correspondences examined, an upper-bound candidate rotation (the coupled
/// LP's most feasible point, a rotation vector) and, in the region stage, the kept cube's bounds.
pub(crate) type CubeResult = (Outcome, u64, u64, Option<V3>, Option<region::CubeBounds>);

/// What a kept cube reports: its upper-bound candidate and (region stage) its bounds.
pub(crate) type KeptInfo = (Option<V3>, Option<region::CubeBounds>);

/// The batch's settings of the cube test (they depend on the stage and the live-cube count).
#[derive(Clone, Copy, Default)]
pub(crate) struct BatchCtx {
    pub(crate) coupled_half: f64,
    /// The coupled test may shrink its box (docs/method.md §3.4, Lemma 8′): on unless it has not paid at the depth.
    pub(crate) shrink: bool,
    pub(crate) in_region: bool,
    /// Kept cubes are tested again with the correspondences their LP epipole violates first (docs/method.md §7,
    /// "Cubes far from the best pose"): the test uses a prefix of the order, and this is a larger system.
    pub(crate) retest: bool,
    /// Kept cubes above `coupled_half` and at most this half-side get the prefix's coupled test alone (0 = none).
    pub(crate) prefix_coupled_half: f64,
}

/// The state of a relative-pose search between batches.
pub(crate) struct StagedSearch<'a> {
    pub data: &'a Data,
    pub opts: &'a SearchOptions,
    pub start: Instant,
    pub n: usize,
    pub cfg: TestConfig,
    pub cfg_fine: TestConfig,
    pub cfg_lazy: TestConfig,
    pub cfg_filter: TestConfig,
    pub ordering: Ordering,
    pub best_r: M3,
    pub best_t: V3,
    pub ub: f64,
    pub upper_improvements: u32,
    pub stage: Stage,
    pub region_on: bool,
    pub region_result: Option<RegionResult>,
    /// The best pose at which the translation probes last ran (they run again when it changes).
    pub probed: Option<f64>,
    /// The pose the region was bounded around.
    pub region_ref: Option<(M3, V3)>,
    /// Region stage: survivors within both thresholds, set aside until the region is decided.
    pub settled: Vec<Settled>,
    /// Region stage: per depth, the largest translation bound of an unsettled survivor (relative to `anchor`,
    /// π when unbounded); every live cube below it inherits that bound (docs/method.md §8).
    pub inherited: Vec<Option<f64>>,
    pub anchor: V3,
    pub scratch: Scratch,
    pub(crate) batch: BatchCtx,
    pub(crate) depth_usage: DepthUsage,
    /// The coupled test's counters over the whole search, per depth (the workers' scratches add theirs to their
    /// batch's depth when dropped).
    pub coupled_totals: Arc<Mutex<Vec<CoupledCounters>>>,
    /// The depth of the batch being tested (`begin_batch`).
    pub batch_depth: usize,
    /// UNSOUND diagnostic probes of the coupled test (`coupled::probe`; off unless a benchmark sets them).
    pub coupled_probe: CoupledProbe,
    /// The live cubes (settled ones included) when the region was decided, with a witness or without: every other
    /// cube was pruned at a level ≥ the region's. What the extent stage at that level, and a second region stage at
    /// a lower one, start from (`relpose::certify`).
    pub region_frontier: Option<Vec<(V3, f64)>>,
    /// The cubes this search starts from (None: the whole ball).
    pub start_cubes: Option<Vec<(V3, f64)>>,
}

impl<'a> StagedSearch<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        data: &'a Data,
        opts: &'a SearchOptions,
        start: Instant,
        cfg: TestConfig,
        cfg_fine: TestConfig,
        cfg_lazy: TestConfig,
        cfg_filter: TestConfig,
        ordering: Ordering,
        best: (M3, V3, f64),
        scratch: Scratch,
    ) -> Self {
        let (best_r, best_t, ub) = best;
        let region_on = opts.region_factor >= 1.0;
        let stage = match opts.consistency_level {
            Some(tau) if ub > tau => Stage::Consistency,
            _ if region_on => Stage::Region,
            _ => Stage::Optimise,
        };
        StagedSearch {
            data,
            opts,
            start,
            n: data.v.len(),
            cfg,
            cfg_fine,
            cfg_lazy,
            cfg_filter,
            ordering,
            best_r,
            best_t,
            ub,
            upper_improvements: 0,
            stage,
            region_on,
            region_result: None,
            probed: None,
            region_ref: None,
            settled: vec![],
            inherited: vec![],
            anchor: best_t,
            scratch,
            batch: BatchCtx::default(),
            depth_usage: DepthUsage::default(),
            coupled_totals: Arc::default(),
            batch_depth: 0,
            coupled_probe: opts.coupled_probe(data),
            region_frontier: None,
            start_cubes: None,
        }
    }

    pub fn spec_of(&self, ub: f64) -> RegionSpec {
        RegionSpec {
            level: self.opts.region_factor * ub,
            max_rotation: self.opts.max_rotation_extent,
            max_translation: self.opts.max_translation_extent,
        }
    }
}

impl StagedSearch<'_> {
    /// The best upper-bound candidate among the coupled LPs' points: the fixed-rotation test at the UB on the
    /// constraint prefix first (a rotation it proves unable to reach the UB cannot improve it), then the exact
    /// fixed-rotation optimum for a bounded, evenly spread number of the rest. (rotation vector, centre, cost).
    fn best_coupled_candidate(&self, lp_points: &[V3]) -> Option<(V3, V3, f64)> {
        if lp_points.is_empty() {
            return None;
        }
        let (data, n, ub) = (self.data, self.n, self.ub);
        let (order, cfg_filter) = (&self.ordering.order, self.cfg_filter);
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
        picks
            .par_iter()
            .map_init(Scratch::new, |s, &rv| {
                fixed_rotation_optimum_active(data, &rotation_from_rotvec(rv), Some(ub), 1e-6, order, s)
                    .filter(|opt| opt.hi < ub)
                    .map(|opt| (rv, opt.t, opt.hi))
            })
            .filter_map(|x| x)
            .min_by(|a, b| a.2.total_cmp(&b.2))
    }

    /// Improve the upper bound from the batch's survivors (non-empty) and the coupled candidate: the survivors'
    /// centres through a cheap filter (the cube test without rotation uncertainty, on the hardest
    /// correspondences, at a level that would be a real improvement), then the active-set fixed-rotation optimum,
    /// scored by exact errors, for the first few that pass.
    fn improve_upper_bound(&mut self, survivors: &[V3], lp_candidate: Option<(V3, V3, f64)>, eps: f64) {
        let (data, n) = (self.data, self.n);
        let ub0 = self.ub;
        // Below the UB only: the consistency and region levels can lie above it.
        let target = if eps < ub0 { ub0 - 0.25 * (ub0 - eps) } else { ub0 };
        let stride = (survivors.len() / 2048).max(1);
        let order = &self.ordering.order;
        let fcfg = TestConfig {
            lazy_rounds: 0,
            ..self.cfg
        };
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
            if hi < self.ub {
                self.ub = hi;
                self.best_r = rotation_from_rotvec(rv);
                self.best_t = t;
                from_lp = true;
            }
        }
        for (k, hi, t) in scored {
            if hi < self.ub {
                self.ub = hi;
                self.best_r = rotation_from_rotvec(survivors[k]);
                self.best_t = t;
                from_centre = true;
            }
        }
        if from_lp || from_centre {
            self.upper_improvements += 1;
        }
        // A new best from a survivor's centre is polished locally (on its hardest correspondences); one from the
        // coupled LP is already the linearised problem's best point in its cube (measured: polishing it costs
        // ~10 ms and gains nothing). Then the constraint order is re-sorted by the new best pose's errors.
        if from_centre {
            let e = exact_errors(data, &self.best_r, self.best_t);
            let mut idx: Vec<usize> = (0..n).collect();
            idx.sort_by(|&a, &b| cmp_f64(e[b], e[a]));
            idx.truncate(96);
            let sub = crate::relpose::fixed_rotation::subset(data, &idx);
            let (r2, _, _) =
                crate::relpose::initial::pattern_search(&sub, self.best_r, self.best_t, self.ub, &mut self.scratch);
            let hint: Vec<u32> = idx.iter().map(|&i| i as u32).collect();
            if let Some(opt) = fixed_rotation_optimum_active(data, &r2, Some(self.ub), 1e-7, &hint, &mut self.scratch) {
                if opt.hi < self.ub {
                    self.ub = opt.hi;
                    self.best_r = r2;
                    self.best_t = opt.t;
                }
            }
        }
        if from_lp || from_centre {
            let e = exact_errors(data, &self.best_r, self.best_t);
            let kills = std::mem::take(&mut self.ordering.kills);
            self.ordering = Ordering::new(n, self.opts.seed, self.opts.paper, Some(&e));
            self.ordering.kills = kills;
        }
    }
}

/// One worker's scratch memory for a batch. Its coupled-test counters are added to the search's totals at the
/// batch's depth when rayon drops it (once per split of a batch, not once per cube).
pub(crate) struct WorkerScratch {
    pub(crate) s: Scratch,
    pub(crate) cs: CoupledScratch,
    totals: Arc<Mutex<Vec<CoupledCounters>>>,
    depth: usize,
}
impl Drop for WorkerScratch {
    fn drop(&mut self) {
        // A poisoned lock only loses statistics.
        if let Ok(mut t) = self.totals.lock() {
            add_at_depth(&mut t, self.depth, &self.cs.counters);
        }
    }
}

/// `c` added to the counters of depth `d` (the vector grows as needed).
pub(crate) fn add_at_depth(by_depth: &mut Vec<CoupledCounters>, d: usize, c: &CoupledCounters) {
    if by_depth.len() <= d {
        by_depth.resize(d + 1, CoupledCounters::default());
    }
    by_depth[d].add(c);
}

impl CubeProblem for StagedSearch<'_> {
    type Scratch = WorkerScratch;
    type Kept = KeptInfo;

    fn scratch(&self) -> Self::Scratch {
        let mut cs = CoupledScratch::new();
        cs.probe = self.coupled_probe;
        WorkerScratch {
            s: Scratch::new(),
            cs,
            totals: Arc::clone(&self.coupled_totals),
            depth: self.batch_depth,
        }
    }

    fn upper(&self) -> f64 {
        self.ub
    }

    fn level(&self) -> Option<f64> {
        let opts = self.opts;
        let ub = self.ub;
        let eps = match self.stage {
            Stage::Consistency => opts.consistency_level.unwrap_or(ub),
            Stage::Region => self.spec_of(ub).level,
            Stage::Optimise => gap_level(ub, opts.gap_rel, opts.gap_abs),
        };
        // UB within the gap of 0 (optimise stage): no pose has a negative error, LB = 0 closes the gap.
        (!(eps <= 0.0 && self.stage == Stage::Optimise)).then_some(eps)
    }

    fn initial_cubes(&mut self) -> Option<Vec<(V3, f64)>> {
        self.start_cubes.take()
    }

    fn begin_batch(&mut self, eps: f64, depth: usize, half: f64) {
        self.depth_usage.enter(self.stage);
        self.batch_depth = depth;
        let mut coupled_half = coupled_half_limit(self.opts, eps);
        // Efficiency only: above the base limit the coupled test must earn its cost (tens of µs against a few
        // for the LP). Off at a depth where it pruned too few of the cubes it was run on in this stage.
        if half > self.opts.coupled_max_half && half <= coupled_half && !self.depth_usage.coupled_pays(depth) {
            coupled_half = self.opts.coupled_max_half;
        }
        self.batch = BatchCtx {
            coupled_half,
            shrink: self.depth_usage.shrink_pays(depth),
            in_region: self.stage == Stage::Region,
            // Every stage: a prefix misses what far cubes violate (fixed levels reach far rotations; in the gap
            // stage, outliers). The gap stage's retests must earn their cost (the fixed levels' were measured to).
            retest: self.n > self.cfg.max_constraints
                && (self.stage != Stage::Optimise
                    || (self.n <= RETEST_MAX_N && self.depth_usage.retest_pays(depth))
                    || (self.n > RETEST_MAX_N && eps >= LARGE_ERROR_LEVEL)),
            prefix_coupled_half: if !self.opts.paper && self.depth_usage.prefix_coupled_pays(depth) {
                self.opts.prefix_coupled_max_half
            } else {
                0.0
            },
        };
    }

    fn batch_cap(&self, depth: usize, half: f64) -> usize {
        // The first cubes of a coarse depth come in a small batch: they decide whether the rest get a test.
        let tried = self.depth_usage.tried(depth);
        if !self.opts.paper && half >= SPLIT_MIN_HALF && tried < SPLIT_TRIAL {
            (SPLIT_TRIAL - tried) as usize
        } else {
            usize::MAX
        }
    }

    fn split_untested(&self, depth: usize, half: f64) -> Option<KeptInfo> {
        // Paper mode tests every cube, as the paper's algorithm does (its cube counts are compared with the paper's).
        (!self.opts.paper && half >= SPLIT_MIN_HALF && self.depth_usage.prunes_nothing(depth)).then_some((None, None))
    }

    fn test(&self, c: V3, half: f64, eps: f64, scratch: &mut Self::Scratch) -> Tested<KeptInfo> {
        let (o, od, ex, cand, bounds) = self.test_cube(c, half, eps, &mut scratch.s, &mut scratch.cs);
        let verdict = match o {
            Outcome::Pruned { by, killer } => Verdict::Pruned {
                kind: match by {
                    PrunedBy::Strip => PruneKind::Strip,
                    PrunedBy::Lp => PruneKind::Lp,
                    PrunedBy::Lazy => PruneKind::Lazy,
                    PrunedBy::Coupled => PruneKind::Coupled,
                },
                killer: (killer != u32::MAX).then_some(killer),
            },
            Outcome::Feasible { .. } => Verdict::Kept((cand, bounds)),
        };
        Tested {
            verdict,
            used: ex as usize,
            work: od,
        }
    }

    fn after_batch(&mut self, report: BatchReport<KeptInfo>, queue: &mut CubeQueue) -> Control {
        let (d, half, eps) = (report.depth, report.half, report.eps);
        self.depth_usage
            .take_batch(d, report.tested, report.kept.len() + report.undecided.len());
        let mut survivors: Vec<V3> = Vec::with_capacity(report.kept.len());
        let mut survivor_bounds: Vec<Option<region::CubeBounds>> = Vec::with_capacity(report.kept.len());
        let mut lp_points: Vec<V3> = vec![];
        for (c, (cand, cb)) in report.kept {
            if let Some(rv) = cand {
                lp_points.push(rv);
            }
            survivors.push(c);
            survivor_bounds.push(cb);
        }
        self.ordering.update(&report.killers);
        // A second region stage starts from a UB within the gap of the optimum: improving it is not worth its cost.
        if !survivors.is_empty() && !self.opts.stop_after_region {
            let lp_candidate = self.best_coupled_candidate(&lp_points);
            self.improve_upper_bound(&survivors, lp_candidate, eps);
        }
        let mut control = Control::Continue;
        let mut witness = None;
        if self.stage == Stage::Region {
            let (unsettled, w) = self.settle_region_survivors(&survivors, &survivor_bounds, d, half);
            survivors = unsettled;
            witness = w;
        }
        queue.subdivide(d, &survivors);
        if self.stage == Stage::Region {
            if let Some(c) = self.decide_region(witness, queue, half) {
                control = c;
            }
        }
        if self.stage == Stage::Consistency {
            if let Some(c) = self.leave_consistency_if_reached(queue) {
                control = c;
            }
        }
        control
    }

    fn on_empty(&mut self) -> Option<Status> {
        if self.stage == Stage::Consistency {
            // Every cube pruned at τ: no pose reaches τ.
            return Some(Status::Inconsistent);
        }
        if self.stage == Stage::Region && self.settled.is_empty() {
            // Nothing reaches L ≥ UB although the best pose does: only rounding can do this; the region is then the
            // best pose alone, reported as pinned with zero extents.
            self.region_result = Some(RegionResult {
                level: self.spec_of(self.ub).level,
                extents: Extents {
                    rotation: 0.0,
                    translation: 0.0,
                },
                pinned: true,
                witness: None,
                extent: None,
            });
        }
        None
    }

    fn before_finish(&mut self, _status: Status, queue: &mut CubeQueue) {
        if self.region_on && self.region_result.is_none() && self.stage == Stage::Region {
            // Stopped by a limit before the region was decided: its extents over what is still alive.
            let live = queue.live_cubes();
            let spec = self.spec_of(self.ub);
            let ext = live_extents(
                &live,
                queue.half0,
                &self.inherited,
                self.anchor,
                &self.best_r,
                self.best_t,
            );
            let se = settled_extents(&self.settled, &self.best_r, self.best_t);
            let ext = ext.max(se);
            self.region_result = Some(RegionResult {
                level: spec.level,
                extents: ext,
                pinned: false,
                witness: None,
                extent: None,
            });
            self.region_ref = Some((self.best_r, self.best_t));
        }
        // Settled cubes are live: they go back before anything reads the queue (the LB's bounding pass needs them).
        restore_settled(queue, &mut self.settled);
    }

    fn bounding_budget(&self, status: Status) -> f64 {
        if self.opts.stop_after_region {
            // Only the region is wanted: the first search's lower bound stands.
            return 0.0;
        }
        let t = self.opts.time_limit_s;
        // An early stop (ambiguous) keeps the bounding pass short: its LB is not what such a pair is about.
        // The bounding pass runs inside the time limit: it gets what the search left (at least 0.05 s).
        let left = (t - self.start.elapsed().as_secs_f64()).max(0.05);
        if status == Status::Ambiguous {
            (0.02 * t).clamp(0.2, 2.0).min(left)
        } else {
            left.min((0.1 * t).max(0.5))
        }
    }

    fn prunes(&self, c: V3, half: f64, level: f64) -> bool {
        let bound = CubeRotationBound::new(c, half, !self.opts.paper && self.opts.point_dependent);
        let o = test(
            self.data,
            &rotation_from_rotvec(c),
            Some(&bound),
            level,
            &self.ordering.order,
            &self.cfg,
            &mut Scratch::new(),
        );
        matches!(o, Outcome::Pruned { .. })
    }
}
