//! Simulated wheel odometry: a systematic (calibration) error plus random noise drawn from
//! [`OdometryNoise`].
//!
//! For each true increment `u = (dx, dy, dθ)` between consecutive ground-truth samples (in
//! the robot frame at the first of them), travelled distance `d = ‖(dx, dy)‖`, the odometry
//! reports
//!
//! ```text
//! u_sys  = ((1 + s_d) dx, (1 + s_d) dy, (1 + s_θ) dθ + b d)        systematic part
//! u_meas = u_sys + ε,    ε ~ N(0, Q(u)),  Q = OdometryNoise::covariance(u)
//! odom_k = odom_(k−1) ⊕ u_meas
//! ```
//!
//! with the distance scale error `s_d` (the paper's uncalibrated B21r: about 6 %), the rotation
//! scale error `s_θ` and the heading drift `b` (rad/m, a wheel-diameter mismatch). The noise
//! is drawn once per odometry message, so an estimator that composes the messages with the
//! same `OdometryNoise` and no systematic error sees exactly the simulated random error (the
//! test `odometry_error_matches_its_propagated_covariance` checks this by Monte Carlo).

use nalgebra::{SymmetricEigen, Vector3};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use segslam_geometry::{Odometry, OdometryNoise, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::error::check_range;
use crate::trajectory::TimedPose;

/// The odometry model: systematic errors and the random noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryConfig {
    /// Random noise per message (its covariance model).
    pub noise: OdometryNoise,
    /// Relative error of the reported distance: `0.06` reports 6 % more than travelled.
    pub distance_scale_error: f64,
    /// Relative error of the reported rotation.
    pub rotation_scale_error: f64,
    /// Systematic heading change per metre travelled (rad/m): the robot seems to curve.
    pub heading_drift_per_meter: f64,
    /// The odometry pose of the first message; `None` puts it at the true start pose (the
    /// odometry frame is then the world frame).
    pub start_pose: Option<Pose2>,
}

impl OdometryConfig {
    /// Perfect odometry: no noise, no systematic error.
    #[must_use]
    pub fn exact() -> Self {
        Self {
            noise: OdometryNoise::constant([0.0; 3]),
            distance_scale_error: 0.0,
            rotation_scale_error: 0.0,
            heading_drift_per_meter: 0.0,
            start_pose: None,
        }
    }

    /// The random noise of a calibrated differential-drive robot at 20 Hz (steps of about
    /// 2.5 cm and 1.4°), and no systematic error. Per message: 10 % of the distance along the
    /// motion, 5 % across it, 0.05 rad per metre and 5 % of the rotation in heading, a floor
    /// of `1e-8` per component. Over a 100 m straight drive in 4000 such steps the heading
    /// error grows to about `σ = 0.05 · 0.025 · √4000 ≈ 0.08 rad` (4.5°) and the distance
    /// error to about 16 cm: the order of the drift of the paper's robots after calibration.
    #[must_use]
    pub fn calibrated() -> Self {
        Self {
            noise: OdometryNoise {
                distance_fraction: 0.10,
                lateral_fraction: 0.05,
                heading_per_meter: 0.05,
                heading_fraction: 0.05,
                translation_per_radian: 0.0,
                floor: [1e-8, 1e-8, 1e-8],
            },
            ..Self::exact()
        }
    }

