//! The two state forms of the core ([`StateForm`]): what changes between SPMap perturbations
//! and the paper's additive world-frame errors. Everything else of the core (storage, the
//! batched correction, association) is the same; these are the Jacobians and the ways a
//! correction is applied that differ.
//!
//! With `x = x̂ ⊕ Bᵀ p` (perturbation) and `x = x̂ + e` (additive), `e ≈ J2⊕{x̂, 0} Bᵀ p` to
//! first order at the same estimate: a rotation by the element's heading. So at one
//! linearisation point the two forms are the same filter, and the additive Jacobians of a
//! measurement are the perturbation ones times that rotation's transpose
//! (`H_e = H_p ∂p/∂e`). They part when the estimate moves: an additive covariance stays in
//! the world's axes, a perturbation covariance moves with the element's frame (after a
//! correction it is read in the corrected frame, with no reset of the rotation); the
//! prediction's `F_x = J1⊕{x̂_R, û}` depends on the robot's estimated heading where the
//! perturbation form's transfer `J_û` does not. `docs/experiments.md` measures what that
//! does to Section 2.

use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, Pose2, wrap_angle};

use crate::{EstimatorError, StateForm};

/// `∂e/∂p` for an element of `kind` at `estimate`, padded `dof x dof`: `J2⊕{x̂, 0}` for the
/// robot, frames and oriented points, its `2 x 2` rotation for points. Orthogonal: its
/// transpose is `∂p/∂e`.
#[must_use]
pub(crate) fn additive_from_perturbation(kind: FeatureKind, estimate: &Pose2) -> Matrix3<f64> {
    let r = estimate.j_compose_wrt_second();
    match kind {
        FeatureKind::Point => {
            let mut m = r;
            m[(2, 2)] = 0.0;
            m
        }
        _ => r,
    }
}

/// Whether the additive form can hold an element of `kind`.
pub(crate) fn check_kind(form: StateForm, kind: FeatureKind) -> Result<(), EstimatorError> {
    if form == StateForm::Additive && kind == FeatureKind::Segment {
        return Err(EstimatorError::Unsupported {
            estimator: "the additive state form",
            what: "segments (a segment's symmetry along its line has no additive \
                   parameterisation: use the perturbation form)"
                .into(),
        });
    }
    Ok(())
}

/// The prediction's `(F_x, F_u Q F_uᵀ)` for the robot block: perturbation
/// `(J_û, J2⊕{⊖û, 0} Q J2⊕ᵀ)`, additive `(J1⊕{x̂_R, û}, J2⊕{x̂_R, û} Q J2⊕ᵀ)` (Eqs. 5-6).
#[must_use]
pub(crate) fn prediction(
    form: StateForm,
    robot: &Pose2,
    u: &Pose2,
    q: &Matrix3<f64>,
) -> (Matrix3<f64>, Matrix3<f64>) {
    match form {
        StateForm::Perturbation => {
            let rot = u.inverse().j_compose_wrt_second();
            (u.j_transfer(), rot * q * rot.transpose())
        }
        StateForm::Additive => {
            let fu = robot.j_compose_wrt_second();
            (robot.j_compose_wrt_first(u), fu * q * fu.transpose())
        }
    }
}

/// `x̂ ⊕ Bᵀ dp` (perturbation) or `x̂ + dp` on the element's rows, angle wrapped (additive).
pub(crate) fn apply(
    form: StateForm,
    estimate: &Pose2,
    kind: FeatureKind,
    dp: &[f64],
) -> Result<Pose2, EstimatorError> {
    match form {
        StateForm::Perturbation => Ok(segslam_geometry::apply_perturbation(estimate, kind, dp)?),
        StateForm::Additive => Ok(match kind {
            FeatureKind::Point => {
                Pose2::new(estimate.x + dp[0], estimate.y + dp[1], estimate.theta)
            }
            _ => Pose2::new(
                estimate.x + dp[0],
                estimate.y + dp[1],
                wrap_angle(estimate.theta + dp[2]),
            ),
        }),
    }
}

/// The additive Jacobians of a new feature `x_F = x_R ⊕ z` (Eqs. 13-14): `G_x` on the robot
/// (`dof_F x 3`, rows of `J1⊕{x̂_R, ẑ}`) and `G_z` on the observation's perturbation
/// (`dof_F x dof_E`, rows of `J2⊕{x̂_R, ẑ} J2⊕{ẑ, 0} B_Eᵀ`).
#[must_use]
pub(crate) fn additive_new_feature(
    robot: &Pose2,
    z: &Pose2,
    observed: FeatureKind,
    map: FeatureKind,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let rows = |m: Matrix3<f64>| -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for r in 0..map.dof() {
            out.set_row(r, &m.row(r));
        }
        out
    };
    let g_x = rows(robot.j_compose_wrt_first(z));
    let g_z =
        rows(observed.bind_columns(&(robot.j_compose_wrt_second() * z.j_compose_wrt_second())));
    (g_x, g_z)
}

