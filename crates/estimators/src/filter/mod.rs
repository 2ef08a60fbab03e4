//! The SPMap EKF core that every EKF of the crate is built on, public so that estimators
//! outside the crate are built on it too: a robot and a list of state elements (map
//! features, and frames such as the old world frame of the local and robocentric EKFs) in
//! one base frame, with the full covariance of their perturbations in faer.
//!
//! Layout of the state: `[p_R (3) | p_E1 (dof_1) | p_E2 (dof_2) | ...]`, each element at its
//! [`offset`](Element::offset).
//!
//! The core, by job:
//! - this module: the state, the prediction, the robot and the map composed into the world
//!   frame, health;
//! - `storage`: the covariance's lower triangle and its mirror (below), the passes over both
//!   triangles and the finiteness check;
//! - [`rows`]: measurements over any number of state elements (a list of
//!   `(offset, block)` Jacobian blocks per measurement: the robot, a chain of frames, a
//!   feature), and their innovation covariances;
//! - `correct`: the batched EKF correction of a [`MeasurementBatch`];
//! - `extents`: the geometric update of segment extents and re-centring;
//! - `perfect`: the noise-free update of constraints, rank-revealing (shape constraints, map
//!   joining);
//! - `join`: map joining, a local map's filter composed into this one, associated and fused;
//! - `augment`: new features (Eqs. 13-14), removal, and the change of base (Eq. 29);
//! - `update`: one scan's update, in phases an estimator can recombine
//!   ([`SpMapFilter::associate`], [`SpMapFilter::correct_pairs`],
//!   [`SpMapFilter::complete_update`]);
//! - `view`: the filter seen by an associator (`CompatibilityModel`);
//! - `state_form`: what differs between the SPMap perturbation form and the paper's additive
//!   world-frame form ([`StateForm`]): the Jacobians of prediction,
//!   measurements, new features and the change of base, and how corrections are applied.
//!
//! Where the base frame goes is a [`BasePolicy`]: the world for the global EKF, the robot
//! before new features for the local EKF of Section 2.3.2, the robot after every prediction
//! for robocentric mapping (Section 3.3).
//!
//! ## The fast core
//!
//! - **Lower triangle.** The lower triangle of `P` (diagonal included) is the covariance;
//!   the upper triangle is a mirror that is valid only while it is not stale. The EKF
//!   correction touches the lower triangle only; `O(N)` steps (prediction, new features,
//!   re-centring) write both triangles while the mirror is valid and the lower one only
//!   once it is stale. Whole-matrix consumers ([`SpMapFilter::covariance`], the health
//!   check) get an exactly symmetric matrix: `P` itself, or a mirrored copy made on demand
//!   and cached until the next change; code that works on the full matrix (the change of
//!   base, shape constraints) calls [`SpMapFilter::sync_upper`] first.
//! - **One batched update.** All measurements of a step are stacked into one correction:
//!   `C = P Hᵀ` from the few columns of `P` the Jacobian blocks involve (`H` is never
//!   formed), `S = H C + N = L Lᵀ` (a small Cholesky), `K = C L⁻ᵀ` in place,
//!   `p̂ = −K L⁻¹ h`, and the only `O(N²)` operation, `P ← P − K Kᵀ` on the lower triangle,
//!   by faer's triangular rank-k kernel with `Par::Seq`.
//! - **No allocation per step.** `C`/`K`, `S`, `y`, `p̂` and the measurement rows live in a
//!   workspace reused from step to step (grown when the state or the number of pairings
//!   grows).
//! - **Amortised augmentation.** The covariance's capacity grows by doubling, so that adding
//!   a feature writes its new rows and columns (`O(N)`) without copying the matrix, except
//!   at the `O(log N)` reallocations.

mod augment;
mod correct;
mod extents;
mod join;
pub mod observability;
mod perfect;
pub mod rows;
mod state_form;
mod storage;
mod update;
mod view;
mod world;

use std::collections::HashMap;
use std::sync::OnceLock;

