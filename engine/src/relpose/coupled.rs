//! The coupled first-order cube test (docs/method.md §3.4).
//!
//! The cube test of `feasibility` lets every rotated bearing move on its own by up to ρ_i (a bound of order
//! σ): it ignores that one rotation moves them all. Here the rotation offset is an unknown shared by all
//! correspondences. With δ = r − r̄ = σ·s, s ∈ [−1, 1]³, every rotated bearing is
//! u_i(δ) = ū_i + ū_i × Kᵀδ + e_i with |e_i| ≤ κ (K = J_l(r̄)ᵀR̄, `Directional`), and each bitangent corner
//! n̄ of the centre lens becomes the linear family of normals N(δ) = n̄ + λ(s)·g, g = v × n̄, whose first-order
//! change cancels the motion of w = −u; it is a valid cut for every δ of the cube once two inequalities with
//! second-order terms only are verified. The cut N(δ)·t ≥ 0 is bilinear in (t, s); on a box of the chart that
//! provably holds every feasible epipole (the zeroth-order system, proven by the exact incremental LP), the
//! product is split into a term linear in s and a bounded remainder. The result is a 5-variable LP in
//! (x, y, s) whose infeasibility — a Farkas certificate from our own dual simplex, checked here with rounding
//! allowances — proves that no rotation of the cube reaches the level.

use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::box_lp::{dual_simplex, dual_simplex_from, upper_bound_of, verify_box_lp, Row};
use crate::relpose::cube_test::{inflate, relaxed_system, Chart, Data, Directional, Frame, TestConfig};
use crate::relpose::lp2d::{HalfPlane, Lp2, Step};

pub mod probe;
pub use probe::{CoupledProbe, Polarisation};

/// Work and outcome counters of coupled tests (for the search statistics).
#[derive(Clone, Copy, Debug, Default)]
pub struct CoupledCounters {
    /// Coupled tests run.
    pub tests: u64,
    /// Cubes they pruned.
    pub pruned: u64,
    /// The chart box could not be proven to hold the zeroth-order feasible set.
    pub box_unproven: u64,
    /// Box sides that the clipping cuts alone could not prove empty (proven, or not, with every cut).
    pub box_fallbacks: u64,
    /// The dual simplex found multipliers but the certificate did not verify.
    pub unverified: u64,
    /// Correspondences that fell back to their zeroth-order cuts (a corner family failed its check).
    pub fallbacks: u64,
    /// Pruned by the LP of the first `coupled_prefix` correspondences alone (counted in `pruned` too).
    pub pruned_by_prefix: u64,
    /// Tests in which the box was shrunk by the LP's own bounds and the LP solved again, and those of them that
    /// then pruned (read by the search's per-depth switch).
    pub shrink_tests: u64,
    /// Shrink tests that then pruned.
    pub shrink_pruned: u64,
    /// Correspondences whose coupled rows were tried (`fallbacks` of them fell back).
    pub correspondences: u64,
}
impl CoupledCounters {
    /// Add `o`'s counts to these.
    pub fn add(&mut self, o: &CoupledCounters) {
        self.tests += o.tests;
        self.pruned += o.pruned;
        self.box_unproven += o.box_unproven;
        self.box_fallbacks += o.box_fallbacks;
        self.unverified += o.unverified;
        self.fallbacks += o.fallbacks;
        self.pruned_by_prefix += o.pruned_by_prefix;
        self.shrink_tests += o.shrink_tests;
        self.shrink_pruned += o.shrink_pruned;
        self.correspondences += o.correspondences;
    }
}

/// Head-room factor on the second-order terms when the centre corner is recomputed (the terms change a
/// little with the corner; the exact check decides).
const HEADROOM: f64 = 1.5;
/// Relative growth of the chart box beyond the clipped polygon's bounding box, for the coupled test (only a
/// proven box is used). The clipping by every cut is exact up to rounding, so a small growth is enough for the
/// proof, and the remainder η of every row is proportional to the box (Lemma 8). Measured against 25 %, one
/// thread: 1–11 % fewer cubes on the hard families (collinear N = 15: 3.1 → 2.5 s), 0.7 % on the 113 real
/// pairs, statuses identical.
pub const COUPLED_BOX_GROWTH: f64 = 0.01;
/// The same for the region stage's translation bounds (`region::kept_cube_bounds`). Kept at 25 %: a tighter box
/// there changes the region's path, and on one sacre_coeur pair no witness was found any more (AMBIGUOUS → an
/// unpinned OPTIMAL at 3.9× the cost).
pub const REGION_BOX_GROWTH: f64 = 0.25;

