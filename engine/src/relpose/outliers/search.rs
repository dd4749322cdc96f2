//! The outlier search (docs/method.md §10.2) on the shared loop `bnb::search`: the cost of a pose is the number of
//! correspondences whose exact error exceeds τ; the loop's "upper bound" is the best pose's count of outliers k̂ (a
//! real pose, its errors recomputed exactly), its level k̂ − ½, and a cube is pruned at a level when the K-outlier
//! test finds more disjoint infeasible sets than the level (then every pose of the cube has more outliers than the
//! level, hence at least k̂: it cannot improve on the best pose). The loop's lower bound (smallest level used, or the
//! bounding pass over the live cubes) is a level λ every pose exceeds: every pose has ≥ ⌊λ⌋ + 1 outliers (λ > 0).

use super::start::{at_rotation, polish, score, start, Pose};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::search::{
    search, BatchReport, Control, CubeProblem, CubeQueue, LoopSettings, PruneKind, Tested, Verdict,
};
use crate::bnb::{PhaseStats, Status};
use crate::geometry::*;
use crate::relpose::cube_test::{Data, Scratch};
use crate::relpose::outliers::k_test::{k_test, KOrder, KOutcome, KScratch};
use crate::relpose::search::{coupled_half_limit, SearchOptions};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// The outlier search's options (radians, seconds).
#[derive(Clone, Debug)]
pub struct OutlierOptions {
    /// τ (radians): a correspondence fits a pose when its exact error is ≤ τ.
    pub tau: f64,
    /// K: only poses violating at most K correspondences are of interest (None: any number); a search that proves
    /// none exists ends INCONSISTENT.
    pub max_outliers: Option<usize>,
    /// Wall-clock limit of the search (seconds); the bounding pass has the last 10 %.
    pub time_limit_s: f64,
    /// Budget of cube tests.
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first.
    pub max_alive: usize,
    /// Cubes per batch.
    pub batch_size: usize,
    /// Cubes whose children would be smaller are set aside (status RESOLUTION_LIMIT), radians.
    pub min_half_side: f64,
    /// Initial cubes per axis.
    pub initial_divisions: usize,
    /// Random 8-point samples scored for the start (deterministic).
    pub ransac_samples: usize,
    /// Kept cubes per batch whose centre rotation is scored as an upper-bound candidate.
    pub candidates_per_batch: usize,
}

impl Default for OutlierOptions {
    fn default() -> Self {
        OutlierOptions {
            tau: 5e-3,
            max_outliers: None,
            time_limit_s: 30.0,
            max_cubes: crate::bnb::UNLIMITED,
            max_alive: 4_000_000,
            batch_size: 4096,
            min_half_side: 1e-9,
            initial_divisions: 4,
            ransac_samples: 64,
            candidates_per_batch: 16,
        }
    }
}

/// What the outlier search returns. Frames: camera 2 has rotation `r` (cam2_from_cam1) and centre `t` (unit,
/// camera-1 frame); the translation of cam2_from_cam1 is −r·t.
#[derive(Clone, Debug)]
pub struct OutlierResult {
    /// Camera-2 rotation of the pose that fits `kept`.
    pub r: M3,
    /// Its unit centre (camera-1 frame).
    pub t: V3,
    /// Exact errors (radians) of every correspondence at (r, t).
    pub errors: Vec<f64>,
    /// The correspondences with exact error ≤ τ at (r, t), ascending.
    pub kept: Vec<usize>,
    /// The others (error > τ or not a number), ascending.
    pub removed: Vec<usize>,
    /// Proven: no pose fits more than this many correspondences within τ (= kept.len() when the search is
    /// complete).
    pub max_count_bound: usize,
    /// OPTIMAL (kept.len() = max_count_bound), INCONSISTENT (max_outliers given and no pose fits all but that many),
    /// or the limit that ended the search (the bound still holds).
    pub status: Status,
    /// The bound comes from the bounding pass over live cubes (a search ended by a limit).
    pub bound_from_bounding_pass: bool,
    /// Cube tests of the search proper.
    pub cubes_tested: u64,
    /// Per-depth counts.
    pub phases: Vec<PhaseStats>,
    /// Count of the start (before the search), and seconds of the start and of the whole search.
    pub initial_count: usize,
    /// Seconds of the start.
    pub initial_seconds: f64,
    /// Seconds of the whole search (start included).
    pub seconds: f64,
    /// Live cubes at the end (angle-axis centre, half-side).
    pub survivors: Vec<(V3, f64)>,
}

