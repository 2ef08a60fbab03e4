//! The unobservable directions of SLAM and the two linearisations that keep them
//! ([`Linearization`]): first-estimates Jacobians (FEJ, Huang, Mourikis & Roumeliotis, ICRA
//! 2008) and the observability-constrained EKF (OC-EKF, IJRR 29(5), 2010). `docs/math.md`
//! section 12 derives them for every feature kind and both state forms.
//!
//! A rigid motion of the whole world, `g = (t, α)` applied on the left of every location,
//! changes no measurement (they are all relative), so it is unobservable: three directions,
//! two translations and the heading. Small, it moves an element at `x̂` by
//!
//! - additive errors: `e = [t + α J p̂; α]` with `J p̂ = (−ŷ, x̂)`: `N_E = [[I₂, J p̂], [0, 1]]`;
//! - SPMap perturbations: `p = B (⊖x̂ ⊕ g ⊕ x̂) ≈ B Ad(x̂⁻¹) g`: `N_E = B J_x̂` with
//!   `J_x̂ = Pose2::j_transfer` (the same matrix as the transfer of the prediction). For a
//!   segment `B` keeps the rows `(y, θ)`: a global motion along the segment's own line is
//!   part of its symmetry, not of its state (the bound-out row), so `N_E` is `2 x 3` and of
//!   rank 2: translations along the wall and across it, and the heading, all move the wall,
//!   but the first only within its line, which leaves `p` unchanged.
//!
//! The standard EKF linearises each step at its newest estimates, so the nullspace that the
//! prediction carries forward (at the estimate before the correction) is not the one the next
//! measurement's Jacobian annihilates (after it): the heading becomes spuriously observable.
//! Both fixes keep, per element, the point its nullspace is carried at (its *anchor*): the
//! robot's propagated estimate `x̂_R(k|k−1)`, a feature's first estimate. The prediction and
//! the new-feature Jacobian get the robot's correction since the anchor as a factor
//! `M_R = N_R(x̂_R) N_R(anchor)⁻¹` (for the additive form this turns `F_x = J1⊕{x̂_R(k|k), û}`
//! into FEJ's `J1⊕` with the translation `p̂(k+1|k) − p̂(k|k−1)`); FEJ evaluates each
//! measurement's Jacobian at the anchors, OC-EKF projects the current one,
//! `H* = H − H N (NᵀN)⁻¹ Nᵀ`. The innovation stays at the current estimates in both.

use nalgebra::{Matrix3, SMatrix};
use segslam_geometry::{FeatureKind, Pose2};
use serde::{Deserialize, Serialize};

use crate::StateForm;

/// Where an EKF evaluates its Jacobians (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Linearization {
    /// At the newest estimates, the standard EKF (the paper's).
    #[default]
    Standard,
    /// First-estimates Jacobians (FEJ-EKF): the robot's at its propagated estimate
    /// `x̂_R(k|k−1)`, every feature's at its first estimate; the prediction and the
    /// new-feature Jacobians with the robot's correction since its propagated estimate.
    FirstEstimates,
    /// The observability-constrained EKF (OC-EKF): the prediction and new features as
    /// [`FirstEstimates`](Self::FirstEstimates), every measurement's Jacobian at the newest
    /// estimates projected onto the complement of the carried nullspace (the smallest change
    /// in the Frobenius norm that makes it annihilate the three unobservable directions).
    ObservabilityConstrained,
}

impl Linearization {
    /// Whether the filter keeps anchors (everything but [`Standard`](Self::Standard)).
    #[must_use]
    pub fn keeps_anchors(self) -> bool {
        self != Self::Standard
    }
}

/// The unobservable directions of an element of `kind` at `x̂` (`dof x 3`, padded to 3 x 3;
/// the columns: world translation along x, along y, rotation about the world origin), in the
/// error coordinates of `form`.
#[must_use]
pub fn nullspace(form: StateForm, kind: FeatureKind, estimate: &Pose2) -> Matrix3<f64> {
    let full = match form {
        StateForm::Perturbation => estimate.j_transfer(),
        StateForm::Additive => {
            Matrix3::new(1.0, 0.0, -estimate.y, 0.0, 1.0, estimate.x, 0.0, 0.0, 1.0)
        }
    };
    let mut out = Matrix3::zeros();
    for (i, &r) in kind.binding_rows().iter().enumerate() {
        out.set_row(i, &full.row(r));
    }
    out
}

