//! What the settings of both problems share: [`SettingsError`] (a setting out of its range, one line naming it) and
//! the checks of the stopping rules every search takes ([`check_gaps_and_time`]).

use std::fmt;

/// A setting out of its range: the message names it, its range and the value given (one line).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SettingsError(pub String);

impl fmt::Display for SettingsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SettingsError {}

/// `Ok` when `ok`, else the error `message()`.
pub fn check(ok: bool, message: impl FnOnce() -> String) -> Result<(), SettingsError> {
    if ok {
        Ok(())
    } else {
        Err(SettingsError(message()))
    }
}

/// The stopping rules of every search: both gaps ≥ 0 and not both 0 (relative, dimensionless; absolute, radians),
/// a positive time limit (seconds). NaN is out of every range.
pub fn check_gaps_and_time(gap_tol: f64, gap_abs: f64, time_limit_s: f64) -> Result<(), SettingsError> {
    check(
        gap_tol >= 0.0 && gap_abs >= 0.0 && (gap_tol > 0.0 || gap_abs > 0.0),
        || "gap_tol and gap_abs must be ≥ 0 and not both 0".into(),
    )?;
    check(time_limit_s > 0.0, || "time_limit_s must be positive".into())
}
