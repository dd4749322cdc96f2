//! The certified pose region (docs/method.md §8): how far any pose whose L∞ error is at most a level L can be
//! from a given pose, bounded from the rotation cubes a search at level L could not prune, and witnesses of
//! ambiguity (poses of exactly recomputed cost ≤ L far from the given one).
//!
//! Extents are upper bounds, never estimates: a cube that cannot be analysed counts as unbounded (π).

use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::coupled::{proven_box, proven_polygon, CoupledScratch, COUPLED_BOX_GROWTH, REGION_BOX_GROWTH};
use crate::relpose::cube_test::{test, Data, Outcome, Scratch, TestConfig};
use crate::relpose::fixed_rotation::{exact_cost, fixed_rotation_optimum_active};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Rounding allowance added to every extent (radians).
const EXTENT_PAD: f64 = 1e-9;

/// The region's thresholds and level.
#[derive(Clone, Copy, Debug)]
pub struct RegionSpec {
    /// Level L (radians): the region holds every pose of L∞ error ≤ L.
    pub level: f64,
    /// A pose farther than this in rotation angle (radians) is a witness of ambiguity.
    pub max_rotation: f64,
    /// A pose whose translation direction is farther than this (radians) is a witness of ambiguity.
    pub max_translation: f64,
}

/// A pose of exact cost ≤ L far from the reference pose.
#[derive(Clone, Copy, Debug)]
pub struct Witness {
    /// Its rotation, cam2_from_cam1.
    pub r: M3,
    /// Unit centre of camera 2 (camera-1 frame).
    pub t: V3,
    /// Exactly recomputed L∞ cost, radians.
    pub cost: f64,
}

/// Proven extents of a region around a reference pose (radians, each in [0, π]).
#[derive(Clone, Copy, Debug)]
pub struct Extents {
    /// max over the region of the rotation angle of R_refᵀR.
    pub rotation: f64,
    /// max over the region of the angle between the centre directions t and t_ref (the baseline direction).
    pub translation: f64,
}

/// Upper bound on d∠(R_ref, R) over every rotation R of the cubes: d∠(R_ref, R̄) + the cube's rotation-distance
/// bound (triangle inequality of the angle metric, Lemma 3.2 / docs/method.md §3.2).
pub fn rotation_extent(r_ref: &M3, cubes: &[(V3, f64)]) -> f64 {
    cubes
        .iter()
        .map(|&(c, h)| cube_rotation_extent(r_ref, c, CubeRotationBound::new(c, h, true).rotation_distance_bound()))
        .fold(0.0, crate::bnb::nan_max)
}

/// d∠(R_ref, exp c) + `radius` (the cube's rotation-distance bound), padded for rounding; a NaN counts as π.
fn cube_rotation_extent(r_ref: &M3, c: V3, radius: f64) -> f64 {
    let d = rotation_distance(r_ref, &rotation_from_rotvec(c)) + radius;
    if d.is_nan() {
        return PI;
    }
    (d * (1.0 + 1e-12) + EXTENT_PAD).min(PI)
}

impl Extents {
    /// The larger of two bounds on each extent (both hold, so the maximum does).
    pub fn max(self, other: Extents) -> Extents {
        Extents {
            rotation: self.rotation.max(other.rotation),
            translation: self.translation.max(other.translation),
        }
    }
}

/// What one cube says about the translation direction at a level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CubeTranslation {
    /// No rotation of the cube reaches the level (the cube test proved it).
    Excluded,
    /// Every epipole with which a rotation of the cube reaches the level is within this angle of t_ref.
    Within(f64),
    /// Not bounded (nothing constrains t, an unproven chart box, or an angle ≥ π/2).
    Unbounded,
}

