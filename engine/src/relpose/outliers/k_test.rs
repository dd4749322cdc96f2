//! The K-outlier cube test (docs/method.md §10.1): how many pairwise-disjoint sets of correspondences, each of which
//! no pose of the cube fits within the level, can be found greedily. If d such sets exist, every pose of the cube
//! violates at least one correspondence of each, so it fits at most N − d correspondences within the level.
//!
//! Each set comes from one infeasible 2-variable LP: the incremental LP (`lp2d`) names the two earlier cuts that,
//! with the cut it failed on, are infeasible on their own (Helly's theorem in the plane, made constructive by
//! Seidel's step); their correspondences, together with the chart's pivot when no other member's lens holds the
//! chart's normal in its interior (the chart only represents epipoles with n0·t > 0), form the set. The set is
//! removed and the LP is solved again on what is left, until `need` sets are found or the rest is feasible.
//! When the greedy packing falls short, the test branches (docs/method.md §10.1, Lemma 15): every pose violates a
//! member q of a found set, so "every pose violates ≥ k of A" follows from "every pose violates ≥ k − 1 of A \ {q}"
//! for every member q; a budget of LP restarts bounds the work (over budget: not pruned, the cube is kept).
//!
//! Only relaxations that hold for every subset of the correspondences are used: each correspondence's own cuts
//! (bitangent corners, tightened by the directional margin, and tips; Lemmas 2, 5 and §3.3 hold per
//! correspondence). The coupled test, the strip test, the lazy rounds and prefixes of the order are not used here:
//! the coupled test's box is proven from all the correspondences at once, so it is not valid once some are
//! dropped.

use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::coupled::{self, CoupledScratch, Polarisation};
use crate::relpose::cube_test::{cut_normals, inflate, relaxed_lens_into, Cuts, Data, Directional, Frame, TestConfig};
use crate::relpose::lens::Lens;
use crate::relpose::lp2d::{bounded_polygon_into, HalfPlane, Lp2, NeverSatisfied, Step};

/// The coupled test's configuration for the last set: the search's (docs/method.md §3.4; no tips, as the staged
/// search's fine configuration; the first 64 correspondences of the rest, a subset of it, so still a set).
const COUPLED_CFG: TestConfig = TestConfig {
    tips: false,
    max_constraints: 64,
    directional: true,
    directional_prefix: 8,
    coupled_prefix: 8,
    coupled_shrink: 2,
    ..K_CFG
};

/// The cut configuration of the K-outlier test: certinit's hull cuts (corners and tips), the directional margin on
/// the first `directional_prefix` correspondences of a restart's order. Only `cuts`, `tips` and
/// `directional_prefix` are read (by `cube_test::cut_normals`).
pub const K_CFG: TestConfig = TestConfig {
    cuts: Cuts::Hull,
    lazy_rounds: 0,
    strip_test: false,
    smart_pivot: false,
    max_constraints: usize::MAX,
    directional: true,
    tips: true,
    pivot_scan: 1,
    directional_prefix: 8,
    coupled_prefix: 0,
    coupled_shrink: 0,
    keep_lenses: false,
    resume: false,
};

/// Margin (on cosines of angles, all of order 1) by which the chart normal must lie inside a lens for that
/// correspondence to stand in for the pivot (rounding of two dot products is below 1e-15).
const INTERIOR_MARGIN: f64 = 1e-12;

/// The order in which a restart adds correspondences: the first `lead` active ones of `inliers` (likely inliers,
/// smallest error at the best pose first: they pin the epipole down), then every active one of `outliers` (largest
/// error first), then the rest of `inliers`. Any order is sound; this one makes each set hold one likely outlier
/// and few inliers.
#[derive(Clone, Debug, Default)]
pub struct KOrder {
    /// Likely inliers, best first.
    pub inliers: Vec<u32>,
    /// Likely outliers, worst first.
    pub outliers: Vec<u32>,
    /// How many active inliers lead each restart.
    pub lead: usize,
}

impl KOrder {
    /// The order for the exact errors `errors` (radians) of a pose at level `tau`: inliers ascending, outliers
    /// (error > τ, or NaN) descending.
    pub fn from_errors(errors: &[f64], tau: f64, lead: usize) -> Self {
        let mut inliers: Vec<u32> = (0..errors.len() as u32)
            .filter(|&i| errors[i as usize] <= tau)
            .collect();
        let mut outliers: Vec<u32> = (0..errors.len() as u32)
            .filter(|&i| !(errors[i as usize] <= tau))
            .collect();
        inliers.sort_by(|&a, &b| crate::bnb::cmp_f64(errors[a as usize], errors[b as usize]));
        outliers.sort_by(|&a, &b| crate::bnb::cmp_f64(errors[b as usize], errors[a as usize]));
        KOrder {
            inliers,
            outliers,
            lead,
        }
    }
}

