//! The per-correspondence constraint on the epipole t (docs/method.md, §2–§3).
//!
//! Level ε is reachable by a correspondence with camera-1 bearing v and rotated camera-2 bearing u = Rᵀv'
//! iff t lies in the closed cone hull H of cap(v, a) and cap(w, b), w = −u (a = b = ε for a fixed rotation;
//! b = ε + ρ for a rotation cube), or the caps around v and u overlap (a point at infinity). H is the dual of
//! the *lens* L = {n : n·v ≥ sin a, n·w ≥ sin b} (unit normals n), so every n ∈ L gives a valid linear cut
//! n·t ≥ 0, and t ∈ H ⟺ the spherical distance from −t to L is at least π/2.
//! The two lens corners are the paper's bitangent planes; the two tips (the lens's ends on the great circle
//! through v and w) are the cheirality cuts that remove the physically impossible parts of the paper's lune.

use crate::geometry::*;
use std::f64::consts::FRAC_PI_2;

/// The lens of one correspondence at one level, in the frame e1 = v, e2 ⟂ v in the (v, w) plane, e3 = e1×e2.
#[derive(Clone, Copy, Debug, Default)]
pub struct Lens {
    /// The camera-1 bearing v (unit).
    pub v: V3,
    /// w = −u, the negated rotated camera-2 bearing (unit).
    pub w: V3,
    /// e1 = v.
    pub e1: V3,
    /// e2 ⟂ v in the (v, w) plane (unit).
    pub e2: V3,
    /// e3 = e1 × e2.
    pub e3: V3,
    /// sin and cos of the cap radii a (around v) and b (around w).
    pub sin_a: f64,
    /// cos a.
    pub cos_a: f64,
    /// sin b.
    pub sin_b: f64,
    /// cos b.
    pub cos_b: f64,
    /// cos γ and sin γ, γ = ∠(v, w).
    pub cos_g: f64,
    /// sin γ.
    pub sin_g: f64,
    /// Tip normals (ends of the lens on the e1–e2 great circle); `hi_on_v`: the upper tip lies on v's dual
    /// circle (φ_hi = A) rather than on w's (φ_hi = γ + B); likewise `lo_on_v` for φ_lo = −A.
    pub tip_lo: V3,
    /// The upper tip's normal.
    pub tip_hi: V3,
    /// The upper tip lies on v's dual circle (else on w's).
    pub hi_on_v: bool,
    /// The lower tip lies on v's dual circle (else on w's).
    pub lo_on_v: bool,
    /// The two boundary-circle intersections (bitangent planes), if the circles intersect.
    pub corners: Option<[V3; 2]>,
}

/// Outcome of building the constraint of one correspondence.
pub enum LensResult {
    /// The correspondence constrains nothing at this level (caps overlap, or a cap radius ≥ 90°).
    Free,
    /// The constraint: t in the cone hull dual to this lens.
    Lens(Lens),
}

#[inline(always)]
fn phi_dir(e1: V3, e2: V3, c: f64, s: f64) -> V3 {
    [c * e1[0] + s * e2[0], c * e1[1] + s * e2[1], c * e1[2] + s * e2[2]]
}

/// Build the lens for caps cap(v, a), cap(w, b) (v, w unit) from the radii in angle form.
#[inline]
pub fn build_lens(v: V3, w: V3, a: f64, b: f64, sin_cos_a: (f64, f64)) -> LensResult {
    if a >= FRAC_PI_2 || b >= FRAC_PI_2 {
        return LensResult::Free;
    }
    build_lens_sc(v, w, sin_cos_a, b.sin_cos())
}

/// Build the lens from sin/cos of the cap radii (a, b ∈ [0, π/2) ⟺ cos > 0), without trigonometric calls:
/// the per-cube hot path. All comparisons of angles in [0, π] are made on their cosines.
#[inline]
pub fn build_lens_sc(v: V3, w: V3, sin_cos_a: (f64, f64), sin_cos_b: (f64, f64)) -> LensResult {
    let mut l = Lens::default();
    if build_lens_into(&mut l, v, w, sin_cos_a, sin_cos_b) {
        LensResult::Lens(l)
    } else {
        LensResult::Free
    }
}

