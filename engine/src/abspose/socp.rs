//! Angle-cone feasibility problems for the camera pose (docs/method.md §9), solved with clarabel.
//!
//! A system of constraints ∠(w_i, y_i) ≤ α_i with y_i = x_i + δr × x_i − c, unknowns c ∈ ℝ³ and (optionally)
//! δr ∈ ℝ³ with |δr| ≤ τ. Each constraint is the second-order cone (sin α·w·y, cos α·e1·y, cos α·e2·y) ∈ Q³
//! ((w, e1, e2) orthonormal); δr = τ·s and the ball is (1, s) ∈ Q⁴.
//!
//! clarabel's answer is a hint, never a proof (`../shared/docs/pitfalls.md` §7): an infeasibility is only
//! reported as *verified* when [`verify_infeasible`] checks a Farkas certificate built from clarabel's dual
//! solution, with explicit allowances for floating-point rounding. Everything else keeps the cube alive.

use crate::geometry::*;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// ∠(w, x + δr × x − c) ≤ alpha, with w a unit vector and alpha < π/2.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AngleConstraint {
    /// The cone's axis: the bearing v_i turned to world orientation, Rᵀv_i (unit; R = R̄ in a cube test).
    pub w: V3,
    /// The world point X_i (in the frame of the data, normalised in the search).
    pub x: V3,
    /// The cone's half-angle, radians (the level plus any widening), < π/2.
    pub alpha: f64,
}

/// clarabel's answer to one angle-cone system, with our own verdict on its infeasibility certificate.
#[derive(Clone, Debug)]
pub(crate) enum SocpAnswer {
    /// clarabel found a point (c, δr) (δr = 0 without a ball). Not a proof of anything: callers check it.
    Feasible {
        /// The centre unknown (C', or C without a ball), in the frame of the constraints' points.
        c: V3,
        /// The rotation step δr, radians (angle-axis).
        dr: V3,
    },
    /// Infeasible, with a Farkas certificate that [`verify_infeasible`] accepted.
    VerifiedInfeasible,
    /// Anything else (reduced accuracy, unverifiable certificate, iteration limit, numerical error).
    Undecided,
}

fn frame(w: V3) -> (V3, V3) {
    let e1 = normalize(any_perpendicular(w));
    let e2 = cross(w, e1);
    (e1, e2)
}

/// Solve the feasibility problem. `ball`: Some(τ) makes δr an unknown with |δr| ≤ τ (first-order bound);
/// None fixes δr = 0 (zeroth order, fixed rotation).
pub(crate) fn solve(cons: &[AngleConstraint], ball: Option<f64>) -> SocpAnswer {
    if cons.is_empty() {
        return SocpAnswer::Feasible {
            c: [0.0; 3],
            dr: [0.0; 3],
        };
    }
    let n = if ball.is_some() { 6 } else { 3 };
    let m = 3 * cons.len() + if ball.is_some() { 4 } else { 0 };
    let (mut ri, mut ci, mut vals) = (
        Vec::with_capacity(m * 6),
        Vec::with_capacity(m * 6),
        Vec::with_capacity(m * 6),
    );
    let mut b = vec![0.0; m];
    let mut rows_t: Vec<[V3; 3]> = Vec::with_capacity(cons.len());
    for (k, con) in cons.iter().enumerate() {
        let (sa, ca) = con.alpha.sin_cos();
        let (e1, e2) = frame(con.w);
        let t = [scale(con.w, sa), scale(e1, ca), scale(e2, ca)];
        for (j, tj) in t.iter().enumerate() {
            let row = 3 * k + j;
            // s = t·(x + δr × x − c) = t·x − t·c + δr·(x × t), and s = b − A z: A = (t, t × x), b = t·x.
            b[row] = dot(*tj, con.x);
            for q in 0..3 {
                ri.push(row);
                ci.push(q);
                vals.push(tj[q]);
            }
            if let Some(tau) = ball {
                // δr = τ·s with |s| ≤ 1: the scaled unknown keeps the ball well conditioned for any τ.
                let g = cross(*tj, con.x);
                for q in 0..3 {
                    ri.push(row);
                    ci.push(3 + q);
                    vals.push(tau * g[q]);
                }
            }
        }
        rows_t.push(t);
    }
    let mut cones: Vec<SupportedConeT<f64>> = vec![SupportedConeT::SecondOrderConeT(3); cons.len()];
    if ball.is_some() {
        let r0 = 3 * cons.len();
        b[r0] = 1.0;
        for q in 0..3 {
            ri.push(r0 + 1 + q);
            ci.push(3 + q);
            vals.push(-1.0);
        }
        cones.push(SupportedConeT::SecondOrderConeT(4));
    }
    let a = CscMatrix::new_from_triplets(m, n, ri, ci, vals);
    let p = CscMatrix::<f64>::zeros((n, n));
    let q = vec![0.0; n];
    let settings = match DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(80)
        .presolve_enable(false)
        .build()
    {
        Ok(s) => s,
        Err(_) => return SocpAnswer::Undecided,
    };
    let mut solver = match DefaultSolver::new(&p, &q, &a, &b, &cones, settings) {
        Ok(s) => s,
        Err(_) => return SocpAnswer::Undecided,
    };
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &sol.x;
            if x.iter().any(|v| !v.is_finite()) {
                return SocpAnswer::Undecided;
            }
            let dr = match ball {
                Some(tau) => [tau * x[3], tau * x[4], tau * x[5]],
                None => [0.0; 3],
            };
            SocpAnswer::Feasible {
                c: [x[0], x[1], x[2]],
                dr,
            }
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            // λ_i = T_iᵀ z_i: the multiplier of constraint i in world coordinates.
            let lambdas: Vec<V3> = rows_t
                .iter()
                .enumerate()
                .map(|(k, t)| {
                    let z = &sol.z[3 * k..3 * k + 3];
                    add(add(scale(t[0], z[0]), scale(t[1], z[1])), scale(t[2], z[2]))
                })
                .collect();
            if verify_infeasible(cons, ball.unwrap_or(0.0), &lambdas) {
                SocpAnswer::VerifiedInfeasible
            } else {
                SocpAnswer::Undecided
            }
        }
        _ => SocpAnswer::Undecided,
    }
}