/// Translation bound of one cube (docs/method.md §8, Lemma 10): the cube test at `level` either prunes it or
/// leaves its zeroth-order system, whose proven chart box holds every feasible epipole (see [`kept_cube_bounds`]).
#[allow(clippy::too_many_arguments)]
pub fn cube_translation(
    data: &Data,
    c: V3,
    half: f64,
    level: f64,
    t_ref: V3,
    order: &[u32],
    cfg: &TestConfig,
    s: &mut Scratch,
    cs: &mut CoupledScratch,
) -> CubeTranslation {
    let rbar = rotation_from_rotvec(c);
    let bound = CubeRotationBound::new(c, half, true);
    match test(data, &rbar, Some(&bound), level, order, cfg, s) {
        Outcome::Pruned { .. } => CubeTranslation::Excluded,
        Outcome::Feasible { .. } => kept_cube_translation(s, t_ref, cs).0,
    }
}

/// Bounds of a cube the cube test just kept (its system still in `s`): rotation and translation extents
/// relative to (r_ref, t_ref), and the box corner farthest from t_ref in translation (where a witness is likeliest).
#[derive(Clone, Copy, Debug)]
pub struct CubeBounds {
    /// Bound on the rotation angle (radians) from r_ref of any rotation of the cube.
    pub rotation: f64,
    /// The cube's own rotation radius (its rotation-distance bound): how much of `rotation` is resolution.
    pub radius: f64,
    /// Bound on the baseline-direction angle from t_ref of the cube's poses (or excluded, or unbounded).
    pub translation: CubeTranslation,
    /// The point of the translation bound farthest from t_ref (unit, camera-1 frame), when it is bounded.
    pub far_corner: Option<V3>,
}

/// The bounds of a cube (centre `c`, half-side `half`, radians) the cube test just kept, its system in `s`, relative
/// to the pose (r_ref, t_ref).
pub fn kept_cube_bounds(c: V3, half: f64, s: &Scratch, cs: &mut CoupledScratch, r_ref: &M3, t_ref: V3) -> CubeBounds {
    let (translation, far_corner) = kept_cube_translation(s, normalize(t_ref), cs);
    let radius = CubeRotationBound::new(c, half, true).rotation_distance_bound();
    CubeBounds {
        rotation: cube_rotation_extent(r_ref, c, radius),
        radius,
        translation,
        far_corner,
    }
}

/// The angle to t_ref is quasi-convex on the chart plane below π/2 (its sublevel sets are the plane's
/// intersections with circular cones), so its maximum over the proven box is at a corner.
fn kept_cube_translation(s: &Scratch, t_ref: V3, cs: &mut CoupledScratch) -> (CubeTranslation, Option<V3>) {
    let ch = match &s.chart {
        Some(ch) if s.lp.cons.len() >= 4 => ch,
        _ => return (CubeTranslation::Unbounded, None),
    };
    let (xb, yb, hx, hy) = match proven_box(ch, &s.lp.cons[4..], REGION_BOX_GROWTH, cs) {
        Some(b) => b,
        None => return (CubeTranslation::Unbounded, None),
    };
    let mut worst: f64 = 0.0;
    let mut far = None;
    for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        let t = ch.frame.lift([xb + sx * hx, yb + sy * hy]);
        let a = angle(t, t_ref);
        if a.is_nan() {
            return (CubeTranslation::Unbounded, None);
        }
        if a >= worst {
            worst = a;
            far = Some(t);
        }
    }
    if worst * (1.0 + 1e-9) + EXTENT_PAD >= 0.5 * PI {
        return (CubeTranslation::Unbounded, far);
    }
    (CubeTranslation::Within(worst * (1.0 + 1e-9) + EXTENT_PAD), far)
}

