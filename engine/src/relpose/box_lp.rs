//! The coupled test's LP over a box (docs/method.md §3.4): rows c·z ≥ β in z = (x', y', s1, s2, s3) ∈ [−1, 1]⁵,
//! multipliers from our own revised simplex on the dual, and the Farkas check with rounding allowances that alone
//! decides infeasibility.

/// One row c·z ≥ β of the coupled LP, z = (x', y', s1, s2, s3) ∈ [−1, 1]⁵.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    /// Coefficients c.
    pub c: [f64; 5],
    /// Right-hand side β.
    pub beta: f64,
}

/// What the box LP decided (the tests' reading of a solve; the coupled test calls the parts itself).
#[cfg(test)]
#[derive(Debug, PartialEq, Eq)]
pub enum LpAnswer {
    /// Infeasible, proven by a Farkas certificate our own check accepted.
    VerifiedInfeasible,
    /// The dual simplex found multipliers, the certificate did not verify.
    Unverified,
    /// Feasible or unsolved.
    Other,
}

/// Feasibility of {c_j·z ≥ β_j, z ∈ [−1, 1]⁵}: multipliers from [`dual_simplex`], infeasibility only when
/// [`verify_box_lp`] accepts them.
#[cfg(test)]
pub fn solve_box_lp(rows: &[Row]) -> LpAnswer {
    match dual_simplex(rows).lambdas {
        Some(l) if verify_box_lp(rows, &l) => LpAnswer::VerifiedInfeasible,
        Some(_) => LpAnswer::Unverified,
        None => LpAnswer::Other,
    }
}

/// LU factorisation with partial pivoting of a 6×6 basis matrix, PB = LU (L unit lower, stored below the
/// diagonal; U on and above it): one factorisation serves the three solves of a simplex iteration (the basic
/// solution, the duals and the entering column), which had each eliminated from scratch (a sixth of the search
/// time on small synthetic pairs, perf).
struct Lu6 {
    a: [[f64; 6]; 6],
    perm: [usize; 6],
}

impl Lu6 {
    /// None when a pivot is at most 1e-14 in magnitude (numerically singular).
    fn factor(b: &[[f64; 6]; 6]) -> Option<Lu6> {
        let mut a = *b;
        let mut perm = [0, 1, 2, 3, 4, 5];
        for col in 0..6 {
            let piv = (col..6).max_by(|&i, &j| crate::bnb::cmp_f64(a[i][col].abs(), a[j][col].abs()))?;
            if !(a[piv][col].abs() > 1e-14) {
                return None;
            }
            a.swap(col, piv);
            perm.swap(col, piv);
            for i in col + 1..6 {
                let f = a[i][col] / a[col][col];
                a[i][col] = f;
                if f != 0.0 {
                    for k in col + 1..6 {
                        a[i][k] -= f * a[col][k];
                    }
                }
            }
        }
        Some(Lu6 { a, perm })
    }

    /// x with B x = r.
    fn solve(&self, r: [f64; 6]) -> [f64; 6] {
        let a = &self.a;
        let mut x = self.perm.map(|p| r[p]);
        for i in 1..6 {
            for k in 0..i {
                x[i] -= a[i][k] * x[k];
            }
        }
        for i in (0..6).rev() {
            for k in i + 1..6 {
                x[i] -= a[i][k] * x[k];
            }
            x[i] /= a[i][i];
        }
        x
    }

    /// y with Bᵀ y = c (Bᵀ = Uᵀ Lᵀ P).
    fn solve_transposed(&self, c: [f64; 6]) -> [f64; 6] {
        let a = &self.a;
        let mut w = c;
        for i in 0..6 {
            for k in 0..i {
                w[i] -= a[k][i] * w[k];
            }
            w[i] /= a[i][i];
        }
        for i in (0..6).rev() {
            for k in i + 1..6 {
                w[i] -= a[k][i] * w[k];
            }
        }
        let mut y = [0.0; 6];
        for (i, &p) in self.perm.iter().enumerate() {
            y[p] = w[i];
        }
        y
    }
}

