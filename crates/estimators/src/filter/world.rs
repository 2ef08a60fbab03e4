//! The filter's state seen from the world: the robot and every feature composed into the
//! world frame with their covariances in the perturbation form, whatever the state form.

use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, Gaussian, Pose2};

use super::{SpMapFilter, state_form};
use crate::checks::{perturbation_to_additive, symmetrize3};
use crate::frames::change_of_base;
use crate::{MapFeature, StateForm};

impl SpMapFilter {
    /// An element's (or the robot's, `e = None`) covariance block from the state form's
    /// errors to its perturbation: the identity for perturbations, `∂p/∂e (·) ∂p/∂eᵀ` for
    /// additive errors.
    pub(super) fn to_perturbation(
        &self,
        kind: FeatureKind,
        estimate: &Pose2,
        cov: &Matrix3<f64>,
    ) -> Matrix3<f64> {
        match self.config.state_form {
            StateForm::Perturbation => *cov,
            StateForm::Additive => {
                let a = state_form::additive_from_perturbation(kind, estimate).transpose();
                symmetrize3(&(a * cov * a.transpose()))
            }
        }
    }

    /// The robot in the world frame (through the world frame element if the base left the
    /// world), additive covariance.
    #[must_use]
    pub fn world_robot(&self) -> Gaussian<Pose2> {
        let prr = self.block(0, 3, 0, 3);
        if self.config.state_form == StateForm::Additive {
            return self.additive_world(&self.robot, FeatureKind::Robot, 0, &prr);
        }
        let (mean, cov) = match self.world_frame() {
            None => (self.robot, prr),
            Some(w) => {
                // x_WR = ⊖x_BW ⊕ x_BR: p_WR = p_R + A d_W, A = −J_{x̂_WR}.
                let bc = change_of_base(&w.estimate, &self.robot, FeatureKind::Robot);
                let a = bc.wrt_base;
                let prw = self.block(0, 3, w.offset, 3);
                let pww = self.block(w.offset, 3, w.offset, 3);
                let cov = prr + prw * a.transpose() + a * prw.transpose() + a * pww * a.transpose();
                (bc.new_from_element, cov)
            }
        };
        Gaussian { mean, cov: perturbation_to_additive(&mean, &symmetrize3(&cov)) }
    }

    /// The map features in the world frame with marginal perturbation covariances, in state
    /// order.
    #[must_use]
    pub fn world_features(&self) -> Vec<MapFeature> {
        let world = self.world_frame();
        self.elements
            .iter()
            .filter(|e| e.is_feature())
            .map(|e| {
                let d = e.kind.dof();
                let pff = self.block(e.offset, d, e.offset, d);
                if self.config.state_form == StateForm::Additive {
                    let g = self.additive_world(&e.estimate, e.kind, e.offset, &pff);
                    return MapFeature {
                        id: e.id,
                        kind: e.kind,
                        world_from_feature: g.mean,
                        cov: self.to_perturbation(e.kind, &g.mean, &g.cov),
                        extent: e.extent,
                        label: e.label,
                    };
                }
                let (world_from_feature, cov) = match world {
                    None => (e.estimate, pff),
                    Some(w) => {
                        let bc = change_of_base(&w.estimate, &e.estimate, e.kind);
                        let a = bc.wrt_base;
                        let pfw = self.block(e.offset, d, w.offset, 3);
                        let pww = self.block(w.offset, 3, w.offset, 3);
                        let cov = pff
                            + pfw * a.transpose()
                            + a * pfw.transpose()
                            + a * pww * a.transpose();
                        (bc.new_from_element, cov)
                    }
                };
                MapFeature {
                    id: e.id,
                    kind: e.kind,
                    world_from_feature,
                    cov: symmetrize3(&cov),
                    extent: e.extent,
                    label: e.label,
                }
            })
            .collect()
    }

    /// An element at `estimate` (kind `kind`, first row `offset`, covariance block `pee`) in
    /// the world frame with its additive covariance (`dof x dof`), through the world frame
    /// element if the base left the world: `x_WE = ⊖x_BW ⊕ x_BE`.
    fn additive_world(
        &self,
        estimate: &Pose2,
        kind: FeatureKind,
        offset: usize,
        pee: &Matrix3<f64>,
    ) -> Gaussian<Pose2> {
        let Some(w) = self.world_frame() else {
            return Gaussian { mean: *estimate, cov: *pee };
        };
        let d = kind.dof();
        let (a, b) = w.estimate.j_between(estimate);
        let mut b_e = Matrix3::zeros();
        for r in 0..3 {
            for c in 0..d {
                b_e[(r, c)] = b[(r, c)];
            }
        }
        let pew = self.block(offset, d, w.offset, 3);
        let pww = self.block(w.offset, 3, w.offset, 3);
        let full = a * pww * a.transpose()
            + a * pew.transpose() * b_e.transpose()
            + b_e * pew * a.transpose()
            + b_e * pee * b_e.transpose();
        let mut cov = Matrix3::zeros();
        for r in 0..d {
            for c in 0..d {
                cov[(r, c)] = full[(r, c)];
            }
        }
        Gaussian { mean: w.estimate.between(estimate), cov: symmetrize3(&cov) }
    }
}
