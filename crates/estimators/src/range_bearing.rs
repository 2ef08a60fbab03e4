//! Point landmarks seen by a range-bearing sensor (laser beacons, radar, a camera with
//! depth): the observation type and the EKF configuration that measures them as range and
//! bearing.
//!
//! A range-bearing observation `(r, b)` with noise `R_rb = diag(σ_r², σ_b²)` enters every
//! estimator as an [`Observation`] of kind [`FeatureKind::Point`](segslam_geometry::FeatureKind::Point)
//! at `(r cos b, r sin b)` whose covariance is `R_rb` propagated to `(x, y)`,
//! `J R_rb Jᵀ` with `J = ∂(x, y)/∂(r, b)`. Unpaired observations become point features
//! (SPMap points, 2 dof) by the usual Eqs. 13-14, which with this covariance are exactly the
//! linearised inverse range-bearing model. Pairings are linearised by
//! [`MeasurementForm::RangeBearing`]: the innovation is `(r̂ − r, wrap(b̂ − b))` with
//! covariance `H P Hᵀ + R_rb`, so association gates and NIS are those of the range-bearing
//! sensor, and the angle is wrapped. The segment path is untouched: segments pair by the
//! implicit constraint under the same configuration.
//!
//! ```
//! use segslam_association::KnownCorrespondences;
//! use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, RangeBearing};
//! use segslam_geometry::{nalgebra::Matrix3, Gaussian, Pose2};
//!
//! let sensor = RangeBearing::new(0.05, 0.01)?;
//! let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
//! let mut ekf = GlobalEkf::new(EkfConfig::range_bearing_known(), &start)?;
//! ekf.update(&[sensor.observation(5.0, 0.3, Some(42))?], &KnownCorrespondences)?;
//! ekf.predict(&Pose2::new(0.5, 0.0, 0.0), &Matrix3::from_diagonal_element(1e-4))?;
//! let report = ekf.update(&[sensor.observation(4.52, 0.33, Some(42))?], &KnownCorrespondences)?;
//! assert_eq!(report.paired.len(), 1);
//! assert_eq!(report.nis_dof, 2);
//! assert_eq!(ekf.state_dim(), 5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use nalgebra::{Matrix2, Vector2};
use segslam_geometry::Observation;
use serde::{Deserialize, Serialize};

use crate::{EkfConfig, EstimatorError, MeasurementForm};

/// A range-bearing sensor's noise: what turns `(range, bearing)` readings into observations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeBearing {
    /// Range standard deviation `σ_r` (m).
    pub range_sd: f64,
    /// Bearing standard deviation `σ_b` (rad).
    pub bearing_sd: f64,
}

impl RangeBearing {
    /// A sensor with these standard deviations.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] unless both are finite and positive (a zero deviation
    /// makes the innovation covariance singular for an exactly known map).
    pub fn new(range_sd: f64, bearing_sd: f64) -> Result<Self, EstimatorError> {
        for (what, v) in [("range_sd", range_sd), ("bearing_sd", bearing_sd)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(EstimatorError::Config {
                    what,
                    value: v.to_string(),
                    why: "must be finite and positive",
                });
            }
        }
        Ok(Self { range_sd, bearing_sd })
    }

    /// `R_rb = diag(σ_r², σ_b²)`.
    #[must_use]
    pub fn covariance(&self) -> Matrix2<f64> {
        Matrix2::new(self.range_sd * self.range_sd, 0.0, 0.0, self.bearing_sd * self.bearing_sd)
    }

    /// The point observation of a reading `(range, bearing)` (robot frame), with the true
    /// landmark id if known: at `(r cos b, r sin b)`, covariance `J R_rb Jᵀ`.
    ///
    /// # Errors
    /// [`EstimatorError::NonFinite`] for a non-finite reading, [`EstimatorError::Config`]
    /// for a range that is not positive.
    pub fn observation(
        &self,
        range: f64,
        bearing: f64,
        id: Option<u64>,
    ) -> Result<Observation, EstimatorError> {
        for (what, v) in [("range", range), ("bearing", bearing)] {
            if !v.is_finite() {
                return Err(EstimatorError::NonFinite { what, value: v });
            }
        }
        if range <= 0.0 {
            return Err(EstimatorError::Config {
                what: "range",
                value: range.to_string(),
                why: "a range-bearing reading needs a positive range",
            });
        }
        let (s, c) = bearing.sin_cos();
        let j = Matrix2::new(c, -range * s, s, range * c);
        let cov = j * self.covariance() * j.transpose();
        let cov = 0.5 * (cov + cov.transpose());
        let obs = Observation::point(&Vector2::new(range * c, range * s), &cov)?;
        Ok(match id {
            Some(id) => obs.with_id(id),
            None => obs,
        })
    }
}

