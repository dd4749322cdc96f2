//! Certified L∞ camera (absolute) pose by branch-and-bound over rotation cubes (docs/method.md §9).
//!
//! Convention: a camera with rotation R (cam_from_world) and centre C sees the world point X along
//! v ∝ R(X − C). The cost of (R, C) is max_i ∠(v_i, R(X_i − C)); a point is in front iff its angle is < π/2.
//! The search variable is the angle-axis vector of R. For a fixed rotation the problem is the L∞ triangulation
//! of the centre (an SOCP feasibility problem per level, `socp.rs`).
//!
//! Per-cube relaxations at level ε (every one a valid relaxation, proofs in docs/method.md §9):
//! - zeroth order (paper §4.2): ∠(R̄ᵀv_i, X_i − C) ≤ ε + ρ_i, ρ_i = √3σ (paper) or the point-dependent bound;
//! - first order (paper §5, default): unknowns C' and δr with |δr| ≤ r_D,
//!   ∠(R̄ᵀv_i, X_i + δr × X_i − C') ≤ ε + g(r_D), g(r) = asin√((sin r − r)² + (1 − cos r)²) ≤ r²/2.
//!
//! Pruning needs a Farkas certificate that our own code verified; clarabel's status alone never prunes.

use crate::abspose::socp::{solve, AngleConstraint, SocpAnswer};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::search::{
    gap_level, search, BatchReport, Control, CubeProblem, CubeQueue, LoopSettings, PruneKind, Tested, Verdict,
};
use crate::bnb::{cmp_f64, max_error, SearchSummary, Status};
use crate::geometry::*;
use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};
use std::time::Instant;

/// World points (normalised: centred, unit RMS radius) and unit camera bearings.
#[derive(Clone, Debug)]
pub struct PoseData {
    pub x: Vec<V3>,
    pub v: Vec<V3>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundOrder {
    /// Cones widened by √3σ (the paper's zeroth-order bound).
    Zeroth,
    /// First-order rotation model (paper §5) where r_D ≤ 1.2, the point-dependent zeroth-order bound above.
    First,
}

#[derive(Clone, Debug)]
pub struct PoseOptions {
    pub gap_rel: f64,
    pub gap_abs: f64,
    pub time_limit_s: f64,
    pub max_cubes: u64,
    pub max_alive: usize,
    pub batch_size: usize,
    pub bound: BoundOrder,
    pub min_half_side: f64,
    pub initial_divisions: usize,
    /// Constraints in the first SOCP of a cube test; violated ones are added lazily.
    pub initial_constraints: usize,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            gap_rel: 0.01,
            gap_abs: 0.0,
            time_limit_s: 60.0,
            max_cubes: crate::bnb::UNLIMITED,
            max_alive: 2_000_000,
            batch_size: 4096,
            bound: BoundOrder::First,
            min_half_side: 1e-9,
            initial_divisions: 4,
            initial_constraints: 10,
        }
    }
}

/// Largest rotation radius at which the first-order model is used (g(1.2) ≈ 0.80 rad < π/2).
pub const FIRST_ORDER_MAX_RADIUS: f64 = 1.2;

/// Exact angle between two vectors (atan2 form); π when either vector is zero (no honest direction).
fn safe_angle(a: V3, b: V3) -> f64 {
    let c = cross(a, b);
    let s = norm(c);
    let d = dot(a, b);
    if s == 0.0 && d == 0.0 {
        return PI;
    }
    s.atan2(d)
}

/// Per-point errors ∠(v_i, R(X_i − C)), radians.
pub fn exact_errors(d: &PoseData, r: &M3, c: V3) -> Vec<f64> {
    d.x.iter()
        .zip(&d.v)
        .map(|(&x, &v)| safe_angle(v, mat_vec(r, sub(x, c))))
        .collect()
}

pub fn cost(d: &PoseData, r: &M3, c: V3) -> f64 {
    max_error(&exact_errors(d, r, c))
}

/// g(r) = asin(√((sin r − r)² + (1 − cos r)²)), the first-order model's worst angular error for a rotation of
/// angle ≤ r (docs/method.md §9.2), rounded up. Valid (the asin argument < 1) for r ≤ 1.2.
pub fn first_order_term(r: f64) -> f64 {
    let r = r.max(0.0);
    let s_minus = if r < 0.1 {
        let r2 = r * r;
        -r * r2 * (1.0 / 6.0 - r2 * (1.0 / 120.0 - r2 * (1.0 / 5040.0 - r2 / 362880.0)))
    } else {
        r.sin() - r
    };
    let one_minus_cos = 2.0 * (0.5 * r).sin().powi(2);
    let f = (s_minus * s_minus + one_minus_cos * one_minus_cos).sqrt();
    f.min(1.0).asin() * (1.0 + 1e-10) + 1e-300
}

