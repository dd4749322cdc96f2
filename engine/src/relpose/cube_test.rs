//! The relaxed feasibility test of one rotation cube (or one fixed rotation) at one error level
//! (docs/method.md §3–§4): "is there an epipole t such that every correspondence's relaxed hull contains t?"
//! Infeasible ⇒ no rotation in the cube reaches the level. Feasible or undecided ⇒ the cube stays.

use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::lens::{angle_ge, build_lens_into, Lens, LensResult};
use crate::relpose::lp2d::{bounded_polygon_into, HalfPlane, Lp2, NeverSatisfied, Step};

/// Extra angle (radians) added to every cap radius before cuts are built: a further relaxation that
/// absorbs rounding in the cut normals and the LP (docs/method.md §6).
#[inline(always)]
pub fn inflate(eps: f64) -> f64 {
    eps + 1e-12 + 1e-9 * eps
}

/// Which linear cuts stand for a correspondence's hull in the LP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cuts {
    /// The paper's two bitangent planes per correspondence (the "lune"); the pivot keeps its tips so that
    /// the LP is bounded.
    Lune,
    /// Bitangent planes plus the two cheirality tips (outer polyhedral approximation of the hull).
    Hull,
}

/// How one cube test runs (every choice is sound; they trade pruning power for time).
#[derive(Clone, Copy, Debug)]
pub struct TestConfig {
    /// The cuts of each correspondence's hull.
    pub cuts: Cuts,
    /// Rounds of lazy exact cuts after the LP finds a point (0 = none).
    pub lazy_rounds: u32,
    /// Paper's Y_low/Y_high strip test as an early exit.
    pub strip_test: bool,
    /// Choose as pivot a well-separated correspondence among the first few in the order (else the first).
    pub smart_pivot: bool,
    /// Only the first `max_constraints` correspondences of the order are used (a subset of the constraints is
    /// still a relaxation, so this is sound; it trades pruning power for time on feasible cubes).
    pub max_constraints: usize,
    /// Tighten the bitangent cuts with the directional rotation margin (docs/method.md §5.3).
    pub directional: bool,
    /// Add the cheirality tips of non-pivot correspondences (Cuts::Hull).
    pub tips: bool,
    /// How many constraining correspondences the smart pivot choice looks at.
    pub pivot_scan: usize,
    /// The directional tightening is applied to the first `directional_prefix` correspondences of the order only.
    pub directional_prefix: usize,
    /// The coupled test first solves the LP of the first `coupled_prefix` correspondences of the order alone
    /// (0 = always the whole system).
    pub coupled_prefix: usize,
    /// Rounds of the coupled test's box shrinking by its own LP bounds when the whole system is feasible
    /// (docs/method.md §3.4, "A smaller box"; 0 = none).
    pub coupled_shrink: usize,
    /// Keep every lens of the test in the scratch even without lazy rounds, so that a continued test with lazy
    /// rounds can use them.
    pub keep_lenses: bool,
    /// Continue the last test on the scratch where it matches (`test`; docs/method.md §4, "A test continued").
    pub resume: bool,
}

/// Which part of the test proved a cube empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrunedBy {
    /// The paper's strip test (Y_low > Y_high).
    Strip,
    /// The zeroth-order LP of the relaxed hulls.
    Lp,
    /// A round of lazy exact-hull cuts after the LP.
    Lazy,
    /// The coupled first-order test (`coupled.rs`), after the LP found the cube feasible.
    Coupled,
}

/// What one cube test decided.
#[derive(Clone, Copy, Debug)]
pub enum Outcome {
    /// Proven: no rotation of the cube reaches the level with any epipole.
    Pruned {
        /// The part of the test that proved it.
        by: PrunedBy,
        /// The correspondence whose cut closed the system.
        killer: u32,
    },
    /// Feasible; `t` is the LP's epipole (unit); `verified` when t is inside every exact relaxed hull.
    Feasible {
        /// The LP's epipole (unit, camera-1 frame).
        t: V3,
        /// t lies inside every exact relaxed hull.
        verified: bool,
    },
}

