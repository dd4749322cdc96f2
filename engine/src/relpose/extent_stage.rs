//! The extent stage (docs/method.md §8.6): how far the certified region at level L reaches from the final pose,
//! bounded from above (the rotation cubes a test at L cannot prune, each with its rotation and translation
//! bounds) and from below (poses of exactly recomputed cost ≤ L, "achieved"), with the cubes split only where the
//! two still differ by more than the tolerance.
//!
//! A cube is *retired* (kept, not split) once both of its bounds are within the tolerance of what has been
//! achieved: whatever poses it holds, they cannot move the proven extent past the tolerance. Achieved distances
//! only grow, so a retired cube stays retired. The stage ends when every cube is pruned or retired (the extents
//! are then within the tolerance), when achieved poses reach both caps (the region is at least that large), or at
//! its budget (the proven bounds then count every cube still live).

use crate::bnb::queue::{lattice_index, parent_key, CubeQueue};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::search::CubeProblem;
use crate::geometry::*;
use crate::relpose::cube_test::{test, Outcome, PrunedBy, Scratch};
use crate::relpose::fixed_rotation::{exact_cost, exact_cost_within, reaching_epipole};
use crate::relpose::region::{self, CubeBounds, CubeTranslation, Extents, Witness};
use crate::relpose::region_cubes::{translation_bound, violated_first};
use crate::relpose::search::Stage;
use crate::relpose::staged::{StagedSearch, WorkerScratch};
use rayon::prelude::*;
use std::collections::HashMap;
use std::f64::consts::PI;
use std::time::Instant;

/// Relative tolerance of the extents: proven ≤ achieved + max(`EXTENT_REL_TOL` · achieved, absolute tolerance).
pub const EXTENT_REL_TOL: f64 = 0.10;
/// Absolute tolerance of the rotation extent (radians; 0.25°).
pub const ROTATION_ABS_TOL: f64 = 0.25 * PI / 180.0;
/// Absolute tolerance of the translation extent (radians; 1°).
pub const TRANSLATION_ABS_TOL: f64 = PI / 180.0;
/// Kept cubes probed for achieved poses per batch, at most (the exact fixed-rotation optimum costs ~30 cube tests).
const PROBES_PER_BATCH: usize = 48;
/// Rays pushed to the region's edge per batch, at most, and their bisection steps.
const RAYS_PER_BATCH: usize = 16;
const RAY_STEPS: usize = 10;
/// Cubes tested per batch.
const EXTENT_BATCH: usize = 4096;
/// Past its cube budget the stage goes on to at most this many times the budget while an extent is not bounded
/// (`ExtentOptions::max_cubes_unbounded`).
pub const UNBOUNDED_BUDGET_FACTOR: u64 = 4;
/// An extent proven below this (radians, 179°) is bounded; the tools print one at 179.99° or more as "not bounded".
const BOUNDED_BELOW: f64 = 179.0 * PI / 180.0;

/// Settings of the extent stage.
#[derive(Clone, Copy, Debug)]
pub struct ExtentOptions {
    /// Level L (radians): the region is every pose of L∞ error ≤ L.
    pub level: f64,
    /// Once a pose this far in rotation (radians) is achieved, the rotation extent is refined no further ("≥ cap").
    pub rotation_cap: f64,
    /// The same for the baseline direction (radians).
    pub translation_cap: f64,
    /// The stage's wall-clock budget (seconds).
    pub time_limit_s: f64,
    /// The stage's cube budget: cubes tested, after which it stops where both extents are bounded or capped.
    pub max_cubes: u64,
    /// The cubes it may go on to past `max_cubes` while an extent that is not capped is not bounded yet (≥ max_cubes).
    pub max_cubes_unbounded: u64,
}

/// Depths recorded in `ExtentResult::by_depth` (depth 0: half-side π/4; deeper cubes count at the last).
pub const EXTENT_TRACE_DEPTHS: usize = 40;

