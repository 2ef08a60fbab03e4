//! Individual compatibility: the model's geometric gate, then the chi-square test on each
//! pairing's Mahalanobis distance (paper Eq. 11): observation `i` and feature `j` are
//! individually compatible when `h_ijᵀ S_ij⁻¹ h_ij < χ²(dim h_ij, α)`.

use segslam_geometry::chi2_quantile;
use serde::{Deserialize, Serialize};

use crate::joint::{individual_distance, validate_innovation};
use crate::{AssociationError, CompatibilityModel, Innovation};

/// Configuration of the individual compatibility gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatingConfig {
    /// Confidence `α` of the chi-square test, in `(0, 1)`: a pairing passes when its squared
    /// Mahalanobis distance is below `χ²(dim, α)`. Larger `α`, wider gate.
    pub confidence: f64,
    /// Whether to apply the model's [`geometric_gate`](CompatibilityModel::geometric_gate)
    /// before the statistical test.
    pub geometric: bool,
}

impl GatingConfig {
    /// `α = 0.95` with the geometric gate on. The paper (Rodriguez-Losada et al. 2007) gives no
    /// `α`; 0.95 is the usual choice in the JCBB literature and the default fixed for this
    /// crate. The paper keeps segment extents outside the filter (symmetries and partiality of
    /// segment observations) without spelling out a gate on them; for segments the model's
    /// geometric gate is the overlap of the observation with the map segment's extent, the
    /// rule this project fixed.
    #[must_use]
    pub const fn paper() -> Self {
        Self { confidence: 0.95, geometric: true }
    }
}

impl Default for GatingConfig {
    fn default() -> Self {
        Self::paper()
    }
}

pub(crate) fn check_confidence(what: &'static str, value: f64) -> Result<(), AssociationError> {
    if value > 0.0 && value < 1.0 {
        Ok(())
    } else {
        Err(AssociationError::Config { what, value, range: "(0, 1)" })
    }
}

/// One individually compatible map feature of an observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// The map feature.
    pub feature: usize,
    /// The model's innovation for this pairing (validated).
    pub innovation: Innovation,
    /// Its squared Mahalanobis distance `hᵀ S⁻¹ h`.
    pub distance: f64,
}

/// What the gate did with the pairs it saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct GatingStats {
    /// Pairs (observation, feature) looked at.
    pub pairs: u64,
    /// Pairs the model said cannot pair (different kinds).
    pub kind_mismatches: u64,
    /// Pairs closed by the geometric gate.
    pub geometric_rejections: u64,
    /// Pairs whose innovation covariance is not positive definite (counted incompatible).
    pub not_positive_definite: u64,
    /// Pairs that failed the chi-square test.
    pub statistical_rejections: u64,
    /// Pairs that passed: the candidates.
    pub accepted: u64,
}

/// The individually compatible features of every observation, each list sorted by
/// increasing distance (ties by feature index).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Candidates {
    lists: Vec<Vec<Candidate>>,
    stats: GatingStats,
}

impl Candidates {
    /// Number of observations.
    #[must_use]
    pub fn num_observations(&self) -> usize {
        self.lists.len()
    }

    /// The candidates of observation `observation`, closest first.
    ///
    /// # Panics
    /// If `observation` is out of range.
    #[must_use]
    pub fn of(&self, observation: usize) -> &[Candidate] {
        &self.lists[observation]
    }

    /// What the gate did.
    #[must_use]
    pub fn stats(&self) -> GatingStats {
        self.stats
    }

    /// Checks that these candidates can belong to `model`: as many observations, features in
    /// range.
    ///
    /// # Errors
    /// [`AssociationError::Input`] otherwise.
    pub fn check_against(&self, model: &dyn CompatibilityModel) -> Result<(), AssociationError> {
        let (n, m) = (model.num_observations(), model.num_features());
        if self.lists.len() != n {
            return Err(AssociationError::Input(format!(
                "candidates for {} observations, model has {n}",
                self.lists.len()
            )));
        }
        if let Some(c) = self.lists.iter().flatten().find(|c| c.feature >= m) {
            return Err(AssociationError::Input(format!(
                "candidate feature {} out of range (model has {m})",
                c.feature
            )));
        }
        Ok(())
    }

    /// Total number of candidate pairings.
    #[must_use]
    pub fn total(&self) -> usize {
        self.lists.iter().map(Vec::len).sum()
    }
}

/// The outcome of gating one pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GateOutcome {
    /// The model says they cannot pair.
    KindMismatch,
    /// Closed by the model's geometric gate.
    Geometric,
    /// The innovation covariance is not positive definite.
    NotPositiveDefinite,
    /// Failed the chi-square test, with the squared distance.
    Rejected(f64),
    /// Individually compatible.
    Accepted(Candidate),
}

/// The individual compatibility gate: thresholds `χ²(d, α)` for `d = 1, 2, 3`, computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    config: GatingConfig,
    thresholds: [f64; 3],
}