/// What one K-outlier test found.
#[derive(Clone, Debug)]
pub struct KOutcome {
    /// Disjoint infeasible sets the first greedy packing found (d): every pose of the cube violates ≥ d
    /// correspondences at the level. When `proven` is set the test proved `need` violations (possibly by
    /// branching, with `found` < `need`).
    pub found: usize,
    /// Proven: every pose of the cube violates at least `need` correspondences at the level.
    pub proven: bool,
    /// The test stopped because it could not decide (a degenerate chart): `found` still holds, it may be low.
    pub undecided: bool,
    /// When the correspondences left after removing the sets were feasible: the LP's epipole (unit, camera-1
    /// frame), an upper-bound candidate with the cube's centre rotation.
    pub t: Option<V3>,
}

/// LP restarts one K-outlier test may spend on branching (beyond the first packing): efficiency only, a test over
/// budget keeps its cube.
pub const BRANCH_BUDGET: usize = 128;

/// Per-thread working memory of the K-outlier test.
pub struct KScratch {
    lp: Lp2,
    /// Lens of each correspondence for the current cube (built on first use, `stamp`), None when free.
    lenses: Vec<Option<Lens>>,
    stamp: Vec<u64>,
    /// Correspondences dropped by the branching above the current packing.
    dropped: Vec<bool>,
    /// Correspondences still in the current packing's system (not dropped, not in a found set).
    active: Vec<bool>,
    cube: u64,
    /// The sets found by the last test's first packing (correspondence indices), when `record` is on.
    pub sets: Vec<Vec<u32>>,
    /// Record the sets (off in the search: they are not needed there).
    pub record: bool,
    buf: Vec<u32>,
    restarts: usize,
    /// The coupled test (docs/method.md §3.4) proves the last set on cubes of half-side up to this (0: never).
    pub coupled_max_half: f64,
    coupled: CoupledScratch,
    /// Cubes whose last set the coupled test proved (statistics).
    pub coupled_proofs: u64,
    /// Branching (Lemma 15 (b)) runs on cubes of half-side up to this (fixed rotations always).
    pub branch_max_half: f64,
}

impl KScratch {
    /// Working memory for `n` correspondences.
    pub fn new(n: usize) -> Self {
        KScratch {
            lp: Lp2::new(),
            lenses: vec![None; n],
            stamp: vec![0; n],
            dropped: vec![false; n],
            active: vec![true; n],
            cube: 0,
            sets: vec![],
            record: false,
            buf: Vec::with_capacity(n),
            restarts: 0,
            coupled_max_half: 0.0,
            coupled: {
                let mut c = CoupledScratch::new();
                c.probe.curvature_polarised = Polarisation::Scaled;
                c
            },
            coupled_proofs: 0,
            branch_max_half: f64::INFINITY,
        }
    }
}

/// One cube's fixed inputs.
struct Ctx<'a> {
    data: &'a Data,
    rbar: &'a M3,
    bound: Option<&'a CubeRotationBound>,
    sca: (f64, f64),
    directional: Option<Directional>,
    order: &'a KOrder,
    /// Sets proven infeasible for a cube that contains this one (its parent's): infeasible here too.
    inherit: &'a [Vec<u32>],
}

/// The relaxed lens of correspondence `i` for the current cube, built once per cube.
fn lens_of<'s>(s: &'s mut KScratch, cx: &Ctx<'_>, i: u32) -> Option<&'s Lens> {
    let k = i as usize;
    if s.stamp[k] != s.cube {
        s.stamp[k] = s.cube;
        let mut l = Lens::default();
        s.lenses[k] = relaxed_lens_into(&mut l, cx.data, cx.rbar, cx.bound, cx.sca, i).then_some(l);
    }
    s.lenses[k].as_ref()
}

/// n lies in the interior of the lens (with a rounding margin): then n·t > 0 on the lens's whole relaxed hull
/// but t = 0 (an interior dual vector is strictly positive on the cone).
#[inline]
fn strictly_inside(l: &Lens, n: V3) -> bool {
    dot(n, l.v) > l.sin_a + INTERIOR_MARGIN && dot(n, l.w) > l.sin_b + INTERIOR_MARGIN
}

/// What one LP over the active correspondences gave.
enum SetResult {
    /// An infeasible set (sorted correspondence indices, 1–4 of them) and the correspondence the LP failed on.
    Set(Vec<u32>, u32),
    /// The active system is feasible: the LP's epipole.
    Feasible(V3),
    /// A degenerate chart: undecided.
    Undecided,
}

