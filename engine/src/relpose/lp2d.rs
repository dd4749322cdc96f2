//! Exact 2-variable LP feasibility, incremental (Seidel's argument without the objective's uniqueness):
//! the current point is feasible for every constraint added so far; when a new half-plane excludes it, the
//! feasible set of the constraints so far (if non-empty) must touch the new boundary line, so a 1-D problem on
//! that line decides. An empty 1-D interval therefore proves infeasibility of the whole problem.
//!
//! Constraints are half-planes a·p + b ≥ 0 with |a| = 1. Numerical safety: a 1-D interval is declared empty
//! only when it is empty by more than `EMPTY_MARGIN` (relative); anything closer keeps the problem feasible
//! (an undecided case never prunes).

/// Relative margin by which a 1-D interval must be empty to be declared empty.
pub const EMPTY_MARGIN: f64 = 1e-11;

/// One half-plane a·p + b ≥ 0 of the epipole chart, |a| = 1.
#[derive(Clone, Copy, Debug)]
pub struct HalfPlane {
    /// Unit normal a.
    pub a: [f64; 2],
    /// Offset b.
    pub b: f64,
    /// Index of the correspondence that produced it (for statistics and constraint ordering).
    pub src: u32,
}

/// A constraint that no point satisfies (a ≈ 0 with b clearly negative).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NeverSatisfied;

impl HalfPlane {
    /// From a·p + b ≥ 0 with a of any length; `None` when a ≈ 0 (then the constraint is b ≥ 0 everywhere).
    #[inline]
    pub fn new(a: [f64; 2], b: f64, src: u32) -> Result<Option<HalfPlane>, NeverSatisfied> {
        let n = (a[0] * a[0] + a[1] * a[1]).sqrt();
        if n < 1e-13 {
            // Constant constraint: clearly negative ⇒ infeasible, otherwise no constraint.
            return if b < -1e-9 { Err(NeverSatisfied) } else { Ok(None) };
        }
        Ok(Some(HalfPlane {
            a: [a[0] / n, a[1] / n],
            b: b / n,
            src,
        }))
    }
    /// a·p + b: ≥ 0 inside.
    #[inline(always)]
    pub fn eval(&self, p: [f64; 2]) -> f64 {
        self.a[0] * p[0] + self.a[1] * p[1] + self.b
    }
}

/// The outcome of adding one constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Still feasible (the kept point may have moved).
    Ok,
    /// Infeasible; carries the source of the constraint whose line had an empty interval.
    Infeasible(u32),
}

/// Incremental LP state. The objective (minimise c·p) only steers which point is kept.
pub struct Lp2 {
    /// The constraints added so far.
    pub cons: Vec<HalfPlane>,
    /// The current feasible point.
    pub p: [f64; 2],
    c: [f64; 2],
    /// 1-D solves run (the work unit of the statistics).
    pub one_d_solves: u64,
    /// After `add` returned `Infeasible`: the sources of the (at most) two earlier constraints that, with the new
    /// one, are already infeasible on their own (the ends of the empty 1-D interval; both the same constraint when
    /// a parallel one closed it). docs/method.md §10: a 3-constraint certificate (Helly), for the outlier search.
    pub witness: [u32; 2],
}

impl Default for Lp2 {
    fn default() -> Self {
        Self::new()
    }
}

impl Lp2 {
    /// An empty LP (no constraints, the point at the origin, objective (0, 1)).
    pub fn new() -> Self {
        Lp2 {
            cons: Vec::with_capacity(64),
            p: [0.0, 0.0],
            c: [0.0, 1.0],
            one_d_solves: 0,
            witness: [u32::MAX; 2],
        }
    }
    /// Start again from point `p` with objective c·p, dropping every constraint.
    pub fn reset(&mut self, p: [f64; 2], c: [f64; 2]) {
        self.cons.clear();
        self.p = p;
        self.c = c;
    }

