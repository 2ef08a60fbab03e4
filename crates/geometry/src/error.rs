//! The crate's error type.

use crate::FeatureKind;

/// Errors of the geometry crate. Each says what was wrong and with which value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    /// A value that must be finite was NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A segment from two coincident endpoints has no direction.
    #[error("segment endpoints coincide at ({x}, {y}): a zero-length segment has no direction")]
    DegenerateSegment {
        /// x of the endpoint.
        x: f64,
        /// y of the endpoint.
        y: f64,
    },
    /// No pairing constraint is defined between these feature kinds.
    #[error("no pairing constraint between an observed {observed:?} and a map {map:?}")]
    UnsupportedPairing {
        /// Kind of the observed feature E.
        observed: FeatureKind,
        /// Kind of the map feature F.
        map: FeatureKind,
    },
    /// A change of a feature's frame that does not respect the feature's symmetries.
    #[error(
        "frame change ({x}, {y}, {theta}) breaks the symmetries of a {kind:?}: \
         a segment's frame may only slide along it or turn by π, a point's may only turn"
    )]
    BrokenSymmetry {
        /// The feature kind.
        kind: FeatureKind,
        /// x of the frame change.
        x: f64,
        /// y of the frame change.
        y: f64,
        /// θ of the frame change.
        theta: f64,
    },
    /// A covariance matrix that must be symmetric positive definite is not.
    #[error("{what} is not symmetric positive definite ({why})")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
        /// Why (asymmetry or a failed Cholesky factorisation).
        why: String,
    },
    /// A dimension or size did not match what was expected.
    #[error("{what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which quantity.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
    /// A parameter outside its valid range.
    #[error("{what} = {value} is outside its valid range {range}")]
    OutOfRange {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range, in words.
        range: &'static str,
    },
}
