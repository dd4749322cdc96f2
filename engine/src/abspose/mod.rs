//! Absolute (camera) pose from known 3-D points (Hartley & Kahl §5): the L∞-optimal rotation and centre,
//! certified by a branch-and-bound over rotations whose per-cube test is an angle-cone SOCP (clarabel) whose
//! infeasibility certificates are checked by our own code (docs/method.md §9).

pub mod search;
pub mod socp;
