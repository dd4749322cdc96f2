//! Fixed-rotation problems: exact errors of a pose, and the smallest level a rotation reaches
//! (bisection on the exact-witness LP test).

use crate::bnb::{cmp_f64, max_error, nan_max};
use crate::geometry::*;
use crate::relpose::cube_test::{test, Cuts, Data, Outcome, Scratch, TestConfig};
use crate::relpose::lens::exact_error;
use rayon::prelude::*;

/// Exact per-correspondence errors (radians) of the pose (R, t): camera 2 has rotation R and centre t.
pub fn exact_errors(data: &Data, r: &M3, t: V3) -> Vec<f64> {
    let t = normalize(t);
    (0..data.v.len())
        .into_par_iter()
        .with_min_len(64)
        .map(|i| exact_error(data.v[i], mat_t_vec(r, data.vp[i]), t))
        .collect()
}

/// L∞ cost of a pose: the largest exact error.
pub fn exact_cost(data: &Data, r: &M3, t: V3) -> f64 {
    max_error(&exact_errors(data, r, t))
}

/// Is the pose's exact cost ≤ `level`? The same errors as [`exact_cost`], one correspondence after the other, stopping
/// at the first above the level (a NaN error counts as above, as in the maximum): for bisections on the region's
/// edge, where half of the points scored fail on a few correspondences.
pub fn exact_cost_within(data: &Data, r: &M3, t: V3, level: f64) -> bool {
    let t = normalize(t);
    (0..data.v.len()).all(|i| exact_error(data.v[i], mat_t_vec(r, data.vp[i]), t) <= level)
}

/// The cube-test configuration of the fixed-rotation optimum: exact-hull cuts with up to 60 lazy rounds, every
/// correspondence, the best-separated pivot of 12.
pub const WITNESS_CFG: TestConfig = TestConfig {
    cuts: Cuts::Hull,
    lazy_rounds: 60,
    strip_test: false,
    smart_pivot: true,
    max_constraints: usize::MAX,
    directional: false,
    tips: true,
    pivot_scan: 12,
    directional_prefix: 0,
    coupled_prefix: 0,
    coupled_shrink: 0,
    keep_lenses: false,
    resume: false,
};

/// The optimum over translations at one rotation: a bracket [lo, hi] and a witness epipole.
#[derive(Clone, Copy, Debug)]
pub struct FixedOptimum {
    /// Every level below `lo` was proven unreachable for this rotation (`lo_certified`), radians.
    pub lo: f64,
    /// `lo` is proven (every level below it was shown unreachable).
    pub lo_certified: bool,
    /// A verified witness epipole reaches `hi` (its exact cost is ≤ hi up to the cap inflation).
    pub hi: f64,
    /// The witness epipole (camera-2 centre direction, camera-1 frame) of cost ≤ `hi`.
    pub t: V3,
}

/// Smallest level reachable with rotation R, to relative precision `rel_tol`, searching below `upper`
/// (None: the trivial bound max ∠(v, u)/2). Returns None if nothing below `upper` was found.
///
/// Bisection on the outer LP test: an infeasible level is a proven lower bound (`lo`). A feasible level moves
/// the upper end of the bracket; its LP point is a witness whose *exact* cost is computed, and the best
/// witness gives `hi` (an achieved cost). A witness that the lazy cuts could not push inside every hull never
/// raises `lo` (that would skip the optimum).
pub fn fixed_rotation_optimum(
    data: &Data,
    r: &M3,
    upper: Option<f64>,
    rel_tol: f64,
    order: &[u32],
    scratch: &mut Scratch,
) -> Option<FixedOptimum> {
    fixed_rotation_optimum_cfg(data, r, upper, rel_tol, order, scratch, &WITNESS_CFG)
}

/// Fewer lazy rounds: cheaper, slightly worse witnesses (the local pattern search only needs a descent signal).
pub const WITNESS_CFG_FAST: TestConfig = TestConfig {
    lazy_rounds: 8,
    ..WITNESS_CFG
};