impl Gate {
    /// A gate.
    ///
    /// # Errors
    /// [`AssociationError::Config`] unless `0 < confidence < 1`.
    pub fn new(config: GatingConfig) -> Result<Self, AssociationError> {
        check_confidence("gating.confidence", config.confidence)?;
        let mut thresholds = [0.0; 3];
        for (d, t) in thresholds.iter_mut().enumerate() {
            #[allow(clippy::cast_precision_loss, reason = "d is 0..3")]
            let dof = (d + 1) as f64;
            *t = chi2_quantile(dof, config.confidence).map_err(|_| AssociationError::Config {
                what: "gating.confidence",
                value: config.confidence,
                range: "(0, 1)",
            })?;
        }
        Ok(Self { config, thresholds })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> GatingConfig {
        self.config
    }

    /// `χ²(dim, α)`, for `dim` in 1..=3.
    #[must_use]
    pub fn threshold(&self, dim: usize) -> Option<f64> {
        dim.checked_sub(1).and_then(|i| self.thresholds.get(i)).copied()
    }

    /// Gates one pair.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model's innovation breaks the contract.
    pub fn test(
        &self,
        model: &dyn CompatibilityModel,
        observation: usize,
        feature: usize,
    ) -> Result<GateOutcome, AssociationError> {
        if self.config.geometric && !model.geometric_gate(observation, feature) {
            return Ok(GateOutcome::Geometric);
        }
        let Some(innovation) = model.innovation(observation, feature) else {
            return Ok(GateOutcome::KindMismatch);
        };
        validate_innovation(&innovation, observation, feature)?;
        let Some(distance) = individual_distance(&innovation) else {
            return Ok(GateOutcome::NotPositiveDefinite);
        };
        let threshold = self.thresholds[innovation.dim - 1];
        Ok(if distance < threshold {
            GateOutcome::Accepted(Candidate { feature, innovation, distance })
        } else {
            GateOutcome::Rejected(distance)
        })
    }

    /// Gates every pair of the model: `num_observations · num_features` tests.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model's innovation breaks the contract.
    pub fn candidates(
        &self,
        model: &dyn CompatibilityModel,
    ) -> Result<Candidates, AssociationError> {
        let (n, m) = (model.num_observations(), model.num_features());
        let mut stats = GatingStats::default();
        let mut lists = Vec::with_capacity(n);
        for i in 0..n {
            let mut list = Vec::new();
            for j in 0..m {
                stats.pairs += 1;
                match self.test(model, i, j)? {
                    GateOutcome::KindMismatch => stats.kind_mismatches += 1,
                    GateOutcome::Geometric => stats.geometric_rejections += 1,
                    GateOutcome::NotPositiveDefinite => stats.not_positive_definite += 1,
                    GateOutcome::Rejected(_) => stats.statistical_rejections += 1,
                    GateOutcome::Accepted(c) => {
                        stats.accepted += 1;
                        list.push(c);
                    }
                }
            }
            list.sort_by(|a, b| a.distance.total_cmp(&b.distance).then(a.feature.cmp(&b.feature)));
            lists.push(list);
        }
        Ok(Candidates { lists, stats })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Pairing;
    use nalgebra::{Matrix3, Vector3};

    /// Observation i, feature j: 1-d innovation `h = i - j` with unit variance; odd features
    /// are geometrically closed for observation 0; feature 9 is of another kind.
    struct Line;

    impl CompatibilityModel for Line {
        fn num_observations(&self) -> usize {
            3
        }
        fn num_features(&self) -> usize {
            10
        }
        fn innovation(&self, i: usize, j: usize) -> Option<Innovation> {
            if j == 9 {
                return None;
            }
            #[allow(clippy::cast_precision_loss, reason = "small indices")]
            let h = i as f64 - j as f64 * 0.5;
            let mut s = Matrix3::zeros();
            s[(0, 0)] = 1.0;
            Some(Innovation { dim: 1, h: Vector3::new(h, 0.0, 0.0), s })
        }
        fn cross_covariance(&self, _: Pairing, _: Pairing) -> Matrix3<f64> {
            Matrix3::zeros()
        }
        fn geometric_gate(&self, i: usize, j: usize) -> bool {
            !(i == 0 && j % 2 == 1)
        }
    }

    #[test]
    fn gate_thresholds_and_candidates() {
        let gate = Gate::new(GatingConfig::paper()).expect("valid");
        assert!((gate.threshold(1).expect("1") - 3.841_458_820_694_124).abs() < 1e-6);
        assert!((gate.threshold(2).expect("2") - 5.991_464_547_107_979).abs() < 1e-6);
        assert_eq!(gate.threshold(0), None);
        assert_eq!(gate.threshold(4), None);
        let c = gate.candidates(&Line).expect("valid");
        // Observation 0: even features only, |h| = j/2 < 1.96: j = 0, 2.
        let f0: Vec<usize> = c.of(0).iter().map(|c| c.feature).collect();
        assert_eq!(f0, vec![0, 2]);
        // Observation 2: h = 2 - j/2, |h| < 1.96 for j = 1..=7, sorted by distance.
        let f2: Vec<usize> = c.of(2).iter().map(|c| c.feature).collect();
        assert_eq!(f2, vec![4, 3, 5, 2, 6, 1, 7]);
        let s = c.stats();
        assert_eq!(s.pairs, 30);
        assert_eq!(s.kind_mismatches, 2, "feature 9 for observations 1 and 2");
        assert_eq!(s.geometric_rejections, 5);
        assert_eq!(s.accepted as usize, c.total());
        assert_eq!(
            s.pairs,
            s.kind_mismatches
                + s.geometric_rejections
                + s.accepted
                + s.statistical_rejections
                + s.not_positive_definite
        );
        let no_geo =
            Gate::new(GatingConfig { geometric: false, ..GatingConfig::paper() }).expect("ok");
        assert_eq!(no_geo.candidates(&Line).expect("valid").of(0).len(), 4);
    }

    #[test]
    fn bad_confidence_is_a_config_error() {
        for bad in [0.0, 1.0, -0.5, f64::NAN, 2.0] {
            let e = Gate::new(GatingConfig { confidence: bad, geometric: true });
            assert!(
                matches!(e, Err(AssociationError::Config { what: "gating.confidence", .. })),
                "{bad}"
            );
        }
    }
}