/// What the extent stage did at one depth (diagnostics: where its cubes go).
#[derive(Clone, Copy, Debug, Default)]
pub struct ExtentDepth {
    /// The depth's half-side (radians).
    pub half: f64,
    /// Cubes tested at the depth.
    pub tested: u64,
    /// Tested cubes of a batch whose half-side was within the coupled test's limit: each the LP kept got it.
    pub coupled_depth: u64,
    /// Pruned by the zeroth-order tests (strip, LP, lazy rounds, the violated-first retest of the search's test).
    pub pruned_zeroth: u64,
    /// Pruned by the coupled test.
    pub pruned_coupled: u64,
    /// Pruned by a violated-first retest of the translation tightening.
    pub pruned_tighten: u64,
    /// Kept cubes retired (both bounds within the tolerance).
    pub retired: u64,
    /// Kept cubes split (a bound past the tolerance).
    pub split: u64,
    /// Of the split cubes, those whose rotation bound alone was past the tolerance.
    pub split_rotation: u64,
    /// Of the split cubes, those whose translation bound alone was past the tolerance.
    pub split_translation: u64,
    /// Of the split cubes, those whose two bounds were past the tolerance.
    pub split_both: u64,
    /// Wall-clock seconds of the depth's batches (tests, tightening and probes).
    pub seconds: f64,
    /// Of those, the seconds spent probing for achieved poses.
    pub probe_seconds: f64,
}

/// What the extent stage proved and achieved, around the reference pose (the certificate's final pose).
#[derive(Clone, Copy, Debug)]
pub struct ExtentResult {
    /// Proven upper bounds (radians, ≤ π) on the rotation angle and the baseline-direction angle from the reference
    /// pose of any pose of error ≤ L.
    pub proven: Extents,
    /// The largest rotation angle (radians) from the reference pose of a pose found with exact cost ≤ L.
    pub rotation_achieved: f64,
    /// The pose that reaches `rotation_achieved` (its cost exactly recomputed).
    pub rotation_pose: Option<Witness>,
    /// The largest baseline-direction angle (radians) of such a pose.
    pub translation_achieved: f64,
    /// The pose that reaches `translation_achieved`.
    pub translation_pose: Option<Witness>,
    /// The achieved rotation reached its cap: the region is at least that large; its proven bound was not refined
    /// further.
    pub rotation_capped: bool,
    /// The same for the baseline direction.
    pub translation_capped: bool,
    /// Every cube pruned or retired, or both caps reached: each extent is within the tolerance or capped. False when
    /// the budget ended the stage first.
    pub complete: bool,
    /// Cubes the stage tested.
    pub cubes_tested: u64,
    /// The stage's wall-clock time, seconds.
    pub seconds: f64,
    /// Per depth: what the tested cubes became (diagnostics).
    pub by_depth: [ExtentDepth; EXTENT_TRACE_DEPTHS],
}

/// How a tested cube of the stage ended (diagnostics).
#[derive(Clone, Copy)]
enum Fate {
    Zeroth,
    Coupled,
    Tighten,
    Kept,
    /// Not tested: the stage's clock ended during the batch (the cube stays live).
    Untested,
}

/// A kept cube of the stage: its centre, its bounds, its coupled LP's point (a rotation vector) if any.
type KeptCube = (V3, CubeBounds, Option<V3>);

/// Rounds of the violated-first retest that tightens a cube's translation bound.
const TIGHTEN_ROUNDS: usize = 3;

/// What tightening a cube's translation bound gave: the cube pruned, or kept (perhaps with an achieved pose).
enum Tightened {
    Pruned,
    Kept(Option<Witness>),
}

/// The farthest poses of exact cost ≤ L found so far.
struct Achieved {
    level: f64,
    r_ref: M3,
    t_ref: V3,
    rotation: f64,
    rotation_pose: Option<Witness>,
    translation: f64,
    translation_pose: Option<Witness>,
}

impl Achieved {
    /// Count a pose whose cost was exactly recomputed (`w.cost`), if it is within the level.
    fn offer(&mut self, w: Witness) {
        if !(w.cost <= self.level) {
            return;
        }
        let dr = rotation_distance(&self.r_ref, &w.r);
        if dr > self.rotation {
            self.rotation = dr;
            self.rotation_pose = Some(w);
        }
        let dt = angle(normalize(w.t), self.t_ref);
        if dt > self.translation {
            self.translation = dt;
            self.translation_pose = Some(w);
        }
    }
}

/// achieved + max(relative · achieved, absolute): the largest proven bound the tolerance accepts.
fn tolerated(achieved: f64, abs: f64) -> f64 {
    achieved + (EXTENT_REL_TOL * achieved).max(abs)
}

/// A witness recomputed exactly (never trusted from elsewhere).
fn rescored(data: &crate::relpose::cube_test::Data, r: &M3, t: V3) -> Witness {
    let t = normalize(t);
    Witness {
        r: *r,
        t,
        cost: exact_cost(data, r, t),
    }
}