/// [`fixed_rotation_optimum`] with the cube-test configuration `cfg`.
pub fn fixed_rotation_optimum_cfg(
    data: &Data,
    r: &M3,
    upper: Option<f64>,
    rel_tol: f64,
    order: &[u32],
    scratch: &mut Scratch,
    cfg: &TestConfig,
) -> Option<FixedOptimum> {
    let trivial = (0..data.v.len())
        .map(|i| 0.5 * angle(data.v[i], mat_t_vec(r, data.vp[i])))
        .fold(0.0, nan_max);
    let witness_cost = |t: V3| -> f64 {
        let t = normalize(t);
        (0..data.v.len())
            .map(|i| crate::relpose::lens::exact_error(data.v[i], mat_t_vec(r, data.vp[i]), t))
            .fold(0.0, nan_max)
    };
    let mut top = trivial;
    // Witnesses: the LP point at the lowest feasible level, and the lowest one the lazy cuts verified (inside
    // every exact hull). Their exact costs are computed once at the end.
    let mut last: Option<V3> = None;
    let mut verified_w: Option<V3> = None;
    let mut have_trivial = true;
    if let Some(u) = upper {
        if u < trivial {
            top = u;
            have_trivial = false;
        }
    }
    let mut lo = 0.0;
    for _ in 0..100 {
        if top - lo <= rel_tol * top + 1e-15 {
            break;
        }
        let found = have_trivial || last.is_some();
        let mid = if !found && lo == 0.0 {
            top * (1.0 - 0.25 * rel_tol.max(1e-6))
        } else {
            0.5 * (lo + top)
        };
        match test(data, r, None, mid, order, cfg, scratch) {
            Outcome::Feasible { t, verified } => {
                top = mid;
                last = Some(t);
                if verified {
                    verified_w = Some(t);
                }
            }
            Outcome::Pruned { .. } => {
                lo = mid;
                if !found {
                    return None;
                }
            }
        }
    }
    let mut best: Option<(f64, V3)> = if have_trivial {
        Some((trivial, [0.0, 0.0, 1.0]))
    } else {
        None
    };
    for t in [verified_w, last].into_iter().flatten() {
        let c = witness_cost(t);
        if best.is_none_or(|(bc, _)| c < bc) {
            best = Some((c, t));
        }
    }
    let (hi, t) = best?;
    if let Some(u) = upper {
        if hi >= u {
            return None;
        }
    }
    Some(FixedOptimum {
        lo: lo.min(hi),
        lo_certified: true,
        hi,
        t,
    })
}

/// The correspondences `idx` as a data set of their own.
pub fn subset(data: &Data, idx: &[usize]) -> Data {
    Data {
        v: idx.iter().map(|&i| data.v[i]).collect(),
        vp: idx.iter().map(|&i| data.vp[i]).collect(),
    }
}

/// An epipole with which rotation `r` reaches `level` (exact cost ≤ `level`, recomputed on every correspondence), if
/// the LP test finds one at a level just below (1 − 1e-4): one feasibility test per round on an active set (every
/// correspondence up to 96, else the first 64 of `hint`, then the ones its epipole violates) instead of the
/// optimum's bisection (~20 tests a round). None proves nothing (the rotation may reach the level within 1e-4 of it,
/// or need more rounds): for heuristics that look for poses of the region, never for bounds.
pub fn reaching_epipole(data: &Data, r: &M3, level: f64, hint: &[u32], scratch: &mut Scratch) -> Option<V3> {
    let n = data.v.len();
    let target = level * (1.0 - 1e-4);
    let mut in_set = vec![n <= 96; n];
    let mut active: Vec<usize> = if n <= 96 { (0..n).collect() } else { vec![] };
    for &i in hint.iter().take(if n <= 96 { 0 } else { 64 }) {
        if !in_set[i as usize] {
            in_set[i as usize] = true;
            active.push(i as usize);
        }
    }
    for _ in 0..12 {
        let sub = subset(data, &active);
        let order: Vec<u32> = (0..active.len() as u32).collect();
        let Outcome::Feasible { t, .. } = test(&sub, r, None, target, &order, &WITNESS_CFG_FAST, scratch) else {
            return None;
        };
        let t = normalize(t);
        let errs: Vec<f64> = (0..n)
            .map(|i| exact_error(data.v[i], mat_t_vec(r, data.vp[i]), t))
            .collect();
        // A NaN error counts as above the level, as in the maximum.
        let mut viol: Vec<usize> = (0..n).filter(|&i| !(errs[i] <= level)).collect();
        if viol.is_empty() {
            return Some(t);
        }
        viol.retain(|&i| !in_set[i]);
        if viol.is_empty() {
            return None;
        }
        viol.sort_by(|&a, &b| cmp_f64(errs[b], errs[a]));
        for &i in viol.iter().take(32) {
            in_set[i] = true;
            active.push(i);
        }
    }
    None
}

