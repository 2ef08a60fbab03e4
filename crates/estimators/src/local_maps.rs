//! Local map joining (the paper's Section 3.2, its ref. 33; Tardós et al. 2002): a sequence
//! of small local maps, each built by its own EKF from the robot's pose at its start with zero
//! robot covariance, each joined into the global map when it is full.

use faer::Mat;
use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_geometry::{Gaussian, Observation, Pose2};
use serde::{Deserialize, Serialize};

use crate::checks::{additive_to_perturbation, perturbation_to_additive, symmetrize3};
use crate::filter::{BasePolicy, JoinReport, SpMapFilter};
use crate::shape::ShapeGates;
use crate::{
    CovarianceHealth, EkfConfig, Estimator, EstimatorError, FeatureId, MapFeature, ShapeConfig,
    UpdateReport,
};

/// Configuration of [`LocalMaps`]. Serialised with every field optional (missing fields take
/// the [`Default`], [`LocalMapsConfig::robust`]) and unknown fields refused. The fusion at
/// joining uses [`EkfConfig::segment_model_noise`] of `ekf` (see [`SpMapFilter::fuse`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalMapsConfig {
    /// The EKF of each local map and of the global map.
    pub ekf: EkfConfig,
    /// Whether the local maps apply shape constraints (the paper: parallelism inside the
    /// local maps, none in the global one; [`LocalMapsConfig::parallel`]). `false`: plain
    /// local maps.
    pub local_shape_constraints: bool,
    /// The local maps' shape constraints (the paper's experiments: parallelism only,
    /// [`ShapeConfig::parallel_only`]).
    pub shape: ShapeConfig,
    /// Whether each local map is built robocentrically (its base moved to the robot after
    /// every prediction, as [`Robocentric`](crate::Robocentric); robocentric map joining,
    /// the paper's ref. 34, [`LocalMapsConfig::robocentric`]) and changed back to its
    /// origin when it is joined. `false`: local maps with a fixed base.
    pub robocentric: bool,
    /// A local map is full, and joined, once it holds this many features (0: no limit).
    pub max_features: usize,
    /// ... or once the robot travelled this far in it (m, odometry path; 0: no limit).
    pub max_distance: f64,
    /// ... or once the robot's heading standard deviation in it exceeds this (rad; 0: no
    /// limit): the local map's own linearisation error.
    pub max_heading_std: f64,
    /// Rank tolerance of the perfect fusion at joining (as
    /// [`ShapeConfig::rank_tolerance`]): rows already enforced (a singular joint innovation
    /// covariance) are dropped.
    pub join_tolerance: f64,
    /// The local maps' [`EkfConfig::unpaired_scan_inflation`], whatever `ekf` says: a scan
    /// of which nothing pairs in a local map is associated again with the robot's
    /// covariance inflated by this factor squared (under `ekf`'s
    /// [`guard_unpaired_scans`](EkfConfig::guard_unpaired_scans); 1: off). 3 by default: on
    /// `floor-24` it takes `local-maps` from an ATE of 3.65 m to 0.016 m (with the join's
    /// inflation), where the same inflation in the global `ekf` raised its NEES mean from
    /// 24.6 to 239 (`docs/results.md`, local map joining), so [`EkfConfig::robust`] keeps it
    /// off.
    pub unpaired_scan_inflation: f64,
}

impl LocalMapsConfig {
    /// The default, chosen on the simulated worlds and on intel and mit-csail
    /// (`docs/results.md`): [`EkfConfig::robust`], no local shape constraints, a local map
    /// full at 40 features, 10 m of path or a heading standard deviation of 3°. On the two
    /// real logs local parallelism made the relations error worse (intel 1.74 vs 1.15 m,
    /// mit-csail 1.00 vs 0.52 m); on the simulated worlds it made no difference.
    #[must_use]
    pub fn robust() -> Self {
        Self {
            ekf: EkfConfig::robust(),
            local_shape_constraints: false,
            shape: ShapeConfig::parallel_only(),
            robocentric: false,
            max_features: 40,
            max_distance: 10.0,
            max_heading_std: 3f64.to_radians(),
            join_tolerance: 1e-9,
            unpaired_scan_inflation: 3.0,
        }
    }

