use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn unit(rng: &mut ChaCha8Rng) -> V3 {
    normalize([
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    ])
}

/// m(n) bounds n·(Rᵀv') − n·(R̄ᵀv') over sampled rotations of the cube, and L bounds |m(n1) − m(n2)|.
#[test]
fn directional_margin_in_camera1_frame() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for _ in 0..300 {
        let c = [
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
        ];
        let sigma = 10f64.powf(rng.gen_range(-6.0..-0.7));
        let bd = CubeRotationBound::new(c, sigma, true);
        let rbar = rotation_from_rotvec(c);
        let dir = Directional::new(&bd, &rbar);
        for _ in 0..10 {
            let (p, n) = (unit(&mut rng), unit(&mut rng));
            let ubar = mat_t_vec(&rbar, p);
            let w = scale(ubar, -1.0);
            let m = dir.margin(n, w);
            for k in 0..30 {
                let d = crate::bnb::rotation_bound::cube_offset(&mut rng, sigma, k);
                let u = mat_t_vec(&rotation_from_rotvec(add(c, d)), p);
                assert!(dot(n, u) - dot(n, ubar) <= m + 1e-15);
            }
            let n2 = normalize(axpy(rng.gen_range(0.0..0.3), unit(&mut rng), n));
            let dm = (dir.margin(n2, w) - m).abs();
            assert!(dm <= dir.lipschitz * norm(sub(n2, n)) + 1e-15, "{} > L|Δn|", dm);
        }
    }
}
