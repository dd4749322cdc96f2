//! certinit engine: certified L∞ two-view geometry by branch-and-bound over rotations (Hartley & Kahl,
//! "Global optimization through rotation space search", IJCV 2009; docs/method.md proves every bound used).
//!
//! Two problems share one rotation-space machinery:
//! - [`relpose`]: relative pose of two calibrated views from bearing correspondences. For every cube of
//!   angle-axis rotations an exact 2-variable LP decides whether some epipole fits every correspondence within
//!   the level ε once each rotated bearing may move by the cube's rotation bound; infeasible ⇒ no rotation of
//!   the cube reaches ε (a proven prune). Result: the best pose (upper bound = its exactly recomputed error), a
//!   certified lower bound, the certified pose region, a status.
//! - [`abspose`]: camera pose from 2-D/3-D correspondences, the same search with an SOCP per cube.
//! - [`bnb`]: what both use: the cube queue, the rotation-distance bound, the bounding pass, [`bnb::Status`].
//! - [`geometry`]: small fixed-size vector algebra, Rodrigues, quaternions.
//!
//! Frames: v' ∝ R(X − c) for camera 2 with rotation R and centre c (camera-1 frame); the translation of
//! `cam2_from_cam1` is t = −R c. Angles are radians throughout. Python-free: the PyO3 binding lives in
//! `python.rs` behind the `python` feature, so `cargo test` runs without Python.

// Comparisons are written `!(x < y)` on purpose: a NaN makes them true, so a NaN keeps a cube alive and never
// prunes (docs/method.md: an undecided numerical case keeps the cube).
#![allow(clippy::neg_cmp_op_on_partial_ord)]
#![warn(missing_docs)]
// The maths indexes several arrays by one index (bearings, cuts, rows of a 3×3): ranges read as the formulas do.
#![allow(clippy::needless_range_loop)]
// Hot-path values (charts, lenses) are built once per cube on the stack; boxing the large variant would allocate
// in every cube test.
#![allow(clippy::large_enum_variant)]

pub mod abspose;
pub mod bnb;
pub mod geometry;
pub mod relpose;

#[cfg(feature = "python")]
mod python;
