//! [`RelativePoseSettings`]: every setting of a relative-pose certificate, in the units and under the names the
//! user sees (as Clarabel's `DefaultSettings`): its defaults ([`Default`]) and its checks
//! ([`RelativePoseSettings::validate`]) are written here once. The Python class `certinit._core.RelativePoseSettings`
//! wraps it, and `certinit.certify_relative_pose`, the runner's `CertifySettings` and the CLI read their defaults
//! from it. [`RelativePoseSettings::search_options`] turns it into the search's [`SearchOptions`] (degrees to
//! radians, the budgets' "unlimited"): the one place where that happens.
//!
//! Angles: radians where a name ends in `_rad`, degrees where it ends in `_deg`; times in seconds. Pixels never
//! reach the engine: the caller that knows the focal length converts τ (`max_error_rad`) once.

use crate::bnb::settings::{check, check_gaps_and_time};
pub use crate::bnb::SettingsError;
use crate::bnb::UNLIMITED;
use crate::relpose::outliers::OutlierOptions;
use crate::relpose::search::SearchOptions;

/// The search's algorithm: certinit's bounds and order, or Hartley & Kahl's as published.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// certinit's bounds, constraint order, cuts and stages (docs/method.md §3–§8).
    #[default]
    Default,
    /// The paper's algorithm: √3σ rotation bound, first correspondence as pivot, natural order, lune cuts.
    Paper,
}

impl Mode {
    /// The name the Python API and the certificate's settings use: `"default"` or `"paper"`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Default => "default",
            Mode::Paper => "paper",
        }
    }

    /// The mode of a name (`"default"`, `"paper"`).
    pub fn from_name(name: &str) -> Result<Mode, SettingsError> {
        match name {
            "default" => Ok(Mode::Default),
            "paper" => Ok(Mode::Paper),
            other => Err(SettingsError(format!(
                "mode must be 'default' or 'paper', got '{other}'"
            ))),
        }
    }
}

/// The smallest cube half-side (radians) the search splits to when `resolution_rad` is None.
pub const DEFAULT_RESOLUTION_RAD: f64 = 1e-11;

/// The extent stage's default cube budget per pair: up to ~7 s of one core (the stage's cubes cost 15–140 µs on the
/// shared projects), within its 10 s time budget, so that on an idle machine the cubes, not the clock, end it, at
/// the same point on every machine (docs/benchmarks.md, "The extent stage by default").
pub const DEFAULT_EXTENT_MAX_CUBES: u64 = 50_000;

/// Every setting of a relative-pose certificate (`relpose::certify::certify_relative_pose`). The fields are in the
/// order of `certinit.certify_relative_pose`'s keywords and of a certificate's `settings` dict.
#[derive(Clone, Debug, PartialEq)]
pub struct RelativePoseSettings {
    /// Relative gap (dimensionless): the search stops when UB − LB ≤ max(`gap_abs`, `gap_tol`·UB).
    pub gap_tol: f64,
    /// Absolute gap (radians). 1e-9 here, for any bearings; a COLMAP project's pairs use 1e-6 (the runner's
    /// `CertifySettings`: float32 keypoints are not more precise than ~0.001 px).
    pub gap_abs: f64,
    /// Wall-clock limit of the whole certificate (seconds); the search proper stops at 90 % of it, the rest is the
    /// bounding pass's. At the limit the status says so and the bounds still hold.
    pub time_limit_s: f64,
    /// The algorithm: certinit's (`Default`) or the paper's.
    pub mode: Mode,
    /// Budget of cube tests (None: unlimited).
    pub max_cubes: Option<u64>,
    /// Above this many live cubes the search goes deepest-first (bounded memory).
    pub max_alive_cubes: usize,
    /// τ (radians): decide first whether any pose fits every correspondence within τ; when none does, the status is
    /// INCONSISTENT (LB ≥ τ). None: no such decision. The caller converts pixels at the pair's focal length.
    pub max_error_rad: Option<f64>,
    /// k: the certified pose region is bounded at level L = k·UB (docs/method.md §8); 0 turns the region off, else
    /// k ≥ 1.
    pub region_factor: f64,
    /// Region thresholds (degrees): a pose of error ≤ L farther than this in rotation from the returned pose is a
    /// witness of ambiguity; a region within both thresholds is pinned down.
    pub max_rotation_extent_deg: f64,
    /// The same for the baseline direction (the camera-2 centre seen from camera 1), degrees.
    pub max_translation_extent_deg: f64,
    /// End with status AMBIGUOUS at the first witness, the gap not closed (`certify --decide-only`).
    pub stop_if_ambiguous: bool,
    /// The smallest cube half-side (radians) the search splits to; None: [`DEFAULT_RESOLUTION_RAD`].
    pub resolution_rad: Option<f64>,
    /// After the search, bound the region's extents to within 10 % (or 0.25° / 1°) of poses found in it (the extent
    /// stage, docs/method.md §8.6).
    pub bound_extents: bool,
    /// The extent stage's caps (degrees): once a pose this far is found in rotation, that extent is refined no
    /// further (the region reaches at least the cap).
    pub rotation_extent_cap_deg: f64,
    /// The same cap for the baseline direction, degrees.
    pub translation_extent_cap_deg: f64,
    /// The extent stage's own time budget (seconds), within `time_limit_s`; None: the rest of `time_limit_s`.
    pub extent_time_limit_s: Option<f64>,
    /// The extent stage's cube budget, within `max_cubes` (None: unlimited). Unlike the time budget it ends the
    /// stage at the same batch on every machine, so the extents it leaves are reproducible.
    pub extent_max_cubes: Option<u64>,
    /// K: first find the largest set of correspondences some pose fits within τ (`max_error_rad`, required), among
    /// poses that violate at most K of them (docs/method.md §10), then certify that set; None: no outlier search.
    pub max_outliers: Option<u64>,
}