/// The translation bound of a kept cube (its system still in `s`) from the system's proven polygon instead of its
/// box ([`crate::relpose::coupled::proven_polygon`]): the angle to t_ref is quasi-convex on the chart plane below
/// π/2, so its maximum over the polygon is at a vertex: (that bound, the vertex as a unit centre). None when the
/// polygon could not be proven or reaches π/2.
pub fn kept_cube_translation_polygon(s: &Scratch, t_ref: V3, cs: &mut CoupledScratch) -> Option<(f64, V3)> {
    let ch = match &s.chart {
        Some(ch) if s.lp.cons.len() >= 4 => ch,
        _ => return None,
    };
    // The coupled test's growth (1 %) first: the extent stage refines cubes until their bounds meet what is
    // achieved, so a 25 % growth would never let a cube go; where 1 % cannot be proven, 25 %.
    let cuts = &s.lp.cons[4..];
    let vertices =
        proven_polygon(ch, cuts, COUPLED_BOX_GROWTH, cs).or_else(|| proven_polygon(ch, cuts, REGION_BOX_GROWTH, cs))?;
    let t_ref = normalize(t_ref);
    let mut worst: f64 = 0.0;
    let mut far = t_ref;
    for v in vertices {
        let t = ch.frame.lift(v);
        let a = angle(t, t_ref);
        if !(a < 0.5 * PI) {
            return None;
        }
        if a >= worst {
            worst = a;
            far = t;
        }
    }
    let bound = worst * (1.0 + 1e-9) + EXTENT_PAD;
    (bound < 0.5 * PI).then_some((bound, far))
}

/// Directions at which the translation of the reference rotation is probed for a witness.
const TRANSLATION_PROBES: usize = 16;

/// A witness of translation ambiguity at the reference rotation: the set of centres t with which r_ref reaches
/// the level is a convex cone (an intersection of the hulls of Lemma 1, or everything), so along any great
/// circle from t_ref it is an arc; one exactly scored probe beyond the threshold per direction decides whether
/// that arc reaches past it.
pub fn translation_witness(data: &Data, r_ref: &M3, t_ref: V3, spec: &RegionSpec) -> Option<Witness> {
    let t_ref = normalize(t_ref);
    let e1 = normalize(any_perpendicular(t_ref));
    let e2 = cross(t_ref, e1);
    let theta = (spec.max_translation * 1.05 + 1e-6).min(PI);
    let mut probes: Vec<V3> = (0..TRANSLATION_PROBES)
        .map(|k| {
            let phi = 2.0 * PI * k as f64 / TRANSLATION_PROBES as f64;
            let d = add(scale(e1, phi.cos()), scale(e2, phi.sin()));
            normalize(add(scale(t_ref, theta.cos()), scale(d, theta.sin())))
        })
        .collect();
    probes.push(scale(t_ref, -1.0));
    probes
        .into_iter()
        .map(|t| Witness {
            r: *r_ref,
            t,
            cost: exact_cost(data, r_ref, t),
        })
        .find(|w| w.cost <= spec.level && angle(w.t, t_ref) > spec.max_translation)
}

