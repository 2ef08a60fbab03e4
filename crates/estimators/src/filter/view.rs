//! The filter seen by an associator: a [`CompatibilityModel`] over the observations of one
//! scan and the map features.

use nalgebra::{Matrix3, Vector3};
use segslam_association::{CompatibilityModel, Hypothesis, Innovation, Pairing};
use segslam_geometry::{FeatureKind, Observation, Pose2, Segment, wrap_angle};

use super::{JacobianBlock, SpMapFilter};
use crate::measurement::MeasurementLinearization;
use crate::{EkfConfig, EstimatorError};

/// Width of the point distance gate in bounding standard deviations (see
/// [`View::geometric_gate`]).
const POINT_GATE_SIGMAS: f64 = 10.0;

/// Whether segment `seen` overlaps `map` within `segment_overlap_margin +
/// segment_overlap_sigmas · σ`, `σ` the largest standard deviation along `map` of an
/// endpoint of `seen` due to the uncertainty `cov` (additive) of the frame `origin` it was
/// seen from: the robot for a scan, the local map's base for a join; and, with
/// [`EkfConfig::one_sided_segments`], whether the two face the same way ([`faces_agree`]).
pub(crate) fn overlap_gate(
    config: &EkfConfig,
    map: &Segment,
    seen: &Segment,
    origin: &Pose2,
    cov: &Matrix3<f64>,
) -> bool {
    if !faces_agree(config, map, seen) {
        return false;
    }
    let mut margin = config.segment_overlap_margin;
    if config.segment_overlap_sigmas > 0.0 {
        let u = map.direction();
        let t = origin.translation();
        let var = seen
            .endpoints()
            .iter()
            .map(|q| {
                let lever = q - t;
                let j = Vector3::new(u.x, u.y, u.x * -lever.y + u.y * lever.x);
                (j.transpose() * cov * j)[(0, 0)]
            })
            .fold(0.0f64, f64::max);
        if var.is_finite() {
            margin += config.segment_overlap_sigmas * var.max(0.0).sqrt();
        }
    }
    map.overlaps(seen, margin)
}

/// Whether `map` and `seen` may be one wall face: always, but with
/// [`EkfConfig::one_sided_segments`], where their frames' headings must differ by at most π/2
/// (the extraction orients every segment with the sensor on its left).
pub(crate) fn faces_agree(config: &EkfConfig, map: &Segment, seen: &Segment) -> bool {
    !config.one_sided_segments
        || wrap_angle(map.frame().theta - seen.frame().theta).abs() <= std::f64::consts::FRAC_PI_2
}

/// Checks that a hypothesis fits `n` observations and `m` features.
pub(crate) fn check_hypothesis(hyp: &Hypothesis, n: usize, m: usize) -> Result<(), EstimatorError> {
    if hyp.pairings.len() != n {
        return Err(EstimatorError::BadHypothesis(format!(
            "{} entries for {n} observations",
            hyp.pairings.len()
        )));
    }
    if let Some(p) = hyp.pairs().find(|p| p.feature >= m) {
        return Err(EstimatorError::BadHypothesis(format!(
            "observation {} paired with feature {} of {m}",
            p.observation, p.feature
        )));
    }
    Ok(())
}

/// The filter seen by an associator: observations `0..n`, features `0..m` (the feature
/// elements, in order).
pub(super) struct View<'a> {
    pub(super) filter: &'a SpMapFilter,
    pub(super) observations: &'a [Observation],
    pub(super) features: &'a [usize],
    /// The robot's additive `(x, y, θ)` covariance in the base frame, for the gate's margin.
    pub(super) robot_cov: Matrix3<f64>,
    /// `(k² − 1) P_RR` for a view with the robot's covariance inflated by `k²`
    /// (`P_RR ← k² P_RR`, the cross terms kept; [`EkfConfig::unpaired_scan_inflation`]);
    /// `None` for the filter as it is.
    pub(super) robot_extra: Option<Matrix3<f64>>,
}

impl<'a> View<'a> {
    /// The filter as it is, seen with `observations` and `features`.
    pub(super) fn new(
        filter: &'a SpMapFilter,
        observations: &'a [Observation],
        features: &'a [usize],
    ) -> Self {
        Self {
            filter,
            observations,
            features,
            robot_cov: filter.robot_additive_covariance(),
            robot_extra: None,
        }
    }

