//! The last stage: the TLS fit of each final piece, with its covariance and endpoints, into an
//! [`ExtractedSegment`] in the robot frame (or a [`RejectedPiece`] saying why not), and the
//! label of every beam.

use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, LaserScan, Observation, Pose2, Segment};

use super::work::{Piece, Work};
use super::{
    BeamLabel, ExtractedSegment, Extractor, PieceRejection, RejectedPiece, ScanDiagnostics,
};
use crate::fit::fit_statistics;

impl Extractor {
    /// Turns the final pieces into segments (or rejected pieces) and labels their beams.
    pub(super) fn emit(
        &self,
        scan: &LaserScan,
        w: &Work,
        pieces: &[Vec<Piece>],
        segments: &mut Vec<ExtractedSegment>,
        diag: &mut ScanDiagnostics,
    ) {
        for piece in pieces.iter().flatten() {
            let (s, e) = (piece.s, piece.e);
            let result = match piece.left_out {
                Some(why) => Err(why),
                None => self.segment_of(scan, w, s, e),
            };
            let label = match result {
                Ok(seg) => {
                    segments.push(seg);
                    BeamLabel::Segment(segments.len() - 1)
                }
                Err(reason) => {
                    diag.rejected_pieces.push(RejectedPiece {
                        first_beam: w.beam[s],
                        last_beam: w.beam[e - 1],
                        num_points: e - s,
                        reason,
                    });
                    BeamLabel::RejectedPiece(diag.rejected_pieces.len() - 1)
                }
            };
            for &beam in &w.beam[s..e] {
                diag.labels[beam] = label;
            }
        }
    }

    fn segment_of(
        &self,
        scan: &LaserScan,
        w: &Work,
        s: usize,
        e: usize,
    ) -> Result<ExtractedSegment, PieceRejection> {
        let n = e - s;
        if n < self.config.min_points {
            return Err(PieceRejection::TooFewPoints);
        }
        let fit = w.fit(s, e).ok_or(PieceRejection::Degenerate)?;
        let stats = fit_statistics(&fit, &w.p[s..e], &w.r[s..e], &w.b[s..e], &self.noise);
        // Remove the second-order angle bias of TLS under range noise (see `fit`); the
        // covariance moves by O(bias), far below its own precision. The endpoints are the
        // projections of the extreme points on the final line.
        let fit = fit.rotated(-stats.angle_bias);
        let (t_min, t_max) = w.p[s..e]
            .iter()
            .map(|q| fit.coordinate_of(q))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| (a.min(t), b.max(t)));
        let length = t_max - t_min;
        if !length.is_finite() {
            return Err(PieceRejection::Degenerate);
        }
        if length < self.config.min_length {
            return Err(PieceRejection::TooShort);
        }
        let t_mid = 0.5 * (t_min + t_max);
        let j = FeatureKind::Segment
            .self_binding(&Pose2::new(t_mid, 0.0, 0.0))
            .map_err(|_| PieceRejection::Degenerate)?;
        let j = j.fixed_view::<2, 2>(0, 0).into_owned();
        let cov = j * stats.cov_at_centroid * j.transpose();
        let cov = 0.5 * (cov + cov.transpose());
        let origin = fit.centroid + fit.direction * t_mid;
        let sensor_from_segment = Pose2::new(origin.x, origin.y, fit.angle());
        let robot_from_segment = scan.robot_from_sensor.compose(&sensor_from_segment);
        let segment = Segment::new(robot_from_segment, t_min - t_mid, t_max - t_mid)
            .map_err(|_| PieceRejection::Degenerate)?;
        // The covariance is symmetric by construction; check it is positive definite here (a
        // 2x2 test) rather than with `Observation::segment`'s general eigen-decomposition.
        let det = cov[(0, 0)] * cov[(1, 1)] - cov[(0, 1)] * cov[(1, 0)];
        if !(cov.iter().all(|v| v.is_finite()) && cov[(0, 0)] > 0.0 && det > 0.0) {
            return Err(PieceRejection::Degenerate);
        }
        let mut padded = Matrix3::zeros();
        padded.fixed_view_mut::<2, 2>(0, 0).copy_from(&cov);
        let observation = Observation {
            kind: FeatureKind::Segment,
            robot_from_feature: segment.frame(),
            cov: padded,
            extent: Some((segment.start(), segment.end())),
            id: None,
        };
        Ok(ExtractedSegment {
            segment,
            cov,
            observation,
            num_points: n,
            first_beam: w.beam[s],
            last_beam: w.beam[e - 1],
            rms_residual: stats.rms,
        })
    }
}
