//! The branch-and-bound loop over rotation cubes, written once against a problem trait (as Clarabel.rs writes its
//! solver loop once against its traits). A problem says how to test one cube at a level and how to improve its
//! upper bound from what a batch produced; the loop owns the queue, the level ε = UB − max(gap_abs, gap_rel·UB),
//! the stopping rules, the status, the statistics, the NaN policy and the bounding pass that turns live cubes into
//! an honest lower bound (docs/method.md §5).
//!
//! Soundness rests on two facts the loop keeps: a cube is dropped only when the problem's test proves that no
//! rotation in it reaches the level of its batch, and the upper bound never increases, so every dropped cube was
//! dropped at a level ≥ the smallest level used (the lower bound when nothing is left). An undecided or untested
//! cube stays alive. The UB changes only between batches, so the result does not depend on the thread count.

use crate::bnb::bounding_pass::bounding_pass;
pub use crate::bnb::queue::CubeQueue;
use crate::bnb::queue::{phase_mut, Batch};
use crate::bnb::{PhaseStats, Status};
use crate::geometry::V3;
use rayon::prelude::*;
use std::time::Instant;

/// Which part of a cube test proved the prune (for the per-phase statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PruneKind {
    /// The paper's early-exit strip test.
    Strip,
    /// The zeroth-order LP (lens cuts; for the camera pose: the SOCP's verified infeasibility certificate).
    Lp,
    /// The LP with lazily added exact-hull cuts.
    Lazy,
    /// The coupled first-order test (docs/method.md §3.4).
    Coupled,
}

/// What one cube test decided.
#[derive(Clone, Debug)]
pub enum Verdict<K> {
    /// Proven: no rotation in the cube reaches the level.
    Pruned {
        /// Which part of the test proved it.
        kind: PruneKind,
        /// The constraint whose cut closed the cube, if any.
        killer: Option<u32>,
    },
    /// The relaxation is satisfiable; what the problem wants to know of a kept cube (e.g. an upper-bound
    /// candidate).
    Kept(K),
    /// Not decided (numerical trouble): the cube is kept.
    Undecided,
}

/// A cube test's verdict and its cost: `used` constraints examined, `work` the problem's own unit (1-D solves).
#[derive(Clone, Debug)]
pub struct Tested<K> {
    /// What the test decided.
    pub verdict: Verdict<K>,
    /// Constraints (correspondences) the test examined.
    pub used: usize,
    /// The problem's own work units spent (relative pose: 1-D solves).
    pub work: u64,
}

/// What the loop does after a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Go on with the next batch.
    Continue,
    /// The problem replaced the queue and will search again from a level above the ones used so far (the smallest
    /// level used is forgotten: it no longer bounds what is pruned from now on).
    ResetLevels,
    /// End the search with this status.
    Stop(Status),
}

/// What a batch left for the problem: its depth and half-side, the level it was tested at, the kept cubes with
/// their information, and the killers of the pruned ones.
pub struct BatchReport<K> {
    /// Depth of the batch's cubes.
    pub depth: usize,
    /// Their half-side, radians.
    pub half: f64,
    /// The level ε the batch was tested at, radians.
    pub eps: f64,
    /// Kept cubes (angle-axis centre) with what their test reported.
    pub kept: Vec<(V3, K)>,
    /// Cubes the test could not decide (kept).
    pub undecided: Vec<V3>,
    /// The constraints that closed the pruned cubes, where known (for the constraint order).
    pub killers: Vec<u32>,
    /// Cubes tested in the batch (0 when it was split untested).
    pub tested: usize,
}

/// A problem the loop can search. The loop owns the queue, the stopping rules, the statistics and the lower
/// bound; the problem owns its cube test, its upper bound and any stages of its own (levels other than the gap's,
/// cubes set aside, early stops), through the hooks below.
pub trait CubeProblem: Sync {
    /// Per-thread working memory of the cube test.
    type Scratch: Send;
    /// What a kept cube reports (an upper-bound candidate, bounds on a region, ...).
    type Kept: Send + Clone;