/// `build_lens_sc` writing into `out` (left unspecified when the correspondence constrains nothing: false).
/// The per-cube loop builds each lens in its slot of the lazy list: a `Lens` is ~280 bytes, and moving it out
/// of a returned value and into the list cost ~5 % of the cube test (perf, sacre_coeur pairs).
pub fn build_lens_into(out: &mut Lens, v: V3, w: V3, (sin_a, cos_a): (f64, f64), (sin_b, cos_b): (f64, f64)) -> bool {
    if cos_a <= 0.0 || cos_b <= 0.0 {
        return false;
    }
    let vxw = cross(v, w);
    let s_raw = norm(vxw);
    let c_raw = dot(v, w);
    let r = (s_raw * s_raw + c_raw * c_raw).sqrt();
    let (cos_g, sin_g) = (c_raw / r, s_raw / r);
    // Angles are compared through sin(x − y) = sin x cos y − cos x sin y, which resolves differences down to
    // rounding everywhere in [0, π] (comparing cosines alone hides differences below ~1e-8 near 0 and π).
    let (s_apb, c_apb) = (sin_a * cos_b + cos_a * sin_b, cos_a * cos_b - sin_a * sin_b); // a + b
                                                                                         // Lens non-empty ⟺ γ < π − a − b: the caps around v and u = −w do not overlap.
    if angle_ge(sin_g, cos_g, s_apb, -c_apb) {
        return false;
    }
    let e1 = v;
    let (e2, e3) = if s_raw > 1e-12 {
        let e3 = scale(vxw, 1.0 / s_raw);
        (cross(e3, e1), e3)
    } else {
        let e2 = any_perpendicular(v);
        (e2, cross(e1, e2))
    };
    // Tips: φ_hi = min(A, γ + B), φ_lo = max(−A, γ − B), A = π/2 − a, B = π/2 − b. n(±A) = sin a·e1 ± cos a·e2;
    // n(γ ± B) = sin b·w ± cos b·w⊥ with w⊥ = −sin γ e1 + cos γ e2.
    let (s_bma, c_bma) = (sin_b * cos_a - cos_b * sin_a, cos_b * cos_a + sin_b * sin_a); // b − a
                                                                                         // A ≤ γ + B ⟺ b − a ≤ γ (always when b < a).
    let hi_on_v = s_bma < 0.0 || angle_ge(sin_g, cos_g, s_bma, c_bma);
    // −A ≥ γ − B ⟺ γ ≤ a − b (never when a < b).
    let lo_on_v = s_bma <= 0.0 && angle_ge(-s_bma, c_bma, sin_g, cos_g);
    let wdir = phi_dir(e1, e2, cos_g, sin_g);
    let wperp = phi_dir(e1, e2, -sin_g, cos_g);
    let tip_hi = if hi_on_v {
        phi_dir(e1, e2, sin_a, cos_a)
    } else {
        axpy(cos_b, wperp, scale(wdir, sin_b))
    };
    let tip_lo = if lo_on_v {
        phi_dir(e1, e2, sin_a, -cos_a)
    } else {
        axpy(-cos_b, wperp, scale(wdir, sin_b))
    };
    // Corners: n = x e1 + y e2 ± z e3 with n·v = sin a, n·w = sin b.
    let corners = if sin_g > 1e-9 {
        let x = sin_a;
        let y = (sin_b - sin_a * cos_g) / sin_g;
        let z2 = 1.0 - x * x - y * y;
        if z2 > 0.0 {
            let z = z2.sqrt();
            let base = phi_dir(e1, e2, x, y);
            Some([axpy(z, e3, base), axpy(-z, e3, base)])
        } else {
            None
        }
    } else {
        None
    };
    *out = Lens {
        v,
        w,
        e1,
        e2,
        e3,
        sin_a,
        cos_a,
        sin_b,
        cos_b,
        cos_g,
        sin_g,
        tip_lo,
        tip_hi,
        hi_on_v,
        lo_on_v,
        corners,
    };
    true
}

