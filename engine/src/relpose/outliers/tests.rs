//! The outlier search's unit tests: every set the K-outlier test reports is violated by explicit poses of the cube
//! (exact errors, `lens::exact_error`, checked against brute force elsewhere), and whole searches on scenes with
//! injected outliers keep every true inlier with a proven bound equal to the count. Independent oracles (subset
//! brute force, dense pose samples) are in tests/test_outliers.py.

use super::k_test::{k_test, KOrder, KScratch};
use super::search::{maximise_inliers, OutlierOptions};
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::bnb::Status;
use crate::geometry::*;
use crate::relpose::cube_test::soundness::scene;
use crate::relpose::cube_test::{Data, Scratch};
use crate::relpose::fixed_rotation::{exact_errors, fixed_rotation_optimum};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Replace `k` camera-2 bearings by bearings rotated 0.05–0.3 rad away (outliers); returns their indices.
fn inject(data: &mut Data, k: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let n = data.v.len();
    let mut idx: Vec<usize> = vec![];
    while idx.len() < k {
        let i = rng.gen_range(0..n);
        if !idx.contains(&i) {
            idx.push(i);
        }
    }
    for &i in &idx {
        let axis = normalize([
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ]);
        let r = rotation_from_rotvec(scale(axis, rng.gen_range(0.05..0.3)));
        data.vp[i] = mat_vec(&r, data.vp[i]);
    }
    idx.sort_unstable();
    idx
}

/// Every reported set holds a correspondence that the explicit pose (R0 in the cube, t0) violates at the level; so
/// the count bound N − found is never below that pose's count. Levels around the pose's own errors, so that the
/// sets are close calls; random orders; cubes from half-side 0 (a fixed rotation) to 0.05.
#[test]
fn every_set_is_violated_by_poses_of_the_cube() {
    let mut rng = ChaCha8Rng::seed_from_u64(30);
    let mut sets_checked = 0usize;
    let (mut branch_checked, mut branched_proofs) = (0usize, 0usize);
    let (mut coupled_tried, mut coupled_proofs) = (0usize, 0usize);
    let mut scratch = Scratch::new();
    for case in 0..400 {
        let fov = [0.7, 1.05, 2.0][case % 3];
        let n = [10, 20, 40][case % 3];
        let (mut data, r_true) = scene(&mut rng, n, fov, 1e-3);
        inject(&mut data, rng.gen_range(0..n / 3), &mut rng);
        let half = [0.0, 1e-4, 1e-3, 1e-2, 5e-2][case % 5];
        let rv0 = add(
            rotvec_from_rotation(&r_true),
            [
                rng.gen_range(-0.01..0.01),
                rng.gen_range(-0.01..0.01),
                rng.gen_range(-0.01..0.01),
            ],
        );
        // The cube's centre: R0 anywhere in it, corners included.
        let off = |rng: &mut ChaCha8Rng| {
            if rng.gen_bool(0.3) {
                if rng.gen_bool(0.5) {
                    half
                } else {
                    -half
                }
            } else {
                rng.gen_range(-half..=half)
            }
        };
        let c = sub(rv0, [off(&mut rng), off(&mut rng), off(&mut rng)]);
        let r0 = rotation_from_rotvec(rv0);
        let order_all: Vec<u32> = (0..n as u32).collect();
        let Some(opt) = fixed_rotation_optimum(&data, &r0, None, 1e-6, &order_all, &mut scratch) else {
            continue;
        };
        let errors = exact_errors(&data, &r0, opt.t);
        let mut sorted = errors.clone();
        sorted.sort_by(|a, b| a.total_cmp(b));
        let level = sorted[rng.gen_range(n / 3..n)];
        let count = errors.iter().filter(|&&e| e <= level).count();
        let mut order = KOrder::from_errors(&errors, level, 4);
        if rng.gen_bool(0.5) {
            // Any order is sound: shuffle.
            let mut all: Vec<u32> = (0..n as u32).collect();
            for k in (1..n).rev() {
                all.swap(k, rng.gen_range(0..=k));
            }
            order = KOrder {
                inliers: all,
                outliers: vec![],
                lead: 0,
            };
        }
        let mut s = KScratch::new(n);
        s.record = true;
        let bound = (half > 0.0).then(|| CubeRotationBound::new(c, half, true));
        let rbar = if half > 0.0 { rotation_from_rotvec(c) } else { r0 };
        let o = k_test(&data, &rbar, bound.as_ref(), level, &order, usize::MAX, &[], &mut s);
        assert!(
            n - o.found >= count,
            "case {case}: bound {} below the pose's count {count}",
            n - o.found
        );
        // The branching and the coupled test of the last set too (half-sides up to 0.05: every cube here): a
        // number of violations above the pose's own is never proven.
        let coupled = || {
            let mut sk = KScratch::new(n);
            sk.coupled_max_half = 0.05;
            sk
        };
        let need = n - count + 1;
        let ob = k_test(&data, &rbar, bound.as_ref(), level, &order, need, &[], &mut coupled());
        assert!(
            !ob.proven,
            "case {case}: proved {need} violations, the pose has {}",
            n - count
        );
        branch_checked += 1;
        if ob.found < need - 1 {
            let ob2 = k_test(
                &data,
                &rbar,
                bound.as_ref(),
                level,
                &order,
                need - 1,
                &[],
                &mut coupled(),
            );
            branched_proofs += (ob2.proven && ob2.found < need - 1) as usize;
        }
        // One set more than the packing found: the coupled test of the rest runs (cubes only).
        if bound.is_some() {
            let mut sk = coupled();
            let oc = k_test(&data, &rbar, bound.as_ref(), level, &order, o.found + 1, &[], &mut sk);
            assert!(
                !oc.proven || o.found < n - count,
                "case {case}: the rest proven infeasible, the pose fits it"
            );
            coupled_tried += 1;
            coupled_proofs += sk.coupled_proofs as usize;
        }
        assert_eq!(s.sets.len(), o.found);
        let mut seen = vec![false; n];
        for set in &s.sets {
            assert!(!set.is_empty() && set.len() <= 4, "case {case}: set {set:?}");
            assert!(
                set.iter().any(|&i| !(errors[i as usize] <= level)),
                "case {case}: set {set:?} fits the pose"
            );
            for &i in set {
                assert!(!seen[i as usize], "case {case}: sets not disjoint");
                seen[i as usize] = true;
            }
            sets_checked += 1;
        }
    }
    assert!(sets_checked > 300, "{sets_checked}");
    assert!(branch_checked > 300, "{branch_checked}");
    println!("branched proofs {branched_proofs}, coupled last sets tried {coupled_tried}, proven {coupled_proofs}");
    assert!(coupled_tried > 100, "{coupled_tried}");
}