/// Scratch memory reused across tests on one worker thread.
pub struct Scratch {
    /// The 2-variable LP of the last test (its cuts stay for the coupled test and the region's bounds).
    pub lp: Lp2,
    /// The lenses of the last test, for its lazy rounds.
    pub lenses: LensList,
    /// 1-D solves of the exact lens computations, summed (the work unit of the statistics).
    pub one_d_solves: u64,
    /// Correspondences examined by the last test (its cost driver).
    pub examined: u64,
    /// After a test that ended feasible with a chart: that chart; `lp.cons` then holds the pivot's four cuts
    /// followed by every other cut of the relaxed system (the coupled test reuses them).
    pub chart: Option<Chart>,
    /// Where the last test, if it ended feasible without lazy rounds, can be continued (`resume`).
    resume: Option<ResumePoint>,
    /// The last test continued the one before it (`TestConfig::resume`): `examined` then counts both.
    pub continued: bool,
}
impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

impl Scratch {
    /// The next test starts afresh, even with `TestConfig::resume` (a new cube's chain of tests begins).
    pub fn forget_resume(&mut self) {
        self.resume = None;
    }
    /// A test with these arguments and `cfg.resume` would continue the last test rather than start again: the same
    /// cube, level, order and cuts, at least as many correspondences, and the lenses kept if it has lazy rounds.
    pub fn can_resume(
        &self,
        eps: f64,
        rbar: &M3,
        bound: Option<&CubeRotationBound>,
        order: &[u32],
        cfg: &TestConfig,
    ) -> bool {
        let (Some(r), true) = (&self.resume, self.chart.is_some()) else {
            return false;
        };
        let a = &r.cfg;
        r.eps == eps
            && r.rbar == *rbar
            && r.sqrt3_sigma == bound.map(|b| b.sqrt3_sigma)
            && r.order == (order.as_ptr() as usize, order.len())
            && a.cuts == cfg.cuts
            && a.strip_test == cfg.strip_test
            && a.smart_pivot == cfg.smart_pivot
            && a.directional == cfg.directional
            && a.tips == cfg.tips
            && a.pivot_scan == cfg.pivot_scan
            && a.directional_prefix == cfg.directional_prefix
            && a.max_constraints <= cfg.max_constraints
            && (r.lenses || cfg.lazy_rounds == 0)
    }
    /// Empty scratch memory.
    pub fn new() -> Self {
        Scratch {
            lp: Lp2::new(),
            lenses: LensList::default(),
            one_d_solves: 0,
            examined: 0,
            chart: None,
            resume: None,
            continued: false,
        }
    }
}

/// The lenses of one test, for its lazy rounds. Slots are reused from test to test so that each lens is built
/// in place (`build_lens_into`) rather than moved into the list.
#[derive(Default)]
pub struct LensList {
    slots: Vec<(u32, Lens)>,
    len: usize,
}
impl LensList {
    /// Forget every lens (the slots stay allocated).
    pub fn clear(&mut self) {
        self.len = 0;
    }
    /// The slot after the last kept lens; what is written there counts only after `commit`.
    pub fn next_slot(&mut self) -> &mut (u32, Lens) {
        if self.slots.len() == self.len {
            self.slots.push((0, Lens::default()));
        }
        &mut self.slots[self.len]
    }
    /// Keep what was written into `next_slot`.
    pub fn commit(&mut self) {
        self.len += 1;
    }
    /// Keep the lens `l` of correspondence `i`.
    pub fn push(&mut self, i: u32, l: Lens) {
        *self.next_slot() = (i, l);
        self.commit();
    }
    /// The kept lenses, with their correspondences.
    pub fn iter(&self) -> std::slice::Iter<'_, (u32, Lens)> {
        self.slots[..self.len].iter()
    }
}

/// Correspondences as unit bearings: v (camera 1) and vp (camera 2).
pub struct Data {
    /// Bearings in camera 1 (unit).
    pub v: Vec<V3>,
    /// The matching bearings in camera 2 (unit).
    pub vp: Vec<V3>,
}

/// The chart's frame (camera-1 frame, orthonormal): the epipole t ∝ n0 + x·f1 + y·f2.
#[derive(Clone, Copy)]
pub struct Frame {
    /// The chart's origin direction (unit).
    pub n0: V3,
    /// The chart's first axis (unit, ⟂ n0).
    pub f1: V3,
    /// The chart's second axis (unit, ⟂ n0 and f1).
    pub f2: V3,
}
impl Frame {
    /// The cut {t : n·t ≥ 0} on the chart: a half-plane in (x, y), from correspondence `src`, or never satisfied.
    #[inline(always)]
    pub fn half_plane(&self, n: V3, src: u32) -> Result<Option<HalfPlane>, NeverSatisfied> {
        HalfPlane::new([dot(n, self.f1), dot(n, self.f2)], dot(n, self.n0), src)
    }
    /// The unit epipole of chart point p.
    #[inline(always)]
    pub fn lift(&self, p: [f64; 2]) -> V3 {
        normalize(axpy(p[1], self.f2, axpy(p[0], self.f1, self.n0)))
    }
}

