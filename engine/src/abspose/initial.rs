//! A first guess at the camera pose: the direct linear estimate from bearings (one of the starts that
//! `search::certify_pose` refines into its first upper bound, docs/method.md §9).

use crate::abspose::data::{cost, PoseData};
use crate::bnb::cmp_f64;
use crate::geometry::*;

/// Direct linear estimate from bearings (N ≥ 6): v × (R X + t) = 0, then the nearest rotation. Returns the
/// cam_from_world rotation R and the centre C = −Rᵀt (frame of `d.x`) of the sign with the lower exact cost; None
/// below 6 observations or when the SVD fails.
pub(crate) fn dlt(d: &PoseData) -> Option<(M3, V3)> {
    let n = d.x.len();
    if n < 6 {
        return None;
    }
    let mut a = nalgebra::DMatrix::<f64>::zeros(3 * n, 12);
    for (i, (&x, &v)) in d.x.iter().zip(&d.v).enumerate() {
        let xh = [x[0], x[1], x[2], 1.0];
        // Rows of [v]× (P X̄) = 0 with P row-major: (v × p)_k.
        let sk = skew(v);
        for k in 0..3 {
            for j in 0..3 {
                for l in 0..4 {
                    a[(3 * i + k, 4 * j + l)] += sk[k][j] * xh[l];
                }
            }
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| cmp_f64(*a.1, *b.1))?;
    let p: Vec<f64> = vt.row(imin).iter().copied().collect();
    let mut best: Option<(M3, V3, f64)> = None;
    for sgn in [1.0, -1.0] {
        let m = nalgebra::Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]) * sgn;
        let t = nalgebra::Vector3::new(p[3], p[7], p[11]) * sgn;
        let s = m.svd(true, true);
        let (u, vt2) = (s.u?, s.v_t?);
        let rr = u * vt2;
        if rr.determinant() < 0.0 {
            continue;
        }
        let scale_ = s.singular_values.mean();
        if scale_ <= 0.0 {
            continue;
        }
        let rm: M3 = [
            [rr[(0, 0)], rr[(0, 1)], rr[(0, 2)]],
            [rr[(1, 0)], rr[(1, 1)], rr[(1, 2)]],
            [rr[(2, 0)], rr[(2, 1)], rr[(2, 2)]],
        ];
        let tt = [t[0] / scale_, t[1] / scale_, t[2] / scale_];
        let c = scale(mat_t_vec(&rm, tt), -1.0);
        let e = cost(d, &rm, c);
        if best.as_ref().is_none_or(|b| e < b.2) {
            best = Some((rm, c, e));
        }
    }
    best.map(|(r, c, _)| (r, c))
}
