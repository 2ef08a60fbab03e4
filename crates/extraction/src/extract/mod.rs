//! The extraction pipeline: range validity, ordering and the 360° seam, adaptive breakpoints,
//! recursive split, chi-square merge, boundary reassignment, TLS fits with covariances.
//!
//! This module holds the [`Extractor`]: its construction and [`Extractor::extract`], which runs
//! the stages in order. Each stage is a submodule that adds its methods to `Extractor`:
//!
//! - `clustering`: range validity, ordering by angle, the 360° seam and the adaptive
//!   breakpoints that cut the points into clusters;
//! - `split_merge`: the recursive split of each cluster and the chi-square merge of its pieces;
//! - `boundaries`: points moved across boundaries, corner points left out, outlier end points
//!   cut off;
//! - `emit`: the TLS fit of each final piece into a segment (or a rejected piece) and the
//!   beams' labels.
//!
//! They share `work` (the scan's points in processing order and the pieces of it) and `stats`
//! (the chi-square tests of points and lines). `diagnostics` holds the output types.

mod boundaries;
mod clustering;
mod diagnostics;
mod emit;
mod split_merge;
mod stats;
mod work;

pub use self::diagnostics::{
    BeamCounts, BeamLabel, BeamRejection, ExtractedSegment, Extraction, PieceRejection,
    RejectedPiece, ScanDiagnostics,
};

use segslam_geometry::{LaserScan, chi2_quantile};

use self::clustering::clusters_of;
use crate::fit::BeamNoise;
use crate::{ExtractionConfig, ExtractionError};

/// Pieces with fewer points than this have no meaningful direction: they are merged point by
/// point.
const MIN_LINE_POINTS: usize = 3;
/// Degrees of freedom up to which the straightness quantiles are exact (tabulated); beyond,
/// the Wilson–Hilferty approximation (relative error below 1e-3 there).
const EXACT_QUANTILE_DOF: usize = 64;

/// Segment extraction. Build it once per configuration with [`Extractor::new`]; it holds no
/// state between scans, so one extractor can serve many threads.
#[derive(Debug, Clone, PartialEq)]
pub struct Extractor {
    config: ExtractionConfig,
    noise: BeamNoise,
    merge_threshold_lines: f64,
    merge_threshold_point: f64,
    /// `χ²(k)` quantiles at `merge_confidence` for `k < MIN_LINE_POINTS`.
    merge_quantiles: [f64; MIN_LINE_POINTS],
    /// `χ²(1)` quantile at `line_confidence`: the end-point outlier test.
    outlier_threshold: f64,
    /// `√2 σ_φ / tan λ`: the bearing part of the breakpoint margin per metre of range.
    spacing_slide: f64,
    /// `χ²(k)` quantiles at `line_confidence` for `k = 0..=EXACT_QUANTILE_DOF`.
    line_quantiles: Vec<f64>,
    /// The standard normal quantile at `line_confidence`.
    line_z: f64,
}

impl Extractor {
    /// An extractor with a validated configuration.
    ///
    /// # Errors
    /// [`ExtractionError::Config`] naming the first bad parameter.
    pub fn new(config: ExtractionConfig) -> Result<Self, ExtractionError> {
        config.validate()?;
        let quantile_at = |dof: f64, confidence: f64, what: &'static str| {
            chi2_quantile(dof, confidence).map_err(|_| ExtractionError::Config {
                what,
                value: confidence,
                range: "(0, 1)",
            })
        };
        let quantile = |dof: f64| quantile_at(dof, config.merge_confidence, "merge_confidence");
        let mut line_quantiles = vec![0.0];
        for k in 1..=EXACT_QUANTILE_DOF {
            line_quantiles.push(quantile_at(k as f64, config.line_confidence, "line_confidence")?);
        }
        // P(Z < z) = c  ⇔  P(|Z| < z) = 2c − 1  ⇔  z² is the χ²(1) quantile at 2c − 1.
        let line_z = if config.line_confidence > 0.5 {
            quantile_at(1.0, 2.0 * config.line_confidence - 1.0, "line_confidence")?.sqrt()
        } else {
            -quantile_at(1.0, 1.0 - 2.0 * config.line_confidence, "line_confidence")?.sqrt()
        };
        Ok(Self {
            noise: BeamNoise {
                range_var: config.range_sigma * config.range_sigma,
                bearing_var: config.bearing_sigma * config.bearing_sigma,
            },
            merge_threshold_lines: quantile(2.0)?,
            merge_quantiles: [0.0, quantile(1.0)?, quantile(2.0)?],
            merge_threshold_point: quantile(1.0)?,
            outlier_threshold: line_quantiles[1],
            spacing_slide: std::f64::consts::SQRT_2 * config.bearing_sigma
                / config.breakpoint_lambda.tan(),
            line_quantiles,
            line_z,
            config,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ExtractionConfig {
        &self.config
    }

    /// Extracts the segments of one scan. Never fails: a malformed scan (angles and ranges of
    /// different lengths, a non-finite angle or sensor pose) gives no segments and says why in
    /// [`ScanDiagnostics::malformed`]; bad beams are labelled with their reason.
    #[must_use]
    pub fn extract(&self, scan: &LaserScan) -> Extraction {
        let n = scan.ranges.len();
        let mut diag = ScanDiagnostics::new(n);
        if let Err(e) = scan.validate() {
            diag.labels = vec![BeamLabel::Rejected(BeamRejection::Malformed); n];
            diag.rejected_beams.malformed = n;
            diag.malformed = Some(e);
            return Extraction { segments: Vec::new(), diagnostics: diag };
        }
        let mut work = self.prepare(scan, &mut diag);
        diag.num_points = work.len();
        let mut segments = Vec::new();
        if work.len() == 0 {
            return Extraction { segments, diagnostics: diag };
        }
        let mut clusters = clusters_of(&work.brk);
        diag.num_clusters = clusters.len();
        let mut pieces = self.split_and_merge(&work, &clusters, &mut diag);
        if diag.closed_contour
            && let Some(rotation) = self.seam_rotation(&work, &pieces)
        {
            // The seam cut a line in two: start the contour at a corner instead and redo.
            work.rotate_left(rotation);
            work.brk.fill(false);
            work.brk[0] = true;
            work.build_prefix();
            diag.num_splits = 0;
            diag.num_merges = 0;
            clusters = clusters_of(&work.brk);
            pieces = self.split_and_merge(&work, &clusters, &mut diag);
        }
        for cluster in &mut pieces {
            diag.num_reassigned += self.reassign(&work, cluster);
            diag.num_corner_points += self.detach_corner_points(&work, cluster);
            diag.num_trimmed += self.trim_ends(&work, cluster);
        }
        self.emit(scan, &work, &pieces, &mut segments, &mut diag);
        Extraction { segments, diagnostics: diag }
    }
}
