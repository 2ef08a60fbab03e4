//! What a run amounts to: counts, timings, accuracy against the reference or the relations,
//! consistency, covariance health ([`RunSummary`]); the trajectories of a run; and the map
//! as an `segslam-io` [`MapSnapshot`].

use segslam_estimators::MapFeature;
use segslam_eval::nees::single_run_bound;
use segslam_eval::{
    AteAlignment, AteConfig, AteReport, Relation, RelationsConfig, RelationsReport, StampedPose,
    absolute_trajectory_error, relation_residuals, report_from_residuals,
};
use segslam_geometry::{FeatureKind, Segment};
use segslam_io::map::{MapSegment, MapSnapshot};
use serde::{Deserialize, Serialize};

use crate::PipelineError;
use crate::odometry::OdometryStats;
use crate::slam::{RunResult, StepRecord, StopReason};
use crate::source::ReferenceKind;
use segslam_estimators::CovarianceHealth;

/// Percentiles of a sample (nearest rank).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Percentiles {
    /// The percentiles of `values` (NaNs left out); zeros for an empty sample.
    #[must_use]
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return Self { p50: 0.0, p95: 0.0, max: 0.0, mean: 0.0 };
        }
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Self {
            p50: rank(0.5),
            p95: rank(0.95),
            max: v[v.len() - 1],
            mean: v.iter().sum::<f64>() / v.len() as f64,
        }
    }
}

/// The relations metric (Kümmerle et al. 2009) of a trajectory, in short.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelationsSummary {
    /// Relations matched (both timestamps found among the trajectory's).
    pub n: usize,
    /// Relations in the file.
    pub num_relations: usize,
    /// Mean of `|t(e)|` (m).
    pub trans_mean: f64,
    /// Standard deviation of `|t(e)|` (m).
    pub trans_std: f64,
    /// Largest `|t(e)|` (m).
    pub trans_max: f64,
    /// Mean of `|rot(e)|` (deg).
    pub rot_mean_deg: f64,
    /// Standard deviation of `|rot(e)|` (deg).
    pub rot_std_deg: f64,
    /// Largest `|rot(e)|` (deg).
    pub rot_max_deg: f64,
}

impl From<&RelationsReport> for RelationsSummary {
    fn from(r: &RelationsReport) -> Self {
        Self {
            n: r.matched,
            num_relations: r.num_relations,
            trans_mean: r.translational.mean,
            trans_std: r.translational.std,
            trans_max: r.translational.max,
            rot_mean_deg: r.rotational_deg.mean,
            rot_std_deg: r.rotational_deg.std,
            rot_max_deg: r.rotational_deg.max,
        }
    }
}

/// The NEES of the robot pose over one run (3 dof).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NeesSummary {
    /// Steps with a NEES (a reference and a positive definite covariance).
    pub steps: usize,
    /// Mean NEES over those steps (3 for a consistent filter).
    pub mean: f64,
    /// Median NEES.
    pub median: f64,
    /// The paper's Eq. 30 single-run bound `χ²(3, 0.95)`.
    pub bound_95: f64,
    /// Fraction of steps above the bound (about 5 % for a consistent filter).
    pub fraction_above: f64,
    /// NEES at the last step that has one.
    pub last: f64,
}

/// How the pairings of a simulated run compare with the true walls.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairingSummary {
    /// Observations with a true wall label.
    pub labelled: usize,
    /// Pairings in total.
    pub paired: usize,
    /// Pairings with a feature of another wall line.
    pub mismatched: usize,
    /// Observations added as new features although a feature of their wall line already
    /// covered at least 0.2 m of the same part of the wall (a missed pairing), less those
    /// fused into a feature of their wall line later (map joining).
    pub missed: usize,
    /// Features fused into others (map joining), wrong ones counted in `mismatched`.
    #[serde(default)]
    pub fused: usize,
}

