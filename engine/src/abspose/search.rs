//! The camera-pose certification (docs/method.md §9): its result `PoseResult`, the problem `PoseSearch` on the
//! shared branch-and-bound loop `bnb::search` (the SOCP cube test, upper bounds from the poses read off the
//! relaxations), and the entry point `certify_pose` (initial estimate, then the search).

use crate::abspose::cube_test::{cube_test, CubeOutcome};
use crate::abspose::data::{cost, exact_errors, PoseData};
use crate::abspose::fixed_rotation::fixed_rotation_optimum;
use crate::abspose::initial::dlt;
use crate::abspose::options::{BoundOrder, PoseOptions};
use crate::abspose::refine::refine;
use crate::abspose::settings::{CameraPoseSettings, SettingsError};
use crate::bnb::search::{
    gap_level, search, BatchReport, Control, CubeProblem, CubeQueue, LoopSettings, PruneKind, Tested, Verdict,
};
use crate::bnb::{cmp_f64, SearchSummary, Status};
use crate::geometry::*;
use rayon::prelude::*;
use std::time::Instant;

/// What [`certify_pose`] returns.
#[derive(Clone, Debug)]
pub struct PoseResult {
    /// Rotation (cam_from_world) of the best pose found.
    pub r: M3,
    /// Camera centre of the best pose found, in the normalised world frame of the data (`data::normalise`).
    pub c: V3,
    /// Bounds (of the cost of (r, c), radians), status, errors and work: as for the relative pose.
    pub summary: SearchSummary,
    /// Cube tests that ended undecided (solver trouble; those cubes were kept).
    pub undecided: u64,
    /// Constraints in the SOCPs of the cube tests, summed.
    pub socp_constraints: u64,
}

/// Observation indices sorted by decreasing error (the hardest first).
fn hardest_first(errs: &[f64]) -> Vec<u32> {
    let mut o: Vec<u32> = (0..errs.len() as u32).collect();
    o.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
    o
}

/// Certify the camera pose of `d` under `settings` (checked first) from the candidate poses `initial` (cam_from_world
/// rotation, centre in `d`'s normalised world frame): the entry point.
pub fn certify_camera_pose(
    d: &PoseData,
    initial: &[(M3, V3)],
    settings: &CameraPoseSettings,
) -> Result<PoseResult, SettingsError> {
    settings.validate()?;
    Ok(certify_pose(d, initial, &settings.pose_options()))
}

/// Certify the camera pose of already normalised data (`data::normalise`). `initial`: (R cam_from_world, C) guesses
/// with C in the same normalised frame.
pub fn certify_pose(d: &PoseData, initial: &[(M3, V3)], opts: &PoseOptions) -> PoseResult {
    let start = Instant::now();
    // Initial estimate: every guess (and the DLT) refined locally; the best exact cost is the first UB.
    let mut guesses: Vec<(M3, V3)> = initial.to_vec();
    if let Some(g) = dlt(d) {
        guesses.push(g);
    }
    if guesses.is_empty() {
        guesses.push((identity(), [0.0, 0.0, -3.0]));
    }
    let mut scored_guesses: Vec<(f64, (M3, V3))> = guesses.into_iter().map(|g| (cost(d, &g.0, g.1), g)).collect();
    scored_guesses.sort_by(|a, b| a.0.total_cmp(&b.0));
    let guesses: Vec<(M3, V3)> = scored_guesses.into_iter().take(3).map(|(_, g)| g).collect();
    let mut best: Option<(M3, V3, f64)> = None;
    for (r, c) in &guesses {
        let o = hardest_first(&exact_errors(d, r, *c));
        let (r2, c2, e2) = refine(d, r, *c, &o);
        if best.as_ref().is_none_or(|b| e2 < b.2) {
            best = Some((r2, c2, e2));
        }
    }
    let (best_r, best_c, ub) = best.unwrap();
    let initial_upper = ub;
    let initial_seconds = start.elapsed().as_secs_f64();
    let order = hardest_first(&exact_errors(d, &best_r, best_c));
    let mut problem = PoseSearch {
        d,
        bound: opts.bound,
        k0: opts.initial_constraints.max(1),
        order,
        best_r,
        best_c,
        ub,
        gap_rel: opts.gap_rel,
        gap_abs: opts.gap_abs,
        bounding_pass_s: (0.1 * opts.time_limit_s).max(0.5),
        upper_improvements: 0,
    };
    let settings = LoopSettings {
        gap_rel: opts.gap_rel,
        gap_abs: opts.gap_abs,
        time_limit_s: opts.time_limit_s,
        max_cubes: opts.max_cubes,
        max_alive: opts.max_alive,
        batch_size: opts.batch_size,
        min_len: 1,
        initial_divisions: opts.initial_divisions,
        min_half_side: opts.min_half_side,
    };
    let out = search(&mut problem, &settings, start);
    let (best_r, best_c) = (problem.best_r, problem.best_c);
    let (undecided, socp_constraints) = (out.undecided, out.constraints_examined);
    let summary = SearchSummary::new(
        out,
        exact_errors(d, &best_r, best_c),
        (initial_upper, initial_seconds),
        problem.upper_improvements,
        start,
    );
    PoseResult {
        r: best_r,
        c: best_c,
        summary,
        undecided,
        socp_constraints,
    }
}

