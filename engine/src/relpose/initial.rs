//! Initial upper bound: candidate rotations (8-point on bearings, caller's estimates, identity), each scored by
//! its fixed-rotation optimum, then a local L∞ pattern search on the rotation.

use crate::bnb::{cmp_f64, max_error, nan_max};
use crate::geometry::*;
use crate::relpose::cube_test::{Data, Scratch};
use crate::relpose::fixed_rotation::{
    exact_errors, fixed_rotation_optimum_active, fixed_rotation_optimum_cfg, subset, WITNESS_CFG_FAST,
};
use nalgebra::{DMatrix, Matrix3};

/// Rotation candidates from the 8-point algorithm on bearings (needs ≥ 8 correspondences).
/// With v' ∝ R(X − t) and v ∝ X, coplanarity gives v'ᵀ E v = 0 for E = R[t]×.
pub fn eight_point_rotations(data: &Data) -> Vec<M3> {
    let n = data.v.len();
    if n < 8 {
        return vec![];
    }
    let mut a = DMatrix::<f64>::zeros(n, 9);
    for i in 0..n {
        let (v, p) = (data.v[i], data.vp[i]);
        for r in 0..3 {
            for c in 0..3 {
                a[(i, 3 * r + c)] = p[r] * v[c];
            }
        }
    }
    // The null vector of A is the last right singular vector; use AᵀA (9×9) to stay cheap for large N.
    let ata = a.transpose() * &a;
    let eig = ata.symmetric_eigen();
    let mut k = 0;
    for j in 1..9 {
        if eig.eigenvalues[j] < eig.eigenvalues[k] {
            k = j;
        }
    }
    let e = eig.eigenvectors.column(k);
    let em = Matrix3::new(e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8]);
    let svd = em.svd(true, true);
    let (mut u, mut vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    if u.determinant() < 0.0 {
        u = -u;
    }
    if vt.determinant() < 0.0 {
        vt = -vt;
    }
    // E = R[t]× = [Rt]×R, so E = U diag(1,1,0) Vᵀ gives R = U W Vᵀ or U Wᵀ Vᵀ.
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let mut out = vec![];
    for r in [u * w * vt, u * w.transpose() * vt] {
        let m: M3 = [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ];
        out.push(m);
    }
    out
}

/// The initial estimate: the best candidate pose and its cost (the first upper bound).
pub struct Start {
    /// Camera-2 rotation R (cam2_from_cam1).
    pub r: M3,
    /// Camera-2 centre direction c (unit, camera-1 frame); the translation is −R c.
    pub t: V3,
    /// Exact L∞ cost of (r, t), radians.
    pub cost: f64,
}

/// Pattern search on the rotation minimising the fixed-rotation optimum of `data` (the bisection level is the
/// objective). Returns the refined rotation, its witness epipole and level.
pub fn pattern_search(data: &Data, r0: M3, t0: V3, level0: f64, scratch: &mut Scratch) -> (M3, V3, f64) {
    let order: Vec<u32> = (0..data.v.len() as u32).collect();
    // All 26 lattice neighbour directions: the L∞ landscape has ridges that axis steps alone cannot follow.
    let mut dirs: Vec<V3> = vec![];
    for sx in [-1.0, 0.0, 1.0] {
        for sy in [-1.0, 0.0, 1.0] {
            for sz in [-1.0, 0.0, 1.0] {
                if sx != 0.0 || sy != 0.0 || sz != 0.0 {
                    dirs.push(normalize([sx, sy, sz]));
                }
            }
        }
    }
    let (mut r, mut t, mut level) = (r0, t0, level0);
    let mut step = 2e-2;
    let mut local = 0;
    // Steps end at 1e-5 rad and after 600 evaluations: the search refines the upper bound further (its
    // coupled-LP candidates). Measured on the kermit and bundler_et pairs (74, CLI settings): 1e-6 rad and 3,000
    // evaluations cost 2× the initial-estimate time (0.5 s of kermit's 3.2 s) for upper bounds 0.2 % lower in
    // sum and the same statuses. Polling the last successful direction first was measured and dropped: 20 % fewer
    // evaluations, but it walks into other local optima (10 %-outlier pairs at N = 200 / 1000: 2 of 4 no longer
    // reach the 1 % gap in 10 s).
    while step > 1e-5 && local < 600 {
        let mut improved = false;
        for d in &dirs {
            local += 1;
            let r2 = mat_mul(&rotation_from_rotvec(scale(*d, step)), &r);
            // The bisection only needs the precision of the current step (an accepted level is the exact cost of
            // its witness either way): 1e-7 relative once the steps are small, coarser before (measured: ~15 %
            // less initial-estimate time, same upper bounds).
            let tol = (0.1 * step).clamp(1e-7, 1e-2);
            if let Some(opt) = fixed_rotation_optimum_cfg(
                data,
                &r2,
                Some(level * (1.0 - 1e-7)),
                tol,
                &order,
                scratch,
                &WITNESS_CFG_FAST,
            ) {
                if opt.hi < level {
                    r = r2;
                    t = opt.t;
                    level = opt.hi;
                    improved = true;
                    break;
                }
            }
        }
        step *= if improved { 1.5 } else { 0.5 };
    }
    (r, t, level)
}