    /// A fresh working memory for one thread's cube tests.
    fn scratch(&self) -> Self::Scratch;
    /// The current upper bound (the exact cost of the best pose found), radians.
    fn upper(&self) -> f64;
    /// The level of the next batch (radians); None when the gap is closed without testing (UB within the gap of
    /// 0): the loop then ends with LB = 0.
    fn level(&self) -> Option<f64>;
    /// Called before each batch is tested, with its level and the depth and half-side of its cubes.
    fn begin_batch(&mut self, _eps: f64, _depth: usize, _half: f64) {}
    /// The cubes the search starts from, (centre, half-side), when not the whole ball (the problem's call: it
    /// must have excluded everything else at every level the search will use).
    fn initial_cubes(&mut self) -> Option<Vec<(V3, f64)>> {
        None
    }
    /// Keep the whole batch without testing it (what a kept cube reports then): for depths where the test is
    /// known to prune nothing. Sound whatever it answers — an untested cube stays alive and is split.
    fn split_untested(&self, _depth: usize, _half: f64) -> Option<Self::Kept> {
        None
    }
    /// At most this many cubes in the next batch of `depth` (e.g. a small first batch at a depth whose cubes the
    /// problem wants to try before deciding how to treat the rest of them).
    fn batch_cap(&self, _depth: usize, _half: f64) -> usize {
        usize::MAX
    }
    /// Test the cube (angle-axis centre, half-side) at level `eps` (radians).
    fn test(&self, centre: V3, half: f64, eps: f64, scratch: &mut Self::Scratch) -> Tested<Self::Kept>;
    /// After each batch: improve the upper bound, and put the cubes to split back into the queue
    /// (`queue.subdivide(report.depth, ...)`), or set some aside, or replace the queue.
    fn after_batch(&mut self, report: BatchReport<Self::Kept>, queue: &mut CubeQueue) -> Control;
    /// The queue ran empty: the status to end with, if the problem has one (else OPTIMAL / RESOLUTION_LIMIT).
    fn on_empty(&mut self) -> Option<Status> {
        None
    }
    /// The loop has stopped: last chance to put cubes set aside back into the queue before it becomes the
    /// survivors (they are what the bounding pass bounds).
    fn before_finish(&mut self, _status: Status, _queue: &mut CubeQueue) {}
    /// Seconds the bounding pass may take, given how the loop ended.
    fn bounding_budget(&self, status: Status) -> f64;
    /// For the bounding pass: is the cube proven unable to reach `level`?
    fn prunes(&self, centre: V3, half: f64, level: f64) -> bool;
}

/// The loop's settings (units: radians, seconds).
#[derive(Clone, Copy, Debug)]
pub struct LoopSettings {
    /// Relative gap: stop when UB − LB ≤ max(gap_abs, gap_rel·UB) (dimensionless).
    pub gap_rel: f64,
    /// Absolute gap, radians.
    pub gap_abs: f64,
    /// Wall-clock limit of the loop, measured from the `start` given to [`search`].
    pub time_limit_s: f64,
    /// Budget of cube tests (`UNLIMITED`: none).
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first (bounded memory).
    pub max_alive: usize,
    /// Cubes tested in parallel per batch (the upper bound changes only between batches).
    pub batch_size: usize,
    /// Smallest number of cubes per parallel task (scheduling only; results do not depend on it).
    pub min_len: usize,
    /// Initial cubes per axis over [−π, π]³.
    pub initial_divisions: usize,
    /// Cubes whose children would be smaller are set aside, not split (status RESOLUTION_LIMIT).
    pub min_half_side: f64,
}

/// How the loop ended. The pose is the problem's (its best at `upper`).
#[derive(Clone, Debug)]
pub struct LoopOutcome {
    /// The status the loop ended with.
    pub status: Status,
    /// Certified lower bound, radians (≤ the problem's upper bound; 0 when nothing is proven).
    pub lower: f64,
    /// The lower bound comes from the bounding pass over the live cubes (not from an empty queue).
    pub lower_from_bounding_pass: bool,
    /// Counts per depth.
    pub phases: Vec<PhaseStats>,
    /// Cubes not excluded at the end: (angle-axis centre, half-side).
    pub survivors: Vec<(V3, f64)>,
    /// Cube tests run.
    pub cubes_tested: u64,
    /// Cube tests that could not decide (their cubes were kept).
    pub undecided: u64,
    /// Constraints examined by the cube tests, summed.
    pub constraints_examined: u64,
    /// The problem's work units, summed.
    pub work: u64,
}

impl LoopOutcome {
    /// The status and the certified lower bound once the exact error of the returned pose (`upper`, radians) is
    /// known: a NaN error certifies nothing (NUMERICAL_ERROR, LB 0); otherwise LB ≤ UB.
    pub fn final_bounds(&self, upper: f64) -> (Status, f64) {
        if upper.is_nan() {
            (Status::NumericalError, 0.0)
        } else {
            (self.status, self.lower.min(upper).max(0.0))
        }
    }
}

