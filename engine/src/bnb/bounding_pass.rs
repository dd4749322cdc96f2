//! The bounding pass (docs/method.md §5): the honest lower bound of the cubes a search leaves alive, the largest
//! level that every one of them is proven unable to reach.
//!
//! Why it is sound: a prune at level L proves that every rotation of the cube costs more than L, hence more than any
//! smaller level, and a cube's prune proves the same for every cube inside it. So the result is the minimum over a
//! cover of the live cubes of each covering cube's proven level, and a cube proven at an earlier, higher running
//! minimum stays proven when the minimum falls.
//!
//! Why it is cheap: a search stopped by a limit leaves up to millions of cubes, most of them untested children of
//! cubes kept at the search's level. Far below that level their ancestors are often pruned whole, so the pass walks
//! the live cubes' ancestor tree from the top (the queue's lattice: a cube of half-side h has its centre at
//! −π + (2i + 1)h), one test per node at the running minimum, and goes down only where a node is not pruned. A live
//! cube that is not pruned at the running minimum bisects its own level in (0, minimum) and lowers it. About
//! n + 10·log n tests at worst (plus the ancestors, a fraction of n), instead of the 10·n of bisecting one common
//! level over every cube.

use crate::bnb::queue::lattice_index;
use crate::geometry::V3;
use rayon::prelude::*;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

/// Live cubes whose own levels are bisected before the tree is walked.
const SAMPLE: usize = 64;

/// An ancestor in the tree: its cube and its children (a range of `Tree::children`).
struct Ancestor {
    centre: V3,
    half: f64,
    first: usize,
    count: usize,
}

/// The ancestor tree of the live cubes, compactly (millions of leaves at a time limit): node ids below `n` are the
/// live cubes themselves, ids from `n` on are ancestors.
struct Tree<'a> {
    leaves: &'a [(V3, f64)],
    ancestors: Vec<Ancestor>,
    children: Vec<u32>,
    roots: Vec<u32>,
}

impl Tree<'_> {
    fn cube(&self, id: u32) -> (V3, f64) {
        let i = id as usize;
        match i.checked_sub(self.leaves.len()) {
            None => self.leaves[i],
            Some(j) => (self.ancestors[j].centre, self.ancestors[j].half),
        }
    }

    fn children(&self, id: u32) -> &[u32] {
        match (id as usize).checked_sub(self.leaves.len()) {
            None => &[],
            Some(j) => {
                let a = &self.ancestors[j];
                &self.children[a.first..a.first + a.count]
            }
        }
    }
}

/// The ancestor tree of `cubes` (centre, half-side, each on the queue's lattice of depth-0 half-side `half0`), up to
/// depth 0.
fn ancestor_tree(cubes: &[(V3, f64)], half0: f64) -> Tree<'_> {
    assert!(
        cubes.len() < (u32::MAX / 2) as usize,
        "too many live cubes for the bounding pass"
    );
    let depth_of = |h: f64| (half0 / h).log2().round().max(0.0) as usize;
    let deepest = cubes.iter().map(|&(_, h)| depth_of(h)).max().unwrap_or(0);
    let mut by_depth: Vec<Vec<u32>> = vec![vec![]; deepest + 1];
    for (i, &(_, h)) in cubes.iter().enumerate() {
        by_depth[depth_of(h)].push(i as u32);
    }
    let mut tree = Tree {
        leaves: cubes,
        ancestors: vec![],
        children: Vec::with_capacity(cubes.len()),
        roots: vec![],
    };
    // A cube off the lattice (not a queue's) has no ancestor here: it is a root of its own, tested as itself.
    let mut orphans: Vec<u32> = vec![];
    for d in (1..=deepest).rev() {
        let parent_half = half0 / (1u64 << (d - 1)) as f64;
        let child_half = parent_half / 2.0;
        let parent_centre = |key: [i64; 3]| key.map(|i| -PI + (2 * i + 1) as f64 * parent_half);
        let mut keyed: Vec<([i64; 3], u32)> = vec![];
        for id in std::mem::take(&mut by_depth[d]) {
            let (c, h) = tree.cube(id);
            let key = [0, 1, 2].map(|a| lattice_index(c[a], child_half).div_euclid(2));
            let p = parent_centre(key);
            let inside = (0..3).all(|a| (c[a] - p[a]).abs() + h <= parent_half * (1.0 + 1e-9));
            if inside && (h - child_half).abs() <= 1e-9 * child_half {
                keyed.push((key, id));
            } else {
                orphans.push(id);
            }
        }
        keyed.sort_unstable();
        for group in keyed.chunk_by(|a, b| a.0 == b.0) {
            let key = group[0].0;
            tree.ancestors.push(Ancestor {
                centre: parent_centre(key),
                half: parent_half,
                first: tree.children.len(),
                count: group.len(),
            });
            tree.children.extend(group.iter().map(|&(_, id)| id));
            by_depth[d - 1].push((cubes.len() + tree.ancestors.len() - 1) as u32);
        }
    }
    tree.roots = std::mem::take(&mut by_depth[0]);
    tree.roots.extend(orphans);
    tree
}