/// Frame of the centre lens of one correspondence: e1 = v, e3 ∥ v × w̄, cos γ = v·w̄, sin γ = |v × w̄|.
struct CentreFrame {
    v: V3,
    w: V3,
    e2: V3,
    e3: V3,
    cos_g: f64,
    sin_g: f64,
}
impl CentreFrame {
    fn new(v: V3, w: V3) -> Option<Self> {
        let vxw = cross(v, w);
        let s = norm(vxw);
        if s < 1e-9 {
            return None;
        }
        let e3 = scale(vxw, 1.0 / s);
        let c = dot(v, w);
        let r = (s * s + c * c).sqrt();
        Some(CentreFrame {
            v,
            w,
            e2: cross(e3, v),
            e3,
            cos_g: c / r,
            sin_g: s / r,
        })
    }
    /// The corner n = x·v + y·e2 ± z·e3 with n·v = sa, n·w = sb (unit), if the dual circles meet.
    fn corner(&self, sa: f64, sb: f64, side: f64) -> Option<V3> {
        if !(sa < 1.0 && sb < 1.0) {
            return None;
        }
        let y = (sb - sa * self.cos_g) / self.sin_g;
        let z2 = 1.0 - sa * sa - y * y;
        if !(z2 > 0.0) {
            return None;
        }
        Some(axpy(side * z2.sqrt(), self.e3, axpy(y, self.e2, scale(self.v, sa))))
    }
}

/// The linear family of one corner: g = v × n, ℓ (λ(s) = s·ℓ) and the bounds the validity check needs.
#[derive(Clone, Copy)]
struct Family {
    g: V3,
    ell: V3,
    /// max over the box of |λ(s)| = ‖ℓ‖₁.
    lam_max: f64,
    /// Bound on |n·L(δ) + λ(s)·g·w̄| (zero up to rounding: λ is chosen to cancel it).
    resid: f64,
    /// UNSOUND probe (`CoupledProbe::eta_zero`): the row carries no remainder η.
    eta_zero: bool,
    /// `CoupledProbe::curvature_polarised` (sound): min over the β tried of ‖βℓ − σK(g × w̄)‖₁²/(4β) ≥
    /// −λ(s)·g·L(σs) on the box, the polarisation bound of V2's curvature term; +∞ when not computed.
    curv_polar: f64,
}

fn family(f: &CentreFrame, n: V3, dir: &Directional, polarised: Polarisation) -> Option<Family> {
    let g = cross(f.v, n);
    let delta = dot(g, f.w);
    if !(delta.abs() > 1e-9) {
        return None;
    }
    // n·L(δ) = n·(w̄ × Kᵀδ) = δ·K(n × w̄) = s·k with k = σK(n × w̄).
    let k = scale(mat_vec(&dir.k, cross(n, f.w)), dir.sigma);
    let ell = scale(k, -1.0 / delta);
    let q = axpy(delta, ell, k);
    let l1 = |a: V3| a[0].abs() + a[1].abs() + a[2].abs();
    let lam_max = l1(ell) * (1.0 + 1e-12);
    let resid = l1(q) + 1e-12 * (l1(k) + l1(ell) * delta.abs()) + 1e-300;
    // λ(s)·g·L(σs) = (s·ℓ)(s·b) with b = σK(g × w̄); xy = ((x + y)² − (x − y)²)/4 ≥ −(x − y)²/4.
    let curv_polar = match polarised {
        Polarisation::Off => f64::INFINITY,
        Polarisation::Plain => polarised_bound(ell, scale(mat_vec(&dir.k, cross(g, f.w)), dir.sigma), 1.0),
        Polarisation::Scaled => scaled_polarised_bound(ell, scale(mat_vec(&dir.k, cross(g, f.w)), dir.sigma)),
    };
    Some(Family {
        g,
        ell,
        lam_max,
        resid,
        eta_zero: false,
        curv_polar,
    })
}

/// ‖βℓ − b‖₁²/(4β) ≥ −(s·ℓ)(s·b) for every s ∈ [−1, 1]³ and β > 0 (docs/method.md §3.4, "The polarised
/// curvature"): (s·ℓ)(s·b) = (βs·ℓ)(s·b)/β ≥ −(s·(βℓ − b))²/(4β), and max |s·c| over the box is ‖c‖₁. The pad covers
/// the rounding of the evaluation (|computed − exact| ≤ 4u(β‖ℓ‖₁ + ‖b‖₁) for the norm); that of b itself is
/// added by the caller (`family_is_valid`). +∞ for a β that is not positive and finite.
fn polarised_bound(ell: V3, b: V3, beta: f64) -> f64 {
    if !(beta > 0.0 && beta.is_finite()) {
        return f64::INFINITY;
    }
    let l1 = |a: V3| a[0].abs() + a[1].abs() + a[2].abs();
    let d = l1(sub(scale(ell, beta), b));
    let m = beta * l1(ell) + l1(b);
    (0.25 * d * d * (1.0 + 1e-10) + 1e-12 * m * m) / beta * (1.0 + 1e-12) + 1e-300
}

