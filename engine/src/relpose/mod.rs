//! Relative pose (two calibrated views, Hartley & Kahl §4): the L∞-optimal rotation and unit translation of
//! camera 2, certified by a branch-and-bound over rotations whose per-cube test is an exact 2-variable LP for
//! the epipole (docs/method.md §2–§8).
//!
//! - `settings`: `RelativePoseSettings`, every setting of a certificate as the user sees it (defaults, checks);
//!   `search`: the search's options, results, the constraint order; `certify`: the whole certification (initial
//!   estimate, then the search), entered by `certify_relative_pose` with the settings.
//! - `staged`: the staged search on the shared loop (consistency at τ → certified region at k·UB → the gap);
//!   `staged_cube`: its per-cube tests.
//! - `cube_test`: the zeroth-order cube test (the epipole LP over lens cuts) and the problem data `Data`.
//! - `coupled`: the coupled first-order cube test (§3.4), `box_lp` its LP over a box. `lens`, `lp2d`: the geometric
//!   and LP primitives.
//! - `fixed_rotation`: the optimum over translations at one rotation (exact errors, bisection).
//! - `initial`: the first upper bound. `region`, `region_cubes`, `region_stage`: the certified pose region (§8): its
//!   bounds and witnesses, its cube bookkeeping, its stage of the search; `extent_stage`: the region's extents
//!   bounded to a tolerance of the poses achieved in it (§8.6).
//!
//! Visibility: the modules the binding and the examples use are `pub`; the search's own machinery (`staged`,
//! `staged_cube`, `region_stage`, `region_cubes`, `initial`, `box_lp`, `depth_usage`) is `pub(crate)`.

pub(crate) mod box_lp;
pub mod certify;
pub mod coupled;
pub mod cube_test;
pub(crate) mod depth_usage;
pub mod extent_stage;
pub mod fixed_rotation;
pub(crate) mod initial;
pub mod lens;
pub mod lp2d;
pub mod outliers;
pub mod region;
pub(crate) mod region_cubes;
pub(crate) mod region_stage;
pub mod search;
pub mod settings;
pub(crate) mod staged;
pub(crate) mod staged_cube;