/// Whole searches: scenes with 0–20 % injected outliers and noise well below τ/2. The search ends OPTIMAL, keeps every
/// true inlier, its kept set's exact errors are ≤ τ and the proven bound equals the count.
#[test]
fn search_keeps_every_true_inlier_and_proves_the_count() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for case in 0..9 {
        let fov = [0.7, 1.05, 1.6][case % 3];
        let n = [20, 40, 60][case / 3];
        let (mut data, _) = scene(&mut rng, n, fov, 2e-4);
        let k = [0, n / 10, n / 5][case % 3];
        let bad = inject(&mut data, k, &mut rng);
        let oo = OutlierOptions {
            tau: 3e-3,
            time_limit_s: 30.0,
            ..Default::default()
        };
        let res = maximise_inliers(&data, &[], &oo);
        assert_eq!(res.status, Status::Optimal, "case {case}: {:?}", res.status);
        assert_eq!(res.max_count_bound, res.kept.len());
        for i in 0..n {
            if !bad.contains(&i) {
                assert!(res.kept.contains(&i), "case {case}: inlier {i} removed");
            }
        }
        let e = exact_errors(&data, &res.r, res.t);
        assert!(res.kept.iter().all(|&i| e[i] <= oo.tau));
        assert!(res.removed.iter().all(|&i| !(e[i] <= oo.tau)));
        assert_eq!(res.kept.len() + res.removed.len(), n);
    }
}

/// A cap K below the true number of outliers: the search proves that no pose fits all but K (INCONSISTENT), with a
/// bound below N − K.
#[test]
fn a_cap_below_the_outliers_ends_inconsistent() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let (mut data, _) = scene(&mut rng, 30, 1.05, 2e-4);
    inject(&mut data, 6, &mut rng);
    let oo = OutlierOptions {
        tau: 3e-3,
        max_outliers: Some(2),
        ..Default::default()
    };
    let res = maximise_inliers(&data, &[], &oo);
    assert_eq!(res.status, Status::Inconsistent);
    assert!(res.max_count_bound < 28);
    // the largest cap is no cap (K + 1 saturates): the count is proven as without one
    let free = maximise_inliers(
        &data,
        &[],
        &OutlierOptions {
            max_outliers: None,
            ..oo.clone()
        },
    );
    let huge = maximise_inliers(
        &data,
        &[],
        &OutlierOptions {
            max_outliers: Some(usize::MAX),
            ..oo
        },
    );
    assert_eq!((free.status, huge.status), (Status::Optimal, Status::Optimal));
    assert_eq!(
        (free.kept.len(), free.max_count_bound),
        (huge.kept.len(), huge.max_count_bound)
    );
    // the capped search's bound holds for every pose, the uncapped one's too
    assert!(res.kept.len() <= free.kept.len() && free.kept.len() <= res.max_count_bound);
}
