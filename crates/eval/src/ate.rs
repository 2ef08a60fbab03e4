//! Absolute trajectory error (ATE): the distance between an estimated trajectory and a
//! reference trajectory, pose by pose, after an optional rigid alignment.
//!
//! Each estimated pose is matched to the reference pose nearest in time (within a tolerance).
//! The alignment `T` is one of: none (both trajectories already share a frame, e.g. a
//! simulation's world), the first matched pose (`T = ref_0 ⊕ est_0⁻¹`, the usual choice when
//! the estimator starts at the reference's first pose), or the SE(2) least-squares fit of the
//! positions (Umeyama 1991 without scale, in closed form for the plane:
//! `θ = atan2(Σ e × r, Σ e · r)` over centred positions). The errors are then
//! `e_i = ref_i⁻¹ ⊕ (T ⊕ est_i)`; the report gives the RMSE, mean, standard deviation and
//! maximum of `|t(e_i)|` (m) and of `|rot(e_i)|` (deg).

use segslam_geometry::{Pose2, angle_diff};
use serde::{Deserialize, Serialize};

use crate::EvalError;
use crate::relations::{ErrorStats, StampedPose, TimeIndex};

/// How the estimate is aligned to the reference before the errors are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AteAlignment {
    /// No alignment: the two trajectories are in the same frame.
    None,
    /// Align the first matched estimated pose onto its reference pose.
    FirstPose,
    /// The rigid (rotation + translation) least-squares fit of all matched positions.
    Se2,
}

/// Configuration of [`absolute_trajectory_error`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteConfig {
    /// Largest time difference (s) between an estimated pose and its reference pose.
    pub tolerance: f64,
    /// The alignment.
    pub alignment: AteAlignment,
}

impl Default for AteConfig {
    /// Tolerance 1e-4 s (poses at the same scan timestamps), SE(2) alignment.
    fn default() -> Self {
        Self { tolerance: 1e-4, alignment: AteAlignment::Se2 }
    }
}

/// The absolute trajectory error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AteReport {
    /// Estimated poses given.
    pub num_estimated: usize,
    /// Estimated poses matched to a reference pose.
    pub matched: usize,
    /// The alignment used.
    pub alignment: AteAlignment,
    /// The transform applied to the estimate (`reference_from_estimate`).
    pub reference_from_estimate: Pose2,
    /// Root mean square of `|t(e)|` (m).
    pub translational_rmse: f64,
    /// `|t(e)|` (m).
    pub translational: ErrorStats,
    /// Root mean square of `|rot(e)|` (deg).
    pub rotational_rmse_deg: f64,
    /// `|rot(e)|` (deg).
    pub rotational_deg: ErrorStats,
}

fn se2_fit(pairs: &[(Pose2, Pose2)]) -> Pose2 {
    let n = pairs.len() as f64;
    let (mut ex, mut ey, mut rx, mut ry) = (0.0, 0.0, 0.0, 0.0);
    for (e, r) in pairs {
        ex += e.x;
        ey += e.y;
        rx += r.x;
        ry += r.y;
    }
    let (ex, ey, rx, ry) = (ex / n, ey / n, rx / n, ry / n);
    let (mut dot, mut cross) = (0.0, 0.0);
    for (e, r) in pairs {
        let (a, b) = (e.x - ex, e.y - ey);
        let (c, d) = (r.x - rx, r.y - ry);
        dot += a * c + b * d;
        cross += a * d - b * c;
    }
    // A single pose or coincident positions leave the rotation free: use the headings then.
    let theta = if dot.abs() + cross.abs() > 1e-12 {
        cross.atan2(dot)
    } else {
        angle_diff(pairs[0].1.theta, pairs[0].0.theta)
    };
    let (s, c) = theta.sin_cos();
    Pose2::new(rx - (c * ex - s * ey), ry - (s * ex + c * ey), theta)
}