/// Largest level L ≤ `hi` (to within 1e-3·L) at which `prunes(centre, half, L)` holds for every cube of `cubes`
/// (the live cubes of a queue whose depth-0 half-side is `half0`), proven through the cubes or their ancestors.
///
/// Time-boxed to `budget_s`: a cover the budget ends before every cube is covered proves nothing (the result is then
/// the first cover's, or 0); a cube being bisected counts at the last level it was proven at.
pub fn bounding_pass(
    cubes: &[(V3, f64)],
    half0: f64,
    hi: f64,
    budget_s: f64,
    prunes: impl Fn(V3, f64, f64) -> bool + Sync,
) -> f64 {
    let t0 = Instant::now();
    let tree = ancestor_tree(cubes, half0);
    let pass = Pass {
        tree: &tree,
        prunes: &prunes,
        t0,
        budget_s,
        // Non-negative f64s order as their bit patterns, so `fetch_min` on the bits is the minimum of the levels.
        minimum: AtomicU64::new(hi.max(0.0).to_bits()),
        unchecked: AtomicBool::new(false),
    };
    // A sample of the live cubes first (evenly spread over the list, which runs by depth): their own levels put the
    // running minimum near the bottom of the live cubes' bounds at once, so the ancestors are tested at a level many
    // of them are pruned at, not at `hi`, where none of them is.
    let stride = (cubes.len() / SAMPLE).max(1);
    (0..cubes.len()).into_par_iter().step_by(stride).for_each(|i| {
        let top = pass.minimum();
        if top > 0.0 && !pass.over() {
            pass.bisect(i as u32, top);
        }
    });
    let sampled = pass.minimum();
    // Then two covers: at half the sampled level, where coarse ancestors are pruned whole and the cover is quick (a
    // positive bound even when the budget is short), and, unless a live cube already lowered that, at the sampled
    // level itself. Each cover that ends within the budget is a proof of its minimum; the larger one is returned.
    let mut proven = 0.0f64;
    for start in [0.5 * sampled, sampled] {
        pass.minimum.store(start.to_bits(), Ordering::Relaxed);
        tree.roots.par_iter().for_each(|&r| pass.cover(r));
        if pass.unchecked.load(Ordering::Relaxed) {
            break;
        }
        let reached = pass.minimum();
        proven = proven.max(reached);
        if reached < start {
            // A live cube is below the start: the other cover would find the same cube.
            break;
        }
    }
    proven
}

/// The shared state of one bounding pass.
struct Pass<'a, F> {
    tree: &'a Tree<'a>,
    prunes: &'a F,
    t0: Instant,
    budget_s: f64,
    minimum: AtomicU64,
    /// Set when the budget ended before a subtree was covered.
    unchecked: AtomicBool,
}

