//! The relative-pose search's vocabulary: its options, its result, the constraint order, the stages and the test
//! configurations (`relpose::certify` runs it: the initial estimate, then the staged search of `relpose::staged` on
//! the shared loop `bnb::search`; docs/method.md §5, §7).
//!
//! Cubes are processed in batches; within a batch every cube is tested in parallel at the same level and the
//! upper bound only changes between batches, so the result does not depend on the number of threads.
//! Order: breadth-first by depth ("phases"), switching to deepest-first while the number of live cubes is above
//! `max_alive` (bounded memory for weakly constrained data).

use crate::bnb::{cmp_f64, SearchSummary};
pub use crate::bnb::{PhaseStats, Status};
use crate::geometry::*;
use crate::relpose::coupled::probe::smallest_cap_centre;
use crate::relpose::coupled::{CoupledCounters, CoupledProbe, Polarisation};
use crate::relpose::cube_test::{Cuts, Data, TestConfig};
use crate::relpose::extent_stage::ExtentResult;
use crate::relpose::region::{Extents, Witness};

/// Rounds of lazy exact-hull cuts for the cubes the LP and the coupled test both keep.
pub(crate) const LAZY_ROUNDS: u32 = 4;

/// The engine's options of one relative-pose search, in radians and seconds (what `RelativePoseSettings`, the
/// settings as the user sees them, turns into; the benchmarks' ablation switches are here too).
#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// Stop when UB − LB ≤ max(gap_abs, gap_rel·UB) (radians / fraction).
    pub gap_rel: f64,
    /// The absolute gap (radians).
    pub gap_abs: f64,
    /// Wall-clock limit of the whole certificate (seconds).
    pub time_limit_s: f64,
    /// Budget of cube tests in the search proper.
    pub max_cubes: u64,
    /// Above this many live cubes the search goes deepest-first.
    pub max_alive: usize,
    /// Cubes per batch (a batch is tested at one level; results do not depend on it).
    pub batch_size: usize,
    /// Paper's algorithm: √3σ bound, first correspondence as pivot, natural order, lune cuts, no lazy cuts.
    pub paper: bool,
    /// Cubes with half-side below this are not split further (reported as unresolved).
    pub min_half_side: f64,
    /// Number of initial cubes per axis over [−π, π]³.
    pub initial_divisions: usize,
    /// Deterministic seed of the fixed random part of the constraint order.
    pub seed: u64,
    /// Ablation switches of default mode (each measured in benchmarks/ablation.py); ignored in paper mode.
    pub point_dependent: bool,
    /// The directional rotation margin on the bitangent cuts (docs/method.md §5.3).
    pub directional: bool,
    /// The paper's strip test as an early exit.
    pub strip_test: bool,
    /// Correspondences used per cube (a prefix of the error-sorted order).
    pub max_constraints: usize,
    /// Pivot: the best-separated of the first `pivot_scan` constraining correspondences (1 = the first).
    pub pivot_scan: usize,
    /// The directional margin tightens the cuts of the first `directional_prefix` correspondences of the order.
    pub directional_prefix: usize,
    /// The coupled test tries the LP of the first `coupled_prefix` correspondences of the order first (0 = off).
    pub coupled_prefix: usize,
    /// Rounds of the coupled test's box shrinking (docs/method.md §3.4, "A smaller box"; 0 = off).
    pub coupled_shrink: usize,
    /// At coupled depths, the zeroth-order LP and the coupled test first run on the first `coupled_early`
    /// correspondences of the order (0 = off).
    pub coupled_early: usize,
    /// Levels (radians) from which the raised coupled limit √(c·level) is capped at 0.05, and its cap below.
    pub coupled_raise_min_level: f64,
    /// The cap (radians) of the raised coupled limit at levels from `coupled_raise_min_level`.
    pub coupled_half_cap: f64,
    /// Cubes the LP keeps get the coupled first-order test (docs/method.md §3.4) when their half-side is at most
    /// `coupled_max_half` (0 = never).
    pub coupled_max_half: f64,
    /// c: the coupled test also runs on kept cubes of half-side ≤ √(c·level) (capped; 0 = only `coupled_max_half`).
    pub coupled_level_scale: f64,
    /// Above the coupled depths, cubes the LP keeps of half-side ≤ `prefix_coupled_max_half` get the coupled test
    /// of the first `prefix_coupled_n` correspondences of the order alone (docs/method.md §3.4, "The prefix's
    /// coupled test above the coupled depths"; 0 = off, the default).
    pub prefix_coupled_max_half: f64,
    /// The prefix's length for that test.
    pub prefix_coupled_n: usize,
    /// τ (radians): decide first whether any pose fits every correspondence within τ; a search that prunes
    /// every cube at level τ ends with `Status::Inconsistent` (LB ≥ τ). None: no such decision.
    pub consistency_level: Option<f64>,
    /// k: the certified pose region is computed at level L = k·UB (docs/method.md §8); values below 1 turn the
    /// region stage off.
    pub region_factor: f64,
    /// Region thresholds (radians): a pose of cost ≤ L farther than these from the returned pose is a witness
    /// of ambiguity; a region within both is pinned down.
    pub max_rotation_extent: f64,
    /// The baseline-direction threshold (radians).
    pub max_translation_extent: f64,
    /// End with `Status::Ambiguous` as soon as a witness is found, the gap not closed (else optimise to the gap
    /// and end AMBIGUOUS with the closed gap).
    pub stop_if_ambiguous: bool,
    /// End as soon as the region is decided (`Status::Optimal`, or `Status::Ambiguous` with a witness), with no
    /// bounding pass: the second region stage of `relpose::certify` around the final pose (docs/method.md §8.4).
    pub stop_after_region: bool,
    /// UNSOUND diagnostic probes of the coupled test (`relpose::coupled::probe`; docs/benchmarks.md, "Unsound
    /// probes: which coarse term binds"). With any of them on, the search's bounds and statuses are not
    /// certificates. Off by default; only benchmarks set them (never the CLI or the public API).
    /// κ_i = κ·sin θ_i (θ_i: the bearing's angle to the centre of the smallest cap of the second-image bearings).
    pub probe_kappa_sin_theta: bool,
    /// η = 0 in every coupled row.
    pub probe_eta_zero: bool,
    /// The curvature term λ_m|g|L_m of the families' check V2 = 0.
    pub probe_curvature_zero: bool,
    /// Not a probe (every choice is sound): how the coupled test bounds V2's curvature term (docs/method.md §3.4,
    /// "The polarised curvature"): λ_m|g|L_m alone (`Off`), or its min with the polarisation bound at β = 1
    /// (`Plain`) or at the best β > 0 (`Scaled`, the default: measured in paired builds on the 113 real pairs and
    /// the hard families, docs/benchmarks.md, "The polarised curvature in paired builds").
    pub curvature_polarisation: Polarisation,
    /// After the search, bound the region's extents to within the tolerance of poses achieved in it (the extent
    /// stage, docs/method.md §8.6, `relpose::extent_stage`): 10 % or 0.25° (rotation) / 1° (baseline direction).
    pub bound_extents: bool,
    /// The extent stage's caps (radians): once a pose this far from the returned one is achieved in rotation
    /// (baseline direction), that extent is reported as "at least the cap" and refined no further.
    pub rotation_extent_cap: f64,
    /// The baseline direction's cap (radians).
    pub translation_extent_cap: f64,
    /// The extent stage's own wall-clock budget (seconds), within what is left of `time_limit_s`.
    pub extent_time_limit_s: f64,
    /// The extent stage's cube budget, within what is left of `max_cubes`. Unlike the time budget it ends the stage
    /// at the same batch on every machine and thread count, so the extents it leaves are reproducible.
    pub extent_max_cubes: u64,
    /// In the extent stage, cubes the LP keeps get the coupled test up to at least this half-side (0 = the
    /// search's limits). Efficiency only (the test is sound at any size): there a kept cube costs its translation
    /// tightening and its probes, and at L = 1.5·UB the coupled test prunes most of the LP's kept cubes at π/64
    /// and π/32 (docs/benchmarks.md, "The extent stage").
    pub extent_coupled_max_half: f64,
}

