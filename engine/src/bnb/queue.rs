//! The cube bookkeeping shared by both searches (relative pose `relpose/`, camera pose `abspose/`, through the
//! loop of `bnb::search`):
//! angle-axis cubes over [−π, π]³ kept when they meet the π-ball, per-depth queues, breadth-first order with a
//! deepest-first fallback above a live-cube budget, subdivision into 8 (the bounding pass that gives live cubes an honest lower
//! bound is `bnb::bounding_pass`).

use crate::bnb::PhaseStats;
use crate::geometry::V3;
use std::f64::consts::PI;

/// Does the cube (centre c, half-side h) contain a point of the closed π-ball (a rotation vector)?
pub fn cube_meets_pi_ball(c: V3, half: f64) -> bool {
    // Distance from the origin to the closest point of the cube.
    let mut d2 = 0.0;
    for k in 0..3 {
        let e = (c[k].abs() - half).max(0.0);
        d2 += e * e;
    }
    d2 <= PI * PI
}

/// Live cubes by depth. Cubes of depth d have half-side `half0 / 2^d`.
pub struct CubeQueue {
    levels: Vec<Vec<V3>>,
    /// Half-side of the depth-0 cubes, radians (π / divisions).
    pub half0: f64,
    alive: usize,
    unresolved: Vec<(V3, f64)>,
    min_half_side: f64,
}

/// One batch: cubes of one depth, tested at one level.
pub struct Batch {
    /// The cubes' depth (0: the initial grid).
    pub depth: usize,
    /// Their half-side, radians (angle-axis).
    pub half: f64,
    /// Their angle-axis centres.
    pub cubes: Vec<V3>,
}

/// The lattice index of a cube centre along one axis at half-side h: centre = −π + (2i + 1)h (the queue's cubes).
pub fn lattice_index(x: f64, half: f64) -> i64 {
    (((x + PI) / half - 1.0) / 2.0).round() as i64
}

/// The key of the cube at half-side `2 · half` on the queue's lattice that holds the cube (`c`, `half`), when it
/// lies inside it (None for a cube off the lattice).
pub fn parent_key(c: V3, half: f64) -> Option<[i64; 3]> {
    let parent_half = 2.0 * half;
    let key = [0, 1, 2].map(|a| lattice_index(c[a], half).div_euclid(2));
    let inside = (0..3).all(|a| {
        let p = -PI + (2 * key[a] + 1) as f64 * parent_half;
        (c[a] - p).abs() + half <= parent_half * (1.0 + 1e-9)
    });
    inside.then_some(key)
}

impl CubeQueue {
    /// `divisions`³ cubes over [−π, π]³, those meeting the π-ball. Cubes whose children would be smaller than
    /// `min_half_side` are set aside as unresolved instead of being split.
    pub fn new(divisions: usize, min_half_side: f64) -> Self {
        let div = divisions.max(1);
        let half0 = PI / div as f64;
        let mut first = vec![];
        for i in 0..div {
            for j in 0..div {
                for k in 0..div {
                    let c = [
                        -PI + (2 * i + 1) as f64 * half0,
                        -PI + (2 * j + 1) as f64 * half0,
                        -PI + (2 * k + 1) as f64 * half0,
                    ];
                    if cube_meets_pi_ball(c, half0) {
                        first.push(c);
                    }
                }
            }
        }
        let alive = first.len();
        CubeQueue {
            levels: vec![first],
            half0,
            alive,
            unresolved: vec![],
            min_half_side,
        }
    }

    /// A queue holding `cubes` (centre, half-side, each half-side half0 / 2^d of some depth d), e.g. the live
    /// cubes of an earlier search (`live_cubes`).
    pub fn from_cubes(divisions: usize, min_half_side: f64, cubes: &[(V3, f64)]) -> Self {
        let half0 = PI / divisions.max(1) as f64;
        let mut levels: Vec<Vec<V3>> = vec![vec![]];
        for &(c, h) in cubes {
            let d = (half0 / h).log2().round().max(0.0) as usize;
            if levels.len() <= d {
                levels.resize(d + 1, vec![]);
            }
            levels[d].push(c);
        }
        CubeQueue {
            levels,
            half0,
            alive: cubes.len(),
            unresolved: vec![],
            min_half_side,
        }
    }

    /// Half-side (radians) of the cubes of `depth`.
    pub fn half(&self, depth: usize) -> f64 {
        self.half0 / (1u64 << depth) as f64
    }

    /// Live cubes, over all depths.
    pub fn alive(&self) -> usize {
        self.alive
    }

    /// The depth the next batch comes from: the shallowest with live cubes (breadth first), the deepest while more
    /// than `max_alive` cubes are alive (to bound memory).
    pub fn next_depth(&self, max_alive: usize) -> Option<usize> {
        if self.alive > max_alive {
            self.levels.iter().rposition(|l| !l.is_empty())
        } else {
            self.levels.iter().position(|l| !l.is_empty())
        }
    }