/// `M_R = N_R(x̂_R) N_R(anchor)⁻¹`: the robot's correction since its anchor, as the factor
/// that carries the anchored nullspace to the current estimate (the identity when the two
/// are equal). `N_R` is invertible in both forms.
#[must_use]
pub fn robot_anchor_map(form: StateForm, current: &Pose2, anchor: &Pose2) -> Matrix3<f64> {
    let at = nullspace(form, FeatureKind::Robot, current);
    let from = nullspace(form, FeatureKind::Robot, anchor);
    // N_R is unimodular (a rotation, or a unit upper triangle, times a shear): invertible.
    at * from.try_inverse().unwrap_or_else(Matrix3::identity)
}

/// OC-EKF's projection of one pairing's Jacobian `[H_R, H_F]` (`dim x (3 + dof)`, padded
/// blocks) onto the complement of `N = [N_R; N_F]`: `H* = H − H N (NᵀN)⁻¹ Nᵀ`, returned as
/// the two blocks again. `NᵀN` is positive definite since `N_R` is invertible.
#[must_use]
pub fn project_out(
    wrt_robot: &Matrix3<f64>,
    wrt_feature: &Matrix3<f64>,
    dof: usize,
    n_robot: &Matrix3<f64>,
    n_feature: &Matrix3<f64>,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let [r, f] = project_blocks([(wrt_robot, n_robot, 3), (wrt_feature, n_feature, dof)]);
    (r, f)
}

