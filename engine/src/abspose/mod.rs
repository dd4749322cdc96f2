//! Absolute (camera) pose from known 3-D points (Hartley & Kahl §5): the L∞-optimal rotation and centre,
//! certified by a branch-and-bound over rotations whose per-cube test is an angle-cone SOCP (clarabel) whose
//! infeasibility certificates are checked by our own code (docs/method.md §9).
//!
//! Convention: a camera with rotation R (cam_from_world) and centre C (world coordinates) sees the world point X
//! along v ∝ R(X − C). The cost of (R, C) is max_i ∠(v_i, R(X_i − C)), radians; a point is in front iff its
//! angle is < π/2. The search variable is the angle-axis vector of R. For a fixed rotation the problem is the L∞
//! triangulation of the centre (an SOCP feasibility problem per level).
//!
//! Per-cube relaxations at level ε (every one a valid relaxation, proofs in docs/method.md §9):
//! - zeroth order (paper §4.2): ∠(R̄ᵀv_i, X_i − C) ≤ ε + ρ_i, ρ_i = √3σ (paper) or the point-dependent bound;
//! - first order (paper §5, default): unknowns C' and δr with |δr| ≤ r_D,
//!   ∠(R̄ᵀv_i, X_i + δr × X_i − C') ≤ ε + g(r_D), g(r) = asin√((sin r − r)² + (1 − cos r)²) ≤ r²/2.
//!
//! Pruning needs a Farkas certificate that our own code verified; clarabel's status alone never prunes.
//!
//! - `data`: the problem data `PoseData`, its normalisation, the exact errors and cost of a pose (§9.1).
//! - `settings`: `CameraPoseSettings`, every setting of a certificate as the user sees it (defaults, checks);
//!   `options`: the search's `PoseOptions`, `BoundOrder`, the first-order model's radius limit.
//! - `socp`: the angle-cone SOCP through clarabel and our own check of its infeasibility certificates (§9.3);
//!   `lazy`: the same SOCP grown lazily, most violated constraints first.
//! - `cube_test`: the relaxed test of one cube at one level (§9.2).
//! - `fixed_rotation`: the best centre for one rotation (bisection on the level).
//! - `refine`: the local L∞ refinement of a pose; `initial`: the direct linear estimate (a first guess).
//! - `search`: the result `PoseResult`, the problem on the shared loop `bnb::search`, the entry points
//!   `certify_camera_pose` (the settings) and `certify_pose` (the search's options).
//!
//! Visibility: `pub` is what the Python binding uses (re-exported below); everything else is `pub(crate)`.

pub mod cube_test;
pub mod data;
pub mod fixed_rotation;
pub(crate) mod initial;
pub(crate) mod lazy;
pub mod options;
pub(crate) mod refine;
pub mod search;
pub mod settings;
pub(crate) mod socp;

#[cfg(test)]
mod tests;

pub use cube_test::{cube_test, CubeOutcome};
pub use data::{exact_errors, normalise, PoseData};
pub use fixed_rotation::fixed_rotation_optimum;
pub use options::{BoundOrder, PoseOptions};
pub use search::{certify_camera_pose, certify_pose, PoseResult};
pub use settings::CameraPoseSettings;