/// The additive change of base `x'_E = ⊖x̂_R ⊕ x̂_E` (Eq. 29 in the paper's coordinates):
/// `(∂x'_E/∂x_R, ∂x'_E/∂x_E)`, rows and columns restricted to the element's dof.
#[must_use]
pub(crate) fn additive_base_change(
    robot: &Pose2,
    estimate: &Pose2,
    kind: FeatureKind,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let (a, b) = robot.j_between(estimate);
    let d = kind.dof();
    let mut wrt_robot = Matrix3::zeros();
    let mut wrt_self = Matrix3::zeros();
    for r in 0..d {
        wrt_robot.set_row(r, &a.row(r));
        for c in 0..d {
            wrt_self[(r, c)] = b[(r, c)];
        }
    }
    (wrt_robot, wrt_self)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const STEP: f64 = 1e-6;

    /// Central differences of `f` with respect to additive errors of size `n`.
    fn numeric(f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>, n: usize) -> Matrix3<f64> {
        let mut j = Matrix3::zeros();
        for k in 0..n {
            let mut e = Vector3::zeros();
            e[k] = STEP;
            let d = f(&e) - f(&-e);
            for i in 0..3 {
                let di = if i == 2 { wrap_angle(d[i]) } else { d[i] };
                j[(i, k)] = di / (2.0 * STEP);
            }
        }
        j
    }

    fn plus(x: &Pose2, e: &Vector3<f64>) -> Pose2 {
        Pose2::new(x.x + e[0], x.y + e[1], x.theta + e[2])
    }

    fn close(a: &Matrix3<f64>, b: &Matrix3<f64>, rows: usize, cols: usize, what: &str) {
        for i in 0..rows {
            for j in 0..cols {
                assert!(
                    (a[(i, j)] - b[(i, j)]).abs() <= 1e-6 * (1.0 + b[(i, j)].abs()),
                    "{what} ({i},{j}): {} vs {}",
                    a[(i, j)],
                    b[(i, j)]
                );
            }
        }
    }

    #[test]
    fn additive_jacobians_match_finite_differences() {
        let robots = [Pose2::new(0.3, -1.2, 0.4), Pose2::new(-2.0, 5.0, 3.1)];
        let u = Pose2::new(0.1, 0.02, -0.05);
        let z = Pose2::new(1.0, 1.0, 0.3);
        for robot in robots {
            // Prediction: x_R ⊕ u with respect to x_R and u.
            let (fx, _) = prediction(StateForm::Additive, &robot, &u, &Matrix3::zeros());
            let num = numeric(&|e| plus(&robot, e).compose(&u).to_vector(), 3);
            close(&fx, &num, 3, 3, "F_x");
            let fu = robot.j_compose_wrt_second();
            let num = numeric(&|e| robot.compose(&plus(&u, e)).to_vector(), 3);
            close(&fu, &num, 3, 3, "F_u");
            // New features: oriented point from oriented point, point from point.
            for (observed, map) in [
                (FeatureKind::OrientedPoint, FeatureKind::OrientedPoint),
                (FeatureKind::Point, FeatureKind::Point),
            ] {
                let z = if observed == FeatureKind::Point { Pose2::new(z.x, z.y, 0.0) } else { z };
                let (gx, gz) = additive_new_feature(&robot, &z, observed, map);
                let num = numeric(&|e| plus(&robot, e).compose(&z).to_vector(), 3);
                close(&gx, &num, map.dof(), 3, "G_x");
                // The observation's perturbation p_E: z = ẑ ⊕ Bᵀ p_E.
                let num = numeric(
                    &|p| {
                        let d = observed.differential(p);
                        robot.compose(&z.compose(&Pose2::from_vector(&d))).to_vector()
                    },
                    observed.dof(),
                );
                close(&gz, &num, map.dof(), observed.dof(), "G_z");
            }
            // The change of base.
            let e = Pose2::new(4.0, -1.0, 2.0);
            for kind in [FeatureKind::Robot, FeatureKind::OrientedPoint, FeatureKind::Point] {
                let (a, b) = additive_base_change(&robot, &e, kind);
                let num = numeric(&|d| plus(&robot, d).between(&e).to_vector(), 3);
                close(&a, &num, kind.dof(), 3, "base change wrt robot");
                let num = numeric(&|d| robot.between(&plus(&e, d)).to_vector(), kind.dof());
                close(&b, &num, kind.dof(), kind.dof(), "base change wrt element");
            }
        }
        // ∂e/∂p: x̂ ⊕ Bᵀ p against x̂ + e.
        let x = Pose2::new(1.0, 2.0, 0.7);
        for kind in [FeatureKind::Robot, FeatureKind::OrientedPoint, FeatureKind::Point] {
            let m = additive_from_perturbation(kind, &x);
            let num = numeric(
                &|p| {
                    let d = kind.differential(p);
                    let moved = x.compose(&Pose2::from_vector(&d));
                    moved.to_vector() - x.to_vector()
                },
                kind.dof(),
            );
            close(&m, &num, kind.dof(), kind.dof(), "∂e/∂p");
        }
    }

    #[test]
    fn segments_have_no_additive_form() {
        assert!(check_kind(StateForm::Additive, FeatureKind::Segment).is_err());
        assert!(check_kind(StateForm::Perturbation, FeatureKind::Segment).is_ok());
        assert!(check_kind(StateForm::Additive, FeatureKind::Point).is_ok());
    }
}