use faer::Mat;
use nalgebra::{Matrix3, Vector3};
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2, chi2_quantile};
use serde::{Deserialize, Serialize};

use crate::checks::{
    additive_to_perturbation, check_increment, check_initial, check_observation,
    perturbation_to_additive, symmetrize3,
};
use crate::measurement::{MeasurementForm, MeasurementLinearization, linearize_pairing};
use crate::{CovarianceHealth, EkfConfig, EstimatorError, FeatureId, StateForm};

pub use join::{Fusion, JoinReport, MAX_JOIN_PASSES};
pub use observability::Linearization;
pub use perfect::PerfectOutcome;
pub use rows::{JacobianBlock, MeasurementBatch, MeasurementRef};
pub use update::Association;
pub(crate) use update::{MERGE_TOLERANCE, recover, with_model_noise};
pub(crate) use view::{check_hypothesis, faces_agree, overlap_gate};

/// Refuses a configuration with first-estimates or observability-constrained Jacobians for
/// an estimator (`what`) that does not keep them yet.
pub(crate) fn refuse_anchors(config: &EkfConfig, what: &str) -> Result<(), EstimatorError> {
    if config.linearization.keeps_anchors() {
        return Err(EstimatorError::Unsupported {
            estimator: "the EKF core",
            what: format!("{:?} Jacobians with {what}", config.linearization),
        });
    }
    Ok(())
}

/// What a state element is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElementRole {
    /// A map feature: paired with observations, reported by
    /// [`SpMapFilter::world_features`].
    Feature,
    /// A frame of the state (the old world frame of a filter whose base left the world):
    /// never paired, never reported as a feature.
    Frame,
}

/// One element of the state besides the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Element {
    /// Its kind (what its perturbation holds: [`FeatureKind::dof`] rows).
    pub kind: FeatureKind,
    /// `x̂_BE`: the element's frame in the filter's base frame.
    pub estimate: Pose2,
    /// First row of its perturbation in the state.
    pub offset: usize,
    /// Its id (frames have ids from the top of the range, never reported).
    pub id: FeatureId,
    /// The [`Observation::id`] it was created from, if any.
    pub label: Option<u64>,
    /// For segments, the extent `(start, end)` along its frame's x axis (m).
    pub extent: Option<(f64, f64)>,
    /// Feature or frame.
    pub role: ElementRole,
}

impl Element {
    /// Whether this element is a map feature.
    #[must_use]
    pub fn is_feature(&self) -> bool {
        self.role == ElementRole::Feature
    }
}

/// Where the filter's base frame goes (the one difference between the global EKF, the local
/// EKF and robocentric mapping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BasePolicy {
    /// The base stays the world frame (the standard EKF of Section 2.1).
    #[default]
    World,
    /// The base moves to the robot (Eq. 29) before new features are added, so that they
    /// start with the covariance of the observation alone (the local EKF of Section 2.3.2).
    /// The old world frame stays in the state as a [`ElementRole::Frame`].
    RobotBeforeNewFeatures,
    /// The base moves to the robot after every prediction, so that every update runs with
    /// no robot uncertainty (robocentric mapping, Section 3.3). The old world frame stays in
    /// the state as a [`ElementRole::Frame`].
    RobotAfterEveryPrediction,
}

impl BasePolicy {
    /// Whether the base may leave the world (the filter then keeps the world as a frame).
    #[must_use]
    pub fn moves(self) -> bool {
        self != Self::World
    }
}

