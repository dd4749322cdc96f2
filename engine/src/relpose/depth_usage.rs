//! The staged search's per-depth record of what its optional tests earned (relpose/staged.rs): the coupled
//! test above its base size, the coupled test's box shrinking, the gap stage's violated-first retest and the
//! coarse depths' tests at all. Each switch is efficiency only: a cube kept untested or tested less stays alive.

use crate::relpose::search::Stage;
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};

/// Runs of one optional test and those that pruned: per depth in the current stage, and the batch under test
/// (atomics: cubes are tested in parallel; added to its depth after the batch).
#[derive(Default)]
pub(crate) struct Tally {
    per_depth: Vec<(u64, u64)>,
    tests: AtomicU64,
    pruned: AtomicU64,
}

impl Tally {
    /// Count `tests` runs of the batch under test, `pruned` of them pruning.
    pub(crate) fn record(&self, tests: u64, pruned: u64) {
        if tests > 0 {
            self.tests.fetch_add(tests, AtomicOrdering::Relaxed);
        }
        if pruned > 0 {
            self.pruned.fetch_add(pruned, AtomicOrdering::Relaxed);
        }
    }
    fn take_batch(&mut self, depth: usize) {
        let batch = (
            self.tests.swap(0, AtomicOrdering::Relaxed),
            self.pruned.swap(0, AtomicOrdering::Relaxed),
        );
        add_at(&mut self.per_depth, depth, batch);
    }
    fn at(&self, depth: usize) -> (u64, u64) {
        self.per_depth.get(depth).copied().unwrap_or((0, 0))
    }
    fn total(&self) -> (u64, u64) {
        self.per_depth.iter().fold((0, 0), |(t, p), &(a, b)| (t + a, p + b))
    }
}

/// Too few runs to tell, or enough of them pruned.
fn pays((tests, pruned): (u64, u64), trial: u64, min_rate: f64) -> bool {
    tests < trial || pruned as f64 >= min_rate * tests as f64
}

/// The per-depth record: the optional tests' tallies in the current stage, and cubes tested and pruned by any
/// test in the search.
#[derive(Default)]
pub(crate) struct DepthUsage {
    stage: Option<Stage>,
    cubes_per_depth: Vec<(u64, u64)>,
    /// Coupled tests (counted once per cube), and those that pruned.
    pub(crate) coupled: Tally,
    /// The prefix's coupled tests above the coupled depths, and those that pruned.
    pub(crate) prefix_coupled: Tally,
    /// Coupled tests that shrank their box, and those of them that then pruned.
    pub(crate) shrink: Tally,
    /// Violated-first retests of kept cubes, and those that pruned.
    pub(crate) retest: Tally,
}

/// A coarse depth (half-side ≥ this, radians) whose first `SPLIT_TRIAL` cubes in the search had fewer than one in
/// `SPLIT_RATE` pruned is split without testing the rest of its cubes (sound: untested cubes stay alive). Measured on
/// the real projects: at half-sides π/32 and coarser the relaxation holds every rotation (the epipole can take up
/// what a rotation error of ≥ 5° does to a narrow field), 19 544 cubes kept at π/32 in every slow pair, each having
/// run all 64 constraints.
pub(crate) const SPLIT_MIN_HALF: f64 = 0.05;
pub(crate) const SPLIT_TRIAL: u64 = 2048;
pub(crate) const SPLIT_RATE: u64 = 200;

/// Coupled tests at a depth above the base limit before its prune rate decides, and the rate it must reach
/// (measured on the real projects: at ~45 µs a test against ~5 µs per LP test of each of 8 children, it pays
/// where it prunes most of the cubes it is run on).
const COUPLED_TRIAL: u64 = 512;
const COUPLED_MIN_RATE: f64 = 0.6;

/// The prefix's coupled tests above the coupled depths (relpose/staged_cube.rs) at a depth before their prune
/// rate decides, and the rate they must reach. A test costs ~8–10 µs; a prune saves the LP tests of eight children,
/// mostly the cheap ones (~3 µs: the children it spares are those the LP would have pruned early). Measured at π/64:
/// 54 % pruned on kermit's pairs, 66 % on sacre_coeur's, CPU a wash on both (the test is off by default).
const PREFIX_COUPLED_TRIAL: u64 = 512;
const PREFIX_COUPLED_MIN_RATE: f64 = 0.5;

/// Shrinking tests at a depth before their success decides, and the share of them that must then prune: a shrink
/// costs about two more solves of the coupled LP, a success saves the tests of eight children. A safety valve
/// (measured: 35–95 % of the shrinking tests prune on the hard families and sacre_coeur pairs, so it rarely acts).
const SHRINK_TRIAL: u64 = 256;
const SHRINK_MIN_RATE: f64 = 0.2;