/// A witness of translation ambiguity at rotation `r` (a kept cube's centre): from the best centre t_c of r
/// (exact fixed-rotation optimum), the feasible centres form a convex cone, so the feasible part of the great
/// circle arc from t_c towards `toward` is an arc from t_c; bisection on exactly scored points finds its far end.
pub fn translation_witness_toward(
    data: &Data,
    r: &M3,
    toward: V3,
    t_ref: V3,
    spec: &RegionSpec,
    order: &[u32],
    s: &mut Scratch,
) -> Option<Witness> {
    let t_ref = normalize(t_ref);
    let opt = fixed_rotation_optimum_active(data, r, Some(spec.level * (1.0 + 1e-6)), 1e-6, order, s)?;
    let tc = normalize(opt.t);
    let cost = exact_cost(data, r, tc);
    if cost > spec.level {
        return None;
    }
    let w = Witness { r: *r, t: tc, cost };
    if angle(tc, t_ref) > spec.max_translation {
        return Some(w);
    }
    let toward = normalize(toward);
    let span = angle(tc, toward);
    // A NaN span counts as degenerate.
    if span.is_nan() || span <= 1e-9 || angle(toward, t_ref) <= spec.max_translation {
        return None;
    }
    // Points of the arc tc → toward (slerp).
    let at = |f: f64| -> V3 {
        let (a, b) = (((1.0 - f) * span).sin(), (f * span).sin());
        normalize(add(scale(tc, a), scale(toward, b)))
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    let end = at(1.0);
    let c_end = exact_cost(data, r, end);
    if c_end <= spec.level {
        return Some(Witness {
            r: *r,
            t: end,
            cost: c_end,
        });
    }
    for _ in 0..24 {
        let mid = 0.5 * (lo + hi);
        let t = at(mid);
        let c = exact_cost(data, r, t);
        if c <= spec.level {
            if angle(t, t_ref) > spec.max_translation {
                return Some(Witness { r: *r, t, cost: c });
            }
            lo = mid;
        } else {
            hi = mid;
        }
    }
    None
}

/// Cost (exact, radians) of the best centre for rotation r, searched below `upper`; +∞ when none is found.
fn best_cost_at(data: &Data, r: &M3, upper: f64, order: &[u32], s: &mut Scratch) -> (f64, V3) {
    match fixed_rotation_optimum_active(data, r, Some(upper), 1e-2, order, s) {
        Some(o) => {
            let t = normalize(o.t);
            (exact_cost(data, r, t), t)
        }
        None => (f64::INFINITY, [0.0, 0.0, 1.0]),
    }
}

/// A witness of rotation ambiguity along a valley of near-optimal rotations (narrow fields of view, clustered
/// points, few points): the rotations R = exp(α d) R_ref at growing angles α from r_ref are scored by their best
/// centre; at the first α the best of 26 directions d is taken, and at every next α a pattern search over d starts
/// from the previous one (following the valley). The first pose beyond the threshold of exact cost ≤ L is a
/// witness. Cheap next to tiling the valley with cubes; finding nothing proves nothing.
pub fn valley_witness(
    data: &Data,
    r_ref: &M3,
    t_ref: V3,
    spec: &RegionSpec,
    order: &[u32],
    s: &mut Scratch,
) -> Option<Witness> {
    let thr = spec.max_rotation;
    if thr * 1.25 >= PI {
        return None;
    }
    let upper = 2.0 * spec.level;
    // Below the threshold the walk is steered by the cost on the hardest correspondences at the reference pose (a
    // lower bound of the full cost, ~N/96 times cheaper); beyond it, where a witness must be, by the full exact cost.
    let keep: Vec<usize> = order.iter().take(96).map(|&i| i as usize).collect();
    let sub = crate::relpose::fixed_rotation::subset(data, &keep);
    let sub_order: Vec<u32> = (0..keep.len() as u32).collect();
    let mut cost_at = |alpha: f64, d: V3, full: bool| -> (f64, V3, M3) {
        let r = mat_mul(&rotation_from_rotvec(scale(normalize(d), alpha)), r_ref);
        let (c, t) = if full {
            best_cost_at(data, &r, upper, order, s)
        } else {
            best_cost_at(&sub, &r, upper, &sub_order, s)
        };
        (c, t, r)
    };
    // The first rung: the best of 26 directions.
    let alpha0 = 0.3 * thr;
    let mut best: Option<(f64, V3)> = None;
    for i in -1i32..=1 {
        for j in -1i32..=1 {
            for k in -1i32..=1 {
                if i == 0 && j == 0 && k == 0 {
                    continue;
                }
                let d = normalize([i as f64, j as f64, k as f64]);
                let (c, _, _) = cost_at(alpha0, d, false);
                if c.is_finite() && best.is_none_or(|b| c < b.0) {
                    best = Some((c, d));
                }
            }
        }
    }
    let (_, mut d) = best?;
    // Rungs up the valley; the last ones lie beyond the threshold (a margin for the best pose moving later).
    for &f in &[0.3, 0.55, 0.8, 0.95, 1.01, 1.05, 1.25] {
        let full = f > 1.0;
        let alpha = f * thr + 1e-9;
        let (mut cost, mut t, mut r) = cost_at(alpha, d, full);
        let mut step = 0.3 / f.max(0.3);
        let mut evals = 0;
        // Still inside the region along the previous rung's direction: no need to steer.
        if cost <= spec.level {
            step = 0.0;
        }
        while step >= 0.02 && evals < 16 {
            let e1 = normalize(any_perpendicular(d));
            let e2 = cross(d, e1);
            let mut improved = false;
            for (a, b) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                let dn = normalize(add(d, add(scale(e1, a * step), scale(e2, b * step))));
                let (c, tn, rn) = cost_at(alpha, dn, full);
                evals += 1;
                if c < cost {
                    (cost, d, t, r) = (c, dn, tn, rn);
                    improved = true;
                    break;
                }
            }
            if !improved {
                step *= 0.5;
            }
            if full && cost <= spec.level {
                break;
            }
        }
        if full && cost <= spec.level {
            let w = Witness { r, t, cost };
            if is_far(&w, r_ref, t_ref, spec) {
                return Some(w);
            }
        }
        // The valley ends well before the threshold along this path: give up (the search decides the rest).
        if cost > 1.25 * spec.level {
            return None;
        }
    }
    None
}