const U: f64 = f64::EPSILON; // unit roundoff ×2, deliberately generous

/// Check a Farkas certificate of infeasibility (docs/method.md §9.3). Given multipliers λ_i (any vectors; they
/// are first pulled into the dual cones K_i* = {λ : ∠(λ, w_i) ≤ π/2 − α_i}), the system is infeasible if
/// Σ λ_i = 0 and Σ λ_i·x_i + τ·|Σ x_i × λ_i| < 0 (then Σ λ_i·y_i < 0 for every c and every |δr| ≤ τ, while every
/// feasible point has λ_i·y_i ≥ 0 for all i). Σ λ_i = 0 is made exact by *defining* λ_k = −Σ_{i≠k} λ_i for a
/// pivot k; its cone membership and the sign of the objective are then checked with rounding allowances.
pub(crate) fn verify_infeasible(cons: &[AngleConstraint], tau: f64, lambdas: &[V3]) -> bool {
    let n = cons.len();
    if n == 0 || lambdas.len() != n || !(tau >= 0.0) {
        return false;
    }
    // Pull each multiplier into its dual cone (shrunk by a relative 1e-9 so rounding cannot push it out).
    let mut mu: Vec<V3> = Vec::with_capacity(n);
    let mut margin: Vec<f64> = Vec::with_capacity(n);
    for (con, &l) in cons.iter().zip(lambdas) {
        if !l.iter().all(|v| v.is_finite()) || !(con.alpha < std::f64::consts::FRAC_PI_2) || !(con.alpha >= 0.0) {
            return false;
        }
        let a = dot(l, con.w);
        if a <= 0.0 {
            mu.push([0.0; 3]);
            margin.push(0.0);
            continue;
        }
        let perp = axpy(-a, con.w, l);
        let pn = norm(perp);
        let (sa, ca) = con.alpha.sin_cos();
        let cot = ca / sa.max(1e-300);
        let lim = a * cot * (1.0 - 1e-9);
        let perp = if pn > lim { scale(perp, lim / pn) } else { perp };
        let m = axpy(a, con.w, perp);
        // How far inside K_i* the multiplier is (m·w − |m| sin α ≥ 0 inside), less an allowance for the rounding
        // of this very test; a multiplier not certainly inside is dropped (0 ∈ K_i* is always allowed).
        let mg = dot(m, con.w) - norm(m) * sa - 4.0 * U * norm(m);
        if mg < 0.0 {
            mu.push([0.0; 3]);
            margin.push(0.0);
            continue;
        }
        margin.push(mg);
        mu.push(m);
    }
    // Pivot: the multiplier deepest inside its cone.
    let k = (0..n)
        .max_by(|&i, &j| crate::bnb::cmp_f64(margin[i], margin[j]))
        .unwrap();
    if margin[k] <= 0.0 {
        return false;
    }
    let xk = cons[k].x;
    let mut sum = [0.0; 3];
    let mut obj_lin = 0.0;
    let mut g = [0.0; 3];
    let mut abs_mu = 0.0;
    let mut abs_obj = 0.0;
    for i in 0..n {
        if i == k {
            continue;
        }
        let d = sub(cons[i].x, xk);
        sum = add(sum, mu[i]);
        obj_lin += dot(mu[i], d);
        g = add(g, cross(d, mu[i]));
        let nm = norm(mu[i]);
        abs_mu += nm;
        abs_obj += nm * norm(d);
    }
    // λ_k = −Σ_{i≠k} μ_i exactly; `sum` carries a rounding error of at most η per component.
    let eta = 4.0 * (n as f64 + 4.0) * U * abs_mu + 1e-300;
    let lk = scale(sum, -1.0);
    let wk = cons[k].w;
    let sa_k = cons[k].alpha.sin();
    let eta3 = 3f64.sqrt() * eta;
    let lhs = dot(lk, wk) - eta3 - 1e-14 * norm(lk);
    let rhs = (norm(lk) + eta3) * sa_k * (1.0 + 1e-14);
    if !(lhs >= rhs) || norm(lk) == 0.0 {
        return false;
    }
    // max over |δr| ≤ τ of Σ μ_i·y_i = Σ_{i≠k} μ_i·(x_i − x_k) + τ|Σ_{i≠k} (x_i − x_k) × μ_i| must be < 0
    // (with rounding allowance).
    let obj = obj_lin + tau * norm(g);
    let err = 8.0 * (n as f64 + 4.0) * U * abs_obj * (1.0 + tau) + 1e-300;
    obj + err < 0.0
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

    /// Points seen from a known centre: feasible at any α > noise, and infeasible (verified) well below the
    /// optimum of a perturbed instance; a verified infeasibility is never returned for a system with a known
    /// solution.
    #[test]
    fn verified_answers_are_consistent_with_known_solutions() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut verified = 0;
        for trial in 0..300 {
            let n = 4 + trial % 20;
            let c0 = [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ];
            let noise = 10f64.powf(rng.gen_range(-4.0..-1.0));
            let mut cons = vec![];
            for _ in 0..n {
                let x = add(c0, scale(rand_unit(&mut rng), rng.gen_range(0.5..3.0)));
                // Observed direction from the true centre, perturbed by up to `noise`.
                let d = normalize(sub(x, c0));
                let w = normalize(axpy(noise, rand_unit(&mut rng), d));
                cons.push((w, x, angle(w, d)));
            }
            let worst = cons.iter().map(|c| c.2).fold(0.0, crate::bnb::nan_max);
            // Feasible level: c0 itself satisfies every constraint at α = worst.
            let feas: Vec<AngleConstraint> = cons
                .iter()
                .map(|&(w, x, _)| AngleConstraint {
                    w,
                    x,
                    alpha: worst * 1.0000001 + 1e-12,
                })
                .collect();
            assert!(
                !matches!(solve(&feas, None), SocpAnswer::VerifiedInfeasible),
                "trial {trial}"
            );
            assert!(
                !matches!(solve(&feas, Some(0.1)), SocpAnswer::VerifiedInfeasible),
                "trial {trial}"
            );
            // A much lower level is usually infeasible, and the verifier should accept most such certificates.
            let low: Vec<AngleConstraint> = cons
                .iter()
                .map(|&(w, x, _)| AngleConstraint {
                    w,
                    x,
                    alpha: worst * 0.01,
                })
                .collect();
            if let SocpAnswer::VerifiedInfeasible = solve(&low, None) {
                verified += 1;
            }
        }
        assert!(verified > 100, "too few verified infeasibilities: {verified}");
    }

    /// Certificates are rejected when they do not prove anything (random multipliers, feasible systems).
    #[test]
    fn verifier_rejects_bogus_certificates() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let n = 2 + rng.gen_range(0..6);
            let c0 = [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ];
            let cons: Vec<AngleConstraint> = (0..n)
                .map(|_| {
                    let x = add(c0, scale(rand_unit(&mut rng), rng.gen_range(0.5..3.0)));
                    AngleConstraint {
                        w: normalize(sub(x, c0)),
                        x,
                        alpha: rng.gen_range(0.0..1.5),
                    }
                })
                .collect();
            let lambdas: Vec<V3> = (0..n)
                .map(|_| scale(rand_unit(&mut rng), rng.gen_range(0.0..2.0)))
                .collect();
            // c0 satisfies every constraint with δr = 0, so no certificate may be accepted.
            assert!(!verify_infeasible(&cons, 0.0, &lambdas));
            assert!(
                !verify_infeasible(&cons, 0.3, &lambdas),
                "{:?} {:?} c0 {:?}",
                cons,
                lambdas,
                c0
            );
        }
    }
}