/// Best candidate rotation, locally refined on an active set of the hardest correspondences (the L∞ optimum
/// depends on few of them); the active set grows until the full data set agrees with it. When the refined best is
/// a little above `target` (the consistency level τ: a search at τ is dear, and real pairs have several basins of
/// near-optimal rotations far apart), the other candidates are refined too, and the first that reaches τ is the
/// start.
pub fn initial_estimate(data: &Data, extra: &[M3], order: &[u32], target: Option<f64>, scratch: &mut Scratch) -> Start {
    let mut cands: Vec<M3> = extra.to_vec();
    cands.extend(eight_point_rotations(data));
    // The identity is only a fallback: scoring it costs a full fixed-rotation optimum, usually far from optimal.
    if cands.is_empty() {
        cands.push(identity());
    }
    let mut best: Option<(usize, V3, f64)> = None;
    for (k, r) in cands.iter().enumerate() {
        let upper = best.as_ref().map(|b| b.2);
        if let Some(opt) = fixed_rotation_optimum_active(data, r, upper, 1e-6, order, scratch) {
            if best.as_ref().is_none_or(|b| opt.hi < b.2) {
                best = Some((k, opt.t, opt.hi));
            }
        }
    }
    let (k_best, t, cost) = best.expect("the identity candidate always has a finite optimum");
    let start = refine(data, cands[k_best], t, cost, scratch);
    let Some(tau) = target else { return start };
    if !(start.cost > tau && start.cost <= OTHER_BASINS_WITHIN * tau) {
        return start;
    }
    for (k, r) in cands.iter().enumerate() {
        if k == k_best {
            continue;
        }
        if let Some(opt) = fixed_rotation_optimum_active(data, r, None, 1e-6, order, scratch) {
            let other = refine(data, *r, opt.t, opt.hi, scratch);
            if other.cost <= tau {
                return other;
            }
        }
    }
    start
}

/// The other candidates are refined only when the best one's refined cost is above τ by at most this factor, and
/// one of them is taken only when it reaches τ (then the search need not decide consistency at all). Measured on
/// sacre_coeur (39 pairs, CLI settings): a pair whose start was 4.45 px against τ = 4 px had a pose of 3.0 px in
/// the RANSAC candidate's basin, 41° away; its consistency stage cost 1.2 s, now 0.09 s in all. Taking any better
/// start instead changed the correspondence order of INCONSISTENT pairs (sorted by the start's errors), up to 48 %
/// more cubes; refining the others at every start above τ doubled the initial estimate's time (0.8 → 1.5 s).
const OTHER_BASINS_WITHIN: f64 = 2.0;

/// The local refinement of one start (r, t) of exact cost `cost`: pattern searches on a growing active set.
fn refine(data: &Data, r: M3, t: V3, cost: f64, scratch: &mut Scratch) -> Start {
    let (mut r, mut t, mut cost) = (r, t, cost);
    let n = data.v.len();
    let mut errors = exact_errors(data, &r, t);
    let mut by_error: Vec<usize> = (0..n).collect();
    by_error.sort_by(|&a, &b| cmp_f64(errors[b], errors[a]));
    let mut active: Vec<usize> = by_error[..n.min(64)].to_vec();
    let mut in_active = vec![false; n];
    for &i in &active {
        in_active[i] = true;
    }
    for _round in 0..6 {
        let sub = subset(data, &active);
        let level0 = active.iter().map(|&i| errors[i]).fold(0.0, nan_max);
        let (r2, _t2, level) = pattern_search(&sub, r, t, level0, scratch);
        // Score the refined rotation on all correspondences.
        let hint: Vec<u32> = active.iter().map(|&i| i as u32).collect();
        let full = match fixed_rotation_optimum_active(data, &r2, None, 1e-7, &hint, scratch) {
            Some(o) => o,
            None => break,
        };
        let e2 = exact_errors(data, &r2, full.t);
        let c2 = max_error(&e2);
        if c2 < cost {
            r = r2;
            t = full.t;
            cost = c2;
            errors = e2.clone();
        }
        // Correspondences outside the active set that the subset optimum violates join it.
        let mut outside: Vec<usize> = (0..n).filter(|&i| !in_active[i] && e2[i] > level).collect();
        outside.sort_by(|&a, &b| cmp_f64(e2[b], e2[a]));
        if outside.is_empty() {
            break;
        }
        for &i in outside.iter().take(32) {
            in_active[i] = true;
            active.push(i);
        }
    }
    Start { r, t, cost }
}