impl Default for RelativePoseSettings {
    fn default() -> Self {
        RelativePoseSettings {
            gap_tol: 0.01,
            gap_abs: 1e-9,
            time_limit_s: 60.0,
            mode: Mode::Default,
            max_cubes: None,
            max_alive_cubes: 4_000_000,
            max_error_rad: None,
            region_factor: 1.5,
            max_rotation_extent_deg: 2.0,
            max_translation_extent_deg: 10.0,
            stop_if_ambiguous: false,
            resolution_rad: None,
            bound_extents: true,
            rotation_extent_cap_deg: 30.0,
            translation_extent_cap_deg: 90.0,
            extent_time_limit_s: Some(10.0),
            extent_max_cubes: Some(DEFAULT_EXTENT_MAX_CUBES),
            max_outliers: None,
        }
    }
}

/// The smallest cube half-side (radians) of the outlier search when `resolution_rad` is None: a count needs no finer
/// rotations than the errors' own precision.
pub const OUTLIER_RESOLUTION_RAD: f64 = 1e-9;

impl RelativePoseSettings {
    /// Every setting in its range, the first one that is not named in the error. NaN is out of every range.
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_gaps_and_time(self.gap_tol, self.gap_abs, self.time_limit_s)?;
        if let Some(r) = self.resolution_rad {
            check(r.is_finite() && r > 0.0, || {
                format!("resolution_rad must be a positive number of radians, got {r:?}")
            })?;
        }
        if let Some(tau) = self.max_error_rad {
            check(
                tau.is_finite() && tau > 0.0 && tau < std::f64::consts::FRAC_PI_2,
                || format!("max_error_rad must be in (0, π/2) radians, got {tau:?}"),
            )?;
        }
        let k = self.region_factor;
        check(k.is_finite() && (k == 0.0 || k >= 1.0), || {
            format!("region_factor must be 0 (off) or ≥ 1, got {k:?}")
        })?;
        for (name, v) in [
            ("max_rotation_extent_deg", self.max_rotation_extent_deg),
            ("max_translation_extent_deg", self.max_translation_extent_deg),
            ("rotation_extent_cap_deg", self.rotation_extent_cap_deg),
            ("translation_extent_cap_deg", self.translation_extent_cap_deg),
        ] {
            check(v.is_finite() && v > 0.0 && v <= 180.0, || {
                format!("{name} must be in (0, 180] degrees, got {v:?}")
            })?;
        }
        if let Some(t) = self.extent_time_limit_s {
            check(t.is_finite() && t >= 0.0, || {
                format!("extent_time_limit_s must be None or ≥ 0 seconds, got {t:?}")
            })?;
        }
        check(self.max_outliers.is_none() || self.max_error_rad.is_some(), || {
            "max_outliers needs max_error_rad (τ: what a correspondence must fit within)".into()
        })?;
        Ok(())
    }

    /// The outlier search's options for these settings (docs/method.md §10): τ = `max_error_rad` (5e-3 rad when
    /// None, for a caller that searches without the settings' decision), the cap `max_outliers`, the time limit and
    /// cube budget of the search itself (the kept set's certificate gets its own), the resolution.
    pub fn outlier_options(&self) -> OutlierOptions {
        OutlierOptions {
            tau: self.max_error_rad.unwrap_or(5e-3),
            max_outliers: self.max_outliers.map(|k| k.min(usize::MAX as u64) as usize),
            time_limit_s: self.time_limit_s,
            max_cubes: self.max_cubes.unwrap_or(UNLIMITED),
            max_alive: self.max_alive_cubes,
            min_half_side: self.resolution_rad.unwrap_or(OUTLIER_RESOLUTION_RAD),
            ..OutlierOptions::default()
        }
    }

    /// The search's options for these settings: degrees to radians, None budgets to unlimited; every other option
    /// (the ablation switches, the coupled test's limits, the seed) at [`SearchOptions`]'s default.
    pub fn search_options(&self) -> SearchOptions {
        SearchOptions {
            gap_rel: self.gap_tol,
            gap_abs: self.gap_abs,
            time_limit_s: self.time_limit_s,
            max_cubes: self.max_cubes.unwrap_or(UNLIMITED),
            max_alive: self.max_alive_cubes,
            paper: self.mode == Mode::Paper,
            consistency_level: self.max_error_rad,
            region_factor: self.region_factor,
            max_rotation_extent: self.max_rotation_extent_deg.to_radians(),
            max_translation_extent: self.max_translation_extent_deg.to_radians(),
            stop_if_ambiguous: self.stop_if_ambiguous,
            min_half_side: self.resolution_rad.unwrap_or(DEFAULT_RESOLUTION_RAD),
            bound_extents: self.bound_extents,
            rotation_extent_cap: self.rotation_extent_cap_deg.to_radians(),
            translation_extent_cap: self.translation_extent_cap_deg.to_radians(),
            extent_time_limit_s: self.extent_time_limit_s.unwrap_or(f64::INFINITY),
            extent_max_cubes: self.extent_max_cubes.unwrap_or(UNLIMITED),
            ..SearchOptions::default()
        }
    }

    /// Is an upper bound (radians) above τ ([`above_max_error`] at `max_error_rad`)?
    pub fn above_max_error(&self, upper_bound_rad: f64) -> bool {
        above_max_error(upper_bound_rad, self.max_error_rad)
    }
}