/// The search problem.
struct OutlierSearch<'a> {
    data: &'a Data,
    oo: &'a OutlierOptions,
    best: Pose,
    order: KOrder,
    start: Instant,
    /// The sets proven for the kept cubes of each depth (key: the cube's lattice index), inherited by their
    /// children (`k_test`'s `inherit`); depths no live cube can still inherit from are dropped.
    proven_sets: Vec<HashMap<[i64; 3], Sets>>,
    half0: f64,
    /// Half-sides up to which the coupled test may prove a cube's last set (the staged search's limit at τ).
    coupled_max_half: f64,
}

/// Disjoint sets of correspondences proven infeasible for a cube (shared by its eight children).
type Sets = Arc<Vec<Vec<u32>>>;

/// The cube's index on the queue's lattice: a cube of half-side h has its centre at −π + (2i + 1)h on each axis.
fn lattice_index(c: V3, half: f64) -> [i64; 3] {
    let f = |x: f64| (((x + std::f64::consts::PI) / half - 1.0) / 2.0).round() as i64;
    [f(c[0]), f(c[1]), f(c[2])]
}

/// Kept cubes whose sets are kept for their children, at most (over all depths).
const MAX_INHERITED: usize = 400_000;

/// Half-side (radians) up to which the K-outlier test branches (efficiency only; docs/method.md §10.1).
const BRANCH_MAX_HALF: f64 = 1e-2;

/// Leading likely inliers of each restart of the K-outlier test (efficiency only).
const LEAD: usize = 16;

impl OutlierSearch<'_> {
    /// k̂: the best pose's outliers, capped at K + 1 when `max_outliers` = K (poses with more are not wanted).
    fn outliers(&self) -> usize {
        let k = self.data.v.len() - self.best.count;
        match self.oo.max_outliers {
            Some(cap) => k.min(cap.saturating_add(1)),
            None => k,
        }
    }
    fn test_cube(&self, c: V3, half: f64, level: f64, s: &mut KScratch) -> (bool, KOutcome) {
        // Pruned at level λ when more than λ disjoint sets are found: need = ⌊λ⌋ + 1.
        let need = level.floor() as usize + 1;
        let bound = CubeRotationBound::new(c, half, true);
        // The parent's sets, when it was kept: the parent is the cube of the lattice one depth up whose index is
        // this one's halved (its children's indices are 2i and 2i + 1). A cube not found there (an ancestor tested by
        // the bounding pass, a start cube) starts afresh.
        let depth = (self.half0 / half).log2().round() as usize;
        let inherited = if depth >= 1 && depth - 1 < self.proven_sets.len() {
            let k = lattice_index(c, half);
            let parent = [k[0] >> 1, k[1] >> 1, k[2] >> 1];
            // Soundness rests on the parent containing this cube: checked, not assumed (a cube off the lattice, were
            // there one, starts afresh).
            let ph = 2.0 * half;
            let pc = parent.map(|i| -std::f64::consts::PI + (2 * i + 1) as f64 * ph);
            let inside = (0..3).all(|a| (c[a] - pc[a]).abs() + half <= ph * (1.0 + 1e-12));
            if inside {
                self.proven_sets[depth - 1].get(&parent).cloned()
            } else {
                None
            }
        } else {
            None
        };
        let empty: Vec<Vec<u32>> = vec![];
        let inherit: &[Vec<u32>] = inherited.as_deref().map_or(&empty[..], |v| &v[..]);
        let o = k_test(
            self.data,
            &rotation_from_rotvec(c),
            Some(&bound),
            self.oo.tau,
            &self.order,
            need,
            inherit,
            s,
        );
        (o.proven, o)
    }
}