/// The SPMap EKF state and the operations on it (see the module docs).
#[derive(Debug, Clone)]
pub struct SpMapFilter {
    /// `x̂_BR`: the robot in the base frame.
    robot: Pose2,
    elements: Vec<Element>,
    /// Elements that are frames, not features.
    num_frames: usize,
    /// Covariance of the stacked perturbations: its lower triangle; the upper one mirrors it
    /// unless `upper_stale` (see the module docs). Read it with [`SpMapFilter::get`].
    p: Mat<f64>,
    /// Whether the upper triangle of `p` is out of date.
    upper_stale: bool,
    /// The full symmetric covariance while the upper triangle is stale, made on demand.
    full: OnceLock<Mat<f64>>,
    /// Row and column capacity reserved for `p`.
    capacity: usize,
    /// Buffers of the batched update, reused from step to step.
    workspace: correct::Workspace,
    /// The measurement rows of the current update, reused from step to step.
    batch: MeasurementBatch,
    /// The feature indices of the current update, reused from step to step.
    feature_buf: Vec<usize>,
    /// Measurement form, segment gate, re-centring, which observations become features.
    config: EkfConfig,
    /// Where the base frame goes.
    policy: BasePolicy,
    /// Changes of base so far.
    base_changes: usize,
    /// `χ²(d, new_feature_confidence)` for `d = 1, 2, 3`.
    new_feature_thresholds: Option<[f64; 3]>,
    next_id: u64,
    /// With [`Linearization::FirstEstimates`] or [`Linearization::ObservabilityConstrained`]:
    /// the robot's anchor, its estimate after the last prediction (`x̂_R(k|k−1)`), where
    /// the nullspace the filter carries sits for the robot.
    robot_anchor: Pose2,
    /// The features' anchors (their first estimates), likewise; empty for the standard EKF.
    anchors: HashMap<FeatureId, Pose2>,
}

impl SpMapFilter {
    /// A filter whose base frame is the world, the robot at `initial` (additive covariance),
    /// no map; with a moving [`BasePolicy`] the world is also kept as a frame element, at the
    /// origin with zero covariance.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for a bad configuration, `NonFinite` or
    /// `NotPositiveDefinite` for a bad initial pose or covariance.
    pub fn new(
        initial: &Gaussian<Pose2>,
        config: &EkfConfig,
        policy: BasePolicy,
    ) -> Result<Self, EstimatorError> {
        config.validate()?;
        check_initial(initial)?;
        if config.linearization.keeps_anchors() && policy.moves() {
            return Err(EstimatorError::Unsupported {
                estimator: "the EKF core",
                what: format!(
                    "{:?} Jacobians with a base that leaves the world ({policy:?}): the \
                     nullspace they keep is the world's",
                    config.linearization
                ),
            });
        }
        let prr = match config.state_form {
            StateForm::Perturbation => additive_to_perturbation(&initial.mean, &initial.cov),
            StateForm::Additive => initial.cov,
        };
        let new_feature_thresholds = match config.new_feature_confidence {
            None => None,
            Some(c) => {
                let q = |d: f64| {
                    chi2_quantile(d, c).map_err(|_| EstimatorError::Config {
                        what: "new_feature_confidence",
                        value: c.to_string(),
                        why: "must be in (0, 1)",
                    })
                };
                Some([q(1.0)?, q(2.0)?, q(3.0)?])
            }
        };
        let mut filter = Self {
            robot: initial.mean,
            elements: Vec::new(),
            num_frames: 0,
            p: Mat::from_fn(3, 3, |i, j| prr[(i, j)]),
            upper_stale: false,
            full: OnceLock::new(),
            capacity: 3,
            workspace: correct::Workspace::default(),
            batch: MeasurementBatch::default(),
            feature_buf: Vec::new(),
            config: *config,
            policy,
            base_changes: 0,
            new_feature_thresholds,
            next_id: 0,
            robot_anchor: initial.mean,
            anchors: HashMap::new(),
        };
        if policy.moves() {
            // At the start the base *is* the world: the world frame sits at the origin with
            // zero covariance.
            filter.add_frame(Pose2::IDENTITY);
        }
        Ok(filter)
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &EkfConfig {
        &self.config
    }

    /// Where the base frame goes.
    #[must_use]
    pub fn policy(&self) -> BasePolicy {
        self.policy
    }

    /// How many changes of base were made so far.
    #[must_use]
    pub fn base_changes(&self) -> usize {
        self.base_changes
    }

    /// The dimension of the state.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.p.nrows()
    }