/// A standard-form LP  min Σ cost(j)·x_j  s.t.  Σ column(j)·x_j = rhs, x ≥ 0  with six equality rows, by
/// columns: the dual problems of the box LP.
trait Columns {
    fn count(&self) -> usize;
    fn column(&self, j: usize) -> [f64; 6];
    fn cost(&self, j: usize) -> f64;
}

/// Where a run of [`revised_simplex`] ended.
struct SimplexEnd {
    /// The basis of lowest objective met (objective, basis, basic solution), if any factored.
    best: Option<(f64, [usize; 6], [f64; 6])>,
    /// The last basis (to warm-start a larger LP).
    last: [usize; 6],
    /// The simplex multipliers y at an optimum (None when the run stopped before one).
    optimal_y: Option<[f64; 6]>,
    /// `accept` stopped the run at `best`.
    accepted: bool,
}

/// The revised simplex method (Dantzig's rule, Bland's after 100 iterations, at most 200), from a primal feasible
/// `basis`; `cold` replaces it once if it cannot be factored. `accept` sees every basis that lowers the objective
/// and may stop the run there. None when no basis could be factored.
fn revised_simplex(
    p: &impl Columns,
    rhs: [f64; 6],
    mut basis: [usize; 6],
    cold: Option<[usize; 6]>,
    mut accept: impl FnMut(&[usize; 6], &[f64; 6], f64) -> bool,
) -> Option<SimplexEnd> {
    let ncol = p.count();
    let mut cold = cold;
    let mut best: Option<(f64, [usize; 6], [f64; 6])> = None;
    let mut optimal_y = None;
    for iter in 0..200 {
        let mut bm = [[0.0; 6]; 6];
        for (q, &j) in basis.iter().enumerate() {
            let a = p.column(j);
            for i in 0..6 {
                bm[i][q] = a[i];
            }
        }
        let Some(lu) = Lu6::factor(&bm) else {
            if let Some(c) = cold.take() {
                basis = c;
                continue;
            }
            return None;
        };
        cold = None;
        let xb = lu.solve(rhs);
        let obj: f64 = basis.iter().zip(xb.iter()).map(|(&j, &x)| p.cost(j) * x).sum();
        if best.as_ref().is_none_or(|(o, _, _)| obj < *o) {
            best = Some((obj, basis, xb));
            if accept(&basis, &xb, obj) {
                return Some(SimplexEnd {
                    best,
                    last: basis,
                    optimal_y: None,
                    accepted: true,
                });
            }
        }
        // Duals y: Bᵀ y = c_B.
        let y = lu.solve_transposed(basis.map(|j| p.cost(j)));
        // Entering column: most negative reduced cost (Bland's smallest index after many iterations).
        let bland = iter > 100;
        let mut enter: Option<(usize, f64)> = None;
        for j in 0..ncol {
            if basis.contains(&j) {
                continue;
            }
            let a = p.column(j);
            let r = p.cost(j) - (0..6).map(|i| y[i] * a[i]).sum::<f64>();
            if r < -1e-12 && (enter.is_none_or(|(_, rb)| r < rb) || (bland && enter.is_none())) {
                enter = Some((j, r));
                if bland {
                    break;
                }
            }
        }
        let Some((je, _)) = enter else {
            optimal_y = Some(y);
            break;
        };
        let d = lu.solve(p.column(je));
        let mut leave: Option<(usize, f64)> = None;
        for i in 0..6 {
            if d[i] > 1e-12 {
                let ratio = xb[i].max(0.0) / d[i];
                if leave.is_none_or(|(_, rb)| ratio < rb) {
                    leave = Some((i, ratio));
                }
            }
        }
        let Some((il, _)) = leave else { break };
        basis[il] = je;
    }
    Some(SimplexEnd {
        best,
        last: basis,
        optimal_y,
        accepted: false,
    })
}

/// The box LP's rows as dual columns: λ_j (row j scaled to unit ∞-norm: a positive scaling of a row scales its
/// multiplier back), then μ⁺_k, μ⁻_k (columns ±e_k, k < 5, cost 1), then the bound problem's θ when `objective`
/// is given. The sixth row is Σλ = 1 for the feasibility dual, θ = 1 for the bound dual.
struct DualColumns {
    /// Row j's column and cost, scaled (computed once: the pricing of every simplex iteration reads them all).
    columns: Vec<([f64; 6], f64)>,
    scale_of: Vec<f64>,
    objective: Option<[f64; 5]>,
}