    /// [`robust`](Self::robust) with the paper's local parallelism
    /// ([`ShapeConfig::parallel_only`] inside every local map, none in the global one).
    #[must_use]
    pub fn parallel() -> Self {
        Self { local_shape_constraints: true, ..Self::robust() }
    }

    /// [`robust`](Self::robust) with robocentric local maps (robocentric map joining,
    /// Castellanos et al. 2007, the paper's ref. 34): every local map is kept in the robot's
    /// frame, so that its updates run with no robot uncertainty; the global map keeps the
    /// world as its base.
    #[must_use]
    pub fn robocentric() -> Self {
        Self { robocentric: true, ..Self::robust() }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        self.ekf.validate()?;
        EkfConfig { unpaired_scan_inflation: self.unpaired_scan_inflation, ..self.ekf }
            .validate()?;
        self.shape.validate()?;
        if self.local_shape_constraints && self.ekf.merge_duplicates {
            return Err(EstimatorError::Config {
                what: "merge_duplicates",
                value: "true".into(),
                why: "a merged wall's perfect shape relations are not carried into the wall \
                      it becomes: not with local shape constraints",
            });
        }
        for (what, v) in
            [("max_distance", self.max_distance), ("max_heading_std", self.max_heading_std)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(EstimatorError::Config {
                    what,
                    value: v.to_string(),
                    why: "must be finite and non-negative (0: no limit)",
                });
            }
        }
        if self.max_features == 0 && self.max_distance == 0.0 && self.max_heading_std == 0.0 {
            return Err(EstimatorError::Config {
                what: "max_features",
                value: "0".into(),
                why: "a local map needs a limit: max_features, max_distance or max_heading_std",
            });
        }
        if !(self.join_tolerance > 0.0 && self.join_tolerance < 1.0) {
            return Err(EstimatorError::Config {
                what: "join_tolerance",
                value: self.join_tolerance.to_string(),
                why: "must be in (0, 1)",
            });
        }
        if self.ekf.state_form != crate::StateForm::Perturbation {
            return Err(EstimatorError::Config {
                what: "ekf.state_form",
                value: "additive".into(),
                why: "map joining composes SPMap perturbations",
            });
        }
        Ok(())
    }
}

impl Default for LocalMapsConfig {
    fn default() -> Self {
        Self::robust()
    }
}

/// Local map joining: the robot maps with a small local EKF whose base is its pose at the
/// local map's start (zero robot covariance there, so updates run with a small heading
/// uncertainty and a small state); when the local map is full
/// ([`LocalMapsConfig::max_features`], `max_distance`, `max_heading_std`), it joins the
/// global map ([`SpMapFilter::join`]: composed into the world through the global robot,
/// associated with the global features by the run's associator, the pairings fused as
/// perfect constraints with a rank-revealing update, the copies merged), and a new local map
/// starts at the robot. The join of a full local map is made at the next update, before its
/// observations, so that a local map's first walls are seen from its base.
/// [`finish`](Estimator::finish) joins the last one.
///
/// [`robot`](Estimator::robot) composes the global robot (the current local map's base) with
/// the local robot; [`features`](Estimator::features) lists the global features and the
/// current local map's, composed into the world (a wall seen again in the current local map
/// appears twice until it is joined). Feature ids are unique over the run; a local feature
/// fused at joining disappears into the global feature it paired with
/// ([`UpdateReport::fused`]). Registered as `local-maps`.
#[derive(Debug, Clone)]
pub struct LocalMaps {
    name: &'static str,
    config: LocalMapsConfig,
    global: SpMapFilter,
    local: SpMapFilter,
    gates: Option<ShapeGates>,
    /// Odometry path in the current local map (m).
    travelled: f64,
    /// The current local map is full: it is joined at the next update, before that update's
    /// observations, so that every local map's first observations are made from its base.
    pending: bool,
    joins: Vec<JoinReport>,
}

