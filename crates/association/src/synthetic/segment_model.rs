//! [`SegmentEkfModel`]: a dense SPMap EKF over the robot pose and map segments, with the
//! paper's innovations, Jacobians and segment-overlap gate.

use std::cell::RefCell;

use nalgebra::{DMatrix, Matrix2, Matrix3};
use segslam_geometry::{
    FeatureKind, Observation, PairingLinearization, Pose2, Segment, pairing_constraint,
};

use super::{check_symmetric, input};
use crate::{AssociationError, CompatibilityModel, Innovation, Pairing};

/// `(H_R, H_F)` of one pairing (padded).
type RobotFeatureJacobians = (Matrix3<f64>, Matrix3<f64>);

/// A dense SPMap EKF over the robot pose and map segments; see the module docs.
///
/// State order: `p_R = (dx, dy, dθ)` of the robot at rows 0..3, then `p_Fj = (dy, dθ)` of map
/// segment `j` at rows `3 + 2j..5 + 2j`.
///
/// Like an estimator would, it keeps the Jacobians `(H_R, H_F)` of the last innovation it
/// computed for each pair, so that the cross covariances the joint test asks for next need no
/// second linearisation.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentEkfModel {
    world_from_robot: Pose2,
    map: Vec<Segment>,
    observations: Vec<Observation>,
    observed_in_world: Vec<Segment>,
    covariance: DMatrix<f64>,
    overlap_margin: f64,
    /// `(H_R, H_F)` per (observation, feature), filled by `innovation`.
    jacobians: RefCell<Vec<Option<RobotFeatureJacobians>>>,
}

impl SegmentEkfModel {
    /// A model: the robot estimate, the map segments (world frame), the observed segments
    /// (robot frame, kind [`FeatureKind::Segment`] with an extent), the covariance of
    /// `[p_R; p_F1; …]` (`3 + 2M` square, symmetric; positive definite is the caller's
    /// promise) and the longitudinal overlap margin of the geometric gate (m).
    ///
    /// # Errors
    /// [`AssociationError::Input`] for a wrong covariance size, non-finite or asymmetric
    /// entries, an observation that is not a segment with an extent, or a negative margin.
    pub fn new(
        world_from_robot: Pose2,
        map: Vec<Segment>,
        observations: Vec<Observation>,
        covariance: DMatrix<f64>,
        overlap_margin: f64,
    ) -> Result<Self, AssociationError> {
        let n = 3 + 2 * map.len();
        if covariance.shape() != (n, n) {
            return Err(input(format!(
                "segment EKF covariance is {:?}, expected ({n}, {n}) for {} segments",
                covariance.shape(),
                map.len()
            )));
        }
        check_symmetric(&covariance, "segment EKF covariance")?;
        if !world_from_robot.is_finite() {
            return Err(input("robot pose is not finite".into()));
        }
        if !(overlap_margin.is_finite() && overlap_margin >= 0.0) {
            return Err(input(format!("overlap margin {overlap_margin} must be >= 0")));
        }
        let mut observed_in_world = Vec::with_capacity(observations.len());
        for (i, o) in observations.iter().enumerate() {
            let seg = (o.kind == FeatureKind::Segment)
                .then(|| o.segment_geometry())
                .flatten()
                .ok_or_else(|| input(format!("observation {i} is not a segment with an extent")))?;
            observed_in_world.push(seg.in_frame(&world_from_robot));
        }
        let jacobians = RefCell::new(vec![None; observations.len() * map.len()]);
        Ok(Self {
            world_from_robot,
            map,
            observations,
            observed_in_world,
            covariance,
            overlap_margin,
            jacobians,
        })
    }

    /// A model whose map is uncorrelated with the robot: block-diagonal covariance from the
    /// robot's 3x3 covariance and one 2x2 covariance of `(dy, dθ)` per map segment.
    ///
    /// # Errors
    /// As [`SegmentEkfModel::new`].
    pub fn uncorrelated(
        world_from_robot: Pose2,
        robot_cov: &Matrix3<f64>,
        map: Vec<(Segment, Matrix2<f64>)>,
        observations: Vec<Observation>,
        overlap_margin: f64,
    ) -> Result<Self, AssociationError> {
        let n = 3 + 2 * map.len();
        let mut p = DMatrix::zeros(n, n);
        p.view_mut((0, 0), (3, 3)).copy_from(robot_cov);
        for (j, (_, c)) in map.iter().enumerate() {
            p.view_mut((3 + 2 * j, 3 + 2 * j), (2, 2)).copy_from(c);
        }
        Self::new(
            world_from_robot,
            map.into_iter().map(|(s, _)| s).collect(),
            observations,
            p,
            overlap_margin,
        )
    }

