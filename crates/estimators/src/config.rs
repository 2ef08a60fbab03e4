//! Configuration of the SPMap EKFs and of shape constraints.

use serde::{Deserialize, Serialize};

use crate::{EstimatorError, MeasurementForm};

/// Configuration of [`GlobalEkf`](crate::GlobalEkf), [`LocalEkf`](crate::LocalEkf) and the
/// EKF core of [`ShapeEkf`](crate::ShapeEkf).
///
/// Serialised with every field optional (missing fields take the [`robust`](Self::robust)
/// values, the [`Default`]) and unknown fields refused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EkfConfig {
    /// How the state's errors are parameterised: SPMap perturbations (each element's error in
    /// its own frame, the default) or the paper's additive world-frame errors of Section 2
    /// (oriented points and points only).
    pub state_form: StateForm,
    /// The measurement equation (the paper's implicit pairing constraint by default).
    pub measurement: MeasurementForm,
    /// The reset of an error-state filter (perturbation form only): after a correction
    /// `x̂⁺ = x̂ ⊕ p̂`, the error is re-expressed in the corrected frame, `p⁺ = ⊖p̂ ⊕ p`, so
    /// that each element's (and the robot's) covariance rows and columns turn by its heading
    /// correction, `G = J2⊕{⊖p̂, 0}` (`O(N²)` per update). SPMap, and the paper, leave it out
    /// (`false`, the default); `docs/experiments.md` measures what it changes in Section 2.
    pub reset: bool,
    /// Margin (m) of the geometric gate that an associator may apply to segments: an
    /// observed segment can pair with a map segment only if their extents overlap within
    /// this margin ([`segslam_association::CompatibilityModel::geometric_gate`]).
    pub segment_overlap_margin: f64,
    /// Widening of that margin with the robot's uncertainty, in standard deviations: the
    /// margin used is `segment_overlap_margin + segment_overlap_sigmas · σ`, where `σ` is the
    /// standard deviation, along the map segment, of the observed segment's farther endpoint
    /// placed in the map by the uncertain robot (position and heading). A robot that has
    /// drifted metres along a corridor still finds the short walls it mapped there. 0 keeps
    /// the fixed margin.
    pub segment_overlap_sigmas: f64,
    /// Re-centring of map segments (m): when the middle of a segment's extent is farther than
    /// this from its frame's origin (the extent grew to one side), the frame slides to the
    /// middle, with the exact change of its perturbation (`FeatureKind::Segment.self_binding`,
    /// `[[1, t], [0, 1]]`, applied to its covariance rows and columns). Linearisations and
    /// the shape constraints' colinearity then look at the segment where it is. `None`: never.
    /// A change of frame, not of the model: to first order the estimate is the same.
    /// Written `"none"` in a configuration file (TOML has no null).
    #[serde(with = "none_or_number")]
    pub recenter_distance: Option<f64>,
    /// Unpaired observed segments shorter than this (m) are not added to the map (they are
    /// reported in [`UpdateReport::ignored`](crate::UpdateReport::ignored)); they still pair
    /// with map segments. 0 adds every segment, as the paper does.
    pub min_new_segment_length: f64,
    /// Guard against duplicate features: an unpaired observation is added only if it is
    /// incompatible with every map feature at this confidence (geometric gate, then
    /// `hᵀ S⁻¹ h < χ²(dim, α)` after the update), otherwise it is ignored (reported in
    /// [`UpdateReport::ignored`](crate::UpdateReport::ignored)). An associator at `α = 0.95`
    /// rejects 5 % of correct pairings, and one-to-one association leaves the second piece
    /// of a wall seen in two pieces unpaired: without the guard each becomes a second copy
    /// of a mapped wall. `None` (`"none"` in a configuration file): every unpaired
    /// observation is added (the paper, Eq. 13).
    #[serde(with = "none_or_number")]
    pub new_feature_confidence: Option<f64>,
    /// The duplicate guard also on a scan of which the associator paired nothing (most
    /// often a robot 2-3 σ off, every innovation just above the associator's gate): each
    /// observation compatible at `new_feature_confidence` with exactly one map feature is
    /// paired with it if they are jointly compatible at that confidence (a recovery), and
    /// otherwise what is compatible is ignored, not mapped a second time. `false`: such a
    /// scan's observations are all added (the rule before; `true` by default). No effect
    /// without the guard (the paper's rule). Measured in `docs/results.md` ("Local map joining"):
    /// better on the simulated worlds for every estimator; on scans 8x sparser `ekf-shape`
    /// keeps its heading less well with it (`tests/end_to_end.rs`), since its constraints
    /// to the old walls gave the copies' heading information back.
    pub guard_unpaired_scans: bool,
    /// A second recovery of a scan of which nothing paired, under
    /// [`guard_unpaired_scans`](Self::guard_unpaired_scans), when the first found none: the
    /// associator runs again with the robot's covariance inflated by this factor squared
    /// (`P_RR ← k² P_RR`, cross terms kept: a robot `k` times as uncertain as it believes),
    /// and its pairings are taken if there are at least two (the correction then uses the
    /// filter's own covariance). Most scans of which nothing pairs come after one large
    /// odometry error, the robot 3-5 σ off; without this their walls are mapped again and
    /// the error is locked in. 1: off (the paper's EKF, and [`robust`](Self::robust): in the
    /// global `ekf` on `floor-24` it raised the NEES mean from 24.6 to 239, and it changed
    /// the loop worlds little, `docs/results.md`, "Local map joining"). Map joining's local
    /// maps take [`LocalMapsConfig::unpaired_scan_inflation`](crate::LocalMapsConfig::unpaired_scan_inflation)
    /// (3) instead. Filters that see scans through the SPMap core's view take it; robocentric
    /// filters hold no robot covariance at their base, so it does nothing there, and the tree
    /// of transformations does not use it.
    pub unpaired_scan_inflation: f64,
    /// The association of a local map's features with the global ones at a join (map
    /// joining, [`SpMapFilter::associate_elements`](crate::SpMapFilter::associate_elements))
    /// sees the local map's base, the global robot where the local map started, this many
    /// times as uncertain as it is (`P_BB ← k² P_BB` for the association only; the fusion
    /// uses the filter's own covariance). The global filter is overconfident (the Monte
    /// Carlo ANEES of `docs/results.md`), and at 95 % most true pairings of a join that
    /// misses a loop are individually incompatible. 1: off (the paper); 2 in
    /// [`robust`](Self::robust): on the simulated worlds every loop then closes with map
    /// joining; 2 as well in the `real` preset with the front end's increments, 1 in the
    /// `real-wheels` one (both chosen on intel and mit-csail). Only map joining joins; other
    /// estimators ignore it.
    pub join_base_inflation: f64,
    /// Model noise of segments, `[σ_y (m), σ_θ (rad)]`, added to every observed segment's
    /// covariance (`R ← R + diag(σ_y², σ_θ²)`): a map segment is a straight line and a real
    /// wall is not quite, so an observation of part of it disagrees with the map by more than
    /// its fit error (which the extraction propagates from the beam noise alone, 2 mm and a
    /// few hundredths of a degree for a long wall). `[0, 0]` in simulation, where walls are
    /// exact lines. On the first 1500 scans of intel, JCBB at 99.9 %, `[0.02, 0.5°]` maps
    /// 176 segments where `[0, 0]` maps 757 (`docs/architecture.md`, estimators).
    pub segment_model_noise: [f64; 2],
    /// Where the Jacobians are evaluated: at the newest estimates (the standard EKF, the
    /// default), at first estimates (FEJ-EKF) or projected to keep the unobservable
    /// directions (OC-EKF); see [`Linearization`](crate::Linearization). The two fixes need
    /// the world as the base ([`BasePolicy::World`](crate::BasePolicy::World)) and no
    /// [`reset`](Self::reset).
    pub linearization: crate::Linearization,
    /// With the standard linearisation, the Jacobians of the implicit constraint between an
    /// observed and a mapped segment taken with the observation moved onto the map line
    /// (`h = 0`, at its along-line offset), the innovation still from the observation as it
    /// is. The constraint `h = (y_EF, θ_EF)` annihilates the directions a segment cannot
    /// observe (along itself, and the world's translation and rotation) only at `h = 0`: at
    /// the observation, every innovation leaks a little information into them, and over
    /// thousands of scans of the same walls the filter becomes sure of the robot's position
    /// along a corridor that no wall observes (`docs/results.md`, "The segment constraint
    /// linearised on the map line"). `true` in [`robust`](Self::robust) and so in every
    /// preset of the pipeline; `false` in [`paper`](Self::paper), the paper's EKF (and
    /// Section 2's reproduction): at the observation. First-estimates Jacobians always take
    /// the anchored line ([`Linearization::FirstEstimates`](crate::Linearization)); the
    /// OC-EKF projects instead and ignores this.
    pub segment_jacobians_on_line: bool,
    /// After each correction, a paired segment whose extent grew is merged with another
    /// segment of the map that it now overlaps (within
    /// [`segment_overlap_margin`](Self::segment_overlap_margin)) and whose pairing
    /// constraint with it is compatible at the duplicate guard's confidence
    /// ([`new_feature_confidence`](Self::new_feature_confidence), which it needs): the two
    /// are one wall, mapped twice (a copy made from a scan that failed the gates, or two
    /// pieces of a wall broken by occlusion), and are fused as map joining fuses a local
    /// map's wall with the global one ([`SpMapFilter::fuse`](crate::SpMapFilter::fuse), the
    /// newer marginalised into the older). Without it, an observation overlapping both
    /// pairs with either, and a copy made from an inconsistent scan pulls the robot
    /// (`docs/results.md`, "The presets now", the run looked at). `false` in every preset
    /// for now; standard linearisation only.
    #[serde(default)]
    pub merge_duplicates: bool,
    /// A wall is seen from one side: a segment pairs only with a segment that faces the same
    /// way. A laser sees a wall's face from the free space in front of it, and the two faces
    /// of one wall are two lines the wall's thickness apart (1.3 m for some of Belgioioso
    /// Castle's); pairing an observation of one face with the map's other face pulls the
    /// robot by that thickness. The extraction (`segslam-extraction`) orients every segment
    /// with the sensor on its left, so two segments of one face have frames whose headings differ by less than π/2 and two faces
    /// by about π. With it, the segments' geometric gate (of scans, of joins and of the
    /// tree) and the merge of duplicates refuse a pair facing opposite ways; without it,
    /// segments pair modulo π, as zero-thickness walls do (the simulator's).
    #[serde(default)]
    pub one_sided_segments: bool,
}