/// A tighter bitangent normal for a rotation cube. The cap construction uses b = a + ρ (every rotated bearing
/// within ρ of ū); the directional margin m(n) bounds how far n·(Rᵀv') can rise above n·ū over the cube, so any
/// unit n with n·v ≥ sin a and n·w̄ − m(n) ≥ sin a is a valid cut (docs/method.md §5.3). The corner is recomputed
/// for sin b' = sin a + m(n_old) and kept only if it passes that exact check; otherwise `n_old` is returned.
// One round: iterating the tightening from its own result was measured to remove no further cubes.
/// Head-room on the directional margin when the corner is recomputed (the margin changes with the normal; the
/// exact check decides). 1.002 and 1.0002 were measured: no fewer cubes.
const TIGHTEN_FACTOR: f64 = 1.02;

/// Per-cube data of the directional margin in the camera-1 frame: m(n) = σ‖K(n × ū)‖₁ + κ with K = J_l(r̄)ᵀR̄
/// (since R̄n × v' = R̄(n × ū)), and a Lipschitz constant L of m: |m(n1) − m(n2)| ≤ L·|n1 − n2|.
pub struct Directional {
    /// K = J_l(r̄)ᵀR̄.
    pub k: M3,
    /// The cube's first-order rotation radius σ (radians).
    pub sigma: f64,
    /// The cube's second-order remainder κ (radians).
    pub kappa: f64,
    lipschitz: f64,
}
impl Directional {
    /// The margin's data for the cube of bound `bd` around the rotation `rbar`.
    pub fn new(bd: &CubeRotationBound, rbar: &M3) -> Self {
        let k = mat_mul(&transpose(&bd.jl), rbar);
        // ‖Kx‖₁ ≤ (max column sum of |K|)·‖x‖₁ ≤ (max column sum)·√3·|x|, and |(n1 − n2) × ū| ≤ |n1 − n2|.
        let colmax = (0..3)
            .map(|j| (0..3).map(|i| k[i][j].abs()).sum::<f64>())
            .fold(0.0, f64::max);
        Directional {
            k,
            sigma: bd.sigma,
            kappa: bd.kappa,
            lipschitz: bd.sigma * colmax * 3f64.sqrt() * (1.0 + 1e-9),
        }
    }
    #[inline(always)]
    fn margin(&self, n: V3, w: V3) -> f64 {
        let c = cross(n, w);
        let m = mat_vec(&self.k, c);
        (self.sigma * (m[0].abs() + m[1].abs() + m[2].abs())) * (1.0 + 1e-12) + self.kappa
    }
}

/// A tighter bitangent normal for a rotation cube. The cap construction uses b = a + ρ (every rotated bearing
/// within ρ of ū); the directional margin m(n) bounds how far n·(Rᵀv') can rise above n·ū over the cube, so any
/// unit n with n·v ≥ sin a and n·w̄ − m(n) ≥ sin a is a valid cut (docs/method.md §3.3). The corner is recomputed
/// for sin b' = sin a + 1.02·m(n_old) and kept only if it passes that check (first by the Lipschitz bound of m,
/// else by evaluating m again); otherwise `n_old` is returned.
#[inline]
fn tighten(l: &Lens, n_old: V3, side: f64, dir: &Directional) -> V3 {
    let m_old = dir.margin(n_old, l.w);
    let sb = l.sin_a + m_old * TIGHTEN_FACTOR;
    if sb >= dot(n_old, l.w) || l.sin_g <= 1e-9 {
        return n_old;
    }
    let x = l.sin_a;
    let y = (sb - l.sin_a * l.cos_g) / l.sin_g;
    let z2 = 1.0 - x * x - y * y;
    if z2 <= 0.0 {
        return n_old;
    }
    let n = axpy(side * z2.sqrt(), l.e3, add(scale(l.e1, x), scale(l.e2, y)));
    if dot(n, l.v) < l.sin_a {
        return n_old;
    }
    let slack = dot(n, l.w) - l.sin_a;
    if slack - (m_old + dir.lipschitz * norm(sub(n, n_old))) >= 0.0 || slack - dir.margin(n, l.w) >= 0.0 {
        n
    } else {
        n_old
    }
}