    /// Add a constraint; returns Infeasible when it proves the system empty.
    #[inline]
    pub fn add(&mut self, h: HalfPlane) -> Step {
        let val = h.eval(self.p);
        if val >= 0.0 {
            self.cons.push(h);
            return Step::Ok;
        }
        self.one_d_solves += 1;
        // The current point satisfies the previous constraints only up to rounding (or up to an undecided 1-D
        // step): V bounds its violation. Seidel's argument holds for the constraints relaxed by V, whose
        // feasible set contains the true one, so the 1-D interval is computed for g(p) + V ≥ 0 and declared
        // empty only beyond the rounding error of each end (docs/method.md §4).
        const U4: f64 = 4.0 * f64::EPSILON;
        let pn = self.p[0].abs() + self.p[1].abs();
        let mut viol = 0.0f64;
        for g in &self.cons {
            let e = g.eval(self.p);
            viol = viol.max(-e + U4 * (pn + g.b.abs() + 1.0));
        }
        // Line: p0 + s·d with p0 = −b·a, d = a⊥.
        let p0 = [-h.b * h.a[0], -h.b * h.a[1]];
        let d = [-h.a[1], h.a[0]];
        let p0n = p0[0].abs() + p0[1].abs();
        let (mut lo, mut lo_err, mut lo_src) = (f64::NEG_INFINITY, 0.0, u32::MAX);
        let (mut hi, mut hi_err, mut hi_src) = (f64::INFINITY, 0.0, u32::MAX);
        for g in &self.cons {
            let den = g.a[0] * d[0] + g.a[1] * d[1];
            // g relaxed by V, evaluated at the line's anchor; its rounding error is below U4·(|p0| + |b| + 1).
            let num = g.eval(p0) + viol;
            let num_err = U4 * (p0n + g.b.abs() + 1.0);
            if den.abs() < 1e-14 {
                // Parallel: either the whole line or none of it. Only a clear violation counts.
                if num + num_err < -EMPTY_MARGIN * (1.0 + num.abs()) {
                    self.witness = [g.src, g.src];
                    return Step::Infeasible(h.src);
                }
                continue;
            }
            let s = -num / den;
            let err = (num_err + U4 * num.abs()) / den.abs() + U4 * s.abs();
            if den > 0.0 {
                if s > lo {
                    lo = s;
                    lo_err = err;
                    lo_src = g.src;
                }
            } else if s < hi {
                hi = s;
                hi_err = err;
                hi_src = g.src;
            }
        }
        if lo > hi {
            // Rounding in s = −num/den is relative to the magnitudes of the interval ends and of the line's anchor.
            let tol = EMPTY_MARGIN * (1.0 + lo.abs().max(hi.abs()) + h.b.abs()) + lo_err + hi_err;
            if lo - hi > tol {
                // Only the two constraints at the ends (and h) enter this decision: with p they satisfy the
                // relaxation by V too, so Seidel's argument applies to {h, g_lo, g_hi} alone.
                self.witness = [lo_src, hi_src];
                return Step::Infeasible(h.src);
            }
            // Undecided by rounding: keep a point on the line between the two ends.
            let s = 0.5 * (lo + hi);
            self.p = [p0[0] + s * d[0], p0[1] + s * d[1]];
            self.cons.push(h);
            return Step::Ok;
        }
        let cd = self.c[0] * d[0] + self.c[1] * d[1];
        let s = if cd > 0.0 {
            if lo.is_finite() {
                lo
            } else if hi.is_finite() {
                hi
            } else {
                0.0
            }
        } else if cd < 0.0 {
            if hi.is_finite() {
                hi
            } else if lo.is_finite() {
                lo
            } else {
                0.0
            }
        } else if lo.is_finite() && hi.is_finite() {
            0.5 * (lo + hi)
        } else if lo.is_finite() {
            lo
        } else if hi.is_finite() {
            hi
        } else {
            0.0
        };
        self.p = [p0[0] + s * d[0], p0[1] + s * d[1]];
        self.cons.push(h);
        Step::Ok
    }
}

