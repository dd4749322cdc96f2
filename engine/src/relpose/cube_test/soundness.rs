//! The cube test must never prune a cube that contains a rotation reaching the level: the level here is the
//! exact cost (lens::exact_error, checked against brute force elsewhere) of an explicit pose (R0, t0) with
//! R0 inside the cube, on random scenes, cube sizes and positions of R0, in default and paper mode.
use super::*;
use crate::relpose::fixed_rotation::{exact_cost, fixed_rotation_optimum};
use crate::relpose::search::{test_config_for, SearchOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) fn scene(rng: &mut ChaCha8Rng, n: usize, fov: f64, noise: f64) -> (Data, M3) {
    let r = rotation_from_rotvec([
        rng.gen_range(-0.2..0.2),
        rng.gen_range(-0.2..0.2),
        rng.gen_range(-0.2..0.2),
    ]);
    let c = normalize([
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-0.3..0.3),
        rng.gen_range(-0.5..0.5),
    ]);
    let half = (0.5 * fov).tan();
    let (mut v, mut vp) = (vec![], vec![]);
    while v.len() < n {
        let z: f64 = rng.gen_range(3.0..10.0);
        let x = [rng.gen_range(-half..half) * z, rng.gen_range(-half..half) * z, z];
        let y = mat_vec(&r, sub(x, c));
        if y[2] <= 0.1 {
            continue;
        }
        let jitter = |p: V3, rng: &mut ChaCha8Rng| {
            normalize(add(
                normalize(p),
                [
                    rng.gen_range(-noise..noise),
                    rng.gen_range(-noise..noise),
                    rng.gen_range(-noise..noise),
                ],
            ))
        };
        v.push(jitter(x, rng));
        vp.push(jitter(y, rng));
    }
    (Data { v, vp }, r)
}

#[test]
fn cube_containing_a_reaching_rotation_is_never_pruned() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut checked = 0;
    let mut coupled_checked = 0;
    let mut cs = crate::relpose::coupled::CoupledScratch::new();
    // The same with V2's curvature bounded by polarisation too (`CoupledProbe::curvature_polarised`, sound).
    let mut cs_polar = crate::relpose::coupled::CoupledScratch::new();
    cs_polar.probe.curvature_polarised = crate::relpose::coupled::Polarisation::Plain;
    let mut cs_scaled = crate::relpose::coupled::CoupledScratch::new();
    cs_scaled.probe.curvature_polarised = crate::relpose::coupled::Polarisation::Scaled;
    for case in 0..1500 {
        let fov = [0.7, 1.05, 2.0][case % 3];
        let (data, r_true) = scene(&mut rng, [8, 20, 60][case % 3], fov, 1e-3);
        // A rotation near the truth, its best centre, and the exact cost of that explicit pose.
        let r0 = mat_mul(
            &rotation_from_rotvec([
                rng.gen_range(-1e-2..1e-2),
                rng.gen_range(-1e-2..1e-2),
                rng.gen_range(-1e-2..1e-2),
            ]),
            &r_true,
        );
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let mut s = Scratch::new();
        let opt = fixed_rotation_optimum(&data, &r0, None, 1e-9, &order, &mut s).unwrap();
        let level = exact_cost(&data, &r0, opt.t);
        let r0vec = rotvec_from_rotation(&r0);
        for &half in &[0.0, 1e-7, 1e-5, 1e-3, 3e-2, 0.12, 0.25] {
            for _ in 0..3 {
                // R0 anywhere in the cube (including a corner).
                let k = rng.gen_range(0..12);
                let off = crate::bnb::rotation_bound::cube_offset(&mut rng, half, k);
                let centre = sub(r0vec, off);
                for paper in [false, true] {
                    let opts = SearchOptions {
                        paper,
                        ..Default::default()
                    };
                    let cfg = test_config_for(&opts);
                    let bd = CubeRotationBound::new(centre, half, !paper);
                    let rbar = rotation_from_rotvec(centre);
                    let cube_test =
                        |cfg: &TestConfig, s: &mut Scratch| test(&data, &rbar, Some(&bd), level, &order, cfg, s);
                    let o = cube_test(&cfg, &mut s);
                    assert!(
                        matches!(o, Outcome::Feasible { .. }),
                        "case {case}: pruned a cube (half {half}, paper {paper}) containing a rotation of cost {level}"
                    );
                    checked += 1;
                    if !paper {
                        // The search's last word on a cube: the LP with lazy exact-hull cuts.
                        let lazy = TestConfig {
                            lazy_rounds: 4,
                            tips: false,
                            ..cfg
                        };
                        let o = cube_test(&lazy, &mut s);
                        assert!(
                            matches!(o, Outcome::Feasible { .. }),
                            "case {case}: lazy cuts pruned a cube (half {half}) containing a rotation of cost {level}"
                        );
                    }
                    if !paper && half > 0.0 {
                        let pr = crate::relpose::coupled::prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs);
                        assert!(!pr, "case {case}: the coupled test pruned a cube (half {half}) containing a rotation of cost {level}");
                        let pr = crate::relpose::coupled::prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs_polar);
                        assert!(!pr, "case {case}: the polarised coupled test pruned a cube (half {half}) containing a rotation of cost {level}");
                        let pr =
                            crate::relpose::coupled::prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs_scaled);
                        assert!(!pr, "case {case}: the scaled polarised coupled test pruned a cube (half {half}) containing a rotation of cost {level}");
                        coupled_checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked > 40_000);
    assert!(coupled_checked > 15_000);
    eprintln!("coupled: {:?}", cs.counters);
    eprintln!("coupled, polarised curvature: {:?}", cs_polar.counters);
    eprintln!("coupled, scaled polarised curvature: {:?}", cs_scaled.counters);
}

