//! One scan's update, in phases that an estimator can recombine:
//!
//! 1. [`SpMapFilter::associate`]: the observations checked (and the segments' model noise
//!    added), the associator run on the filter's view of them, the hypothesis checked;
//! 2. [`SpMapFilter::correct_pairs`]: the EKF correction with any subset of the pairings
//!    (all at once: the standard batched update; one at a time: a sequential update that
//!    re-linearises at the estimate each correction leaves);
//! 3. [`SpMapFilter::complete_update`]: the geometric update of the paired segments'
//!    extents, re-centring, the unpaired observations classified (too short, a duplicate of
//!    a mapped feature, or new), the base moved to the robot if the [`BasePolicy`] says so,
//!    and the new features added.
//!
//! [`SpMapFilter::update`] is the three in a row.

use std::borrow::Cow;

use segslam_association::joint::individual_distance;
use segslam_association::{Associator, CompatibilityModel, Hypothesis, Pairing, joint_distance};
use segslam_geometry::{FeatureKind, Observation, chi2_quantile};

use super::view::{View, check_hypothesis};
use super::{BasePolicy, SpMapFilter};
use crate::checks::check_observation;
use crate::{EstimatorError, UpdateReport};

/// The observations of one scan associated with the map ([`SpMapFilter::associate`]):
/// what the later phases of the update work on.
#[derive(Debug, Clone)]
pub struct Association<'o> {
    observations: Cow<'o, [Observation]>,
    hypothesis: Hypothesis,
    /// The element index of each feature the associator saw (`0..m`).
    features: Vec<usize>,
}

impl Association<'_> {
    /// The observations as the filter uses them (checked, with the segments' model noise
    /// added).
    #[must_use]
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The associator's hypothesis, over the observations and the map features in order.
    #[must_use]
    pub fn hypothesis(&self) -> &Hypothesis {
        &self.hypothesis
    }

    /// The pairings as `(observation index, element index)`.
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.hypothesis.pairs().map(|p| (p.observation, self.features[p.feature]))
    }

    /// The number of pairings.
    #[must_use]
    pub fn num_paired(&self) -> usize {
        self.hypothesis.num_paired()
    }
}

/// Rank tolerance of the fusion of duplicates
/// ([`EkfConfig::merge_duplicates`](crate::EkfConfig::merge_duplicates)), as map joining's
/// default; the tree's merge takes it too.
pub(crate) const MERGE_TOLERANCE: f64 = 1e-9;

