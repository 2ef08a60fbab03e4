//! The tree of transformations (the paper's Section 3.4, Eq. 31, Figs. 11-12): the map kept as
//! a chain of frames, each feature referenced to the frame that was at the robot when it was
//! first seen, the robot referenced to the last frame.
//!
//! The state is `[x_R, x_WF1, x_F1F2, …, x_F(m−1)Fm, features]` in an [`SpMapFilter`] whose
//! base is the world: the robot element holds `x_FmR`, frame element `k` (role
//! [`ElementRole::Frame`](crate::filter::ElementRole::Frame)) holds the link `x_F(k−1)Fk`
//! (`F0` the world), every feature its pose in its own frame. Each link is perturbed in its
//! own frame, as the robot is (three degrees of freedom).
//!
//! - **Prediction** moves the robot in `Fm`: the EKF's (`x̂_FmR ← x̂_FmR ⊕ u`).
//! - **New features** (Fig. 12: every update that adds one): a new frame `F(m+1)` is created at
//!   the robot, inheriting its estimate, covariance and cross-covariances
//!   ([`SpMapFilter::push_robot_as_frame`]), the robot is re-referenced to it with zero
//!   estimate and zero covariance, and the new features are initialised in it from the
//!   observation alone (`x̂_F(m+1)S = ẑ`, `P_SS = G_E R G_Eᵀ`).
//! - **Measurement** of a feature in frame `Fa`: through every link from `Fa` to the robot,
//!   `x_FaR = x_FaF(a+1) ⊕ … ⊕ x_FmR` (see [`crate::linearize_chain_pairing`]): the ordinary
//!   SPMap pairing with the robot at that composition, with one Jacobian block per link,
//!   `H_i = H_R J_{s_i}` (`s_i` the links after `i`), stacked into one
//!   [`MeasurementBatch`](crate::MeasurementBatch) and corrected together.
//! - **Outputs** in the world by composition: the robot `x_WR = x_WF1 ⊕ … ⊕ x_FmR` with its
//!   covariance through the same transfer Jacobians; each feature `x_WFa ⊕ x_FaS`.
//!
//! Cost: with the full covariance (this estimator) an update is the EKF's `O(N²)` plus
//! `O(k²)` per pairing for its chain of `k` links (`S = Σ_ij H_i P_ij H_jᵀ`), and the
//! compositions of every frame to the robot are `O(m²)` per scan for `m` frames.
//! [`Tree::optimistic`] keeps only the blocks of each frame with its features (the paper's
//! optimistic version); with a sparse covariance that would make an update proportional to
//! its chain, but here the covariance stays dense (zero blocks), so it costs the same.

use std::collections::HashMap;

use nalgebra::Matrix3;
use segslam_association::joint::individual_distance;
use segslam_association::{Associator, CompatibilityModel};
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2};
use serde::{Deserialize, Serialize};

mod merge;
mod view;

use view::TreeView;

use crate::checks::{check_observation, perturbation_to_additive, symmetrize3};
use crate::filter::{
    BasePolicy, MeasurementBatch, SpMapFilter, check_hypothesis, recover, with_model_noise,
};
use crate::{
    CovarianceHealth, EkfConfig, Estimator, EstimatorError, FeatureId, MapFeature, StateForm,
    UpdateReport,
};

/// Configuration of [`Tree`]. Serialised with every field optional (missing fields take the
/// [`Default`], [`TreeConfig::robust`]) and unknown fields refused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TreeConfig {
    /// The EKF core's parameters (association view, guard, extents, model noise).
    pub ekf: EkfConfig,
    /// New features get a new frame only once the robot is at least this far (m) from the
    /// last frame's origin, or has turned [`min_frame_rotation`](Self::min_frame_rotation)
    /// from it; nearer, they are added to the last frame through the robot
    /// (`x_FmS = x_FmR ⊕ z`, the EKF's augmentation in that frame). `0` with a zero rotation:
    /// a new frame every time features are added (the paper's Fig. 12). Fewer frames mean
    /// shorter chains: the cost of an update grows with the chain, the compositions with
    /// the square of the number of frames.
    pub min_frame_distance: f64,
    /// ... or turned this far (rad).
    pub min_frame_rotation: f64,
    /// The optimistic tree ([`Tree::optimistic`]).
    pub optimistic: bool,
}