/// The pose (r, an epipole with which r reaches `level`) when its exactly recomputed cost is ≤ `level` (one LP test per
/// active-set round: the stage asks this of hundreds of rotations a batch, and any epipole of the region will do).
fn reaching_pose(
    data: &crate::relpose::cube_test::Data,
    r: &M3,
    level: f64,
    order: &[u32],
    s: &mut Scratch,
) -> Option<Witness> {
    let t = reaching_epipole(data, r, level, order, s)?;
    let w = rescored(data, r, t);
    (w.cost <= level).then_some(w)
}

/// The farthest centre of cost ≤ `level` on the great-circle arc from `tc` (a centre of cost ≤ `level` at rotation r)
/// towards `toward`: the centres with which r reaches the level form a convex cone (an intersection of the hulls of
/// Lemma 1), so the arc's feasible part is an arc from tc, whose far end bisection on exactly scored points finds.
fn farthest_along_arc(
    data: &crate::relpose::cube_test::Data,
    r: &M3,
    tc: V3,
    toward: V3,
    level: f64,
) -> Option<Witness> {
    let (tc, toward) = (normalize(tc), normalize(toward));
    let span = angle(tc, toward);
    if !(span > 1e-9) || span >= PI - 1e-6 {
        return None;
    }
    let at = |f: f64| -> V3 {
        let (a, b) = (((1.0 - f) * span).sin(), (f * span).sin());
        normalize(add(scale(tc, a), scale(toward, b)))
    };
    let end = rescored(data, r, at(1.0));
    if end.cost <= level {
        return Some(end);
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if exact_cost_within(data, r, at(mid), level) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo > 0.0).then(|| rescored(data, r, at(lo)))
}

/// What a live cube inherits (docs/method.md §8.6, Lemma 11): the translation bound of the cube it was split from.
struct Inheritance {
    /// The queue's depth-0 half-side.
    half0: f64,
    /// The bound of every cube split so far, by depth and lattice key.
    split: HashMap<(usize, [i64; 3]), f64>,
    /// Per depth d: the largest bound of a cube split at d (for a cube in no recorded cell).
    largest: Vec<Option<f64>>,
    /// Depths that held start cubes: a live cube there may be one of them, with no bound to inherit.
    start_depths: Vec<bool>,
}

impl Inheritance {
    fn new(queue: &CubeQueue) -> Self {
        let mut start_depths = vec![];
        for (_, h) in queue.live_cubes() {
            let d = depth_of(queue.half0, h);
            if start_depths.len() <= d {
                start_depths.resize(d + 1, false);
            }
            start_depths[d] = true;
        }
        Inheritance {
            half0: queue.half0,
            split: HashMap::new(),
            largest: vec![],
            start_depths,
        }
    }

    /// Record that the cube `c` of `depth` (half-side `half`), with translation bound `tb`, was split.
    fn record_split(&mut self, depth: usize, c: V3, half: f64, tb: f64) {
        if self.largest.len() <= depth {
            self.largest.resize(depth + 1, None);
        }
        self.largest[depth] = Some(self.largest[depth].map_or(tb, |a: f64| a.max(tb)));
        self.split.insert((depth, c.map(|x| lattice_index(x, half))), tb);
    }

    /// The translation bound a live cube (`c`, half-side `h`) inherits: its parent's (a cube inside a split cube's
    /// lattice cell is one of its children: the start cubes are disjoint, and a split cube is a start cube or lies
    /// in one); else the largest of its parent depth; π for a cube that may be a start cube.
    fn translation(&self, c: V3, h: f64) -> f64 {
        let d = depth_of(self.half0, h);
        if d == 0 {
            return PI;
        }
        if let Some(b) = parent_key(c, h).and_then(|k| self.split.get(&(d - 1, k))) {
            return *b;
        }
        if self.start_depths.get(d).copied().unwrap_or(false) {
            return PI;
        }
        self.largest.get(d - 1).copied().flatten().unwrap_or(PI)
    }

    /// How far the proven bounds reach: the retired cubes' bounds, and every cube of `live` (untested, or below
    /// the resolution limit) with its rotation geometry and its inherited translation bound.
    fn proven(&self, live: &[(V3, f64)], retired: Extents, r_ref: &M3) -> Extents {
        if live.is_empty() {
            return retired;
        }
        let translation = live
            .iter()
            .map(|&(c, h)| self.translation(c, h))
            .fold(0.0, crate::bnb::nan_max);
        retired.max(Extents {
            rotation: region::rotation_extent(r_ref, live),
            translation,
        })
    }
}