/// What a kept cube reports: the sets found (its count bound is N − found), the LP epipole of the rest, the sets.
type Kept = (usize, Option<V3>, Sets);

impl CubeProblem for OutlierSearch<'_> {
    type Scratch = KScratch;
    type Kept = Kept;

    fn scratch(&self) -> KScratch {
        let mut s = KScratch::new(self.data.v.len());
        s.record = true;
        s.coupled_max_half = self.coupled_max_half;
        s.branch_max_half = BRANCH_MAX_HALF;
        s
    }
    fn upper(&self) -> f64 {
        self.outliers() as f64
    }
    fn level(&self) -> Option<f64> {
        let k = self.outliers();
        (k > 0).then_some(k as f64 - 0.5)
    }
    fn test(&self, c: V3, half: f64, eps: f64, s: &mut KScratch) -> Tested<Kept> {
        let (pruned, o) = self.test_cube(c, half, eps, s);
        let verdict = if pruned {
            Verdict::Pruned {
                kind: PruneKind::Lp,
                killer: None,
            }
        } else if o.undecided {
            Verdict::Undecided
        } else {
            Verdict::Kept((o.found, o.t, Arc::new(std::mem::take(&mut s.sets))))
        };
        Tested {
            verdict,
            used: self.data.v.len(),
            work: 0,
        }
    }
    fn after_batch(&mut self, report: BatchReport<Kept>, queue: &mut CubeQueue) -> Control {
        // Upper-bound candidates: the centre rotations of the kept cubes with the fewest sets found (the most
        // promising), each with its own LP epipole and with the greedy epipole of its exact rotation.
        let mut kept: Vec<&(V3, Kept)> = report.kept.iter().collect();
        kept.sort_by_key(|(_, (found, _, _))| *found);
        kept.truncate(self.oo.candidates_per_batch);
        let (data, tau, order) = (self.data, self.oo.tau, &self.order);
        let n = data.v.len();
        let cand = kept
            .par_iter()
            .map_init(
                || (KScratch::new(n), Scratch::new()),
                |(s, sc), (c, (_, t, _))| {
                    let r = rotation_from_rotvec(*c);
                    let a = t.map(|t| score(data, r, t, tau));
                    let b = at_rotation(data, r, tau, order, s, sc);
                    match (a, b) {
                        (Some(a), Some(b)) => Some(if b.count > a.count { b } else { a }),
                        (a, b) => a.or(b),
                    }
                },
            )
            .flatten()
            .max_by_key(|p| p.count);
        if let Some(p) = cand {
            if p.count > self.best.count {
                let p = polish(data, p, tau, &mut Scratch::new());

                self.order = KOrder::from_errors(&p.errors, tau, LEAD);
                self.best = p;
            }
        }
        while self.proven_sets.len() <= report.depth {
            self.proven_sets.push(HashMap::new());
        }
        // Bounded memory: in the deepest-first mode the shallow depths are never left behind, so the maps are capped
        // (inheritance is an efficiency device only: a cube without its parent's sets starts afresh).
        let stored: usize = self.proven_sets.iter().map(HashMap::len).sum();
        for (c, (_, _, sets)) in report.kept.iter().take(MAX_INHERITED.saturating_sub(stored)) {
            if !sets.is_empty() {
                self.proven_sets[report.depth].insert(lattice_index(*c, report.half), sets.clone());
            }
        }
        let mut split: Vec<V3> = report.kept.iter().map(|(c, _)| *c).collect();
        split.extend(report.undecided.iter().copied());
        queue.subdivide(report.depth, &split);
        // Cubes of depth d inherit from depth d − 1: below the shallowest live depth's parents nothing is read again.
        if let Some(d) = queue.shallowest() {
            for m in self.proven_sets.iter_mut().take(d.saturating_sub(1)) {
                m.clear();
            }
        }
        Control::Continue
    }
    fn bounding_budget(&self, _status: Status) -> f64 {
        let left = self.oo.time_limit_s - self.start.elapsed().as_secs_f64();
        left.max(0.05)
    }
    fn prunes(&self, c: V3, half: f64, level: f64) -> bool {
        let mut s = self.scratch();
        self.test_cube(c, half, level, &mut s).0
    }
}