    /// The next batch (≤ `batch_size` cubes of the shallowest depth, or of the deepest while more than
    /// `max_alive` cubes are live); None when no cube is left.
    pub fn next_batch(&mut self, max_alive: usize, batch_size: usize) -> Option<Batch> {
        let depth = self.next_depth(max_alive)?;
        let take = self.levels[depth].len().min(batch_size.max(1));
        let from = self.levels[depth].len() - take;
        let cubes = self.levels[depth].split_off(from);
        self.alive -= cubes.len();
        Some(Batch {
            depth,
            half: self.half(depth),
            cubes,
        })
    }

    /// Cubes of a batch that were not tested (time limit): live again at their depth.
    pub fn put_back(&mut self, depth: usize, cubes: impl IntoIterator<Item = V3>) {
        for c in cubes {
            self.levels[depth].push(c);
            self.alive += 1;
        }
    }

    /// Replace surviving cubes of `depth` by their 8 children (those meeting the π-ball), or set them aside as
    /// unresolved when the children would be below the minimum size.
    pub fn subdivide(&mut self, depth: usize, survivors: &[V3]) {
        let half = self.half(depth);
        let child = half / 2.0;
        if child < self.min_half_side {
            self.unresolved.extend(survivors.iter().map(|&c| (c, half)));
            return;
        }
        if self.levels.len() <= depth + 1 {
            self.levels.push(vec![]);
        }
        for c in survivors {
            for k in 0..8 {
                let cc = [
                    c[0] + if k & 1 == 0 { -child } else { child },
                    c[1] + if k & 2 == 0 { -child } else { child },
                    c[2] + if k & 4 == 0 { -child } else { child },
                ];
                if cube_meets_pi_ball(cc, child) {
                    self.levels[depth + 1].push(cc);
                    self.alive += 1;
                }
            }
        }
    }

    /// Depth of the shallowest live cube (None when nothing is live).
    pub fn shallowest(&self) -> Option<usize> {
        self.levels.iter().position(|l| !l.is_empty())
    }

    /// Every live cube and every unresolved one, as (centre, half-side), without consuming the queue.
    pub fn live_cubes(&self) -> Vec<(V3, f64)> {
        let mut out = self.unresolved.clone();
        for (d, l) in self.levels.iter().enumerate() {
            let h = self.half(d);
            out.extend(l.iter().map(|&c| (c, h)));
        }
        out
    }

    /// Drop every live cube (the gap is closed by other means).
    pub fn clear(&mut self) {
        for l in self.levels.iter_mut() {
            l.clear();
        }
        self.alive = 0;
    }

    /// Everything not excluded: unresolved cubes and live ones, as (centre, half-side); and whether any cube
    /// was unresolved (the resolution limit was hit).
    pub fn into_survivors(self) -> (Vec<(V3, f64)>, bool) {
        let any_unresolved = !self.unresolved.is_empty();
        let mut out = self.unresolved;
        for (d, l) in self.levels.iter().enumerate() {
            let h = self.half0 / (1u64 << d) as f64;
            out.extend(l.iter().map(|&c| (c, h)));
        }
        (out, any_unresolved)
    }
}

/// The statistics row of `depth`, creating rows up to it.
pub fn phase_mut(phases: &mut Vec<PhaseStats>, depth: usize, half0: f64) -> &mut PhaseStats {
    for k in phases.len()..=depth {
        phases.push(PhaseStats {
            depth: k as u32,
            half_side: half0 / (1u64 << k) as f64,
            ..Default::default()
        });
    }
    &mut phases[depth]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every child the queue makes has its parent's lattice key, at every depth (the extent stage's live cubes find
    /// the cube they were split from by it); a cube not inside one parent cell has none.
    #[test]
    fn children_find_their_parent_by_its_lattice_key() {
        let mut q = CubeQueue::new(4, 1e-9);
        let mut parents: Vec<V3> = q.levels[0].iter().copied().step_by(7).collect();
        for depth in 0..6 {
            let half = q.half(depth);
            q.levels.truncate(depth + 1);
            q.subdivide(depth, &parents);
            let children = q.levels[depth + 1].clone();
            assert!(!children.is_empty());
            for c in &children {
                let key = parent_key(*c, half / 2.0).expect("on the lattice");
                let owner = parents
                    .iter()
                    .filter(|p| (0..3).all(|a| (c[a] - p[a]).abs() < half))
                    .collect::<Vec<_>>();
                assert_eq!(owner.len(), 1);
                assert_eq!(key, owner[0].map(|x| lattice_index(x, half)));
            }
            parents = children.into_iter().step_by(5).collect();
        }
        // A cube across two parent cells (centre on a cell wall) has no parent; one inside a cell has that cell.
        let h = q.half(3);
        let on_lattice = -PI + 5.0 * h;
        assert!(parent_key([-PI + 4.0 * h, on_lattice, on_lattice], h).is_none());
        assert_eq!(parent_key([-PI + 2.5 * h, on_lattice, on_lattice], h), Some([0, 1, 1]));
    }
}