/// A continued test (`TestConfig::resume`: a shorter system kept feasible, then the whole one, then lazy rounds: the chain
/// of the staged search's cube test) has the outcome of the same test run from the start — bit for bit, pruned
/// or feasible — and a mismatched configuration or level falls back to a fresh test.
#[test]
fn resumed_tests_match_fresh_tests() {
    let mut rng = ChaCha8Rng::seed_from_u64(4242);
    let base = TestConfig {
        max_constraints: 64,
        keep_lenses: true,
        ..test_config_for(&SearchOptions::default())
    };
    let lazy = TestConfig {
        lazy_rounds: 4,
        keep_lenses: false,
        ..base
    };
    let short = TestConfig {
        max_constraints: 24,
        ..base
    };
    let base_continued = TestConfig { resume: true, ..base };
    let lazy_continued = TestConfig { resume: true, ..lazy };
    let same = |a: Outcome, b: Outcome| match (a, b) {
        (Outcome::Pruned { by: b1, killer: k1 }, Outcome::Pruned { by: b2, killer: k2 }) => b1 == b2 && k1 == k2,
        (Outcome::Feasible { t: t1, verified: v1 }, Outcome::Feasible { t: t2, verified: v2 }) => t1 == t2 && v1 == v2,
        _ => false,
    };
    let (mut fresh, mut chain) = (Scratch::new(), Scratch::new());
    let (mut resumed, mut pruned_late) = (0, 0);
    for case in 0..3000 {
        let (data, r_true) = scene(&mut rng, [30, 80, 150][case % 3], [0.5, 1.0, 2.0][case % 3], 2e-3);
        let off = 10f64.powf(rng.gen_range(-3.5..-1.0));
        let c = add(
            rotvec_from_rotation(&r_true),
            [
                rng.gen_range(-off..off),
                rng.gen_range(-off..off),
                rng.gen_range(-off..off),
            ],
        );
        let half = 10f64.powf(rng.gen_range(-4.0..-1.5));
        let bound = CubeRotationBound::new(c, half, true);
        let rbar = rotation_from_rotvec(c);
        let eps = 10f64.powf(rng.gen_range(-3.5..-1.5));
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let s1 = test(&data, &rbar, Some(&bound), eps, &order, &short, &mut chain);
        if !matches!(s1, Outcome::Feasible { .. }) {
            continue;
        }
        let continues = chain.can_resume(eps, &rbar, Some(&bound), &order, &base);
        let whole = test(&data, &rbar, Some(&bound), eps, &order, &base_continued, &mut chain);
        assert_eq!(chain.continued, continues);
        let whole_fresh = test(&data, &rbar, Some(&bound), eps, &order, &base, &mut fresh);
        assert!(
            same(whole, whole_fresh),
            "case {case}: whole system {whole:?} vs {whole_fresh:?}"
        );
        resumed += usize::from(continues);
        if matches!(whole, Outcome::Pruned { .. }) {
            pruned_late += 1;
            continue;
        }
        let l = test(&data, &rbar, Some(&bound), eps, &order, &lazy_continued, &mut chain);
        let l_fresh = test(&data, &rbar, Some(&bound), eps, &order, &lazy, &mut fresh);
        assert!(same(l, l_fresh), "case {case}: lazy {l:?} vs {l_fresh:?}");
        assert_eq!(chain.lp.cons.len(), fresh.lp.cons.len());
        // A lazy test cannot be continued, nor a test at another level, cube size or order.
        assert!(!chain.can_resume(eps, &rbar, Some(&bound), &order, &lazy));
        let again = test(&data, &rbar, Some(&bound), eps, &order, &short, &mut chain);
        // The same short test is feasible again, so it can be continued — but not by another cube size or order.
        assert!(matches!(again, Outcome::Feasible { .. }) && chain.can_resume(eps, &rbar, Some(&bound), &order, &base));
        assert!(!chain.can_resume(eps * 1.5, &rbar, Some(&bound), &order, &base));
        let other_size = CubeRotationBound::new(c, 0.5 * half, true);
        assert!(!chain.can_resume(eps, &rbar, Some(&other_size), &order, &base));
        let reversed: Vec<u32> = order.iter().rev().copied().collect();
        assert!(!chain.can_resume(eps, &rbar, Some(&bound), &reversed, &base));
    }
    assert!(
        resumed > 500 && pruned_late > 20,
        "resumed {resumed}, pruned after 24: {pruned_late}"
    );
}
