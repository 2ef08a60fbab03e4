//! The relations metric of Kümmerle et al. 2009, "On measuring the accuracy of SLAM
//! algorithms" (Autonomous Robots 27(4):387–407).
//!
//! A relation `(t1, t2, δ_gt)` is the ground-truth relative motion from the robot pose at `t1`
//! to the robot pose at `t2`, in the frame of the first pose: `δ = pose(t1)⁻¹ ⊕ pose(t2)`.
//! For an estimated trajectory, `δ_est = x̂(t1)⁻¹ ⊕ x̂(t2)` and the error of the relation is
//! `e = δ_est ⊖ δ_gt = δ_gt⁻¹ ⊕ δ_est`. Its translational part `|t(e)|` equals
//! `‖t(δ_est) − t(δ_gt)‖` (a rotation keeps lengths) and its rotational part is the wrapped
//! angle difference `θ(δ_est) − θ(δ_gt)`. The report gives, over the N matched relations, the
//! mean and standard deviation of `|t(e)|` (m), `|t(e)|²` (m²), `|rot(e)|` (deg) and
//! `rot(e)²` (deg²), and the maxima.
//!
//! The estimated poses must be given at the relation timestamps: each relation timestamp is
//! matched to the nearest trajectory timestamp within a tolerance (1e-4 s by default, the
//! dataset README's rule; mit-csail relation stamps have 5 decimals where the log has 6).
//! Relations with a timestamp that matches no pose are counted as unmatched and left out.
//!
//! ```
//! use segslam_eval::{Relation, RelationsConfig, StampedPose, evaluate_relations};
//! use segslam_geometry::Pose2;
//! let trajectory = vec![
//!     StampedPose::new(0.0, Pose2::new(0.0, 0.0, 0.0)),
//!     StampedPose::new(1.0, Pose2::new(1.1, 0.0, 0.0)),
//! ];
//! let relations = vec![Relation { t1: 0.0, t2: 1.0, delta: Pose2::new(1.0, 0.0, 0.0) }];
//! let report = evaluate_relations(&trajectory, &relations, &RelationsConfig::default())?;
//! assert_eq!(report.matched, 1);
//! assert!((report.translational.mean - 0.1).abs() < 1e-12);
//! # Ok::<(), segslam_eval::EvalError>(())
//! ```

use segslam_geometry::{Pose2, angle_diff};
use serde::{Deserialize, Serialize};

use crate::EvalError;

/// A pose at a time: one sample of a trajectory (a line of a TUM file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StampedPose {
    /// Time (s).
    pub timestamp: f64,
    /// The pose (`world_from_robot`, or `odom_from_robot` for dead reckoning).
    pub pose: Pose2,
}

impl StampedPose {
    /// A stamped pose.
    #[must_use]
    pub fn new(timestamp: f64, pose: Pose2) -> Self {
        Self { timestamp, pose }
    }
}

/// One ground-truth relation: the motion from the robot pose at `t1` to the one at `t2`,
/// expressed in the frame of the pose at `t1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Relation {
    /// Time of the first pose (s).
    pub t1: f64,
    /// Time of the second pose (s).
    pub t2: f64,
    /// `pose(t1)⁻¹ ⊕ pose(t2)` (m, m, rad).
    pub delta: Pose2,
}

/// How relations are matched to a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelationsConfig {
    /// Largest time difference (s) between a relation timestamp and the trajectory pose it is
    /// matched to. The datasets README checked every relation against the logs' scan
    /// timestamps at 1e-4 s.
    pub tolerance: f64,
}

impl Default for RelationsConfig {
    fn default() -> Self {
        Self { tolerance: 1e-4 }
    }
}

impl RelationsConfig {
    /// Checks the configuration.
    ///
    /// # Errors
    /// [`EvalError::Config`] unless the tolerance is finite and non-negative.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self.tolerance.is_finite() && self.tolerance >= 0.0 {
            Ok(())
        } else {
            Err(EvalError::Config {
                what: "tolerance",
                value: self.tolerance,
                expected: "a finite number >= 0 (seconds)",
            })
        }
    }
}