impl EkfConfig {
    /// The paper's EKF (Section 2.1): implicit measurement equation, every unpaired
    /// observation added. The paper does not say how it gates segments geometrically; ours:
    /// overlap within 0.5 m plus 3 σ of the robot's uncertainty along the segment, and
    /// segments re-centred when their middle is more than 1 m from their frame's origin.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            state_form: StateForm::Perturbation,
            measurement: MeasurementForm::Implicit,
            reset: false,
            segment_overlap_margin: 0.5,
            segment_overlap_sigmas: 3.0,
            recenter_distance: Some(1.0),
            min_new_segment_length: 0.0,
            new_feature_confidence: None,
            guard_unpaired_scans: true,
            unpaired_scan_inflation: 1.0,
            join_base_inflation: 1.0,
            segment_model_noise: [0.0, 0.0],
            linearization: crate::Linearization::Standard,
            segment_jacobians_on_line: false,
            merge_duplicates: false,
            one_sided_segments: false,
        }
    }

    /// [`paper`](Self::paper) with the duplicate guard at `α = 0.999`
    /// ([`new_feature_confidence`](Self::new_feature_confidence)): on simulated runs of the
    /// built-in worlds with JCBB at 95 %, the paper's rule maps each wall about three times
    /// (`tests/end_to_end.rs`); and a join's association with the local map's base inflated
    /// 2² ([`join_base_inflation`](Self::join_base_inflation)); the segment constraint's
    /// Jacobians on the map line ([`segment_jacobians_on_line`](Self::segment_jacobians_on_line):
    /// with known ids, the tree's Monte Carlo ANEES on `two-loops` 5.3 -> 2.8, the standard
    /// EKF's 16.7 -> 7.2, `docs/results.md`). What
    /// [`EstimatorConfig::from_name`](crate::EstimatorConfig::from_name) builds.
    #[must_use]
    pub fn robust() -> Self {
        Self {
            new_feature_confidence: Some(0.999),
            join_base_inflation: 2.0,
            segment_jacobians_on_line: true,
            ..Self::paper()
        }
    }

    /// The same with the explicit measurement equation `z = ⊖x_R ⊕ x_F`.
    #[must_use]
    pub fn explicit() -> Self {
        Self { measurement: MeasurementForm::Explicit, ..Self::paper() }
    }

    /// [`paper`](Self::paper) on the paper's additive world-frame state
    /// ([`StateForm::Additive`]): the filter of Section 2's equations as printed.
    #[must_use]
    pub fn additive() -> Self {
        Self { state_form: StateForm::Additive, ..Self::paper() }
    }

    /// The same configuration with the Jacobians evaluated as `linearization` says.
    #[must_use]
    pub fn with_linearization(self, linearization: crate::Linearization) -> Self {
        Self { linearization, ..self }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        if self.reset && self.linearization.keeps_anchors() {
            return Err(EstimatorError::Config {
                what: "reset",
                value: "true".into(),
                why: "the reset turns every element's covariance after a correction, which \
                      moves the nullspace that first-estimates and observability-constrained \
                      Jacobians keep: use one or the other",
            });
        }
        if self.merge_duplicates && self.linearization.keeps_anchors() {
            return Err(EstimatorError::Config {
                what: "merge_duplicates",
                value: "true".into(),
                why: "the fusion does not carry the anchors that first-estimates and \
                      observability-constrained Jacobians keep",
            });
        }
        if self.merge_duplicates && self.new_feature_confidence.is_none() {
            return Err(EstimatorError::Config {
                what: "merge_duplicates",
                value: "true".into(),
                why: "it merges at the duplicate guard's confidence: set new_feature_confidence",
            });
        }
        non_negative("segment_overlap_margin", self.segment_overlap_margin)?;
        non_negative("segment_overlap_sigmas", self.segment_overlap_sigmas)?;
        non_negative("min_new_segment_length", self.min_new_segment_length)?;
        for (what, k) in [
            ("unpaired_scan_inflation", self.unpaired_scan_inflation),
            ("join_base_inflation", self.join_base_inflation),
        ] {
            if !(k.is_finite() && k >= 1.0) {
                return Err(EstimatorError::Config {
                    what,
                    value: k.to_string(),
                    why: "must be finite and at least 1 (1: off)",
                });
            }
        }
        non_negative("segment_model_noise[0]", self.segment_model_noise[0])?;
        non_negative("segment_model_noise[1]", self.segment_model_noise[1])?;
        if let Some(c) = self.new_feature_confidence
            && !(c > 0.0 && c < 1.0)
        {
            return Err(EstimatorError::Config {
                what: "new_feature_confidence",
                value: c.to_string(),
                why: "must be in (0, 1), or absent to add every unpaired observation",
            });
        }
        if let Some(d) = self.recenter_distance
            && !(d.is_finite() && d > 0.0)
        {
            return Err(EstimatorError::Config {
                what: "recenter_distance",
                value: d.to_string(),
                why: "must be finite and positive (m), or absent to never re-centre",
            });
        }
        Ok(())
    }
}

