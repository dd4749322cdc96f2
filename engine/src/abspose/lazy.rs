//! The angle-cone SOCP of `socp` grown lazily: solve on a few constraints, add the ones clarabel's point violates
//! (most violated first), repeat. Shared by the cube test, the fixed-rotation optimum and the refinement
//! (docs/method.md §9.2–§9.3: dropping a constraint only enlarges the feasible set, so an infeasible subset proves
//! the whole system infeasible).

use crate::abspose::data::safe_angle;
use crate::abspose::socp::{solve, AngleConstraint, SocpAnswer};
use crate::bnb::cmp_f64;
use crate::geometry::*;

/// Answer of a lazily grown SOCP: constraints are added (most violated first) until clarabel's point satisfies
/// all of them, or the subset is proven infeasible.
pub(crate) enum Lazy {
    /// clarabel's point satisfies every constraint (checked here, exactly): `c` is the centre unknown (C' of the
    /// first-order model with a ball, else C; in the frame of the constraints' points), `dr` the rotation step δr
    /// (radians, angle-axis; zero without a ball).
    Feasible { c: V3, dr: V3 },
    /// A subset of the constraints is infeasible, with a verified Farkas certificate.
    VerifiedInfeasible,
    /// clarabel undecided, or no consistent answer within 12 rounds.
    Undecided,
}

/// Solve the system `cons` lazily. `cons[i]` = None: correspondence i gives no constraint. `start`: indices tried
/// first (kept in order), the first `k0` of them that constrain make the first SOCP. `ball`: |δr| ≤ ball (radians)
/// with δr a free unknown, None: δr = 0. `used`: set to the number of constraints in the last SOCP solved.
pub(crate) fn lazy_solve(
    cons: &[Option<AngleConstraint>],
    start: &[u32],
    k0: usize,
    ball: Option<f64>,
    used: &mut usize,
) -> Lazy {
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