/// Witnesses among cube centres: the exact fixed-rotation optimum at centres far from r_ref in rotation (or
/// whose optimum lies far in translation), the farthest first, at most `budget` of them. The first pose of
/// exact cost ≤ L beyond a threshold is returned.
#[allow(clippy::too_many_arguments)]
pub fn centre_witness(
    data: &Data,
    centres: &[V3],
    r_ref: &M3,
    t_ref: V3,
    spec: &RegionSpec,
    order: &[u32],
    filter_cfg: &TestConfig,
    budget: usize,
) -> Option<Witness> {
    let t_ref = normalize(t_ref);
    let mut far: Vec<(f64, usize)> = centres
        .iter()
        .enumerate()
        .map(|(k, &c)| (rotation_distance(r_ref, &rotation_from_rotvec(c)), k))
        // Far, or a NaN distance (never taken as near).
        .filter(|(d, _)| d.is_nan() || *d > spec.max_rotation)
        .collect();
    far.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    // The farthest half of the budget, the rest spread over the remaining far centres (the farthest ones sit on
    // the region's edge, where few centres reach the level themselves).
    let mut picks: Vec<usize> = far.iter().take(budget / 2).map(|&(_, k)| k).collect();
    let rest = &far[far.len().min(budget / 2)..];
    if !rest.is_empty() {
        let stride = (rest.len() / (budget - budget / 2).max(1)).max(1);
        picks.extend(rest.iter().step_by(stride).take(budget - budget / 2).map(|&(_, k)| k));
    }
    let found: Vec<Option<Witness>> = picks
        .par_iter()
        .map_init(Scratch::new, |s, &k| {
            let r = rotation_from_rotvec(centres[k]);
            if let Outcome::Pruned { .. } = test(data, &r, None, spec.level, order, filter_cfg, s) {
                return None;
            }
            let opt = fixed_rotation_optimum_active(data, &r, Some(spec.level * (1.0 + 1e-6)), 1e-6, order, s)?;
            let cost = exact_cost(data, &r, opt.t);
            (cost <= spec.level).then_some(Witness {
                r,
                t: normalize(opt.t),
                cost,
            })
        })
        .collect();
    found.into_iter().flatten().find(|w| is_far(w, r_ref, t_ref, spec))
}