impl EkfConfig {
    /// The EKF for range-bearing point landmarks: [`robust`](Self::robust) with
    /// [`MeasurementForm::RangeBearing`] and the duplicate guard at `α = 0.99999`. The guard
    /// matters here as for segments: a gate at `α = 0.95` rejects 5 % of correct pairings,
    /// and without the guard each of them becomes a second copy of its landmark (on the
    /// first lap of `RbSimConfig::standard(3)` with 120 landmarks, NN maps 264 landmarks for
    /// 103 seen). At the robust preset's 0.999, 1 rejected pairing in 1000 still gets
    /// through: on the 200-landmark 2-lap run (19 287 observations) NN and JCBB mapped 191
    /// and 190 landmarks for 168 seen; at 0.99999 both map exactly the 168
    /// (`docs/performance.md`). Landmarks closer than the guard's width (about 5 standard
    /// deviations of the innovation) are merged; the simulator keeps them 0.5 m apart, 7
    /// standard deviations of its 5 cm / 0.5° sensor at 6 m. With known correspondences the
    /// guard only loses landmarks: use [`range_bearing_known`](Self::range_bearing_known).
    #[must_use]
    pub fn range_bearing() -> Self {
        Self {
            measurement: MeasurementForm::RangeBearing,
            new_feature_confidence: Some(0.99999),
            ..Self::robust()
        }
    }

    /// [`range_bearing`](Self::range_bearing) without the duplicate guard, for known
    /// correspondences: every unpaired observation becomes a landmark (the standard EKF-SLAM,
    /// paper Eq. 13).
    #[must_use]
    pub fn range_bearing_known() -> Self {
        Self { measurement: MeasurementForm::RangeBearing, ..Self::paper() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linearize_pairing;
    use segslam_geometry::{FeatureKind, Pose2};

    #[test]
    fn the_model_gives_back_the_range_bearing_noise() {
        let sensor = RangeBearing::new(0.05, 0.02).expect("valid");
        let robot = Pose2::new(1.0, -2.0, 0.7);
        for (r, b) in [(3.0, 0.4), (0.5, -2.9), (12.0, std::f64::consts::PI)] {
            let obs = sensor.observation(r, b, Some(1)).expect("valid");
            let feature = robot.compose(&obs.robot_from_feature);
            let l = linearize_pairing(
                MeasurementForm::RangeBearing,
                &robot,
                &obs,
                &feature,
                FeatureKind::Point,
            )
            .expect("pairs");
            assert_eq!(l.dim, 2);
            assert!(l.h.norm() < 1e-12, "{}", l.h);
            let r_rb = sensor.covariance();
            for i in 0..2 {
                for k in 0..2 {
                    let want = r_rb[(i, k)];
                    assert!((l.noise[(i, k)] - want).abs() < 1e-12 * (1.0 + want), "{l:?}");
                }
            }
        }
    }

    #[test]
    fn segments_keep_the_implicit_form() {
        let seg =
            segslam_geometry::Segment::new(Pose2::new(1.0, 1.0, 0.3), -1.0, 1.0).expect("segment");
        let obs = Observation::segment(&seg, &Matrix2::identity().scale(1e-3)).expect("ok");
        let x = Pose2::new(0.2, 0.1, 0.05);
        let f = x.compose(&seg.frame()).compose(&Pose2::new(0.3, 0.01, 0.02));
        let k = FeatureKind::Segment;
        let a = linearize_pairing(MeasurementForm::RangeBearing, &x, &obs, &f, k).expect("ok");
        let b = linearize_pairing(MeasurementForm::Implicit, &x, &obs, &f, k).expect("ok");
        assert_eq!(a, b);
    }

    #[test]
    fn bad_readings_are_refused() {
        assert!(matches!(RangeBearing::new(0.0, 0.1), Err(EstimatorError::Config { .. })));
        let s = RangeBearing::new(0.1, 0.1).expect("valid");
        assert!(matches!(
            s.observation(f64::NAN, 0.0, None),
            Err(EstimatorError::NonFinite { .. })
        ));
        assert!(matches!(s.observation(-1.0, 0.0, None), Err(EstimatorError::Config { .. })));
    }
}
