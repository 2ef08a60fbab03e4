//! Nearest neighbour: each observation pairs with its individually compatible feature of
//! smallest Mahalanobis distance.
//!
//! With `one_to_one`, conflicts are resolved greedily: all candidate pairs are taken in order
//! of increasing distance (ties by observation, then feature index) and a pair is accepted
//! when neither its observation nor its feature is paired yet. Nearest neighbour never looks
//! at the pairings together; its hypothesis may be jointly incompatible, which
//! [`NnOutcome::jointly_compatible`] reports (the paper uses it to choose shape constraints,
//! and JCBB for the scan's observations).

use segslam_geometry::chi2_quantile;
use serde::{Deserialize, Serialize};

use crate::{
    AssociationError, Associator, Candidates, CompatibilityModel, Gate, GatingConfig, GatingStats,
    Hypothesis, JointCompatibility, Pairing,
};

/// Configuration of [`NearestNeighbour`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NnConfig {
    /// The individual compatibility gate.
    pub gating: GatingConfig,
    /// Whether a feature may pair with at most one observation (greedy resolution).
    pub one_to_one: bool,
}

impl NnConfig {
    /// The classical nearest neighbour: `α = 0.95`, geometric gate on, each observation to
    /// its closest compatible feature independently (the paper's rule for choosing a shape
    /// constraint: "the constraint with the minimum Mahalanobis distance is chosen").
    #[must_use]
    pub const fn paper() -> Self {
        Self { gating: GatingConfig::paper(), one_to_one: false }
    }

    /// [`paper`](Self::paper) with one-to-one greedy resolution.
    #[must_use]
    pub const fn one_to_one() -> Self {
        Self { one_to_one: true, ..Self::paper() }
    }
}

impl Default for NnConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// What nearest neighbour found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NnOutcome {
    /// The hypothesis; `joint_distance` is the joint `D²` of its pairings (0 when they have
    /// none or their joint covariance is not positive definite); `nodes` is the pairs gated.
    pub hypothesis: Hypothesis,
    /// Degrees of freedom of the joint test of the pairings.
    pub dof: usize,
    /// Whether the pairings pass the joint test at the gate's confidence; `None` when their
    /// joint covariance is not positive definite.
    pub jointly_compatible: Option<bool>,
    /// What the individual gate did.
    pub gating: GatingStats,
}

/// Nearest-neighbour association; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestNeighbour {
    config: NnConfig,
    gate: Gate,
}

impl NearestNeighbour {
    /// A nearest-neighbour associator.
    ///
    /// # Errors
    /// [`AssociationError::Config`] for a confidence outside `(0, 1)`.
    pub fn new(config: NnConfig) -> Result<Self, AssociationError> {
        Ok(Self { config, gate: Gate::new(config.gating)? })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> NnConfig {
        self.config
    }

    /// Gates the model and pairs.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract.
    pub fn solve(&self, model: &dyn CompatibilityModel) -> Result<NnOutcome, AssociationError> {
        let candidates = self.gate.candidates(model)?;
        self.solve_candidates(model, &candidates)
    }

    /// Pairs from candidates already gated.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract;
    /// [`AssociationError::Input`] when `candidates` do not fit the model
    /// ([`Candidates::check_against`]).
    pub fn solve_candidates(
        &self,
        model: &dyn CompatibilityModel,
        candidates: &Candidates,
    ) -> Result<NnOutcome, AssociationError> {
        candidates.check_against(model)?;
        let n = model.num_observations();
        let mut h = Hypothesis::empty(n);
        let mut chosen = Vec::new();
        if self.config.one_to_one {
            let mut all: Vec<(f64, usize, usize)> = (0..n)
                .flat_map(|i| {
                    candidates.of(i).iter().enumerate().map(move |(k, c)| (c.distance, i, k))
                })
                .collect();
            all.sort_by(|a, b| {
                a.0.total_cmp(&b.0)
                    .then(a.1.cmp(&b.1))
                    .then(candidates.of(a.1)[a.2].feature.cmp(&candidates.of(b.1)[b.2].feature))
            });
            let mut feature_used = vec![false; model.num_features()];
            for (_, i, k) in all {
                let c = &candidates.of(i)[k];
                if h.pairings[i].is_none() && !feature_used[c.feature] {
                    h.pairings[i] = Some(c.feature);
                    feature_used[c.feature] = true;
                }
            }
        } else {
            for (i, slot) in h.pairings.iter_mut().enumerate() {
                *slot = candidates.of(i).first().map(|c| c.feature);
            }
        }
        for (i, p) in h.pairings.iter().enumerate() {
            if let Some(f) = *p {
                let c = candidates.of(i).iter().find(|c| c.feature == f).copied();
                chosen.extend(c.map(|c| (Pairing { observation: i, feature: f }, c.innovation)));
            }
        }
        let mut joint = JointCompatibility::with_capacity(3 * chosen.len());
        let mut pd = true;
        for (p, inn) in &chosen {
            if joint.push(model, *p, inn)?.is_none() {
                pd = false;
                break;
            }
        }
        let dof: usize = chosen.iter().map(|(_, inn)| inn.dim).sum();
        let jointly_compatible = if !pd {
            None
        } else if dof == 0 {
            Some(true)
        } else {
            #[allow(clippy::cast_precision_loss, reason = "dof is small")]
            let t = chi2_quantile(dof as f64, self.config.gating.confidence).map_err(|_| {
                AssociationError::Config {
                    what: "gating.confidence",
                    value: self.config.gating.confidence,
                    range: "(0, 1)",
                }
            })?;
            Some(joint.distance() < t)
        };
        h.joint_distance = if pd { joint.distance() } else { 0.0 };
        h.nodes = candidates.stats().pairs;
        Ok(NnOutcome { hypothesis: h, dof, jointly_compatible, gating: candidates.stats() })
    }
}

impl Associator for NearestNeighbour {
    fn name(&self) -> &'static str {
        "nn"
    }

    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        self.solve(model).map(|o| o.hypothesis)
    }
}