impl DualColumns {
    fn new(rows: &[Row], objective: Option<[f64; 5]>) -> Self {
        let scale_of: Vec<f64> = rows
            .iter()
            .map(|r| 1.0 / r.c.iter().fold(r.beta.abs(), |acc, x| acc.max(x.abs())).max(1e-300))
            .collect();
        let last = if objective.is_some() { 0.0 } else { 1.0 };
        let columns = rows
            .iter()
            .zip(&scale_of)
            .map(|(r, &s)| {
                let c = r.c;
                ([c[0] * s, c[1] * s, c[2] * s, c[3] * s, c[4] * s, last], -r.beta * s)
            })
            .collect();
        DualColumns {
            columns,
            scale_of,
            objective,
        }
    }
    /// The multipliers λ of a basis (unscaled; box and θ multipliers dropped).
    fn multipliers(&self, basis: &[usize; 6], xb: &[f64; 6]) -> Vec<f64> {
        let m = self.columns.len();
        let mut l = vec![0.0; m];
        for (&j, &x) in basis.iter().zip(xb.iter()) {
            if j < m {
                l[j] = x.max(0.0) * self.scale_of[j];
            }
        }
        l
    }
}

impl Columns for DualColumns {
    fn count(&self) -> usize {
        self.columns.len() + 10 + usize::from(self.objective.is_some())
    }
    #[inline]
    fn column(&self, j: usize) -> [f64; 6] {
        let m = self.columns.len();
        if j < m {
            self.columns[j].0
        } else if j < m + 10 {
            let k = (j - m) / 2;
            let mut a = [0.0; 6];
            a[k] = if (j - m).is_multiple_of(2) { 1.0 } else { -1.0 };
            a
        } else {
            let e = self.objective.unwrap_or([0.0; 5]);
            [e[0], e[1], e[2], e[3], e[4], 1.0]
        }
    }
    #[inline]
    fn cost(&self, j: usize) -> f64 {
        let m = self.columns.len();
        if j < m {
            self.columns[j].1
        } else if j < m + 10 {
            1.0
        } else {
            0.0
        }
    }
}

/// Multipliers λ ≥ 0 that make max over the box of Σλ_j(c_j·z − β_j) as negative as possible, if some make it
/// negative: the dual LP  min Σ_k(μ⁺_k + μ⁻_k) − Σ_j λ_j β_j  s.t.  Σ_j λ_j c_j + μ⁺ − μ⁻ = 0, Σ_j λ_j = 1,
/// λ, μ ≥ 0 (6 equality rows), by the revised simplex method from the basis {λ_0, the five μ cancelling c_0}.
/// A heuristic: its answer is only trusted after [`verify_box_lp`]. At an optimum with a non-negative value the
/// system is (numerically) feasible and the dual of this LP, max_z min_j (c_j·z − β_j) over the box, has its
/// maximiser at z = −y[0..5] (y the simplex multipliers): returned as `point`.
pub fn dual_simplex(rows: &[Row]) -> DualAnswer {
    dual_simplex_from(rows, None)
}