/// x ≥ y for angles x, y ∈ [0, π] given as (sin, cos) with sin ≥ 0.
#[inline(always)]
pub fn angle_ge(sx: f64, cx: f64, sy: f64, cy: f64) -> bool {
    let d = sx * cy - cx * sy; // sin(x − y), x − y ∈ [−π, π]
    if d != 0.0 {
        return d > 0.0;
    }
    // x − y ∈ {0, ±π}: equal, or x = π, y = 0 (cos x < 0), or x = 0, y = π.
    cx * cy + sx * sy > 0.0 || cx < 0.0
}

impl Lens {
    /// Dual cap radii A = π/2 − a (around v) and B = π/2 − b (around w).
    #[inline]
    pub fn big_a(&self) -> f64 {
        self.cos_a.atan2(self.sin_a)
    }
    /// B = π/2 − b (radians).
    #[inline]
    pub fn big_b(&self) -> f64 {
        self.cos_b.atan2(self.sin_b)
    }
    /// γ = ∠(v, w), radians.
    pub fn gamma(&self) -> f64 {
        self.sin_g.atan2(self.cos_g)
    }
    /// Angles φ of the two tips on the e1–e2 great circle.
    fn phis(&self) -> (f64, f64) {
        let (ba, bb, g) = (self.big_a(), self.big_b(), self.gamma());
        (
            if self.lo_on_v { -ba } else { g - bb },
            if self.hi_on_v { ba } else { g + bb },
        )
    }

    /// The lens centre: midpoint of the tips on the e1–e2 great circle. It lies in the lens's relative interior,
    /// so n0·t > 0 on the whole hull except t = 0 (docs/method.md: where to normalise the LP).
    pub fn centre(&self) -> V3 {
        // Both tips are unit vectors on the great circle, less than π apart (φ_hi − φ_lo ≤ 2A < π): the normalised
        // sum is the midpoint, accurate while they are not nearly antipodal; else use the angles.
        let sum = add(self.tip_lo, self.tip_hi);
        let ns = norm(sum);
        if ns > 0.2 {
            return scale(sum, 1.0 / ns);
        }
        let (lo, hi) = self.phis();
        let (s, c) = (0.5 * (lo + hi)).sin_cos();
        phi_dir(self.e1, self.e2, c, s)
    }

    /// The four outer cuts: the two tips and the two side normals (bitangent corners when the boundary
    /// circles intersect, otherwise points on the inner dual cap's boundary, which is then the whole lens).
    #[inline]
    pub fn cuts(&self) -> [V3; 4] {
        match self.corners {
            Some([c1, c2]) => [self.tip_lo, self.tip_hi, c1, c2],
            None => {
                let (lo, hi) = self.phis();
                let (s, c) = (0.5 * (lo + hi)).sin_cos();
                let centre = phi_dir(self.e1, self.e2, c, s);
                let (sd, cd) = (0.5 * (hi - lo)).sin_cos();
                [
                    self.tip_lo,
                    self.tip_hi,
                    axpy(sd, self.e3, scale(centre, cd)),
                    axpy(-sd, self.e3, scale(centre, cd)),
                ]
            }
        }
    }

    /// The paper's cuts only: the two bitangent planes (the "lune"), when they exist.
    #[inline]
    pub fn lune_cuts(&self) -> Option<[V3; 2]> {
        self.corners
    }

    /// Nearest point of the lens to the unit vector q, and its spherical distance.
    pub fn nearest(&self, q: V3) -> (V3, f64) {
        let (p, s, c) = self.nearest_sc(q);
        (p, s.atan2(c))
    }