/// min over β > 0 of `polarised_bound` (up to rounding; any β gives a valid bound). h(β) = ‖βℓ − b‖₁²/β is
/// p(β)²/β with p convex piecewise linear, kinks at β_i = b_i/ℓ_i: on a piece p = c₁β + c₀ and h is least at
/// β = |c₀/c₁|, so the minimum is at a kink or at one of those points (clamped to its piece). At
/// β = ‖b‖₁/‖ℓ‖₁ the bound is ≤ ‖ℓ‖₁‖b‖₁ ≤ λ_m|g|L_m (up to rounding): it is never weaker than V2's own term.
fn scaled_polarised_bound(ell: V3, b: V3) -> f64 {
    let mut kinks = [f64::INFINITY; 3];
    for i in 0..3 {
        let r = b[i] / ell[i];
        if r > 0.0 && r.is_finite() {
            kinks[i] = r;
        }
    }
    kinks.sort_by(f64::total_cmp);
    let mut best = polarised_bound(ell, b, 1.0);
    let mut lo = 0.0;
    for hi in kinks.into_iter().chain([f64::INFINITY]) {
        if hi < f64::INFINITY {
            best = best.min(polarised_bound(ell, b, hi));
        }
        if hi > lo {
            let mid = if hi == f64::INFINITY {
                2.0 * lo + 1.0
            } else {
                0.5 * (lo + hi)
            };
            let (mut c1, mut c0) = (0.0, 0.0);
            for i in 0..3 {
                let sg = if mid * ell[i] - b[i] >= 0.0 { 1.0 } else { -1.0 };
                c1 += sg * ell[i];
                c0 -= sg * b[i];
            }
            best = best.min(polarised_bound(ell, b, (c0 / c1).abs().clamp(lo, hi)));
        }
        if hi == f64::INFINITY {
            break;
        }
        lo = hi;
    }
    best
}

/// Validity of the family for every δ of the cube (docs/method.md §3.4): N(δ)/|N(δ)| lies in the lens of the
/// rotation exp(r̄ + δ) at radii (a, a). Returns the bound on |N(δ)| when it holds.
fn family_is_valid(f: &CentreFrame, n: V3, fam: &Family, sin_a: f64, lm: f64, kappa: f64) -> Option<f64> {
    let gv = dot(fam.g, f.v).abs();
    let gn = dot(fam.g, n).abs();
    let g2 = dot(fam.g, fam.g);
    let lam = fam.lam_max;
    let nmax = (dot(n, n) + 2.0 * lam * gn + lam * lam * g2).sqrt() * (1.0 + 1e-12);
    let need = sin_a * nmax * (1.0 + 1e-12) + 1e-15;
    let v_ok = dot(n, f.v) - lam * gv >= need;
    // The curvature term: λ_m|g|L_m, or the polarisation bound when it was computed and is smaller. The latter
    // was evaluated with the computed b = σK(g × w̄), whose rounding is ‖Δb‖₁ ≤ 8u|g|L_m: it adds at most
    // ‖ℓ‖₁‖Δb‖₁ ≤ 1e-13·λ_m|g|L_m to the product's bound.
    let curv_lin = lam * g2.sqrt() * lm;
    let curv = curv_lin.min(fam.curv_polar + 1e-13 * curv_lin);
    let w_ok = dot(n, f.w) - fam.resid - curv - nmax * kappa >= need;
    if v_ok && w_ok {
        Some(nmax)
    } else {
        None
    }
}

/// The coupled cuts of both corners of correspondence (v, v') as LP rows; a corner whose family cannot be built
/// or verified gives None (the correspondence then contributes its zeroth-order cuts). `kappa` is this
/// correspondence's rotation remainder; `probe` only matters when an UNSOUND probe is on.
fn coupled_rows(
    v: V3,
    ubar: V3,
    sin_a: f64,
    dir: &Directional,
    lm: f64,
    kappa: f64,
    probe: &CoupledProbe,
) -> [Option<(V3, Family)>; 2] {
    // UNSOUND probe: no curvature term λ_m|g|L_m in V2 (L_m only enters there and in its estimate below).
    let lm = if probe.curvature_zero { 0.0 } else { lm };
    let Some(f) = CentreFrame::new(v, scale(ubar, -1.0)) else {
        return [None, None];
    };
    // Estimate the second-order terms at the corner (a, a) of one side (the other side's are similar: the exact
    // check decides), then build both corners with head-room and verify each.
    let polarised = probe.curvature_polarised;
    let Some(fam0) = f
        .corner(sin_a, sin_a, 1.0)
        .and_then(|n0| family(&f, n0, dir, polarised))
    else {
        return [None, None];
    };
    let g0 = norm(fam0.g);
    let nm = (1.0 + (fam0.lam_max * g0).powi(2)).sqrt();
    let sa = sin_a + HEADROOM * sin_a * (nm - 1.0) + 1e-14;
    let sb_of = |curv: f64| sin_a + HEADROOM * (sin_a * (nm - 1.0) + curv + nm * kappa + fam0.resid) + 1e-14;
    let sb = sb_of(fam0.lam_max * g0 * lm);
    let corner = |sb: f64, side: f64| {
        let n = f.corner(sa, sb, side)?;
        let fam = Family {
            eta_zero: probe.eta_zero,
            ..family(&f, n, dir, polarised)?
        };
        family_is_valid(&f, n, &fam, sin_a, lm, kappa)?;
        Some((n, fam))
    };
    if polarised == Polarisation::Off {
        return [1.0, -1.0].map(|side| corner(sb, side));
    }
    // The polarised curvature: a corner built with its smaller estimate first, else the usual one
    // (the polarised bound varies faster with the corner than the head-room covers).
    let sb_polar = sb_of((fam0.lam_max * g0 * lm).min(fam0.curv_polar));
    [1.0, -1.0].map(|side| corner(sb_polar, side).or_else(|| corner(sb, side)))
}