    /// The same view with the robot's covariance inflated by `k²` (`k ≥ 1`): innovation
    /// covariances `S + (k² − 1) H_R P_RR H_Rᵀ`, cross covariances likewise, the geometric
    /// gate's margin from `k² Σ_R`. `P` stays positive definite (a positive semi-definite
    /// term is added to it).
    pub(super) fn inflated(self, k: f64) -> Self {
        let extra = self.filter.block(0, 3, 0, 3) * (k * k - 1.0);
        Self { robot_cov: self.robot_cov * (k * k), robot_extra: Some(extra), ..self }
    }

    /// `(k² − 1) H_a P_RR H_bᵀ`, the inflation's term (zero when not inflated).
    fn robot_term(&self, a: &[JacobianBlock; 2], b: &[JacobianBlock; 2]) -> Matrix3<f64> {
        self.robot_extra
            .map_or_else(Matrix3::zeros, |extra| a[0].jacobian * extra * b[0].jacobian.transpose())
    }

    fn lin(&self, i: usize, j: usize) -> Option<(usize, MeasurementLinearization)> {
        let e = *self.features.get(j)?;
        let obs = self.observations.get(i)?;
        self.filter.linearize(obs, e).ok().map(|l| (e, l))
    }
}

impl CompatibilityModel for View<'_> {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.features.len()
    }

    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let (e, l) = self.lin(observation, feature)?;
        let blocks = self.filter.pairing_blocks(&l, e);
        Some(Innovation {
            dim: l.dim,
            h: l.h,
            s: self.filter.innovation_covariance(&blocks, &l.noise)
                + self.robot_term(&blocks, &blocks),
        })
    }

    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        match (self.lin(a.observation, a.feature), self.lin(b.observation, b.feature)) {
            (Some((ea, la)), Some((eb, lb))) => {
                let (ba, bb) =
                    (self.filter.pairing_blocks(&la, ea), self.filter.pairing_blocks(&lb, eb));
                self.filter.cross_covariance(&ba, &bb) + self.robot_term(&ba, &bb)
            }
            _ => Matrix3::zeros(),
        }
    }

    /// Segments: the observed segment, placed in the map by the robot's estimate, overlaps
    /// the map segment's extent within `segment_overlap_margin + segment_overlap_sigmas · σ`,
    /// `σ` the standard deviation along the map segment of the observed segment's farther
    /// endpoint due to the robot's uncertainty (`J Σ_R Jᵀ`, `J = [uᵀ, u·(q − t_R)^⊥]`).
    ///
    /// Points: a conservative distance gate, so that a large map costs little to gate: the
    /// observed point placed by the robot's estimate is within `POINT_GATE_SIGMAS` of the map
    /// point, `σ = √tr Σ_R,xy + r √Σ_R,θθ + √tr P_F + √tr R` (`r` the observed range) bounding
    /// the standard deviation of their distance in every direction, whatever the
    /// correlations. A pairing it closes has a squared Mahalanobis distance above
    /// `POINT_GATE_SIGMAS²` (100), beyond any chi-square gate in use.
    /// Other kinds: always open.
    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        let (Some(obs), Some(&e)) =
            (self.observations.get(observation), self.features.get(feature))
        else {
            return false;
        };
        let el = &self.filter.elements[e];
        if obs.kind == FeatureKind::Point
            && matches!(el.kind, FeatureKind::Point | FeatureKind::OrientedPoint)
        {
            let z = obs.robot_from_feature.translation();
            let seen = self.filter.robot.transform_point(&z);
            let d = (seen - el.estimate.translation()).norm();
            let c = &self.robot_cov;
            let o = el.offset;
            let sigma = (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt()
                + z.norm() * c[(2, 2)].max(0.0).sqrt()
                + (self.filter.get(o, o) + self.filter.get(o + 1, o + 1)).max(0.0).sqrt()
                + (obs.cov[(0, 0)] + obs.cov[(1, 1)]).max(0.0).sqrt();
            // NaN (a broken covariance) leaves the gate open: the statistical test decides.
            let far = d > POINT_GATE_SIGMAS * sigma;
            return !far;
        }
        let (Some(seen), Some((a, b))) = (obs.segment_geometry(), el.extent) else {
            return true;
        };
        let Ok(map) = Segment::new(el.estimate, a, b) else {
            return true;
        };
        let robot = &self.filter.robot;
        overlap_gate(&self.filter.config, &map, &seen.in_frame(robot), robot, &self.robot_cov)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let label = self.observations.get(observation)?.id?;
        self.features.iter().position(|&e| self.filter.elements[e].label == Some(label))
    }
}
