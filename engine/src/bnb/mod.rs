//! The rotation-space branch-and-bound machinery both problems share: the cube queue (angle-axis cubes in the
//! π-ball, split in eight), the rotation-distance bound of a cube, the time-boxed bounding pass that turns live
//! cubes into a lower bound, and the status and statistics a search reports.

pub mod bounding_pass;
pub mod queue;
pub mod rotation_bound;
pub mod search;
pub mod settings;
pub mod status;
pub mod summary;

pub use settings::SettingsError;
pub use status::{cmp_f64, max_error, nan_max, PhaseStats, Status};
pub use summary::SearchSummary;

/// No cube budget: the one "unlimited" of both searches (`None` from Python).
pub const UNLIMITED: u64 = u64::MAX;