/// A trajectory sorted by time, for nearest-timestamp look-ups.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeIndex {
    /// `(timestamp, index into the original slice)`, sorted by timestamp (stable).
    sorted: Vec<(f64, usize)>,
}

impl TimeIndex {
    /// Indexes `trajectory` by time.
    ///
    /// # Errors
    /// [`EvalError::NonFinite`] for a non-finite timestamp or pose.
    pub fn new(trajectory: &[StampedPose]) -> Result<Self, EvalError> {
        for (index, p) in trajectory.iter().enumerate() {
            if !(p.timestamp.is_finite() && p.pose.is_finite()) {
                return Err(EvalError::NonFinite {
                    what: "trajectory pose",
                    index,
                    timestamp: p.timestamp,
                });
            }
        }
        let mut sorted: Vec<(f64, usize)> =
            trajectory.iter().enumerate().map(|(i, p)| (p.timestamp, i)).collect();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Self { sorted })
    }

    /// The index (into the indexed slice) of the sample nearest to `t`, if it lies within
    /// `tolerance`. Ties go to the earlier sample.
    #[must_use]
    pub fn nearest(&self, t: f64, tolerance: f64) -> Option<usize> {
        if !t.is_finite() {
            return None;
        }
        let k = self.sorted.partition_point(|(s, _)| *s < t);
        let mut best: Option<(f64, usize)> = None;
        for cand in [k.checked_sub(1), Some(k)].into_iter().flatten() {
            if let Some(&(s, i)) = self.sorted.get(cand) {
                let d = (s - t).abs();
                if d <= tolerance && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, i));
                }
            }
        }
        best.map(|(_, i)| i)
    }
}

/// The error of one matched relation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelationResidual {
    /// Index of the relation in its input.
    pub index: usize,
    /// The relation's first timestamp (s).
    pub t1: f64,
    /// The relation's second timestamp (s).
    pub t2: f64,
    /// `e = δ_gt⁻¹ ⊕ δ_est`.
    pub error: Pose2,
    /// `|t(e)|` (m).
    pub translational: f64,
    /// `|rot(e)|` (rad, from the wrapped angle difference).
    pub rotational: f64,
}

/// Mean, standard deviation and maximum of a list of non-negative values.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation (divided by N).
    pub std: f64,
    /// Maximum.
    pub max: f64,
}

impl ErrorStats {
    /// The statistics of `values` (all zero for an empty list).
    #[must_use]
    pub fn of(values: impl IntoIterator<Item = f64> + Clone) -> Self {
        let (mut n, mut sum, mut max) = (0usize, 0.0, 0.0f64);
        for v in values.clone() {
            n += 1;
            sum += v;
            max = max.max(v);
        }
        if n == 0 {
            return Self::default();
        }
        let mean = sum / n as f64;
        let var = values.into_iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
        Self { mean, std: var.sqrt(), max }
    }
}

/// The relations metric over one trajectory and one relations file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RelationsReport {
    /// Relations given.
    pub num_relations: usize,
    /// Relations whose two timestamps both matched a trajectory pose.
    pub matched: usize,
    /// Relations left out because a timestamp matched no pose within the tolerance.
    pub unmatched: usize,
    /// The matching tolerance used (s).
    pub tolerance: f64,
    /// `|t(e)|` (m).
    pub translational: ErrorStats,
    /// `|t(e)|²` (m²).
    pub translational_squared: ErrorStats,
    /// `|rot(e)|` (deg).
    pub rotational_deg: ErrorStats,
    /// `rot(e)²` (deg²).
    pub rotational_squared_deg2: ErrorStats,
}

impl std::fmt::Display for RelationsReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "relations: {} matched, {} unmatched of {} (tolerance {} s)",
            self.matched, self.unmatched, self.num_relations, self.tolerance
        )?;
        let rows = [
            ("translational |t(e)|", "m", &self.translational),
            ("translational |t(e)|^2", "m^2", &self.translational_squared),
            ("rotational |rot(e)|", "deg", &self.rotational_deg),
            ("rotational rot(e)^2", "deg^2", &self.rotational_squared_deg2),
        ];
        for (name, unit, s) in rows {
            writeln!(
                f,
                "  {name:<24} {:>10.4} ± {:>10.4} {unit:<5} (max {:.4})",
                s.mean, s.std, s.max
            )?;
        }
        Ok(())
    }
}