    /// The robot estimate.
    #[must_use]
    pub fn world_from_robot(&self) -> Pose2 {
        self.world_from_robot
    }

    /// The map segments (world frame).
    #[must_use]
    pub fn map(&self) -> &[Segment] {
        &self.map
    }

    /// The observations (robot frame).
    #[must_use]
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The covariance of `[p_R; p_F1; …]`.
    #[must_use]
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.covariance
    }

    /// The true map feature of each observation (from [`Observation::id`]).
    #[must_use]
    pub fn truth(&self) -> Vec<Option<usize>> {
        (0..self.observations.len()).map(|i| self.known_feature(i)).collect()
    }

    /// The pairing linearisation of observation `i` with map segment `j`.
    #[must_use]
    pub fn linearize(&self, observation: usize, feature: usize) -> Option<PairingLinearization> {
        let o = &self.observations[observation];
        pairing_constraint(
            &self.world_from_robot,
            &o.robot_from_feature,
            o.kind,
            &self.map[feature].frame(),
            FeatureKind::Segment,
        )
        .ok()
    }

    /// Block of the covariance (padded to 3x3): `a`, `b` are `None` for the robot or
    /// `Some(j)` for map segment `j`.
    fn block(&self, a: Option<usize>, b: Option<usize>) -> Matrix3<f64> {
        let span = |x: Option<usize>| x.map_or((0, 3), |j| (3 + 2 * j, 2));
        let ((ra, na), (rb, nb)) = (span(a), span(b));
        let mut out = Matrix3::zeros();
        for r in 0..na {
            for c in 0..nb {
                out[(r, c)] = self.covariance[(ra + r, rb + c)];
            }
        }
        out
    }
}

impl CompatibilityModel for SegmentEkfModel {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.map.len()
    }

    #[allow(non_snake_case, reason = "the paper's symbols (Eq. 10)")]
    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let lin = self.linearize(observation, feature)?;
        let (H_R, H_F, H_E) = (lin.wrt_robot, lin.wrt_feature, lin.wrt_observation);
        self.jacobians.borrow_mut()[observation * self.map.len() + feature] = Some((H_R, H_F));
        let P_RR = self.block(None, None);
        let P_RF = self.block(None, Some(feature));
        let P_FF = self.block(Some(feature), Some(feature));
        let R = self.observations[observation].cov;
        let cross = H_R * P_RF * H_F.transpose();
        let s = H_R * P_RR * H_R.transpose()
            + cross
            + cross.transpose()
            + H_F * P_FF * H_F.transpose()
            + H_E * R * H_E.transpose();
        Some(Innovation { dim: lin.rows, h: lin.h, s: (s + s.transpose()) * 0.5 })
    }

    #[allow(non_snake_case, reason = "the paper's symbols")]
    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        let jacobians = |p: Pairing| {
            let cached = self.jacobians.borrow()[p.observation * self.map.len() + p.feature];
            cached.or_else(|| {
                self.linearize(p.observation, p.feature).map(|l| (l.wrt_robot, l.wrt_feature))
            })
        };
        let (Some((Ha_R, Ha_F)), Some((Hb_R, Hb_F))) = (jacobians(a), jacobians(b)) else {
            return Matrix3::zeros();
        };
        Ha_R * self.block(None, None) * Hb_R.transpose()
            + Ha_R * self.block(None, Some(b.feature)) * Hb_F.transpose()
            + Ha_F * self.block(Some(a.feature), None) * Hb_R.transpose()
            + Ha_F * self.block(Some(a.feature), Some(b.feature)) * Hb_F.transpose()
    }

    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        self.map[feature].overlaps(&self.observed_in_world[observation], self.overlap_margin)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let id = usize::try_from(self.observations[observation].id?).ok()?;
        (id < self.map.len()).then_some(id)
    }
}