/// Solve (I + [δr]×) C = c' for C.
fn undo_first_order(cp: V3, dr: V3) -> V3 {
    let k = dot(dr, dr);
    scale(add(sub(cp, cross(dr, cp)), scale(dr, dot(dr, cp))), 1.0 / (1.0 + k))
}

/// Answer of a lazily grown SOCP: constraints are added (most violated first) until clarabel's point satisfies
/// all of them, or the subset is proven infeasible.
enum Lazy {
    Feasible { c: V3, dr: V3 },
    VerifiedInfeasible,
    Undecided,
}

/// `cons[i]` = None: correspondence i gives no constraint. `start`: indices tried first (kept in order).
fn lazy_solve(cons: &[Option<AngleConstraint>], start: &[u32], k0: usize, ball: Option<f64>, used: &mut usize) -> Lazy {
    let mut active: Vec<usize> = start
        .iter()
        .map(|&i| i as usize)
        .filter(|&i| cons[i].is_some())
        .take(k0)
        .collect();
    let mut in_set = vec![false; cons.len()];
    for &i in &active {
        in_set[i] = true;
    }
    for _ in 0..12 {
        let subset: Vec<AngleConstraint> = active.iter().map(|&i| cons[i].unwrap()).collect();
        *used = subset.len();
        match solve(&subset, ball) {
            SocpAnswer::VerifiedInfeasible => return Lazy::VerifiedInfeasible,
            SocpAnswer::Undecided => return Lazy::Undecided,
            SocpAnswer::Feasible { c, dr } => {
                let mut viol: Vec<(f64, usize)> = vec![];
                for (i, con) in cons.iter().enumerate() {
                    if let Some(con) = con {
                        if in_set[i] {
                            continue;
                        }
                        let y = sub(add(con.x, cross(dr, con.x)), c);
                        let e = safe_angle(con.w, y) - con.alpha;
                        if e > 0.0 {
                            viol.push((e, i));
                        }
                    }
                }
                if viol.is_empty() {
                    return Lazy::Feasible { c, dr };
                }
                viol.sort_by(|a, b| cmp_f64(b.0, a.0));
                for &(_, i) in viol.iter().take(8) {
                    in_set[i] = true;
                    active.push(i);
                }
            }
        }
    }
    Lazy::Undecided
}

/// Outcome of the relaxed test of one cube at one level.
#[derive(Clone, Debug)]
pub enum CubeOutcome {
    /// Verified: no rotation in the cube reaches the level.
    Pruned { used: usize },
    /// The relaxation is satisfiable; the pose read off its solution (a candidate upper bound) if any.
    Feasible { candidate: Option<(M3, V3)>, used: usize },
    /// Not decided (solver trouble): the cube is kept.
    Undecided { used: usize },
}

/// The relaxed test of the cube (centre r̄, half-side σ) at level ε (docs/method.md §9.2).
pub fn cube_test(
    d: &PoseData,
    centre: V3,
    half: f64,
    eps: f64,
    bound: BoundOrder,
    order: &[u32],
    k0: usize,
) -> CubeOutcome {
    let rbar = rotation_from_rotvec(centre);
    let cb = CubeRotationBound::new(centre, half, bound == BoundOrder::First);
    let (ball, common) = match bound {
        BoundOrder::First => {
            let rd = cb.rotation_distance_bound();
            if rd <= FIRST_ORDER_MAX_RADIUS {
                (Some(rd), Some(first_order_term(rd)))
            } else {
                (None, None)
            }
        }
        BoundOrder::Zeroth => (None, Some(cb.sqrt3_sigma)),
    };
    let cons: Vec<Option<AngleConstraint>> =
        d.x.iter()
            .zip(&d.v)
            .map(|(&x, &v)| {
                let widen = match common {
                    Some(g) => g,
                    None => cb.radius(v),
                };
                // 1e-15: allowance for the rounding in w = R̄ᵀv (widening is always safe).
                let alpha = eps + widen + 1e-15;
                if alpha >= FRAC_PI_2 - 1e-9 {
                    None
                } else {
                    Some(AngleConstraint {
                        w: normalize(mat_t_vec(&rbar, v)),
                        x,
                        alpha,
                    })
                }
            })
            .collect();
    let mut used = 0;
    // A ball of radius 0 would make δr determined; treat tiny radii as first order all the same.
    match lazy_solve(&cons, order, k0, ball.map(|r| r.max(1e-300)), &mut used) {
        Lazy::VerifiedInfeasible => CubeOutcome::Pruned { used },
        Lazy::Undecided => CubeOutcome::Undecided { used },
        Lazy::Feasible { c, dr } => {
            if cons.iter().all(|c| c.is_none()) {
                return CubeOutcome::Feasible { candidate: None, used };
            }
            let (r, cc) = if ball.is_some() {
                (mat_mul(&rbar, &rotation_from_rotvec(dr)), undo_first_order(c, dr))
            } else {
                (rbar, c)
            };
            CubeOutcome::Feasible {
                candidate: Some((r, cc)),
                used,
            }
        }
    }
}

