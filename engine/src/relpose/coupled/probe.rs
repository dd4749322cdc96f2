//! UNSOUND diagnostic switches of the coupled test (docs/benchmarks.md, "Unsound probes: which coarse term
//! binds"; ../shared/docs/coarse-bounds.md §4 step 1). Each drops or shrinks a second-order allowance of
//! Lemmas 6–8 (docs/method.md §3.4) **without proof**, so a search with any of them on may prune cubes that hold
//! a reaching rotation: its bounds and statuses are not certificates. They exist only to measure which allowance
//! keeps coarse cubes (half-sides π/32–π/128) from being pruned, before a sound replacement is built. Off by
//! default; reachable only through the benchmark-only `_ablation` dict of `certify_relative_pose` (the CLI and
//! the public API never set them). `curvature_polarised` is the exception: a choice between sound bounds of V2's
//! curvature term (`SearchOptions::curvature_polarisation`, not a probe).

use crate::geometry::*;

/// The probes of one search (all off: [`CoupledProbe::default`], the sound test).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CoupledProbe {
    /// Some(c): the rotation remainder κ of correspondence i is replaced by κ·sin θ_i, θ_i = ∠(v'_i, c), with c
    /// the centre of the smallest cap holding every second-image bearing ([`smallest_cap_centre`]). (The rotated
    /// bearings R̄ᵀv'_i have the rotated cap, so θ_i does not depend on the cube.) Unsound: the lemma of
    /// coarse-bounds.md R1 gives 2q_max²·sin θ_i only for the part of the remainder that is not a common motion,
    /// which the sound version must carry in a larger s-box; here the whole κ shrinks and nothing is added.
    pub kappa_centre: Option<V3>,
    /// The bilinear remainder η of every coupled row (Lemma 8) set to 0. Unsound.
    pub eta_zero: bool,
    /// The curvature term λ_m|g|L_m of the families' check V2 (Lemma 6) set to 0. Unsound.
    pub curvature_zero: bool,
    /// Not a probe but a choice of sound bounds (`cube_test::soundness` checks each): V2's curvature term
    /// bounded by polarisation as well, min(λ_m|g|L_m, ‖ℓ − σK(g × w̄)‖₁²/4). λ(s)·g·L(σs) = (s·ℓ)(s·b) with
    /// b = σK(g × w̄) (g·(w̄ × Kᵀδ) = δ·K(g × w̄)), and xy = ((x + y)² − (x − y)²)/4 ≥ −(x − y)²/4, whose maximum
    /// over the box s ∈ [−1, 1]³ is the ℓ₁ norm. (coarse-bounds.md R1's last point.) `Scaled`: the same for
    /// (βs·ℓ)(s·b)/β, with β > 0 chosen to minimise ‖βℓ − b‖₁²/(4β), never above λ_m|g|L_m.
    pub curvature_polarised: Polarisation,
}

/// How V2's curvature term is bounded (`CoupledProbe::curvature_polarised`; every choice is sound).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Polarisation {
    /// λ_m|g|L_m alone.
    #[default]
    Off,
    /// min(λ_m|g|L_m, ‖ℓ − b‖₁²/4).
    Plain,
    /// min(λ_m|g|L_m, min over β > 0 of ‖βℓ − b‖₁²/(4β)).
    Scaled,
}

impl CoupledProbe {
    /// κ_i for correspondence i (second-image bearing `vp`, unit): κ itself unless the κ probe is on.
    #[inline]
    pub fn kappa_of(&self, kappa: f64, vp: V3) -> f64 {
        match self.kappa_centre {
            None => kappa,
            Some(c) => kappa * norm(cross(vp, c)),
        }
    }
}