/// One LP over the correspondences active in `s.active`, in the restart order of `KOrder` (the leading inliers,
/// the outliers, the other inliers).
fn find_set(s: &mut KScratch, cx: &Ctx<'_>) -> SetResult {
    s.restarts += 1;
    let order = cx.order;
    s.buf.clear();
    let mut lead = 0;
    for &i in &order.inliers {
        if lead >= order.lead {
            break;
        }
        if s.active[i as usize] {
            s.buf.push(i);
            lead += 1;
        }
    }
    for &i in &order.outliers {
        if s.active[i as usize] {
            s.buf.push(i);
        }
    }
    let mut seen = 0;
    for &i in &order.inliers {
        if s.active[i as usize] {
            seen += 1;
            if seen > lead {
                s.buf.push(i);
            }
        }
    }
    // Pivot: the first correspondence of the order that constrains t.
    let mut pivot = None;
    for k in 0..s.buf.len() {
        let i = s.buf[k];
        if let Some(l) = lens_of(s, cx, i) {
            pivot = Some((k, i, *l));
            break;
        }
    }
    let Some((pivot_pos, pivot_idx, pl)) = pivot else {
        // Nothing left constrains t: every epipole is feasible for the rest.
        return SetResult::Feasible([0.0, 0.0, 1.0]);
    };
    let n0 = pl.centre();
    let f1 = pl.e3;
    let frame = Frame {
        n0,
        f1,
        f2: cross(n0, f1),
    };
    let mut pivot_hs = [HalfPlane {
        a: [0.0, 0.0],
        b: 0.0,
        src: 0,
    }; 4];
    for (k, nrm) in pl.cuts().into_iter().enumerate() {
        match frame.half_plane(nrm, pivot_idx) {
            Ok(Some(h)) => pivot_hs[k] = h,
            _ => return SetResult::Undecided,
        }
    }
    let mut poly = [[0.0; 2]; 8];
    let np = bounded_polygon_into(&pivot_hs, &mut poly);
    if np == 0 {
        return SetResult::Undecided;
    }
    let mut p0 = poly[0];
    for q in &poly[..np] {
        if q[1] < p0[1] {
            p0 = *q;
        }
    }
    s.lp.reset(p0, [0.0, 1.0]);
    s.lp.cons.extend_from_slice(&pivot_hs);
    let mut members: Option<[u32; 3]> = None;
    'add: for k in 0..s.buf.len() {
        if k == pivot_pos {
            continue;
        }
        let i = s.buf[k];
        let Some(l) = lens_of(s, cx, i).copied() else {
            continue;
        };
        for nrm in cut_normals(&l, k, &K_CFG, cx.directional.as_ref()).iter().flatten() {
            match frame.half_plane(*nrm, i) {
                // A cut n ≈ −n0: contradicts n0·t > 0 over the pivot's polygon (as in the cube test); the pivot
                // always joins this set.
                Err(NeverSatisfied) => {
                    members = Some([i, pivot_idx, pivot_idx]);
                    break 'add;
                }
                Ok(None) => {}
                Ok(Some(h)) => {
                    if let Step::Infeasible(_) = s.lp.add(h) {
                        members = Some([i, s.lp.witness[0], s.lp.witness[1]]);
                        break 'add;
                    }
                }
            }
        }
    }
    let Some(members) = members else {
        return SetResult::Feasible(frame.lift(s.lp.p));
    };
    // The chart represents only epipoles with n0·t > 0: the pivot joins the set unless the set holds the pivot
    // already or a member's lens holds n0 in its interior (then n0·t > 0 on that member's hull but 0).
    let mut spared = members.contains(&pivot_idx);
    if !spared {
        for &m in &members {
            if m == u32::MAX {
                continue;
            }
            if let Some(l) = lens_of(s, cx, m) {
                if strictly_inside(l, n0) {
                    spared = true;
                    break;
                }
            }
        }
    }
    let mut q: Vec<u32> = members.iter().copied().filter(|&m| m != u32::MAX).collect();
    if !spared {
        q.push(pivot_idx);
    }
    q.sort_unstable();
    q.dedup();
    SetResult::Set(q, members[0])
}

