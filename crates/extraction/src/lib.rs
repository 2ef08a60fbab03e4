//! # segslam-extraction
//!
//! Turns a [`LaserScan`](segslam_geometry::LaserScan) into SPMap segment observations in the
//! robot frame, each with its 2x2 perturbation covariance (perpendicular offset and angle).
//!
//! (Crate manual written below once the numbers are measured.)

mod config;
mod error;
mod extract;
mod fit;

pub use config::ExtractionConfig;
pub use error::ExtractionError;
pub use extract::{
    BeamCounts, BeamLabel, BeamRejection, ExtractedSegment, Extraction, Extractor, PieceRejection,
    RejectedPiece, ScanDiagnostics,
};