/// The same projection for any two blocks `(H_i, N_i, dof_i)` of a row set (a shape
/// constraint between two features has no robot block): `H* = H − H N (NᵀN)⁺ Nᵀ`, with the
/// pseudo-inverse, since two features alone may leave a direction out of `N` (two parallel
/// walls: a translation along both moves neither's state).
#[must_use]
pub fn project_blocks(blocks: [(&Matrix3<f64>, &Matrix3<f64>, usize); 2]) -> [Matrix3<f64>; 2] {
    let mut h = SMatrix::<f64, 3, 6>::zeros();
    let mut n = SMatrix::<f64, 6, 3>::zeros();
    for (b, (hb, nb, dof)) in blocks.iter().enumerate() {
        for c in 0..*dof {
            h.set_column(3 * b + c, &hb.column(c));
            n.set_row(3 * b + c, &nb.row(c));
        }
    }
    let ntn = n.transpose() * n;
    let scale = ntn.norm().max(f64::MIN_POSITIVE);
    let Ok(inv) = ntn.pseudo_inverse(1e-12 * scale) else {
        return [*blocks[0].0, *blocks[1].0];
    };
    let projected = h - h * n * inv * n.transpose();
    let mut out = [Matrix3::zeros(); 2];
    for (b, (_, _, dof)) in blocks.iter().enumerate() {
        for c in 0..*dof {
            out[b].set_column(c, &projected.column(3 * b + c));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::state_form::additive_from_perturbation;
    use crate::measurement::{MeasurementForm, linearize_pairing};
    use nalgebra::Vector3;
    use segslam_geometry::Observation;

    const STEP: f64 = 1e-6;

    /// The error of `moved` against `estimate` in `form`'s coordinates (`dof` rows).
    fn error(form: StateForm, kind: FeatureKind, estimate: &Pose2, moved: &Pose2) -> Vector3<f64> {
        match form {
            StateForm::Additive => {
                let d = moved.to_vector() - estimate.to_vector();
                let d = Vector3::new(d[0], d[1], segslam_geometry::wrap_angle(d[2]));
                let mut out = Vector3::zeros();
                for (i, &r) in kind.binding_rows().iter().enumerate() {
                    out[i] = d[r];
                }
                out
            }
            StateForm::Perturbation => {
                let d = estimate.between(moved).to_vector();
                let mut out = Vector3::zeros();
                for (i, &r) in kind.binding_rows().iter().enumerate() {
                    out[i] = d[r];
                }
                out
            }
        }
    }

    /// A small world motion `g`: translation `(gx, gy)` then rotation `a`, as a pose.
    fn motion(g: &Vector3<f64>) -> Pose2 {
        Pose2::new(g[0], g[1], g[2])
    }

    #[test]
    fn the_nullspace_is_the_derivative_of_a_world_motion() {
        let poses = [Pose2::new(0.3, -1.2, 0.4), Pose2::new(-2.0, 5.0, 3.1)];
        for form in [StateForm::Additive, StateForm::Perturbation] {
            for kind in [
                FeatureKind::Robot,
                FeatureKind::OrientedPoint,
                FeatureKind::Point,
                FeatureKind::Segment,
            ] {
                if form == StateForm::Additive && kind == FeatureKind::Segment {
                    continue;
                }
                for x in &poses {
                    let n = nullspace(form, kind, x);
                    for k in 0..3 {
                        let mut g = Vector3::zeros();
                        g[k] = STEP;
                        let plus = error(form, kind, x, &motion(&g).compose(x));
                        let minus = error(form, kind, x, &motion(&-g).compose(x));
                        for r in 0..kind.dof() {
                            let num = (plus[r] - minus[r]) / (2.0 * STEP);
                            assert!(
                                (num - n[(r, k)]).abs() < 1e-6,
                                "{form:?} {kind:?} ({r},{k}): {num} vs {}",
                                n[(r, k)]
                            );
                        }
                    }
                }
            }
        }
    }

    /// Every pairing's Jacobian annihilates the world motions at the point it is evaluated
    /// at: the invariance FEJ relies on.
    #[test]
    fn pairing_jacobians_annihilate_the_nullspace_at_their_own_point() {
        let robot = Pose2::new(1.0, -0.5, 0.7);
        let cases = [
            (FeatureKind::OrientedPoint, Pose2::new(3.0, 1.0, -0.4)),
            (FeatureKind::Point, Pose2::new(2.0, 2.5, 0.0)),
            (FeatureKind::Segment, Pose2::new(2.0, 3.0, 0.3)),
        ];
        for (kind, feature) in cases {
            // Off the true relative location, except for the implicit segment pairing, which
            // annihilates a segment's nullspace only where it is zero (`first_estimates_
            // observation` in the filter): checked along its line, 0.7 m from F's origin.
            let off = if kind == FeatureKind::Segment {
                Pose2::new(0.7, 0.0, 0.0)
            } else {
                Pose2::new(0.01, -0.02, 0.01)
            };
            let z = robot.between(&feature).compose(&off);
            let z = if kind == FeatureKind::Point { Pose2::new(z.x, z.y, 0.0) } else { z };
            let obs = Observation {
                kind,
                robot_from_feature: z,
                cov: Matrix3::identity() * 1e-4,
                extent: None,
                id: None,
            };
            for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
                let l = linearize_pairing(form, &robot, &obs, &feature, kind).expect("pairs");
                for state in [StateForm::Perturbation, StateForm::Additive] {
                    if state == StateForm::Additive && kind == FeatureKind::Segment {
                        continue;
                    }
                    let (mut hr, mut hf) = (l.wrt_robot, l.wrt_feature);
                    if state == StateForm::Additive {
                        hr *= additive_from_perturbation(FeatureKind::Robot, &robot).transpose();
                        hf *= additive_from_perturbation(kind, &feature).transpose();
                    }
                    let hn = hr * nullspace(state, FeatureKind::Robot, &robot)
                        + hf * nullspace(state, kind, &feature);
                    if kind == FeatureKind::Segment && form == MeasurementForm::Implicit {
                        // Off the line, the bound-out slide leaks in: not annihilated.
                        let skew = Observation {
                            robot_from_feature: robot
                                .between(&feature)
                                .compose(&Pose2::new(0.7, 0.05, 0.1)),
                            ..obs
                        };
                        let l =
                            linearize_pairing(form, &robot, &skew, &feature, kind).expect("pairs");
                        let hn = l.wrt_robot * nullspace(state, FeatureKind::Robot, &robot)
                            + l.wrt_feature * nullspace(state, kind, &feature);
                        assert!(hn.amax() > 1e-3, "the slide leaks in off the line: {hn}");
                    }
                    for r in 0..l.dim {
                        for c in 0..3 {
                            assert!(hn[(r, c)].abs() < 1e-12, "{kind:?} {form:?} {state:?}: {hn}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_anchor_map_carries_the_nullspace_and_the_projection_annihilates_it() {
        let anchor = Pose2::new(1.0, 2.0, 0.3);
        let current = Pose2::new(1.2, 1.9, 0.35);
        for form in [StateForm::Additive, StateForm::Perturbation] {
            let m = robot_anchor_map(form, &current, &anchor);
            let carried = m * nullspace(form, FeatureKind::Robot, &anchor);
            assert!((carried - nullspace(form, FeatureKind::Robot, &current)).norm() < 1e-12);
        }
        let feature = Pose2::new(4.0, -1.0, 1.0);
        let hr = Matrix3::new(0.1, -0.9, 0.4, 0.7, 0.2, -1.1, 0.0, 0.0, 0.0);
        let hf = Matrix3::new(-0.3, 0.8, 0.0, 0.5, -0.6, 0.0, 0.0, 0.0, 0.0);
        let nr = nullspace(StateForm::Perturbation, FeatureKind::Robot, &anchor);
        let nf = nullspace(StateForm::Perturbation, FeatureKind::Segment, &feature);
        let (pr, pf) = project_out(&hr, &hf, 2, &nr, &nf);
        assert!((pr * nr + pf * nf).norm() < 1e-12);
        // Already annihilating: unchanged.
        let (qr, qf) = project_out(&pr, &pf, 2, &nr, &nf);
        assert!((qr - pr).norm() < 1e-12 && (qf - pf).norm() < 1e-12);
    }

    /// With `segment_jacobians_on_line` the standard filter's segment pairing annihilates
    /// the world motions at the current estimates for an observation off the map line (a
    /// non-zero innovation), with the same innovation; without it, it does not.
    #[test]
    fn segment_jacobians_on_the_line_annihilate_the_nullspace_at_any_innovation() {
        use crate::filter::{BasePolicy, SpMapFilter};
        use crate::{EkfConfig, Linearization};
        use nalgebra::{Matrix2, Matrix3};
        use segslam_geometry::{Gaussian, Segment};
        let start =
            Gaussian::new(Pose2::new(0.5, -0.2, 0.3), Matrix3::identity() * 1e-3).expect("valid");
        let mut lin = Vec::new();
        for on_line in [false, true] {
            let config = EkfConfig {
                segment_jacobians_on_line: on_line,
                ..EkfConfig::paper().with_linearization(Linearization::Standard)
            };
            let mut f = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
            let wall = Segment::new(Pose2::new(2.0, 1.0, 0.4), -1.5, 1.5).expect("segment");
            let cov = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
            f.augment(&Observation::segment(&wall, &cov).expect("obs")).expect("maps");
            f.predict(&Pose2::new(0.6, 0.1, -0.2), &(Matrix3::identity() * 1e-3)).expect("moves");
            let e = f.elements().iter().position(|e| e.is_feature()).expect("the wall");
            let el = f.elements()[e];
            // The wall seen from the moved robot, 0.6 m along it, 4 cm and 0.05 rad off.
            let seen =
                f.robot_estimate().between(&el.estimate).compose(&Pose2::new(0.6, 0.04, 0.05));
            let obs = Observation::segment(&Segment::new(seen, -1.0, 1.0).expect("seg"), &cov)
                .expect("obs");
            let l = f.linearize(&obs, e).expect("pairs");
            let form = StateForm::Perturbation;
            let hn = l.wrt_robot * nullspace(form, FeatureKind::Robot, &f.robot_estimate())
                + l.wrt_feature * nullspace(form, FeatureKind::Segment, &el.estimate);
            let leak = (0..l.dim).flat_map(|r| (0..3).map(move |c| (r, c)));
            let leak = leak.map(|(r, c)| hn[(r, c)].abs()).fold(0.0, f64::max);
            lin.push((l.h, leak));
        }
        let ((h_obs, leak_obs), (h_line, leak_line)) = (lin[0], lin[1]);
        assert!(leak_obs > 1e-3, "at the observation the slide leaks in: {leak_obs}");
        assert!(leak_line < 1e-12, "on the line nothing leaks in: {leak_line}");
        assert!((h_obs - h_line).amax() < 1e-15 && h_obs.amax() > 0.01, "{h_obs} vs {h_line}");
    }
}