impl SearchOptions {
    /// The coupled test's probes for `data` (all off unless a probe switch is set).
    pub fn coupled_probe(&self, data: &Data) -> CoupledProbe {
        CoupledProbe {
            kappa_centre: self.probe_kappa_sin_theta.then(|| smallest_cap_centre(&data.vp)),
            eta_zero: self.probe_eta_zero,
            curvature_zero: self.probe_curvature_zero,
            curvature_polarised: self.curvature_polarisation,
        }
    }
}

impl Default for SearchOptions {
    fn default() -> Self {
        SearchOptions {
            gap_rel: 0.01,
            gap_abs: 0.0,
            time_limit_s: 60.0,
            max_cubes: crate::bnb::UNLIMITED,
            max_alive: 4_000_000,
            batch_size: 16384,
            paper: false,
            min_half_side: 1e-11,
            initial_divisions: 4,
            seed: 0x5eed,
            point_dependent: true,
            directional: true,
            strip_test: false,
            max_constraints: 64,
            pivot_scan: 1,
            directional_prefix: 8,
            coupled_prefix: 8,
            coupled_shrink: 2,
            coupled_early: 24,
            coupled_raise_min_level: LARGE_ERROR_LEVEL,
            coupled_half_cap: COUPLED_HALF_CAP,
            coupled_max_half: 1e-2,
            coupled_level_scale: 1.0 / 0.75,
            prefix_coupled_max_half: PREFIX_COUPLED_MAX_HALF,
            prefix_coupled_n: 8,
            consistency_level: None,
            region_factor: 0.0,
            max_rotation_extent: 2f64.to_radians(),
            max_translation_extent: 10f64.to_radians(),
            stop_if_ambiguous: false,
            stop_after_region: false,
            probe_kappa_sin_theta: false,
            probe_eta_zero: false,
            probe_curvature_zero: false,
            curvature_polarisation: Polarisation::Scaled,
            bound_extents: false,
            rotation_extent_cap: 30f64.to_radians(),
            translation_extent_cap: 90f64.to_radians(),
            extent_time_limit_s: f64::INFINITY,
            extent_max_cubes: u64::MAX,
            extent_coupled_max_half: EXTENT_COUPLED_MAX_HALF,
        }
    }
}