    /// [`Lens::nearest`] with the distance d as (sin d, cos d), both scaled by one positive factor (compare with
    /// [`angle_ge`]): no trigonometric call. It runs once per correspondence in every lazy round of every kept
    /// cube, where the five atan2 of the angle form were a tenth of the search's time (perf, real pairs).
    pub fn nearest_sc(&self, q: V3) -> (V3, f64, f64) {
        // The dual cap radii A = π/2 − a and B = π/2 − b as (sin, cos).
        let (sa_big, ca_big) = (self.cos_a, self.sin_a);
        let (sb_big, cb_big) = (self.cos_b, self.sin_b);
        let (sv, cv) = (norm(cross(q, self.v)), dot(q, self.v));
        let (sw, cw) = (norm(cross(q, self.w)), dot(q, self.w));
        let in_a = angle_ge(sa_big, ca_big, sv, cv);
        let in_b = angle_ge(sb_big, cb_big, sw, cw);
        if in_a && in_b {
            return (q, 0.0, 1.0);
        }
        // Projection onto cap(v, A): if it lies in cap(w, B) it is the nearest point of the lens, at d = dv − A.
        if !in_a {
            let p = project_to_cap_sc(q, self.v, sa_big, ca_big);
            if angle_ge(sb_big, cb_big, norm(cross(p, self.w)), dot(p, self.w)) {
                return (p, sv * ca_big - cv * sa_big, cv * ca_big + sv * sa_big);
            }
        }
        if !in_b {
            let p = project_to_cap_sc(q, self.w, sb_big, cb_big);
            if angle_ge(sa_big, ca_big, norm(cross(p, self.v)), dot(p, self.v)) {
                return (p, sw * cb_big - cw * sb_big, cw * cb_big + sw * sb_big);
            }
        }
        match self.corners {
            Some([c1, c2]) => {
                let (s1, k1) = (norm(cross(q, c1)), dot(q, c1));
                let (s2, k2) = (norm(cross(q, c2)), dot(q, c2));
                if angle_ge(s2, k2, s1, k1) {
                    (c1, s1, k1)
                } else {
                    (c2, s2, k2)
                }
            }
            // Not reachable for a non-empty lens: without corners one dual cap contains the other and one of
            // the projections above lands in the lens. Return the centre with distance 0 (never prunes).
            None => (self.centre(), 0.0, 1.0),
        }
    }

    /// Exact membership of t (any non-zero vector) in the hull: distance from −t to the lens ≥ π/2.
    #[inline]
    pub fn hull_contains(&self, t: V3) -> bool {
        let q = scale(normalize(t), -1.0);
        // d ≥ π/2 ⟺ cos d ≤ 0 (d ∈ [0, π]).
        self.nearest_sc(q).2 <= 0.0
    }
}

/// The point of the boundary of cap(c, r) nearest to q (outside the cap), r given as (sin r, cos r).
fn project_to_cap_sc(q: V3, c: V3, sr: f64, cr: f64) -> V3 {
    let along = dot(q, c);
    let perp = axpy(-along, c, q);
    let pn = norm(perp);
    let s = if pn > 1e-300 {
        scale(perp, 1.0 / pn)
    } else {
        any_perpendicular(c)
    };
    axpy(sr, s, scale(c, cr))
}

/// [`reachable`] with both radii given as (sin, cos) in [0, π/2) (no trigonometric call: for loops over every
/// correspondence at one level).
pub fn reachable_sc(v: V3, u: V3, t: V3, sc_a: (f64, f64), sc_b: (f64, f64)) -> bool {
    let mut l = Lens::default();
    !build_lens_into(&mut l, v, scale(u, -1.0), sc_a, sc_b) || l.hull_contains(t)
}