impl TreeConfig {
    /// The paper's tree: [`EkfConfig::paper`], a new frame every time features are added.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            ekf: EkfConfig::paper(),
            min_frame_distance: 0.0,
            min_frame_rotation: 0.0,
            optimistic: false,
        }
    }

    /// The default: [`EkfConfig::robust`], a new frame at most every 2 m or 30° of the
    /// robot's motion (chosen on the simulated worlds and on intel and mit-csail,
    /// `docs/results.md`).
    #[must_use]
    pub fn robust() -> Self {
        Self {
            ekf: EkfConfig::robust(),
            min_frame_distance: 2.0,
            min_frame_rotation: 30f64.to_radians(),
            optimistic: false,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        self.ekf.validate()?;
        for (what, v) in [
            ("min_frame_distance", self.min_frame_distance),
            ("min_frame_rotation", self.min_frame_rotation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimatorError::Config {
                    what,
                    value: v.to_string(),
                    why: "must be finite and >= 0",
                });
            }
        }
        if self.ekf.state_form != StateForm::Perturbation {
            return Err(EstimatorError::Config {
                what: "state_form",
                value: "additive".into(),
                why: "the tree of transformations perturbs each link in its own frame",
            });
        }
        Ok(())
    }
}

impl Default for TreeConfig {
    fn default() -> Self {
        Self::robust()
    }
}

/// The tree of transformations (see the module docs): `tree` in the registry.
#[derive(Debug, Clone)]
pub struct Tree {
    filter: SpMapFilter,
    name: &'static str,
    /// The frame elements' ids in chain order: `frames[k]` holds `x_F(k)F(k+1)`, `F0` the
    /// world.
    frames: Vec<FeatureId>,
    /// The frame (index into `frames`) each feature is referenced to.
    frame_of: HashMap<FeatureId, usize>,
    /// The optimistic tree: the covariance kept block-diagonal, one block per frame with its
    /// features (the robot in the last frame's).
    optimistic: bool,
    /// When a new frame is made.
    config: TreeConfig,
    /// The compositions of the current state, made on demand and dropped by every change.
    cache: std::cell::OnceCell<Chain>,
}

/// The compositions of one scan: every frame to the robot.
#[derive(Debug, Clone)]
struct Chain {
    /// The offset of every link's perturbation: `frames` in order, then the robot (0).
    offsets: Vec<usize>,
    /// `poses[a] = x_FaR = link_a ⊕ … ⊕ link_m` for `a = 0..=m` (`poses[0]` the robot in
    /// the world; `poses[m]` the robot in the last frame).
    poses: Vec<Pose2>,
    /// `transfer[i] = J_{x_F(i+1)R}`: moves link `i`'s perturbation to the robot's end of the
    /// chain (the robot's own: the identity).
    transfer: Vec<Matrix3<f64>>,
    /// `sigma[a]`: the covariance of `x_FaR`'s perturbation at the robot.
    sigma: Vec<Matrix3<f64>>,
}