/// Largest half-side of the cubes the LP keeps that get the coupled first-order test. Its validity terms are of
/// second order in the cube's radius (≈ 1.5·half², docs/method.md §3.4), so it can only prune where that is below
/// the level: the configured limit, raised to √(c·level), capped. Efficiency only: the test is sound at any size.
/// At large levels (≥ 1e-2 rad) the zeroth-order test's slack of order ε is far above the gap and the coupled
/// test is what prunes (10 %-outlier pairs: 1.4–2× fewer cubes): cap 0.05. Below, cap 0.035 — in practice the
/// depth of half-side π/128 ≈ 0.0245 at levels ≥ 4.5e-4 rad — where the staged search's own check
/// (`DepthUsage` in relpose/staged.rs) switches it off at a depth where it prunes too little. Measured (process time, one thread,
/// the 113 real pairs of ../shared/data and benchmarks/hard_geometry.py's families): sacre_coeur 39.5 → ~30 s,
/// half the cubes; without the check well-posed synthetic pairs were up to 11 % slower. Measured and dropped
/// before the prefix and the check: raising it in every search with ≥ 50 000 live cubes (sacre_coeur 22.5 s →
/// 30 s wall), and the 0.05 cap at all levels (sacre_coeur 46.6 s process time against 31.5 s with 0.035).
const COUPLED_HALF_CAP: f64 = 0.035;
/// Levels (radians; 8 px at f = 800 px) of the errors of outliers and mismatches, which well-posed pairs do not
/// reach in the gap stage: from here the coupled cap is `COUPLED_HALF_CAP_LARGE_LEVELS`, and above `RETEST_MAX_N`
/// the gap stage retests far cubes (relpose/depth_usage.rs).
pub(crate) const LARGE_ERROR_LEVEL: f64 = 1e-2;
const COUPLED_HALF_CAP_LARGE_LEVELS: f64 = 0.05;

