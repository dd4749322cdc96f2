//! The K-outlier cube test (docs/method.md §10.1): is every pose of the cube proven to violate at least `need`
//! correspondences at the level? Pairwise-disjoint infeasible sets (`sets`: one per LP, Lemma 14) are counted by a
//! greedy packing, first from the sets proven for the parent cube, then afresh; one set short, the coupled test may
//! prove the rest infeasible (the last set); still short, the test branches on the members of a found set (Lemma 15:
//! "every pose violates ≥ k of A" follows from "every pose violates ≥ k − 1 of A \ {q}" for every member q), within a
//! budget of LP restarts. Whatever is not proven keeps the cube.
//!
//! Only relaxations valid for every subset of the correspondences find the sets: each correspondence's own cuts
//! (Lemmas 2, 5 and §3.3 hold per correspondence). The coupled test proves a set infeasible only as a whole (its box
//! comes from all the correspondences it is given), so it serves only for the last set, the rest as a whole.

use super::sets::{find_set, shrink, Ctx, SetResult, K_CFG};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use crate::relpose::coupled::{self, CoupledScratch, Polarisation};
use crate::relpose::cube_test::{inflate, Data, Directional, TestConfig};
use crate::relpose::lens::Lens;
use crate::relpose::lp2d::Lp2;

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
    pub(super) lp: Lp2,
    /// Lens of each correspondence for the current cube (built on first use, `stamp`), None when free.
    pub(super) lenses: Vec<Option<Lens>>,
    pub(super) stamp: Vec<u64>,
    /// Correspondences dropped by the branching above the current packing.
    pub(super) dropped: Vec<bool>,
    /// Correspondences still in the current packing's system (not dropped, not in a found set).
    pub(super) active: Vec<bool>,
    pub(super) cube: u64,
    /// The sets found by the last test's first packing (correspondence indices), when `record` is on.
    pub sets: Vec<Vec<u32>>,
    /// Record the sets (off in the search: they are not needed there).
    pub record: bool,
    pub(super) buf: Vec<u32>,
    pub(super) restarts: usize,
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