impl SpMapFilter {
    /// The whole update of one scan: association through `associator`, one stacked EKF
    /// correction, the geometric update of segment extents (and re-centring), then new
    /// features (after a change of base to the robot under
    /// [`BasePolicy::RobotBeforeNewFeatures`]).
    ///
    /// # Errors
    /// Bad observations, an associator's error or invalid hypothesis, an innovation
    /// covariance that is not positive definite, numerical breakdown.
    pub fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        let association = self.associate(observations, associator)?;
        let (nis, dof) = self.correct_pairs(&association, association.pairs())?;
        self.complete_update(association, nis, dof)
    }

    /// Phase 1 of [`update`](Self::update): checks the observations, adds the segments'
    /// model noise ([`EkfConfig::segment_model_noise`](crate::EkfConfig::segment_model_noise)),
    /// and associates them with the map features through `associator`. The state is not
    /// changed.
    ///
    /// # Errors
    /// A bad observation, the associator's error, or a hypothesis that does not fit.
    pub fn associate<'o>(
        &mut self,
        observations: &'o [Observation],
        associator: &dyn Associator,
    ) -> Result<Association<'o>, EstimatorError> {
        for obs in observations {
            check_observation(obs)?;
            super::state_form::check_kind(self.config.state_form, obs.kind)?;
        }
        let observations = with_model_noise(observations, self.config.segment_model_noise);
        let mut features = std::mem::take(&mut self.feature_buf);
        features.clear();
        features.extend((0..self.elements.len()).filter(|&i| self.elements[i].is_feature()));
        let view = View::new(self, &observations, &features);
        let hypothesis = associator
            .associate(&view)
            .map_err(EstimatorError::from)
            .and_then(|h| check_hypothesis(&h, observations.len(), features.len()).map(|()| h))
            .and_then(|h| match (h.num_paired(), self.new_feature_thresholds) {
                (0, Some(t)) if self.config.guard_unpaired_scans && associator.gates() => {
                    match recover(&view, &t, self.config.new_feature_confidence) {
                        Some(r) => Ok(r),
                        None => self.relocalize(view, associator).map(|r| r.unwrap_or(h)),
                    }
                }
                _ => Ok(h),
            });
        match hypothesis {
            Ok(hypothesis) => Ok(Association { observations, hypothesis, features }),
            Err(e) => {
                self.feature_buf = features;
                Err(e)
            }
        }
    }

    /// Phase 2 of [`update`](Self::update): the EKF correction with the `pairs`
    /// (`(observation index, element index)`, e.g. [`Association::pairs`] or a subset),
    /// each linearised at the current estimate, stacked into one update
    /// ([`correct`](Self::correct)). Returns `(hᵀ S⁻¹ h, dim h)`.
    ///
    /// # Errors
    /// An unsupported pairing, an `S` that is not positive definite (the state is then
    /// unchanged), or numerical breakdown.
    pub fn correct_pairs(
        &mut self,
        association: &Association<'_>,
        pairs: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<(f64, usize), EstimatorError> {
        let mut batch = std::mem::take(&mut self.batch);
        batch.clear();
        let out = self
            .fill_batch(&mut batch, association.observations(), pairs)
            .and_then(|()| self.correct(&batch));
        self.batch = batch;
        out
    }

    /// Linearises every pairing of `pairs` at the current estimate into `batch`.
    fn fill_batch(
        &self,
        batch: &mut super::MeasurementBatch,
        observations: &[Observation],
        pairs: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<(), EstimatorError> {
        for (i, e) in pairs {
            let l = self.linearize(&observations[i], e)?;
            batch.push_pairing(&l, &self.pairing_blocks(&l, e));
        }
        Ok(())
    }

    /// Phase 3 of [`update`](Self::update), after the corrections: the geometric update of
    /// every paired segment's extent and re-centring; the unpaired observations too short to
    /// map ([`EkfConfig::min_new_segment_length`](crate::EkfConfig::min_new_segment_length))
    /// or compatible with a mapped feature after the correction (the duplicate guard,
    /// [`EkfConfig::new_feature_confidence`](crate::EkfConfig::new_feature_confidence))
    /// are ignored, the others become features, after a change of base
    /// under [`BasePolicy::RobotBeforeNewFeatures`]. `nis` and `nis_dof` are what the
    /// corrections returned, for the report.
    ///
    /// # Errors
    /// A failed re-centring or augmentation (numerical breakdown).
    pub fn complete_update(
        &mut self,
        association: Association<'_>,
        nis: f64,
        nis_dof: usize,
    ) -> Result<UpdateReport, EstimatorError> {
        let Association { observations, hypothesis: hyp, features } = association;
        let out = self.complete_with(&observations, &hyp, &features, nis, nis_dof);
        self.feature_buf = features;
        out
    }

    fn complete_with(
        &mut self,
        observations: &[Observation],
        hyp: &Hypothesis,
        features: &[usize],
        nis: f64,
        nis_dof: usize,
    ) -> Result<UpdateReport, EstimatorError> {
        let mut report = UpdateReport { nis, nis_dof, ..UpdateReport::default() };
        let mut grown = Vec::new();
        for pair in hyp.pairs() {
            let e = features[pair.feature];
            if self.extend(e, &observations[pair.observation]) {
                grown.push(e);
            }
            report.paired.push((pair.observation, self.elements[e].id));
        }
        grown.sort_unstable();
        grown.dedup();
        // Ids, since re-centring and new features come before the merge, which needs them.
        let grown_ids: Vec<crate::FeatureId> = if self.config.merge_duplicates {
            grown.iter().map(|&e| self.elements[e].id).collect()
        } else {
            Vec::new()
        };
        if let Some(threshold) = self.config.recenter_distance {
            for e in grown {
                self.recenter(e, threshold)?;
            }
        }
        let (mut to_add, mut ignored) = (Vec::new(), Vec::new());
        for i in hyp.unpaired() {
            let obs = &observations[i];
            let short = obs.kind == FeatureKind::Segment
                && obs
                    .extent
                    .is_some_and(|(a, b)| (b - a).abs() < self.config.min_new_segment_length);
            if short { ignored.push(i) } else { to_add.push(i) }
        }
        if let (Some(t), false, true) = (
            self.new_feature_thresholds,
            to_add.is_empty(),
            hyp.num_paired() > 0 || self.config.guard_unpaired_scans,
        ) {
            // The duplicate guard, against the corrected state; also when nothing paired
            // under `guard_unpaired_scans` (what was compatible enough was recovered by
            // `associate`, see `recover`).
            // A scan of which nothing pairs is most often a robot off by 2-3 σ (a large
            // odometry error, every innovation just above the individual gate together);
            // its walls are in the map already, and mapping them again locks the error in:
            // later scans pair with the new copies, the old ones are never corrected (on the
            // simulated `loop` world, 20 seeds, `ekf`'s Monte Carlo ANEES went from 27.5 to
            // 11.5, `docs/results.md`). Ignored, they are seen again at the next scans with
            // the robot's uncertainty grown by the prediction, and pair then.
            let view = View::new(self, observations, features);
            let near = |i: usize| {
                (0..features.len()).any(|j| {
                    view.geometric_gate(i, j)
                        && view.innovation(i, j).is_some_and(|inn| {
                            individual_distance(&inn)
                                .is_some_and(|d2| d2 < t[inn.dim.clamp(1, 3) - 1])
                        })
                })
            };
            let (dup, new): (Vec<usize>, Vec<usize>) = to_add.iter().partition(|&&i| near(i));
            ignored.extend(dup);
            ignored.sort_unstable();
            to_add = new;
        }
        if self.policy == BasePolicy::RobotBeforeNewFeatures && !to_add.is_empty() {
            self.change_base_to_robot()?;
            report.base_changed = true;
        }
        for i in to_add {
            report.added.push((i, self.augment(&observations[i])?));
        }
        // Last, since a fusion removes an element and `features` indexes them.
        if let (true, Some(t)) = (self.config.merge_duplicates, self.new_feature_thresholds) {
            // One wall mapped twice, now overlapping: fused, the newer into the older
            // (`EkfConfig::merge_duplicates`).
            for id in grown_ids {
                let Some(e) = self.element_index(id) else { continue };
                if let Some(f) = self.duplicate_of(e, &t, MERGE_TOLERANCE)? {
                    let pair =
                        if self.elements[e].id.0 > self.elements[f].id.0 { (e, f) } else { (f, e) };
                    report.fused.extend(self.fuse(&[pair], MERGE_TOLERANCE)?.pairs);
                }
            }
        }
        report.ignored = ignored;
        Ok(report)
    }
}

impl SpMapFilter {
    /// The second recovery of a scan of which nothing paired, when [`recover`] found none:
    /// the associator is run again on `view` with the robot's covariance inflated by `k²`
    /// ([`EkfConfig::unpaired_scan_inflation`](crate::EkfConfig::unpaired_scan_inflation)),
    /// as if the robot were `k` times as uncertain as it believes; its hypothesis is taken
    /// if it pairs at least [`RELOCALIZATION_MIN_PAIRINGS`] observations (their correction
    /// then uses the filter's own covariance). `None`: off (`k ≤ 1`), too few observations,
    /// or too few pairings.
    fn relocalize(
        &self,
        view: View<'_>,
        associator: &dyn Associator,
    ) -> Result<Option<Hypothesis>, EstimatorError> {
        let k = self.config.unpaired_scan_inflation;
        let (n, m) = (view.num_observations(), view.num_features());
        if k <= 1.0 || n < RELOCALIZATION_MIN_PAIRINGS || m < RELOCALIZATION_MIN_PAIRINGS {
            return Ok(None);
        }
        let view = view.inflated(k);
        let h = associator.associate(&view)?;
        check_hypothesis(&h, n, m)?;
        Ok((h.num_paired() >= RELOCALIZATION_MIN_PAIRINGS).then_some(h))
    }
}

/// The fewest pairings that [`SpMapFilter::relocalize`] takes: one pairing under an inflated
/// covariance is too easily the wrong wall; two that are jointly compatible agree on where
/// the robot is.
pub(crate) const RELOCALIZATION_MIN_PAIRINGS: usize = 2;

/// The recovery of a scan of which the associator paired nothing, under the duplicate guard
/// (thresholds `t`, `χ²(d, α)` for `d = 1, 2, 3`, at confidence `α`): most often the robot is
/// 2-3 σ off (every innovation just above the associator's gate together), and the walls it
/// sees are in the map. Every observation compatible at `α` with exactly one map feature
/// (geometric gate, then `hᵀ S⁻¹ h < χ²(d, α)`) is paired with it, if no two share a feature
/// and the pairings are jointly compatible at `α`; otherwise (an observation compatible with
/// several features, or the joint test failing) there is no recovery (`None`) and the guard
/// ignores what it finds compatible. Without it the guard would leave the robot blind for as
/// long as its error stays between the two confidences, and the shape-constrained EKF would
/// lose the heading correction that mapping the walls again and constraining them to the old
/// ones gave it.
pub(crate) fn recover(
    view: &dyn CompatibilityModel,
    t: &[f64; 3],
    confidence: Option<f64>,
) -> Option<Hypothesis> {
    let confidence = confidence?;
    let (n, m) = (view.num_observations(), view.num_features());
    let mut pairings = vec![None; n];
    let mut pairs = Vec::new();
    for (i, slot) in pairings.iter_mut().enumerate() {
        let mut candidates = (0..m).filter(|&j| {
            view.geometric_gate(i, j)
                && view.innovation(i, j).is_some_and(|inn| {
                    individual_distance(&inn).is_some_and(|d2| d2 < t[inn.dim.clamp(1, 3) - 1])
                })
        });
        match (candidates.next(), candidates.next()) {
            (Some(j), None) => {
                if pairs.iter().any(|p: &Pairing| p.feature == j) {
                    return None;
                }
                *slot = Some(j);
                pairs.push(Pairing { observation: i, feature: j });
            }
            (None, _) => {}
            (Some(_), Some(_)) => return None,
        }
    }
    if pairs.is_empty() {
        return None;
    }
    let joint = joint_distance(view, &pairs).ok()??;
    let limit = chi2_quantile(joint.dof as f64, confidence).ok()?;
    (joint.distance < limit).then_some(Hypothesis {
        pairings,
        joint_distance: joint.distance,
        nodes: 0,
    })
}

/// `observations` with the segments' model noise `[σ_y, σ_θ]` added to their covariance
/// ([`EkfConfig::segment_model_noise`](crate::EkfConfig::segment_model_noise)); borrowed
/// unchanged when it is zero.
pub(crate) fn with_model_noise(
    observations: &[Observation],
    [sy, st]: [f64; 2],
) -> Cow<'_, [Observation]> {
    if sy <= 0.0 && st <= 0.0 {
        return Cow::Borrowed(observations);
    }
    Cow::Owned(
        observations
            .iter()
            .map(|o| {
                let mut o = *o;
                if o.kind == FeatureKind::Segment {
                    o.cov[(0, 0)] += sy * sy;
                    o.cov[(1, 1)] += st * st;
                }
                o
            })
            .collect(),
    )
}