    /// `x̂_BR`: the robot's estimate in the base frame.
    #[must_use]
    pub fn robot_estimate(&self) -> Pose2 {
        self.robot
    }

    /// The elements of the state besides the robot, in state order.
    #[must_use]
    pub fn elements(&self) -> &[Element] {
        &self.elements
    }

    /// The index of the element with this id, if it is in the state.
    #[must_use]
    pub fn element_index(&self, id: FeatureId) -> Option<usize> {
        self.elements.iter().position(|e| e.id == id)
    }

    /// Zeroes every covariance entry between two of `rows` of different groups (`group[i]`
    /// the group of state row `i`, one per row): the block-diagonal covariance of the
    /// optimistic tree of transformations, restored after an operation that changed entries
    /// among `rows` only (a correction changes `K Kᵀ`'s support, the rows of the groups its
    /// measurements touch; an augmentation the new rows and those they were correlated
    /// with). `rows` sorted ascending; `O(|rows|²)`.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidMeasurement`] when `group` does not have one entry per row,
    /// or `rows` are not sorted rows of the state.
    pub(crate) fn keep_block_diagonal(
        &mut self,
        group: &[usize],
        rows: &[usize],
    ) -> Result<(), EstimatorError> {
        let n = self.dim();
        if group.len() != n || rows.iter().any(|&r| r >= n) || !rows.is_sorted() {
            return Err(EstimatorError::InvalidMeasurement(format!(
                "{} groups and rows {:?}… for {n} state rows",
                group.len(),
                &rows[..rows.len().min(4)]
            )));
        }
        self.touch();
        for (b, &j) in rows.iter().enumerate() {
            for &i in &rows[b + 1..] {
                if group[i] != group[j] {
                    self.set(i, j, 0.0);
                }
            }
        }
        Ok(())
    }

    /// `χ²(d, new_feature_confidence)` for `d = 1, 2, 3`, if the duplicate guard is on.
    pub(crate) fn new_feature_thresholds(&self) -> Option<[f64; 3]> {
        self.new_feature_thresholds
    }

    /// The id the next new feature gets.
    #[must_use]
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// Makes the next new feature's id `next` (and the following ones count up from it): a
    /// local map's filter started at the global filter's [`next_id`](Self::next_id) keeps
    /// ids that are unique in both.
    pub fn set_next_id(&mut self, next: u64) {
        self.next_id = next;
    }

    /// The number of map features (elements that are not frames).
    #[must_use]
    pub fn num_features(&self) -> usize {
        self.elements.len() - self.num_frames
    }

    /// The world frame's estimate in the current base, if the base may leave the world.
    #[must_use]
    pub fn world_frame_estimate(&self) -> Option<Pose2> {
        self.world_frame().map(|e| e.estimate)
    }

    fn world_frame(&self) -> Option<&Element> {
        self.elements.iter().find(|e| e.role == ElementRole::Frame)
    }

    /// `x̂ ← x̂ ⊕ Bᵀ p̂` for the robot and every element, from the stacked correction `dp`.
    ///
    /// # Errors
    /// [`EstimatorError::Geometry`] from the composition (a broken perturbation).
    pub(crate) fn apply_correction(&mut self, dp: &[f64]) -> Result<(), EstimatorError> {
        let form = self.config.state_form;
        self.robot = state_form::apply(form, &self.robot, FeatureKind::Robot, &dp[0..3])?;
        for el in &mut self.elements {
            let dof = el.kind.dof();
            el.estimate =
                state_form::apply(form, &el.estimate, el.kind, &dp[el.offset..el.offset + dof])?;
        }
        Ok(())
    }