impl Default for EkfConfig {
    /// [`robust`](Self::robust): what a missing field in a configuration file takes, and what
    /// [`EstimatorConfig::from_name`](crate::EstimatorConfig::from_name) builds.
    fn default() -> Self {
        Self::robust()
    }
}

/// `Option<f64>` written as a number or the word `"none"` (TOML has no null; JSON's `null`
/// is read as `None` too).
mod none_or_number {
    use serde::de::{self, Visitor};
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => s.serialize_f64(*x),
            None => s.serialize_str("none"),
        }
    }

    struct NoneOrNumber;

    impl<'de> Visitor<'de> for NoneOrNumber {
        type Value = Option<f64>;

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a number or \"none\"")
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
            Ok(Some(v))
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
            Ok(Some(v as f64))
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
            Ok(Some(v as f64))
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
            if v == "none" {
                Ok(None)
            } else {
                Err(E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }

        fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_any(self)
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        d.deserialize_any(NoneOrNumber)
    }
}

/// How an EKF parameterises the errors of its state (the covariance is theirs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateForm {
    /// SPMap perturbations (Castellanos & Tardós): each element's true location is
    /// `x = x̂ ⊕ Bᵀ p`, its error `p` in its own frame, holding only the degrees of freedom its
    /// symmetries leave; corrections are applied by composition. Every feature kind,
    /// segments included.
    #[default]
    Perturbation,
    /// The paper's Section 2 as printed (Eqs. 2-14): the state is the stacked world-frame
    /// locations `x = [x_R, x_F2, ...]` with additive errors `x = x̂ + e` (angles wrapped),
    /// predicted with `F_x = J1⊕{x̂_R, û}`, `F_u = J2⊕{x̂_R, û}`, corrected by
    /// `x̂ ← x̂ − W ĥ`, augmented with `G_x = J1⊕{x̂_R, ẑ}`, `G_z = J2⊕{x̂_R, ẑ}`. Oriented
    /// points (3 dof) and points (`x`, `y`); a segment cannot be an additive state element
    /// (its symmetry along the line has no additive parameterisation), so segment
    /// observations are refused.
    Additive,
}