/// The same problem as [`fixed_rotation_optimum`] solved on an active set: the L∞ optimum depends on few
/// correspondences, so the bisection runs on the hardest ones (starting with the first 64 of `hint`) and the
/// witness is checked with exact errors on all of them; violators join the set. `lo` stays a valid lower
/// bound (a subset's optimum never exceeds the full one); `hi` is the witness's exact full cost.
pub fn fixed_rotation_optimum_active(
    data: &Data,
    r: &M3,
    upper: Option<f64>,
    rel_tol: f64,
    hint: &[u32],
    scratch: &mut Scratch,
) -> Option<FixedOptimum> {
    let n = data.v.len();
    if n <= 96 {
        let order: Vec<u32> = (0..n as u32).collect();
        let opt = fixed_rotation_optimum(data, r, upper, rel_tol, &order, scratch)?;
        let hi = exact_cost(data, r, opt.t);
        return Some(FixedOptimum { hi, ..opt });
    }
    let mut in_set = vec![false; n];
    let mut active: Vec<usize> = vec![];
    for &i in hint.iter().take(64) {
        if !in_set[i as usize] {
            in_set[i as usize] = true;
            active.push(i as usize);
        }
    }
    let mut last: Option<FixedOptimum> = None;
    for _ in 0..12 {
        let sub = subset(data, &active);
        let order: Vec<u32> = (0..active.len() as u32).collect();
        let opt = fixed_rotation_optimum(&sub, r, upper, rel_tol, &order, scratch)?;
        let errs = exact_errors(data, r, opt.t);
        let maxe = max_error(&errs);
        let result = FixedOptimum { hi: maxe, ..opt };
        // Keep the witness with the smallest exact full cost seen so far.
        if last.is_none_or(|l| maxe < l.hi) {
            last = Some(result);
        }
        let level = crate::relpose::cube_test::inflate(opt.hi) * (1.0 + 1e-9);
        let mut viol: Vec<usize> = (0..n).filter(|&i| !in_set[i] && errs[i] > level).collect();
        if viol.is_empty() {
            return Some(FixedOptimum {
                lo: opt.lo,
                lo_certified: opt.lo_certified,
                ..last.unwrap_or(result)
            });
        }
        viol.sort_by(|&a, &b| cmp_f64(errs[b], errs[a]));
        for &i in viol.iter().take(32) {
            in_set[i] = true;
            active.push(i);
        }
    }
    // The lower end is only proven for the final set's problem; mark it uncertified at the full level.
    last.map(|l| FixedOptimum {
        lo_certified: false,
        ..l
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression (audit test model, pair (4, 5)): the fixed-rotation optimum returned lo = hi = 0.256 rad as
    /// certified while the given pose reaches 0.00078 rad with that rotation. Cause: the LP declared a 1-D
    /// interval empty from a nearly parallel lazy cut (den ≈ 1e-14, numerator pure rounding); fixed by the
    /// violation/rounding accounting in `Lp2::add` and the lazy-cut slack.
    /// Data: R (row-major), c, then rows (v, v').
    #[test]
    fn fixed_rotation_lower_end_is_below_an_achieved_cost() {
        let s = include_str!("../../testdata/fixed_rotation_regression.txt");
        let rows: Vec<Vec<f64>> = s
            .lines()
            .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
            .collect();
        let m = &rows[0];
        let r = [[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]];
        let c = [rows[1][0], rows[1][1], rows[1][2]];
        let data = Data {
            v: rows[2..].iter().map(|x| normalize([x[0], x[1], x[2]])).collect(),
            vp: rows[2..].iter().map(|x| normalize([x[3], x[4], x[5]])).collect(),
        };
        let achieved = exact_cost(&data, &r, c);
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let opt = fixed_rotation_optimum(&data, &r, None, 1e-9, &order, &mut Scratch::new()).unwrap();
        assert!(opt.lo <= achieved, "lo {} above the achieved cost {}", opt.lo, achieved);
        assert!(opt.hi <= achieved * (1.0 + 1e-9));
        assert!(exact_cost(&data, &r, opt.t) <= opt.hi * (1.0 + 1e-9));
    }

    /// `reaching_epipole` on random scenes (few to many correspondences, the active set grown past 96): what it
    /// returns has exact cost ≤ the level, never for a level below the rotation's optimum, and it finds an epipole
    /// for nearly every level above it.
    #[test]
    fn reaching_epipole_returns_only_epipoles_within_the_level() {
        use crate::relpose::cube_test::soundness::scene;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut asked, mut found) = (0, 0);
        for trial in 0..24 {
            let n = [20, 150, 400][trial % 3];
            let (data, r0) = scene(&mut rng, n, [0.4, 1.0][trial % 2], 2e-3);
            let order: Vec<u32> = (0..n as u32).collect();
            let mut s = Scratch::new();
            for _ in 0..4 {
                let d = [
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                ];
                let r = mat_mul(
                    &rotation_from_rotvec(scale(normalize(d), rng.gen_range(0.0..0.02))),
                    &r0,
                );
                let opt = fixed_rotation_optimum(&data, &r, None, 1e-9, &order, &mut s).unwrap();
                for f in [0.99, 1.002, 1.05, 1.5] {
                    let level = opt.lo * f;
                    let got = reaching_epipole(&data, &r, level, &order, &mut s);
                    if let Some(t) = got {
                        assert!(
                            exact_cost(&data, &r, t) <= level,
                            "trial {trial}: an epipole above the level"
                        );
                    }
                    if f < 1.0 {
                        assert!(got.is_none(), "trial {trial}: an epipole below the proven optimum");
                    } else {
                        asked += 1;
                        found += usize::from(got.is_some());
                    }
                }
            }
        }
        assert!(found * 10 >= asked * 9, "found {found} of {asked}");
    }
}