fn check_relations(relations: &[Relation]) -> Result<(), EvalError> {
    for (index, r) in relations.iter().enumerate() {
        if !(r.t1.is_finite() && r.t2.is_finite() && r.delta.is_finite()) {
            return Err(EvalError::NonFinite { what: "relation", index, timestamp: r.t1 });
        }
    }
    Ok(())
}

/// The error of every relation whose timestamps both match a pose of `trajectory`, and the
/// number of relations that did not match.
///
/// # Errors
/// [`EvalError::NonFinite`] for a non-finite pose, timestamp or relation;
/// [`EvalError::Config`] for a bad tolerance.
pub fn relation_residuals(
    trajectory: &[StampedPose],
    relations: &[Relation],
    config: &RelationsConfig,
) -> Result<(Vec<RelationResidual>, usize), EvalError> {
    config.validate()?;
    check_relations(relations)?;
    let index = TimeIndex::new(trajectory)?;
    let mut residuals = Vec::with_capacity(relations.len());
    let mut unmatched = 0;
    for (i, r) in relations.iter().enumerate() {
        let (Some(a), Some(b)) =
            (index.nearest(r.t1, config.tolerance), index.nearest(r.t2, config.tolerance))
        else {
            unmatched += 1;
            continue;
        };
        let delta_est = trajectory[a].pose.between(&trajectory[b].pose);
        let error = r.delta.between(&delta_est);
        residuals.push(RelationResidual {
            index: i,
            t1: r.t1,
            t2: r.t2,
            error,
            translational: (delta_est.translation() - r.delta.translation()).norm(),
            rotational: angle_diff(delta_est.theta, r.delta.theta).abs(),
        });
    }
    Ok((residuals, unmatched))
}

/// The relations metric of Kümmerle et al. 2009 (see the module docs).
///
/// # Errors
/// As [`relation_residuals`]; [`EvalError::Empty`] when no relation matched.
pub fn evaluate_relations(
    trajectory: &[StampedPose],
    relations: &[Relation],
    config: &RelationsConfig,
) -> Result<RelationsReport, EvalError> {
    let (residuals, unmatched) = relation_residuals(trajectory, relations, config)?;
    if residuals.is_empty() {
        return Err(EvalError::Empty { what: "matched relations" });
    }
    Ok(report_from_residuals(&residuals, relations.len(), unmatched, config.tolerance))
}

