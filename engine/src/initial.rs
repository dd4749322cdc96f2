//! Initial upper bound: candidate rotations (8-point on bearings, caller's estimates, identity), each scored by
//! its fixed-rotation optimum, then a local L∞ pattern search on the rotation.

use crate::feasibility::{Data, Scratch};
use crate::fixed::{exact_cost, fixed_rotation_optimum};
use crate::geometry::*;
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
        let m: M3 = [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]];
        out.push(m);
    }
    out
}

pub struct Start {
    pub r: M3,
    pub t: V3,
    /// Exact L∞ cost of (r, t), radians.
    pub cost: f64,
    pub candidates_scored: usize,
    pub refine_trials: usize,
}

/// Best candidate rotation, locally refined. `rel_tol` is the bisection precision of the fixed-rotation
/// optimum; the refinement stops below `min_step` radians.
pub fn initial_estimate(data: &Data, extra: &[M3], order: &[u32], scratch: &mut Scratch) -> Start {
    let mut cands: Vec<M3> = extra.to_vec();
    cands.extend(eight_point_rotations(data));
    cands.push(identity());
    let mut best: Option<(M3, V3, f64)> = None;
    for r in &cands {
        let upper = best.as_ref().map(|b| b.2);
        if let Some(opt) = fixed_rotation_optimum(data, r, upper, 1e-6, order, scratch) {
            let cost = exact_cost(data, r, opt.t);
            if best.as_ref().map_or(true, |b| cost < b.2) {
                best = Some((*r, opt.t, cost));
            }
        }
    }
    let (best_r, best_t, mut cost) = best.expect("the identity candidate always has a finite optimum");
    let (mut r, mut t) = (best_r, best_t);
    let mut dirs: Vec<V3> = vec![];
    for k in 0..3 {
        let mut d = [0.0; 3];
        d[k] = 1.0;
        dirs.push(d);
        dirs.push(scale(d, -1.0));
    }
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                dirs.push(normalize([sx, sy, sz]));
            }
        }
    }
    let mut level = cost;
    let mut step = 2e-2;
    let mut trials = 0;
    while step > 1e-8 && trials < 4000 {
        let mut improved = false;
        for d in &dirs {
            trials += 1;
            let r2 = mat_mul(&rotation_from_rotvec(scale(*d, step)), &r);
            // The bisection level `hi` is the refinement's objective (cheap); the exact cost is computed once at
            // the end.
            if let Some(opt) = fixed_rotation_optimum(data, &r2, Some(level * (1.0 - 1e-7)), 1e-7, order, scratch) {
                let c2 = opt.hi;
                if c2 < level {
                    r = r2;
                    t = opt.t;
                    level = c2;
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            step *= 0.5;
        } else {
            step *= 1.5;
        }
    }
    let refined = exact_cost(data, &r, t);
    if refined < cost {
        cost = refined;
    } else {
        (r, t) = (best_r, best_t);
    }
    Start { r, t, cost, candidates_scored: cands.len(), refine_trials: trials }
}