/// Is the system of the correspondences `members` alone infeasible (all their cuts, the chart of the first that
/// constrains t: a member, so the chart holds every epipole of their hulls)? Used to shrink a found set: a smaller
/// set leaves more correspondences for the next ones. False when undecided.
fn infeasible_alone(s: &mut KScratch, cx: &Ctx<'_>, members: &[u32]) -> bool {
    let mut pivot = None;
    for &i in members {
        if let Some(l) = lens_of(s, cx, i) {
            pivot = Some((i, *l));
            break;
        }
    }
    let Some((pivot_idx, pl)) = pivot else {
        return false;
    };
    let n0 = pl.centre();
    let f1 = pl.e3;
    let frame = Frame {
        n0,
        f1,
        f2: cross(n0, f1),
    };
    let mut pivot_hs = [HalfPlane {
        a: [0.0, 0.0],
        b: 0.0,
        src: 0,
    }; 4];
    for (k, nrm) in pl.cuts().into_iter().enumerate() {
        match frame.half_plane(nrm, pivot_idx) {
            Ok(Some(h)) => pivot_hs[k] = h,
            _ => return false,
        }
    }
    let mut poly = [[0.0; 2]; 8];
    let np = bounded_polygon_into(&pivot_hs, &mut poly);
    if np == 0 {
        return false;
    }
    let mut p0 = poly[0];
    for q in &poly[..np] {
        if q[1] < p0[1] {
            p0 = *q;
        }
    }
    s.lp.reset(p0, [0.0, 1.0]);
    s.lp.cons.extend_from_slice(&pivot_hs);
    for (k, &i) in members.iter().enumerate() {
        if i == pivot_idx {
            continue;
        }
        let Some(l) = lens_of(s, cx, i).copied() else {
            continue;
        };
        for nrm in cut_normals(&l, k, &K_CFG, cx.directional.as_ref()).iter().flatten() {
            match frame.half_plane(*nrm, i) {
                Err(NeverSatisfied) => return true,
                Ok(None) => {}
                Ok(Some(h)) => {
                    if let Step::Infeasible(_) = s.lp.add(h) {
                        return true;
                    }
                }
            }
        }
    }
    false
}

/// Shrink an infeasible set by deletion: a member whose removal leaves the rest infeasible on its own goes (the
/// likely inliers first: the set's first member is the correspondence the LP failed on, a likely outlier).
fn shrink(s: &mut KScratch, cx: &Ctx<'_>, q: Vec<u32>, keep_first: u32) -> Vec<u32> {
    let mut q = q;
    if q.len() <= 2 {
        return q;
    }
    let mut k = 0;
    while k < q.len() && q.len() > 2 {
        if q[k] == keep_first {
            k += 1;
            continue;
        }
        let mut rest: Vec<u32> = q.clone();
        rest.remove(k);
        // The likely outlier first: it is the chart's pivot when it constrains t.
        rest.sort_by_key(|&m| m != keep_first);
        if infeasible_alone(s, cx, &rest) {
            q.remove(k);
        } else {
            k += 1;
        }
    }
    q.sort_unstable();
    q
}

/// The greedy packing over the correspondences not dropped: sets are found and removed until `need` are found or the
/// rest is feasible. Returns the count, the smallest set found, the rest's epipole when feasible, undecided.
/// Sets of `cx.inherit` (proven for a cube holding this one) with no dropped member count first.
fn packing(s: &mut KScratch, cx: &Ctx<'_>, need: usize, record: bool) -> (usize, Option<Vec<u32>>, Option<V3>, bool) {
    for i in 0..s.active.len() {
        s.active[i] = !s.dropped[i];
    }
    let mut found = 0;
    let mut smallest: Option<Vec<u32>> = None;
    for q in cx.inherit {
        if found >= need {
            break;
        }
        if q.iter().all(|&m| s.active[m as usize]) {
            for &m in q {
                s.active[m as usize] = false;
            }
            found += 1;
            if record {
                s.sets.push(q.clone());
            }
            if smallest.as_ref().is_none_or(|b| q.len() < b.len()) {
                smallest = Some(q.clone());
            }
        }
    }
    while found < need {
        match find_set(s, cx) {
            SetResult::Set(q, last) => {
                let q = shrink(s, cx, q, last);
                for &m in &q {
                    s.active[m as usize] = false;
                }
                found += 1;
                if record {
                    s.sets.push(q.clone());
                }
                if smallest.as_ref().is_none_or(|b| q.len() < b.len()) {
                    smallest = Some(q);
                }
            }
            SetResult::Feasible(t) => return (found, smallest, Some(t), false),
            SetResult::Undecided => return (found, smallest, None, true),
        }
    }
    (found, smallest, None, false)
}

