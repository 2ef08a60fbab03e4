//! Stochastic changes of base (paper Eq. 29): re-expressing a state element in the frame of
//! another, uncertain, element.

use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, Pose2};

/// An element re-expressed in a new base: `x_B'E = ⊖x_BA ⊕ x_BE`, where A (the new base,
/// e.g. the robot) and E are both uncertain elements of a state in base B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseChange {
    /// `x̂_B'E = ⊖x̂_BA ⊕ x̂_BE`.
    pub new_from_element: Pose2,
    /// `∂p'_E/∂p_A = −B_E J_{x̂_B'E}` (padded `dof_E x 3`); the Jacobian with respect to
    /// `p_E` itself is the identity.
    pub wrt_base: Matrix3<f64>,
}

/// The change of base of Eq. 29, generalised to any element E: with
/// `x_BA = x̂_BA ⊕ d_A` and `x_BE = x̂_BE ⊕ B_Eᵀ p_E`,
///
/// `x_B'E = ⊖d_A ⊕ x̂_B'E ⊕ B_Eᵀ p_E ≈ x̂_B'E ⊕ (B_Eᵀ p_E − J_{x̂_B'E} d_A)`,
///
/// so `p'_E = p_E − B_E J_{x̂_B'E} d_A` (`J_x` is [`Pose2::j_transfer`]). The new base is
/// A's *true* frame, so A itself becomes exactly the origin of B', with zero covariance.
///
/// In the paper's additive notation, for the old world frame W1 seen from the new base W2
/// at the robot, `x_W2W1 = ⊖x_W1R` and `J_R = ∂x_W2W1/∂x_W1R = J⊖{x̂_W1R}`
/// ([`Pose2::j_inverse`]); the two agree (see the tests).
#[must_use]
pub fn change_of_base(
    base_from_new_base: &Pose2,
    base_from_element: &Pose2,
    kind: FeatureKind,
) -> BaseChange {
    let new_from_element = base_from_new_base.between(base_from_element);
    BaseChange { new_from_element, wrt_base: -kind.bind_rows(&new_from_element.j_transfer()) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const STEP: f64 = 1e-6;

    /// The perturbation of E in the new base when A is perturbed by `d_a`:
    /// `B_E (⊖x̂_B'E ⊕ x_B'E)` with the exact composition.
    fn p_new(a: &Pose2, e: &Pose2, kind: FeatureKind, d_a: &Vector3<f64>) -> Vector3<f64> {
        let truth = a.compose(&Pose2::from_vector(d_a)).between(e);
        let nominal = a.between(e);
        kind.perturbation(&nominal.between(&truth).to_vector())
    }

    #[test]
    fn base_change_jacobian_matches_finite_differences() {
        let cases = [
            (Pose2::new(1.0, 2.0, 0.3), Pose2::new(4.0, -1.0, 2.0)),
            (Pose2::new(-3.0, 0.5, 3.1), Pose2::new(0.0, 0.0, -3.0)),
            (Pose2::new(10.0, 1.0, 0.0), Pose2::IDENTITY),
        ];
        for kind in [FeatureKind::Robot, FeatureKind::Point, FeatureKind::Segment] {
            for (a, e) in cases {
                let bc = change_of_base(&a, &e, kind);
                assert!(
                    (bc.new_from_element.to_vector() - a.between(&e).to_vector()).norm() < 1e-12
                );
                for k in 0..3 {
                    let mut d = Vector3::zeros();
                    d[k] = STEP;
                    // Both sides are small differential locations: no wrapping needed.
                    let num = (p_new(&a, &e, kind, &d) - p_new(&a, &e, kind, &-d)) / (2.0 * STEP);
                    for r in 0..kind.dof() {
                        let an = bc.wrt_base[(r, k)];
                        assert!(
                            (an - num[r]).abs() < 1e-6 * (1.0 + num[r].abs()),
                            "{kind:?} {a} {e} ({r},{k}): {an} vs {}",
                            num[r]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn agrees_with_the_papers_additive_jacobian() {
        // Eq. 29: the old world frame in the new base has additive covariance
        // J⊖ P_R J⊖ᵀ, with P_R the robot's additive covariance in the old world frame.
        let robot = Pose2::new(3.0, -2.0, 0.8);
        let p_add = Matrix3::new(4e-3, 1e-3, 2e-4, 1e-3, 3e-3, -1e-4, 2e-4, -1e-4, 1e-3);
        let j_r = robot.j_inverse();
        let paper = j_r * p_add * j_r.transpose();
        // Ours: perturbation of the robot d_R = J2⊕ᵀ e, the world frame's perturbation
        // p_W = −J_{x̂_W2W1} d_R, then back to additive coordinates.
        let rot_r = robot.j_compose_wrt_second();
        let p_d = rot_r.transpose() * p_add * rot_r;
        let bc = change_of_base(&robot, &Pose2::IDENTITY, FeatureKind::Robot);
        let p_w = bc.wrt_base * p_d * bc.wrt_base.transpose();
        let rot_w = bc.new_from_element.j_compose_wrt_second();
        let ours = rot_w * p_w * rot_w.transpose();
        assert!((ours - paper).amax() < 1e-15, "{ours} vs {paper}");
        assert!((bc.new_from_element.to_vector() - robot.inverse().to_vector()).norm() < 1e-15);
    }
}
