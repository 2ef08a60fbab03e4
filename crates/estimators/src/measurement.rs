//! Measurement equations: the paper's implicit pairing constraint (Eqs. 8-11) and the
//! explicit form `z = ⊖x_R ⊕ x_F`, both linearised in the robot, feature and observation
//! perturbations with the same conventions, so that an EKF core can use either.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, Vector3};
use segslam_geometry::{
    FeatureKind, Observation, Pose2, angle_diff, pairing_constraint, pairing_rows,
};
use serde::{Deserialize, Serialize};

use crate::EstimatorError;

/// Which measurement equation an EKF linearises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MeasurementForm {
    /// The paper's implicit pairing constraint `h(z, x) = B_EF (⊖(x_R ⊕ z) ⊕ x_F) = 0`
    /// (Eqs. 8-10), linearised in the state and in the observation:
    /// `S = H_x P H_xᵀ + H_z R H_zᵀ`.
    #[default]
    Implicit,
    /// The explicit measurement `z = m(⊖x_R ⊕ x_F)`: the feature's location (oriented point),
    /// position (point) or supporting line `(ρ, φ)` (segment) in the robot frame, with the
    /// innovation `m(ẑ) − m(⊖x̂_R ⊕ x̂_F)` and the observation noise propagated to `m`.
    Explicit,
    /// Range and bearing: a point observation paired with a point (or oriented point) map
    /// feature is measured as `z = (r, b)`, the range and bearing of the feature from the
    /// robot, `h = (r̂ − r, wrap(b̂ − b))` ([`range_bearing_measurement`]); other pairings use
    /// the implicit form. The observation is a point whose covariance is the range-bearing
    /// noise propagated to `(x, y)` ([`crate::RangeBearing::observation`]); the model maps
    /// it back exactly, so `S = H_x P H_xᵀ + R_rb`.
    RangeBearing,
}

/// One pairing linearised: `h(p) ≈ h + H_R p_R + H_F p_F + H_E p_E`, where `h` is zero for
/// the true values. An EKF corrects with `p̂ = −W h`.
///
/// Matrices are padded: rows `0..dim` and the columns of each perturbation's dof are
/// meaningful, the rest is zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementLinearization {
    /// The dimension of `h` (1 to 3).
    pub dim: usize,
    /// `h` at the current estimate (angles wrapped): for the implicit form the pairing
    /// constraint `B_EF x̂_EF`, for the explicit form `m(⊖x̂_R ⊕ x̂_F) − m(ẑ)`.
    pub h: Vector3<f64>,
    /// `H_R = ∂h/∂p_R` (`dim x 3`).
    pub wrt_robot: Matrix3<f64>,
    /// `H_F = ∂h/∂p_F` (`dim x dof_F`).
    pub wrt_feature: Matrix3<f64>,
    /// `H_E = ∂h/∂p_E` (`dim x dof_E`), with respect to the observation's perturbation as
    /// given (its covariance is [`Observation::cov`]).
    pub wrt_observation: Matrix3<f64>,
    /// The observation noise mapped into `h`: `H_E R H_Eᵀ` (`dim x dim`, symmetric).
    pub noise: Matrix3<f64>,
}

/// Linearises the pairing of `observation` (seen from `base_from_robot`) with the map
/// feature `base_from_feature` of kind `feature_kind`, in any common base frame.
///
/// # Errors
/// [`EstimatorError::Geometry`] when the kinds cannot pair.
pub fn linearize_pairing(
    form: MeasurementForm,
    base_from_robot: &Pose2,
    observation: &Observation,
    base_from_feature: &Pose2,
    feature_kind: FeatureKind,
) -> Result<MeasurementLinearization, EstimatorError> {
    let range_bearing = form == MeasurementForm::RangeBearing
        && observation.kind == FeatureKind::Point
        && matches!(feature_kind, FeatureKind::Point | FeatureKind::OrientedPoint);
    let (dim, h, wrt_robot, wrt_feature, wrt_observation) = match form {
        _ if range_bearing => {
            let l = range_bearing_measurement(
                base_from_robot,
                &observation.robot_from_feature,
                base_from_feature,
                feature_kind,
            )?;
            (l.dim, l.h, l.wrt_robot, l.wrt_feature, l.wrt_observation)
        }
        MeasurementForm::Implicit | MeasurementForm::RangeBearing => {
            let l = pairing_constraint(
                base_from_robot,
                &observation.robot_from_feature,
                observation.kind,
                base_from_feature,
                feature_kind,
            )?;
            (l.rows, l.h, l.wrt_robot, l.wrt_feature, l.wrt_observation)
        }
        MeasurementForm::Explicit => {
            let l = explicit_measurement(
                base_from_robot,
                &observation.robot_from_feature,
                observation.kind,
                base_from_feature,
                feature_kind,
            )?;
            (l.dim, l.h, l.wrt_robot, l.wrt_feature, l.wrt_observation)
        }
    };
    let noise = wrt_observation * observation.cov * wrt_observation.transpose();
    Ok(MeasurementLinearization {
        dim,
        h,
        wrt_robot,
        wrt_feature,
        wrt_observation,
        noise: 0.5 * (noise + noise.transpose()),
    })
}

