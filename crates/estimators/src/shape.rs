//! Shape constraints (paper Section 3.1, Fig. 9): after new segments are added, each is
//! related by nearest neighbour to a map segment (parallel, orthogonal or colinear), and the
//! chosen relations are applied as perfect measurements (`R = 0`).
//!
//! ## The constraint
//!
//! For two segments F1 (the map segment) and F2 (the new one), the relative location is
//! `x_F1F2 = ⊖x_WF1 ⊕ x_WF2`. With the perturbations written in,
//! `x_F1F2 = ⊖(x̂_WF1 ⊕ d_1) ⊕ x̂_WF2 ⊕ d_2`, which is the pairing constraint of
//! [`segslam_geometry::pairing_constraint`] with F1 in the role of the observation, seen from
//! a "robot" at `x̂_WF1` with an identity sensor: `∂x_F1F2/∂d_2 = J2⊕{x̂_F1F2, 0}`,
//! `∂x_F1F2/∂d_1 = −J1⊕{0, x̂_F1F2}`, each bound by the segment's `B = [[0,1,0],[0,0,1]]`.
//! Segments face either way, so F1's frame is turned by π when `|θ_F1F2| > π/2` (the flip of
//! the pairing constraint), which leaves `θ ∈ [−π/2, π/2]`:
//!
//! | relation | `h` | rows |
//! |---|---|---|
//! | parallel | `θ` (`0 mod π`) | the `θ` row |
//! | orthogonal | `θ ∓ π/2`, the nearer of `±π/2` | the `θ` row |
//! | colinear | `(y, θ)`: F2's origin on F1's line, same direction | both |
//!
//! The angular row is linear in the perturbations (`θ_F1F2 = θ̂_2 − θ̂_1 + dθ_2 − dθ_1`); only
//! colinearity's `y` row is not. [`relation_constraint`] returns `h` and both Jacobians; the
//! unit tests check them against central finite differences, both flips, both signs.
//!
//! ## The perfect update (`filter::perfect`, shared with map joining)
//!
//! With no measurement noise, `S = H P Hᵀ` is singular when a relation is already enforced
//! (by an earlier constraint, or by two chosen relations that imply each other). The update
//! never inverts `S`: every row is normalised by its variance *if the two segments were
//! independent* (`Σ_b H_b P_bb H_bᵀ`), and a Cholesky factor of the normalised `S̃` is grown
//! row by row; a row whose conditional variance given the rows kept before it is below
//! [`ShapeConfig::rank_tolerance`] is dropped (rank-revealing, in the order the constraints
//! were chosen), and what it left of `h` is reported. With `S̃_K = L Lᵀ` over the kept rows,
//! `G = P H_Kᵀ D_K L⁻ᵀ`, `y = L⁻¹ D_K h_K`, `p̂ = −G y` and `P ← P − G Gᵀ`, mirrored to exact
//! symmetry afterwards.

use nalgebra::{Matrix3, Vector3};
use segslam_geometry::{FeatureKind, Pose2, chi2_quantile, pairing_constraint, wrap_angle};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

use crate::filter::observability::project_blocks;
use crate::filter::{JacobianBlock, MeasurementBatch, SpMapFilter};
use crate::{EstimatorError, FeatureId, RelationChoice, ShapeConfig, ShapeRelation};

/// A relation between two segments linearised in their perturbations `p_1 = (dy_1, dθ_1)` and
/// `p_2 = (dy_2, dθ_2)`: `h(p) ≈ h + H_1 p_1 + H_2 p_2`, zero when the relation holds.
///
/// Matrices are padded: rows `0..dim`, columns `0..2` meaningful.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelationLinearization {
    /// The relation.
    pub relation: ShapeRelation,
    /// Rows of `h` (1 or 2).
    pub dim: usize,
    /// `h` at the current estimates (angles wrapped).
    pub h: Vector3<f64>,
    /// `H_1 = ∂h/∂p_1` (`dim x 2`).
    pub wrt_first: Matrix3<f64>,
    /// `H_2 = ∂h/∂p_2` (`dim x 2`).
    pub wrt_second: Matrix3<f64>,
    /// `x̂_F1F2` (in F1's frame turned by π when `flipped`).
    pub second_in_first: Pose2,
    /// Whether F1's frame was turned by π to face F2's way.
    pub flipped: bool,
}

