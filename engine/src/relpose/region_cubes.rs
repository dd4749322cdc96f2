//! The certified region's cube bookkeeping (docs/method.md §8.1–§8.4), shared by the staged search and its
//! region stage: cubes settled inside both thresholds, the translation bounds live cubes inherit from their
//! parents, the extents over settled and live cubes; and the constraint order for cubes far from the best pose.

use crate::bnb::queue::CubeQueue;
use crate::geometry::*;
use crate::relpose::cube_test::Data;
use crate::relpose::region::{self, Extents};

/// A region-stage survivor within both thresholds settles once its own rotation radius is at most this fraction
/// of the rotation threshold.
pub const SETTLE_RADIUS: f64 = 0.125;
/// Unsettled live cubes above which the region stage ends undecided (no witness, not pinned down).
pub const REGION_MAX_LIVE: usize = 60_000;

/// A survivor of the region stage whose bounds are within both thresholds (its translation bound relative to
/// `t_ref`, the best centre of its time).
pub struct Settled {
    /// The cube's centre (a rotation vector, radians).
    pub centre: V3,
    /// Its depth in the queue.
    pub depth: usize,
    /// Its half-side (radians).
    pub half: f64,
    /// Its translation bound (radians) relative to `t_ref`.
    pub translation: f64,
    /// The best centre (unit, camera-1 frame) its bound was measured from.
    pub t_ref: V3,
}

/// Extents of the settled cubes relative to the pose (r, t): rotation recomputed, translation moved by the
/// triangle inequality from the reference it was bounded against.
pub fn settled_extents(settled: &[Settled], r: &M3, t: V3) -> Extents {
    let (mut rot, mut tra): (f64, f64) = (0.0, 0.0);
    for st in settled {
        rot = rot.max(region::rotation_extent(r, &[(st.centre, st.half)]));
        tra = tra.max(st.translation + angle(normalize(st.t_ref), normalize(t)));
    }
    Extents {
        rotation: rot.min(std::f64::consts::PI),
        translation: tra.min(std::f64::consts::PI),
    }
}

/// Settled cubes back into the queue, as the survivors they are (subdivided at their depth).
pub fn restore_settled(queue: &mut CubeQueue, settled: &mut Vec<Settled>) {
    settled.sort_by_key(|s| s.depth);
    let mut k = 0;
    while k < settled.len() {
        let d = settled[k].depth;
        let group: Vec<V3> = settled[k..]
            .iter()
            .take_while(|s| s.depth == d)
            .map(|s| s.centre)
            .collect();
        k += group.len();
        queue.subdivide(d, &group);
    }
    settled.clear();
}

/// The constraint order with correspondences that epipole `t` violates at rotation `r` (exact error above
/// `level`; at most 32, the worst first) in front; None when it violates none. Every correspondence is checked (an
/// even spread of 256 missed the ones that bound far rotations at large N, docs/method.md §7).
pub fn violated_first(data: &Data, r: &M3, t: V3, level: f64, order: &[u32]) -> Option<Vec<u32>> {
    if !(level < std::f64::consts::FRAC_PI_2) {
        return None;
    }
    let t = normalize(t);
    let n = data.v.len();
    let sc = level.sin_cos();
    let mut viol: Vec<(f64, u32)> = (0..n)
        .filter_map(|i| {
            let u = mat_t_vec(r, data.vp[i]);
            if near_the_arc(data.v[i], scale(u, -1.0), t, sc) {
                return None;
            }
            // The exact membership test decides; the violated ones are sorted by how far t is from their
            // epipolar plane (sine of the angle to the plane of v and u): the order is efficiency, never
            // soundness. Measured against the closed-form error (8 atan2 per correspondence) on the 113 real
            // pairs: 3 % less CPU, 0.16 % more cubes.
            if crate::relpose::lens::reachable_sc(data.v[i], u, t, sc, sc) {
                return None;
            }
            let c = cross(data.v[i], u);
            Some((dot(t, c).abs() / norm(c).max(1e-300), i as u32))
        })
        .collect();
    if viol.is_empty() {
        return None;
    }
    viol.sort_by(|a, b| b.0.total_cmp(&a.0));
    viol.truncate(32);
    let mut is_first = vec![false; n];
    let mut first: Vec<u32> = Vec::with_capacity(order.len() + viol.len());
    for &(_, i) in &viol {
        is_first[i as usize] = true;
        first.push(i);
    }
    first.extend(order.iter().copied().filter(|&i| !is_first[i as usize]));
    Some(first)
}