/// The explicit measurement function `m` of a location in the robot frame, for a pairing
/// of the given kinds, and its Jacobian `∂m/∂x` (padded `dim x 3`).
///
/// - segment: the supporting line `(ρ, φ)` in the robot frame, `ρ = −x sin φ + y cos φ` the
///   signed distance from the robot's origin to the line, along the line's normal
///   `(−sin φ, cos φ)`;
/// - otherwise the rows of `(x, y, θ)` that the pairing fixes ([`pairing_rows`]).
fn explicit_function(
    x: &Pose2,
    rows: &[usize],
    segment: bool,
) -> (usize, Vector3<f64>, Matrix3<f64>) {
    if segment {
        let (s, c) = x.theta.sin_cos();
        let m = Vector3::new(-x.x * s + x.y * c, x.theta, 0.0);
        let mut j = Matrix3::zeros();
        j[(0, 0)] = -s;
        j[(0, 1)] = c;
        j[(0, 2)] = -x.x * c - x.y * s;
        j[(1, 2)] = 1.0;
        (2, m, j)
    } else {
        let v = x.to_vector();
        let mut m = Vector3::zeros();
        let mut j = Matrix3::zeros();
        for (i, &r) in rows.iter().enumerate() {
            m[i] = v[r];
            j[(i, r)] = 1.0;
        }
        (rows.len(), m, j)
    }
}

/// The explicit measurement equation `z = m(⊖x_R ⊕ x_F)` linearised (see
/// [`MeasurementForm::Explicit`]); `h = m(x̂_RF) − m(ẑ)`, angle rows wrapped.
///
/// With `x_RF = ⊖(x̂_R ⊕ d_R) ⊕ x̂_F ⊕ d_F` and `x_RE = ẑ ⊕ d_E`:
/// `∂x_RF/∂d_R = −J1⊕{0, x̂_RF}`, `∂x_RF/∂d_F = J2⊕{x̂_RF, 0}`, `∂x_RE/∂d_E = J2⊕{ẑ, 0}`,
/// each then multiplied by `∂m/∂x` and bound (`Bᵀ`). Segments pair modulo π: when the
/// directions differ by more than π/2 the observation's frame is turned by π first
/// (`d_E' = diag(−1, −1, 1) d_E`), as in the implicit form.
///
/// # Errors
/// [`EstimatorError::Geometry`] when the kinds cannot pair.
pub fn explicit_measurement(
    base_from_robot: &Pose2,
    robot_from_obs: &Pose2,
    observed: FeatureKind,
    base_from_feature: &Pose2,
    map: FeatureKind,
) -> Result<ExplicitLinearization, EstimatorError> {
    let rows = pairing_rows(observed, map)?;
    let segment = observed == FeatureKind::Segment && map == FeatureKind::Segment;
    let robot_from_feature = base_from_robot.between(base_from_feature);
    let turn = Pose2::new(0.0, 0.0, PI);
    let flipped =
        segment && angle_diff(robot_from_feature.theta, robot_from_obs.theta).abs() > FRAC_PI_2;
    let z = if flipped { robot_from_obs.compose(&turn) } else { *robot_from_obs };

    let (dim, m_pred, dm_pred) = explicit_function(&robot_from_feature, rows, segment);
    let (_, m_obs, dm_obs) = explicit_function(&z, rows, segment);
    let angle_row = if segment { Some(1) } else { rows.iter().position(|&r| r == 2) };
    let mut h = m_pred - m_obs;
    if let Some(a) = angle_row {
        h[a] = angle_diff(m_pred[a], m_obs[a]);
    }
    let d_r = -Pose2::IDENTITY.j_compose_wrt_first(&robot_from_feature);
    let d_f = robot_from_feature.j_compose_wrt_second();
    let mut d_e = z.j_compose_wrt_second();
    if flipped {
        d_e *= turn.j_transfer();
    }
    Ok(ExplicitLinearization {
        dim,
        h,
        wrt_robot: FeatureKind::Robot.bind_columns(&(dm_pred * d_r)),
        wrt_feature: map.bind_columns(&(dm_pred * d_f)),
        wrt_observation: observed.bind_columns(&(-(dm_obs * d_e))),
        flipped,
    })
}