/// The depth of a cube of half-side `h` in a queue whose depth-0 half-side is `half0`.
fn depth_of(half0: f64, h: f64) -> usize {
    (half0 / h).log2().round().max(0.0) as usize
}

impl StagedSearch<'_> {
    /// The extent stage around the search's best pose (`best_r`, `best_t`) at `eo.level`, from `start_cubes` (every
    /// cube outside them pruned at a level ≥ `eo.level`) or the whole ball; `seeds` are poses already known to
    /// lie in the region (their costs are recomputed).
    pub(crate) fn bound_extents(
        &mut self,
        eo: &ExtentOptions,
        start_cubes: Option<Vec<(V3, f64)>>,
        seeds: &[Witness],
    ) -> ExtentResult {
        let t0 = Instant::now();
        let level = eo.level;
        let (data, opts) = (self.data, self.opts);
        let (r_ref, t_ref) = (self.best_r, normalize(self.best_t));
        // The region stage's tests: the cube's bounds are reported relative to the best pose.
        self.stage = Stage::Region;
        let mut queue = match start_cubes {
            Some(c) => CubeQueue::from_cubes(opts.initial_divisions, opts.min_half_side, &c),
            None => CubeQueue::new(opts.initial_divisions, opts.min_half_side),
        };
        let mut ach = Achieved {
            level,
            r_ref,
            t_ref,
            rotation: 0.0,
            rotation_pose: None,
            translation: 0.0,
            translation_pose: None,
        };
        ach.offer(rescored(data, &r_ref, t_ref));
        for w in seeds {
            ach.offer(rescored(data, &w.r, w.t));
        }
        let mut retired = Extents {
            rotation: 0.0,
            translation: 0.0,
        };
        let mut tested = 0u64;
        let mut complete = true;
        let mut inheritance = Inheritance::new(&queue);
        let order = self.ordering.order.clone();
        let mut by_depth = [ExtentDepth::default(); EXTENT_TRACE_DEPTHS];
        while let Some(batch) = queue.next_batch(usize::MAX, EXTENT_BATCH) {
            let capped = (ach.rotation >= eo.rotation_cap, ach.translation >= eo.translation_cap);
            if capped.0 && capped.1 {
                queue.put_back(batch.depth, batch.cubes);
                break;
            }
            // The cube budget refines bounds that are bounded: past it the stage goes on, up to
            // `max_cubes_unbounded`, only while an extent that is not capped is not bounded yet (a coarse depth cut
            // off midway leaves far cubes untested, and each counts to its far side).
            let out_of_cubes = tested >= eo.max_cubes
                && (tested >= eo.max_cubes_unbounded || {
                    let mut live = queue.live_cubes();
                    live.extend(batch.cubes.iter().map(|&c| (c, batch.half)));
                    let p = inheritance.proven(&live, retired, &r_ref);
                    (capped.0 || p.rotation < BOUNDED_BELOW) && (capped.1 || p.translation < BOUNDED_BELOW)
                });
            if t0.elapsed().as_secs_f64() >= eo.time_limit_s || out_of_cubes {
                queue.put_back(batch.depth, batch.cubes);
                complete = false;
                break;
            }
            let (depth, half) = (batch.depth, batch.half);
            let batch_start = Instant::now();
            self.begin_batch(level, depth, half);
            // The coupled test at coarser depths than the search's: at L it prunes most of what the LP keeps there,
            // and a kept cube costs far more here (efficiency only).
            if !opts.paper && half <= opts.extent_coupled_max_half {
                self.batch.coupled_half = self.batch.coupled_half.max(opts.extent_coupled_max_half);
            }
            let this = &*self;
            // The targets before the batch (achieved distances only grow: a tighter bound asked for here is never
            // more than needed).
            let tol_t_before = tolerated(ach.translation, TRANSLATION_ABS_TOL);
            let t_capped = ach.translation >= eo.translation_cap;
            let tol_r_before = tolerated(ach.rotation, ROTATION_ABS_TOL);
            let r_capped = ach.rotation >= eo.rotation_cap;
            let coupled_on = half <= self.batch.coupled_half;
            let results: Vec<(Option<KeptCube>, Option<Witness>, Fate)> = batch
                .cubes
                .par_iter()
                .map_init(
                    || this.scratch(),
                    |ws, &c| {
                        // Past the clock the rest of the batch stays live, untested (a batch of large-N cubes takes
                        // seconds; the cube budget ends the stage at a batch boundary on every machine, the clock
                        // only on a slow one).
                        if t0.elapsed().as_secs_f64() >= eo.time_limit_s {
                            return (None, None, Fate::Untested);
                        }
                        let (o, _, _, cand, bounds) = this.test_cube(c, half, level, &mut ws.s, &mut ws.cs);
                        if let Outcome::Pruned { by, .. } = o {
                            let fate = match by {
                                PrunedBy::Coupled => Fate::Coupled,
                                _ => Fate::Zeroth,
                            };
                            return (None, None, fate);
                        }
                        // A kept cube without bounds counts as unbounded.
                        let mut b = bounds.unwrap_or_else(|| CubeBounds {
                            rotation: PI,
                            radius: CubeRotationBound::new(c, half, true).rotation_distance_bound(),
                            translation: CubeTranslation::Unbounded,
                            far_corner: None,
                        });
                        // A cube past the rotation tolerance is split whatever its translation bound, so its
                        // tightening cannot retire it: only the polygon (no retests), for the bound its children
                        // inherit should the budget end the stage before they are tested (sacre_coeur: skipping it
                        // left incomplete stages' baseline bounds 1.3–2.6× looser).
                        let rotation_far = !r_capped && b.rotation > tol_r_before;
                        let mut found = None;
                        if !t_capped && translation_bound(b.translation) > tol_t_before {
                            let rounds = if rotation_far { 0 } else { TIGHTEN_ROUNDS };
                            match this.tighten_translation(
                                c,
                                half,
                                level,
                                t_ref,
                                tol_t_before,
                                rounds,
                                &mut b,
                                ws,
                                &order,
                            ) {
                                Tightened::Pruned => return (None, None, Fate::Tighten),
                                Tightened::Kept(w) => found = w,
                            }
                        }
                        (Some((c, b, cand)), found, Fate::Kept)
                    },
                )
                .collect();
            let untested: Vec<V3> = batch
                .cubes
                .iter()
                .zip(&results)
                .filter(|(_, r)| matches!(r.2, Fate::Untested))
                .map(|(c, _)| *c)
                .collect();
            let n_tested = (batch.cubes.len() - untested.len()) as u64;
            queue.put_back(depth, untested);
            tested += n_tested;
            let rec = &mut by_depth[depth.min(EXTENT_TRACE_DEPTHS - 1)];
            rec.half = half;
            rec.tested += n_tested;
            if coupled_on {
                rec.coupled_depth += n_tested;
            }
            let mut kept: Vec<KeptCube> = Vec::with_capacity(results.len());
            for (k, w, fate) in results {
                match fate {
                    Fate::Zeroth => rec.pruned_zeroth += 1,
                    Fate::Coupled => rec.pruned_coupled += 1,
                    Fate::Tighten => rec.pruned_tighten += 1,
                    Fate::Kept | Fate::Untested => {}
                }
                kept.extend(k);
                if let Some(w) = w {
                    ach.offer(w);
                }
            }
            let probe_start = Instant::now();
            self.probe_achieved(&kept, &order, &mut ach, eo, capped);
            by_depth[depth.min(EXTENT_TRACE_DEPTHS - 1)].probe_seconds += probe_start.elapsed().as_secs_f64();
            let capped = (ach.rotation >= eo.rotation_cap, ach.translation >= eo.translation_cap);
            let (tol_r, tol_t) = (
                tolerated(ach.rotation, ROTATION_ABS_TOL),
                tolerated(ach.translation, TRANSLATION_ABS_TOL),
            );
            let mut split: Vec<V3> = vec![];
            let rec = &mut by_depth[depth.min(EXTENT_TRACE_DEPTHS - 1)];
            for (c, b, _) in &kept {
                let tb = translation_bound(b.translation);
                let (r_ok, t_ok) = (capped.0 || b.rotation <= tol_r, capped.1 || tb <= tol_t);
                if r_ok && t_ok {
                    rec.retired += 1;
                    retired = retired.max(Extents {
                        rotation: b.rotation,
                        translation: tb,
                    });
                } else {
                    rec.split += 1;
                    match (r_ok, t_ok) {
                        (false, true) => rec.split_rotation += 1,
                        (true, false) => rec.split_translation += 1,
                        _ => rec.split_both += 1,
                    }
                    split.push(*c);
                    inheritance.record_split(depth, *c, half, tb);
                }
            }
            queue.subdivide(depth, &split);
            by_depth[depth.min(EXTENT_TRACE_DEPTHS - 1)].seconds += batch_start.elapsed().as_secs_f64();
        }
        // Every cube still live (untested, or below the resolution limit) counts with its rotation geometry and the
        // translation bound inherited from the cube it was split from.
        let live = queue.live_cubes();
        let proven = inheritance.proven(&live, retired, &r_ref);
        let capped = (ach.rotation >= eo.rotation_cap, ach.translation >= eo.translation_cap);
        ExtentResult {
            proven: Extents {
                rotation: proven.rotation.min(PI),
                translation: proven.translation.min(PI),
            },
            rotation_achieved: ach.rotation,
            rotation_pose: ach.rotation_pose,
            translation_achieved: ach.translation,
            translation_pose: ach.translation_pose,
            rotation_capped: capped.0,
            translation_capped: capped.1,
            complete: complete && (live.is_empty() || (capped.0 && capped.1)),
            cubes_tested: tested,
            seconds: t0.elapsed().as_secs_f64(),
            by_depth,
        }
    }

    /// A kept cube's translation bound past the tolerance, tightened: from its system's proven polygon (the box's
    /// corners reach far past a long, thin, tilted system), then (up to `rounds` times), while still past it, from
    /// the cube test run again with the correspondences that the polygon's farthest point violates at the centre
    /// rotation first (the test uses a prefix of the order, which need not hold the ones that bound the centre
    /// there; any subset's system is a relaxation, so each bound holds and the smallest is kept). That test may
    /// prune the cube. A farthest point that violates nothing is an achieved pose (its cost recomputed).
    #[allow(clippy::too_many_arguments)]
    fn tighten_translation(
        &self,
        c: V3,
        half: f64,
        level: f64,
        t_ref: V3,
        tol_t: f64,
        rounds: usize,
        b: &mut CubeBounds,
        ws: &mut WorkerScratch,
        order: &[u32],
    ) -> Tightened {
        let data = self.data;
        let rbar = rotation_from_rotvec(c);
        let bound = CubeRotationBound::new(c, half, !self.opts.paper && self.opts.point_dependent);
        for round in 0..=rounds {
            if let Some((a, far)) = region::kept_cube_translation_polygon(&ws.s, t_ref, &mut ws.cs) {
                if a < translation_bound(b.translation) {
                    b.translation = CubeTranslation::Within(a);
                    b.far_corner = Some(far);
                }
            }
            if round == rounds || translation_bound(b.translation) <= tol_t {
                break;
            }
            let Some(far) = b.far_corner else { break };
            let Some(first) = violated_first(data, &rbar, far, level, order) else {
                let w = rescored(data, &rbar, far);
                return Tightened::Kept((w.cost <= level).then_some(w));
            };
            if let Outcome::Pruned { .. } = test(data, &rbar, Some(&bound), level, &first, &self.cfg_lazy, &mut ws.s) {
                return Tightened::Pruned;
            }
        }
        Tightened::Kept(None)
    }

    /// Achieved poses from the kept cubes that would be split (those farthest beyond the tolerance first): the
    /// exact fixed-rotation optimum at the cube's centre and at its coupled LP's point, and from each rotation that
    /// reaches L, the farthest centre along the arc towards the cube's far translation corner.
    fn probe_achieved(
        &self,
        kept: &[KeptCube],
        order: &[u32],
        ach: &mut Achieved,
        eo: &ExtentOptions,
        capped: (bool, bool),
    ) {
        let data = self.data;
        let (tol_r, tol_t) = (
            tolerated(ach.rotation, ROTATION_ABS_TOL),
            tolerated(ach.translation, TRANSLATION_ABS_TOL),
        );
        // How far past the tolerance a cube's bounds reach (in units of the tolerance): the cubes that decide
        // the extents first.
        let mut excess: Vec<(f64, usize)> = kept
            .iter()
            .enumerate()
            .filter_map(|(k, (_, b, _))| {
                let er = if capped.0 { 0.0 } else { b.rotation / tol_r };
                let et = if capped.1 {
                    0.0
                } else {
                    translation_bound(b.translation) / tol_t
                };
                let e = er.max(et);
                (e > 1.0).then_some((e, k))
            })
            .collect();
        excess.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        // A small batch gets fewer probes: at deep depths they took most of the stage's time, for achieved poses
        // that the next batches find as well.
        let (n_probes, n_rays) = (
            PROBES_PER_BATCH.min(8.max(kept.len() / 4)),
            RAYS_PER_BATCH.min(4.max(kept.len() / 16)),
        );
        let picks: Vec<usize> = excess.iter().take(n_probes).map(|&(_, k)| k).collect();
        let found: Vec<Vec<Witness>> = picks
            .par_iter()
            .map_init(Scratch::new, |s, &k| {
                let (c, b, cand) = kept[k];
                let mut out = vec![];
                for rv in std::iter::once(c).chain(cand) {
                    let r = rotation_from_rotvec(rv);
                    let Some(w) = reaching_pose(data, &r, eo.level, order, s) else {
                        continue;
                    };
                    out.push(w);
                    if let Some(corner) = b.far_corner {
                        if let Some(wt) = farthest_along_arc(data, &r, w.t, corner, eo.level) {
                            out.push(wt);
                        }
                    }
                }
                out
            })
            .collect();
        for w in found.into_iter().flatten() {
            ach.offer(w);
        }
        if capped.0 {
            return;
        }
        // Rays from the reference rotation through the centres of the cubes farthest in rotation: bisection on
        // whether a rotation of the ray reaches L (its exact fixed-rotation optimum) finds where the ray leaves the
        // region; the last rotation found inside is an achieved pose. (Near the region's edge the cubes' centres
        // are mostly outside: without this the achieved rotation lags behind the proven one.)
        let (r_ref, reached) = (ach.r_ref, ach.rotation);
        let mut far: Vec<(f64, usize)> = kept
            .iter()
            .enumerate()
            .filter(|(_, (_, b, _))| b.rotation > tol_r)
            .map(|(k, (_, b, _))| (b.rotation, k))
            .collect();
        far.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let rays: Vec<usize> = far.iter().take(n_rays).map(|&(_, k)| k).collect();
        let pushed: Vec<Option<Witness>> = rays
            .par_iter()
            .map_init(Scratch::new, |s, &k| {
                let (c, b, _) = kept[k];
                let rel = rotvec_from_rotation(&mat_mul(&rotation_from_rotvec(c), &transpose(&r_ref)));
                let dist = norm(rel);
                if !(dist > 1e-12) {
                    return None;
                }
                let u = scale(rel, 1.0 / dist);
                let mut inside = |a: f64| -> Option<Witness> {
                    reaching_pose(
                        data,
                        &mat_mul(&rotation_from_rotvec(scale(u, a)), &r_ref),
                        eo.level,
                        order,
                        s,
                    )
                };
                let (mut lo, mut hi) = (reached.min(dist), (dist + b.radius).min(PI));
                let mut best = None;
                if lo > 0.0 {
                    match inside(lo) {
                        Some(w) => best = Some(w),
                        None => lo = 0.0,
                    }
                }
                if let Some(w) = inside(hi) {
                    return Some(w);
                }
                for _ in 0..RAY_STEPS {
                    let mid = 0.5 * (lo + hi);
                    match inside(mid) {
                        Some(w) => {
                            best = Some(w);
                            lo = mid;
                        }
                        None => hi = mid,
                    }
                }
                best
            })
            .collect();
        for w in pushed.into_iter().flatten() {
            ach.offer(w);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::geometry::*;
    use crate::relpose::certify::certify;
    use crate::relpose::cube_test::soundness::scene;
    use crate::relpose::cube_test::Scratch;
    use crate::relpose::extent_stage::{tolerated, ROTATION_ABS_TOL, TRANSLATION_ABS_TOL};
    use crate::relpose::fixed_rotation::{exact_cost, fixed_rotation_optimum};
    use crate::relpose::search::SearchOptions;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// On random scenes (narrow to wide fields, few to many points): the achieved poses are real (exact cost ≤ L,
    /// at the stated distances), the proven bounds hold every pose a sampling around the best pose finds with exact
    /// cost ≤ L, and a complete stage leaves the proven bounds within the tolerance of the achieved ones.
    #[test]
    fn extents_hold_sampled_poses_and_meet_the_tolerance() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut completed = 0;
        let mut total_inside = 0;
        for trial in 0..8 {
            let n = [12, 30, 60, 20][trial % 4];
            let fov = [0.3, 1.0, 0.6, 1.4][trial % 4];
            let (data, _) = scene(&mut rng, n, fov, 2e-3);
            let opts = SearchOptions {
                region_factor: 1.5,
                bound_extents: true,
                time_limit_s: 20.0,
                ..SearchOptions::default()
            };
            let res = certify(&data, &[], &opts);
            let reg = res.region.expect("a region");
            let ext = reg.extent.expect("the extent stage ran");
            let (r0, t0) = (res.r, normalize(res.t));
            for w in [ext.rotation_pose, ext.translation_pose].into_iter().flatten() {
                let c = exact_cost(&data, &w.r, w.t);
                assert!(
                    c <= reg.level,
                    "trial {trial}: an achieved pose above L ({c} > {})",
                    reg.level
                );
            }
            if let Some(w) = ext.rotation_pose {
                assert!((rotation_distance(&r0, &w.r) - ext.rotation_achieved).abs() < 1e-12);
            }
            if let Some(w) = ext.translation_pose {
                assert!((angle(normalize(w.t), t0) - ext.translation_achieved).abs() < 1e-12);
            }
            assert!(ext.proven.rotation >= ext.rotation_achieved && ext.proven.translation >= ext.translation_achieved);
            assert!(reg.extents.rotation <= ext.proven.rotation && reg.extents.translation <= ext.proven.translation);
            // Sampled rotations around the best one, at distances up to past the proven bound, each with its best
            // centre and centres along random arcs from it.
            let reach = (1.5 * ext.proven.rotation).clamp(1e-3, 0.6);
            let order: Vec<u32> = (0..n as u32).collect();
            let mut s = Scratch::new();
            let mut inside = 0;
            // Half of them uniform in angle up to the reach, half around the achieved poses (the region's edge).
            let edges: Vec<M3> = [ext.rotation_pose, ext.translation_pose]
                .into_iter()
                .flatten()
                .map(|w| w.r)
                .collect();
            for k in 0..400 {
                let d = normalize([
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                ]);
                let r = match edges.get(k % 4) {
                    Some(re) if k % 2 == 1 => mat_mul(
                        &rotation_from_rotvec(scale(d, 0.3 * ext.proven.rotation.min(0.6) * rng.gen_range(0.0..1.0))),
                        re,
                    ),
                    _ => mat_mul(&rotation_from_rotvec(scale(d, reach * rng.gen_range(0.0..1.0))), &r0),
                };
                let Some(o) = fixed_rotation_optimum(&data, &r, None, 1e-9, &order, &mut s) else {
                    continue;
                };
                let tc = normalize(o.t);
                if exact_cost(&data, &r, tc) > reg.level {
                    continue;
                }
                inside += 1;
                assert!(
                    rotation_distance(&r0, &r) <= reg.extents.rotation,
                    "trial {trial}: rotation outside"
                );
                for _ in 0..4 {
                    let e = normalize(cross(tc, [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 1.0]));
                    for k in 1..=16 {
                        let a = 0.05 * k as f64;
                        let t = normalize(add(scale(tc, a.cos()), scale(e, a.sin())));
                        if exact_cost(&data, &r, t) > reg.level {
                            break;
                        }
                        assert!(angle(t, t0) <= reg.extents.translation, "trial {trial}: centre outside");
                    }
                }
            }
            eprintln!(
                "trial {trial}: N {n} fov {fov} status {:?} L {:.2e} rot {:.4}/{:.4} tr {:.4}/{:.4} capped {:?} complete {} \
                 cubes {} {:.2}s, {inside} sampled inside",
                res.summary.status,
                reg.level,
                ext.rotation_achieved,
                ext.proven.rotation,
                ext.translation_achieved,
                ext.proven.translation,
                (ext.rotation_capped, ext.translation_capped),
                ext.complete,
                ext.cubes_tested,
                ext.seconds
            );
            total_inside += inside;
            if ext.complete {
                completed += 1;
                if !ext.rotation_capped {
                    assert!(ext.proven.rotation <= tolerated(ext.rotation_achieved, ROTATION_ABS_TOL) + 1e-9);
                }
                if !ext.translation_capped {
                    assert!(ext.proven.translation <= tolerated(ext.translation_achieved, TRANSLATION_ABS_TOL) + 1e-9);
                }
            }
        }
        assert!(
            total_inside > 100,
            "too few sampled poses inside the regions: {total_inside}"
        );
        assert!(completed >= 6, "only {completed} of 8 extent stages completed");
    }
}