/// The absolute trajectory error of `estimate` against `reference` (see the module docs).
///
/// # Errors
/// [`EvalError::NonFinite`] for a non-finite pose, [`EvalError::Config`] for a bad
/// tolerance, [`EvalError::Empty`] when no estimated pose matches a reference pose.
pub fn absolute_trajectory_error(
    estimate: &[StampedPose],
    reference: &[StampedPose],
    config: &AteConfig,
) -> Result<AteReport, EvalError> {
    crate::relations::RelationsConfig { tolerance: config.tolerance }.validate()?;
    TimeIndex::new(estimate)?;
    let index = TimeIndex::new(reference)?;
    let pairs: Vec<(Pose2, Pose2)> = estimate
        .iter()
        .filter_map(|e| {
            index.nearest(e.timestamp, config.tolerance).map(|j| (e.pose, reference[j].pose))
        })
        .collect();
    let Some(first) = pairs.first() else {
        return Err(EvalError::Empty { what: "estimated poses matched to the reference" });
    };
    let transform = match config.alignment {
        AteAlignment::None => Pose2::IDENTITY,
        AteAlignment::FirstPose => first.1.compose(&first.0.inverse()),
        AteAlignment::Se2 => se2_fit(&pairs),
    };
    let errors: Vec<Pose2> = pairs.iter().map(|(e, r)| r.between(&transform.compose(e))).collect();
    let t = errors.iter().map(|e| e.translation().norm());
    let r = errors.iter().map(|e| e.theta.abs().to_degrees());
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (n, s) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x * x));
        (s / n as f64).sqrt()
    };
    Ok(AteReport {
        num_estimated: estimate.len(),
        matched: pairs.len(),
        alignment: config.alignment,
        reference_from_estimate: transform,
        translational_rmse: rms(&mut t.clone()),
        translational: ErrorStats::of(t),
        rotational_rmse_deg: rms(&mut r.clone()),
        rotational_deg: ErrorStats::of(r),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wiggly(n: usize) -> Vec<StampedPose> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                StampedPose::new(t, Pose2::new(t.cos() * 3.0 + t, (0.7 * t).sin() * 2.0, 0.3 * t))
            })
            .collect()
    }

    #[test]
    fn a_rigidly_moved_copy_aligns_to_zero_error() {
        let reference = wiggly(20);
        let offset = Pose2::new(4.0, -2.0, 2.5);
        let estimate: Vec<StampedPose> = reference
            .iter()
            .map(|p| StampedPose::new(p.timestamp, offset.compose(&p.pose)))
            .collect();
        for alignment in [AteAlignment::Se2, AteAlignment::FirstPose] {
            let cfg = AteConfig { alignment, ..AteConfig::default() };
            let rep = absolute_trajectory_error(&estimate, &reference, &cfg).unwrap();
            assert_eq!(rep.matched, 20);
            assert!(rep.translational_rmse < 1e-9, "{alignment:?}: {rep:?}");
            assert!(rep.rotational_deg.max < 1e-9);
            let back = rep.reference_from_estimate.compose(&offset);
            assert!(back.to_vector().norm() < 1e-9);
        }
        let cfg = AteConfig { alignment: AteAlignment::None, ..AteConfig::default() };
        let rep = absolute_trajectory_error(&estimate, &reference, &cfg).unwrap();
        assert!(rep.translational_rmse > 1.0);
    }

    #[test]
    fn a_constant_offset_without_alignment_is_measured_exactly() {
        let reference = wiggly(10);
        let estimate: Vec<StampedPose> = reference
            .iter()
            .map(|p| StampedPose::new(p.timestamp, p.pose.compose(&Pose2::new(0.3, 0.4, 0.01))))
            .collect();
        let cfg = AteConfig { alignment: AteAlignment::None, ..AteConfig::default() };
        let rep = absolute_trajectory_error(&estimate, &reference, &cfg).unwrap();
        assert!((rep.translational_rmse - 0.5).abs() < 1e-12);
        assert!((rep.translational.std).abs() < 1e-12);
        assert!((rep.rotational_rmse_deg - 0.01f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn no_overlap_in_time_is_an_error() {
        let reference = wiggly(3);
        let estimate: Vec<StampedPose> =
            reference.iter().map(|p| StampedPose::new(p.timestamp + 0.5, p.pose)).collect();
        let rep = absolute_trajectory_error(&estimate, &reference, &AteConfig::default());
        assert!(matches!(rep, Err(EvalError::Empty { .. })));
    }
}