impl Tree {
    /// A tree with no map and no frame yet: the robot at `initial` in the world.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for a bad configuration or the additive state form (links
    /// are perturbed in their own frames), or a bad initial pose.
    pub fn new(config: TreeConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        config.validate()?;
        crate::filter::refuse_anchors(&config.ekf, "the tree of transformations")?;
        Ok(Self {
            filter: SpMapFilter::new(initial, &config.ekf, BasePolicy::World)?,
            name: "tree",
            frames: Vec::new(),
            frame_of: HashMap::new(),
            optimistic: config.optimistic,
            config,
            cache: std::cell::OnceCell::new(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> TreeConfig {
        TreeConfig { optimistic: self.optimistic, ..self.config }
    }

    /// The optimistic tree of transformations (the paper's Section 3.4): after every
    /// correction and every new frame the covariance between different frames' blocks (a
    /// frame with its features; the robot with the last frame) is dropped. The paper's
    /// maps with it are "practically indistinguishable", the filter "only slightly
    /// inconsistent" (`docs/results.md` measures how much). Here the covariance stays a
    /// dense matrix with zero blocks, so it costs what the full tree costs.
    #[must_use]
    pub fn optimistic(mut self, yes: bool) -> Self {
        self.optimistic = yes;
        self
    }

    /// Whether this is the optimistic tree.
    #[must_use]
    pub fn is_optimistic(&self) -> bool {
        self.optimistic
    }

    /// The optimistic tree's approximation: the covariance block-diagonal by frame (a frame
    /// with its features; the robot with the last frame), restored on the groups of the
    /// state rows `touched` (what an operation changed), so that its cost is that of the
    /// frames involved, not of the whole state.
    fn drop_cross_frame_blocks(&mut self, touched: &[usize]) -> Result<(), EstimatorError> {
        if !self.optimistic {
            return Ok(());
        }
        let groups = self.frames.len().max(1);
        let mut group = vec![groups - 1; self.filter.dim()];
        let frame_index: HashMap<FeatureId, usize> =
            self.frames.iter().enumerate().map(|(k, id)| (*id, k)).collect();
        for el in self.filter.elements() {
            let g = frame_index.get(&el.id).or_else(|| self.frame_of.get(&el.id));
            if let Some(&g) = g {
                group[el.offset..el.offset + el.kind.dof()].fill(g);
            }
        }
        let mut dirty = vec![false; groups];
        for &r in touched {
            if let Some(&g) = group.get(r) {
                dirty[g] = true;
            }
        }
        let rows: Vec<usize> = (0..group.len()).filter(|&r| dirty[group[r]]).collect();
        self.filter.keep_block_diagonal(&group, &rows)
    }

    /// The same estimator registered under another name.
    #[must_use]
    pub fn named(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }

    /// The filter holding the tree's state.
    #[must_use]
    pub fn filter(&self) -> &SpMapFilter {
        &self.filter
    }

    /// The number of frames created so far.
    #[must_use]
    pub fn num_frames(&self) -> usize {
        self.frames.len()
    }

    fn offset_of(&self, id: FeatureId) -> Result<usize, EstimatorError> {
        self.filter
            .element_index(id)
            .map(|e| self.filter.elements()[e].offset)
            .ok_or(EstimatorError::UnknownFeature(id))
    }

    /// The compositions of the current state (cached until the state changes).
    fn chain(&self) -> Result<&Chain, EstimatorError> {
        if let Some(c) = self.cache.get() {
            return Ok(c);
        }
        let c = self.compute_chain()?;
        Ok(self.cache.get_or_init(|| c))
    }

    /// The compositions of every frame to the robot, with their covariances (`O(m²)`; `O(m)`
    /// for the optimistic tree, whose links are uncorrelated but for the last frame's with
    /// the robot).
    fn compute_chain(&self) -> Result<Chain, EstimatorError> {
        let m = self.frames.len();
        let mut offsets = Vec::with_capacity(m + 1);
        let mut links = Vec::with_capacity(m + 1);
        for id in &self.frames {
            let e = self.filter.element_index(*id).ok_or(EstimatorError::UnknownFeature(*id))?;
            let el = &self.filter.elements()[e];
            offsets.push(el.offset);
            links.push(el.estimate);
        }
        offsets.push(0);
        links.push(self.filter.robot_estimate());
        let mut poses = vec![Pose2::IDENTITY; m + 1];
        poses[m] = links[m];
        for a in (0..m).rev() {
            poses[a] = links[a].compose(&poses[a + 1]);
        }
        let transfer: Vec<Matrix3<f64>> = (0..=m)
            .map(|i| if i == m { Matrix3::identity() } else { poses[i + 1].j_transfer() })
            .collect();
        let f = &self.filter;
        let block = |i: usize, j: usize| f.block(offsets[i], 3, offsets[j], 3);
        let mut sigma = vec![Matrix3::zeros(); m + 1];
        sigma[m] = block(m, m);
        for a in (0..m).rev() {
            // x_FaR = link_a ⊕ x_F(a+1)R: d = T_a d_a + d_(a+1), and
            // x = Σ_(j>a) P[l_a, l_j] T_jᵀ = (Σ_(j>a) T_j P[l_j, l_a])ᵀ.
            // The optimistic tree's covariance is block-diagonal by frame, the robot in the
            // last frame's block (`drop_cross_frame_blocks`): only that pair is correlated.
            let first_correlated = if self.optimistic { m.max(a + 1) } else { a + 1 };
            // The robot (offset 0, link m) is below every frame: P[l_a, R] is in the lower
            // triangle's first three columns; a later frame's rows are below l_a, so
            // P[l_j, l_a] is read down l_a's columns, three contiguous values a block.
            let mut y = Matrix3::zeros();
            if first_correlated < m {
                let o = offsets[a];
                let cols = [f.lower_column(o), f.lower_column(o + 1), f.lower_column(o + 2)];
                for (j, t) in transfer.iter().enumerate().take(m).skip(first_correlated) {
                    let r0 = offsets[j] - o;
                    let b = Matrix3::from_fn(|r, c| cols[c][r0 + r - c]);
                    y += t * b;
                }
            }
            let x = y.transpose() + block(a, m);
            let t = transfer[a];
            sigma[a] = symmetrize3(
                &(sigma[a + 1]
                    + t * block(a, a) * t.transpose()
                    + t * x
                    + x.transpose() * t.transpose()),
            );
        }
        Ok(Chain { offsets, poses, transfer, sigma })
    }

    /// The robot in the world and the covariance of its perturbation.
    fn world_robot(&self) -> Result<(Pose2, Matrix3<f64>), EstimatorError> {
        let c = self.chain()?;
        Ok((c.poses[0], c.sigma[0]))
    }

    /// Adds `observations` as new features: in a new frame at the robot (the first time, and
    /// whenever the robot is far enough from the last frame), otherwise in the last frame.
    /// Returns them and whether a frame was made.
    fn add_features(
        &mut self,
        observations: &[Observation],
        to_add: &[usize],
    ) -> Result<(Vec<(usize, FeatureId)>, bool), EstimatorError> {
        self.cache.take();
        let robot = self.filter.robot_estimate();
        let c = &self.config;
        let new_frame = self.frames.is_empty()
            || robot.x.hypot(robot.y) >= c.min_frame_distance
            || robot.theta.abs() >= c.min_frame_rotation;
        if new_frame {
            let frame = self.filter.push_robot_as_frame()?;
            self.frames.push(frame);
        }
        let k = self.frames.len() - 1;
        let mut added = Vec::with_capacity(to_add.len());
        for &i in to_add {
            let id = self.filter.augment(&observations[i])?;
            self.frame_of.insert(id, k);
            added.push((i, id));
        }
        Ok((added, new_frame))
    }
}

impl Estimator for Tree {
    fn name(&self) -> &'static str {
        self.name
    }

    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        self.cache.take();
        self.filter.predict(increment, q)
    }

    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        for obs in observations {
            check_observation(obs)?;
        }
        let config = *self.filter.config();
        let observations = with_model_noise(observations, config.segment_model_noise);
        let features: Vec<usize> = (0..self.filter.elements().len())
            .filter(|&e| self.filter.elements()[e].is_feature())
            .collect();
        let thresholds = self.filter.new_feature_thresholds();
        // Association, and the correction with the pairings.
        let chain = self.chain()?.clone();
        let (hyp, batch) = {
            let view = TreeView::new(self, &chain, &observations, &features);
            let mut hyp = associator.associate(&view)?;
            check_hypothesis(&hyp, observations.len(), features.len())?;
            if let (0, Some(t), true, true) =
                (hyp.num_paired(), thresholds, config.guard_unpaired_scans, associator.gates())
                && let Some(h) = recover(&view, &t, config.new_feature_confidence)
            {
                hyp = h;
            }
            let mut batch = MeasurementBatch::new();
            for p in hyp.pairs() {
                let (l, blocks) = view.lin(p.observation, p.feature).ok_or_else(|| {
                    EstimatorError::BadHypothesis(format!(
                        "observation {} cannot pair with feature {}",
                        p.observation, p.feature
                    ))
                })?;
                batch.push(l.dim, &l.h, &l.noise, &blocks)?;
            }
            (hyp, batch)
        };
        let mut report = UpdateReport::default();
        if !batch.is_empty() {
            self.cache.take();
            let (nis, dof) = self.filter.correct(&batch)?;
            report.nis = nis;
            report.nis_dof = dof;
            let touched: Vec<usize> =
                batch.iter().flat_map(|m| m.blocks.iter().map(|b| b.offset)).collect();
            self.drop_cross_frame_blocks(&touched)?;
        }
        // The geometric update of the paired segments, seen from the corrected chain.
        let chain = if batch.is_empty() { chain } else { self.chain()?.clone() };
        let mut grown = Vec::new();
        for p in hyp.pairs() {
            let e = features[p.feature];
            let id = self.filter.elements()[e].id;
            let a = self.chain_index(id).unwrap_or(0);
            if self.filter.extend_seen_from(e, &observations[p.observation], &chain.poses[a]) {
                grown.push(id);
            }
            if let Some(threshold) = config.recenter_distance {
                self.filter.recenter(e, threshold)?;
            }
            report.paired.push((p.observation, id));
        }
        // Which unpaired observations become features: not too short, and (the duplicate
        // guard) not compatible with a mapped feature after the correction.
        let mut to_add = Vec::new();
        {
            let view = TreeView::new(self, &chain, &observations, &features);
            let guard = thresholds.filter(|_| hyp.num_paired() > 0 || config.guard_unpaired_scans);
            for i in hyp.unpaired() {
                let obs = &observations[i];
                let short = obs.kind == FeatureKind::Segment
                    && obs
                        .extent
                        .is_some_and(|(a, b)| (b - a).abs() < config.min_new_segment_length);
                let near = guard.is_some_and(|t| {
                    (0..features.len()).any(|j| {
                        view.geometric_gate(i, j)
                            && view.innovation(i, j).is_some_and(|inn| {
                                individual_distance(&inn)
                                    .is_some_and(|d2| d2 < t[inn.dim.clamp(1, 3) - 1])
                            })
                    })
                });
                if short || near { report.ignored.push(i) } else { to_add.push(i) }
            }
        }
        if !to_add.is_empty() {
            let before = self.filter.dim();
            // The new rows are correlated with the robot's group, the last frame's until now.
            let last = self.frames.last().and_then(|id| self.offset_of(*id).ok());
            let (added, new_frame) = self.add_features(&observations, &to_add)?;
            report.added = added;
            report.base_changed = new_frame;
            let touched: Vec<usize> = last.into_iter().chain(before..self.filter.dim()).collect();
            self.drop_cross_frame_blocks(&touched)?;
            self.cache.take();
        }
        // Last, since a fusion removes a feature (`EkfConfig::merge_duplicates`).
        if let (true, Some(t)) = (config.merge_duplicates, thresholds) {
            grown.dedup();
            report.fused = self.merge_grown(&grown, &t)?;
        }
        Ok(report)
    }

    fn robot(&self) -> Gaussian<Pose2> {
        match self.world_robot() {
            Ok((mean, cov)) => Gaussian { mean, cov: perturbation_to_additive(&mean, &cov) },
            // Unreachable: every frame id is in the filter.
            Err(_) => Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::from_element(f64::NAN) },
        }
    }