/// Exact hull membership at level (a around v, b around w = −u) including the point-at-infinity case.
pub fn reachable(v: V3, u: V3, t: V3, a: f64, b: f64) -> bool {
    // A cap radius ≥ π/2 covers a hemisphere: the caps overlap (as `build_lens` decides).
    a >= FRAC_PI_2 || b >= FRAC_PI_2 || reachable_sc(v, u, t, a.sin_cos(), b.sin_cos())
}

/// Exact per-correspondence error e(R, t) = inf over X in front of both cameras (points at infinity allowed)
/// of max(∠(v, X), ∠(u, X − t)), with u = Rᵀv' (radians).
///
/// A closed-form candidate (docs/method.md §2.3: the point at infinity ∠(v,u)/2, the caps d(t,v), d(t,w), or an
/// epipolar great circle through t balancing the distances to v and w) is *verified* with the exact membership
/// test on both sides; if the check fails, bisection on the membership test decides. Either way the returned
/// value is a level at which membership holds, within 1e-10 (relative) of the infimum.
pub fn exact_error(v: V3, u: V3, t: V3) -> f64 {
    let t = normalize(t);
    let e = closed_form_error(v, u, t);
    let up = e * (1.0 + 1e-10) + 1e-15;
    let down = e * (1.0 - 1e-10) - 1e-15;
    if reachable(v, u, t, up, up) && (down <= 0.0 || !reachable(v, u, t, down, down)) {
        return up;
    }
    exact_error_bisection(v, u, t)
}

/// The closed-form candidate of [`exact_error`] for a unit t, unverified: the error itself except in rare
/// numerical cases, so good for ranking correspondences, never for a bound.
pub fn closed_form_error(v: V3, u: V3, t: V3) -> f64 {
    let w = scale(u, -1.0);
    let mut e = 0.5 * angle(v, u);
    e = e.min(angle(t, v)).min(angle(t, w));
    // Epipolar great circles G through t (normal n ⟂ t): zeros of v·n or w·n, and the two balance points.
    for d in [v, w, sub(v, w), add(v, w)] {
        let n = cross(t, d);
        let nn = norm(n);
        if nn < 1e-300 {
            continue;
        }
        let n = scale(n, 1.0 / nn);
        let (vn, wn) = (dot(v, n), dot(w, n));
        // Distance of v (w) to the great circle G as atan2(|v·n|, |v − (v·n)n|): asin(|v·n|) loses ~1e-8 near 90°.
        let dv = vn.abs().atan2(norm(axpy(-vn, n, v)));
        let dw = wn.abs().atan2(norm(axpy(-wn, n, w)));
        let cand = dv.max(dw);
        if cand >= e {
            continue;
        }
        // Feet of v and w on G; t must lie on the minor arc between them.
        let a = axpy(-vn, n, v);
        let b = axpy(-wn, n, w);
        let m = cross(n, t);
        let (am, bm) = (dot(a, m), dot(b, m));
        if am * bm <= 0.0 && bm.abs() * dot(a, t) + am.abs() * dot(b, t) > 0.0 {
            e = cand;
        }
    }
    e
}