/// The report over already computed residuals.
#[must_use]
pub fn report_from_residuals(
    residuals: &[RelationResidual],
    num_relations: usize,
    unmatched: usize,
    tolerance: f64,
) -> RelationsReport {
    let t = residuals.iter().map(|r| r.translational);
    let r = residuals.iter().map(|r| r.rotational.to_degrees());
    RelationsReport {
        num_relations,
        matched: residuals.len(),
        unmatched,
        tolerance,
        translational: ErrorStats::of(t.clone()),
        translational_squared: ErrorStats::of(t.map(|v| v * v)),
        rotational_deg: ErrorStats::of(r.clone()),
        rotational_squared_deg2: ErrorStats::of(r.map(|v| v * v)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn traj(poses: &[(f64, f64, f64, f64)]) -> Vec<StampedPose> {
        poses.iter().map(|&(t, x, y, th)| StampedPose::new(t, Pose2::new(x, y, th))).collect()
    }

    #[test]
    fn perfect_trajectory_has_zero_error() {
        let truth = traj(&[(0.0, 0.0, 0.0, 0.3), (1.0, 1.0, 2.0, -2.0), (2.0, -3.0, 1.0, 3.1)]);
        let relations: Vec<Relation> = [(0, 1), (1, 2), (0, 2)]
            .iter()
            .map(|&(a, b)| Relation {
                t1: truth[a].timestamp,
                t2: truth[b].timestamp,
                delta: truth[a].pose.between(&truth[b].pose),
            })
            .collect();
        // The same trajectory in another world frame gives the same relations.
        let offset = Pose2::new(5.0, -7.0, 1.0);
        let moved: Vec<StampedPose> =
            truth.iter().map(|p| StampedPose::new(p.timestamp, offset.compose(&p.pose))).collect();
        let rep = evaluate_relations(&moved, &relations, &RelationsConfig::default()).unwrap();
        assert_eq!((rep.matched, rep.unmatched), (3, 0));
        assert!(rep.translational.max < 1e-12 && rep.rotational_deg.max < 1e-9);
    }

    #[test]
    fn known_errors_give_known_statistics() {
        // Two relations: one 0.1 m too long, one 0.3 m too long and 2 degrees off, across
        // the ±π seam (the wrapped difference must be used).
        let est = traj(&[(0.0, 0.0, 0.0, 0.0), (1.0, 1.1, 0.0, 0.0), (2.0, 0.0, 1.3, PI - 0.01)]);
        let d2 = 2f64.to_radians();
        let relations = vec![
            Relation { t1: 0.0, t2: 1.0, delta: Pose2::new(1.0, 0.0, 0.0) },
            Relation { t1: 0.0, t2: 2.0, delta: Pose2::new(0.0, 1.0, PI - 0.01 + d2) },
        ];
        let rep = evaluate_relations(&est, &relations, &RelationsConfig::default()).unwrap();
        assert!((rep.translational.mean - 0.2).abs() < 1e-12);
        assert!((rep.translational.std - 0.1).abs() < 1e-12);
        assert!((rep.translational.max - 0.3).abs() < 1e-12);
        assert!((rep.translational_squared.mean - 0.05).abs() < 1e-12);
        assert!((rep.rotational_deg.mean - 1.0).abs() < 1e-9);
        assert!((rep.rotational_deg.max - 2.0).abs() < 1e-9);
        assert!((rep.rotational_squared_deg2.mean - 2.0).abs() < 1e-9);
    }

    #[test]
    fn timestamps_match_within_the_tolerance_only() {
        let est = traj(&[(10.000_004, 0.0, 0.0, 0.0), (11.0, 1.0, 0.0, 0.0)]);
        let rel = |t1, t2| Relation { t1, t2, delta: Pose2::new(1.0, 0.0, 0.0) };
        let relations = vec![rel(10.00000, 11.00001), rel(10.0, 11.001), rel(9.0, 11.0)];
        let (res, unmatched) =
            relation_residuals(&est, &relations, &RelationsConfig::default()).unwrap();
        assert_eq!((res.len(), unmatched), (1, 2));
        assert_eq!(res[0].index, 0);
        let rep = evaluate_relations(&est, &relations[1..], &RelationsConfig::default());
        assert_eq!(rep, Err(EvalError::Empty { what: "matched relations" }));
    }

    #[test]
    fn nearest_picks_the_closest_sample_in_an_unsorted_trajectory() {
        let est = traj(&[(3.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0)]);
        let idx = TimeIndex::new(&est).unwrap();
        assert_eq!(idx.nearest(1.9, 0.5), Some(2));
        assert_eq!(idx.nearest(2.6, 0.5), Some(0));
        assert_eq!(idx.nearest(0.4, 0.5), None);
        assert_eq!(idx.nearest(f64::NAN, 0.5), None);
    }

    #[test]
    fn bad_input_is_reported() {
        let est = traj(&[(0.0, f64::NAN, 0.0, 0.0)]);
        let e = evaluate_relations(&est, &[], &RelationsConfig::default());
        assert!(matches!(e, Err(EvalError::NonFinite { what: "trajectory pose", .. })));
        let e = evaluate_relations(&[], &[], &RelationsConfig { tolerance: -1.0 });
        assert!(matches!(e, Err(EvalError::Config { what: "tolerance", .. })));
    }
}