fn non_negative(what: &'static str, value: f64) -> Result<(), EstimatorError> {
    if value.is_finite() && value >= 0.0 {
        return Ok(());
    }
    Err(EstimatorError::Config {
        what,
        value: value.to_string(),
        why: "must be finite and non-negative",
    })
}

/// The geometric relations that shape constraints impose between two segments F1 and F2,
/// on their relative location `x_F1F2 = ⊖x_WF1 ⊕ x_WF2 = (x, y, θ)` (paper Section 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeRelation {
    /// `θ = 0 (mod π)`: one row.
    Parallel,
    /// `θ = ±π/2`: one row.
    Orthogonal,
    /// `y = 0` and `θ = 0 (mod π)`: F2's origin on F1's line, same direction; two rows.
    Colinear,
}

impl ShapeRelation {
    /// Every relation, in the order of the paper's text.
    pub const ALL: [ShapeRelation; 3] = [Self::Parallel, Self::Orthogonal, Self::Colinear];

    /// Number of constrained rows.
    #[must_use]
    pub const fn dim(self) -> usize {
        match self {
            Self::Parallel | Self::Orthogonal => 1,
            Self::Colinear => 2,
        }
    }
}

/// How the one relation applied to a new segment is chosen among those that pass the
/// chi-square test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RelationChoice {
    /// The most constraining relation first (colinear, then parallel or orthogonal), and
    /// among those the minimum Mahalanobis distance. Needed because the 2-dof distance of
    /// colinearity is never below the 1-dof distance of parallelism with the same segment
    /// (a marginal's distance never exceeds the joint's), so a plain minimum would almost
    /// never choose colinearity.
    #[default]
    StrongestFirst,
    /// The minimum Mahalanobis distance `hᵀ S⁻¹ h` over every relation, whatever its
    /// dimension: the paper's words taken literally.
    MinimumDistance,
}