    /// Every feature in the world: `x_WFa ⊕ x_FaS`, its perturbation's covariance through the
    /// links from the world to its frame (`O(m²)` for the frames' compositions, `O(a)` per
    /// feature for its cross-covariance with them).
    fn features(&self) -> Vec<MapFeature> {
        let m = self.frames.len();
        let Ok(offsets) = self
            .frames
            .iter()
            .map(|id| self.offset_of(*id))
            .collect::<Result<Vec<usize>, EstimatorError>>()
        else {
            return Vec::new();
        };
        let links: Vec<Pose2> = self
            .frames
            .iter()
            .filter_map(|id| {
                self.filter.element_index(*id).map(|e| self.filter.elements()[e].estimate)
            })
            .collect();
        // By frame: its features.
        let mut by_frame: Vec<Vec<usize>> = vec![Vec::new(); m];
        for (e, el) in self.filter.elements().iter().enumerate() {
            if el.is_feature()
                && let Some(&k) = self.frame_of.get(&el.id)
            {
                by_frame[k].push(e);
            }
        }
        // W_(k+1) = W_k ⊕ link_k; d W_(k+1) = A_k d W_k + d_k, A_k = J_{link_k}; u[i] the
        // transfer of link i's perturbation to the end of W_(k+1).
        let mut out = Vec::with_capacity(self.filter.num_features());
        let mut w = Pose2::IDENTITY;
        let mut sw = Matrix3::zeros();
        let mut u: Vec<Matrix3<f64>> = Vec::with_capacity(m);
        for k in 0..m {
            let a = links[k].j_transfer();
            let block = |i: usize, j: usize| self.filter.block(offsets[i], 3, offsets[j], 3);
            let mut y = Matrix3::zeros();
            for (i, ui) in u.iter().enumerate() {
                y += ui * block(i, k);
            }
            sw = symmetrize3(
                &(a * sw * a.transpose() + block(k, k) + a * y + y.transpose() * a.transpose()),
            );
            for ui in &mut u {
                *ui = a * *ui;
            }
            u.push(Matrix3::identity());
            w = w.compose(&links[k]);
            for &e in &by_frame[k] {
                let el = self.filter.elements()[e];
                let d = el.kind.dof();
                // cov(d W, d S): Σ_i u_i P_(i,S).
                let mut c = Matrix3::zeros();
                for (i, ui) in u.iter().enumerate() {
                    c += ui * self.filter.block(offsets[i], 3, el.offset, d);
                }
                let g = el.kind.bind_rows(&el.estimate.j_transfer());
                let pss = self.filter.block(el.offset, d, el.offset, d);
                let mut cov = g * sw * g.transpose() + g * c + c.transpose() * g.transpose() + pss;
                for i in 0..3 {
                    for j in 0..3 {
                        if i >= d || j >= d {
                            cov[(i, j)] = 0.0;
                        }
                    }
                }
                out.push(MapFeature {
                    id: el.id,
                    kind: el.kind,
                    world_from_feature: w.compose(&el.estimate),
                    cov: symmetrize3(&cov),
                    extent: el.extent,
                    label: el.label,
                });
            }
        }
        out
    }