/// Range and bearing `m(x) = (√(x² + y²), atan2(y, x))` of a location in the robot frame and
/// its Jacobian `∂m/∂(x, y, θ)` (padded `2 x 3`), or `None` at range zero.
fn polar(x: &Pose2) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let r2 = x.x * x.x + x.y * x.y;
    let r = r2.sqrt();
    if !(r > 1e-9 && r.is_finite()) {
        return None;
    }
    let m = Vector3::new(r, x.y.atan2(x.x), 0.0);
    let mut j = Matrix3::zeros();
    j[(0, 0)] = x.x / r;
    j[(0, 1)] = x.y / r;
    j[(1, 0)] = -x.y / r2;
    j[(1, 1)] = x.x / r2;
    Some((m, j))
}

/// The range-bearing measurement (see [`MeasurementForm::RangeBearing`]) of a map point
/// `base_from_feature` (kind `map`: a point or an oriented point) from the robot, against the
/// observed point `robot_from_obs` (its `x`, `y` in the robot frame), linearised:
/// `h = (r̂ − r, wrap(b̂ − b))` with `(r̂, b̂)` of `x̂_RF = ⊖x̂_R ⊕ x̂_F` and `(r, b)` of `ẑ`;
/// the Jacobians as in [`explicit_measurement`] with `m` the polar coordinates.
///
/// # Errors
/// [`EstimatorError::Unsupported`] when the predicted or the observed range is zero (the
/// bearing is undefined there); [`EstimatorError::Geometry`] for a map kind that is not a
/// point.
pub fn range_bearing_measurement(
    base_from_robot: &Pose2,
    robot_from_obs: &Pose2,
    base_from_feature: &Pose2,
    map: FeatureKind,
) -> Result<ExplicitLinearization, EstimatorError> {
    pairing_rows(FeatureKind::Point, map)?;
    let zero_range = |what: &str| EstimatorError::Unsupported {
        estimator: "the range-bearing measurement",
        what: format!("{what} at range zero (its bearing is undefined)"),
    };
    let robot_from_feature = base_from_robot.between(base_from_feature);
    let z = Pose2::new(robot_from_obs.x, robot_from_obs.y, 0.0);
    let (m_pred, dm_pred) = polar(&robot_from_feature).ok_or_else(|| zero_range("a map point"))?;
    let (m_obs, dm_obs) = polar(&z).ok_or_else(|| zero_range("an observed point"))?;
    let h = Vector3::new(m_pred[0] - m_obs[0], angle_diff(m_pred[1], m_obs[1]), 0.0);
    let d_r = -Pose2::IDENTITY.j_compose_wrt_first(&robot_from_feature);
    let d_f = robot_from_feature.j_compose_wrt_second();
    let d_e = z.j_compose_wrt_second();
    Ok(ExplicitLinearization {
        dim: 2,
        h,
        wrt_robot: FeatureKind::Robot.bind_columns(&(dm_pred * d_r)),
        wrt_feature: map.bind_columns(&(dm_pred * d_f)),
        wrt_observation: FeatureKind::Point.bind_columns(&(-(dm_obs * d_e))),
        flipped: false,
    })
}