/// Best centre for a fixed rotation (L∞ triangulation by bisection on the level), starting from `c0`.
/// Returns (exact cost, centre); the cost is recomputed exactly from the centre.
pub fn fixed_rotation_optimum(d: &PoseData, r: &M3, c0: V3, order: &[u32], rel_tol: f64) -> (f64, V3) {
    let w: Vec<V3> = d.v.iter().map(|&v| mat_t_vec(r, v)).collect();
    let mut best_c = c0;
    let mut best = cost(d, r, c0);
    // Bisection on the level: `top` is the lowest level clarabel found satisfiable, `best` the exact cost of the
    // best centre seen (clarabel's point may exceed its level by its tolerance; the cost is what counts).
    let (mut lo, mut top) = (0.0, best.min(FRAC_PI_2 - 1e-6));
    let mut hint: Vec<u32> = order.to_vec();
    for _ in 0..60 {
        if top - lo <= rel_tol * top + 1e-15 {
            break;
        }
        let mid = 0.5 * (lo + top);
        let cons: Vec<Option<AngleConstraint>> =
            d.x.iter()
                .zip(&w)
                .map(|(&x, &w)| Some(AngleConstraint { w, x, alpha: mid }))
                .collect();
        let mut used = 0;
        match lazy_solve(&cons, &hint, 8, None, &mut used) {
            Lazy::Feasible { c, .. } => {
                top = mid;
                let errs = exact_errors(d, r, c);
                let e = max_error(&errs);
                if e < best {
                    best = e;
                    best_c = c;
                }
                // Hardest constraints at the new centre first, for the next round.
                hint = order.to_vec();
                hint.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
            }
            _ => lo = mid,
        }
    }
    (best, best_c)
}

/// Local L∞ refinement of a pose: first-order steps in rotation (an SOCP in (C', δr) with |δr| ≤ τ, solved
/// for its smallest level by bisection), each scored by its exact cost, then the best centre for the final
/// rotation. Only improves; returns (R, C, exact cost).
pub fn refine(d: &PoseData, r0: &M3, c0: V3, order: &[u32]) -> (M3, V3, f64) {
    let (mut cst, mut c) = fixed_rotation_optimum(d, r0, c0, order, 1e-6);
    let mut r = *r0;
    let mut tau = 0.05f64;
    for _ in 0..40 {
        if tau < 1e-9 || cst <= 0.0 {
            break;
        }
        let errs = exact_errors(d, &r, c);
        let mut hint: Vec<u32> = (0..d.x.len() as u32).collect();
        hint.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
        let w: Vec<V3> = d.v.iter().map(|&v| mat_t_vec(&r, v)).collect();
        // Smallest level of the linearised problem (bisection on [0, cst]).
        let (mut lo, mut hi) = (0.0, cst.min(FRAC_PI_2 - 1e-6));
        let mut step: Option<(V3, V3)> = None;
        for _ in 0..24 {
            if hi - lo <= 1e-4 * hi {
                break;
            }
            let mid = 0.5 * (lo + hi);
            let cons: Vec<Option<AngleConstraint>> =
                d.x.iter()
                    .zip(&w)
                    .map(|(&x, &w)| Some(AngleConstraint { w, x, alpha: mid }))
                    .collect();
            let mut used = 0;
            match lazy_solve(&cons, &hint, 8, Some(tau), &mut used) {
                Lazy::Feasible { c, dr } => {
                    hi = mid;
                    step = Some((c, dr));
                }
                _ => lo = mid,
            }
        }
        let accepted = match step {
            Some((cp, dr)) => {
                let r2 = mat_mul(&r, &rotation_from_rotvec(dr));
                let c2 = undo_first_order(cp, dr);
                let e2 = cost(d, &r2, c2);
                if e2 < cst * (1.0 - 1e-9) {
                    r = r2;
                    c = c2;
                    cst = e2;
                    true
                } else {
                    false
                }
            }
            None => false,
        };
        tau = if accepted { (2.0 * tau).min(0.2) } else { 0.25 * tau };
    }
    let (e, c2) = fixed_rotation_optimum(d, &r, c, order, 1e-9);
    if e < cst {
        cst = e;
        c = c2;
    }
    (r, c, cst)
}