/// The camera-pose problem for the shared branch-and-bound loop: the SOCP cube test, and an upper bound from the
/// poses read off the relaxations (the best few refined locally).
struct PoseSearch<'a> {
    d: &'a PoseData,
    bound: BoundOrder,
    /// Constraints in the first SOCP of a cube test.
    k0: usize,
    /// Hardest-first order of the points at the best pose.
    order: Vec<u32>,
    /// The best pose so far (R cam_from_world, C normalised) and its exact cost (the upper bound, radians).
    best_r: M3,
    best_c: V3,
    ub: f64,
    /// The gap of `PoseOptions`, which sets each batch's level.
    gap_rel: f64,
    gap_abs: f64,
    /// Seconds of the bounding pass.
    bounding_pass_s: f64,
    /// Batches in which the upper bound improved.
    upper_improvements: u32,
}

impl CubeProblem for PoseSearch<'_> {
    type Scratch = ();
    type Kept = Option<(M3, V3)>;

    fn scratch(&self) {}

    fn upper(&self) -> f64 {
        self.ub
    }

    fn level(&self) -> Option<f64> {
        let eps = gap_level(self.ub, self.gap_rel, self.gap_abs);
        (eps > 0.0).then_some(eps)
    }

    fn test(&self, c: V3, half: f64, eps: f64, _: &mut ()) -> Tested<Option<(M3, V3)>> {
        let (verdict, used) = match cube_test(self.d, c, half, eps, self.bound, &self.order, self.k0) {
            CubeOutcome::Pruned { used } => (
                Verdict::Pruned {
                    kind: PruneKind::Lp,
                    killer: None,
                },
                used,
            ),
            CubeOutcome::Feasible { candidate, used } => (Verdict::Kept(candidate), used),
            CubeOutcome::Undecided { used } => (Verdict::Undecided, used),
        };
        Tested { verdict, used, work: 0 }
    }

    fn after_batch(&mut self, report: BatchReport<Option<(M3, V3)>>, queue: &mut CubeQueue) -> Control {
        let mut survivors: Vec<V3> = report.kept.iter().map(|(c, _)| *c).collect();
        survivors.extend(report.undecided.iter().copied());
        let candidates: Vec<(M3, V3)> = report.kept.into_iter().filter_map(|(_, k)| k).collect();
        if !candidates.is_empty() && self.improve_upper(candidates) {
            self.upper_improvements += 1;
        }
        queue.subdivide(report.depth, &survivors);
        Control::Continue
    }

    fn bounding_budget(&self, _: Status) -> f64 {
        self.bounding_pass_s
    }

    fn prunes(&self, c: V3, half: f64, level: f64) -> bool {
        matches!(
            cube_test(self.d, c, half, level, self.bound, &self.order, self.k0),
            CubeOutcome::Pruned { .. }
        )
    }
}

impl PoseSearch<'_> {
    /// Exact costs of the poses read off the relaxations; the best few are refined locally. Whether the UB improved.
    fn improve_upper(&mut self, candidates: Vec<(M3, V3)>) -> bool {
        let d = self.d;
        let mut scored: Vec<(f64, usize)> = candidates
            .par_iter()
            .enumerate()
            .map(|(k, (r, c))| (cost(d, r, *c), k))
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        // The best centre for each picked rotation first (cheap); the rotation steps only where that already beats
        // the UB (measured: same cube counts as refining every pick, at a fraction of the time).
        let ub = self.ub;
        let picks: Vec<usize> = scored.iter().take(4).filter(|s| s.0 < ub * 1.5).map(|s| s.1).collect();
        let ord = &self.order;
        let refined: Vec<(M3, V3, f64)> = picks
            .par_iter()
            .filter_map(|&k| {
                let (r, c) = &candidates[k];
                let (e, c2) = fixed_rotation_optimum(d, r, *c, ord, 1e-6);
                (e < ub).then(|| refine(d, r, c2, ord))
            })
            .collect();
        let mut improved = false;
        for (r, c, e) in refined {
            if e < self.ub {
                self.ub = e;
                self.best_r = r;
                self.best_c = c;
                improved = true;
            }
        }
        if improved {
            self.order = hardest_first(&exact_errors(d, &self.best_r, self.best_c));
        }
        improved
    }
}