/// Configuration of the shape constraints of [`ShapeEkf`](crate::ShapeEkf) (paper
/// Section 3.1, Fig. 9).
///
/// Serialised with every field optional (missing fields take the [`paper`](Self::paper)
/// values) and unknown fields refused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShapeConfig {
    /// Map segments shorter than this (m) are not related to ("to avoid incorrect
    /// pairings", 2 m in the paper).
    pub min_length: f64,
    /// New segments shorter than this (m) are not constrained (0 in the paper).
    pub min_new_length: f64,
    /// Confidence of the chi-square test a relation must pass (`hᵀ S⁻¹ h < χ²(dim, α)`).
    pub confidence: f64,
    /// Look for parallel segments.
    pub parallel: bool,
    /// Look for orthogonal segments.
    pub orthogonal: bool,
    /// Look for colinear segments.
    pub colinear: bool,
    /// Which passing relation is applied.
    pub choice: RelationChoice,
    /// Whether a new segment may be related to another segment added in the same update.
    /// Off by default: two segments of one scan share the robot's error, so a relation
    /// between them tells nothing about the robot's heading, which is what the constraints
    /// are for; the paper's pseudocode (Fig. 9) searches the whole map.
    pub relate_new_to_new: bool,
    /// Rank tolerance of the perfect (`R = 0`) update: a constraint row whose variance,
    /// conditioned on the rows kept before it and relative to its variance if the two
    /// segments were independent, is below this, is already enforced and is dropped
    /// (pivoted Cholesky with a threshold, never an inverse of `S`).
    pub rank_tolerance: f64,
}