/// Test rotation R̄ (rows = R̄) at level `eps`, with per-point rotation radius from `bound` (None: exact
/// rotation, radius 0). `order` lists correspondence indices in the order they are added.
/// Angular slack (radians) below which a lazy-cut violation is ignored.
pub const LAZY_SLACK: f64 = 1e-10;

/// The camera-1 bearing and relaxed lens of correspondence i at radii (a, a + ρ_i) for a cube (ρ_i from
/// `bound`), or (a, a) for a fixed rotation.
#[inline]
fn relaxed_lens(data: &Data, rbar: &M3, bound: Option<&CubeRotationBound>, sca: (f64, f64), i: u32) -> LensResult {
    let mut l = Lens::default();
    if relaxed_lens_into(&mut l, data, rbar, bound, sca, i) {
        LensResult::Lens(l)
    } else {
        LensResult::Free
    }
}

/// `relaxed_lens` writing into `out`; false when the correspondence constrains nothing at this level.
pub(crate) fn relaxed_lens_into(
    out: &mut Lens,
    data: &Data,
    rbar: &M3,
    bound: Option<&CubeRotationBound>,
    sca: (f64, f64),
    i: u32,
) -> bool {
    let i = i as usize;
    let u = mat_t_vec(rbar, data.vp[i]);
    let scb = match bound {
        None => sca,
        Some(bd) => match bd.sin_cos_radius(data.vp[i]) {
            None => return false,
            // b = a + ρ by angle addition.
            Some((sr, cr)) => (sca.0 * cr + sca.1 * sr, sca.1 * cr - sca.0 * sr),
        },
    };
    build_lens_into(out, data.v[i], scale(u, -1.0), sca, scb)
}

/// The normalisation chart of one test (docs/method.md §4): t = n0 + x·f1 + y·f2, from the pivot's lens, with
/// the pivot's four cuts and their polygon.
pub struct Chart {
    /// The chart's frame.
    pub frame: Frame,
    /// The pivot's position in the constraint order.
    pub pivot_pos: usize,
    /// The pivot correspondence.
    pub pivot_idx: u32,
    /// The pivot's relaxed lens.
    pub pivot_lens: Lens,
    /// The pivot's four cuts on the chart.
    pub pivot_hs: [HalfPlane; 4],
    poly_buf: [[f64; 2]; 8],
    n_poly: usize,
}
impl Chart {
    /// The polygon of the pivot's four cuts (chart coordinates).
    pub fn polygon(&self) -> &[[f64; 2]] {
        &self.poly_buf[..self.n_poly]
    }
    /// The polygon's vertex with the lowest y (a feasible start for the pivot's cuts).
    pub fn lowest_vertex(&self) -> [f64; 2] {
        let mut p0 = self.poly_buf[0];
        for q in self.polygon() {
            if q[1] < p0[1] {
                p0 = *q;
            }
        }
        p0
    }
}

/// What choosing the pivot gave.
pub enum ChartResult {
    /// Nothing constrains t at this level: every epipole works.
    Free,
    /// A degenerate pivot: the test cannot decide (the cube is kept).
    Undecided(V3),
    /// The chart of the test.
    Chart(Chart),
}