impl<F: Fn(V3, f64, f64) -> bool + Sync> Pass<'_, F> {
    fn over(&self) -> bool {
        self.t0.elapsed().as_secs_f64() > self.budget_s
    }

    fn minimum(&self) -> f64 {
        f64::from_bits(self.minimum.load(Ordering::Relaxed))
    }

    /// Prove the running minimum for every live cube under node `id` (or lower it).
    fn cover(&self, id: u32) {
        if self.unchecked.load(Ordering::Relaxed) {
            return;
        }
        if self.over() {
            self.unchecked.store(true, Ordering::Relaxed);
            return;
        }
        let top = self.minimum();
        if top <= 0.0 {
            return;
        }
        let children = self.tree.children(id);
        match children.len() {
            0 => self.bisect(id, top),
            // One child: its own test covers the same live cubes, more tightly.
            1 => self.cover(children[0]),
            _ => {
                let (c, h) = self.tree.cube(id);
                if !(self.prunes)(c, h, top) {
                    children.par_iter().for_each(|&k| self.cover(k));
                }
            }
        }
    }

    /// A live cube: pruned at the running minimum, or its own level bisected in (0, minimum), which lowers it.
    fn bisect(&self, id: u32, top: f64) {
        let (c, h) = self.tree.cube(id);
        if (self.prunes)(c, h, top) {
            return;
        }
        let (mut lo, mut top) = (0.0, top);
        for _ in 0..40 {
            if self.over() || top - lo <= 1e-3 * top {
                break;
            }
            // Another cube lowered the minimum to or below this one's proven level: it cannot lower it further.
            if self.minimum() <= lo {
                return;
            }
            let mid = 0.5 * (lo + top);
            if (self.prunes)(c, h, mid) {
                lo = mid;
            } else {
                top = mid;
            }
        }
        self.minimum.fetch_min(lo.max(0.0).to_bits(), Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bnb::queue::CubeQueue;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Live cubes of a real queue: the whole ball split `depth` times, with a random part kept at each depth.
    fn live_cubes(depth: usize, keep: f64, seed: &mut u64) -> (Vec<(V3, f64)>, f64) {
        let mut q = CubeQueue::new(4, 1e-9);
        for d in 0..depth {
            let b = q.next_batch(usize::MAX, usize::MAX).unwrap();
            assert_eq!(b.depth, d);
            let kept: Vec<V3> = b.cubes.into_iter().filter(|_| lcg(seed) < keep).collect();
            q.subdivide(d, &kept);
        }
        (q.live_cubes(), q.half0)
    }

    /// Each live cube's rotations cost a known m_i, and a cube is pruned at level L exactly when all the live cubes
    /// it meets have m_i > L (an exact test, so ancestors prune what they cover): the pass must return the smallest
    /// m_i to within its tolerance, and never more.
    #[test]
    fn bounding_pass_is_the_smallest_live_bound_and_never_above_it() {
        let mut seed = 12345u64;
        for (depth, keep) in [(0, 1.0), (1, 0.5), (3, 0.3), (4, 0.25)] {
            let (cubes, half0) = live_cubes(depth, keep, &mut seed);
            assert!(!cubes.is_empty());
            let bound: Vec<f64> = cubes.iter().map(|_| 1e-3 + lcg(&mut seed)).collect();
            let smallest = bound.iter().cloned().fold(f64::INFINITY, f64::min);
            // Cube k meets live cube i when their boxes overlap (the lattice's cubes are nested or disjoint).
            let prunes = |c: V3, h: f64, level: f64| {
                cubes
                    .iter()
                    .zip(&bound)
                    .filter(|((ci, hi), _)| (0..3).all(|a| (c[a] - ci[a]).abs() < h + hi - 1e-12))
                    .all(|(_, &m)| level < m)
            };
            for hi in [0.5 * smallest, 2.0, 0.0] {
                let lb = bounding_pass(&cubes, half0, hi, 60.0, prunes);
                let want = smallest.min(hi);
                assert!(
                    lb <= want,
                    "depth {depth} hi {hi}: {lb} above the smallest bound {want}"
                );
                assert!(
                    lb >= want * (1.0 - 2e-3),
                    "depth {depth} hi {hi}: {lb} too far below {want}"
                );
            }
        }
    }

    /// The ancestor tree's nodes contain their children, every live cube is under one root, and the roots are at
    /// depth 0.
    #[test]
    fn ancestors_contain_their_children() {
        let mut seed = 7u64;
        let (cubes, half0) = live_cubes(4, 0.4, &mut seed);
        let tree = ancestor_tree(&cubes, half0);
        let mut reached = vec![0u32; cubes.len()];
        let mut stack: Vec<u32> = tree.roots.clone();
        while let Some(id) = stack.pop() {
            let (c, h) = tree.cube(id);
            if (id as usize) < cubes.len() {
                reached[id as usize] += 1;
            }
            for &k in tree.children(id) {
                let (ck, hk) = tree.cube(k);
                assert!((hk * 2.0 - h).abs() < 1e-12);
                assert!((0..3).all(|a| (ck[a] - c[a]).abs() <= h - hk + 1e-12));
                stack.push(k);
            }
        }
        assert!(reached.iter().all(|&r| r == 1));
        assert!(tree.roots.iter().all(|&r| (tree.cube(r).1 - half0).abs() < 1e-12));
    }

    /// A cube off the queue's lattice is covered by its own test, never by an ancestor that does not contain it.
    #[test]
    fn a_cube_off_the_lattice_is_its_own_root() {
        let mut seed = 5u64;
        let (mut cubes, half0) = live_cubes(2, 1.0, &mut seed);
        let (c, h) = cubes[0];
        cubes.push(([c[0] + 0.3 * h, c[1], c[2]], h));
        let odd = cubes.len() - 1;
        let tree = ancestor_tree(&cubes, half0);
        assert!(tree.roots.contains(&(odd as u32)));
        assert!(tree.ancestors.iter().all(|a| {
            let ch = &tree.children[a.first..a.first + a.count];
            !ch.contains(&(odd as u32))
        }));
        // The cubes that meet the odd one are low; the pass still finds their level.
        let prunes = |c: V3, h: f64, level: f64| {
            let (co, ho) = cubes[odd];
            let meets = (0..3).all(|a| (c[a] - co[a]).abs() < h + ho - 1e-12);
            level < if meets { 0.01 } else { 1.0 }
        };
        let lb = bounding_pass(&cubes, half0, 2.0, 60.0, prunes);
        assert!((0.01 * (1.0 - 2e-3)..=0.01).contains(&lb), "{lb}");
    }

    /// No time: nothing is proven for the cubes, so nothing is claimed.
    #[test]
    fn bounding_pass_without_time_claims_nothing() {
        let mut seed = 3u64;
        let (cubes, half0) = live_cubes(2, 1.0, &mut seed);
        let slow = |_c: V3, _h: f64, level: f64| {
            std::thread::sleep(std::time::Duration::from_micros(200));
            level < 1.0
        };
        assert_eq!(bounding_pass(&cubes, half0, 2.0, 0.0, slow), 0.0);
    }
}