/// Direct linear estimate from bearings (N ≥ 6): v × (R X + t) = 0, then the nearest rotation.
pub fn dlt(d: &PoseData) -> Option<(M3, V3)> {
    let n = d.x.len();
    if n < 6 {
        return None;
    }
    let mut a = nalgebra::DMatrix::<f64>::zeros(3 * n, 12);
    for (i, (&x, &v)) in d.x.iter().zip(&d.v).enumerate() {
        let xh = [x[0], x[1], x[2], 1.0];
        // Rows of [v]× (P X̄) = 0 with P row-major: (v × p)_k.
        let sk = skew(v);
        for k in 0..3 {
            for j in 0..3 {
                for l in 0..4 {
                    a[(3 * i + k, 4 * j + l)] += sk[k][j] * xh[l];
                }
            }
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| cmp_f64(*a.1, *b.1))?;
    let p: Vec<f64> = vt.row(imin).iter().copied().collect();
    let mut best: Option<(M3, V3, f64)> = None;
    for sgn in [1.0, -1.0] {
        let m = nalgebra::Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]) * sgn;
        let t = nalgebra::Vector3::new(p[3], p[7], p[11]) * sgn;
        let s = m.svd(true, true);
        let (u, vt2) = (s.u?, s.v_t?);
        let rr = u * vt2;
        if rr.determinant() < 0.0 {
            continue;
        }
        let scale_ = s.singular_values.mean();
        if scale_ <= 0.0 {
            continue;
        }
        let rm: M3 = [
            [rr[(0, 0)], rr[(0, 1)], rr[(0, 2)]],
            [rr[(1, 0)], rr[(1, 1)], rr[(1, 2)]],
            [rr[(2, 0)], rr[(2, 1)], rr[(2, 2)]],
        ];
        let tt = [t[0] / scale_, t[1] / scale_, t[2] / scale_];
        let c = scale(mat_t_vec(&rm, tt), -1.0);
        let e = cost(d, &rm, c);
        if best.as_ref().is_none_or(|b| e < b.2) {
            best = Some((rm, c, e));
        }
    }
    best.map(|(r, c, _)| (r, c))
}

#[derive(Clone, Debug)]
pub struct PoseResult {
    /// Rotation (camera from world) and camera centre of the best pose found, in the normalised frame.
    pub r: M3,
    pub c: V3,
    /// Bounds (of the cost of (r, c)), status, errors and work: as for the relative pose.
    pub summary: SearchSummary,
    pub undecided: u64,
    pub socp_constraints: u64,
}

fn hardest_first(errs: &[f64]) -> Vec<u32> {
    let mut o: Vec<u32> = (0..errs.len() as u32).collect();
    o.sort_by(|&a, &b| cmp_f64(errs[b as usize], errs[a as usize]));
    o
}

/// Certify the camera pose of already normalised data. `initial`: (R, C) guesses in the same frame.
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
    best_r: M3,
    best_c: V3,
    ub: f64,
    gap_rel: f64,
    gap_abs: f64,
    bounding_pass_s: f64,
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