/// [`dual_simplex`] started from the final basis of an earlier solve on a prefix of `rows` (the coupled test's
/// prefix LP): its columns are columns of this LP too, so the basis stays primal feasible and the solve goes on
/// where the prefix ended instead of from {λ_0, μ}.
pub fn dual_simplex_from(rows: &[Row], warm: Option<&WarmBasis>) -> DualAnswer {
    let none = DualAnswer {
        lambdas: None,
        point: None,
        basis: None,
    };
    let m = rows.len();
    if m == 0 {
        return none;
    }
    let cols = DualColumns::new(rows, None);
    // Initial basis: λ_0 = 1 and μ∓_k = ±c_0k; or the prefix's, its box columns renumbered after this LP's rows
    // (given up for the first one if it cannot be factored).
    let a0 = cols.column(0);
    let mut cold = [0usize; 6];
    for k in 0..5 {
        cold[k] = m + 2 * k + if a0[k] > 0.0 { 1 } else { 0 };
    }
    let (start, fallback) = match warm {
        Some(w) if w.rows <= m => (w.basis.map(|j| if j < w.rows { j } else { j - w.rows + m }), Some(cold)),
        _ => (cold, None),
    };
    // Any basis of negative objective is a Farkas certificate: stop at the first one that verifies (measured on
    // real pairs: found at iteration ~5 of ~8 on average); one that does not verify is improved on as before.
    let mut found = None;
    let end = revised_simplex(&cols, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0], start, fallback, |b, xb, obj| {
        if obj < 0.0 {
            let l = cols.multipliers(b, xb);
            if verify_box_lp(rows, &l) {
                found = Some(l);
                return true;
            }
        }
        false
    });
    let Some(end) = end else { return none };
    if end.accepted {
        return DualAnswer {
            lambdas: found,
            point: None,
            basis: None,
        };
    }
    let last = WarmBasis {
        basis: end.last,
        rows: m,
    };
    match end.best {
        Some((o, b, x)) if o < 0.0 => DualAnswer {
            lambdas: Some(cols.multipliers(&b, &x)),
            point: None,
            basis: Some(last),
        },
        _ => DualAnswer {
            lambdas: None,
            // Optimal: the dual of this LP is max y5 subject to c_j·(−y[0..5]) − β_j ≥ y5, |y_k| ≤ 1.
            point: end.optimal_y.map(|y| [0, 1, 2, 3, 4].map(|k| (-y[k]).clamp(-1.0, 1.0))),
            basis: Some(last),
        },
    }
}

/// A proven upper bound on e·z over the box LP's feasible set {c_j·z ≥ β_j, z ∈ [−1, 1]⁵}, at most 1 for a unit
/// coordinate vector e (docs/method.md §3.4, "A smaller box"). For any λ ≥ 0 and feasible z,
/// e·z ≤ e·z + Σλ_j(c_j·z − β_j) ≤ ‖e + Σλ_j c_j‖₁ − Σλ_jβ_j; the multipliers come from the simplex method on the
/// LP's dual (min Σ(μ⁺ + μ⁻) − Σλ_jβ_j s.t. Σλ_j c_j + μ⁺ − μ⁻ + θe = 0, θ = 1, started from θ and the μ that
/// cancel e: the bound 1), and the bound is evaluated with an allowance for its rounding, like
/// [`verify_box_lp`]. Any multipliers give a valid bound; the simplex only makes it tight.
pub fn upper_bound_of(rows: &[Row], e: [f64; 5]) -> f64 {
    let m = rows.len();
    let cols = DualColumns::new(rows, Some(e));
    let mut start = [0usize; 6];
    for k in 0..5 {
        start[k] = m + 2 * k + if e[k] > 0.0 { 1 } else { 0 };
    }
    start[5] = m + 10;
    let trivial = e.iter().map(|x| x.abs()).sum::<f64>();
    let end = revised_simplex(&cols, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0], start, None, |_, _, _| false);
    let Some(end) = end else {
        return trivial;
    };
    let Some((_, b, xb)) = end.best else {
        return trivial;
    };
    let (value, err, _) = box_maximum(rows, &cols.multipliers(&b, &xb), e);
    if value.is_finite() {
        (value + err).min(trivial)
    } else {
        trivial
    }
}

/// The basis a solve ended with, over an LP of `rows` rows (indices ≥ `rows` are the box multipliers).
#[derive(Clone, Copy, Debug)]
pub struct WarmBasis {
    basis: [usize; 6],
    rows: usize,
}

/// Result of [`dual_simplex`]: multipliers with a negative value (to be verified), or the LP's most feasible point.
pub struct DualAnswer {
    /// Multipliers of an infeasibility certificate (not yet verified), if found.
    pub lambdas: Option<Vec<f64>>,
    /// Otherwise the LP's most feasible point, if any.
    pub point: Option<[f64; 5]>,
    /// The final basis, to warm-start a solve of a larger LP (None after a verified certificate).
    pub basis: Option<WarmBasis>,
}

const U: f64 = f64::EPSILON; // unit roundoff ×2, deliberately generous