/// η = λ_m (X|g·f1| + Y|g·f2|) ≥ |λ(s)(g·dt)| over the box (Lemma 8).
fn family_eta(fam: &Family, chart: &BoxChart) -> f64 {
    if fam.eta_zero {
        return 0.0;
    }
    fam.lam_max * (chart.hx * dot(fam.g, chart.frame.f1).abs() + chart.hy * dot(fam.g, chart.frame.f2).abs())
}

/// N(δ)·t = n·t̄ + X(n·f1)x' + Y(n·f2)y' + λ(s)(g·t̄) + λ(s)(g·dt) with |λ(s)(g·dt)| ≤ η (Lemma 8).
fn row_of(n: V3, fam: &Family, chart: &BoxChart) -> Row {
    let (fr, tb) = (&chart.frame, chart.t_bar);
    let cx = chart.hx * dot(n, fr.f1);
    let cy = chart.hy * dot(n, fr.f2);
    let gt = dot(fam.g, tb);
    let cs = scale(fam.ell, gt);
    let constant = dot(n, tb);
    let eta = family_eta(fam, chart);
    let round = 1e-12 * (constant.abs() + cx.abs() + cy.abs() + cs[0].abs() + cs[1].abs() + cs[2].abs() + eta) + 1e-300;
    Row {
        c: [cx, cy, cs[0], cs[1], cs[2]],
        beta: -constant - eta * (1.0 + 1e-12) - round,
    }
}

/// The proven chart box: every epipole of the zeroth-order system has x ∈ [x̄ ± X], y ∈ [ȳ ± Y].
#[derive(Clone, Copy)]
struct BoxChart {
    frame: Frame,
    xbar: f64,
    ybar: f64,
    hx: f64,
    hy: f64,
    t_bar: V3,
}

/// Clip a convex polygon by a half-plane h(p) ≥ 0 (Sutherland–Hodgman; approximate: only used to choose the
/// box, which is then proven). True when the half-plane cut something off (a vertex strictly outside).
fn clip(poly: &mut Vec<[f64; 2]>, tmp: &mut Vec<[f64; 2]>, h: &HalfPlane) -> bool {
    // Most cuts leave every vertex inside: then the polygon is unchanged (the rebuild below would copy it
    // vertex by vertex), so look first.
    if poly.iter().all(|p| h.eval(*p) >= 0.0) {
        return false;
    }
    tmp.clear();
    let n = poly.len();
    let mut cut = false;
    for k in 0..n {
        let (p, q) = (poly[k], poly[(k + 1) % n]);
        let (fp, fq) = (h.eval(p), h.eval(q));
        if fp >= 0.0 {
            tmp.push(p);
        } else {
            cut = true;
        }
        if (fp >= 0.0) != (fq >= 0.0) {
            let t = fp / (fp - fq);
            tmp.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
        }
    }
    std::mem::swap(poly, tmp);
    cut
}