/// Linearises `relation` between segment F1 at `world_from_first` and segment F2 at
/// `world_from_second` (see the module docs).
///
/// # Errors
/// Never for finite poses; [`EstimatorError::Geometry`] would come from the geometry crate.
pub fn relation_constraint(
    world_from_first: &Pose2,
    world_from_second: &Pose2,
    relation: ShapeRelation,
) -> Result<RelationLinearization, EstimatorError> {
    let seg = FeatureKind::Segment;
    let l = pairing_constraint(world_from_first, &Pose2::IDENTITY, seg, world_from_second, seg)?;
    // Rows of the pairing constraint: 0 = y, 1 = θ; columns: (dy, dθ).
    let (h1, h2) = (l.wrt_observation, l.wrt_feature);
    let mut h = Vector3::zeros();
    let mut wrt_first = Matrix3::zeros();
    let mut wrt_second = Matrix3::zeros();
    let theta = l.h[1];
    let dim = relation.dim();
    match relation {
        ShapeRelation::Colinear => {
            h[0] = l.h[0];
            h[1] = theta;
            for r in 0..2 {
                wrt_first.set_row(r, &h1.row(r));
                wrt_second.set_row(r, &h2.row(r));
            }
        }
        ShapeRelation::Parallel | ShapeRelation::Orthogonal => {
            h[0] = match relation {
                ShapeRelation::Parallel => theta,
                _ => wrap_angle(theta - FRAC_PI_2.copysign(theta)),
            };
            wrt_first.set_row(0, &h1.row(1));
            wrt_second.set_row(0, &h2.row(1));
        }
    }
    Ok(RelationLinearization {
        relation,
        dim,
        h,
        wrt_first,
        wrt_second,
        second_in_first: l.feature_in_observation,
        flipped: l.flipped,
    })
}

/// What happened to one relation chosen for a new segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShapeConstraint {
    /// The new segment (F2).
    pub feature: FeatureId,
    /// The map segment it was related to (F1).
    pub reference: FeatureId,
    /// The relation.
    pub relation: ShapeRelation,
    /// Its squared Mahalanobis distance `hᵀ S⁻¹ h` when chosen (over its non-degenerate
    /// rows).
    pub distance: f64,
    /// Rows of the relation applied by the perfect update; fewer than
    /// [`ShapeRelation::dim`] when some were already enforced (0: skipped entirely).
    pub rows_applied: usize,
    /// The largest `|h|` (m or rad) left in the rows that were dropped as already enforced
    /// (0 when none was): rounding and linearisation, which the filter can no longer correct.
    pub residual: f64,
}

/// A shape configuration with its chi-square thresholds, computed once: what
/// [`SpMapFilter::constrain`] takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeGates {
    config: ShapeConfig,
    /// `χ²(1, α)` and `χ²(2, α)`.
    thresholds: [f64; 2],
}

impl ShapeGates {
    /// The gates of `config`, validated.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn new(config: ShapeConfig) -> Result<Self, EstimatorError> {
        config.validate()?;
        let q = |dof: f64| {
            chi2_quantile(dof, config.confidence).map_err(|_| EstimatorError::Config {
                what: "shape.confidence",
                value: config.confidence.to_string(),
                why: "must be in (0, 1)",
            })
        };
        Ok(Self { config, thresholds: [q(1.0)?, q(2.0)?] })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ShapeConfig {
        &self.config
    }

    fn threshold(&self, dof: usize) -> f64 {
        self.thresholds[dof.clamp(1, 2) - 1]
    }
}

/// One constraint ready for the perfect update: `h` and the `H` blocks of two elements.
#[derive(Debug, Clone, Copy)]
struct Rows {
    dim: usize,
    h: Vector3<f64>,
    /// The `H` blocks (`dim x 2`) of F1 and F2.
    blocks: [JacobianBlock; 2],
}