    fn state_dim(&self) -> usize {
        self.filter.dim()
    }

    fn num_features(&self) -> usize {
        self.filter.num_features()
    }

    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        if !self.frame_of.contains_key(&id) {
            return Err(EstimatorError::UnknownFeature(id));
        }
        self.cache.take();
        self.filter.remove(id)?;
        self.frame_of.remove(&id);
        Ok(())
    }

    fn covariance_health(&self) -> CovarianceHealth {
        self.filter.health()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MeasurementForm;
    use segslam_association::{KnownCorrespondences, Pairing};
    use segslam_geometry::Segment;

    /// Six alternating walls along x, both tests' map.
    fn corridor_walls() -> Vec<Pose2> {
        (0..6).map(|k| Pose2::new(1.5 * k as f64, 2.0 - 4.0 * (k % 2) as f64, 0.05)).collect()
    }

    /// The walls within `reach` (along x) of the robot at `truth`, seen exactly, labelled
    /// by index.
    fn seen_walls(walls: &[Pose2], truth: &Pose2, reach: f64) -> Vec<Observation> {
        let r = nalgebra::Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
        walls
            .iter()
            .enumerate()
            .filter(|(_, w)| (w.x - truth.x).abs() < reach)
            .map(|(k, w)| {
                let seg = Segment::new(truth.between(w), -1.0, 1.0).expect("segment");
                Observation::segment(&seg, &r).expect("valid").with_id(k as u64)
            })
            .collect()
    }

    /// The optimistic tree restores its block structure on the groups an operation touched
    /// only: after every step of a run that adds frames and comes back to its first walls,
    /// no covariance entry between two frames' groups is left.
    #[test]
    fn the_optimistic_tree_is_block_diagonal_after_every_step() {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-4).expect("valid");
        let config = TreeConfig { optimistic: true, ..TreeConfig::paper() };
        let mut tree = Tree::new(config, &start).expect("tree");
        let walls = corridor_walls();
        let q = Matrix3::from_diagonal(&[1e-3, 5e-4, 2e-4].into());
        let mut truth = Pose2::IDENTITY;
        let route: Vec<Pose2> = (0..12)
            .map(|k| if k < 6 { Pose2::new(1.5, 0.0, 0.0) } else { Pose2::new(-1.5, 0.0, 0.0) })
            .collect();
        for u in &route {
            let seen = seen_walls(&walls, &truth, 2.0);
            tree.update(&seen, &KnownCorrespondences).expect("update");
            let group_of = |offset: usize| -> usize {
                tree.filter
                    .elements()
                    .iter()
                    .find(|e| offset >= e.offset && offset < e.offset + e.kind.dof())
                    .map_or(tree.frames.len() - 1, |e| {
                        tree.frames
                            .iter()
                            .position(|f| *f == e.id)
                            .or_else(|| tree.frame_of.get(&e.id).copied())
                            .expect("every element has a frame")
                    })
            };
            let n = tree.filter.dim();
            let group: Vec<usize> = (0..n).map(group_of).collect();
            for i in 0..n {
                for j in 0..n {
                    if group[i] != group[j] {
                        assert!(tree.filter.get(i, j).abs() == 0.0, "({i}, {j})");
                    }
                }
            }
            // The chain's world-robot covariance (its O(m) path) is the dense
            // `Σ_ij T_i P_ij T_jᵀ` over every link.
            let c = tree.chain().expect("chain").clone();
            let mut dense = Matrix3::zeros();
            for (i, ti) in c.transfer.iter().enumerate() {
                for (j, tj) in c.transfer.iter().enumerate() {
                    dense +=
                        ti * tree.filter.block(c.offsets[i], 3, c.offsets[j], 3) * tj.transpose();
                }
            }
            assert!((c.sigma[0] - dense).amax() < 1e-12 * (1.0 + dense.amax()), "{dense}");
            truth = truth.compose(u);
            tree.predict(u, &q).expect("predict");
        }
        assert!(tree.num_frames() >= 5, "{}", tree.num_frames());
        assert!(tree.covariance_health().healthy);
    }

    /// The full tree's chain: every composition's covariance `Σ_a` is the dense
    /// `Σ_(i,j≥a) T_i P_ij T_jᵀ`, after every step of a run out and back whose frames become
    /// correlated through walls seen again from later frames.
    #[test]
    fn the_full_chain_covariances_are_the_dense_sums() {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-4).expect("valid");
        let mut tree = Tree::new(TreeConfig::paper(), &start).expect("tree");
        let walls = corridor_walls();
        let q = Matrix3::from_diagonal(&[1e-3, 5e-4, 2e-4].into());
        let mut truth = Pose2::IDENTITY;
        let mut correlated = 0usize;
        for k in 0..12 {
            let u = if k < 6 { Pose2::new(1.5, 0.0, 0.1) } else { Pose2::new(-1.5, 0.0, -0.1) };
            let seen = seen_walls(&walls, &truth, 3.5);
            tree.update(&seen, &KnownCorrespondences).expect("update");
            let c = tree.chain().expect("chain").clone();
            let m = c.offsets.len() - 1;
            for a in 0..=m {
                let mut dense = Matrix3::zeros();
                for i in a..=m {
                    for j in a..=m {
                        let p = tree.filter.block(c.offsets[i], 3, c.offsets[j], 3);
                        if i != j && i < m && j < m && p.amax() > 0.0 {
                            correlated += 1;
                        }
                        dense += c.transfer[i] * p * c.transfer[j].transpose();
                    }
                }
                let d = (c.sigma[a] - dense).amax();
                assert!(d < 1e-12 * (1.0 + dense.amax()), "step {k}, link {a}: {}", c.sigma[a]);
            }
            truth = truth.compose(&u);
            tree.predict(&u, &q).expect("predict");
        }
        assert!(tree.num_frames() >= 4, "{}", tree.num_frames());
        assert!(correlated > 0, "no two frames were correlated: the test checks nothing");
    }

    /// The tree's Jacobian blocks over the chain are those of
    /// [`crate::linearize_chain_pairing`] (which is checked against finite differences), for
    /// a wall mapped two frames back.
    #[test]
    fn the_chain_blocks_are_the_chain_linearisation() {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-4).expect("valid");
        let mut tree = Tree::new(TreeConfig::paper(), &start).expect("tree");
        let r = nalgebra::Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
        let wall = |robot: &Pose2, w: &Pose2, id| {
            let seg = Segment::new(robot.between(w), -2.0, 2.0).expect("segment");
            Observation::segment(&seg, &r).expect("valid").with_id(id)
        };
        let walls =
            [Pose2::new(1.0, 1.5, 0.1), Pose2::new(3.0, -1.2, 1.4), Pose2::new(5.0, 2.0, -0.3)];
        let q = Matrix3::from_diagonal(&[1e-3, 5e-4, 2e-4].into());
        let mut truth = Pose2::IDENTITY;
        for w in &walls {
            let seen = wall(&truth, w, 0);
            tree.update(&[seen.with_id(w.x as u64)], &KnownCorrespondences).expect("adds");
            let u = Pose2::new(0.8, 0.1, 0.2);
            truth = truth.compose(&u);
            tree.predict(&u, &q).expect("predict");
        }
        assert_eq!(tree.num_frames(), 3);
        let chain = tree.chain().expect("chain").clone();
        let features: Vec<usize> = (0..tree.filter.elements().len())
            .filter(|&e| tree.filter.elements()[e].is_feature())
            .collect();
        let obs = [wall(&truth, &walls[0], 1)];
        let view = TreeView::new(&tree, &chain, &obs, &features);
        let (l, blocks) = view.lin(0, 0).expect("pairs");
        // The first wall is in F1: its chain is x_F1F2, x_F2F3, x_F3R.
        let links: Vec<Pose2> = tree.frames[1..]
            .iter()
            .map(|id| {
                tree.filter.elements()[tree.filter.element_index(*id).expect("frame")].estimate
            })
            .chain(std::iter::once(tree.filter.robot_estimate()))
            .collect();
        let el = tree.filter.elements()[features[0]];
        let reference = crate::linearize_chain_pairing(
            MeasurementForm::Implicit,
            &links,
            &obs[0],
            &el.estimate,
            el.kind,
        )
        .expect("linearises");
        assert_eq!(blocks.len(), links.len() + 1);
        assert!((l.h - reference.pairing.h).amax() < 1e-12);
        for (b, h) in blocks.iter().zip(&reference.wrt_links) {
            assert!((b.jacobian - h).amax() < 1e-12, "{} vs {h}", b.jacobian);
        }
        let last = blocks.last().expect("feature block");
        assert_eq!(last.offset, el.offset);
        assert!((last.jacobian - reference.pairing.wrt_feature).amax() < 1e-12);
        // The innovation covariance over the chain is positive definite.
        let s = view.innovation(0, 0).expect("innovation").s;
        assert!(s[(0, 0)] > 0.0 && s.fixed_view::<2, 2>(0, 0).determinant() > 0.0);
        // The innovation covariance from the chain's Σ_a and Y is the dense
        // `H P Hᵀ + noise` over every block, for a wall of each frame.
        let obs: Vec<Observation> =
            walls.iter().enumerate().map(|(k, w)| wall(&truth, w, k as u64)).collect();
        let view = TreeView::new(&tree, &chain, &obs, &features);
        for (i, j) in [(0, 0), (1, 1), (2, 2), (0, 2)] {
            let fast = view.innovation(i, j).expect("innovation").s;
            let (l, blocks) = view.lin(i, j).expect("pairs");
            let dense = tree.filter.innovation_covariance(&blocks, &l.noise);
            assert!((fast - dense).amax() < 1e-12 * (1.0 + dense.amax()), "{fast} vs {dense}");
            // And the same through the cached P Hᵀ once a cross-covariance asked for it.
            let _ = view.cross_covariance(
                Pairing { observation: i, feature: j },
                Pairing { observation: i, feature: j },
            );
            let cached = view.innovation(i, j).expect("innovation").s;
            assert!((cached - dense).amax() < 1e-12 * (1.0 + dense.amax()));
        }
    }
}
