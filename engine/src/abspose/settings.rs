//! [`CameraPoseSettings`]: every setting of a camera-pose certificate, in the units and under the names the user sees
//! (as `relpose::settings::RelativePoseSettings`): its defaults ([`Default`]) and checks
//! ([`CameraPoseSettings::validate`]), written once. The Python class `certinit._core.CameraPoseSettings` wraps it and
//! `certinit.certify_camera_pose` reads its defaults from it; [`CameraPoseSettings::pose_options`] turns it into the
//! search's [`PoseOptions`].

use crate::abspose::options::{BoundOrder, PoseOptions};
use crate::bnb::settings::check_gaps_and_time;
pub use crate::bnb::SettingsError;
use crate::bnb::UNLIMITED;

/// Every setting of a camera-pose certificate ([`certify_camera_pose`](crate::abspose::search::certify_camera_pose)).
/// The fields are in the order of `certinit.certify_camera_pose`'s keywords and of a certificate's `settings` dict.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraPoseSettings {
    /// Relative gap (dimensionless): the search stops when UB − LB ≤ max(`gap_abs`, `gap_tol`·UB).
    pub gap_tol: f64,
    /// Absolute gap, radians (1e-9; the audit's images use 1e-6, the runner's `SearchSettings`).
    pub gap_abs: f64,
    /// Wall-clock limit of the search, seconds (the bounding pass gets max(0.1·time_limit_s, 0.5) s more).
    pub time_limit_s: f64,
    /// The cube test's relaxation: first order (default) or zeroth order (docs/method.md §9.2).
    pub bound: BoundOrder,
    /// Budget of cube tests (None: unlimited).
    pub max_cubes: Option<u64>,
}

impl Default for CameraPoseSettings {
    fn default() -> Self {
        CameraPoseSettings {
            gap_tol: 0.01,
            gap_abs: 1e-9,
            time_limit_s: 60.0,
            bound: BoundOrder::First,
            max_cubes: None,
        }
    }
}

impl CameraPoseSettings {
    /// Every setting in its range, the first one that is not named in the error (the bound's name is checked where
    /// it is read, [`BoundOrder::from_name`]).
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_gaps_and_time(self.gap_tol, self.gap_abs, self.time_limit_s)
    }

    /// The search's options for these settings (a None budget is unlimited; the rest at [`PoseOptions`]'s default).
    pub fn pose_options(&self) -> PoseOptions {
        PoseOptions {
            gap_rel: self.gap_tol,
            gap_abs: self.gap_abs,
            time_limit_s: self.time_limit_s,
            max_cubes: self.max_cubes.unwrap_or(UNLIMITED),
            bound: self.bound,
            ..PoseOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_the_checks_name_the_setting() {
        let s = CameraPoseSettings::default();
        assert_eq!(s.validate(), Ok(()));
        let o = s.pose_options();
        assert_eq!(
            (o.gap_rel, o.gap_abs, o.time_limit_s, o.max_cubes),
            (0.01, 1e-9, 60.0, UNLIMITED)
        );
        assert_eq!(o.bound, BoundOrder::First);
        let bad = CameraPoseSettings {
            time_limit_s: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().0.starts_with("time_limit_s"));
        assert_eq!(BoundOrder::from_name("zeroth"), Ok(BoundOrder::Zeroth));
        assert!(BoundOrder::from_name("second")
            .unwrap_err()
            .0
            .starts_with("bound must be"));
    }
}