/// The gap stage's violated-first retests (at a depth, else in the whole stage while the depth has had fewer)
/// before their success decides, and the share that must prune; and the largest N for which the gap stage retests.
/// A retest checks every correspondence at the cube's centre (O(N)) and solves one more LP; a prune saves the tests
/// of eight children and their descendants. Measured on benchmarks/hard_geometry.py (N = 200 and 1000, one thread):
/// with 10 % outliers the prefix sorted at the best pose misses the outliers that far cubes violate, 54–82 % of
/// the retests prune, and the N = 200 pair went from the 10 s limit to 0.2 s; on the well-posed families 12–16 %
/// prune, and the retest always on made N = 1000 pairs up to 1.7× slower. Above `RETEST_MAX_N` the per-depth switch
/// turns it off at depths where a pair with outliers still needs it, so there it runs at every depth, but only at
/// levels of at least `LARGE_ERROR_LEVEL` (relpose/search.rs: the errors of outliers and mismatches, where the
/// coupled test's larger cap starts too): measured (one thread, 10 %-outlier pairs, N = 1000, L∞ optima of
/// 170–255 px) seed 0 from the 20 s limit to 8.1 s, seed 1 6.1 → 5.9 s. Well-posed pairs never reach that level in
/// the gap stage: none of the 27 real pairs with N > 256 does under the API's defaults (their optima ≤ 9.2e-3 rad).
const RETEST_TRIAL: u64 = 64;
const RETEST_MIN_RATE: f64 = 0.4;
pub(crate) const RETEST_MAX_N: usize = 256;

impl DepthUsage {
    /// The record for a batch of `stage`: the optional tests' record is per stage (its levels differ by more than
    /// their margins); the coarse depths' is kept: a level change of a few pixels is nothing against their rotation
    /// radius (≥ 5°).
    pub(crate) fn enter(&mut self, stage: Stage) {
        if self.stage != Some(stage) {
            *self = DepthUsage {
                stage: Some(stage),
                cubes_per_depth: std::mem::take(&mut self.cubes_per_depth),
                ..DepthUsage::default()
            };
        }
    }
    /// Cubes tested at `depth` so far in the search.
    pub(crate) fn tried(&self, depth: usize) -> u64 {
        self.cubes_per_depth.get(depth).map_or(0, |c| c.0)
    }
    pub(crate) fn coupled_pays(&self, depth: usize) -> bool {
        pays(self.coupled.at(depth), COUPLED_TRIAL, COUPLED_MIN_RATE)
    }
    pub(crate) fn prefix_coupled_pays(&self, depth: usize) -> bool {
        pays(
            self.prefix_coupled.at(depth),
            PREFIX_COUPLED_TRIAL,
            PREFIX_COUPLED_MIN_RATE,
        )
    }
    pub(crate) fn retest_pays(&self, depth: usize) -> bool {
        let at_depth = self.retest.at(depth);
        let counts = if at_depth.0 >= RETEST_TRIAL {
            at_depth
        } else {
            self.retest.total()
        };
        pays(counts, RETEST_TRIAL, RETEST_MIN_RATE)
    }
    pub(crate) fn shrink_pays(&self, depth: usize) -> bool {
        pays(self.shrink.at(depth), SHRINK_TRIAL, SHRINK_MIN_RATE)
    }
    /// Nothing worth a test at this depth: enough cubes tested, (almost) none pruned.
    pub(crate) fn prunes_nothing(&self, depth: usize) -> bool {
        matches!(self.cubes_per_depth.get(depth), Some(&(t, p)) if t >= SPLIT_TRIAL && p * SPLIT_RATE < t)
    }
    /// Add the batch's counts to its depth.
    pub(crate) fn take_batch(&mut self, depth: usize, tested: usize, kept: usize) {
        let cubes = (tested as u64, tested.saturating_sub(kept) as u64);
        add_at(&mut self.cubes_per_depth, depth, cubes);
        for tally in [
            &mut self.coupled,
            &mut self.prefix_coupled,
            &mut self.shrink,
            &mut self.retest,
        ] {
            tally.take_batch(depth);
        }
    }
}

/// Add (tested, pruned) to the counts of `depth`, growing the list as needed.
fn add_at(counts: &mut Vec<(u64, u64)>, depth: usize, (tested, pruned): (u64, u64)) {
    if counts.len() <= depth {
        counts.resize(depth + 1, (0, 0));
    }
    counts[depth].0 += tested;
    counts[depth].1 += pruned;
}