/// (x_lo, x_hi, y_lo, y_hi) of a polygon's vertices (infinite when it has none).
fn bounding_box(poly: &[[f64; 2]]) -> (f64, f64, f64, f64) {
    let (mut xlo, mut xhi, mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in poly {
        xlo = xlo.min(p[0]);
        xhi = xhi.max(p[0]);
        ylo = ylo.min(p[1]);
        yhi = yhi.max(p[1]);
    }
    (xlo, xhi, ylo, yhi)
}

/// Is {pivot cuts, `cuts`, extra} empty? Proven by the incremental LP (an undecided case answers false).
fn proven_empty(lp: &mut Lp2, p0: [f64; 2], pivot: &[HalfPlane; 4], cuts: &[HalfPlane], extra: HalfPlane) -> bool {
    lp.reset(p0, [0.0, 1.0]);
    for h in pivot {
        lp.cons.push(*h);
    }
    if let Step::Infeasible(_) = lp.add(extra) {
        return true;
    }
    for h in cuts {
        if let Step::Infeasible(_) = lp.add(*h) {
            return true;
        }
    }
    false
}

/// The pivot polygon clipped (approximately, in floating point) by the cuts that reach it, into `sc.poly` (in
/// order around it), the cuts that clipped it in `sc.clipping`; returns its bounding box, None when empty.
fn clip_system(ch: &Chart, cuts: &[HalfPlane], sc: &mut CoupledScratch) -> Option<(f64, f64, f64, f64)> {
    sc.poly.clear();
    sc.poly.extend_from_slice(ch.polygon());
    // The pivot polygon's vertices come as pairwise intersections: order them around their centroid.
    let k = sc.poly.len() as f64;
    let (cx, cy) = (
        sc.poly.iter().map(|p| p[0]).sum::<f64>() / k,
        sc.poly.iter().map(|p| p[1]).sum::<f64>() / k,
    );
    // A pseudo-angle (monotone in the angle, no trigonometry: this sort ran atan2 in every comparison).
    let pseudo_angle = |p: &[f64; 2]| {
        let (dx, dy) = (p[0] - cx, p[1] - cy);
        let r = 1.0 - dx / (dx.abs() + dy.abs() + 1e-300);
        if dy < 0.0 {
            -r
        } else {
            r
        }
    };
    sc.poly.sort_by(|p, q| pseudo_angle(p).total_cmp(&pseudo_angle(q)));
    sc.clipping.clear();
    let mut bbox = bounding_box(&sc.poly);
    for h in cuts.iter() {
        // A cut whose lowest point of the polygon's bounding box is clearly inside cannot cut the polygon (its
        // vertices' values are larger by far more than their rounding): one evaluation instead of one per vertex.
        let (xlo, xhi, ylo, yhi) = bbox;
        let corner = [
            if h.a[0] >= 0.0 { xlo } else { xhi },
            if h.a[1] >= 0.0 { ylo } else { yhi },
        ];
        let scale = h.a[0].abs() * xlo.abs().max(xhi.abs()) + h.a[1].abs() * ylo.abs().max(yhi.abs()) + h.b.abs();
        if h.eval(corner) > 1e-12 * scale {
            continue;
        }
        if clip(&mut sc.poly, &mut sc.tmp, h) {
            sc.clipping.push(*h);
            bbox = bounding_box(&sc.poly);
        }
        if sc.poly.is_empty() {
            return None;
        }
    }
    Some(bbox)
}

/// A box [x̄ ± X] × [ȳ ± Y] of the chart that provably holds every point of the system {pivot cuts, `cuts`}
/// (docs/method.md §3.4, Lemma 7): chosen from an approximate clipping of the pivot polygon, grown by the relative
/// `growth`, then each of its four outsides proven empty by the incremental LP. None when a side could not be proven (or the
/// clipping found nothing to bound). Returns (x̄, ȳ, X, Y).
pub fn proven_box(
    ch: &Chart,
    cuts: &[HalfPlane],
    growth: f64,
    sc: &mut CoupledScratch,
) -> Option<(f64, f64, f64, f64)> {
    let bbox = clip_system(ch, cuts, sc)?;
    let (xlo, xhi, ylo, yhi) = bbox;
    if !(xlo.is_finite() && xhi.is_finite() && ylo.is_finite() && yhi.is_finite()) {
        return None;
    }
    let (xbar, ybar) = (0.5 * (xlo + xhi), 0.5 * (ylo + yhi));
    let pad = 1e-9 * (1.0 + xbar.abs() + ybar.abs());
    let hx = 0.5 * (xhi - xlo) * (1.0 + growth) + pad;
    let hy = 0.5 * (yhi - ylo) * (1.0 + growth) + pad;
    let p0 = ch.lowest_vertex();
    let sides = [
        ([-1.0, 0.0], xbar - hx),
        ([1.0, 0.0], -(xbar + hx)),
        ([0.0, -1.0], ybar - hy),
        ([0.0, 1.0], -(ybar + hy)),
    ];
    // Outside the box: x ≤ x̄ − X  ⟺ −x + (x̄ − X) ≥ 0, etc. A subset of the cuts that is empty with a side
    // proves the whole system empty there; the cuts that clipped the polygon bound it (the others were redundant
    // when they came), so they are tried first and all cuts only when they do not suffice (a quarter of the
    // coupled test's time went to four LPs over every cut; measured: no fallback in 2.8 M sides on the 113 real
    // pairs nor in 6.5 M on the collinear and quarter families).
    let clipping = std::mem::take(&mut sc.clipping);
    for (a, b) in sides {
        let extra = HalfPlane { a, b, src: u32::MAX };
        if proven_empty(&mut sc.lp, p0, &ch.pivot_hs, &clipping, extra) {
            continue;
        }
        sc.counters.box_fallbacks += 1;
        if !proven_empty(&mut sc.lp, p0, &ch.pivot_hs, cuts, extra) {
            sc.clipping = clipping;
            sc.counters.box_unproven += 1;
            return None;
        }
    }
    sc.clipping = clipping;
    Some((xbar, ybar, hx, hy))
}

/// Consecutive edges of a proven polygon whose unit normals' cross product is below this are merged.
const NEARLY_PARALLEL: f64 = 1e-6;

/// A convex polygon of the chart that provably holds every point of the system {pivot cuts, `cuts`}: the system's
/// approximate clipping (as in [`proven_box`]) grown about its vertex centroid by the relative `growth` and by an
/// absolute pad, each edge's outside proven empty by the incremental LP (the cuts that clipped first, then all).
/// Returns its vertices (the consecutive edges' intersections), None when an edge could not be proven or the
/// clipping is degenerate. Tighter than the box where the system is long, thin and tilted.
pub fn proven_polygon(ch: &Chart, cuts: &[HalfPlane], growth: f64, sc: &mut CoupledScratch) -> Option<Vec<[f64; 2]>> {
    clip_system(ch, cuts, sc)?;
    let poly = sc.poly.clone();
    let k = poly.len();
    if k < 3 {
        return None;
    }
    let (cx, cy) = (
        poly.iter().map(|p| p[0]).sum::<f64>() / k as f64,
        poly.iter().map(|p| p[1]).sum::<f64>() / k as f64,
    );
    let area2: f64 = (0..k)
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % k]);
            (p[0] - cx) * (q[1] - cy) - (q[0] - cx) * (p[1] - cy)
        })
        .sum();
    if !(area2.abs() > 0.0) {
        return None;
    }
    let orient = area2.signum();
    let pad = 1e-9 * (1.0 + cx.abs() + cy.abs());
    let grown: Vec<[f64; 2]> = poly
        .iter()
        .map(|p| [cx + (p[0] - cx) * (1.0 + growth), cy + (p[1] - cy) * (1.0 + growth)])
        .collect();
    // Edge i: n_i·x ≤ d_i with n_i the unit outward normal of grown[i] → grown[i+1], moved out by the pad.
    let mut edges: Vec<([f64; 2], f64)> = Vec::with_capacity(k);
    for i in 0..k {
        let (p, q) = (grown[i], grown[(i + 1) % k]);
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let len = (dx * dx + dy * dy).sqrt();
        if !(len > 1e-12 * (1.0 + p[0].abs() + p[1].abs())) {
            continue;
        }
        let n = [orient * dy / len, -orient * dx / len];
        // An edge nearly parallel to the last one kept is dropped: its line would meet that one far from
        // where rounding can be trusted, and fewer half-planes only enlarge the polygon (still sound).
        if let Some(&(m, _)) = edges.last() {
            if (m[0] * n[1] - m[1] * n[0]).abs() < NEARLY_PARALLEL && m[0] * n[0] + m[1] * n[1] > 0.0 {
                continue;
            }
        }
        edges.push((n, n[0] * p[0] + n[1] * p[1] + pad));
    }
    while edges.len() > 3 {
        let ((m, _), (n, _)) = (edges[edges.len() - 1], edges[0]);
        if (m[0] * n[1] - m[1] * n[0]).abs() < NEARLY_PARALLEL && m[0] * n[0] + m[1] * n[1] > 0.0 {
            edges.pop();
        } else {
            break;
        }
    }
    if edges.len() < 3 {
        return None;
    }
    let p0 = ch.lowest_vertex();
    let clipping = std::mem::take(&mut sc.clipping);
    for &(n, d) in &edges {
        // Outside the edge: n·x ≥ d ⟺ n·x − d ≥ 0.
        let extra = HalfPlane {
            a: n,
            b: -d,
            src: u32::MAX,
        };
        if !proven_empty(&mut sc.lp, p0, &ch.pivot_hs, &clipping, extra)
            && !proven_empty(&mut sc.lp, p0, &ch.pivot_hs, cuts, extra)
        {
            sc.clipping = clipping;
            return None;
        }
    }
    sc.clipping = clipping;
    // Vertices: consecutive edge lines intersected (nearly parallel neighbours: give up, the box stands).
    let m = edges.len();
    let mut vertices = Vec::with_capacity(m);
    for i in 0..m {
        let ((a, da), (b, db)) = (edges[i], edges[(i + 1) % m]);
        let det = a[0] * b[1] - a[1] * b[0];
        if !(det.abs() > 0.5 * NEARLY_PARALLEL) {
            return None;
        }
        vertices.push([(da * b[1] - db * a[1]) / det, (a[0] * db - b[0] * da) / det]);
    }
    // Every vertex inside every edge (else the lines did not meet in order: a turn of π or more).
    for v in &vertices {
        for &(n, d) in &edges {
            if !(n[0] * v[0] + n[1] * v[1] <= d + 1e-9 * (1.0 + d.abs() + v[0].abs() + v[1].abs())) {
                return None;
            }
        }
    }
    Some(vertices)
}