/// Centre the points and scale them to unit RMS radius (angles are invariant under similarities).
/// Returns (normalised data, mean, scale): X_n = s (X − m).
pub fn normalise(x: &[V3], v: &[V3]) -> (PoseData, V3, f64) {
    let n = x.len().max(1) as f64;
    let mut m = [0.0; 3];
    for p in x {
        m = add(m, *p);
    }
    m = scale(m, 1.0 / n);
    let rms = (x.iter().map(|p| dot(sub(*p, m), sub(*p, m))).sum::<f64>() / n).sqrt();
    let s = if rms > 0.0 && rms.is_finite() { 1.0 / rms } else { 1.0 };
    (
        PoseData {
            x: x.iter().map(|p| scale(sub(*p, m), s)).collect(),
            v: v.iter().map(|&u| normalize(u)).collect(),
        },
        m,
        s,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_unit(rng: &mut ChaCha8Rng) -> V3 {
        normalize([
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ])
    }

    /// g(r) bounds the first-order model's error on sampled rotations and vectors, and g(r) ≤ r²/2 below 0.73.
    #[test]
    fn first_order_term_bounds_sampled_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20000 {
            let r = rng.gen_range(0.0..1.2f64) * if rng.gen_bool(0.5) { 1.0 } else { 1e-3 };
            let dr = scale(rand_unit(&mut rng), r);
            let v = rand_unit(&mut rng);
            let exact = mat_vec(&rotation_from_rotvec(dr), v);
            let approx = add(v, cross(dr, v));
            let a = angle(exact, approx);
            assert!(
                a <= first_order_term(r) * (1.0 + 1e-9) + 1e-16,
                "r={r} angle {a} > {}",
                first_order_term(r)
            );
            if r < 0.73 {
                assert!(first_order_term(r) <= r * r / 2.0 * (1.0 + 1e-9) + 1e-300);
            }
        }
    }

    /// The rotation-distance bound holds for sampled rotations in random cubes.
    #[test]
    fn rotation_distance_bound_holds() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            let c = [
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-2.5..2.5),
                rng.gen_range(-2.5..2.5),
            ];
            let sigma = 10f64.powf(rng.gen_range(-6.0..-0.3));
            let b = CubeRotationBound::new(c, sigma, true);
            let rd = b.rotation_distance_bound();
            let rc = rotation_from_rotvec(c);
            for k in 0..30 {
                let off = crate::bnb::rotation_bound::cube_offset(&mut rng, sigma, k);
                let r = rotation_from_rotvec(add(c, off));
                assert!(rotation_distance(&rc, &r) <= rd * (1.0 + 1e-9) + 1e-15);
            }
        }
    }

    fn instance(rng: &mut ChaCha8Rng, n: usize, noise: f64) -> (PoseData, M3, V3) {
        let r = rotation_from_rotvec([
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
        ]);
        let c = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        let mut x = vec![];
        let mut v = vec![];
        for _ in 0..n {
            // Points in a 60° cone in front of the camera, depth 2–6.
            let dir = normalize([rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5), 1.0]);
            let p_cam = scale(dir, rng.gen_range(2.0..6.0));
            let p_world = add(mat_t_vec(&r, p_cam), c);
            x.push(p_world);
            v.push(normalize(axpy(noise, rand_unit(rng), dir)));
        }
        (PoseData { x, v }, r, c)
    }

    /// A cube containing a pose of cost ≤ ε is never pruned at ε (both bounds, many cube sizes).
    #[test]
    fn cubes_containing_a_good_pose_are_never_pruned() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut tested = 0;
        for trial in 0..120 {
            let (d, r, c) = instance(&mut rng, 4 + trial % 12, 2e-3);
            let (dn, m, s) = normalise(&d.x, &d.v);
            let cn = scale(sub(c, m), s);
            let e = cost(&dn, &r, cn);
            let rv = rotvec_from_rotation(&r);
            let order: Vec<u32> = (0..dn.x.len() as u32).collect();
            for _ in 0..6 {
                let sigma = 10f64.powf(rng.gen_range(-5.0..-0.5));
                // Cube centre anywhere such that the true rotation lies in the cube.
                let off = [
                    rng.gen_range(-sigma..sigma),
                    rng.gen_range(-sigma..sigma),
                    rng.gen_range(-sigma..sigma),
                ];
                let centre = sub(rv, off);
                for bound in [BoundOrder::First, BoundOrder::Zeroth] {
                    let o = cube_test(&dn, centre, sigma, e, bound, &order, 6);
                    assert!(
                        !matches!(o, CubeOutcome::Pruned { .. }),
                        "trial {trial} σ={sigma} {bound:?}"
                    );
                    tested += 1;
                }
            }
        }
        assert!(tested > 1000);
    }

    /// Noise-free data: the certified optimum is ≈ 0 and the true pose is recovered.
    #[test]
    fn noise_free_recovers_the_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..4 {
            let (d, r, c) = instance(&mut rng, 12, 0.0);
            let (dn, m, s) = normalise(&d.x, &d.v);
            let res = certify_pose(
                &dn,
                &[],
                &PoseOptions {
                    gap_abs: 1e-9,
                    ..Default::default()
                },
            );
            assert!(res.summary.upper < 1e-6, "upper {}", res.summary.upper);
            assert!(rotation_distance(&res.r, &r) < 1e-5);
            let c_world = add(scale(res.c, 1.0 / s), m);
            assert!(norm(sub(c_world, c)) < 1e-4);
        }
    }
}