impl LocalMaps {
    /// Starts at `initial` (additive world-frame covariance) with an empty map, named
    /// `local-maps`.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for a bad configuration, `NonFinite` or
    /// `NotPositiveDefinite` for a bad initial pose or covariance.
    pub fn new(config: LocalMapsConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        crate::filter::refuse_anchors(&config.ekf, "map joining")?;
        config.validate()?;
        let global = SpMapFilter::new(initial, &config.ekf, BasePolicy::World)?;
        let gates = if config.local_shape_constraints {
            Some(ShapeGates::new(config.shape)?)
        } else {
            None
        };
        let local = Self::fresh_local(&config, &global)?;
        Ok(Self {
            name: "local-maps",
            config,
            global,
            local,
            gates,
            travelled: 0.0,
            pending: false,
            joins: Vec::new(),
        })
    }

    fn fresh_local(
        config: &LocalMapsConfig,
        global: &SpMapFilter,
    ) -> Result<SpMapFilter, EstimatorError> {
        let origin = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
        let policy = if config.robocentric {
            BasePolicy::RobotAfterEveryPrediction
        } else {
            BasePolicy::World
        };
        let ekf =
            EkfConfig { unpaired_scan_inflation: config.unpaired_scan_inflation, ..config.ekf };
        let mut local = SpMapFilter::new(&origin, &ekf, policy)?;
        local.set_next_id(global.next_id());
        Ok(local)
    }

