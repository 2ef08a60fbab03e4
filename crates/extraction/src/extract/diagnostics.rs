//! What an extraction reports: the [`Extraction`] of a scan (its [`ExtractedSegment`]s and its
//! [`ScanDiagnostics`]), the [`BeamLabel`] of every beam, and why beams
//! ([`BeamRejection`]) and pieces ([`PieceRejection`], [`RejectedPiece`]) were not used.

use nalgebra::Matrix2;
use segslam_geometry::{GeometryError, Observation, Segment};
use serde::{Deserialize, Serialize};

/// Why a beam was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamRejection {
    /// The scan itself is malformed (see [`ScanDiagnostics::malformed`]).
    Malformed,
    /// The range is NaN (an erroneous reading, REP 117).
    NotANumber,
    /// No return: the range is `+∞` or at least the scan's `range_max` (max-range reading).
    NoReturn,
    /// The range is `−∞`, not positive, or below the scan's `range_min`.
    TooClose,
    /// The range is beyond [`ExtractionConfig::max_range`](crate::ExtractionConfig::max_range).
    BeyondTrustedRange,
    /// The same point as the previous beam's (repeated beam).
    Duplicate,
}

/// Why a piece of a scan (a run of consecutive points) was not reported as a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PieceRejection {
    /// Fewer than [`ExtractionConfig::min_points`](crate::ExtractionConfig::min_points) points.
    TooFewPoints,
    /// Shorter than [`ExtractionConfig::min_length`](crate::ExtractionConfig::min_length).
    TooShort,
    /// The points do not determine a line (all at one place) or give a non-finite result.
    Degenerate,
    /// A point at the boundary of two pieces that fits both lines (a corner), left out of
    /// both.
    CornerPoint,
    /// An end point of a piece that does not fit the rest of its line (an outlier, a point
    /// of another object).
    Outlier,
    /// Part of a cluster whose split needed more work than its budget (a scan built to make
    /// the split quadratic): left unsplit, so not known to be a line.
    SplitBudget,
}

/// What became of one beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamLabel {
    /// Its point belongs to segment `k` of [`Extraction::segments`].
    Segment(usize),
    /// Its point belongs to rejected piece `k` of [`ScanDiagnostics::rejected_pieces`].
    RejectedPiece(usize),
    /// It was not used.
    Rejected(BeamRejection),
}

/// A run of points that did not make a segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RejectedPiece {
    /// Index of its first beam (scan order; may exceed `last_beam` across a 360° seam).
    pub first_beam: usize,
    /// Index of its last beam.
    pub last_beam: usize,
    /// Number of points.
    pub num_points: usize,
    /// Why.
    pub reason: PieceRejection,
}

/// Counts of rejected beams by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BeamCounts {
    /// [`BeamRejection::Malformed`].
    pub malformed: usize,
    /// [`BeamRejection::NotANumber`].
    pub not_a_number: usize,
    /// [`BeamRejection::NoReturn`].
    pub no_return: usize,
    /// [`BeamRejection::TooClose`].
    pub too_close: usize,
    /// [`BeamRejection::BeyondTrustedRange`].
    pub beyond_trusted_range: usize,
    /// [`BeamRejection::Duplicate`].
    pub duplicate: usize,
}

impl BeamCounts {
    pub(super) fn count(&mut self, r: BeamRejection) {
        match r {
            BeamRejection::Malformed => self.malformed += 1,
            BeamRejection::NotANumber => self.not_a_number += 1,
            BeamRejection::NoReturn => self.no_return += 1,
            BeamRejection::TooClose => self.too_close += 1,
            BeamRejection::BeyondTrustedRange => self.beyond_trusted_range += 1,
            BeamRejection::Duplicate => self.duplicate += 1,
        }
    }

    /// Total rejected beams.
    #[must_use]
    pub fn total(&self) -> usize {
        self.malformed
            + self.not_a_number
            + self.no_return
            + self.too_close
            + self.beyond_trusted_range
            + self.duplicate
    }
}

