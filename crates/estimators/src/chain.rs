//! Measurements through a chain of frames: the measurement equation of the tree of
//! transformations (the paper's Section 3.4, Eq. 31, Fig. 12).
//!
//! In the tree's state `[x_WF1, segments in F1, x_F1F2, segments in F2, …, x_FmR]` a feature
//! S referenced to frame Fa is seen from the robot through every link between Fa and the
//! robot: `x_RS = ⊖x_FmR ⊕ ⊖x_F(m−1)Fm ⊕ … ⊕ ⊖x_FaF(a+1) ⊕ x_FaS`. With the links
//! `l_0 = x_FaF(a+1), …, l_(k−1) = x_FmR`, each perturbed in its own frame
//! (`l_i = l̂_i ⊕ d_i`, three degrees of freedom: frames and the robot have no symmetry), the
//! robot in Fa is the composition `C = l_0 ⊕ … ⊕ l_(k−1)`, and a perturbation of link `i`
//! moves to the robot's end of the chain through the links after it:
//!
//! ```text
//! l_0 ⊕ … ⊕ (l̂_i ⊕ d_i) ⊕ s_i = Ĉ ⊕ J_{s_i} d_i,   s_i = l_(i+1) ⊕ … ⊕ l_(k−1)  (s_(k−1) = 0)
//! ```
//!
//! to first order, `J_x` the transfer Jacobian of `docs/math.md` section 2. So the pairing of
//! an observation with S is the ordinary pairing with the robot at `Ĉ` in Fa's frame, and
//! its Jacobian has one block per link, `H_i = H_R J_{s_i}`, besides the feature's and the
//! observation's: a row of variable length whose blocks go into a
//! [`MeasurementBatch`](crate::MeasurementBatch) entry, one
//! [`JacobianBlock`](crate::JacobianBlock) per link.

use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, Observation, Pose2};

use crate::{EstimatorError, MeasurementForm, MeasurementLinearization, linearize_pairing};

/// One pairing through a chain of frames, linearised.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainLinearization {
    /// The pairing with the robot at the chain's composition, in the feature's frame:
    /// `h`, `H_F`, `H_E` and the noise as for any pairing; its `wrt_robot` is `H_R`, the
    /// Jacobian with respect to a perturbation of the robot at the end of the chain.
    pub pairing: MeasurementLinearization,
    /// `H_i = ∂h/∂d_i` for every link, in chain order (`dim x 3`, padded as the pairing's
    /// matrices).
    pub wrt_links: Vec<Matrix3<f64>>,
    /// `x̂_FaR`: the robot in the feature's frame, the composition of the links.
    pub frame_from_robot: Pose2,
}