/// Vertices of the polygon {p : h_k(p) ≥ 0} for a few half-planes, if it is bounded and non-empty.
/// Bounded ⟺ no direction d has a_k·d ≥ 0 for every k; if such a cone of directions exists, one of its edges is
/// perpendicular to some a_k, so it suffices to try d = ±a_k⊥. The vertices are the pairwise line intersections
/// that satisfy every constraint (no big bounding box: its coordinates would swamp the polygon's in rounding).
/// Written into `out` (at most 6 for 4 half-planes); returns the count, 0 when unbounded or empty.
pub fn bounded_polygon_into(hs: &[HalfPlane], out: &mut [[f64; 2]; 8]) -> usize {
    if hs.len() < 3 || hs.len() > 4 {
        return 0;
    }
    for h in hs {
        for sgn in [1.0, -1.0] {
            let d = [-sgn * h.a[1], sgn * h.a[0]];
            if hs.iter().all(|g| g.a[0] * d[0] + g.a[1] * d[1] >= -1e-12) {
                return 0;
            }
        }
    }
    let mut n = 0;
    for i in 0..hs.len() {
        for j in i + 1..hs.len() {
            let (g, h) = (hs[i], hs[j]);
            let det = g.a[0] * h.a[1] - g.a[1] * h.a[0];
            if det.abs() < 1e-15 {
                continue;
            }
            let x = (-g.b * h.a[1] + h.b * g.a[1]) / det;
            let y = (-h.b * g.a[0] + g.b * h.a[0]) / det;
            let tol = 1e-12 * (1.0 + x.abs() + y.abs());
            if hs.iter().all(|k| k.eval([x, y]) >= -tol) {
                out[n] = [x, y];
                n += 1;
            }
        }
    }
    n
}