/// The explicit measurement linearised (padded like [`MeasurementLinearization`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExplicitLinearization {
    /// The dimension of `h`.
    pub dim: usize,
    /// `h = m(x̂_RF) − m(ẑ)`, angle rows wrapped.
    pub h: Vector3<f64>,
    /// `∂h/∂p_R` (`dim x 3`).
    pub wrt_robot: Matrix3<f64>,
    /// `∂h/∂p_F` (`dim x dof_F`).
    pub wrt_feature: Matrix3<f64>,
    /// `∂h/∂p_E` (`dim x dof_E`).
    pub wrt_observation: Matrix3<f64>,
    /// Whether the observed segment's frame was turned by π.
    pub flipped: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use segslam_geometry::wrap_angle;

    const STEP: f64 = 1e-6;

    /// Central differences of `f` (angle rows wrapped) at zero perturbation of size `n`.
    fn numeric(f: &dyn Fn(&[f64]) -> Vector3<f64>, n: usize, angle_rows: &[usize]) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(3, n);
        for k in 0..n {
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            a[k] = STEP;
            b[k] = -STEP;
            let d = f(&a) - f(&b);
            for i in 0..3 {
                let di = if angle_rows.contains(&i) { wrap_angle(d[i]) } else { d[i] };
                j[(i, k)] = di / (2.0 * STEP);
            }
        }
        j
    }

    fn close(
        analytic: &Matrix3<f64>,
        numeric: &DMatrix<f64>,
        rows: usize,
        cols: usize,
        what: &str,
    ) {
        for i in 0..rows {
            for j in 0..cols {
                let (a, n) = (analytic[(i, j)], numeric[(i, j)]);
                assert!((a - n).abs() <= 1e-6 * (1.0 + n.abs()), "{what} ({i},{j}): {a} vs {n}");
            }
        }
    }

    fn perturbed(x: &Pose2, kind: FeatureKind, p: &[f64]) -> Pose2 {
        let mut v = Vector3::zeros();
        v.as_mut_slice()[..p.len()].copy_from_slice(p);
        x.compose(&Pose2::from_vector(&kind.differential(&v)))
    }

    /// `h` recomputed from scratch with perturbed inputs, through the public function.
    fn h_of(
        robot: &Pose2,
        obs: &Pose2,
        ok: FeatureKind,
        feat: &Pose2,
        fk: FeatureKind,
        flipped: bool,
    ) -> Vector3<f64> {
        // Recompute m directly so that the test does not trust the implementation's flip.
        let rows = pairing_rows(ok, fk).expect("pairs");
        let segment = ok == FeatureKind::Segment;
        let z = if flipped { obs.compose(&Pose2::new(0.0, 0.0, PI)) } else { *obs };
        let (_, mp, _) = explicit_function(&robot.between(feat), rows, segment);
        let (_, mo, _) = explicit_function(&z, rows, segment);
        let mut h = mp - mo;
        let a = if segment { Some(1) } else { rows.iter().position(|&r| r == 2) };
        if let Some(a) = a {
            h[a] = angle_diff(mp[a], mo[a]);
        }
        h
    }

    fn check_case(robot: Pose2, obs: Pose2, ok: FeatureKind, feat: Pose2, fk: FeatureKind) {
        let l = explicit_measurement(&robot, &obs, ok, &feat, fk).expect("pairs");
        let angle_rows: &[usize] = if ok == FeatureKind::Segment {
            &[1]
        } else if l.dim == 3 {
            &[2]
        } else {
            &[]
        };
        let fl = l.flipped;
        let nr = numeric(
            &|p| h_of(&perturbed(&robot, FeatureKind::Robot, p), &obs, ok, &feat, fk, fl),
            3,
            angle_rows,
        );
        close(&l.wrt_robot, &nr, l.dim, 3, "explicit H_R");
        let nf = numeric(
            &|p| h_of(&robot, &obs, ok, &perturbed(&feat, fk, p), fk, fl),
            fk.dof(),
            angle_rows,
        );
        close(&l.wrt_feature, &nf, l.dim, fk.dof(), "explicit H_F");
        let ne = numeric(
            &|p| h_of(&robot, &perturbed(&obs, ok, p), ok, &feat, fk, fl),
            ok.dof(),
            angle_rows,
        );
        close(&l.wrt_observation, &ne, l.dim, ok.dof(), "explicit H_E");
    }

    #[test]
    fn explicit_jacobians_match_finite_differences() {
        use FeatureKind as K;
        let robots = [Pose2::new(0.3, -1.2, 0.4), Pose2::new(-2.0, 5.0, 3.1), Pose2::IDENTITY];
        for robot in robots {
            let e = Pose2::new(2.0, 1.0, 0.3);
            let f = robot.compose(&e).compose(&Pose2::new(0.05, -0.02, 0.03));
            check_case(robot, e, K::OrientedPoint, f, K::OrientedPoint);
            let ep = Pose2::new(1.5, -0.7, 0.0);
            let fp = robot.compose(&ep).compose(&Pose2::new(0.04, 0.03, 1.0));
            check_case(robot, ep, K::Point, fp, K::Point);
            check_case(robot, ep, K::Point, fp, K::OrientedPoint);
            // Segments, same direction and opposite direction (flip).
            let es = Pose2::new(1.0, 2.0, 0.2);
            let fs = robot.compose(&es).compose(&Pose2::new(0.7, 0.02, 0.01));
            check_case(robot, es, K::Segment, fs, K::Segment);
            let fs_back = fs.compose(&Pose2::new(0.0, 0.0, PI));
            check_case(robot, es, K::Segment, fs_back, K::Segment);
        }
    }

    #[test]
    fn range_bearing_jacobians_match_finite_differences() {
        use FeatureKind as K;
        let h = |r: &Pose2, z: &Pose2, f: &Pose2, k: K| {
            range_bearing_measurement(r, z, f, k).expect("not at range zero").h
        };
        let robots = [Pose2::new(0.3, -1.2, 0.4), Pose2::new(-2.0, 5.0, 3.1), Pose2::IDENTITY];
        // The last case puts the landmark behind the robot, where the bearing wraps.
        let seen = [Pose2::new(2.0, -1.0, 0.0), Pose2::new(-3.0, 1e-3, 0.0)];
        for robot in robots {
            for z in seen {
                for k in [K::Point, K::OrientedPoint] {
                    let f = robot.compose(&z).compose(&Pose2::new(0.05, -0.04, 0.7));
                    let l = range_bearing_measurement(&robot, &z, &f, k).expect("ok");
                    assert_eq!(l.dim, 2);
                    assert!(l.h[1].abs() < 0.1, "wrapped bearing innovation {}", l.h[1]);
                    let nr = numeric(&|p| h(&perturbed(&robot, K::Robot, p), &z, &f, k), 3, &[1]);
                    close(&l.wrt_robot, &nr, 2, 3, "range-bearing H_R");
                    let nf = numeric(&|p| h(&robot, &z, &perturbed(&f, k, p), k), k.dof(), &[1]);
                    close(&l.wrt_feature, &nf, 2, k.dof(), "range-bearing H_F");
                    let ne = numeric(&|p| h(&robot, &perturbed(&z, K::Point, p), &f, k), 2, &[1]);
                    close(&l.wrt_observation, &ne, 2, 2, "range-bearing H_E");
                }
            }
        }
        let e = range_bearing_measurement(&robots[0], &seen[0], &robots[0], K::Point);
        assert!(matches!(e, Err(EstimatorError::Unsupported { .. })), "{e:?}");
        let e = range_bearing_measurement(&robots[0], &seen[0], &robots[1], K::Segment);
        assert!(matches!(e, Err(EstimatorError::Geometry(_))), "{e:?}");
    }

    #[test]
    fn explicit_segment_flip_gives_the_same_constraint() {
        let robot = Pose2::new(1.0, 0.5, 0.3);
        let e = Pose2::new(2.0, 1.0, 1.2);
        let f = robot.compose(&e).compose(&Pose2::new(-0.4, 0.03, -0.02));
        let seg = FeatureKind::Segment;
        let a = explicit_measurement(&robot, &e, seg, &f, seg).expect("pairs");
        let b = explicit_measurement(&robot, &e.compose(&Pose2::new(0.0, 0.0, PI)), seg, &f, seg)
            .expect("pairs");
        assert!(!a.flipped && b.flipped);
        assert!((a.h - b.h).norm() < 1e-12, "{} vs {}", a.h, b.h);
        assert!((a.wrt_robot - b.wrt_robot).norm() < 1e-12);
        // The observation's own perturbation (dy, dθ) changes the sign of dy when its frame
        // is reversed.
        assert!((a.wrt_observation.column(0) + b.wrt_observation.column(0)).norm() < 1e-12);
        assert!((a.wrt_observation.column(1) - b.wrt_observation.column(1)).norm() < 1e-12);
    }

    #[test]
    fn both_forms_agree_at_first_order_for_an_oriented_point() {
        // With a perfect observation both constraints vanish, and their S matrices describe
        // the same information: hᵀ S⁻¹ h agrees to first order for a small error.
        let robot = Pose2::new(0.5, 0.2, 0.1);
        let truth = Pose2::new(3.0, 1.0, 0.5);
        let z = robot.between(&truth).compose(&Pose2::new(0.01, -0.02, 0.005));
        let obs = Observation::oriented_point(&z, &Matrix3::identity().scale(1e-3)).expect("ok");
        let k = FeatureKind::OrientedPoint;
        let mut nis = [0.0; 2];
        for (i, form) in [MeasurementForm::Implicit, MeasurementForm::Explicit].iter().enumerate() {
            let l = linearize_pairing(*form, &robot, &obs, &truth, k).expect("pairs");
            let s =
                l.noise + l.wrt_robot * Matrix3::identity().scale(1e-3) * l.wrt_robot.transpose();
            nis[i] = l.h.dot(&s.cholesky().expect("pd").solve(&l.h));
        }
        assert!((nis[0] - nis[1]).abs() < 0.05 * nis[0], "{nis:?}");
    }
}
