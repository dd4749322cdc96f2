//! One infeasible set of correspondences from one LP (docs/method.md §10.1, Lemma 14), and its shrinking: the
//! building blocks of the K-outlier test (`k_test`). The incremental LP (`lp2d`) names the two earlier cuts that, with
//! the cut it failed on, are infeasible on their own (Helly's theorem in the plane, made constructive by Seidel's
//! step); their correspondences, with the chart's pivot unless another member's lens holds the chart's normal in its
//! interior (the chart only represents epipoles with n0·t > 0), form the set.

use super::k_test::{KOrder, KScratch};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::cube_test::{cut_normals, relaxed_lens_into, Cuts, Data, Directional, Frame, TestConfig};
use crate::relpose::lens::Lens;
use crate::relpose::lp2d::{bounded_polygon_into, HalfPlane, NeverSatisfied, Step};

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

/// One cube's fixed inputs.
pub(super) struct Ctx<'a> {
    pub(super) data: &'a Data,
    pub(super) rbar: &'a M3,
    pub(super) bound: Option<&'a CubeRotationBound>,
    pub(super) sca: (f64, f64),
    pub(super) directional: Option<Directional>,
    pub(super) order: &'a KOrder,
    /// Sets proven infeasible for a cube that contains this one (its parent's): infeasible here too.
    pub(super) inherit: &'a [Vec<u32>],
}

/// The relaxed lens of correspondence `i` for the current cube, built once per cube.
pub(super) fn lens_of<'s>(s: &'s mut KScratch, cx: &Ctx<'_>, i: u32) -> Option<&'s Lens> {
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
pub(super) fn strictly_inside(l: &Lens, n: V3) -> bool {
    dot(n, l.v) > l.sin_a + INTERIOR_MARGIN && dot(n, l.w) > l.sin_b + INTERIOR_MARGIN
}

/// What one LP over the active correspondences gave.
pub(super) enum SetResult {
    /// An infeasible set (sorted correspondence indices, 1–4 of them) and the correspondence the LP failed on.
    Set(Vec<u32>, u32),
    /// The active system is feasible: the LP's epipole.
    Feasible(V3),
    /// A degenerate chart: undecided.
    Undecided,
}

/// One LP over the correspondences active in `s.active`, in the restart order of `KOrder` (the leading inliers,
/// the outliers, the other inliers).
pub(super) fn find_set(s: &mut KScratch, cx: &Ctx<'_>) -> SetResult {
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
    let Some(frame) = start_on_pivot(s, &pl, pivot_idx) else {
        return SetResult::Undecided;
    };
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
                if strictly_inside(l, frame.n0) {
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
pub(super) fn infeasible_alone(s: &mut KScratch, cx: &Ctx<'_>, members: &[u32]) -> bool {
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
    let Some(frame) = start_on_pivot(s, &pl, pivot_idx) else {
        return false;
    };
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
pub(super) fn shrink(s: &mut KScratch, cx: &Ctx<'_>, q: Vec<u32>, keep_first: u32) -> Vec<u32> {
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

/// The chart of the pivot's lens (centred on it) and the LP started on the pivot's own cuts, at the lowest vertex of
/// their polygon; None when a cut or the polygon is undecided.
fn start_on_pivot(s: &mut KScratch, pl: &Lens, pivot_idx: u32) -> Option<Frame> {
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
            _ => return None,
        }
    }
    let mut poly = [[0.0; 2]; 8];
    let np = bounded_polygon_into(&pivot_hs, &mut poly);
    if np == 0 {
        return None;
    }
    let mut p0 = poly[0];
    for q in &poly[..np] {
        if q[1] < p0[1] {
            p0 = *q;
        }
    }
    s.lp.reset(p0, [0.0, 1.0]);
    s.lp.cons.extend_from_slice(&pivot_hs);
    Some(frame)
}