/// Linearises the pairing of `observation` with the feature `frame_from_feature` (kind
/// `feature_kind`, referenced to frame Fa) seen from the robot through `links`, the
/// locations `x_FaF(a+1), …, x_FmR` from the feature's frame to the robot, in order (see the
/// module docs).
///
/// # Errors
/// [`EstimatorError::Config`] for an empty chain (the robot is always its last link);
/// [`EstimatorError::Geometry`] when the kinds cannot pair.
pub fn linearize_chain_pairing(
    form: MeasurementForm,
    links: &[Pose2],
    observation: &Observation,
    frame_from_feature: &Pose2,
    feature_kind: FeatureKind,
) -> Result<ChainLinearization, EstimatorError> {
    if links.is_empty() {
        return Err(EstimatorError::Config {
            what: "links",
            value: "[]".into(),
            why: "a chain ends with the robot: at least one link",
        });
    }
    // s_i for every i, from the robot's end: s_(k−1) = 0, s_i = l_(i+1) ⊕ s_(i+1).
    let k = links.len();
    let mut suffix = vec![Pose2::IDENTITY; k];
    for i in (0..k - 1).rev() {
        suffix[i] = links[i + 1].compose(&suffix[i + 1]);
    }
    let frame_from_robot = links[0].compose(&suffix[0]);
    let pairing =
        linearize_pairing(form, &frame_from_robot, observation, frame_from_feature, feature_kind)?;
    let wrt_links = suffix.iter().map(|s| pairing.wrt_robot * s.j_transfer()).collect();
    Ok(ChainLinearization { pairing, wrt_links, frame_from_robot })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector3};
    use segslam_geometry::Segment;

    const STEP: f64 = 1e-6;

    fn links() -> Vec<Pose2> {
        vec![
            Pose2::new(3.0, 1.0, 0.4),
            Pose2::new(2.5, -0.5, -0.9),
            Pose2::new(1.0, 2.0, 1.3),
            Pose2::new(0.4, 0.1, 0.2),
        ]
    }

    /// `h` with link `i` perturbed by `d` in its own frame (`l̂_i ⊕ d`), exactly.
    fn h_perturbed(
        form: MeasurementForm,
        links: &[Pose2],
        i: usize,
        d: &Vector3<f64>,
        obs: &Observation,
        feature: &Pose2,
        kind: FeatureKind,
    ) -> Vector3<f64> {
        let mut l = links.to_vec();
        l[i] = l[i].compose(&Pose2::from_vector(d));
        linearize_chain_pairing(form, &l, obs, feature, kind).expect("pairs").pairing.h
    }

    /// Every link's block against central finite differences of the exact `h`, for segments,
    /// points and oriented points, in the implicit and the explicit form.
    #[test]
    fn chained_jacobians_match_finite_differences() {
        let chain = links();
        let robot_in_fa = chain.iter().fold(Pose2::IDENTITY, |acc, l| acc.compose(l));
        let r2 = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
        let r3 = Matrix3::from_diagonal(&[1e-3, 2e-3, 1e-4].into());
        // Features near what the robot sees, so that every pairing is well defined.
        let seen = Pose2::new(1.5, 0.8, 0.3);
        let feature = robot_in_fa.compose(&seen).compose(&Pose2::new(0.05, -0.03, 0.02));
        let segment = Segment::new(seen, -1.0, 1.0).expect("valid");
        let cases = [
            (FeatureKind::Segment, Observation::segment(&segment, &r2).expect("valid")),
            (FeatureKind::Point, Observation::point(&seen.translation(), &r2).expect("valid")),
            (FeatureKind::OrientedPoint, Observation::oriented_point(&seen, &r3).expect("valid")),
        ];
        let mut worst: f64 = 0.0;
        for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
            for (kind, obs) in &cases {
                let lin =
                    linearize_chain_pairing(form, &chain, obs, &feature, *kind).expect("pairs");
                assert_eq!(lin.wrt_links.len(), chain.len());
                assert!(
                    (lin.frame_from_robot.to_vector() - robot_in_fa.to_vector()).amax() < 1e-12
                );
                let dim = lin.pairing.dim;
                for (i, block) in lin.wrt_links.iter().enumerate() {
                    for c in 0..3 {
                        let mut d = Vector3::zeros();
                        d[c] = STEP;
                        let plus = h_perturbed(form, &chain, i, &d, obs, &feature, *kind);
                        let minus = h_perturbed(form, &chain, i, &(-d), obs, &feature, *kind);
                        for r in 0..dim {
                            let numeric = (plus[r] - minus[r]) / (2.0 * STEP);
                            let err = (numeric - block[(r, c)]).abs();
                            worst = worst.max(err);
                            assert!(
                                err < 1e-6,
                                "{form:?} {kind:?} link {i} ({r}, {c}): analytic {} numeric \
                                 {numeric}",
                                block[(r, c)]
                            );
                        }
                    }
                }
                // The last link is the robot: its block is the pairing's H_R.
                assert!((lin.wrt_links[chain.len() - 1] - lin.pairing.wrt_robot).amax() < 1e-15);
            }
        }
        println!("worst chained Jacobian error {worst:.2e}");
    }

    /// A chain of one link is the ordinary pairing with the robot in the feature's frame.
    #[test]
    fn a_one_link_chain_is_the_plain_pairing() {
        let r2 = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
        let robot = Pose2::new(2.0, -1.0, 0.7);
        let seen = Pose2::new(1.0, 0.5, 0.0);
        let obs = Observation::point(&seen.translation(), &r2).expect("valid");
        let feature = robot.compose(&seen);
        let chain = linearize_chain_pairing(
            MeasurementForm::Implicit,
            &[robot],
            &obs,
            &feature,
            FeatureKind::Point,
        )
        .expect("pairs");
        let plain = linearize_pairing(
            MeasurementForm::Implicit,
            &robot,
            &obs,
            &feature,
            FeatureKind::Point,
        )
        .expect("pairs");
        assert_eq!(chain.pairing, plain);
        assert_eq!(chain.wrt_links, vec![plain.wrt_robot]);
    }

    #[test]
    fn an_empty_chain_is_refused() {
        let r2 = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
        let obs = Observation::point(&nalgebra::Vector2::new(1.0, 0.0), &r2).expect("valid");
        let err = linearize_chain_pairing(
            MeasurementForm::Implicit,
            &[],
            &obs,
            &Pose2::IDENTITY,
            FeatureKind::Point,
        )
        .expect_err("no robot");
        assert!(err.to_string().contains("links"), "{err}");
    }
}