    /// Paper Eqs. 5-6: `x̂_R ← x̂_R ⊕ û`, `P_RR ← J P_RR Jᵀ + Q_d`, `P_RX ← J P_RX`. With
    /// SPMap perturbations `J = J_û` (the robot perturbation moved to the end of the
    /// increment) and `Q_d = J2⊕{⊖û, 0} Q J2⊕ᵀ` (the increment's additive noise as a
    /// perturbation at its end); in the additive form `J = F_x = J1⊕{x̂_R, û}` and
    /// `Q_d = F_u Q F_uᵀ`, `F_u = J2⊕{x̂_R, û}`. With
    /// [`BasePolicy::RobotAfterEveryPrediction`] the base then moves to the robot.
    ///
    /// # Errors
    /// A bad increment or covariance (the state is then unchanged), or divergence.
    pub fn predict(&mut self, u: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        check_increment(u, q)?;
        let (mut j, qd) = state_form::prediction(self.config.state_form, &self.robot, u, q);
        j *= self.robot_anchor_map();
        self.touch();
        let n = self.dim();
        // P_RX ← J P_RX: the robot columns' lower part (contiguous), mirrored while valid.
        for c in 3..n {
            let col = Vector3::new(self.p[(c, 0)], self.p[(c, 1)], self.p[(c, 2)]);
            let new = j * col;
            for r in 0..3 {
                self.set(c, r, new[r]);
            }
        }
        let prr = symmetrize3(&(j * self.block(0, 3, 0, 3) * j.transpose() + qd));
        for r in 0..3 {
            for c in 0..3 {
                self.p[(r, c)] = prr[(r, c)];
            }
        }
        self.robot = self.robot.compose(u);
        self.robot_anchor = self.robot;
        // Only the robot rows (and, mirrored, columns) changed.
        self.check_finite("predict", 0..3)?;
        if self.policy == BasePolicy::RobotAfterEveryPrediction {
            self.change_base_to_robot()?;
        }
        Ok(())
    }

    /// Linearises observation `obs` against element `e` with the configured measurement
    /// form, at the current estimates, with respect to the state's errors (perturbations, or
    /// additive errors: `H_e = H_p ∂p/∂e`, see the `state_form` module).
    ///
    /// # Errors
    /// [`EstimatorError::Geometry`] when the kinds cannot pair, `Unsupported` at range zero.
    pub fn linearize(
        &self,
        obs: &Observation,
        e: usize,
    ) -> Result<MeasurementLinearization, EstimatorError> {
        let el = &self.elements[e];
        let form = self.config.state_form;
        let mut l =
            linearize_pairing(self.config.measurement, &self.robot, obs, &el.estimate, el.kind)?;
        // Where the Jacobians are taken: the newest estimates, or (FEJ) the anchors.
        let (robot_at, feature_at) = match self.config.linearization {
            Linearization::FirstEstimates => (self.robot_anchor, self.anchor(el)),
            _ => (self.robot, el.estimate),
        };
        // FEJ takes the segment observation on the anchored line; the standard EKF on the
        // current line if asked (`EkfConfig::segment_jacobians_on_line`).
        let on_line = match self.config.linearization {
            Linearization::FirstEstimates => true,
            Linearization::Standard => self.config.segment_jacobians_on_line,
            Linearization::ObservabilityConstrained => false,
        };
        if on_line {
            jacobians_on_line(
                self.config.measurement,
                obs,
                el.kind,
                (&self.robot, &el.estimate),
                (&robot_at, &feature_at),
                &mut l,
            )?;
        }
        if form == StateForm::Additive {
            let r = state_form::additive_from_perturbation(FeatureKind::Robot, &robot_at);
            let f = state_form::additive_from_perturbation(el.kind, &feature_at);
            l.wrt_robot *= r.transpose();
            l.wrt_feature *= f.transpose();
        }
        if self.config.linearization == Linearization::ObservabilityConstrained {
            let (r, f) = observability::project_out(
                &l.wrt_robot,
                &l.wrt_feature,
                el.kind.dof(),
                &observability::nullspace(form, FeatureKind::Robot, &self.robot_anchor),
                &observability::nullspace(form, el.kind, &self.anchor(el)),
            );
            l.wrt_robot = r;
            l.wrt_feature = f;
        }
        Ok(l)
    }