/// A run in numbers: what `summary.json` holds (with the xtask's provenance around it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// The source's name (dataset, world, file).
    pub dataset: String,
    /// The source's kind (`carmen`, `simulator`, ...).
    pub source: String,
    /// The estimator's name.
    pub estimator: String,
    /// The associator's name.
    pub associator: String,
    /// Scans processed.
    pub scans: usize,
    /// Scans that updated the map.
    pub updates: usize,
    /// Map features at the end.
    pub features: usize,
    /// State dimension at the end.
    pub state_dim: usize,
    /// Segments extracted over the run.
    pub observations: usize,
    /// Pairings over the run.
    pub paired: usize,
    /// Features added over the run.
    pub added: usize,
    /// Wall time of the run (s), source reading and hooks included.
    pub wall_s: f64,
    /// Sum of the step times (s): the SLAM itself.
    pub slam_s: f64,
    /// Sum of the scan-matching front end's times (s; 0 without one), part of `slam_s`.
    #[serde(default)]
    pub front_end_s: f64,
    /// Sum of the estimator's own times (s): `slam_s` without the front end and the segment
    /// extraction, which every estimator on the same log shares; the paper's Table 1
    /// processing time.
    #[serde(default)]
    pub estimator_s: f64,
    /// Time covered by the processed scans (s).
    pub log_duration_s: f64,
    /// `log_duration_s / wall_s` (above 1: faster than real time).
    pub realtime_factor: f64,
    /// Scans per second of wall time.
    pub scans_per_s: f64,
    /// Time per step (ms).
    pub step_ms: Percentiles,
    /// Time of the extraction per updating step (ms).
    pub extract_ms: Percentiles,
    /// Time of `Estimator::update` per updating step (ms).
    pub update_ms: Percentiles,
    /// Path length of the odometry (m).
    pub odometry_path_m: f64,
    /// The relations metric of the estimate, when a relations file is given.
    pub relations: Option<RelationsSummary>,
    /// The same for the raw odometry at the same scans: the dead-reckoning floor.
    pub relations_odometry: Option<RelationsSummary>,
    /// What the reference poses are.
    pub reference: Option<ReferenceKind>,
    /// Translational RMSE (m) of the estimate against the reference (first-pose alignment).
    pub ate_rmse: Option<f64>,
    /// The full ATE report.
    pub ate: Option<AteReport>,
    /// The same for the odometry.
    pub odometry_ate_rmse: Option<f64>,
    /// Distance (m) between the estimated and the reference position at the last scan with a
    /// reference.
    pub final_position_error: Option<f64>,
    /// Mean NEES of the robot pose against the reference (3 dof).
    pub anees: Option<f64>,
    /// More on the NEES.
    pub nees: Option<NeesSummary>,
    /// Pairings against the true walls (simulated sources).
    pub pairings: Option<PairingSummary>,
    /// Covariance health at the end.
    pub covariance_health: Option<CovarianceHealth>,
    /// What the odometry integrator saw.
    pub odometry: OdometryStats,
    /// What the scan-matching front end did (`None` with `increments = "wheel"`).
    #[serde(default)]
    pub front_end: Option<crate::FrontEndStats>,
    /// Why the run stopped early, if it did.
    pub stopped: Option<StopReason>,
    /// Where and why the input was cut before its end, if it was (the run covers what came
    /// before).
    #[serde(default)]
    pub input_truncated: Option<String>,
    /// Range readings that were NaN or infinite (invalid beams, REP 117).
    #[serde(default)]
    pub non_finite_ranges: u64,
}

/// The estimated trajectory of a run, one pose per scan.
#[must_use]
pub fn estimated_trajectory(records: &[StepRecord]) -> Vec<StampedPose> {
    records.iter().map(|r| StampedPose::new(r.timestamp, r.robot)).collect()
}

/// The odometry poses at the scans (odometry frame: the estimate's frame at the first scan).
#[must_use]
pub fn odometry_trajectory(records: &[StepRecord]) -> Vec<StampedPose> {
    records
        .iter()
        .filter_map(|r| r.odometry_pose.map(|p| StampedPose::new(r.timestamp, p)))
        .collect()
}

/// The reference poses at the scans.
#[must_use]
pub fn reference_trajectory(records: &[StepRecord]) -> Vec<StampedPose> {
    records.iter().filter_map(|r| r.reference.map(|p| StampedPose::new(r.timestamp, p))).collect()
}

/// The segments of a map as an io [`MapSnapshot`] (other feature kinds are left out). A
/// feature covariance that is not positive semi-definite is kept as is, so that writing the
/// snapshot fails and names the segment.
///
/// # Errors
/// [`PipelineError::Estimator`] (its geometry error) for a non-finite frame or extent.
pub fn map_snapshot(features: &[MapFeature], timestamp: f64) -> Result<MapSnapshot, PipelineError> {
    let mut segments = Vec::with_capacity(features.len());
    for f in features.iter().filter(|f| f.kind == FeatureKind::Segment) {
        let (a, b) = f.extent.unwrap_or((0.0, 0.0));
        let segment = Segment::new(f.world_from_feature, a, b)
            .map_err(|e| PipelineError::Estimator(e.into()))?;
        let covariance = f.cov.fixed_view::<2, 2>(0, 0).into_owned();
        segments.push(MapSegment { id: f.id.0, segment, covariance });
    }
    Ok(MapSnapshot { timestamp, segments })
}

fn ate(estimate: &[StampedPose], reference: &[StampedPose]) -> Option<AteReport> {
    let config = AteConfig { tolerance: 1e-6, alignment: AteAlignment::FirstPose };
    absolute_trajectory_error(estimate, reference, &config).ok()
}

fn relations(
    trajectory: &[StampedPose],
    rel: &[Relation],
) -> Result<Option<RelationsSummary>, PipelineError> {
    let config = RelationsConfig::default();
    let (res, unmatched) = relation_residuals(trajectory, rel, &config)?;
    if res.is_empty() {
        return Ok(None);
    }
    let report = report_from_residuals(&res, rel.len(), unmatched, config.tolerance);
    Ok(Some(RelationsSummary::from(&report)))
}