/// Default of `SearchOptions::extent_coupled_max_half`: down from the depth π/32 ≈ 0.098 (bundler_et's slowest pairs:
/// 0.50× the stage's cubes, 0.84× CPU; 0.06: 0.72×, 0.91×; 0.25: 0.47×, 0.96×; docs/benchmarks.md, "The extent stage").
const EXTENT_COUPLED_MAX_HALF: f64 = 0.12;

/// Default of `SearchOptions::prefix_coupled_max_half`: off. At 0.06 (the depth π/64 ≈ 0.049, where the LP keeps ~11 %
/// of a narrow-field pair's cubes) it prunes 54–66 % of the cubes the LP keeps there and cubes fall by 23 % on the
/// real projects and the hard families, statuses identical, but CPU is a wash (real 0.98–1.05×, hard families
/// 0.86–1.15× per family, 1.025× in all): at ~8–10 µs a test it spares children the LP would mostly have pruned in
/// ~3 µs each (docs/benchmarks.md, "The prefix's coupled test at π/64"). The switch to turn on once the coupled
/// test costs less.
const PREFIX_COUPLED_MAX_HALF: f64 = 0.0;

pub(crate) fn coupled_half_limit(opts: &SearchOptions, level: f64) -> f64 {
    if opts.paper || opts.coupled_max_half <= 0.0 {
        return 0.0;
    }
    if opts.coupled_level_scale <= 0.0 || !(level > 0.0) {
        return opts.coupled_max_half;
    }
    let cap = if level >= opts.coupled_raise_min_level {
        COUPLED_HALF_CAP_LARGE_LEVELS
    } else {
        opts.coupled_half_cap
    };
    opts.coupled_max_half
        .max((opts.coupled_level_scale * level).sqrt().min(cap))
}

/// The certified pose region of a search (docs/method.md §8).
#[derive(Clone, Copy, Debug)]
pub struct RegionResult {
    /// L (radians): every pose of L∞ error ≤ L has a rotation within `extents.rotation` of the returned pose's
    /// and a centre direction within `extents.translation` of its.
    pub level: f64,
    /// The proven extents (radians) around the returned pose.
    pub extents: Extents,
    /// Both extents within their thresholds (decided by the search, before any gap closing).
    pub pinned: bool,
    /// A pose of cost ≤ `level` beyond a threshold (the pair is then AMBIGUOUS), its cost exactly recomputed.
    pub witness: Option<Witness>,
    /// The extent stage's result at `level` around the returned pose (`SearchOptions::bound_extents`), when it ran;
    /// `extents` is then the smaller of its proven bounds and the search's.
    pub extent: Option<ExtentResult>,
}

/// What a relative-pose certification returns.
#[derive(Clone, Debug)]
pub struct SearchResult {
    /// Camera-2 rotation R (v' ∝ R(X − t)) of the best pose found.
    pub r: M3,
    /// The unit centre t of camera 2 (camera-1 frame) of the best pose found.
    pub t: V3,
    /// Bounds (of the cost of (r, t)), status, errors and work: as for the camera pose.
    pub summary: SearchSummary,
    /// 1-D solves of the exact lens computations, summed (the work unit).
    pub one_d_solves: u64,
    /// The coupled first-order test's work and its rare fallbacks, summed over the search.
    pub coupled: CoupledCounters,
    /// The same per depth of the cubes tested (index = depth; `coupled` is their sum).
    pub coupled_by_depth: Vec<CoupledCounters>,
    /// The region (None when the region stage was off or the pair was proven inconsistent).
    pub region: Option<RegionResult>,
    /// UB − LB met the gap tolerance: always for OPTIMAL; for AMBIGUOUS, unless the search stopped at its witness
    /// (`stop_if_ambiguous`); never at a limit or for INCONSISTENT.
    pub gap_reached: bool,
}

/// The cube-test configuration of the default options (or of the paper's algorithm).
pub fn test_config(paper: bool) -> TestConfig {
    test_config_for(&SearchOptions {
        paper,
        ..Default::default()
    })
}