/// Allocating form of [`bounded_polygon_into`] (None when unbounded or empty).
pub fn bounded_polygon(hs: &[HalfPlane]) -> Option<Vec<[f64; 2]>> {
    let mut buf = [[0.0; 2]; 8];
    let n = bounded_polygon_into(hs, &mut buf);
    if n == 0 {
        None
    } else {
        Some(buf[..n].to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Brute-force feasibility: a point feasible for all constraints exists iff some pairwise line
    /// intersection (or the box corner) satisfies all constraints (bounded by a box).
    fn brute(hs: &[HalfPlane]) -> bool {
        let mut all = hs.to_vec();
        for (a, b) in [
            ([1.0, 0.0], 10.0),
            ([-1.0, 0.0], 10.0),
            ([0.0, 1.0], 10.0),
            ([0.0, -1.0], 10.0),
        ] {
            all.push(HalfPlane { a, b, src: 0 });
        }
        for i in 0..all.len() {
            for j in i + 1..all.len() {
                let (g, h) = (all[i], all[j]);
                let det = g.a[0] * h.a[1] - g.a[1] * h.a[0];
                if det.abs() < 1e-12 {
                    continue;
                }
                let x = (-g.b * h.a[1] + h.b * g.a[1]) / det;
                let y = (-h.b * g.a[0] + g.b * h.a[0]) / det;
                if all.iter().all(|k| k.eval([x, y]) >= -1e-9) {
                    return true;
                }
            }
        }
        false
    }

    /// The trigonometry-free boundedness test agrees with the largest angular gap between the normals.
    #[test]
    fn boundedness_matches_angle_gap() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..20000 {
            let hs: Vec<HalfPlane> = (0..4)
                .map(|k| {
                    let th: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                    HalfPlane {
                        a: [th.cos(), th.sin()],
                        b: rng.gen_range(0.1..1.0),
                        src: k,
                    }
                })
                .collect();
            let mut ang: Vec<f64> = hs.iter().map(|h| h.a[1].atan2(h.a[0])).collect();
            ang.sort_by(|a, b| crate::bnb::cmp_f64(*a, *b));
            let mut gap = ang[0] + std::f64::consts::TAU - ang[3];
            for k in 1..4 {
                gap = gap.max(ang[k] - ang[k - 1]);
            }
            if (gap - std::f64::consts::PI).abs() < 1e-6 {
                continue;
            }
            // b > 0: the origin is inside, so the region is non-empty; bounded iff the gap is below π.
            assert_eq!(bounded_polygon(&hs).is_some(), gap < std::f64::consts::PI);
        }
    }

    #[test]
    fn incremental_lp_matches_vertex_enumeration() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut n_inf = 0;
        for _ in 0..3000 {
            let m = rng.gen_range(1..12);
            let mut hs = vec![];
            for (a, b) in [
                ([1.0, 0.0], 10.0),
                ([-1.0, 0.0], 10.0),
                ([0.0, 1.0], 10.0),
                ([0.0, -1.0], 10.0),
            ] {
                hs.push(HalfPlane { a, b, src: 99 });
            }
            for k in 0..m {
                let th: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                hs.push(HalfPlane {
                    a: [th.cos(), th.sin()],
                    b: rng.gen_range(-2.0..1.0),
                    src: k,
                });
            }
            let mut lp = Lp2::new();
            lp.reset([-10.0, -10.0], [0.3, 1.0]);
            let mut feas = true;
            for h in &hs {
                if let Step::Infeasible(_) = lp.add(*h) {
                    feas = false;
                    break;
                }
            }
            let bf = brute(&hs[4..]);
            assert_eq!(feas, bf);
            if feas {
                assert!(hs.iter().all(|h| h.eval(lp.p) >= -1e-9));
            } else {
                n_inf += 1;
            }
        }
        assert!(n_inf > 200);
    }

    /// The certificate of an infeasible add: the new constraint and the two it names are infeasible on their own
    /// (checked by vertex enumeration in the box |x|, |y| ≤ 1e6; with offsets ≤ 2, a triple feasible only beyond it
    /// needs two lines within ~1e-6 rad of parallel, which random angles do not produce).
    #[test]
    fn witness_triple_is_infeasible_alone() {
        let mut rng = ChaCha8Rng::seed_from_u64(30);
        let mut checked = 0;
        for _ in 0..5000 {
            let m = rng.gen_range(3..14);
            let hs: Vec<HalfPlane> = (0..m)
                .map(|k| {
                    let th: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
                    HalfPlane {
                        a: [th.cos(), th.sin()],
                        b: rng.gen_range(-2.0..1.0),
                        src: k,
                    }
                })
                .collect();
            // Start from a point of the first constraint (the LP's invariant: the start is feasible for what is in).
            let mut lp = Lp2::new();
            let h0 = hs[0];
            lp.reset([-h0.b * h0.a[0], -h0.b * h0.a[1]], [0.3, 1.0]);
            lp.cons.push(h0);
            for h in &hs[1..] {
                if let Step::Infeasible(src) = lp.add(*h) {
                    let [g1, g2] = lp.witness;
                    assert!(g1 < m && g2 < m);
                    let triple = [hs[src as usize], hs[g1 as usize], hs[g2 as usize]];
                    assert!(!brute_in(&triple, 1e6), "{triple:?}");
                    checked += 1;
                    break;
                }
            }
        }
        assert!(checked > 1000, "{checked}");
    }

    /// Vertex enumeration of the constraints inside the box |x|, |y| ≤ r.
    fn brute_in(hs: &[HalfPlane], r: f64) -> bool {
        let mut all = hs.to_vec();
        for a in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
            all.push(HalfPlane { a, b: r, src: 0 });
        }
        for i in 0..all.len() {
            for j in i + 1..all.len() {
                let (g, h) = (all[i], all[j]);
                let det = g.a[0] * h.a[1] - g.a[1] * h.a[0];
                if det.abs() < 1e-12 {
                    continue;
                }
                let x = (-g.b * h.a[1] + h.b * g.a[1]) / det;
                let y = (-h.b * g.a[0] + g.b * h.a[0]) / det;
                let tol = 1e-9 * (1.0 + x.abs() + y.abs());
                if all.iter().all(|k| k.eval([x, y]) >= -tol) {
                    return true;
                }
            }
        }
        false
    }
}