/// Scratch memory of the coupled test (one per worker thread).
pub struct CoupledScratch {
    cuts: Vec<HalfPlane>,
    poly: Vec<[f64; 2]>,
    tmp: Vec<[f64; 2]>,
    /// The cuts that clipped the polygon in `proven_box`.
    clipping: Vec<HalfPlane>,
    rows: Vec<Row>,
    sources: Vec<RowSource>,
    lp: Lp2,
    /// The counts of the tests run with this scratch.
    pub counters: CoupledCounters,
    /// UNSOUND diagnostic probes (`probe.rs`); off (the default) in every sound use.
    pub probe: CoupledProbe,
}
impl CoupledScratch {
    /// Empty buffers, zero counters, no probe.
    pub fn new() -> Self {
        CoupledScratch {
            cuts: vec![],
            poly: vec![],
            tmp: vec![],
            clipping: vec![],
            rows: vec![],
            sources: vec![],
            lp: Lp2::new(),
            counters: CoupledCounters::default(),
            probe: CoupledProbe::default(),
        }
    }
}
impl Default for CoupledScratch {
    fn default() -> Self {
        Self::new()
    }
}

/// True when the coupled test proves that no rotation of the cube (centre r̄, `bound`) reaches `eps` with the
/// first `cfg.max_constraints` correspondences of `order`. False is "not proven" (the cube is kept).
pub fn prunes(
    data: &Data,
    rbar: &M3,
    bound: &CubeRotationBound,
    eps: f64,
    order: &[u32],
    cfg: &TestConfig,
    sc: &mut CoupledScratch,
) -> bool {
    matches!(test(data, rbar, bound, eps, order, cfg, sc), CoupledOutcome::Pruned)
}