/// t (unit) lies within angle ε (`sc` = (sin ε, cos ε)) of the shorter great-circle arc from v to w: then it is in
/// the hull of cap(v, ε) and cap(w, ε) (every supporting plane of that cone has a unit normal m with m·v ≥ sin ε and
/// m·w ≥ sin ε, so m·p ≥ sin ε for every p of the arc), i.e. the correspondence is met. A cheap sufficient test in
/// front of the exact one; false decides nothing.
fn near_the_arc(v: V3, w: V3, t: V3, (sin_e, cos_e): (f64, f64)) -> bool {
    if dot(t, v) >= cos_e || dot(t, w) >= cos_e {
        return true;
    }
    let n = cross(v, w);
    let nn = norm(n);
    nn > 1e-12 && dot(t, n).abs() < sin_e * nn && dot(cross(v, t), n) >= 0.0 && dot(cross(t, w), n) >= 0.0
}

/// A cube's bound on the translation angle, π when it has none.
pub fn translation_bound(t: region::CubeTranslation) -> f64 {
    match t {
        region::CubeTranslation::Within(a) => a,
        _ => std::f64::consts::PI,
    }
}

/// Raise the inherited translation bound of depth `d` (None: no survivor of that depth was bounded).
pub fn inherit(inherited: &mut Vec<Option<f64>>, d: usize, a: f64) {
    if inherited.len() <= d {
        inherited.resize(d + 1, None);
    }
    // A NaN bound is unbounded, never dropped.
    let a = if a.is_nan() { std::f64::consts::PI } else { a };
    inherited[d] = Some(inherited[d].map_or(a, |b| b.max(a)));
}

/// Extents over the live cubes of the region stage: rotation from the cubes themselves; translation from the
/// bound each live cube inherits from its parent, an unsettled survivor of the depth above (a survivor's bound
/// holds for every sub-cube at every lower level), moved from `anchor` to the current best centre by the triangle
/// inequality. A cube whose parent depth has no bound (depth 0, or a parent tested before the region stage): π.
pub fn live_extents(live: &[(V3, f64)], half0: f64, inherited: &[Option<f64>], anchor: V3, r: &M3, t: V3) -> Extents {
    let shift = angle(normalize(anchor), normalize(t));
    let mut tra: f64 = 0.0;
    for &(_, h) in live {
        let depth = (half0 / h).log2().round().max(0.0) as usize;
        let bound = depth
            .checked_sub(1)
            .and_then(|k| inherited.get(k).copied().flatten())
            .unwrap_or(std::f64::consts::PI);
        tra = tra.max(bound + shift);
    }
    Extents {
        rotation: region::rotation_extent(r, live),
        translation: tra.min(std::f64::consts::PI),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::relpose::lens::reachable;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_unit(rng: &mut ChaCha8Rng) -> V3 {
        loop {
            let p: V3 = [
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            ];
            let n = norm(p);
            if n > 0.1 && n <= 1.0 {
                return scale(p, 1.0 / n);
            }
        }
    }

    /// The cheap test in front of the exact membership test never claims a violated correspondence is met (the
    /// exact test, `lens::reachable`, decides), and it does claim most of those met near their arc.
    #[test]
    fn near_the_arc_implies_reachable() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut claimed, mut near) = (0, 0);
        for _ in 0..200_000 {
            let v = random_unit(&mut rng);
            // w at any angle from v, t near the arc from v to w or anywhere
            let w = random_unit(&mut rng);
            let e: f64 = 10f64.powf(rng.gen_range(-4.0..-0.3));
            let s: f64 = rng.gen_range(0.0..1.0);
            let p = normalize(add(scale(v, 1.0 - s), scale(w, s)));
            let t = if rng.gen_bool(0.5) {
                normalize(add(p, scale(random_unit(&mut rng), e * rng.gen_range(0.0..1.5))))
            } else {
                random_unit(&mut rng)
            };
            // reachable takes u = −w
            let exact = reachable(v, scale(w, -1.0), t, e, e);
            if near_the_arc(v, w, t, e.sin_cos()) {
                claimed += 1;
                assert!(exact, "v {v:?} w {w:?} t {t:?} e {e}");
            }
            if exact {
                near += 1;
            }
        }
        assert!(claimed > near / 3, "claimed {claimed} of {near} met");
    }
}