/// Pivot choice and chart: the first correspondence in the order that constrains t (paper), or the
/// best-separated of the first `pivot_scan` (largest sin γ gives the narrowest strip).
pub fn chart(
    data: &Data,
    rbar: &M3,
    bound: Option<&CubeRotationBound>,
    sca: (f64, f64),
    order: &[u32],
    cfg: &TestConfig,
) -> ChartResult {
    let mut pivot: Option<(usize, Lens)> = None;
    let mut best_sin = -1.0;
    let scan = if cfg.smart_pivot { cfg.pivot_scan } else { 1 };
    let mut seen = 0;
    for (k, &i) in order.iter().enumerate() {
        if let LensResult::Lens(l) = relaxed_lens(data, rbar, bound, sca, i) {
            let sg = l.sin_g;
            if sg > best_sin {
                best_sin = sg;
                pivot = Some((k, l));
            }
            seen += 1;
            if seen >= scan {
                break;
            }
        }
    }
    let (pivot_pos, pl) = match pivot {
        None => return ChartResult::Free,
        Some(p) => p,
    };
    let pivot_idx = order[pivot_pos];
    let n0 = pl.centre();
    let f1 = pl.e3;
    let f2 = cross(n0, f1);
    let frame = Frame { n0, f1, f2 };
    let mut pivot_hs: [HalfPlane; 4] = [HalfPlane {
        a: [0.0, 0.0],
        b: 0.0,
        src: 0,
    }; 4];
    for (k, n) in pl.cuts().into_iter().enumerate() {
        match frame.half_plane(n, pivot_idx) {
            Ok(Some(h)) => pivot_hs[k] = h,
            // The centre is inside the lens so no pivot cut can be constant; treat as undecided.
            _ => return ChartResult::Undecided(n0),
        }
    }
    let mut poly_buf = [[0.0; 2]; 8];
    let n_poly = bounded_polygon_into(&pivot_hs, &mut poly_buf);
    if n_poly == 0 {
        return ChartResult::Undecided(n0);
    }
    ChartResult::Chart(Chart {
        frame,
        pivot_pos,
        pivot_idx,
        pivot_lens: pl,
        pivot_hs,
        poly_buf,
        n_poly,
    })
}

/// The cut normals of one non-pivot correspondence (position k in the order): bitangent corners (tightened by
/// the directional margin in the prefix), then the tips when `cfg.tips`; the lune's two planes in paper mode.
#[inline]
pub(crate) fn cut_normals(l: &Lens, k: usize, cfg: &TestConfig, directional: Option<&Directional>) -> [Option<V3>; 4] {
    match cfg.cuts {
        Cuts::Hull => {
            let cs = l.cuts();
            let (c1, c2) = match (directional, l.corners) {
                (Some(dir), Some(_)) if k < cfg.directional_prefix => {
                    (tighten(l, cs[2], 1.0, dir), tighten(l, cs[3], -1.0, dir))
                }
                _ => (cs[2], cs[3]),
            };
            // Bitangent planes first: they are the tight ones.
            if cfg.tips {
                [Some(c1), Some(c2), Some(cs[0]), Some(cs[1])]
            } else {
                [Some(c1), Some(c2), None, None]
            }
        }
        Cuts::Lune => match l.lune_cuts() {
            Some([c1, c2]) => [Some(c1), Some(c2), None, None],
            None => [None; 4],
        },
    }
}

/// Every cut of the relaxed system of a cube at level `eps` (the pivot's four and those of the other
/// correspondences of the prefix), as half-planes of the chart. None when the test could not even start
/// (nothing constrains t, or a degenerate pivot) or a cut is constant and negative (then `test` prunes).
pub fn relaxed_system(
    data: &Data,
    rbar: &M3,
    bound: &CubeRotationBound,
    eps: f64,
    order: &[u32],
    cfg: &TestConfig,
    out: &mut Vec<HalfPlane>,
) -> Option<Chart> {
    let a = inflate(eps);
    if a >= std::f64::consts::FRAC_PI_2 {
        return None;
    }
    let sca = a.sin_cos();
    let directional = if cfg.directional {
        Some(Directional::new(bound, rbar))
    } else {
        None
    };
    let ch = match chart(data, rbar, Some(bound), sca, order, cfg) {
        ChartResult::Chart(c) => c,
        _ => return None,
    };
    out.clear();
    let limit = cfg.max_constraints.min(order.len());
    for (k, &i) in order[..limit].iter().enumerate() {
        if k == ch.pivot_pos {
            continue;
        }
        let l = match relaxed_lens(data, rbar, Some(bound), sca, i) {
            LensResult::Free => continue,
            LensResult::Lens(l) => l,
        };
        for n in cut_normals(&l, k, cfg, directional.as_ref()).iter().flatten() {
            match ch.frame.half_plane(*n, i) {
                Err(NeverSatisfied) => return None,
                Ok(None) => {}
                Ok(Some(h)) => out.push(h),
            }
        }
    }
    Some(ch)
}