/// What happened to a scan: every beam's fate and the work done. Serialises (for logs and
/// reports) with the malformation as its message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanDiagnostics {
    /// Number of beams in the scan.
    pub num_beams: usize,
    /// Points that entered clustering (valid, not duplicate).
    pub num_points: usize,
    /// Rejected beams by reason.
    pub rejected_beams: BeamCounts,
    /// One label per beam, in scan order.
    pub labels: Vec<BeamLabel>,
    /// Clusters found by the breakpoint detector.
    pub num_clusters: usize,
    /// Splits made by the recursive split.
    pub num_splits: usize,
    /// Merges of adjacent colinear pieces.
    pub num_merges: usize,
    /// Points moved across a boundary between two pieces to the line they fit better.
    pub num_reassigned: usize,
    /// Points at a boundary between two pieces that fit both lines (a corner), left out of
    /// both; each becomes a one-point rejected piece.
    pub num_corner_points: usize,
    /// End points cut off their piece because they do not fit its line (outliers, points of
    /// another object); each becomes a one-point rejected piece.
    pub num_trimmed: usize,
    /// Runs of points not reported as segments, and why.
    pub rejected_pieces: Vec<RejectedPiece>,
    /// Whether the scan covers the full circle (its last and first beams are neighbours).
    pub full_circle: bool,
    /// Whether a full-circle scan had no breakpoint at all (one closed contour).
    pub closed_contour: bool,
    /// Why the scan is malformed, if it is (then no beam is used).
    #[serde(serialize_with = "message")]
    pub malformed: Option<GeometryError>,
}

fn message<S: serde::Serializer>(e: &Option<GeometryError>, s: S) -> Result<S::Ok, S::Error> {
    match e {
        Some(e) => s.serialize_some(&e.to_string()),
        None => s.serialize_none(),
    }
}

impl ScanDiagnostics {
    pub(super) fn new(num_beams: usize) -> Self {
        Self {
            num_beams,
            num_points: 0,
            rejected_beams: BeamCounts::default(),
            labels: Vec::with_capacity(num_beams),
            num_clusters: 0,
            num_splits: 0,
            num_merges: 0,
            num_reassigned: 0,
            num_trimmed: 0,
            num_corner_points: 0,
            rejected_pieces: Vec::new(),
            full_circle: false,
            closed_contour: false,
            malformed: None,
        }
    }
}

/// One extracted segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExtractedSegment {
    /// The segment in the robot frame. Its frame's origin is the middle of the extent, its
    /// x axis runs from the first beam's point towards the last's (counter-clockwise scan
    /// order), so its y axis points to the side the sensor is on. Its endpoints
    /// ([`Segment::endpoints`]) are the projections of the extreme points on the fitted line.
    pub segment: Segment,
    /// Covariance of the perturbation `(dy, dθ)` of [`Segment::frame`] (m², m·rad, rad²).
    pub cov: Matrix2<f64>,
    /// The same as an estimator's observation (kind `Segment`, robot frame).
    pub observation: Observation,
    /// Number of points fitted.
    pub num_points: usize,
    /// Index of the first beam (scan order; exceeds `last_beam` across a 360° seam).
    pub first_beam: usize,
    /// Index of the last beam.
    pub last_beam: usize,
    /// Root mean square distance of the points from the fitted line (m).
    pub rms_residual: f64,
}

/// The result of extracting one scan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Extraction {
    /// The segments, in scan order.
    pub segments: Vec<ExtractedSegment>,
    /// What happened to every beam.
    pub diagnostics: ScanDiagnostics,
}

impl Extraction {
    /// The segments as observations for an estimator.
    #[must_use]
    pub fn observations(&self) -> Vec<Observation> {
        self.segments.iter().map(|s| s.observation).collect()
    }
}