impl ShapeConfig {
    /// Section 3.1: parallelism, orthogonality and colinearity with map segments of at
    /// least 2 m, the minimum-distance relation that passes a 95 % chi-square test (the
    /// paper gives no confidence; 95 % is the association's), colinearity preferred
    /// ([`RelationChoice::StrongestFirst`]).
    #[must_use]
    pub fn paper() -> Self {
        Self {
            min_length: 2.0,
            min_new_length: 0.0,
            confidence: 0.95,
            parallel: true,
            orthogonal: true,
            colinear: true,
            choice: RelationChoice::StrongestFirst,
            relate_new_to_new: false,
            rank_tolerance: 1e-9,
        }
    }

    /// The paper's experiments (Table 1, Figs. 13-14, 19: "using only parallelism as shape
    /// constraint"): [`paper`](Self::paper) with parallelism alone.
    #[must_use]
    pub fn parallel_only() -> Self {
        Self { orthogonal: false, colinear: false, ..Self::paper() }
    }

    /// The relations this configuration looks for.
    #[must_use]
    pub fn relations(&self) -> Vec<ShapeRelation> {
        ShapeRelation::ALL
            .into_iter()
            .filter(|r| match r {
                ShapeRelation::Parallel => self.parallel,
                ShapeRelation::Orthogonal => self.orthogonal,
                ShapeRelation::Colinear => self.colinear,
            })
            .collect()
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        non_negative("shape.min_length", self.min_length)?;
        non_negative("shape.min_new_length", self.min_new_length)?;
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(EstimatorError::Config {
                what: "shape.confidence",
                value: self.confidence.to_string(),
                why: "must be in (0, 1)",
            });
        }
        if !(self.rank_tolerance > 0.0 && self.rank_tolerance < 1.0) {
            return Err(EstimatorError::Config {
                what: "shape.rank_tolerance",
                value: self.rank_tolerance.to_string(),
                why: "must be in (0, 1)",
            });
        }
        Ok(())
    }
}

impl Default for ShapeConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// Configuration of [`ShapeEkf`](crate::ShapeEkf): its EKF core and its shape constraints.
/// The [`Default`] is [`robust`](Self::robust).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShapeEkfConfig {
    /// The EKF core.
    pub ekf: EkfConfig,
    /// The shape constraints.
    pub shape: ShapeConfig,
}

impl ShapeEkfConfig {
    /// [`EkfConfig::paper`] with [`ShapeConfig::paper`].
    #[must_use]
    pub fn paper() -> Self {
        Self { ekf: EkfConfig::paper(), shape: ShapeConfig::paper() }
    }

    /// [`EkfConfig::robust`] with [`ShapeConfig::paper`].
    #[must_use]
    pub fn robust() -> Self {
        Self { ekf: EkfConfig::robust(), shape: ShapeConfig::paper() }
    }

    /// Checks both parts.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        self.ekf.validate()?;
        if self.ekf.merge_duplicates {
            // Measured: on `two-loops` and `triangle` the Monte Carlo ANEES went to 702 and
            // 501 with it (`docs/results.md`, merging duplicates).
            return Err(EstimatorError::Config {
                what: "merge_duplicates",
                value: "true".into(),
                why: "a merged wall's perfect shape relations are not carried into the wall \
                      it becomes: not with shape constraints",
            });
        }
        self.shape.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Merging duplicates is refused where it cannot work, with the field named.
    #[test]
    fn merging_duplicates_is_refused_where_it_cannot_work() {
        let merge = EkfConfig { merge_duplicates: true, ..EkfConfig::robust() };
        assert!(merge.validate().is_ok());
        let refused = [
            merge.with_linearization(crate::Linearization::FirstEstimates).validate(),
            merge.with_linearization(crate::Linearization::ObservabilityConstrained).validate(),
            EkfConfig { new_feature_confidence: None, ..merge }.validate(),
            ShapeEkfConfig { ekf: merge, ..ShapeEkfConfig::robust() }.validate(),
            crate::LocalMapsConfig { ekf: merge, ..crate::LocalMapsConfig::parallel() }.validate(),
        ];
        assert!(
            crate::LocalMapsConfig { ekf: merge, ..crate::LocalMapsConfig::robust() }
                .validate()
                .is_ok()
        );
        assert!(crate::TreeConfig { ekf: merge, ..crate::TreeConfig::robust() }.validate().is_ok());
        for r in refused {
            assert!(
                matches!(r, Err(EstimatorError::Config { what: "merge_duplicates", .. })),
                "{r:?}"
            );
        }
    }
}