/// Proven that every pose of the cube violates ≥ `k` of the correspondences not dropped (Lemmas 14–15): the packing,
/// else branching on the members of its smallest set, within the restart budget.
fn violates_at_least(s: &mut KScratch, cx: &Ctx<'_>, k: usize, budget: usize) -> bool {
    if k == 0 {
        return true;
    }
    let (found, smallest, _, _) = packing(s, cx, k, false);
    if found >= k {
        return true;
    }
    let Some(q) = smallest else {
        return false;
    };
    for &m in &q {
        if s.restarts > budget {
            return false;
        }
        s.dropped[m as usize] = true;
        let ok = violates_at_least(s, cx, k - 1, budget);
        s.dropped[m as usize] = false;
        if !ok {
            return false;
        }
    }
    true
}

/// The K-outlier test of the cube (centre rotation `rbar`, rows = R̄; `bound` its rotation radii, None for the
/// fixed rotation R̄) at level `eps` (radians): `proven` when every pose of the cube violates at least `need`
/// correspondences at `eps` (then it fits at most N − need); `found` the first packing's count. `inherit`: sets
/// proven infeasible at `eps` for a cube containing this one (pairwise disjoint; a set infeasible for every pose
/// of a cube is infeasible for every pose of a sub-cube), used before any new set is searched for.
#[allow(clippy::too_many_arguments)]
pub fn k_test(
    data: &Data,
    rbar: &M3,
    bound: Option<&CubeRotationBound>,
    eps: f64,
    order: &KOrder,
    need: usize,
    inherit: &[Vec<u32>],
    s: &mut KScratch,
) -> KOutcome {
    let n = data.v.len();
    s.cube += 1;
    s.sets.clear();
    s.restarts = 0;
    s.dropped.iter_mut().for_each(|d| *d = false);
    let a = inflate(eps);
    if a >= std::f64::consts::FRAC_PI_2 {
        // No correspondence constrains anything at this level.
        return KOutcome {
            found: 0,
            proven: need == 0,
            undecided: false,
            t: Some([0.0, 0.0, 1.0]),
        };
    }
    let cx = Ctx {
        data,
        rbar,
        bound,
        sca: a.sin_cos(),
        directional: bound.map(|bd| Directional::new(bd, rbar)),
        order,
        inherit,
    };
    let need = need.min(n + 1);
    let record = s.record;
    if !inherit.is_empty() {
        // The parent's sets first: cheap when they nearly suffice. They were chosen for the parent, so they can be
        // worse than a fresh packing: when they fall short the test starts afresh (and branches from that).
        let (found, _, t, _) = packing(s, &cx, need, record);
        if found >= need {
            return KOutcome {
                found,
                proven: true,
                undecided: false,
                t,
            };
        }
        s.sets.clear();
    }
    let cx = Ctx { inherit: &[], ..cx };
    let (found, smallest, t, undecided) = packing(s, &cx, need, record);
    if found >= need {
        return KOutcome {
            found,
            proven: true,
            undecided: false,
            t,
        };
    }
    if let (Some(bd), true, true) = (bound, found + 1 == need, t.is_some()) {
        // One set short and the rest LP-feasible: the rest (s.buf, in the last restart's order) is the last set
        // when the coupled test proves it infeasible (Lemma 15 (a); the coupled test of §3.4 on those
        // correspondences alone, a valid proof for any set of them).
        if bd.sigma <= s.coupled_max_half && !s.buf.is_empty() {
            let rest = std::mem::take(&mut s.buf);
            let pruned = coupled::prunes(data, rbar, bd, eps, &rest, &COUPLED_CFG, &mut s.coupled);
            s.buf = rest;
            if pruned {
                s.coupled_proofs += 1;
                return KOutcome {
                    found: need,
                    proven: true,
                    undecided: false,
                    t: None,
                };
            }
        }
    }
    if undecided || found == 0 || need > n {
        return KOutcome {
            found,
            proven: false,
            undecided,
            t,
        };
    }
    // Branch on the smallest set: every pose violates one of its members. Only on small cubes (efficiency: on a
    // large one the relaxation, not the packing, is what keeps it, and the branches would spend their budget in vain).
    if bound.is_some_and(|bd| bd.sigma > s.branch_max_half) {
        return KOutcome {
            found,
            proven: false,
            undecided: false,
            t,
        };
    }
    let q = smallest.expect("found > 0");
    let budget = s.restarts + BRANCH_BUDGET;
    // A `true` below is a proof whatever the budget (over budget a branch answers false, never true).
    let mut proven = true;
    for &m in &q {
        s.dropped[m as usize] = true;
        let ok = violates_at_least(s, &cx, need - 1, budget);
        s.dropped[m as usize] = false;
        if !ok {
            proven = false;
            break;
        }
    }
    KOutcome {
        found,
        proven,
        undecided: false,
        t,
    }
}