/// The coupled test of a cube at level `eps` (see [`prunes`]), with the LP's candidate rotation when kept.
pub fn test(
    data: &Data,
    rbar: &M3,
    bound: &CubeRotationBound,
    eps: f64,
    order: &[u32],
    cfg: &TestConfig,
    sc: &mut CoupledScratch,
) -> CoupledOutcome {
    let mut cuts = std::mem::take(&mut sc.cuts);
    let out = match relaxed_system(data, rbar, bound, eps, order, cfg, &mut cuts) {
        Some(ch) => test_system(data, rbar, bound, eps, order, cfg, &ch, &cuts, sc),
        None => {
            sc.counters.tests += 1;
            CoupledOutcome::Kept { s: None }
        }
    };
    sc.cuts = cuts;
    out
}

/// Where a row of the coupled LP comes from: a verified corner family (its normal n̄), or a zeroth-order cut of a
/// correspondence whose families did not both verify. Rows are rebuilt from these over a smaller box.
#[derive(Clone, Copy)]
enum RowSource {
    Family(V3, Family),
    Cut(HalfPlane),
}

impl RowSource {
    /// The remainder η its row carries over `chart` (0 for a cut).
    fn eta(&self, chart: &BoxChart) -> f64 {
        match self {
            RowSource::Family(_, fam) => family_eta(fam, chart),
            RowSource::Cut(_) => 0.0,
        }
    }
    fn row(&self, chart: &BoxChart) -> Row {
        match self {
            RowSource::Family(n, fam) => row_of(*n, fam, chart),
            // h: a·(x, y) + b ≥ 0 with x = x̄ + X x', y = ȳ + Y y'.
            RowSource::Cut(h) => Row {
                c: [h.a[0] * chart.hx, h.a[1] * chart.hy, 0.0, 0.0, 0.0],
                beta: -(h.b + h.a[0] * chart.xbar + h.a[1] * chart.ybar)
                    - 1e-12 * (1.0 + h.b.abs() + (h.a[0] * chart.xbar).abs() + (h.a[1] * chart.ybar).abs()),
            },
        }
    }
}

/// The chart box (x̄ ± X, ȳ ± Y) as the rows see it.
fn box_chart(frame: Frame, xbar: f64, ybar: f64, hx: f64, hy: f64) -> BoxChart {
    let t_bar = axpy(ybar, frame.f2, axpy(xbar, frame.f1, frame.n0));
    BoxChart {
        frame,
        xbar,
        ybar,
        hx,
        hy,
        t_bar,
    }
}

/// A round is only worth its re-solve when the box's y-side shrinks at least this much (relative).
const SHRINK_MIN: f64 = 0.8;