/// A candidate relation for one new segment.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    reference: usize,
    relation: ShapeRelation,
    distance: f64,
    rows: Rows,
}

impl SpMapFilter {
    /// Linearises `relation` between elements `first` (F1) and `second` (F2).
    fn relation_rows(
        &self,
        first: usize,
        second: usize,
        relation: ShapeRelation,
    ) -> Result<Rows, EstimatorError> {
        let l = relation_constraint(
            &self.elements()[first].estimate,
            &self.elements()[second].estimate,
            relation,
        )?;
        let block = |e: usize, jacobian: Matrix3<f64>| JacobianBlock {
            offset: self.elements()[e].offset,
            dof: 2,
            jacobian,
        };
        // With first-estimates or observability-constrained Jacobians the relation's rows
        // are projected to annihilate the two walls' anchored nullspace (`docs/math.md`
        // section 12): parallelism and orthogonality (θ rows) already do at any point,
        // colinearity's distance row only where it holds.
        let (j1, j2) = match self.anchored_nullspace(first).zip(self.anchored_nullspace(second)) {
            Some((n1, n2)) => {
                let [a, b] = project_blocks([(&l.wrt_first, &n1, 2), (&l.wrt_second, &n2, 2)]);
                (a, b)
            }
            None => (l.wrt_first, l.wrt_second),
        };
        Ok(Rows { dim: l.dim, h: l.h, blocks: [block(first, j1), block(second, j2)] })
    }

    /// Fig. 9's `ShapeConstraintsAssociations` and `EKFConstraintsUpdateStep`: each element
    /// of `new` (indices of segments just added) is related to its nearest compatible map
    /// segment, and all chosen relations are applied together as perfect measurements.
    /// Relations are frame-free, so this works in any base frame.
    ///
    /// # Errors
    /// Numerical breakdown of the perfect update.
    pub fn constrain(
        &mut self,
        new: &[usize],
        gates: &ShapeGates,
    ) -> Result<Vec<ShapeConstraint>, EstimatorError> {
        self.sync_upper(); // this module reads and updates the full matrix
        let cfg = gates.config();
        let relations = cfg.relations();
        let length = |e: usize| self.elements()[e].extent.map_or(0.0, |(a, b)| b - a);
        let is_segment = |e: usize| {
            self.elements()[e].kind == FeatureKind::Segment && self.elements()[e].is_feature()
        };
        let references: Vec<usize> = (0..self.elements().len())
            .filter(|&e| is_segment(e) && length(e) >= cfg.min_length)
            .filter(|e| cfg.relate_new_to_new || !new.contains(e))
            .collect();
        let mut chosen: Vec<(usize, Candidate)> = Vec::new();
        for &s in new {
            if !is_segment(s) || length(s) < cfg.min_new_length {
                continue;
            }
            let mut best: Option<Candidate> = None;
            for &m in references.iter().filter(|&&m| m != s) {
                for &relation in &relations {
                    let rows = self.relation_rows(m, s, relation)?;
                    let (distance, dof) =
                        self.perfect_distance(&rows.blocks, rows.dim, &rows.h, cfg.rank_tolerance);
                    if dof < relation.dim() || distance >= gates.threshold(dof) {
                        continue;
                    }
                    let c = Candidate { reference: m, relation, distance, rows };
                    if best.is_none_or(|b| better(&c, &b, cfg.choice)) {
                        best = Some(c);
                    }
                }
            }
            if let Some(b) = best {
                chosen.push((s, b));
            }
        }
        if chosen.is_empty() {
            return Ok(Vec::new());
        }
        let mut batch = MeasurementBatch::new();
        for (_, c) in &chosen {
            batch.push(c.rows.dim, &c.rows.h, &Matrix3::zeros(), &c.rows.blocks)?;
        }
        let outcome = self.correct_perfect(&batch, cfg.rank_tolerance, "shape constraints")?;
        let mut out = Vec::with_capacity(chosen.len());
        let mut r0 = 0;
        for (s, c) in &chosen {
            let dim = c.rows.dim;
            let kept = outcome.kept[r0..r0 + dim].iter().filter(|k| **k).count();
            let residual =
                outcome.residual[r0..r0 + dim].iter().fold(0.0f64, |a, b| a.max(b.abs()));
            out.push(ShapeConstraint {
                feature: self.elements()[*s].id,
                reference: self.elements()[c.reference].id,
                relation: c.relation,
                distance: c.distance,
                rows_applied: kept,
                residual,
            });
            r0 += dim;
        }
        Ok(out)
    }
}