    /// Element `e`'s rows of the nullspace the filter carries (at its anchor), when it keeps
    /// anchors ([`Linearization`]); `None` for the standard EKF.
    pub(crate) fn anchored_nullspace(&self, e: usize) -> Option<Matrix3<f64>> {
        let el = &self.elements[e];
        self.config
            .linearization
            .keeps_anchors()
            .then(|| observability::nullspace(self.config.state_form, el.kind, &self.anchor(el)))
    }

    /// An element's anchor (its first estimate), or its estimate if it has none.
    fn anchor(&self, el: &Element) -> Pose2 {
        self.anchors.get(&el.id).copied().unwrap_or(el.estimate)
    }

    /// `M_R` of [`observability::robot_anchor_map`] when anchors are kept, else the identity.
    fn robot_anchor_map(&self) -> Matrix3<f64> {
        if self.config.linearization.keeps_anchors() {
            observability::robot_anchor_map(self.config.state_form, &self.robot, &self.robot_anchor)
        } else {
            Matrix3::identity()
        }
    }

    /// The robot's anchor ([`Linearization`]): its estimate after the last prediction.
    #[must_use]
    pub fn robot_anchor(&self) -> Pose2 {
        self.robot_anchor
    }

    /// The prediction's Jacobian `F_x` on the robot block for the increment `u`, as
    /// [`predict`](Self::predict) applies it (with the robot's correction since its anchor
    /// for FEJ and OC-EKF): for tests and the observability analysis.
    #[must_use]
    pub fn prediction_jacobian(&self, u: &Pose2) -> Matrix3<f64> {
        let (j, _) =
            state_form::prediction(self.config.state_form, &self.robot, u, &Matrix3::zeros());
        j * self.robot_anchor_map()
    }

    /// Refuses an operation that would move the world base or merge states when the
    /// Jacobians keep anchors: the nullspace they keep would no longer be the filter's.
    pub(crate) fn standard_linearization_only(&self, what: &str) -> Result<(), EstimatorError> {
        refuse_anchors(&self.config, what)
    }

    /// The robot's additive `(x, y, θ)` covariance in the base frame.
    pub(crate) fn robot_additive_covariance(&self) -> Matrix3<f64> {
        let prr = self.block(0, 3, 0, 3);
        match self.config.state_form {
            StateForm::Perturbation => perturbation_to_additive(&self.robot, &prr),
            StateForm::Additive => prr,
        }
    }

    /// The health of the full covariance (`O(N³)`).
    #[must_use]
    pub fn health(&self) -> CovarianceHealth {
        CovarianceHealth::of(self.covariance())
    }

    /// The robot rows of the Kalman gain for pairing `obs` with element `e`,
    /// `W_R = (P_RR H_Rᵀ + P_RF H_Fᵀ) S⁻¹` (padded `3 x dim`): the quantity whose heading row
    /// must vanish for a static robot to stay consistent (paper Eq. 20).
    ///
    /// # Errors
    /// A bad observation, an unsupported pairing, or an `S` that is not positive definite.
    pub fn robot_gain(&self, obs: &Observation, e: usize) -> Result<Matrix3<f64>, EstimatorError> {
        check_observation(obs)?;
        let l = self.linearize(obs, e)?;
        let blocks = self.pairing_blocks(&l, e);
        let s = self.innovation_covariance(&blocks, &l.noise);
        let el = &self.elements[e];
        let c = self.block(0, 3, 0, 3) * l.wrt_robot.transpose()
            + self.block(0, 3, el.offset, el.kind.dof()) * l.wrt_feature.transpose();
        let d = l.dim;
        let sd = nalgebra::DMatrix::from_fn(d, d, |i, j| s[(i, j)]);
        let chol = sd.cholesky().ok_or_else(|| EstimatorError::NotPositiveDefinite {
            what: "innovation covariance S",
            why: "Cholesky failed".into(),
        })?;
        // W_Rᵀ = S⁻¹ C_Rᵀ.
        let ct = nalgebra::DMatrix::from_fn(d, 3, |i, j| c[(j, i)]);
        let wt = chol.solve(&ct);
        let mut w = Matrix3::zeros();
        for i in 0..3 {
            for j in 0..d {
                w[(i, j)] = wt[(j, i)];
            }
        }
        Ok(w)
    }

