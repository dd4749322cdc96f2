//! The camera-pose problem data and the exact cost of a pose (docs/method.md §9.1): `PoseData`, its
//! normalisation (centred, unit RMS radius), the exact per-point errors and their maximum.
//!
//! Frames: R is the cam_from_world rotation, C the camera centre in world coordinates (the frame of `PoseData::x`);
//! the error of point i is ∠(v_i, R(X_i − C)), radians, in the atan2 form.

use crate::bnb::max_error;
use crate::geometry::*;
use std::f64::consts::PI;

/// Observations of one camera: world points and the bearings that see them (row i of each is one observation).
/// The search works on normalised data ([`normalise`]); the exact errors are the same angles in any similar frame.
#[derive(Clone, Debug)]
pub struct PoseData {
    /// World points X_i (world coordinates; centred and scaled to unit RMS radius when built by [`normalise`]).
    pub x: Vec<V3>,
    /// Unit bearings v_i in the camera frame: v_i ∝ R(X_i − C) for the true pose.
    pub v: Vec<V3>,
}

/// Exact angle between two vectors (atan2 form); π when either vector is zero (no honest direction).
pub(crate) fn safe_angle(a: V3, b: V3) -> f64 {
    let c = cross(a, b);
    let s = norm(c);
    let d = dot(a, b);
    if s == 0.0 && d == 0.0 {
        return PI;
    }
    s.atan2(d)
}

/// Per-point errors ∠(v_i, R(X_i − C)), radians, of the pose with cam_from_world rotation `r` and centre `c` (in
/// the frame of `d.x`); π for a point at the centre.
pub fn exact_errors(d: &PoseData, r: &M3, c: V3) -> Vec<f64> {
    d.x.iter()
        .zip(&d.v)
        .map(|(&x, &v)| safe_angle(v, mat_vec(r, sub(x, c))))
        .collect()
}

/// L∞ cost of the pose (`r` cam_from_world, centre `c` in the frame of `d.x`): the largest exact error, radians
/// (the NaN policy of [`max_error`]).
pub(crate) fn cost(d: &PoseData, r: &M3, c: V3) -> f64 {
    max_error(&exact_errors(d, r, c))
}

/// Centre the points and scale them to unit RMS radius, and make the bearings unit (angles are invariant under
/// similarities). Returns (normalised data, mean m, scale s): X_n = s (X − m), so a centre C_n of the normalised
/// frame is C = C_n / s + m in world coordinates; R is unchanged.
pub fn normalise(x: &[V3], v: &[V3]) -> (PoseData, V3, f64) {
    let n = x.len().max(1) as f64;
    let mut m = [0.0; 3];
    for p in x {
        m = add(m, *p);
    }
    m = scale(m, 1.0 / n);
    let rms = (x.iter().map(|p| dot(sub(*p, m), sub(*p, m))).sum::<f64>() / n).sqrt();
    let s = if rms > 0.0 && rms.is_finite() { 1.0 / rms } else { 1.0 };
    (
        PoseData {
            x: x.iter().map(|p| scale(sub(*p, m), s)).collect(),
            v: v.iter().map(|&u| normalize(u)).collect(),
        },
        m,
        s,
    )
}
