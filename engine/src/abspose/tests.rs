//! Tests of the camera pose (docs/method.md §9): the first-order term and the rotation-distance bound on samples,
//! the cube test's soundness, and the whole certification on noise-free data.

use crate::abspose::cube_test::{cube_test, first_order_term, CubeOutcome};
use crate::abspose::data::{cost, normalise, PoseData};
use crate::abspose::options::{BoundOrder, PoseOptions};
use crate::abspose::search::certify_pose;
use crate::bnb::rotation_bound::CubeRotationBound;
use crate::geometry::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rand_unit(rng: &mut ChaCha8Rng) -> V3 {
    normalize([
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    ])
}

/// g(r) bounds the first-order model's error on sampled rotations and vectors, and g(r) ≤ r²/2 below 0.73.
#[test]
fn first_order_term_bounds_sampled_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..20000 {
        let r = rng.gen_range(0.0..1.2f64) * if rng.gen_bool(0.5) { 1.0 } else { 1e-3 };
        let dr = scale(rand_unit(&mut rng), r);
        let v = rand_unit(&mut rng);
        let exact = mat_vec(&rotation_from_rotvec(dr), v);
        let approx = add(v, cross(dr, v));
        let a = angle(exact, approx);
        assert!(
            a <= first_order_term(r) * (1.0 + 1e-9) + 1e-16,
            "r={r} angle {a} > {}",
            first_order_term(r)
        );
        if r < 0.73 {
            assert!(first_order_term(r) <= r * r / 2.0 * (1.0 + 1e-9) + 1e-300);
        }
    }
}

/// The rotation-distance bound holds for sampled rotations in random cubes.
#[test]
fn rotation_distance_bound_holds() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..500 {
        let c = [
            rng.gen_range(-2.5..2.5),
            rng.gen_range(-2.5..2.5),
            rng.gen_range(-2.5..2.5),
        ];
        let sigma = 10f64.powf(rng.gen_range(-6.0..-0.3));
        let b = CubeRotationBound::new(c, sigma, true);
        let rd = b.rotation_distance_bound();
        let rc = rotation_from_rotvec(c);
        for k in 0..30 {
            let off = crate::bnb::rotation_bound::cube_offset(&mut rng, sigma, k);
            let r = rotation_from_rotvec(add(c, off));
            assert!(rotation_distance(&rc, &r) <= rd * (1.0 + 1e-9) + 1e-15);
        }
    }
}

fn instance(rng: &mut ChaCha8Rng, n: usize, noise: f64) -> (PoseData, M3, V3) {
    let r = rotation_from_rotvec([
        rng.gen_range(-2.0..2.0),
        rng.gen_range(-2.0..2.0),
        rng.gen_range(-2.0..2.0),
    ]);
    let c = [
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    ];
    let mut x = vec![];
    let mut v = vec![];
    for _ in 0..n {
        // Points in a 60° cone in front of the camera, depth 2–6.
        let dir = normalize([rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5), 1.0]);
        let p_cam = scale(dir, rng.gen_range(2.0..6.0));
        let p_world = add(mat_t_vec(&r, p_cam), c);
        x.push(p_world);
        v.push(normalize(axpy(noise, rand_unit(rng), dir)));
    }
    (PoseData { x, v }, r, c)
}

/// A cube containing a pose of cost ≤ ε is never pruned at ε (both bounds, many cube sizes).
#[test]
fn cubes_containing_a_good_pose_are_never_pruned() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut tested = 0;
    for trial in 0..120 {
        let (d, r, c) = instance(&mut rng, 4 + trial % 12, 2e-3);
        let (dn, m, s) = normalise(&d.x, &d.v);
        let cn = scale(sub(c, m), s);
        let e = cost(&dn, &r, cn);
        let rv = rotvec_from_rotation(&r);
        let order: Vec<u32> = (0..dn.x.len() as u32).collect();
        for _ in 0..6 {
            let sigma = 10f64.powf(rng.gen_range(-5.0..-0.5));
            // Cube centre anywhere such that the true rotation lies in the cube.
            let off = [
                rng.gen_range(-sigma..sigma),
                rng.gen_range(-sigma..sigma),
                rng.gen_range(-sigma..sigma),
            ];
            let centre = sub(rv, off);
            for bound in [BoundOrder::First, BoundOrder::Zeroth] {
                let o = cube_test(&dn, centre, sigma, e, bound, &order, 6);
                assert!(
                    !matches!(o, CubeOutcome::Pruned { .. }),
                    "trial {trial} σ={sigma} {bound:?}"
                );
                tested += 1;
            }
        }
    }
    assert!(tested > 1000);
}

/// Noise-free data: the certified optimum is ≈ 0 and the true pose is recovered.
#[test]
fn noise_free_recovers_the_pose() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for _ in 0..4 {
        let (d, r, c) = instance(&mut rng, 12, 0.0);
        let (dn, m, s) = normalise(&d.x, &d.v);
        let res = certify_pose(
            &dn,
            &[],
            &PoseOptions {
                gap_abs: 1e-9,
                ..Default::default()
            },
        );
        assert!(res.summary.upper < 1e-6, "upper {}", res.summary.upper);
        assert!(rotation_distance(&res.r, &r) < 1e-5);
        let c_world = add(scale(res.c, 1.0 / s), m);
        assert!(norm(sub(c_world, c)) < 1e-4);
    }
}