/// Whether candidate `a` is preferred to `b`.
fn better(a: &Candidate, b: &Candidate, choice: RelationChoice) -> bool {
    match choice {
        RelationChoice::MinimumDistance => a.distance < b.distance,
        RelationChoice::StrongestFirst => {
            let (da, db) = (a.relation.dim(), b.relation.dim());
            da > db || (da == db && a.distance < b.distance)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EkfConfig;
    use nalgebra::Matrix2;
    use segslam_geometry::{Gaussian, Observation, Segment};
    use std::f64::consts::PI;

    const STEP: f64 = 1e-6;

    /// `h` recomputed from scratch for perturbed segments, with the flip and the sign of the
    /// orthogonal target fixed (as they are during a linearisation).
    fn h_exact(
        x1: &Pose2,
        x2: &Pose2,
        relation: ShapeRelation,
        flipped: bool,
        positive: bool,
    ) -> Vector3<f64> {
        let f1 = if flipped { x1.compose(&Pose2::new(0.0, 0.0, PI)) } else { *x1 };
        let rel = f1.between(x2);
        match relation {
            ShapeRelation::Parallel => Vector3::new(rel.theta, 0.0, 0.0),
            ShapeRelation::Orthogonal => {
                let target = if positive { FRAC_PI_2 } else { -FRAC_PI_2 };
                Vector3::new(wrap_angle(rel.theta - target), 0.0, 0.0)
            }
            ShapeRelation::Colinear => Vector3::new(rel.y, rel.theta, 0.0),
        }
    }

    fn perturbed(x: &Pose2, p: [f64; 2]) -> Pose2 {
        x.compose(&Pose2::new(0.0, p[0], p[1]))
    }

    fn check(x1: Pose2, x2: Pose2, relation: ShapeRelation) {
        let l = relation_constraint(&x1, &x2, relation).expect("segments relate");
        let positive = l.second_in_first.theta >= 0.0;
        let exact = h_exact(&x1, &x2, relation, l.flipped, positive);
        for r in 0..l.dim {
            assert!(
                (exact[r] - l.h[r]).abs() < 1e-12,
                "{relation:?} h[{r}]: {} vs {}",
                l.h[r],
                exact[r]
            );
        }
        for (which, analytic) in [(0, &l.wrt_first), (1, &l.wrt_second)] {
            for k in 0..2 {
                let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
                a[k] = STEP;
                b[k] = -STEP;
                let (ha, hb) = if which == 0 {
                    (
                        h_exact(&perturbed(&x1, a), &x2, relation, l.flipped, positive),
                        h_exact(&perturbed(&x1, b), &x2, relation, l.flipped, positive),
                    )
                } else {
                    (
                        h_exact(&x1, &perturbed(&x2, a), relation, l.flipped, positive),
                        h_exact(&x1, &perturbed(&x2, b), relation, l.flipped, positive),
                    )
                };
                for r in 0..l.dim {
                    let numeric = wrap_angle(ha[r] - hb[r]) / (2.0 * STEP);
                    let got = analytic[(r, k)];
                    assert!(
                        (got - numeric).abs() < 1e-6 * (1.0 + numeric.abs()),
                        "{relation:?} {x1} {x2} H_{}[{r},{k}]: {got} vs {numeric}",
                        which + 1
                    );
                }
            }
            // Padding stays zero.
            assert!(
                analytic.row(2).iter().all(|v| *v == 0.0)
                    && analytic.column(2).iter().all(|v| *v == 0.0)
            );
        }
    }

    #[test]
    fn relation_jacobians_match_finite_differences() {
        let firsts = [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(3.0, -2.0, 0.7),
            Pose2::new(-10.0, 25.0, 3.1),
            Pose2::new(1.0, 1.0, -FRAC_PI_2),
        ];
        // Second segments near parallel, antiparallel (flip), orthogonal both ways, and far.
        let offsets = [
            Pose2::new(4.0, 0.05, 0.02),
            Pose2::new(-6.0, 1.5, PI - 0.03),
            Pose2::new(2.0, 3.0, FRAC_PI_2 + 0.01),
            Pose2::new(-1.0, -2.0, -FRAC_PI_2 - 0.02),
            Pose2::new(30.0, -0.1, -PI + 0.01),
            Pose2::new(0.5, 0.2, 0.9),
        ];
        for x1 in firsts {
            for o in offsets {
                let x2 = x1.compose(&o);
                for relation in ShapeRelation::ALL {
                    check(x1, x2, relation);
                }
            }
        }
    }

    #[test]
    fn relations_vanish_where_they_hold() {
        let x1 = Pose2::new(2.0, -1.0, 0.4);
        let cases = [
            (Pose2::new(5.0, 2.0, 0.0), ShapeRelation::Parallel),
            (Pose2::new(5.0, 2.0, PI), ShapeRelation::Parallel),
            (Pose2::new(-1.0, 3.0, FRAC_PI_2), ShapeRelation::Orthogonal),
            (Pose2::new(-1.0, 3.0, -FRAC_PI_2), ShapeRelation::Orthogonal),
            (Pose2::new(7.0, 0.0, 0.0), ShapeRelation::Colinear),
            (Pose2::new(-7.0, 0.0, PI), ShapeRelation::Colinear),
        ];
        for (o, relation) in cases {
            let l = relation_constraint(&x1, &x1.compose(&o), relation).expect("relate");
            assert!(l.h.norm() < 1e-12, "{relation:?} {o}: {}", l.h);
        }
        // Off by 0.3 m across the line: colinearity's y row says so, in F1's frame.
        let l = relation_constraint(
            &x1,
            &x1.compose(&Pose2::new(4.0, 0.3, 0.0)),
            ShapeRelation::Colinear,
        )
        .expect("relate");
        assert!((l.h[0] - 0.3).abs() < 1e-12 && l.h[1].abs() < 1e-12);
        let l = relation_constraint(
            &x1,
            &x1.compose(&Pose2::new(4.0, 0.3, PI)),
            ShapeRelation::Colinear,
        )
        .expect("relate");
        assert!(l.flipped && (l.h[0] + 0.3).abs() < 1e-12, "{}", l.h);
        // Orthogonality targets the nearer of ±π/2.
        let l = relation_constraint(
            &x1,
            &x1.compose(&Pose2::new(0.0, 1.0, -1.5)),
            ShapeRelation::Orthogonal,
        )
        .expect("relate");
        assert!((l.h[0] - (FRAC_PI_2 - 1.5)).abs() < 1e-12, "{}", l.h[0]);
    }

    /// A filter with an uncertain robot and the segments seen at `walls` (robot frame),
    /// each with its extent.
    fn filter_with(walls: &[(Pose2, f64, f64)], r: Matrix2<f64>, robot_var: f64) -> SpMapFilter {
        let start = Gaussian {
            mean: Pose2::new(0.5, 0.2, 0.1),
            cov: Matrix3::from_diagonal(&[robot_var, robot_var, robot_var].into()),
        };
        let mut f = SpMapFilter::new(&start, &EkfConfig::paper(), crate::BasePolicy::World)
            .expect("filter");
        for (k, &(pose, a, b)) in walls.iter().enumerate() {
            let seg = Segment::new(pose, a, b).expect("segment");
            let obs = Observation::segment(&seg, &r).expect("obs").with_id(k as u64);
            f.augment(&obs).expect("adds");
            // Move between walls, so that their errors are not those of one robot pose.
            f.predict(&Pose2::new(0.5, 0.0, 0.0), &(Matrix3::identity() * 1e-4)).expect("predict");
        }
        f
    }

    /// With anchored Jacobians (`ekf-shape-oc`, `ekf-shape-fej`) every relation's rows
    /// annihilate the walls' anchored nullspace; the standard colinearity rows do not off
    /// the line (the slide along a wall leaks into its distance row).
    #[test]
    fn anchored_relations_keep_the_unobservable_directions() {
        let walls =
            [(Pose2::new(0.0, 1.5, 0.0), -2.0, 2.0), (Pose2::new(3.0, 1.56, 0.03), -1.0, 1.0)];
        let r = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
        let leak = |f: &SpMapFilter, relation| {
            let rows = f.relation_rows(0, 1, relation).expect("rows");
            let n = |e: usize| {
                crate::filter::observability::nullspace(
                    crate::StateForm::Perturbation,
                    FeatureKind::Segment,
                    &f.elements()[e].estimate,
                )
            };
            (rows.blocks[0].jacobian * n(0) + rows.blocks[1].jacobian * n(1)).amax()
        };
        let standard = filter_with(&walls, r, 1e-4);
        assert!(leak(&standard, ShapeRelation::Colinear) > 1e-3);
        assert!(leak(&standard, ShapeRelation::Parallel) < 1e-12);
        for lin in
            [crate::Linearization::ObservabilityConstrained, crate::Linearization::FirstEstimates]
        {
            let start =
                Gaussian { mean: Pose2::new(0.5, 0.2, 0.1), cov: Matrix3::identity() * 1e-4 };
            let config = EkfConfig::paper().with_linearization(lin);
            let mut f =
                SpMapFilter::new(&start, &config, crate::BasePolicy::World).expect("filter");
            for (k, &(pose, a, b)) in walls.iter().enumerate() {
                let seg = Segment::new(pose, a, b).expect("segment");
                f.augment(&Observation::segment(&seg, &r).expect("obs").with_id(k as u64))
                    .expect("adds");
                f.predict(&Pose2::new(0.5, 0.0, 0.0), &(Matrix3::identity() * 1e-4))
                    .expect("predict");
            }
            for relation in [ShapeRelation::Colinear, ShapeRelation::Parallel] {
                // The elements are at their anchors here (no correction yet).
                assert!(leak(&f, relation) < 1e-12, "{lin:?} {relation:?}: {}", leak(&f, relation));
            }
        }
    }

    /// The perfect update of `rows`, stacked.
    fn perfect(
        f: &mut SpMapFilter,
        rows: &[Rows],
        tol: f64,
    ) -> Result<crate::filter::PerfectOutcome, EstimatorError> {
        let mut batch = MeasurementBatch::new();
        for r in rows {
            batch.push(r.dim, &r.h, &Matrix3::zeros(), &r.blocks)?;
        }
        f.correct_perfect(&batch, tol, "test")
    }

    fn gates() -> ShapeGates {
        ShapeGates::new(ShapeConfig::paper()).expect("gates")
    }

    #[test]
    fn a_perfect_constraint_enforces_the_relation_and_keeps_the_covariance_healthy() {
        let r = Matrix2::new(1e-4, 1e-6, 1e-6, 4e-5);
        let walls = [
            (Pose2::new(0.0, 1.5, 0.01), -2.0, 2.0),
            (Pose2::new(2.0, 0.0, FRAC_PI_2 + 0.015), -0.5, 0.5),
            (Pose2::new(1.0, -1.5, -0.005), -0.4, 0.4),
        ];
        let mut f = filter_with(&walls, r, 1e-4);
        let heading_before = f.get(2, 2);
        let report = f.constrain(&[1, 2], &gates()).expect("constrains");
        assert_eq!(report.len(), 2, "{report:?}");
        assert_eq!(report[0].relation, ShapeRelation::Orthogonal);
        assert_eq!(report[1].relation, ShapeRelation::Parallel);
        for c in &report {
            assert_eq!(c.reference, f.elements()[0].id);
            assert_eq!(c.rows_applied, 1);
            assert!(c.residual.abs() < 1e-300);
        }
        // Each relation now holds exactly in the mean, and is known with zero variance.
        for (e, relation) in [(1, ShapeRelation::Orthogonal), (2, ShapeRelation::Parallel)] {
            let rows = f.relation_rows(0, e, relation).expect("rows");
            assert!(rows.h[0].abs() < 1e-12, "{relation:?}: h = {}", rows.h[0]);
            let (s, reference) = f.perfect_covariance(&rows.blocks, rows.dim);
            assert!(s[(0, 0)] < 1e-12 * reference[0], "{relation:?}: S = {:e}", s[(0, 0)]);
        }
        let health = f.health();
        assert!(health.is_healthy(), "{health:?}");
        assert!(health.max_asymmetry.abs() < 1e-300);
        // The robot's heading uncertainty went down: the map's first wall now fixes it.
        assert!(f.get(2, 2) < 0.9 * heading_before, "{} vs {heading_before}", f.get(2, 2));
        let again = f.constrain(&[1, 2], &gates()).expect("constrains again");
        assert!(again.is_empty() || again.iter().all(|c| c.rows_applied == 0), "{again:?}");
    }

    #[test]
    fn a_constraint_already_enforced_is_skipped_not_a_panic() {
        let r = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
        let walls =
            [(Pose2::new(0.0, 1.5, 0.0), -2.0, 2.0), (Pose2::new(0.0, -1.5, 0.01), -1.0, 1.0)];
        let mut f = filter_with(&walls, r, 1e-3);
        let rows = f.relation_rows(0, 1, ShapeRelation::Parallel).expect("rows");
        let first = perfect(&mut f, &[rows], 1e-9).expect("applies");
        assert_eq!(first.kept, vec![true]);
        // The same relation again, relinearised: S is zero up to rounding.
        let before = f.covariance().to_owned();
        let estimates: Vec<Pose2> = f.elements().iter().map(|e| e.estimate).collect();
        let rows = f.relation_rows(0, 1, ShapeRelation::Parallel).expect("rows");
        let (s, reference) = f.perfect_covariance(&rows.blocks, rows.dim);
        assert!(s[(0, 0)].abs() < 1e-12 * reference[0]);
        let second = perfect(&mut f, &[rows], 1e-9).expect("skips");
        assert_eq!(second.kept, vec![false]);
        assert!(second.residual[0].abs() < 1e-12);
        assert_eq!(f.covariance().to_owned(), before, "a skipped constraint changes nothing");
        assert!(f.elements().iter().zip(&estimates).all(|(e, x)| e.estimate == *x));
        // Two relations that imply each other in one stack: parallel 0-1 and colinear 0-1
        // (whose θ row is the same constraint): the colinear θ row is dropped.
        let mut g = filter_with(&walls, r, 1e-3);
        let a = g.relation_rows(0, 1, ShapeRelation::Parallel).expect("rows");
        let b = g.relation_rows(0, 1, ShapeRelation::Colinear).expect("rows");
        let out = perfect(&mut g, &[a, b], 1e-9).expect("applies");
        assert_eq!(out.kept, vec![true, true, false]);
        assert!(g.health().is_healthy());
    }

    #[test]
    fn an_exactly_known_map_has_singular_s_and_nothing_happens() {
        // No robot uncertainty and noiseless observations: S = 0 exactly, and the reference
        // scale is zero too.
        let walls =
            [(Pose2::new(0.0, 1.5, 0.0), -2.0, 2.0), (Pose2::new(3.0, 0.0, 1.5), -1.0, 1.0)];
        let start = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
        let mut f = SpMapFilter::new(&start, &EkfConfig::paper(), crate::BasePolicy::World)
            .expect("filter");
        for (k, &(pose, a, b)) in walls.iter().enumerate() {
            let seg = Segment::new(pose, a, b).expect("segment");
            let obs = Observation::segment(&seg, &Matrix2::zeros()).expect("obs").with_id(k as u64);
            f.augment(&obs).expect("adds");
        }
        let report = f.constrain(&[1], &gates()).expect("no panic");
        assert!(report.is_empty(), "{report:?}");
        let rows = f.relation_rows(0, 1, ShapeRelation::Orthogonal).expect("rows");
        let out = perfect(&mut f, &[rows], 1e-9).expect("no panic");
        assert_eq!(out.kept, vec![false]);
        assert!((out.residual[0] - (1.5 - FRAC_PI_2)).abs() < 1e-12, "{:?}", out.residual);
    }
}
