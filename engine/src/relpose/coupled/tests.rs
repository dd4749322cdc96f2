use super::*;
use crate::relpose::cube_test::TestConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The lowest exact cost among `samples` rotations of the cube (its eight vertices first, then random ones,
/// the centre last), each scored at its fixed-rotation optimum: a real pose's cost.
fn sampled_minimum(
    data: &Data,
    centre: V3,
    half: f64,
    samples: usize,
    rng: &mut ChaCha8Rng,
    s: &mut crate::relpose::cube_test::Scratch,
) -> f64 {
    use crate::relpose::fixed_rotation::{exact_cost, fixed_rotation_optimum};
    let order: Vec<u32> = (0..data.v.len() as u32).collect();
    let mut level = f64::INFINITY;
    for k in 0..samples {
        let off = if k + 1 == samples {
            [0.0; 3]
        } else {
            crate::bnb::rotation_bound::cube_offset(rng, half, k)
        };
        let r = rotation_from_rotvec(add(centre, off));
        if let Some(o) = fixed_rotation_optimum(data, &r, None, 1e-10, &order, s) {
            level = level.min(exact_cost(data, &r, o.t));
        }
    }
    level
}

/// Never prunes a cube at the lowest cost found by dense sampling of its rotations (each sample scored by the
/// exact cost of its fixed-rotation optimum: a real pose), while it does prune most of them a little below.
#[test]
fn never_prunes_at_the_sampled_minimum_of_a_cube() {
    use crate::relpose::cube_test::soundness::scene;
    use crate::relpose::search::{test_config_for, SearchOptions};
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let cfg = TestConfig {
        tips: false,
        ..test_config_for(&SearchOptions::default())
    };
    let mut cs = CoupledScratch::new();
    // V2's curvature bounded by polarisation too (`CoupledProbe::curvature_polarised`, sound, an experiment).
    let mut cs_polar = CoupledScratch::new();
    cs_polar.probe.curvature_polarised = Polarisation::Plain;
    let mut cs_scaled = CoupledScratch::new();
    cs_scaled.probe.curvature_polarised = Polarisation::Scaled;
    let mut s = crate::relpose::cube_test::Scratch::new();
    let (mut cases, mut pruned_below) = (0, 0);
    for case in 0..240 {
        let fov = [0.7, 1.05, 2.0][case % 3];
        let (data, r_true) = scene(&mut rng, [8, 20, 60][(case / 3) % 3], fov, 1e-3);
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let half = [1e-4, 1e-3, 5e-3][(case / 9) % 3];
        let r0 = rotvec_from_rotation(&r_true);
        let centre = add(r0, crate::bnb::rotation_bound::cube_offset(&mut rng, 2.0 * half, 20));
        let level = sampled_minimum(&data, centre, half, 49, &mut rng, &mut s);
        let bd = CubeRotationBound::new(centre, half, true);
        let rbar = rotation_from_rotvec(centre);
        assert!(
            !prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs),
            "case {case}: pruned at a sampled cost {level}"
        );
        assert!(
            !prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs_polar),
            "case {case}: the polarised test pruned at a sampled cost {level}"
        );
        assert!(
            !prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs_scaled),
            "case {case}: the scaled polarised test pruned at a sampled cost {level}"
        );
        // The shorter system the search tries first (`coupled_early`; 12 here, so that the 20- and
        // 60-point scenes have one): its own box and rows.
        let short = TestConfig {
            max_constraints: 12,
            ..cfg
        };
        assert!(
            !prunes(&data, &rbar, &bd, level, &order, &short, &mut cs),
            "case {case}: the shorter system pruned at a sampled cost {level}"
        );
        cases += 1;
        if prunes(&data, &rbar, &bd, 0.97 * level, &order, &cfg, &mut cs) {
            pruned_below += 1;
        }
    }
    eprintln!(
        "coupled: {cases} cubes, {pruned_below} pruned at 0.97 × the sampled minimum; {:?}",
        cs.counters
    );
    assert!(pruned_below * 4 > cases, "the test is not challenging the bound");
}

/// The same on cubes of the sizes where the search runs the prefix's rows alone (half-sides 0.02–0.05, above
/// the coupled depths: `prefix_coupled_max_half`): 8 correspondences, no prefix split, no box shrinking; cubes
/// up to 8 half-sides from the true rotation, 125 sampled rotations each.
#[test]
fn prefix_rows_alone_never_prune_at_the_sampled_minimum_of_a_large_cube() {
    use crate::relpose::cube_test::soundness::scene;
    use crate::relpose::search::{test_config_for, SearchOptions};
    let mut rng = ChaCha8Rng::seed_from_u64(78);
    let cfg = TestConfig {
        tips: false,
        max_constraints: 8,
        coupled_prefix: 0,
        coupled_shrink: 0,
        ..test_config_for(&SearchOptions::default())
    };
    let mut cs = CoupledScratch::new();
    let mut s = crate::relpose::cube_test::Scratch::new();
    let (mut cases, mut pruned_below) = (0, 0);
    for case in 0..180 {
        let fov = [0.7, 1.05, 2.0][case % 3];
        let (data, r_true) = scene(&mut rng, [8, 20, 60][(case / 3) % 3], fov, 3e-3);
        let order: Vec<u32> = (0..data.v.len() as u32).collect();
        let half = [0.02, 0.035, 0.05][(case / 9) % 3];
        let r0 = rotvec_from_rotation(&r_true);
        let centre = add(r0, crate::bnb::rotation_bound::cube_offset(&mut rng, 8.0 * half, 20));
        let level = sampled_minimum(&data, centre, half, 125, &mut rng, &mut s);
        let bd = CubeRotationBound::new(centre, half, true);
        let rbar = rotation_from_rotvec(centre);
        assert!(
            !prunes(&data, &rbar, &bd, level, &order, &cfg, &mut cs),
            "case {case}: pruned at a sampled cost {level}"
        );
        // Below the sampled minimum, count the cubes the zeroth-order LP keeps and those the rows then prune.
        for f in [0.9, 0.7, 0.5] {
            let kept = matches!(
                crate::relpose::cube_test::test(&data, &rbar, Some(&bd), f * level, &order, &cfg, &mut s),
                crate::relpose::cube_test::Outcome::Feasible { .. }
            );
            if kept {
                cases += 1;
                if prunes(&data, &rbar, &bd, f * level, &order, &cfg, &mut cs) {
                    pruned_below += 1;
                }
            }
        }
    }
    eprintln!(
        "prefix rows: {cases} (cube, level) kept by the LP below the sampled minimum, {pruned_below} of them pruned; {:?}",
        cs.counters
    );
    // Measured: 11 of 475. These synthetic cubes are mostly pruned by the LP or out of the rows' reach (their
    // validity terms, ~1.5·half², fail at a small level); on sacre_coeur's pairs at π/64 the rows prune 66 % of
    // what the LP keeps. Not vacuous is what is checked here.
    assert!(pruned_below > 0, "the test is not challenging the bound");
}