    /// The robot's perturbation covariance (robot frame): the block `P_RR` (in the additive
    /// form, rotated into the robot's frame).
    #[must_use]
    pub fn robot_perturbation_covariance(&self) -> Matrix3<f64> {
        let prr = Matrix3::from_fn(|i, j| self.get(i, j));
        self.to_perturbation(FeatureKind::Robot, &self.robot, &prr)
    }
}

/// `l`'s Jacobians replaced by those taken at `at` with the observation on the map line
/// ([`observation_on_line`]), its innovation left as it is: FEJ's anchors, or the current
/// estimates with [`EkfConfig::segment_jacobians_on_line`](crate::EkfConfig::segment_jacobians_on_line).
/// The implicit constraint of two segments, `h = (y_EF, θ_EF)`, depends on where F's frame
/// sits along its line unless `h = 0` (the rotation by `θ_EF` mixes the bound-out slide into
/// `y_EF`), so its Jacobians annihilate the segment's two-row nullspace only at `h = 0`:
/// there the observed frame is taken on the map line, `ẑ* = ⊖x̄_R ⊕ x̄_F ⊕ (−x_EF, 0, 0)`,
/// at the along-line offset `x_EF` it has now. Every other pairing keeps the Jacobians at
/// the observation as it is (theirs annihilate the nullspace at any `ẑ`). `now` is the
/// robot and the feature at their current estimates (where `l` was linearised).
///
/// # Errors
/// What [`linearize_pairing`] returns at `at`.
pub(crate) fn jacobians_on_line(
    measurement: MeasurementForm,
    obs: &Observation,
    kind: FeatureKind,
    now: (&Pose2, &Pose2),
    at: (&Pose2, &Pose2),
    l: &mut MeasurementLinearization,
) -> Result<(), EstimatorError> {
    let on_line = observation_on_line(measurement, obs, kind, now, at);
    let j = linearize_pairing(measurement, at.0, &on_line, at.1, kind)?;
    if j.dim == l.dim {
        l.wrt_robot = j.wrt_robot;
        l.wrt_feature = j.wrt_feature;
    }
    Ok(())
}

/// The observation a segment pairing is linearised with when its Jacobians must annihilate
/// what a segment cannot observe: for the implicit constraint between an observed and a
/// mapped segment, the observed frame taken on the map line `x_at_F ⊕ (−x_EF, 0, 0)` at the
/// along-line offset `x_EF` it has now (seen from `robot_at`), so that `h = 0` there; any
/// other pairing is returned as it is. `now` is the robot (the frame the observation is in)
/// and the feature at their current estimates, `at` where the Jacobians are taken (the same
/// for [`EkfConfig::segment_jacobians_on_line`](crate::EkfConfig::segment_jacobians_on_line),
/// the anchors for first-estimates Jacobians).
fn observation_on_line(
    measurement: MeasurementForm,
    obs: &Observation,
    kind: FeatureKind,
    now: (&Pose2, &Pose2),
    at: (&Pose2, &Pose2),
) -> Observation {
    if !(measurement == MeasurementForm::Implicit
        && obs.kind == FeatureKind::Segment
        && kind == FeatureKind::Segment)
    {
        return *obs;
    }
    let ef = now.0.compose(&obs.robot_from_feature).between(now.1);
    // A flipped observation (directions more than π/2 apart) pairs with its frame turned by
    // π: its along-line offset changes sign.
    let x_ef = if segslam_geometry::wrap_angle(ef.theta).abs() > std::f64::consts::FRAC_PI_2 {
        -ef.x
    } else {
        ef.x
    };
    let on_line = at.1.compose(&Pose2::new(-x_ef, 0.0, 0.0));
    Observation { robot_from_feature: at.0.between(&on_line), ..*obs }
}
