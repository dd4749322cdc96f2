//! The outlier search's poses (docs/method.md §10.2, "Poses"; heuristics: only a pose's exact count matters): the
//! start (the caller's rotations and 8-point samples, each scored at τ at its fixed rotation, the best polished
//! LO-RANSAC style, then the classical L∞ removal), and the upper-bound candidates of kept cubes (`at_rotation`).

use super::k_test::{k_test, KOrder, KScratch};
use super::search::OutlierOptions;
use crate::geometry::*;
use crate::relpose::cube_test::{Data, Scratch};
use crate::relpose::fixed_rotation::{exact_errors, fixed_rotation_optimum, subset};
use crate::relpose::initial::{eight_point_rotations, initial_estimate};
use rayon::prelude::*;

/// splitmix64: the deterministic sampler of the start (no dependency on a random crate).
fn splitmix(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A pose and its exact count at τ.
#[derive(Clone, Debug)]
pub(super) struct Pose {
    pub(super) r: M3,
    pub(super) t: V3,
    pub(super) errors: Vec<f64>,
    pub(super) count: usize,
}

pub(super) fn score(data: &Data, r: M3, t: V3, tau: f64) -> Pose {
    let errors = exact_errors(data, &r, t);
    let count = errors.iter().filter(|&&e| e <= tau).count();
    Pose { r, t, errors, count }
}

/// A good pose of a fixed rotation: the greedy packing at τ (exact rotation) removes disjoint infeasible sets; the
/// rest is feasible in the LP's relaxation, and its exact L∞ optimum at this rotation (`fixed_rotation_optimum`,
/// a verified witness) fits it within about τ. Both that pose and the LP's own epipole are scored exactly on all
/// correspondences; the better one is returned (heuristic: only the exact count matters).
pub(super) fn at_rotation(
    data: &Data,
    r: M3,
    tau: f64,
    order: &KOrder,
    s: &mut KScratch,
    scratch: &mut Scratch,
) -> Option<Pose> {
    let n = data.v.len();
    let record = s.record;
    s.record = true;
    let o = k_test(data, &r, None, tau, order, usize::MAX, &[], s);
    s.record = record;
    let lp = o.t.map(|t| score(data, r, t, tau));
    let mut out = vec![true; n];
    for set in &s.sets {
        for &i in set {
            out[i as usize] = false;
        }
    }
    let rest: Vec<usize> = (0..n).filter(|&i| out[i]).collect();
    let exact = if rest.len() >= 2 {
        let sub = subset(data, &rest);
        let ord: Vec<u32> = (0..rest.len() as u32).collect();
        fixed_rotation_optimum(&sub, &r, None, 1e-6, &ord, scratch).map(|f| score(data, r, f.t, tau))
    } else {
        None
    };
    match (lp, exact) {
        (Some(a), Some(b)) => Some(if b.count > a.count { b } else { a }),
        (a, b) => a.or(b),
    }
}

/// Local improvement: the L∞ optimum of the correspondences within f·τ of the pose (f = 2, 1.5, 1: a few just
/// above τ may join, as in LO-RANSAC), scored on all; taken when it fits more; repeated while it gains. At f = 1 the
/// optimum fits the pose's inliers within their current cost ≤ τ, so it keeps every one of them. Heuristic.
pub(super) fn polish(data: &Data, p: Pose, tau: f64, scratch: &mut Scratch) -> Pose {
    let mut best = p;
    for _ in 0..6 {
        let mut gained = false;
        for f in [2.0, 1.5, 1.0] {
            let idx: Vec<usize> = (0..data.v.len()).filter(|&i| best.errors[i] <= f * tau).collect();
            if idx.len() < 5 || (f > 1.0 && idx.len() <= best.count) {
                continue;
            }
            let sub = subset(data, &idx);
            let order: Vec<u32> = (0..idx.len() as u32).collect();
            let st = initial_estimate(&sub, &[best.r], &order, None, scratch);
            let q = score(data, st.r, st.t, tau);
            if q.count > best.count {
                best = q;
                gained = true;
                break;
            }
        }
        if !gained || best.count == data.v.len() {
            break;
        }
    }
    best
}

/// The start: the caller's rotations, the 8-point rotations of all correspondences and of `samples` random
/// 8-subsets, each scored at τ at its fixed rotation; the best one polished.
pub(super) fn start(data: &Data, initial: &[M3], oo: &OutlierOptions) -> Pose {
    let n = data.v.len();
    let mut rots: Vec<M3> = initial.to_vec();
    rots.extend(eight_point_rotations(data));
    if n >= 8 {
        let mut seed = (n as u64).wrapping_mul(0x51_7CC1_B727_220A);
        for _ in 0..oo.ransac_samples {
            let mut pick: Vec<usize> = vec![];
            while pick.len() < 8 {
                let i = (splitmix(&mut seed) % n as u64) as usize;
                if !pick.contains(&i) {
                    pick.push(i);
                }
            }
            rots.extend(eight_point_rotations(&subset(data, &pick)));
        }
    }
    rots.push(identity());
    let flat = KOrder {
        inliers: (0..n as u32).collect(),
        outliers: vec![],
        lead: 0,
    };
    let mut scored: Vec<Pose> = rots
        .par_iter()
        .map_init(
            || (KScratch::new(n), Scratch::new()),
            |(s, sc), &r| at_rotation(data, r, oo.tau, &flat, s, sc),
        )
        .flatten()
        .collect();
    // The best few, polished (a minimal sample's rotation is rough: its count is often below its basin's).
    scored.sort_by_key(|p| std::cmp::Reverse(p.count));
    scored.truncate(START_POLISHED);
    let mut best = scored
        .into_par_iter()
        .map_init(Scratch::new, |sc, p| polish(data, p, oo.tau, sc))
        .max_by_key(|p| p.count)
        .unwrap_or_else(|| score(data, identity(), [0.0, 0.0, 1.0], oo.tau));
    let rounds = oo.max_outliers.unwrap_or(n).min(LINF_ROUNDS);
    // From the best rotation so far too: the L∞ estimate of data with outliers has basins far from the inliers' pose.
    let mut from = initial.to_vec();
    from.push(best.r);
    if let Some(p) = linf_removal(data, &from, oo.tau, rounds, n - best.count) {
        if p.count > best.count {
            best = p;
        }
    }
    polish(data, best, oo.tau, &mut Scratch::new())
}

/// Start candidates polished (the best counts).
const START_POLISHED: usize = 4;

/// Rounds of the L∞ removal start at most (each one L∞ estimate of a subset).
const LINF_ROUNDS: usize = 12;

/// The L∞ removal start (the classical heuristic: the largest error of the L∞ pose is an outlier's, or a point of
/// its support): the L∞ estimate of the correspondences left, the one with the largest error removed, repeated until
/// the estimate fits what is left within τ, for at most `rounds` rounds and never past `stop_after` removals (the
/// count the other starts reached); `initial` (not empty) holds the start rotations, the last one kept in every
/// round. Heuristic: the best count it met, exactly scored on all correspondences.
fn linf_removal(data: &Data, initial: &[M3], tau: f64, rounds: usize, stop_after: usize) -> Option<Pose> {
    let n = data.v.len();
    let mut idx: Vec<usize> = (0..n).collect();
    let mut scratch = Scratch::new();
    let mut best: Option<Pose> = None;
    let mut extra: Vec<M3> = initial.to_vec();
    for _ in 0..rounds.min(stop_after) {
        if idx.len() < 8 {
            break;
        }
        let sub = subset(data, &idx);
        let order: Vec<u32> = (0..idx.len() as u32).collect();
        let st = initial_estimate(&sub, &extra, &order, None, &mut scratch);
        let p = score(data, st.r, st.t, tau);
        let fits = st.cost <= tau;

        let e = exact_errors(&sub, &st.r, st.t);
        if best.as_ref().is_none_or(|b| p.count > b.count) {
            best = Some(p);
        }
        if fits {
            break;
        }
        let worst = (0..e.len()).max_by(|&a, &b| crate::bnb::cmp_f64(e[a], e[b]))?;
        idx.remove(worst);
        extra = vec![st.r, initial[initial.len() - 1]];
    }
    best
}