/// V2's curvature term by polarisation (`CoupledProbe::curvature_polarised`): on random families of random cubes
/// (half-sides 1e-3…0.2), −λ(s)·g·L(σs) never exceeds it at the box's vertices and at random s, with
/// L(δ) = w̄ × Kᵀδ computed directly; it is printed against today's λ_m|g|L_m.
#[test]
fn polarised_curvature_bounds_the_family_product() {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(79);
    let (mut families, mut ratio_sum, mut ratio_max) = (0, 0.0, 0.0f64);
    let (mut scaled_sum, mut scaled_max, mut worst_s) = (0.0, 0.0f64, 0.0f64);
    for case in 0..3000 {
        let centre = [
            rng.gen_range(-3.0..3.0) / 1.8,
            rng.gen_range(-3.0..3.0) / 1.8,
            rng.gen_range(-3.0..3.0) / 1.8,
        ];
        let half = 10f64.powf(rng.gen_range(-3.0..-0.7));
        let bd = CubeRotationBound::new(centre, half, true);
        let rbar = rotation_from_rotvec(centre);
        let dir = Directional::new(&bd, &rbar);
        let lm = dir.sigma * (0..3).map(|r| norm(dir.k[r])).sum::<f64>();
        let v = normalize([rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 1.0]);
        let w = normalize(axpy(
            rng.gen_range(0.02..1.0),
            normalize([rng.gen_range(-1.0..1.0), 1.0, 0.3]),
            v,
        ));
        let Some(f) = CentreFrame::new(v, w) else { continue };
        let sin_a = rng.gen_range(1e-4..0.2) * f.sin_g;
        for side in [1.0, -1.0] {
            let Some(n) = f.corner(sin_a, sin_a, side) else {
                continue;
            };
            let Some(fam) = family(&f, n, &dir, Polarisation::Plain) else {
                continue;
            };
            let Some(fam_s) = family(&f, n, &dir, Polarisation::Scaled) else {
                continue;
            };
            for k in 0..40 {
                let s: V3 = if k < 8 {
                    [
                        if k & 1 == 0 { -1.0 } else { 1.0 },
                        if k & 2 == 0 { -1.0 } else { 1.0 },
                        if k & 4 == 0 { -1.0 } else { 1.0 },
                    ]
                } else {
                    [
                        rng.gen_range(-1.0..1.0),
                        rng.gen_range(-1.0..1.0),
                        rng.gen_range(-1.0..1.0),
                    ]
                };
                let delta = scale(s, dir.sigma);
                let l = cross(f.w, mat_t_vec(&dir.k, delta));
                let product = dot(s, fam.ell) * dot(fam.g, l);
                assert!(
                    -product <= fam.curv_polar,
                    "case {case}: −λ(s)g·L = {} above the polarised bound {}",
                    -product,
                    fam.curv_polar
                );
                assert!(
                    -product <= fam_s.curv_polar,
                    "case {case}: −λ(s)g·L = {} above the scaled polarised bound {}",
                    -product,
                    fam_s.curv_polar
                );
                worst_s = worst_s.max(-product / fam_s.curv_polar);
            }
            let today = fam.lam_max * norm(fam.g) * lm;
            families += 1;
            ratio_sum += fam.curv_polar / today;
            ratio_max = ratio_max.max(fam.curv_polar / today);
            scaled_sum += fam_s.curv_polar / today;
            scaled_max = scaled_max.max(fam_s.curv_polar / today);
            // Never weaker than β = 1 (a candidate of the scan), nor than V2's own term (β = ‖b‖₁/‖ℓ‖₁).
            assert!(fam_s.curv_polar <= fam.curv_polar * (1.0 + 1e-9), "case {case}");
            assert!(fam_s.curv_polar <= today * (1.0 + 1e-9), "case {case}");
        }
    }
    eprintln!(
        "{families} families: polarised / λ_m|g|L_m mean {:.3}, max {:.3}; scaled mean {:.3}, max {:.3}; \
         largest sampled −λg·L / scaled bound {worst_s:.3}",
        ratio_sum / families as f64,
        ratio_max,
        scaled_sum / families as f64,
        scaled_max
    );
    assert!(families > 3000);
}