fn next_batch_cap<P: CubeProblem>(problem: &P, queue: &CubeQueue, max_alive: usize) -> usize {
    queue
        .next_depth(max_alive)
        .map_or(usize::MAX, |d| problem.batch_cap(d, queue.half(d)))
}

/// The level of a batch: ε = UB − max(gap_abs, gap_rel·UB).
pub fn gap_level(ub: f64, gap_rel: f64, gap_abs: f64) -> f64 {
    ub - gap_abs.max(gap_rel * ub)
}

/// Run the branch-and-bound on `problem` from the whole π-ball.
pub fn search<P: CubeProblem>(problem: &mut P, s: &LoopSettings, start: Instant) -> LoopOutcome {
    let mut queue = match problem.initial_cubes() {
        Some(cubes) => CubeQueue::from_cubes(s.initial_divisions, s.min_half_side, &cubes),
        None => CubeQueue::new(s.initial_divisions, s.min_half_side),
    };
    let mut phases: Vec<PhaseStats> = vec![];
    let mut status = Status::Unsolved;
    let (mut cubes_tested, mut undecided, mut examined, mut work) = (0u64, 0u64, 0u64, 0u64);
    let mut eps_min_used = f64::INFINITY;
    loop {
        if queue.alive() == 0 {
            if let Some(st) = problem.on_empty() {
                status = st;
            }
            break;
        }
        if start.elapsed().as_secs_f64() > s.time_limit_s {
            status = Status::TimeLimit;
            break;
        }
        if cubes_tested >= s.max_cubes {
            status = Status::CubeLimit;
            break;
        }
        let Batch {
            depth,
            half,
            cubes: batch,
        } = match queue.next_batch(
            s.max_alive,
            s.batch_size.min(next_batch_cap(problem, &queue, s.max_alive)),
        ) {
            Some(b) => b,
            None => break,
        };
        if problem.upper().is_nan() {
            // Nothing can be pruned at a NaN level and nothing is certified.
            queue.put_back(depth, batch);
            status = Status::NumericalError;
            break;
        }
        let Some(eps) = problem.level() else {
            // UB is within the gap of 0 and no pose has a negative error: LB = 0 closes the gap.
            eps_min_used = 0.0;
            queue.clear();
            continue;
        };
        eps_min_used = eps_min_used.min(eps);
        problem.begin_batch(eps, depth, half);
        let t0 = Instant::now();
        let untested = problem.split_untested(depth, half);
        let limit = s.time_limit_s;
        let shared: &P = problem;
        let results: Vec<Option<Tested<P::Kept>>> = if let Some(k) = &untested {
            // Kept without a test (the problem's call; an untested cube stays alive, which is safe).
            let keep = || Tested {
                verdict: Verdict::Kept(k.clone()),
                used: 0,
                work: 0,
            };
            batch.iter().map(|_| Some(keep())).collect()
        } else {
            batch
                .par_iter()
                .with_min_len(s.min_len.max(1))
                .map_init(
                    || shared.scratch(),
                    |scratch, &c| {
                        // Past the time limit the rest of the batch is left untested (kept alive, which is safe).
                        if start.elapsed().as_secs_f64() > limit {
                            return None;
                        }
                        Some(shared.test(c, half, eps, scratch))
                    },
                )
                .collect()
        };
        queue.put_back(
            depth,
            batch
                .iter()
                .zip(results.iter())
                .filter(|(_, r)| r.is_none())
                .map(|(c, _)| *c),
        );
        let ph = phase_mut(&mut phases, depth, queue.half0);
        let mut report = BatchReport {
            depth,
            half,
            eps,
            kept: vec![],
            undecided: vec![],
            killers: vec![],
            tested: 0,
        };
        for (c, tested) in batch.iter().zip(results) {
            let Some(Tested { verdict, used, work: w }) = tested else {
                continue;
            };
            if untested.is_some() {
                ph.split_untested += 1;
            } else {
                cubes_tested += 1;
                ph.tested += 1;
                report.tested += 1;
            }
            examined += used as u64;
            work += w;
            match verdict {
                Verdict::Pruned { kind, killer } => {
                    ph.examined_pruned += used as u64;
                    match kind {
                        PruneKind::Strip => ph.pruned_strip += 1,
                        PruneKind::Lp => ph.pruned_lp += 1,
                        PruneKind::Lazy => ph.pruned_lazy += 1,
                        PruneKind::Coupled => ph.pruned_coupled += 1,
                    }
                    report.killers.extend(killer);
                }
                Verdict::Kept(k) => {
                    ph.survived += 1;
                    ph.examined_feasible += used as u64;
                    report.kept.push((*c, k));
                }
                Verdict::Undecided => {
                    ph.survived += 1;
                    ph.examined_feasible += used as u64;
                    undecided += 1;
                    report.undecided.push(*c);
                }
            }
        }
        ph.seconds += t0.elapsed().as_secs_f64();
        match problem.after_batch(report, &mut queue) {
            Control::Continue => {}
            Control::ResetLevels => eps_min_used = f64::INFINITY,
            Control::Stop(st) => {
                status = st;
                break;
            }
        }
    }

    problem.before_finish(status, &mut queue);
    let half0 = queue.half0;
    let (survivors, any_unresolved) = queue.into_survivors();
    let status = status.finish(any_unresolved);
    let ub = problem.upper();
    if !eps_min_used.is_finite() {
        eps_min_used = gap_level(ub, s.gap_rel, s.gap_abs);
    }
    // Every pruned cube was pruned at a level ≥ eps_min_used; live cubes need their own bound.
    let mut lower = if status == Status::NumericalError {
        0.0
    } else {
        eps_min_used.min(ub)
    };
    let mut lower_from_bounding_pass = false;
    if !survivors.is_empty() && status != Status::NumericalError {
        let shared: &P = problem;
        let budget = shared.bounding_budget(status);
        lower = bounding_pass(&survivors, half0, lower, budget, |c, h, level| {
            shared.prunes(c, h, level)
        });
        lower_from_bounding_pass = true;
    }
    LoopOutcome {
        status,
        lower: if lower.is_nan() { 0.0 } else { lower.max(0.0) },
        lower_from_bounding_pass,
        phases,
        survivors,
        cubes_tested,
        undecided,
        constraints_examined: examined,
        work,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bnb::rotation_bound::CubeRotationBound;
    use crate::geometry::*;

    /// A toy problem with a known optimum: cost(R) = c0 + ∠(R, R*). Its exact cube test prunes a cube when even
    /// its closest rotation (within the cube's rotation-distance bound of the centre) costs more than ε.
    struct Toy {
        target: M3,
        c0: f64,
        best: f64,
        gap_rel: f64,
        gap_abs: f64,
        /// Batches of depths below this are split untested (the first 100 cubes of depth 1 are tested).
        untested_below: usize,
    }
    impl Toy {
        fn cost(&self, r: V3) -> f64 {
            self.c0 + rotation_distance(&rotation_from_rotvec(r), &self.target)
        }
    }
    impl CubeProblem for Toy {
        type Scratch = ();
        type Kept = V3;
        fn scratch(&self) {}
        fn upper(&self) -> f64 {
            self.best
        }
        fn level(&self) -> Option<f64> {
            let eps = gap_level(self.best, self.gap_rel, self.gap_abs);
            (eps > 0.0).then_some(eps)
        }
        fn test(&self, c: V3, half: f64, eps: f64, _: &mut ()) -> Tested<V3> {
            let verdict = if self.prunes(c, half, eps) {
                Verdict::Pruned {
                    kind: PruneKind::Lp,
                    killer: None,
                }
            } else {
                Verdict::Kept(c)
            };
            Tested {
                verdict,
                used: 1,
                work: 0,
            }
        }
        fn after_batch(&mut self, report: BatchReport<V3>, queue: &mut CubeQueue) -> Control {
            let best = report
                .kept
                .iter()
                .map(|&(c, _)| self.cost(c))
                .fold(f64::INFINITY, f64::min);
            self.best = self.best.min(best);
            let split: Vec<V3> = report.kept.iter().map(|&(c, _)| c).collect();
            queue.subdivide(report.depth, &split);
            Control::Continue
        }
        fn bounding_budget(&self, _: Status) -> f64 {
            1.0
        }
        fn batch_cap(&self, depth: usize, _half: f64) -> usize {
            if depth == 1 && self.untested_below > 0 {
                100
            } else {
                usize::MAX
            }
        }
        fn split_untested(&self, depth: usize, _half: f64) -> Option<V3> {
            (depth < self.untested_below && depth != 1).then_some([0.0; 3])
        }
        fn prunes(&self, c: V3, half: f64, level: f64) -> bool {
            let r = CubeRotationBound::new(c, half, false).rotation_distance_bound();
            self.cost(c) - r > level
        }
    }

    fn settings() -> LoopSettings {
        LoopSettings {
            gap_rel: 0.01,
            gap_abs: 0.0,
            time_limit_s: 30.0,
            max_cubes: u64::MAX,
            max_alive: 1_000_000,
            batch_size: 4096,
            min_len: 1,
            initial_divisions: 4,
            min_half_side: 1e-12,
        }
    }

    /// The toy with its optimum c0 at rotation vector rv, a 1 % gap, no upper bound yet.
    fn toy_at(rv: V3, c0: f64) -> Toy {
        Toy {
            target: rotation_from_rotvec(rv),
            c0,
            best: 10.0,
            gap_rel: 0.01,
            gap_abs: 0.0,
            untested_below: 0,
        }
    }

    fn assert_brackets_within_the_gap(out: &LoopOutcome, toy: &Toy) {
        assert_eq!(out.status, Status::Optimal);
        let c0 = toy.c0;
        assert!(
            out.lower <= c0 + 1e-15 && c0 <= toy.best,
            "{} {} {}",
            out.lower,
            c0,
            toy.best
        );
        assert!(toy.best - out.lower <= 0.01 * toy.best + 1e-15);
    }

    #[test]
    fn the_loop_brackets_a_known_optimum_within_the_gap() {
        for (k, rv) in [[0.3, -0.2, 0.1], [2.9, 0.4, -0.5], [0.0, 0.0, 0.0]]
            .into_iter()
            .enumerate()
        {
            let c0 = 0.05 * (k + 1) as f64;
            let mut toy = toy_at(rv, c0);
            let out = search(&mut toy, &settings(), Instant::now());
            assert_brackets_within_the_gap(&out, &toy);
            assert!(out.survivors.is_empty() && out.cubes_tested > 0);
        }
    }

    #[test]
    fn batches_split_untested_keep_the_optimum() {
        // Depths 0 and 2 split untested, depth 1 tested in batches of 100: same bracket of the optimum.
        let mut toy = Toy {
            untested_below: 3,
            ..toy_at([0.4, 0.1, -0.3], 0.07)
        };
        let out = search(&mut toy, &settings(), Instant::now());
        assert_brackets_within_the_gap(&out, &toy);
        let (p0, p2) = (&out.phases[0], &out.phases[2]);
        assert!(p0.tested == 0 && p0.split_untested == 64 && p2.tested == 0 && p2.split_untested > 0);
        assert!(out.phases[1].tested > 100);
    }

    #[test]
    fn limits_keep_the_bounds_valid() {
        let mut toy = Toy {
            target: rotation_from_rotvec([1.0, 0.5, 0.2]),
            c0: 0.1,
            best: 10.0,
            gap_rel: 1e-9,
            gap_abs: 0.0,
            untested_below: 0,
        };
        let s = LoopSettings {
            max_cubes: 500,
            gap_rel: 1e-9,
            ..settings()
        };
        let out = search(&mut toy, &s, Instant::now());
        assert_eq!(out.status, Status::CubeLimit);
        assert!(out.lower <= 0.1 + 1e-15 && out.lower_from_bounding_pass && !out.survivors.is_empty());
        // a resolution limit: cubes set aside at the smallest size are survivors, the status says so
        let mut toy = Toy {
            target: identity(),
            c0: 0.1,
            best: 10.0,
            gap_rel: 0.0,
            gap_abs: 1e-15,
            untested_below: 0,
        };
        let s = LoopSettings {
            min_half_side: 0.05,
            gap_rel: 0.0,
            gap_abs: 1e-15,
            ..settings()
        };
        let out = search(&mut toy, &s, Instant::now());
        assert_eq!(out.status, Status::ResolutionLimit);
        assert!(out.lower <= 0.1 + 1e-15);
        assert!(out.survivors.iter().all(|&(_, h)| h >= 0.05));
    }

    #[test]
    fn a_nan_upper_bound_prunes_nothing_and_proves_nothing() {
        let mut toy = Toy {
            target: identity(),
            c0: 0.1,
            best: f64::NAN,
            gap_rel: 0.01,
            gap_abs: 0.0,
            untested_below: 0,
        };
        let out = search(&mut toy, &settings(), Instant::now());
        assert_eq!(out.status, Status::NumericalError);
        assert_eq!(out.lower, 0.0);
        assert_eq!(out.cubes_tested, 0);
    }
}
