//! The contract between an estimator and the associators: [`CompatibilityModel`] (what an
//! estimator exposes), [`Associator`] (a strategy), [`Hypothesis`] (the answer), and the
//! [`KnownCorrespondences`] associator. The rules are written in the crate docs.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// One pairing: observation `observation` with map feature `feature`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Pairing {
    /// Index of the observation, `0..num_observations()`.
    pub observation: usize,
    /// Index of the map feature, `0..num_features()`.
    pub feature: usize,
}

/// The innovation of one pairing and its covariance (padded to 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// Dimension of the innovation (1 to 3).
    pub dim: usize,
    /// The innovation `h` (angular rows wrapped), entries `dim..3` zero.
    pub h: Vector3<f64>,
    /// Its covariance `S` (symmetric), the `dim x dim` block meaningful, the rest zero.
    pub s: Matrix3<f64>,
}

/// What an estimator exposes for data association. See the crate docs for the contract.
pub trait CompatibilityModel {
    /// Number of observed features in this scan.
    fn num_observations(&self) -> usize;

    /// Number of map features that may be paired.
    fn num_features(&self) -> usize;

    /// The innovation of pairing observation `observation` with map feature `feature`, or
    /// `None` when the two cannot pair at all (different kinds).
    ///
    /// `h` is the pairing constraint at the current estimate with its angular rows wrapped to
    /// `(-π, π]`; `s` is its covariance under the hypothesis that the pairing is right,
    /// `H_x P H_xᵀ + H_z R H_zᵀ`, symmetric positive definite. Associators call it at most
    /// once per pair and call; they check it (dimension 1 to 3, finite, symmetric) and answer
    /// [`AssociationError::Model`] when it is broken. A covariance that is not positive
    /// definite is not an error: the pairing is counted as incompatible.
    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation>;

    /// The cross covariance `E[h_a h_bᵀ]` of the innovations of two pairings of different
    /// observations (`a.dim x b.dim`, padded): `H_x,a P H_x,bᵀ`, the observation noises being
    /// independent. `a` and `b` may pair the same map feature. Only called for pairs whose
    /// [`innovation`](Self::innovation) is `Some`.
    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64>;

    /// An optional geometric gate, applied before the statistical one (for segments: the
    /// observed segment overlaps the map segment's extent, [`segslam_geometry::Segment::overlaps`]
    /// after [`segslam_geometry::Segment::in_frame`]). When it is closed the innovation is not
    /// computed. Defaults to always open.
    fn geometric_gate(&self, _observation: usize, _feature: usize) -> bool {
        true
    }

    /// The map feature that observation `observation` is known to be (ground truth in
    /// simulation), if known. Defaults to unknown.
    fn known_feature(&self, _observation: usize) -> Option<usize> {
        None
    }
}

/// The result of an association: one entry per observation.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Hypothesis {
    /// For observation `i`, `pairings[i]` is the map feature it pairs with, or `None` (new
    /// feature or spurious).
    pub pairings: Vec<Option<usize>>,
    /// Joint squared Mahalanobis distance `D² = Hᵀ C⁻¹ H` of the accepted pairings (0 when
    /// none, or when the associator does not compute it).
    pub joint_distance: f64,
    /// Search nodes explored (branch and bound), or pairs tested.
    pub nodes: u64,
}

impl Hypothesis {
    /// A hypothesis with no pairings for `n` observations.
    #[must_use]
    pub fn empty(n: usize) -> Self {
        Self { pairings: vec![None; n], joint_distance: 0.0, nodes: 0 }
    }

    /// Number of paired observations.
    #[must_use]
    pub fn num_paired(&self) -> usize {
        self.pairings.iter().filter(|p| p.is_some()).count()
    }

    /// The accepted pairings, in observation order.
    pub fn pairs(&self) -> impl Iterator<Item = Pairing> + '_ {
        self.pairings
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|feature| Pairing { observation: i, feature }))
    }

    /// The observations left unpaired.
    pub fn unpaired(&self) -> impl Iterator<Item = usize> + '_ {
        self.pairings.iter().enumerate().filter(|(_, p)| p.is_none()).map(|(i, _)| i)
    }
}

/// Errors of association.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AssociationError {
    /// A configuration value outside its valid range.
    #[error("association config: {what} = {value} is outside {range}")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range, in words.
        range: &'static str,
    },
    /// The model returned something that breaks the contract.
    #[error("compatibility model broke the contract: {0}")]
    Model(String),
    /// Input handed to this crate (a synthetic model's data, a list of pairings to test) that
    /// is inconsistent, with where and why.
    #[error("invalid association input: {0}")]
    Input(String),
    /// A search that refuses to run past a hard limit (the exhaustive reference search).
    #[error("{what} exceeded its limit of {limit} nodes")]
    TooLarge {
        /// Which search.
        what: &'static str,
        /// The limit.
        limit: u64,
    },
}

/// A data-association strategy. Object-safe, so that a run can hold `Box<dyn Associator>`.
pub trait Associator {
    /// A short name (`known`, `nn`, `jcbb`).
    fn name(&self) -> &'static str;

    /// Pairs the model's observations with its features.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract.
    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError>;

    /// Whether the associator refuses pairings by a statistical test (a gate), so that an
    /// observation it left unpaired may still be a re-observation of a mapped feature, with an
    /// innovation just beyond the gate. Estimators use it to decide whether a second look at
    /// a scan of which nothing paired makes sense. Defaults to `true`; known
    /// correspondences say `false` (what they leave unpaired is new).
    fn gates(&self) -> bool {
        true
    }
}

/// Known correspondences: each observation pairs with
/// [`CompatibilityModel::known_feature`], no test applied (simulation experiments).
#[derive(Debug, Clone, Copy, Default)]
pub struct KnownCorrespondences;

impl Associator for KnownCorrespondences {
    fn name(&self) -> &'static str {
        "known"
    }

    /// No test: what is unpaired is new.
    fn gates(&self) -> bool {
        false
    }

    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        let n = model.num_observations();
        let m = model.num_features();
        let mut hyp = Hypothesis::empty(n);
        for (i, slot) in hyp.pairings.iter_mut().enumerate() {
            if let Some(j) = model.known_feature(i) {
                if j >= m {
                    return Err(AssociationError::Model(format!(
                        "known feature {j} of observation {i} is out of range (0..{m})"
                    )));
                }
                *slot = Some(j);
            }
        }
        hyp.nodes = n as u64;
        Ok(hyp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Toy {
        known: Vec<Option<usize>>,
        m: usize,
    }

    impl CompatibilityModel for Toy {
        fn num_observations(&self) -> usize {
            self.known.len()
        }
        fn num_features(&self) -> usize {
            self.m
        }
        fn innovation(&self, _: usize, _: usize) -> Option<Innovation> {
            None
        }
        fn cross_covariance(&self, _: Pairing, _: Pairing) -> Matrix3<f64> {
            Matrix3::zeros()
        }
        fn known_feature(&self, i: usize) -> Option<usize> {
            self.known[i]
        }
    }

    #[test]
    fn known_correspondences_follow_the_model() {
        let toy = Toy { known: vec![Some(1), None, Some(0)], m: 2 };
        let h = KnownCorrespondences.associate(&toy).expect("valid");
        assert_eq!(h.pairings, vec![Some(1), None, Some(0)]);
        assert_eq!(h.num_paired(), 2);
        assert_eq!(h.unpaired().collect::<Vec<_>>(), vec![1]);
        let bad = Toy { known: vec![Some(5)], m: 2 };
        assert!(matches!(KnownCorrespondences.associate(&bad), Err(AssociationError::Model(_))));
    }
}