/// The cube-test configuration the search runs with under `opts`.
pub fn test_config_for(opts: &SearchOptions) -> TestConfig {
    if opts.paper {
        TestConfig {
            cuts: Cuts::Lune,
            lazy_rounds: 0,
            strip_test: true,
            smart_pivot: false,
            max_constraints: usize::MAX,
            directional: false,
            tips: false,
            pivot_scan: 1,
            directional_prefix: 0,
            coupled_prefix: 0,
            coupled_shrink: 0,
            keep_lenses: false,
            resume: false,
        }
    } else {
        TestConfig {
            cuts: Cuts::Hull,
            // Lazy exact cuts pruned almost nothing in the search (measured) and cost a full pass per survivor.
            lazy_rounds: 0,
            // Measured: the strip test prunes nothing the incremental LP would not (same cube counts), at ~5–25 %
            // of the time; off by default in default mode, kept in paper mode.
            strip_test: opts.strip_test,
            smart_pivot: opts.pivot_scan > 1,
            pivot_scan: opts.pivot_scan.max(1),
            // Measured (benchmarks/ablation.py): tightening only the first 8 correspondences of the order keeps
            // most of the cube reduction at a fraction of its cost.
            directional_prefix: opts.directional_prefix,
            coupled_prefix: opts.coupled_prefix,
            coupled_shrink: opts.coupled_shrink,
            keep_lenses: false,
            resume: false,
            // Only the hardest correspondences (error-sorted order, plus the ones that pruned most recently) are
            // used per cube: a subset of the constraints is still a valid relaxation (docs/method.md §4).
            max_constraints: opts.max_constraints.max(1),
            directional: opts.directional,
            tips: true,
        }
    }
}

/// Fixed pseudo-random permutation (splitmix64-driven Fisher–Yates), deterministic in `seed`.
fn permutation(n: usize, seed: u64) -> Vec<u32> {
    let mut p: Vec<u32> = (0..n as u32).collect();
    let mut s = seed;
    for i in (1..n).rev() {
        s = s.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        let j = (z % (i as u64 + 1)) as usize;
        p.swap(i, j);
    }
    p
}

/// Constraint order: the correspondences that pruned most cubes so far first, the rest in a fixed random order.
pub(crate) struct Ordering {
    base: Vec<u32>,
    pub(crate) kills: Vec<u64>,
    pub(crate) order: Vec<u32>,
    hot: usize,
}
impl Ordering {
    /// `errors`: per-correspondence errors at the initial pose; the hardest correspondences come first (they
    /// are the likeliest to prune), ties and the rest in a fixed random order.
    pub(crate) fn new(n: usize, seed: u64, paper: bool, errors: Option<&[f64]>) -> Self {
        let mut base: Vec<u32> = if paper {
            (0..n as u32).collect()
        } else {
            permutation(n, seed)
        };
        if let (false, Some(e)) = (paper, errors) {
            base.sort_by(|&a, &b| cmp_f64(e[b as usize], e[a as usize]));
        }
        Ordering {
            order: base.clone(),
            base,
            kills: vec![0; n],
            hot: if paper { 0 } else { 24 },
        }
    }
    pub(crate) fn update(&mut self, killers: &[u32]) {
        if self.hot == 0 || killers.is_empty() {
            return;
        }
        for k in self.kills.iter_mut() {
            *k -= *k >> 2; // decay: recent batches matter most
        }
        for &k in killers {
            self.kills[k as usize] += 4;
        }
        let mut top: Vec<u32> = (0..self.kills.len() as u32)
            .filter(|&i| self.kills[i as usize] > 0)
            .collect();
        top.sort_by(|&a, &b| self.kills[b as usize].cmp(&self.kills[a as usize]).then(a.cmp(&b)));
        top.truncate(self.hot);
        let mut is_top = vec![false; self.kills.len()];
        for &i in &top {
            is_top[i as usize] = true;
        }
        self.order.clear();
        self.order.extend_from_slice(&top);
        self.order
            .extend(self.base.iter().copied().filter(|&i| !is_top[i as usize]));
    }
}

/// The stages of the search (docs/method.md §7).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Stage {
    Consistency,
    Region,
    Optimise,
}