impl RunSummary {
    /// The summary of `result`, with the relations metric when `relations` are given (the
    /// Kümmerle et al. files; relation timestamps matched to the scans within 1e-4 s).
    ///
    /// # Errors
    /// [`PipelineError::Eval`] for a non-finite pose or relation.
    pub fn new(
        result: &RunResult,
        relations_file: Option<&[Relation]>,
    ) -> Result<Self, PipelineError> {
        let records = &result.records;
        let estimate = estimated_trajectory(records);
        let odometry = odometry_trajectory(records);
        let reference = reference_trajectory(records);
        let updates: Vec<&StepRecord> = records.iter().filter(|r| r.updated).collect();
        let log_duration_s = match (records.first(), records.last()) {
            (Some(a), Some(b)) => b.timestamp - a.timestamp,
            _ => 0.0,
        };
        let wall = result.wall_s.max(1e-9);
        let (rel, rel_odo) = match relations_file {
            Some(rel) => (relations(&estimate, rel)?, relations(&odometry, rel)?),
            None => (None, None),
        };
        let ate_report = ate(&estimate, &reference);
        let nees: Vec<f64> = records.iter().filter_map(|r| r.nees).collect();
        let nees_summary = if nees.is_empty() {
            None
        } else {
            let bound = single_run_bound(3, 0.95).unwrap_or(f64::NAN);
            let p = Percentiles::of(nees.iter().copied());
            Some(NeesSummary {
                steps: nees.len(),
                mean: p.mean,
                median: p.p50,
                bound_95: bound,
                fraction_above: nees.iter().filter(|&&v| v > bound).count() as f64
                    / nees.len() as f64,
                last: nees[nees.len() - 1],
            })
        };
        let pairings = result.info.beam_labels.then(|| PairingSummary {
            labelled: records.iter().map(|r| r.labelled).sum(),
            paired: records.iter().map(|r| r.paired).sum(),
            mismatched: records.iter().map(|r| r.mismatched).sum(),
            missed: records.iter().map(|r| r.missed).sum::<usize>()
                - records.iter().map(|r| r.recovered).sum::<usize>(),
            fused: records.iter().map(|r| r.fused).sum(),
        });
        Ok(Self {
            dataset: result.info.name.clone(),
            source: result.info.kind.clone(),
            estimator: result.estimator.clone(),
            associator: result.associator.clone(),
            scans: records.len(),
            updates: updates.len(),
            features: result.features.len(),
            state_dim: result.state_dim,
            observations: records.iter().map(|r| r.observations).sum(),
            paired: records.iter().map(|r| r.paired).sum(),
            added: records.iter().map(|r| r.added).sum(),
            wall_s: result.wall_s,
            slam_s: records.iter().map(|r| r.step_ms).sum::<f64>() / 1e3,
            front_end_s: records.iter().map(|r| r.front_end_ms).sum::<f64>() / 1e3,
            estimator_s: records
                .iter()
                .map(|r| (r.step_ms - r.front_end_ms - r.extract_ms).max(0.0))
                .sum::<f64>()
                / 1e3,
            log_duration_s,
            realtime_factor: log_duration_s / wall,
            scans_per_s: records.len() as f64 / wall,
            step_ms: Percentiles::of(records.iter().map(|r| r.step_ms)),
            extract_ms: Percentiles::of(updates.iter().map(|r| r.extract_ms)),
            update_ms: Percentiles::of(updates.iter().map(|r| r.update_ms)),
            odometry_path_m: odometry
                .windows(2)
                .map(|w| (w[1].pose.translation() - w[0].pose.translation()).norm())
                .sum(),
            relations: rel,
            relations_odometry: rel_odo,
            reference: if reference.is_empty() { None } else { result.info.reference },
            ate_rmse: ate_report.as_ref().map(|a| a.translational_rmse),
            odometry_ate_rmse: ate(&odometry, &reference).map(|a| a.translational_rmse),
            final_position_error: records.iter().rev().find_map(|r| {
                r.reference.map(|t| (r.robot.translation() - t.translation()).norm())
            }),
            ate: ate_report,
            anees: nees_summary.map(|n| n.mean),
            nees: nees_summary,
            pairings,
            covariance_health: result.health.clone(),
            odometry: result.odometry,
            front_end: result.front_end,
            stopped: result.stopped.clone(),
            input_truncated: result.info.truncated.clone(),
            non_finite_ranges: result.non_finite_ranges,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let p = Percentiles::of((1..=100).map(f64::from));
        assert!((p.p50 - 50.0).abs() < 1e-12 && (p.p95 - 95.0).abs() < 1e-12);
        assert!((p.max - 100.0).abs() < 1e-12 && (p.mean - 50.5).abs() < 1e-12);
        let one = Percentiles::of([3.0, f64::NAN]);
        assert!((one.p50 - 3.0).abs() < 1e-12 && (one.p95 - 3.0).abs() < 1e-12);
        assert!(Percentiles::of([]).max.abs() < 1e-12);
    }
}