/// The centre of the smallest spherical cap holding the unit vectors `p` (they must lie in an open hemisphere;
/// else their normalised mean). The cap max_c min_i c·p_i is attained at c ∝ the point of least norm of their
/// convex hull, found here by Gilbert's algorithm (Frank–Wolfe with exact line search) to a relative duality gap
/// of 1e-12 or 20 000 steps. Any centre is a valid choice for the lemma; only the sharpness of θ_i depends on it.
pub fn smallest_cap_centre(p: &[V3]) -> V3 {
    if p.is_empty() {
        return [0.0, 0.0, 1.0];
    }
    let mean = p.iter().fold([0.0; 3], |a, &q| add(a, q));
    let mut x = scale(mean, 1.0 / p.len() as f64);
    for _ in 0..20_000 {
        // The vertex minimising x·p (the direction of steepest descent of |x|²/2 over the hull).
        let (mut best, mut val) = (p[0], dot(x, p[0]));
        for &q in &p[1..] {
            let d = dot(x, q);
            if d < val {
                best = q;
                val = d;
            }
        }
        let xx = dot(x, x);
        // Duality gap of min |x|²/2: x·x − min_i x·p_i.
        if xx - val <= 1e-12 * xx.max(1e-300) {
            break;
        }
        let d = sub(best, x);
        let dd = dot(d, d);
        if dd <= 0.0 {
            break;
        }
        let t = (-dot(x, d) / dd).clamp(0.0, 1.0);
        x = axpy(t, d, x);
    }
    if norm(x) > 1e-9 {
        normalize(x)
    } else {
        normalize(mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The centre's largest angle to the points is never above that of the normalised mean, nor above any
    /// sampled centre's by more than rounding, and the default probe leaves κ unchanged.
    #[test]
    fn smallest_cap_centre_is_no_worse_than_sampled_centres() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let max_angle = |c: V3, p: &[V3]| p.iter().map(|&q| angle(c, q)).fold(0.0, f64::max);
        for _ in 0..50 {
            let axis = normalize([rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 1.0]);
            let n = rng.gen_range(3..200);
            let spread = rng.gen_range(0.05..0.6);
            let p: Vec<V3> = (0..n)
                .map(|_| {
                    let e = [
                        rng.gen_range(-spread..spread),
                        rng.gen_range(-spread..spread) * 0.5,
                        rng.gen_range(-spread..spread),
                    ];
                    normalize(add(axis, e))
                })
                .collect();
            let c = smallest_cap_centre(&p);
            let theta = max_angle(c, &p);
            let mean = normalize(p.iter().fold([0.0; 3], |a, &q| add(a, q)));
            assert!(theta <= max_angle(mean, &p) + 1e-9);
            for _ in 0..200 {
                let d = normalize(add(
                    c,
                    [
                        rng.gen_range(-0.05..0.05),
                        rng.gen_range(-0.05..0.05),
                        rng.gen_range(-0.05..0.05),
                    ],
                ));
                assert!(theta <= max_angle(d, &p) + 1e-6, "a sampled centre is better");
            }
        }
        let off = CoupledProbe::default();
        assert_eq!(off.kappa_of(0.25, [0.0, 0.6, 0.8]), 0.25);
    }

    /// The lemma behind R1 (../shared/docs/coarse-bounds.md §3): for a rotation Q with unit quaternion (w, q) and
    /// a unit c, with a = −2|q × c|² (= −2|q|² sin²β), v = 2(q·c)(c × q) and ζ = 2wq + v, every unit p has
    /// Q p = (1 + a) p + ζ × p + e(p) with |e(p)| ≤ 2|q|²·|p − (p·c)c|, and |v| ≤ |q|². Random Q (angles up to
    /// 2 rad, and small ones), c and p, also p near ±c; the bound is reached (ratio → 1).
    #[test]
    fn common_mode_free_rotation_remainder_lemma() {
        let mut rng = ChaCha8Rng::seed_from_u64(32);
        let unit = |rng: &mut ChaCha8Rng| loop {
            let x = [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ];
            let n = norm(x);
            if n > 0.1 && n <= 1.0 {
                return scale(x, 1.0 / n);
            }
        };
        let mut worst: f64 = 0.0;
        for k in 0..200_000 {
            let axis = unit(&mut rng);
            let angle = if k % 4 == 0 {
                10f64.powf(rng.gen_range(-4.0..-1.0))
            } else {
                rng.gen_range(0.0..2.0)
            };
            let (w, q) = ((0.5 * angle).cos(), scale(axis, (0.5 * angle).sin()));
            let rot = rotation_from_rotvec(scale(axis, angle));
            let c = unit(&mut rng);
            let p = match k % 5 {
                // Near the cap's centre (small θ), where the bound is small.
                0 => normalize(axpy(10f64.powf(rng.gen_range(-6.0..-1.0)), unit(&mut rng), c)),
                1 => normalize(axpy(
                    10f64.powf(rng.gen_range(-6.0..-1.0)),
                    unit(&mut rng),
                    scale(c, -1.0),
                )),
                _ => unit(&mut rng),
            };
            let qp = mat_vec(&rot, p);
            // The quaternion convention of rotation_from_rotvec: Q p = p + 2w q × p + 2 q × (q × p).
            let by_quat = add(add(p, scale(cross(q, p), 2.0 * w)), scale(cross(q, cross(q, p)), 2.0));
            assert!(norm(sub(qp, by_quat)) < 1e-12);
            let qxc = cross(q, c);
            let a = -2.0 * dot(qxc, qxc);
            let v = scale(cross(c, q), 2.0 * dot(q, c));
            assert!(norm(v) <= dot(q, q) * (1.0 + 1e-12) + 1e-300);
            let zeta = add(scale(q, 2.0 * w), v);
            let e = sub(sub(qp, scale(p, 1.0 + a)), cross(zeta, p));
            let across = norm(sub(p, scale(c, dot(p, c))));
            let bound = 2.0 * dot(q, q) * across;
            assert!(
                norm(e) <= bound * (1.0 + 1e-9) + 1e-15,
                "k {k}: |e| = {} > {bound} (angle {angle})",
                norm(e)
            );
            if bound > 1e-6 {
                worst = worst.max(norm(e) / bound);
            }
        }
        eprintln!("largest |e| / bound: {worst}");
        assert!(worst > 0.99, "the bound is not tight: {worst}");
    }
}