/// Reference implementation: bisection on the exact, monotone membership test over [0, ∠(v,u)/2].
pub fn exact_error_bisection(v: V3, u: V3, t: V3) -> f64 {
    let mut hi = 0.5 * angle(v, u);
    let mut lo = 0.0;
    if reachable(v, u, t, 0.0, 0.0) {
        return 0.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if reachable(v, u, t, mid, mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_unit(rng: &mut ChaCha8Rng) -> V3 {
        loop {
            let p = [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ];
            let n = norm(p);
            if n > 0.1 && n < 1.0 {
                return scale(p, 1.0 / n);
            }
        }
    }
    fn cap_sample(rng: &mut ChaCha8Rng, c: V3, r: f64) -> V3 {
        // Direct sample in the spherical cap: angle θ ∈ [0, r] from c (area-weighted), uniform azimuth.
        let cos_t = 1.0 - rng.gen_range(0.0..1.0f64) * (1.0 - r.cos());
        let th = cos_t.clamp(-1.0, 1.0).acos();
        let e1 = any_perpendicular(c);
        let e2 = cross(c, e1);
        let az: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        normalize(add(
            scale(c, th.cos()),
            scale(add(scale(e1, az.cos()), scale(e2, az.sin())), th.sin()),
        ))
    }

    /// Every cut normal must be non-negative on every point of both caps' cone hull (dense sampling of the
    /// caps, independent of the closed form).
    #[test]
    fn cuts_are_valid_on_dense_cap_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut tested = 0;
        for _ in 0..400 {
            let v = rand_unit(&mut rng);
            let w = rand_unit(&mut rng);
            let a = rng.gen_range(0.0..0.6f64).powi(2);
            let b = rng.gen_range(0.0..0.8f64).powi(2);
            if let LensResult::Lens(l) = build_lens(v, w, a, b, a.sin_cos()) {
                tested += 1;
                let cuts = l.cuts();
                for _ in 0..300 {
                    let pa = cap_sample(&mut rng, v, a.max(1e-9));
                    let pb = cap_sample(&mut rng, w, b.max(1e-9));
                    let lam: f64 = rng.gen_range(0.0..1.0);
                    let t = add(scale(pa, lam), scale(pb, 1.0 - lam));
                    for n in cuts {
                        assert!(dot(n, t) >= -1e-12, "cut violated by a hull point");
                        assert!((norm(n) - 1.0).abs() < 1e-12);
                    }
                }
                // The cut normals lie in the lens (up to rounding).
                for n in cuts {
                    assert!(
                        dot(n, v) >= l.sin_a - 1e-12 && dot(n, w) >= l.sin_b - 1e-12,
                        "normal outside the lens"
                    );
                }
            }
        }
        assert!(tested > 100);
    }

    /// Exact membership agrees with a dense search over pairs (a, b) with t on the arc between them.
    #[test]
    fn hull_membership_matches_sampling() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut agree_in = 0;
        for _ in 0..300 {
            let v = rand_unit(&mut rng);
            let w = rand_unit(&mut rng);
            let e = rng.gen_range(0.02..0.3);
            if let LensResult::Lens(l) = build_lens(v, w, e, e, e.sin_cos()) {
                // Points built as convex combinations of cap points are inside.
                for _ in 0..50 {
                    let pa = cap_sample(&mut rng, v, e * 0.999);
                    let pb = cap_sample(&mut rng, w, e * 0.999);
                    let lam: f64 = rng.gen_range(0.01..0.99);
                    let t = add(scale(pa, lam), scale(pb, 1.0 - lam));
                    assert!(l.hull_contains(t));
                    agree_in += 1;
                }
                // Random points that the test rejects must be separated by a lens normal (the nearest point).
                for _ in 0..50 {
                    let t = rand_unit(&mut rng);
                    if !l.hull_contains(t) {
                        let (n, _) = l.nearest(scale(t, -1.0));
                        assert!(dot(n, t) < 0.0);
                        assert!(
                            dot(n, v) >= l.sin_a - 1e-12 && dot(n, w) >= l.sin_b - 1e-12,
                            "normal outside the lens"
                        );
                    }
                }
            }
        }
        assert!(agree_in > 1000);
    }

    /// The trigonometry-free nearest point against dense samples of the lens itself: the returned point lies in
    /// the lens at the returned distance, and no sampled lens point is nearer.
    #[test]
    fn nearest_point_matches_dense_lens_samples() {
        let mut rng = ChaCha8Rng::seed_from_u64(29);
        let mut tested = 0;
        for _ in 0..300 {
            let v = rand_unit(&mut rng);
            let w = rand_unit(&mut rng);
            let a = rng.gen_range(0.0..0.7f64).powi(2);
            let b = rng.gen_range(0.0..0.7f64).powi(2);
            let LensResult::Lens(l) = build_lens(v, w, a, b, a.sin_cos()) else {
                continue;
            };
            let (big_a, big_b) = (FRAC_PI_2 - a, FRAC_PI_2 - b);
            let samples: Vec<V3> = (0..4000)
                .map(|_| cap_sample(&mut rng, v, big_a))
                .filter(|n| angle(*n, w) <= big_b)
                .collect();
            if samples.len() < 50 {
                continue;
            }
            for _ in 0..20 {
                let q = rand_unit(&mut rng);
                let (p, d) = l.nearest(q);
                assert!(
                    angle(p, v) <= big_a + 1e-9 && angle(p, w) <= big_b + 1e-9,
                    "nearest point outside the lens"
                );
                assert!(
                    (angle(p, q) - d).abs() <= 1e-9,
                    "distance {} vs angle to the point {}",
                    d,
                    angle(p, q)
                );
                let sampled = samples.iter().map(|n| angle(*n, q)).fold(f64::INFINITY, f64::min);
                assert!(d <= sampled + 1e-9, "a lens sample is nearer: {} < {}", sampled, d);
                tested += 1;
            }
        }
        assert!(tested > 2000, "{tested}");
    }

    /// The verified closed form agrees with bisection on many random cases (and rarely needs the fallback).
    #[test]
    fn closed_form_error_matches_bisection() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for k in 0..20000 {
            let v = rand_unit(&mut rng);
            // Mix of generic and nearly degenerate configurations (u ≈ ±v, t ≈ ±v).
            let mut u = rand_unit(&mut rng);
            let mut t = rand_unit(&mut rng);
            if k % 4 == 1 {
                u = normalize(axpy(1e-3 * rng.gen_range(0.0..1.0), rand_unit(&mut rng), v));
            }
            if k % 4 == 2 {
                t = normalize(axpy(
                    1e-4,
                    rand_unit(&mut rng),
                    scale(v, if k % 8 == 2 { 1.0 } else { -1.0 }),
                ));
            }
            let (e, eb) = (exact_error(v, u, t), exact_error_bisection(v, u, t));
            assert!(
                (e - eb).abs() <= 1e-9 * (1.0 + eb),
                "closed form {} vs bisection {}",
                e,
                eb
            );
        }
    }

    /// Exact error vs brute force over 3D points X in front of both cameras.
    #[test]
    fn exact_error_vs_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..60 {
            let v = rand_unit(&mut rng);
            let u = rand_unit(&mut rng);
            let t = rand_unit(&mut rng);
            let e = exact_error(v, u, t);
            // Brute force: X = λ a over a grid of directions a and depths λ, plus points at infinity.
            let mut best = 0.5 * angle(v, u);
            // Depths log-uniform over 1e-6..1e3 so that points near either camera centre (where the infimum
            // may be approached) are sampled; half the samples are parametrised from camera 2.
            for k in 0..40000 {
                let lam = 10f64.powf(rng.gen_range(-6.0..3.0));
                let x = if k % 2 == 0 {
                    scale(cap_sample(&mut rng, v, (best + 1e-3).min(1.5)), lam)
                } else {
                    add(t, scale(cap_sample(&mut rng, u, (best + 1e-3).min(1.5)), lam))
                };
                if !(dot(x, x) > 0.0) || norm(sub(x, t)) == 0.0 {
                    continue;
                }
                let err = angle(v, x).max(angle(u, sub(x, t)));
                if err < best {
                    best = err;
                }
            }
            assert!(e <= best + 1e-9, "exact {} above a sampled point's error {}", e, best);
            let eb = exact_error_bisection(v, u, t);
            assert!(
                (e - eb).abs() <= 1e-9 * (1.0 + eb),
                "closed form {} vs bisection {}",
                e,
                eb
            );
            assert!(best <= e + 0.02, "sampling far above exact: {} vs {}", best, e);
        }
    }
}
