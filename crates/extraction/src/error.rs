//! The crate's error type.

/// Errors of the extraction crate. Extraction itself never fails on a malformed scan (it
/// reports the problem in the diagnostics); only a bad configuration is an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ExtractionError {
    /// A configuration value outside its valid range.
    #[error("extraction config: {what} = {value} is outside its valid range {range}")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range, in words.
        range: &'static str,
    },
}