/// The largest number of correspondences some pose fits within τ (docs/method.md §10): the start, then the
/// branch-and-bound; the result's pose is the best found, `max_count_bound` what is proven.
pub fn maximise_inliers(data: &Data, initial: &[M3], oo: &OutlierOptions) -> OutlierResult {
    let t0 = Instant::now();
    let n = data.v.len();
    let best = start(data, initial, oo);
    let initial_count = best.count;
    let initial_seconds = t0.elapsed().as_secs_f64();
    let order = KOrder::from_errors(&best.errors, oo.tau, LEAD);
    let mut problem = OutlierSearch {
        data,
        oo,
        best,
        order,
        start: t0,
        proven_sets: vec![],
        half0: std::f64::consts::PI / oo.initial_divisions.max(1) as f64,
        coupled_max_half: coupled_half_limit(&SearchOptions::default(), oo.tau),
    };
    let settings = LoopSettings {
        gap_rel: 0.0,
        // Only a fallback of the loop when no batch ran: the level k̂ − ½ (`level`).
        gap_abs: 0.5,
        time_limit_s: 0.9 * oo.time_limit_s,
        max_cubes: oo.max_cubes,
        max_alive: oo.max_alive,
        batch_size: oo.batch_size,
        min_len: 8,
        initial_divisions: oo.initial_divisions,
        min_half_side: oo.min_half_side,
    };
    let out = search(&mut problem, &settings, t0);
    let ub = problem.outliers();
    let best = problem.best;
    // The loop's lower bound λ is a level every pose exceeds (a level of a prune: cost > λ), or, clamped to the upper
    // bound û (λ = û), "no pose has fewer than û outliers". So every pose has at least ⌊λ⌋ + 1 outliers for
    // 0 < λ < û, at least û for λ ≥ û; λ = 0 proves nothing.
    let lam = out.lower;
    let min_outliers = if lam >= ub as f64 {
        ub
    } else if lam > 0.0 {
        (lam.floor() as usize + 1).min(n)
    } else {
        0
    };
    let mut max_count_bound = n - min_outliers;
    let over_cap = oo.max_outliers.is_some_and(|k| n - best.count > k);
    let status = if max_count_bound < best.count {
        // A real pose beats the proven bound: something in the proof is wrong; certify nothing.
        max_count_bound = n;
        Status::NumericalError
    } else {
        match out.status {
            Status::Optimal if over_cap => Status::Inconsistent,
            Status::Optimal if max_count_bound == best.count => Status::Optimal,
            Status::Optimal => Status::NumericalError,
            s => s,
        }
    };
    let kept: Vec<usize> = (0..n).filter(|&i| best.errors[i] <= oo.tau).collect();
    let removed: Vec<usize> = (0..n).filter(|&i| !(best.errors[i] <= oo.tau)).collect();
    OutlierResult {
        r: best.r,
        t: best.t,
        errors: best.errors,
        kept,
        removed,
        max_count_bound,
        status,
        bound_from_bounding_pass: out.lower_from_bounding_pass,
        cubes_tested: out.cubes_tested,
        phases: out.phases,
        initial_count,
        initial_seconds,
        seconds: t0.elapsed().as_secs_f64(),
        survivors: out.survivors,
    }
}
