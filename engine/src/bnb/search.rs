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

use crate::bnb::queue::{bounding_pass, phase_mut, Batch, CubeQueue};
use crate::bnb::{PhaseStats, Status};
use crate::geometry::V3;
use rayon::prelude::*;
use std::time::Instant;

/// What one cube test decided.
#[derive(Clone, Debug)]
pub enum Verdict<C> {
    /// Proven: no rotation in the cube reaches the level. `used`: constraints the test examined.
    Pruned { used: usize },
    /// The relaxation is satisfiable; a candidate for the upper bound read off it, if any.
    Kept { candidate: Option<C>, used: usize },
    /// Not decided (numerical trouble): the cube is kept.
    Undecided { used: usize },
}

/// A problem the loop can search: a cube test and an upper bound that improves from candidates.
pub trait CubeProblem: Sync {
    /// Per-thread working memory of the cube test.
    type Scratch: Send;
    /// What a kept cube proposes for the upper bound (a pose, a rotation, ...).
    type Candidate: Send;

    fn scratch(&self) -> Self::Scratch;
    /// The current upper bound (the exact cost of the best pose found), radians.
    fn upper(&self) -> f64;
    /// Test the cube (angle-axis centre, half-side) at level `eps` (radians).
    fn test(&self, centre: V3, half: f64, eps: f64, scratch: &mut Self::Scratch) -> Verdict<Self::Candidate>;
    /// After each batch: improve the upper bound from the kept cubes' candidates (and their centres, at this
    /// half-side). Returns whether it improved. Called on the loop's thread; may run its own parallel work.
    fn improve_upper(&mut self, candidates: Vec<Self::Candidate>, survivors: &[V3], half: f64) -> bool;
    /// For the bounding pass: is the cube proven unable to reach `level`?
    fn prunes(&self, centre: V3, half: f64, level: f64) -> bool;
}

/// The loop's settings (units: radians, seconds).
#[derive(Clone, Copy, Debug)]
pub struct LoopSettings {
    pub gap_rel: f64,
    pub gap_abs: f64,
    /// Wall-clock limit of the loop, measured from the `start` given to [`search`].
    pub time_limit_s: f64,
    /// Budget of the bounding pass that follows when cubes are left (seconds).
    pub bounding_pass_s: f64,
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first (bounded memory).
    pub max_alive: usize,
    pub batch_size: usize,
    pub initial_divisions: usize,
    /// Cubes whose children would be smaller are set aside, not split (status RESOLUTION_LIMIT).
    pub min_half_side: f64,
}

/// How the loop ended. The pose is the problem's (its best at `upper`).
#[derive(Clone, Debug)]
pub struct LoopOutcome {
    pub status: Status,
    /// Certified lower bound, radians (≤ the problem's upper bound; 0 when nothing is proven).
    pub lower: f64,
    pub lower_from_bounding_pass: bool,
    pub phases: Vec<PhaseStats>,
    /// Cubes not excluded at the end: (angle-axis centre, half-side).
    pub survivors: Vec<(V3, f64)>,
    pub cubes_tested: u64,
    pub upper_improvements: u32,
    pub undecided: u64,
    /// Constraints examined by the cube tests, summed.
    pub constraints_examined: u64,
}

/// The level of a batch: ε = UB − max(gap_abs, gap_rel·UB).
pub fn gap_level(ub: f64, gap_rel: f64, gap_abs: f64) -> f64 {
    ub - gap_abs.max(gap_rel * ub)
}