/// Is the upper bound `upper_bound_rad` above τ (`max_error_rad`, radians)? The one place that decides it, for the
/// engine (a pair above τ gets no extent stage) and the runner (its geometry is not written): false without τ,
/// true for a NaN bound.
pub fn above_max_error(upper_bound_rad: f64, max_error_rad: Option<f64>) -> bool {
    max_error_rad.is_some_and(|tau| !(upper_bound_rad <= tau))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_are_the_search_options_of_the_public_api() {
        let s = RelativePoseSettings::default();
        assert_eq!(s.validate(), Ok(()));
        let o = s.search_options();
        assert_eq!((o.gap_rel, o.gap_abs, o.time_limit_s), (0.01, 1e-9, 60.0));
        assert_eq!((o.max_cubes, o.extent_max_cubes), (UNLIMITED, 50_000));
        assert_eq!(
            (o.region_factor, o.bound_extents, o.stop_if_ambiguous, o.paper),
            (1.5, true, false, false)
        );
        assert_eq!(o.max_rotation_extent, 2f64.to_radians());
        assert_eq!(o.translation_extent_cap, std::f64::consts::FRAC_PI_2);
        assert_eq!(
            (o.min_half_side, o.extent_time_limit_s, o.consistency_level),
            (1e-11, 10.0, None)
        );
        // the options the settings do not name stay the search's
        let d = SearchOptions::default();
        assert_eq!(
            (o.seed, o.max_constraints, o.coupled_max_half),
            (d.seed, d.max_constraints, d.coupled_max_half)
        );
    }

    #[test]
    fn every_range_is_checked_and_nan_is_out_of_every_range() {
        let bad: Vec<(RelativePoseSettings, &str)> = vec![
            (
                RelativePoseSettings {
                    gap_tol: 0.0,
                    gap_abs: 0.0,
                    ..Default::default()
                },
                "gap_tol and gap_abs",
            ),
            (
                RelativePoseSettings {
                    gap_tol: f64::NAN,
                    ..Default::default()
                },
                "gap_tol and gap_abs",
            ),
            (
                RelativePoseSettings {
                    time_limit_s: 0.0,
                    ..Default::default()
                },
                "time_limit_s",
            ),
            (
                RelativePoseSettings {
                    resolution_rad: Some(0.0),
                    ..Default::default()
                },
                "resolution_rad",
            ),
            (
                RelativePoseSettings {
                    max_error_rad: Some(2.0),
                    ..Default::default()
                },
                "max_error_rad",
            ),
            (
                RelativePoseSettings {
                    region_factor: 0.5,
                    ..Default::default()
                },
                "region_factor",
            ),
            (
                RelativePoseSettings {
                    max_rotation_extent_deg: 181.0,
                    ..Default::default()
                },
                "max_rotation_extent_deg",
            ),
            (
                RelativePoseSettings {
                    translation_extent_cap_deg: f64::NAN,
                    ..Default::default()
                },
                "translation_extent",
            ),
            (
                RelativePoseSettings {
                    extent_time_limit_s: Some(-1.0),
                    ..Default::default()
                },
                "extent_time_limit_s",
            ),
            (
                RelativePoseSettings {
                    max_outliers: Some(3),
                    ..Default::default()
                },
                "max_outliers",
            ),
        ];
        for (s, name) in bad {
            let e = s.validate().expect_err(name);
            assert!(e.0.starts_with(name), "{e}");
        }
        let ok = RelativePoseSettings {
            gap_tol: 0.0,
            region_factor: 0.0,
            extent_time_limit_s: None,
            ..Default::default()
        };
        assert_eq!(ok.validate(), Ok(()));
    }

    #[test]
    fn above_max_error_is_false_without_tau_and_true_for_nan() {
        let s = RelativePoseSettings {
            max_error_rad: Some(0.005),
            ..Default::default()
        };
        assert!(!s.above_max_error(0.005) && s.above_max_error(0.0050001) && s.above_max_error(f64::NAN));
        assert!(!RelativePoseSettings::default().above_max_error(1.0));
        assert_eq!(Mode::from_name("paper"), Ok(Mode::Paper));
        assert!(Mode::from_name("fast").is_err());
    }
}