    /// The same estimator under another name (see [`GlobalEkf::named`](crate::GlobalEkf::named)).
    #[must_use]
    pub fn named(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &LocalMapsConfig {
        &self.config
    }

    /// The global map's filter: its robot is the current local map's base.
    #[must_use]
    pub fn global(&self) -> &SpMapFilter {
        &self.global
    }

    /// The current local map's filter.
    #[must_use]
    pub fn local(&self) -> &SpMapFilter {
        &self.local
    }

    /// What every joining did so far, in order.
    #[must_use]
    pub fn joins(&self) -> &[JoinReport] {
        &self.joins
    }

    /// The robot in the current local map's origin frame, with the covariance of its
    /// perturbation (through the origin's frame element for a robocentric local map).
    fn local_robot(&self) -> (Pose2, Matrix3<f64>) {
        if self.local.policy().moves() {
            let g = self.local.world_robot();
            (g.mean, additive_to_perturbation(&g.mean, &g.cov))
        } else {
            (self.local.robot_estimate(), self.local.robot_perturbation_covariance())
        }
    }

    /// Whether the current local map is full.
    fn full(&self) -> bool {
        let c = &self.config;
        let heading_var = self.local_robot().1[(2, 2)];
        (c.max_features > 0 && self.local.num_features() >= c.max_features)
            || (c.max_distance > 0.0 && self.travelled >= c.max_distance)
            || (c.max_heading_std > 0.0 && heading_var >= c.max_heading_std.powi(2))
    }

    /// Whether the current local map holds nothing to join: no feature, no motion.
    fn empty(&self) -> bool {
        let (robot, cov) = self.local_robot();
        self.local.num_features() == 0 && robot == Pose2::IDENTITY && cov.iter().all(|v| *v == 0.0)
    }

    /// Joins the current local map into the global map and starts a new one at the robot.
    fn join(&mut self, associator: &dyn Associator) -> Result<JoinReport, EstimatorError> {
        let report = if self.local.policy().moves() {
            let mut local = self.local.clone();
            local.rebase_to_world()?;
            self.global.join(&local, associator, self.config.join_tolerance)?
        } else {
            self.global.join(&self.local, associator, self.config.join_tolerance)?
        };
        self.local = Self::fresh_local(&self.config, &self.global)?;
        self.travelled = 0.0;
        self.pending = false;
        self.joins.push(report.clone());
        Ok(report)
    }

    /// The current local map's base, `x̂_WB`, with the covariance of its perturbation.
    fn base(&self) -> (Pose2, Matrix3<f64>) {
        (self.global.robot_estimate(), self.global.robot_perturbation_covariance())
    }
}

impl Estimator for LocalMaps {
    fn name(&self) -> &'static str {
        self.name
    }

    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        self.local.predict(increment, q)?;
        self.travelled += increment.x.hypot(increment.y);
        Ok(())
    }

    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        // A full local map is joined here, at the first scan after it filled, not at the
        // scan that filled it: the new local map then starts at the robot's pose of this
        // scan, and this scan's walls are mapped from its base with no robot uncertainty.
        // Joined at the scan that filled it, a new local map would start one odometry step
        // before its first observation; with a heading limit below one step's odometry
        // noise every local map would then hold a single scan.
        let joined = if self.pending { Some(self.join(associator)?) } else { None };
        let mut report = self.local.update(observations, associator)?;
        if let Some(gates) = &self.gates
            && !report.added.is_empty()
        {
            let new: Vec<usize> =
                report.added.iter().filter_map(|(_, id)| self.local.element_index(*id)).collect();
            report.constraints = self.local.constrain(&new, gates)?;
        }
        if let Some(joined) = joined {
            report.fused = joined.fused;
            report.base_changed = true;
        }
        self.pending = self.full();
        Ok(report)
    }

    fn robot(&self) -> Gaussian<Pose2> {
        let (base, pbb) = self.base();
        let (local, plr) = self.local_robot();
        let a = local.j_transfer();
        let cov = symmetrize3(&(a * pbb * a.transpose() + plr));
        let mean = base.compose(&local);
        Gaussian { mean, cov: perturbation_to_additive(&mean, &cov) }
    }

    fn features(&self) -> Vec<MapFeature> {
        let (base, pbb) = self.base();
        let mut out = self.global.world_features();
        out.extend(self.local.world_features().into_iter().map(|f| {
            let a = f.kind.bind_rows(&f.world_from_feature.j_transfer());
            let d = f.kind.dof();
            let mut cov = a * pbb * a.transpose() + f.cov;
            for i in 0..3 {
                for j in 0..3 {
                    if i >= d || j >= d {
                        cov[(i, j)] = 0.0;
                    }
                }
            }
            MapFeature {
                world_from_feature: base.compose(&f.world_from_feature),
                cov: symmetrize3(&cov),
                ..f
            }
        }));
        out
    }

    fn state_dim(&self) -> usize {
        self.global.dim() + self.local.dim()
    }

    fn num_features(&self) -> usize {
        self.global.num_features() + self.local.num_features()
    }

    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        if self.local.element_index(id).is_some() {
            return self.local.remove(id);
        }
        self.global.remove(id)
    }

    /// Joins the last local map (nothing if it holds nothing, or if a join already left
    /// it empty): the report's `fused` holds the local features merged into global ones.
    fn finish(&mut self, associator: &dyn Associator) -> Result<UpdateReport, EstimatorError> {
        let mut report = UpdateReport::default();
        if !self.empty() {
            report.fused = self.join(associator)?.fused;
            report.base_changed = true;
        }
        Ok(report)
    }

    /// The health of the joint covariance of the global and the local map (independent:
    /// block diagonal).
    fn covariance_health(&self) -> CovarianceHealth {
        let (g, l) = (self.global.covariance(), self.local.covariance());
        let (n, m) = (g.nrows(), l.nrows());
        let joint = Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
            (true, true) => g[(i, j)],
            (false, false) => l[(i - n, j - n)],
            _ => 0.0,
        });
        CovarianceHealth::of(joint.as_ref())
    }
}
