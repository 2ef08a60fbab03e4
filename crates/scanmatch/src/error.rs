//! The crate's error type.

/// Errors of the scan matcher: a bad configuration, or input it cannot use. A match that
/// does not converge or has too little overlap is not an error but a
/// [`MatchFailure`](crate::MatchFailure) the front end falls back from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanMatchError {
    /// A configuration value outside its valid range.
    #[error("scan matching config: {what} = {value} is outside its valid range {range}")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range, in words.
        range: &'static str,
    },
    /// An input that is not finite or not a covariance.
    #[error("scan matching input: {what}: {why}")]
    Input {
        /// Which input.
        what: &'static str,
        /// What is wrong with it.
        why: String,
    },
}

/// Checks that `value` lies in `[lo, hi]` (both finite or infinite bounds).
pub(crate) fn check(
    what: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    range: &'static str,
) -> Result<(), ScanMatchError> {
    if value.is_nan() || value < lo || value > hi {
        return Err(ScanMatchError::Config { what, value, range });
    }
    Ok(())
}