/// Run the branch-and-bound on `problem` from the whole π-ball.
pub fn search<P: CubeProblem>(problem: &mut P, s: &LoopSettings, start: Instant) -> LoopOutcome {
    let mut queue = CubeQueue::new(s.initial_divisions, s.min_half_side);
    let mut phases: Vec<PhaseStats> = vec![];
    let mut status = Status::Unsolved;
    let (mut cubes_tested, mut undecided, mut examined) = (0u64, 0u64, 0u64);
    let mut upper_improvements = 0u32;
    let mut eps_min_used = f64::INFINITY;
    loop {
        if queue.alive() == 0 {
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
        } = match queue.next_batch(s.max_alive, s.batch_size) {
            Some(b) => b,
            None => break,
        };
        let ub = problem.upper();
        if ub.is_nan() {
            // Nothing can be pruned at a NaN level and nothing is certified.
            status = Status::NumericalError;
            break;
        }
        let eps = gap_level(ub, s.gap_rel, s.gap_abs);
        if eps <= 0.0 {
            // UB is within the gap of 0 and no pose has a negative error: LB = 0 closes the gap.
            eps_min_used = 0.0;
            queue.clear();
            continue;
        }
        eps_min_used = eps_min_used.min(eps);
        let t0 = Instant::now();
        let limit = s.time_limit_s;
        let shared: &P = problem;
        let results: Vec<Option<Verdict<P::Candidate>>> = batch
            .par_iter()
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
            .collect();
        let ph = phase_mut(&mut phases, depth, queue.half0);
        let mut survivors: Vec<V3> = vec![];
        let mut candidates: Vec<P::Candidate> = vec![];
        for (c, verdict) in batch.iter().zip(results) {
            let Some(verdict) = verdict else {
                queue.put_back(depth, [*c]);
                continue;
            };
            cubes_tested += 1;
            ph.tested += 1;
            match verdict {
                Verdict::Pruned { used } => {
                    ph.pruned_lp += 1;
                    ph.examined_pruned += used as u64;
                    examined += used as u64;
                }
                Verdict::Kept { candidate, used } => {
                    ph.survived += 1;
                    ph.examined_feasible += used as u64;
                    examined += used as u64;
                    survivors.push(*c);
                    candidates.extend(candidate);
                }
                Verdict::Undecided { used } => {
                    ph.survived += 1;
                    ph.examined_feasible += used as u64;
                    examined += used as u64;
                    undecided += 1;
                    survivors.push(*c);
                }
            }
        }
        ph.seconds += t0.elapsed().as_secs_f64();
        if !candidates.is_empty() && problem.improve_upper(candidates, &survivors, half) {
            upper_improvements += 1;
        }
        queue.subdivide(depth, &survivors);
    }

    let (survivors, any_unresolved) = queue.into_survivors();
    let status = status.finish(any_unresolved);
    let ub = problem.upper();
    if !eps_min_used.is_finite() {
        eps_min_used = gap_level(ub, s.gap_rel, s.gap_abs);
    }
    let mut lower = if status == Status::NumericalError {
        0.0
    } else {
        eps_min_used.min(ub)
    };
    let mut lower_from_bounding_pass = false;
    if !survivors.is_empty() && status != Status::NumericalError {
        let shared: &P = problem;
        lower = bounding_pass(&survivors, lower, s.bounding_pass_s, |c, h, level| {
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
        upper_improvements,
        undecided,
        constraints_examined: examined,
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
    }
    impl Toy {
        fn cost(&self, r: V3) -> f64 {
            self.c0 + rotation_distance(&rotation_from_rotvec(r), &self.target)
        }
    }
    impl CubeProblem for Toy {
        type Scratch = ();
        type Candidate = V3;
        fn scratch(&self) {}
        fn upper(&self) -> f64 {
            self.best
        }
        fn test(&self, c: V3, half: f64, eps: f64, _: &mut ()) -> Verdict<V3> {
            if self.prunes(c, half, eps) {
                Verdict::Pruned { used: 1 }
            } else {
                Verdict::Kept {
                    candidate: Some(c),
                    used: 1,
                }
            }
        }
        fn improve_upper(&mut self, cands: Vec<V3>, _: &[V3], _: f64) -> bool {
            let best = cands.iter().map(|&c| self.cost(c)).fold(f64::INFINITY, f64::min);
            let improved = best < self.best;
            self.best = self.best.min(best);
            improved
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
            bounding_pass_s: 1.0,
            max_cubes: u64::MAX,
            max_alive: 1_000_000,
            batch_size: 4096,
            initial_divisions: 4,
            min_half_side: 1e-12,
        }
    }

    #[test]
    fn the_loop_brackets_a_known_optimum_within_the_gap() {
        for (k, rv) in [[0.3, -0.2, 0.1], [2.9, 0.4, -0.5], [0.0, 0.0, 0.0]]
            .into_iter()
            .enumerate()
        {
            let c0 = 0.05 * (k + 1) as f64;
            let mut toy = Toy {
                target: rotation_from_rotvec(rv),
                c0,
                best: 10.0,
            };
            let out = search(&mut toy, &settings(), Instant::now());
            assert_eq!(out.status, Status::Optimal);
            assert!(
                out.lower <= c0 + 1e-15 && c0 <= toy.best,
                "{} {} {}",
                out.lower,
                c0,
                toy.best
            );
            assert!(toy.best - out.lower <= 0.01 * toy.best + 1e-15);
            assert!(out.survivors.is_empty() && out.cubes_tested > 0);
        }
    }

    #[test]
    fn limits_keep_the_bounds_valid() {
        let mut toy = Toy {
            target: rotation_from_rotvec([1.0, 0.5, 0.2]),
            c0: 0.1,
            best: 10.0,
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
        };
        let out = search(&mut toy, &settings(), Instant::now());
        assert_eq!(out.status, Status::NumericalError);
        assert_eq!(out.lower, 0.0);
        assert_eq!(out.cubes_tested, 0);
    }
}