    /// [`calibrated`](Self::calibrated) noise plus the systematic error of an uncalibrated
    /// robot, after the paper's B21r ("not calibrated, with approximate errors of 6 %",
    /// Section 4): 6 % distance scale error, 2 % rotation scale error and a drift of
    /// 0.5°/m.
    #[must_use]
    pub fn uncalibrated() -> Self {
        Self {
            distance_scale_error: 0.06,
            rotation_scale_error: 0.02,
            heading_drift_per_meter: 0.5f64.to_radians(),
            ..Self::calibrated()
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the first bad parameter, or the noise model's error.
    pub fn validate(&self) -> Result<(), SimError> {
        self.noise.validate()?;
        check_range("distance_scale_error", self.distance_scale_error, -0.5, 0.5, "[-0.5, 0.5]")?;
        check_range("rotation_scale_error", self.rotation_scale_error, -0.5, 0.5, "[-0.5, 0.5]")?;
        check_range(
            "heading_drift_per_meter",
            self.heading_drift_per_meter,
            -1.0,
            1.0,
            "[-1, 1] rad/m",
        )?;
        if let Some(p) = self.start_pose
            && !p.is_finite()
        {
            return Err(SimError::Config {
                what: "odometry start_pose",
                value: f64::NAN,
                range: "finite",
            });
        }
        Ok(())
    }

    /// The systematic part of the reported increment for a true increment `u`.
    #[must_use]
    pub fn systematic(&self, u: &Pose2) -> Pose2 {
        let d = u.x.hypot(u.y);
        let scale = 1.0 + self.distance_scale_error;
        Pose2::new(
            scale * u.x,
            scale * u.y,
            (1.0 + self.rotation_scale_error) * u.theta + self.heading_drift_per_meter * d,
        )
    }
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self::calibrated()
    }
}

/// A sample of `N(0, q)` for a symmetric positive semi-definite `q` (negative eigenvalues from
/// rounding are clamped to zero).
pub(crate) fn sample_gaussian3(
    q: &nalgebra::Matrix3<f64>,
    rng: &mut (impl Rng + ?Sized),
) -> Vector3<f64> {
    let n = Vector3::new(
        rng.sample::<f64, _>(StandardNormal),
        rng.sample::<f64, _>(StandardNormal),
        rng.sample::<f64, _>(StandardNormal),
    );
    if q.iter().all(|v| *v == 0.0) {
        return Vector3::zeros();
    }
    let eig = SymmetricEigen::new(*q);
    let scaled = Vector3::from_fn(|i, _| eig.eigenvalues[i].max(0.0).sqrt() * n[i]);
    eig.eigenvectors * scaled
}

/// The odometry messages for a ground-truth trajectory: one message per sample, at the
/// sample's time, holding the odometry pose ([`OdometryReading::Pose`]).
///
/// # Errors
/// As [`OdometryConfig::validate`].
pub fn simulate_odometry(
    truth: &[TimedPose],
    config: &OdometryConfig,
    rng: &mut (impl Rng + ?Sized),
) -> Result<Vec<Odometry>, SimError> {
    let poses = odometry_poses(truth, config, rng)?;
    Ok(truth
        .iter()
        .zip(poses)
        .map(|(t, pose)| Odometry { timestamp: t.timestamp, reading: OdometryReading::Pose(pose) })
        .collect())
}

/// The odometry pose at every ground-truth sample.
pub(crate) fn odometry_poses(
    truth: &[TimedPose],
    config: &OdometryConfig,
    rng: &mut (impl Rng + ?Sized),
) -> Result<Vec<Pose2>, SimError> {
    config.validate()?;
    let Some(first) = truth.first() else {
        return Ok(Vec::new());
    };
    let mut pose = config.start_pose.unwrap_or(first.pose);
    let mut out = Vec::with_capacity(truth.len());
    out.push(pose);
    for w in truth.windows(2) {
        let u = w[0].pose.between(&w[1].pose);
        let noise = sample_gaussian3(&config.noise.covariance(&u), rng);
        let sys = config.systematic(&u);
        let measured = Pose2::new(sys.x + noise.x, sys.y + noise.y, sys.theta + noise.z);
        pose = pose.compose(&measured);
        out.push(pose);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector2};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use segslam_geometry::{Gaussian, chi2_quantile};

    use crate::trajectory::{TrajectoryConfig, follow_route};

    fn pose_of(o: &Odometry) -> Pose2 {
        match o.reading {
            OdometryReading::Pose(p) => p,
            OdometryReading::Increment(_) => unreachable!("the simulator reports poses"),
        }
    }

    fn square_route() -> Vec<TimedPose> {
        let route = [
            Vector2::new(0.0, 0.0),
            Vector2::new(4.0, 0.0),
            Vector2::new(4.0, 3.0),
            Vector2::new(0.0, 3.0),
        ];
        follow_route(&route, &TrajectoryConfig::indoor(), 0.0).expect("route").poses
    }

    #[test]
    fn exact_odometry_is_the_truth_and_systematic_errors_scale_it() {
        let truth = square_route();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let odo = simulate_odometry(&truth, &OdometryConfig::exact(), &mut rng).expect("ok");
        assert_eq!(odo.len(), truth.len());
        for (o, t) in odo.iter().zip(&truth) {
            assert!((pose_of(o).to_vector() - t.pose.to_vector()).norm() < 1e-9);
            assert!((o.timestamp - t.timestamp).abs() < 1e-12);
        }
        // 6 % distance scale error on a straight line: 6 % longer.
        let line = follow_route(
            &[Vector2::new(0.0, 0.0), Vector2::new(10.0, 0.0)],
            &TrajectoryConfig::indoor(),
            0.0,
        )
        .expect("route")
        .poses;
        let config = OdometryConfig { distance_scale_error: 0.06, ..OdometryConfig::exact() };
        let odo = simulate_odometry(&line, &config, &mut rng).expect("ok");
        let end = pose_of(odo.last().expect("messages"));
        assert!((end.x - 10.6).abs() < 1e-9 && end.y.abs() < 1e-9);
        // A drift of 1°/m turns the heading by 10° over 10 m.
        let config = OdometryConfig { heading_drift_per_meter: 1f64.to_radians(), ..config };
        let odo = simulate_odometry(&line, &config, &mut rng).expect("ok");
        let end = pose_of(odo.last().expect("messages"));
        assert!((end.theta - 10f64.to_radians()).abs() < 1e-9);
        // A given start pose moves the odometry frame.
        let start = Pose2::new(100.0, -5.0, 1.0);
        let config = OdometryConfig { start_pose: Some(start), ..OdometryConfig::exact() };
        let odo = simulate_odometry(&line, &config, &mut rng).expect("ok");
        let end = pose_of(odo.last().expect("messages"));
        let expected = start.compose(&Pose2::new(10.0, 0.0, 0.0));
        assert!((end.to_vector() - expected.to_vector()).norm() < 1e-9);
    }

    /// The random part is what `OdometryNoise` says: composing the messages' covariances along
    /// the path (first order) predicts the spread of the end pose. NEES over 400 runs within
    /// the two-sided 99 % bounds of its mean (3 dof).
    #[test]
    fn odometry_error_matches_its_propagated_covariance() {
        let truth = square_route();
        let config = OdometryConfig::calibrated();
        // Propagated covariance of the end pose, in the world frame.
        let mut belief = Gaussian::new(truth[0].pose, Matrix3::zeros()).expect("gaussian");
        for w in truth.windows(2) {
            let u = w[0].pose.between(&w[1].pose);
            let step = Gaussian::new(u, config.noise.covariance(&u)).expect("gaussian");
            belief = Gaussian::new(belief.compose(&step).mean, belief.compose(&step).cov)
                .expect("gaussian");
        }
        let end_truth = truth.last().expect("samples").pose;
        let runs = 400;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut sum = 0.0;
        for _ in 0..runs {
            let odo = simulate_odometry(&truth, &config, &mut rng).expect("ok");
            let end = pose_of(odo.last().expect("messages"));
            let g = Gaussian::new(end_truth, belief.cov).expect("gaussian");
            sum += g.mahalanobis_squared(&end).expect("positive definite");
        }
        let mean = sum / runs as f64;
        let dof = 3.0 * runs as f64;
        let lo = chi2_quantile(dof, 0.005).expect("quantile") / runs as f64;
        let hi = chi2_quantile(dof, 0.995).expect("quantile") / runs as f64;
        assert!(lo < mean && mean < hi, "mean NEES {mean} outside [{lo}, {hi}]");
    }

    #[test]
    fn bad_configs_are_refused() {
        let bad = OdometryConfig { distance_scale_error: f64::NAN, ..OdometryConfig::exact() };
        assert!(matches!(
            bad.validate(),
            Err(SimError::Config { what: "distance_scale_error", .. })
        ));
        let mut noise = OdometryConfig::calibrated();
        noise.noise.distance_fraction = -1.0;
        assert!(matches!(noise.validate(), Err(SimError::Geometry(_))));
    }
}
