//! certinit engine: certified L∞ relative pose by branch-and-bound over rotations (Hartley & Kahl), with
//! an exact 2-variable LP per cube. Python-free; the PyO3 binding lives in `python.rs` behind the
//! `python` feature.

pub mod bounds;
pub mod camera_pose;
pub mod coupled;
pub mod cubes;
pub mod feasibility;
pub mod fixed;
pub mod geometry;
pub mod initial;
pub mod lens;
pub mod lp2d;
pub mod region;
pub mod region_stage;
pub mod search;
pub mod socp;

#[cfg(feature = "python")]
mod python;