/// Is the witness beyond a threshold from the reference pose?
pub fn is_far(w: &Witness, r_ref: &M3, t_ref: V3, spec: &RegionSpec) -> bool {
    rotation_distance(r_ref, &w.r) > spec.max_rotation || angle(w.t, normalize(t_ref)) > spec.max_translation
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relpose::cube_test::soundness::scene;
    use crate::relpose::fixed_rotation::exact_cost;
    use crate::relpose::search::test_config;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every sampled pose of a cube that reaches the level has its centre within the cube's translation bound,
    /// and a cube holding such a pose is never excluded.
    #[test]
    fn cube_translation_bound_holds_on_sampled_reaching_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let cfg = test_config(false);
        let (mut checked, mut bounded) = (0, 0);
        for trial in 0..120 {
            let n = rng.gen_range(8..40);
            let fov = [0.4, 1.0, 1.6][trial % 3];
            let (data, r_true) = scene(&mut rng, n, fov, 2e-3);
            let t_true = {
                // scene() puts camera 2's centre along +x scaled; recover it as the best centre at r_true.
                let mut s = Scratch::new();
                let order: Vec<u32> = (0..n as u32).collect();
                match crate::relpose::fixed_rotation::fixed_rotation_optimum(&data, &r_true, None, 1e-9, &order, &mut s)
                {
                    Some(o) => o.t,
                    None => continue,
                }
            };
            let c_true = rotvec_from_rotation(&r_true);
            let cost_true = exact_cost(&data, &r_true, t_true);
            let half = 10f64.powf(rng.gen_range(-4.0..-1.5));
            let off = [
                rng.gen_range(-half..half),
                rng.gen_range(-half..half),
                rng.gen_range(-half..half),
            ];
            let c = sub(c_true, off);
            let level = cost_true * rng.gen_range(1.0..2.0);
            let order: Vec<u32> = (0..n as u32).collect();
            let (mut s, mut cs) = (Scratch::new(), CoupledScratch::new());
            let t_ref = normalize(add(t_true, [0.05, -0.02, 0.01]));
            let verdict = cube_translation(&data, c, half, level, t_ref, &order, &cfg, &mut s, &mut cs);
            // The true pose (inside the cube, cost ≤ level) must be covered.
            assert_ne!(
                verdict,
                CubeTranslation::Excluded,
                "trial {trial}: a cube holding a reaching pose was excluded"
            );
            if let CubeTranslation::Within(bound) = verdict {
                bounded += 1;
                assert!(
                    angle(t_true, t_ref) <= bound,
                    "trial {trial}: true centre outside the bound"
                );
                // Sampled rotations of the cube with their best centres.
                for _ in 0..20 {
                    let d = [
                        rng.gen_range(-half..half),
                        rng.gen_range(-half..half),
                        rng.gen_range(-half..half),
                    ];
                    let r = rotation_from_rotvec(add(c, d));
                    let mut s2 = Scratch::new();
                    if let Some(o) =
                        crate::relpose::fixed_rotation::fixed_rotation_optimum(&data, &r, None, 1e-9, &order, &mut s2)
                    {
                        if exact_cost(&data, &r, o.t) <= level {
                            checked += 1;
                            assert!(
                                angle(o.t, t_ref) <= bound,
                                "trial {trial}: sampled reaching pose outside the bound"
                            );
                        }
                    }
                }
            }
        }
        assert!(bounded > 30, "too few cubes got a translation bound: {bounded}");
        assert!(checked > 30, "too few sampled reaching poses: {checked}");
    }

    #[test]
    fn rotation_extent_covers_the_cube() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let r_ref = rotation_from_rotvec([
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-1.0..1.0),
            ]);
            let c = [
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-2.0..2.0),
                rng.gen_range(-1.0..1.0),
            ];
            let h = 10f64.powf(rng.gen_range(-5.0..-0.5));
            let ext = rotation_extent(&r_ref, &[(c, h)]);
            for k in 0..30 {
                let d = crate::bnb::rotation_bound::cube_offset(&mut rng, h, k);
                let r = rotation_from_rotvec(add(c, d));
                assert!(rotation_distance(&r_ref, &r) <= ext);
            }
        }
    }
}
