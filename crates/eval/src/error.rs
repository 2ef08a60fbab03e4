//! The crate's error type.

/// Errors of evaluation: relations, ATE, NEES and loop closures. Each says which input or
/// parameter was wrong, where, and with which value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A pose or timestamp of an input is NaN or infinite.
    #[error("{what} #{index} is not finite (timestamp {timestamp})")]
    NonFinite {
        /// Which input (`trajectory pose`, `relation`, `reference pose`).
        what: &'static str,
        /// Index of the entry in its input.
        index: usize,
        /// Its timestamp (may itself be the non-finite value).
        timestamp: f64,
    },
    /// A pose of an untimed trajectory is NaN or infinite.
    #[error("{what} pose {index} is not finite")]
    NonFinitePose {
        /// Which trajectory.
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// A configuration value outside its valid range.
    #[error("{what} = {value} is invalid: expected {expected}")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The valid range, in words.
        expected: &'static str,
    },
    /// Nothing to evaluate.
    #[error("no {what} to evaluate")]
    Empty {
        /// What was missing (`trajectory poses`, `matched relations`, …).
        what: &'static str,
    },
    /// The covariance cannot be factorised (zero or not positive definite).
    #[error("NEES: covariance is singular or not positive definite ({0})")]
    Singular(String),
    /// A parameter of a statistic outside its range (dof, runs, confidence).
    #[error("{what} = {value} is outside {range}")]
    OutOfRange {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range.
        range: &'static str,
    },
    /// Inputs that do not fit together: runs of different lengths, no runs, trajectories of
    /// different lengths, indices out of range.
    #[error("{0}")]
    Shape(String),
}