/// Farkas check (docs/method.md §3.4): with λ ≥ 0, every feasible z has Σλ_j(c_j·z − β_j) ≥ 0; the maximum of
/// that sum over the box is ‖Σλ_j c_j‖₁ − Σλ_j β_j, so a negative maximum (beyond the rounding of its
/// evaluation) proves that no z of the box satisfies every row.
pub fn verify_box_lp(rows: &[Row], lambdas: &[f64]) -> bool {
    if rows.len() != lambdas.len() || lambdas.iter().any(|l| !(l.is_finite() && *l >= 0.0)) {
        return false;
    }
    let (value, err, mag) = box_maximum(rows, lambdas, [0.0; 5]);
    value.is_finite() && value + err + 1e-300 < 0.0 && mag > 0.0
}

/// The maximum over the box of e·z + Σλ_j(c_j·z − β_j), i.e. ‖e + Σλ_j c_j‖₁ − Σλ_jβ_j, as evaluated; a bound on
/// the rounding of that evaluation (4(m + 8)·u times the sum of the magnitudes it adds); and that sum.
fn box_maximum(rows: &[Row], lambdas: &[f64], e: [f64; 5]) -> (f64, f64, f64) {
    let mut c = e;
    let (mut d, mut mag) = (0.0f64, e.iter().map(|x| x.abs()).sum::<f64>());
    for (r, &l) in rows.iter().zip(lambdas) {
        if l == 0.0 {
            continue;
        }
        for q in 0..5 {
            c[q] += l * r.c[q];
            mag += (l * r.c[q]).abs();
        }
        d += l * r.beta;
        mag += (l * r.beta).abs();
    }
    let value = c.iter().map(|x| x.abs()).sum::<f64>() - d;
    (value, 4.0 * (rows.len() as f64 + 8.0) * U * mag, mag)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The basis factorisation against nalgebra's LU: both solves, on random and badly scaled matrices (and a
    /// singular one refused).
    #[test]
    fn lu6_solves_match_nalgebra() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        for k in 0..2000 {
            let mut b = [[0.0; 6]; 6];
            for row in b.iter_mut() {
                for x in row.iter_mut() {
                    // Simplex bases mix unit columns (the box multipliers) with dense ones.
                    *x = if k % 3 == 0 && rng.gen_bool(0.5) {
                        0.0
                    } else {
                        rng.gen_range(-1.0..1.0)
                    };
                }
            }
            if k % 3 == 0 {
                for i in 0..6 {
                    b[i][i] = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                }
            }
            let r: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
            let m = nalgebra::Matrix6::from_fn(|i, j| b[i][j]);
            let rv = nalgebra::Vector6::from_column_slice(&r);
            let (Some(x_ref), Some(y_ref)) = (m.lu().solve(&rv), m.transpose().lu().solve(&rv)) else {
                continue;
            };
            let Some(lu) = Lu6::factor(&b) else {
                assert!(m.determinant().abs() < 1e-10, "a regular matrix refused");
                continue;
            };
            let (x, y) = (lu.solve(r), lu.solve_transposed(r));
            let tol = 1e-9 * (1.0 + x_ref.amax().max(y_ref.amax()));
            for i in 0..6 {
                assert!((x[i] - x_ref[i]).abs() <= tol, "B x = r: {} vs {}", x[i], x_ref[i]);
                assert!((y[i] - y_ref[i]).abs() <= tol, "Bᵀ y = r: {} vs {}", y[i], y_ref[i]);
            }
        }
        let mut singular = [[1.0; 6]; 6];
        singular[0][0] = 2.0;
        assert!(Lu6::factor(&singular).is_none());
    }

    /// The Farkas check never accepts a certificate for a box LP that has a feasible point (random rows built
    /// around a known point, random multipliers and the dual simplex's own).
    #[test]
    fn verifier_never_accepts_a_feasible_system() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..2000 {
            let z0: Vec<f64> = (0..5).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let m = rng.gen_range(3..30);
            let rows: Vec<Row> = (0..m)
                .map(|_| {
                    let c = [0; 5].map(|_| rng.gen_range(-1.0..1.0));
                    let v: f64 = (0..5).map(|q| c[q] * z0[q]).sum();
                    Row {
                        c,
                        beta: v - rng.gen_range(0.0..1e-3),
                    }
                })
                .collect();
            let l: Vec<f64> = (0..m).map(|_| rng.gen_range(0.0..1.0)).collect();
            assert!(!verify_box_lp(&rows, &l));
            assert_ne!(solve_box_lp(&rows), LpAnswer::VerifiedInfeasible);
        }
    }

    /// The bound on e·z never cuts off a feasible point (random systems around known points of the box), and it
    /// is the LP's maximum on two-variable systems, against an independent vertex enumeration.
    #[test]
    fn upper_bound_holds_and_is_tight() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for case in 0..3000 {
            let two_d = case % 2 == 0;
            let active = if two_d { 2 } else { 5 };
            let pts: Vec<[f64; 5]> = (0..4)
                .map(|_| {
                    let mut z = [0.0; 5];
                    for q in 0..active {
                        z[q] = rng.gen_range(-1.0..1.0);
                    }
                    z
                })
                .collect();
            let m = rng.gen_range(1..25);
            let rows: Vec<Row> = (0..m)
                .map(|_| {
                    let mut c = [0.0; 5];
                    for q in 0..active {
                        c[q] = rng.gen_range(-1.0..1.0) * 10f64.powi(rng.gen_range(-3..3));
                    }
                    let lowest = pts
                        .iter()
                        .map(|z| (0..5).map(|q| c[q] * z[q]).sum::<f64>())
                        .fold(f64::INFINITY, f64::min);
                    Row {
                        c,
                        beta: lowest - rng.gen_range(0.0..1e-2) * c.iter().map(|x| x.abs()).sum::<f64>(),
                    }
                })
                .collect();
            let q = rng.gen_range(0..active);
            let sign = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let mut e = [0.0; 5];
            e[q] = sign;
            let ub = upper_bound_of(&rows, e);
            let best_point = pts.iter().map(|z| sign * z[q]).fold(f64::NEG_INFINITY, f64::max);
            assert!(
                ub >= best_point,
                "case {case}: bound {ub} below the feasible {best_point}"
            );
            assert!(ub <= 1.0);
            if two_d {
                // Vertices of {rows, box} in (z0, z1): pairwise intersections of the boundary lines.
                let mut lines: Vec<([f64; 2], f64)> = rows.iter().map(|r| ([r.c[0], r.c[1]], r.beta)).collect();
                for (a, b) in [
                    ([1.0, 0.0], -1.0),
                    ([-1.0, 0.0], -1.0),
                    ([0.0, 1.0], -1.0),
                    ([0.0, -1.0], -1.0),
                ] {
                    lines.push((a, b));
                }
                let mut exact = f64::NEG_INFINITY;
                for i in 0..lines.len() {
                    for j in i + 1..lines.len() {
                        let ((a, b), (c, d)) = (lines[i], lines[j]);
                        let det = a[0] * c[1] - a[1] * c[0];
                        if det.abs() < 1e-12 {
                            continue;
                        }
                        let x = (b * c[1] - a[1] * d) / det;
                        let y = (a[0] * d - b * c[0]) / det;
                        let ok = lines
                            .iter()
                            .all(|(g, h)| g[0] * x + g[1] * y >= h - 1e-9 * (1.0 + h.abs()));
                        if ok {
                            exact = exact.max(sign * if q == 0 { x } else { y });
                        }
                    }
                }
                assert!(
                    (ub - exact).abs() <= 1e-7,
                    "case {case}: bound {ub}, LP maximum {exact}"
                );
            }
        }
    }

    /// An infeasible system (two opposite rows) is proven infeasible.
    #[test]
    fn infeasible_box_lp_is_proven() {
        let rows = [
            Row {
                c: [1.0, 0.5, 0.0, 0.0, 0.2],
                beta: 0.3,
            },
            Row {
                c: [-1.0, -0.5, 0.0, 0.0, -0.2],
                beta: 0.1,
            },
        ];
        assert_eq!(solve_box_lp(&rows), LpAnswer::VerifiedInfeasible);
        let rows = [Row {
            c: [1.0, 0.0, 0.0, 0.0, 0.0],
            beta: 1.5,
        }];
        assert_eq!(solve_box_lp(&rows), LpAnswer::VerifiedInfeasible);
    }
}