/// The coupled test given the cube's zeroth-order system: its chart and every non-pivot cut (as the cube test
/// just built them: `feasibility::Scratch::chart` and `lp.cons[4..]` after a feasible test).
#[allow(clippy::too_many_arguments)]
pub fn test_system(
    data: &Data,
    rbar: &M3,
    bound: &CubeRotationBound,
    eps: f64,
    order: &[u32],
    cfg: &TestConfig,
    ch: &Chart,
    cuts: &[HalfPlane],
    sc: &mut CoupledScratch,
) -> CoupledOutcome {
    sc.counters.tests += 1;
    // 1. A box of the chart holding the zeroth-order feasible set (Lemma 7).
    let (xbar, ybar, hx, hy) = match proven_box(ch, cuts, COUPLED_BOX_GROWTH, sc) {
        Some(b) => b,
        None => return CoupledOutcome::Kept { s: None },
    };
    let mut bchart = box_chart(ch.frame, xbar, ybar, hx, hy);

    // 2. Rows: two coupled corners per correspondence, else its zeroth-order cuts as constant rows.
    let a = inflate(eps);
    let sin_a = a.sin();
    let dir = Directional::new(bound, rbar);
    // max |Kᵀδ| over the box ≤ σ Σ_k |row k of K|; κ' adds the rounding of K.
    let lm = dir.sigma * (0..3).map(|r| norm(dir.k[r])).sum::<f64>() * (1.0 + 1e-12);
    let kappa = dir.kappa + 1e-12 * lm;
    sc.rows.clear();
    sc.sources.clear();
    let limit = cfg.max_constraints.min(order.len());
    // A subset of the rows is a relaxation of the whole LP (the box and the rows of one correspondence do not
    // depend on the others), so its verified infeasibility prunes: try the first `coupled_prefix`
    // correspondences of the order (the hardest ones) before building and solving the whole system.
    let prefix = if cfg.coupled_prefix > 0 && cfg.coupled_prefix < limit {
        cfg.coupled_prefix
    } else {
        usize::MAX
    };
    let mut warm = None;
    // The cube test added each correspondence's cuts together, in the order: `next_cut` walks them along, so a
    // correspondence's cuts are found without a scan of all (were they not together, some would be missed: fewer
    // rows, a weaker LP, never an unsound one).
    let mut next_cut = 0;
    for (k, &i) in order[..limit].iter().enumerate() {
        if k == prefix {
            let ans = dual_simplex(&sc.rows);
            if let Some(l) = &ans.lambdas {
                if verify_box_lp(&sc.rows, l) {
                    sc.counters.pruned += 1;
                    sc.counters.pruned_by_prefix += 1;
                    return CoupledOutcome::Pruned;
                }
            }
            warm = ans.basis;
        }
        let first_cut = next_cut;
        while next_cut < cuts.len() && cuts[next_cut].src == i {
            next_cut += 1;
        }
        let iu = i as usize;
        let ubar = mat_t_vec(rbar, data.vp[iu]);
        let kappa_i = sc.probe.kappa_of(kappa, data.vp[iu]);
        sc.counters.correspondences += 1;
        let [r1, r2] = coupled_rows(data.v[iu], ubar, sin_a, &dir, lm, kappa_i, &sc.probe);
        for (n, fam) in [r1, r2].into_iter().flatten() {
            let src = RowSource::Family(n, fam);
            sc.rows.push(src.row(&bchart));
            sc.sources.push(src);
        }
        if r1.is_none() || r2.is_none() {
            sc.counters.fallbacks += 1;
            let own: &[HalfPlane] = if i == ch.pivot_idx {
                &ch.pivot_hs
            } else {
                &cuts[first_cut..next_cut]
            };
            for h in own {
                let src = RowSource::Cut(*h);
                sc.rows.push(src.row(&bchart));
                sc.sources.push(src);
            }
        }
    }
    // 3. The LP.
    let mut dual = dual_simplex_from(&sc.rows, warm.as_ref());
    let mut shrunk = false;
    for _ in 0..cfg.coupled_shrink {
        if dual.lambdas.is_some() {
            break;
        }
        // Worth it only when the LP's most feasible point needs the remainders η: if it satisfies every row even
        // without them, no smaller box is likely to make the LP infeasible (efficiency only).
        let needs_eta = match dual.point {
            Some(z) => sc.rows.iter().zip(sc.sources.iter()).any(|(r, src)| {
                let slack: f64 = (0..5).map(|q| r.c[q] * z[q]).sum::<f64>() - r.beta;
                slack < src.eta(&bchart)
            }),
            None => true,
        };
        if !needs_eta {
            break;
        }
        // 4. A smaller box (Lemma 8'): the LP's own bounds on y' hold every epipole, and η shrinks with the box;
        //    rebuild the rows over it and solve again. Only y: x is the coordinate across the pivot's epipolar
        //    plane (the chart's f1 is the normal of the pivot's (v, w̄) plane), which the pivot's own cuts already
        //    bound tightly; y runs along it, where the zeroth-order cuts of the other correspondences meet at
        //    shallow angles and the box is long (measured on a quarter-patch pair: the coupled LP's y-range is
        //    4–35 % of the box, its x-range 25–100 %; bounding x too pruned 0.2 % more cubes for twice the bounds).
        let hi = upper_bound_of(&sc.rows, [0.0, 1.0, 0.0, 0.0, 0.0]);
        let lo = -upper_bound_of(&sc.rows, [0.0, -1.0, 0.0, 0.0, 0.0]);
        let w = 0.5 * (hi - lo);
        // lo > hi: empty in exact terms too, but left to the check of a solve's certificate (rare).
        if !(lo <= hi && w < SHRINK_MIN) {
            break;
        }
        shrunk = true;
        let b = bchart;
        // y = ȳ + Y y' with y' ∈ [lo, hi]: the new centre and half-width, padded for their rounding.
        let yb2 = b.ybar + b.hy * 0.5 * (hi + lo);
        let hy2 = b.hy * w + 1e-12 * (yb2.abs() + b.hy) + 1e-300;
        bchart = box_chart(b.frame, b.xbar, yb2, b.hx, hy2);
        sc.rows.clear();
        for src in sc.sources.iter() {
            sc.rows.push(src.row(&bchart));
        }
        dual = dual_simplex(&sc.rows);
    }
    sc.counters.shrink_tests += u64::from(shrunk);
    match dual.lambdas {
        Some(l) if verify_box_lp(&sc.rows, &l) => {
            sc.counters.pruned += 1;
            sc.counters.shrink_pruned += u64::from(shrunk);
            CoupledOutcome::Pruned
        }
        Some(_) => {
            sc.counters.unverified += 1;
            CoupledOutcome::Kept { s: None }
        }
        None => CoupledOutcome::Kept {
            s: dual.point.map(|z| [z[2], z[3], z[4]]),
        },
    }
}

/// Outcome of the coupled test of one cube.
#[derive(Clone, Copy, Debug)]
pub enum CoupledOutcome {
    /// Proven: no rotation of the cube reaches the level.
    Pruned,
    /// Not proven. `s`: the scaled rotation offset (δ = σ·s) of the LP's most feasible point, when the LP was
    /// solved — a rotation worth scoring for the upper bound (it is only a candidate).
    Kept {
        /// δ/σ of the LP's most feasible point, when the LP was solved.
        s: Option<V3>,
    },
}

#[cfg(test)]
mod tests;