/// The state of a test that ended feasible (no lazy rounds), for a test that continues it (`TestConfig::resume`):
/// the test it belongs to, the next position of the order and the strip bounds; the chart is `Scratch::chart` and the
/// LP `Scratch::lp`. The lens list is only read (by lazy rounds) when `lenses` says it is complete.
struct ResumePoint {
    eps: f64,
    rbar: M3,
    /// The cube's √3σ (None: a fixed rotation) and the order (its address and length): cheap checks that the
    /// caller continues the same test; `Scratch::forget_resume` at each cube is what guarantees it.
    sqrt3_sigma: Option<f64>,
    order: (usize, usize),
    cfg: TestConfig,
    next: usize,
    /// Every lens of the test is in `Scratch::lenses` (each test of the chain kept them).
    lenses: bool,
    xlo: f64,
    xhi: f64,
    ylo: f64,
    yhi: f64,
}
/// The cube test (see the module's doc): Pruned only when no epipole satisfies the relaxed system of the first
/// `cfg.max_constraints` correspondences of `order`. With `cfg.resume` it continues the last test on `scratch` when
/// that test ended feasible on the same cube (`rbar`, `bound`), level and `order`, with the same cuts and at most as
/// many correspondences (and kept its lenses, if `cfg` has lazy rounds): its LP then holds exactly the cuts this test
/// would add first, in the same order, so the outcome is that of a fresh test (the incremental LP is deterministic)
/// without building them again (the cube's size and the order's address are checked too; a new cube's tests start
/// with `Scratch::forget_resume`).
pub fn test(
    data: &Data,
    rbar: &M3,
    bound: Option<&CubeRotationBound>,
    eps: f64,
    order: &[u32],
    cfg: &TestConfig,
    scratch: &mut Scratch,
) -> Outcome {
    if !(cfg.resume && scratch.can_resume(eps, rbar, bound, order, cfg)) {
        scratch.resume = None;
    }
    scratch.continued = scratch.resume.is_some();
    let a = inflate(eps);
    let sca = a.sin_cos();
    let keep = cfg.lazy_rounds > 0 || cfg.keep_lenses;
    let directional = match (cfg.directional, bound) {
        (true, Some(bd)) => Some(Directional::new(bd, rbar)),
        _ => None,
    };
    let (ch, from, lenses, (xlo, xhi), (mut ylo, mut yhi)) = match (scratch.resume.take(), scratch.chart.take()) {
        (Some(r), Some(ch)) => (ch, r.next, r.lenses && keep, (r.xlo, r.xhi), (r.ylo, r.yhi)),
        _ => {
            scratch.lenses.clear();
            if a >= std::f64::consts::FRAC_PI_2 {
                return Outcome::Feasible {
                    t: [0.0, 0.0, 1.0],
                    verified: true,
                };
            }
            // 1. Pivot and chart.
            let ch = match chart(data, rbar, bound, sca, order, cfg) {
                ChartResult::Free => {
                    return Outcome::Feasible {
                        t: [0.0, 0.0, 1.0],
                        verified: true,
                    }
                }
                ChartResult::Undecided(n0) => return Outcome::Feasible { t: n0, verified: false },
                ChartResult::Chart(c) => c,
            };
            let c = [0.0, 1.0];
            let p0 = ch.lowest_vertex();
            let (mut xlo, mut xhi) = (f64::INFINITY, f64::NEG_INFINITY);
            for q in ch.polygon() {
                xlo = xlo.min(q[0]);
                xhi = xhi.max(q[0]);
            }
            // Widen the strip by a rounding allowance: the strip test must only use a superset of the pivot polygon.
            let pad = 1e-9 * (1.0 + xlo.abs().max(xhi.abs()));
            let lp = &mut scratch.lp;
            lp.reset(p0, c);
            for h in ch.pivot_hs {
                lp.cons.push(h);
            }
            if keep {
                scratch.lenses.push(ch.pivot_idx, ch.pivot_lens);
            }
            (ch, 0, keep, (xlo - pad, xhi + pad), (f64::NEG_INFINITY, f64::INFINITY))
        }
    };
    let (pivot_pos, frame) = (ch.pivot_pos, &ch.frame);
    let lp = &mut scratch.lp;
    let strip_margin = 1e-10;

    // 2. The other correspondences, in order.
    let add_cut = |lp: &mut Lp2, h: HalfPlane, ylo: &mut f64, yhi: &mut f64| -> Option<PrunedBy> {
        if cfg.strip_test {
            // Over the pivot's x-range the constraint bounds y from one side (a_y ≠ 0).
            let (ax, ay, b) = (h.a[0], h.a[1], h.b);
            if ay > 1e-9 {
                let y = ((-b - ax * xlo) / ay).min((-b - ax * xhi) / ay);
                if y > *ylo {
                    *ylo = y;
                }
            } else if ay < -1e-9 {
                let y = ((-b - ax * xlo) / ay).max((-b - ax * xhi) / ay);
                if y < *yhi {
                    *yhi = y;
                }
            }
            if *ylo > *yhi + strip_margin * (1.0 + ylo.abs().max(yhi.abs())) {
                return Some(PrunedBy::Strip);
            }
        }
        match lp.add(h) {
            Step::Ok => None,
            Step::Infeasible(_) => Some(PrunedBy::Lp),
        }
    };
    let limit = cfg.max_constraints.min(order.len());
    let mut local_lens = Lens::default();
    for (k, &i) in order[..limit].iter().enumerate().skip(from) {
        scratch.examined = k as u64 + 1;
        if k == pivot_pos {
            continue;
        }
        let l: &Lens = if keep {
            let slot = scratch.lenses.next_slot();
            if !relaxed_lens_into(&mut slot.1, data, rbar, bound, sca, i) {
                continue;
            }
            slot.0 = i;
            &slot.1
        } else {
            if !relaxed_lens_into(&mut local_lens, data, rbar, bound, sca, i) {
                continue;
            }
            &local_lens
        };
        let hs = cut_normals(l, k, cfg, directional.as_ref());
        for n in hs.iter().flatten() {
            match frame.half_plane(*n, i) {
                Err(NeverSatisfied) => {
                    return Outcome::Pruned {
                        by: PrunedBy::Lp,
                        killer: i,
                    }
                }
                Ok(None) => {}
                Ok(Some(h)) => {
                    if let Some(by) = add_cut(lp, h, &mut ylo, &mut yhi) {
                        scratch.one_d_solves += lp.one_d_solves;
                        lp.one_d_solves = 0;
                        return Outcome::Pruned { by, killer: i };
                    }
                }
            }
        }
        if keep {
            scratch.lenses.commit();
        }
    }

    // 3. Lazy exact cuts: separate the LP point from any exact relaxed hull it is outside of.
    let mut verified = false;
    // π/2 − LAZY_SLACK as (sin, cos).
    let (inside_s, inside_c) = (LAZY_SLACK.cos(), LAZY_SLACK.sin());
    for _round in 0..cfg.lazy_rounds {
        let mut t = frame.lift(lp.p);
        let mut violated = false;
        for (i, l) in scratch.lenses.iter() {
            let (n, sin_d, cos_d) = l.nearest_sc(scale(t, -1.0));
            // Within LAZY_SLACK of the hull counts as inside: a cut for a rounding-level violation is nearly
            // parallel to the previous one and only feeds the LP degenerate input (the witness is scored by its
            // exact cost anyway).
            if angle_ge(sin_d, cos_d, inside_s, inside_c) {
                continue;
            }
            violated = true;
            match frame.half_plane(n, *i) {
                Err(NeverSatisfied) => {
                    return Outcome::Pruned {
                        by: PrunedBy::Lazy,
                        killer: *i,
                    }
                }
                Ok(None) => {}
                Ok(Some(h)) => {
                    if let Step::Infeasible(_) = lp.add(h) {
                        scratch.one_d_solves += lp.one_d_solves;
                        lp.one_d_solves = 0;
                        return Outcome::Pruned {
                            by: PrunedBy::Lazy,
                            killer: *i,
                        };
                    }
                    t = frame.lift(lp.p);
                }
            }
        }
        if !violated {
            verified = true;
            break;
        }
    }
    scratch.one_d_solves += lp.one_d_solves;
    lp.one_d_solves = 0;
    let t = frame.lift(lp.p);
    if cfg.lazy_rounds == 0 {
        scratch.resume = Some(ResumePoint {
            eps,
            rbar: *rbar,
            sqrt3_sigma: bound.map(|b| b.sqrt3_sigma),
            order: (order.as_ptr() as usize, order.len()),
            cfg: *cfg,
            next: limit,
            lenses,
            xlo,
            xhi,
            ylo,
            yhi,
        });
    }
    scratch.chart = Some(ch);
    Outcome::Feasible { t, verified }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
pub(crate) mod soundness;
