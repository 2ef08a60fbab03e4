//! Map joining (Tardós et al. 2002; the paper's Section 3.2, its ref. 33): a local map, built
//! by its own filter in a base frame B that is this filter's robot at the local map's start
//! (zero covariance there), joins this filter in three steps:
//!
//! 1. [`SpMapFilter::absorb`]: the local state is composed into this filter's base through
//!    this filter's robot estimate `x̂_WB`: the robot becomes `x̂_WR = x̂_WB ⊕ x̂_BR` and every
//!    local element `x̂_WE = x̂_WB ⊕ x̂_BE`, with perturbations `p_WE = A_E d_B + p_E`,
//!    `A_E = B_E J_{x̂_BE}` (the local map is independent of this filter: the covariance of
//!    the joined state is `T diag(P, P_L) Tᵀ`, its cross terms all through `P_B·`), and the old
//!    base leaves the state;
//! 2. [`SpMapFilter::associate_elements`]: the absorbed features are associated with the old
//!    ones through an [`Associator`] (JCBB in the paper), as observations whose "noise" is
//!    their own state covariance: the innovation of a pairing is the pairing constraint
//!    between two state elements, `h = B_EF (⊖x_WE ⊕ x_WF)`, with no noise term;
//! 3. [`SpMapFilter::fuse`]: the pairings are imposed as perfect constraints (the
//!    rank-revealing update of `filter::perfect`: a local map with shape constraints can make
//!    the joint `S` singular, the paper's second problem of local maps, and the dependent rows
//!    are dropped), each absorbed copy is then marginalised out and its extent merged into the
//!    feature it paired with.
//!
//! [`SpMapFilter::join`] is the three in a row.

use faer::Mat;
use nalgebra::{Matrix3, Vector3};
use segslam_association::{Associator, CompatibilityModel, Hypothesis, Innovation, Pairing};
use segslam_geometry::{FeatureKind, Pose2, Segment, pairing_constraint};

use super::{Element, ElementRole, JacobianBlock, MeasurementBatch, SpMapFilter};
use crate::checks::perturbation_to_additive;
use crate::{EstimatorError, FeatureId, StateForm};

/// A pairing constraint between two state elements: rows, `h`, noise, Jacobian blocks.
type ElementPairing = (usize, Vector3<f64>, Matrix3<f64>, [JacobianBlock; 2]);

/// What joining a local map did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JoinReport {
    /// Every local feature and the id it has in the joined filter (before fusion).
    pub absorbed: Vec<(FeatureId, FeatureId)>,
    /// Local features fused with a feature of this filter: `(local id, id it merged into)`.
    pub fused: Vec<(FeatureId, FeatureId)>,
    /// Rows of the fusion constraints applied.
    pub rows_applied: usize,
    /// Rows dropped as already enforced (a singular joint innovation covariance).
    pub rows_dropped: usize,
    /// Joint squared Mahalanobis distance of the association's hypotheses (summed over the
    /// passes).
    pub distance: f64,
    /// Association passes run (see [`SpMapFilter::join`]).
    pub passes: usize,
}

/// What [`SpMapFilter::fuse`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Fusion {
    /// Each pairing as ids: `(the fused element's id, the id it merged into)`.
    pub pairs: Vec<(FeatureId, FeatureId)>,
    /// Constraint rows applied.
    pub rows_applied: usize,
    /// Constraint rows dropped as already enforced.
    pub rows_dropped: usize,
}

impl SpMapFilter {
    /// Step 1 of [`join`](Self::join): composes `local` (whose base frame is this filter's
    /// robot) into this filter (see the module docs). The local features keep their ids when
    /// none of them is in use here (start the local filter with
    /// [`set_next_id`](Self::set_next_id) at this filter's [`next_id`](Self::next_id)), and
    /// get fresh ones otherwise. Returns every local feature's id with its id here, in local
    /// order; the new elements are the last ones of the state.
    ///
    /// # Errors
    /// [`EstimatorError::Unsupported`] unless both filters use SPMap perturbations and keep
    /// their base (`BasePolicy::World`), or if the local map holds frames;
    /// [`EstimatorError::Diverged`] for a non-finite result.
    pub fn absorb(
        &mut self,
        local: &SpMapFilter,
    ) -> Result<Vec<(FeatureId, FeatureId)>, EstimatorError> {
        self.standard_linearization_only("map joining")?;
        let unsupported = |what: &str| EstimatorError::Unsupported {
            estimator: "map joining",
            what: what.into(),
        };
        if self.config.state_form != StateForm::Perturbation
            || local.config.state_form != StateForm::Perturbation
        {
            return Err(unsupported("the additive state form"));
        }
        if self.policy.moves() || local.policy.moves() || local.num_frames > 0 {
            return Err(unsupported("a filter whose base moves"));
        }
        let (n, m) = (self.dim(), local.dim());
        let nn = n + m - 3;
        let base = self.robot;
        let pbb = self.block(0, 3, 0, 3);
        // A of the robot and of every local element (`dof x 3`), with its new offset.
        let a_robot = local.robot.j_transfer();
        let moved: Vec<(usize, usize, usize, Matrix3<f64>)> = local
            .elements
            .iter()
            .map(|e| {
                (
                    e.offset,
                    n + e.offset - 3,
                    e.kind.dof(),
                    e.kind.bind_rows(&e.estimate.j_transfer()),
                )
            })
            .collect();
        // The new matrix: [R' | old features | local elements]; the lower triangle is
        // computed, then mirrored.
        let mut p = Mat::<f64>::zeros(nn, nn);
        // Old features against old features: unchanged.
        for j in 3..n {
            for i in j..n {
                p[(i, j)] = self.get(i, j);
            }
        }
        // The robot: P_R'R' = A_R P_BB A_Rᵀ + P^L_RR, P_FR' = P_FB A_Rᵀ.
        let prr = a_robot * pbb * a_robot.transpose() + local.block(0, 3, 0, 3);
        for i in 0..3 {
            for j in 0..=i {
                p[(i, j)] = prr[(i, j)];
            }
        }
        for f in 3..n {
            let pfb = Vector3::new(self.get(f, 0), self.get(f, 1), self.get(f, 2));
            let v = a_robot * pfb;
            for r in 0..3 {
                p[(f, r)] = v[r];
            }
        }
        // Local elements: P_ER' = A_E P_BB A_Rᵀ + P^L_ER, P_EF = A_E P_BF,
        // P_EE' = A_E P_BB A_E'ᵀ + P^L_EE'.
        for &(lo, no, d, a) in &moved {
            let per = a * pbb * a_robot.transpose() + local.block(lo, d, 0, 3);
            for r in 0..d {
                for c in 0..3 {
                    p[(no + r, c)] = per[(r, c)];
                }
            }
            for f in 3..n {
                let pbf = Vector3::new(self.get(0, f), self.get(1, f), self.get(2, f));
                let v = a * pbf;
                for r in 0..d {
                    p[(no + r, f)] = v[r];
                }
            }
            for &(lo2, no2, d2, a2) in moved.iter().filter(|x| x.1 <= no) {
                let pee = a * pbb * a2.transpose() + local.block(lo, d, lo2, d2);
                for r in 0..d {
                    for c in 0..d2 {
                        if no + r >= no2 + c {
                            p[(no + r, no2 + c)] = pee[(r, c)];
                        }
                    }
                }
            }
        }
        for j in 0..nn {
            for i in j + 1..nn {
                p[(j, i)] = p[(i, j)];
            }
        }
        self.touch();
        self.p = p;
        self.upper_stale = false;
        self.capacity = nn;
        self.robot = base.compose(&local.robot);
        let keep = local.elements.iter().all(|e| self.element_index(e.id).is_none());
        let mut ids = Vec::with_capacity(local.elements.len());
        for (e, &(_, no, _, _)) in local.elements.iter().zip(&moved) {
            let id = if keep {
                e.id
            } else {
                self.next_id += 1;
                FeatureId(self.next_id - 1)
            };
            self.elements.push(Element {
                kind: e.kind,
                estimate: base.compose(&e.estimate),
                offset: no,
                id,
                label: e.label,
                extent: e.extent,
                role: ElementRole::Feature,
            });
            ids.push((e.id, id));
        }
        if keep {
            self.next_id = self.next_id.max(local.next_id);
        }
        self.check_finite("map joining", 0..nn)?;
        Ok(ids)
    }

    /// The pairing constraint between state elements `e` (playing the observation) and `f`:
    /// `h = B_EF (⊖x_WE ⊕ x_WF)`, its Jacobian blocks (`H_F` at `f`, `H_E` at `e`) and its
    /// noise: between two segments the filter's segment model noise
    /// ([`EkfConfig::segment_model_noise`](crate::EkfConfig::segment_model_noise), once: how
    /// far a real wall departs from the line that each map fitted to it), zero otherwise.
    fn element_pairing(&self, e: usize, f: usize) -> Result<ElementPairing, EstimatorError> {
        let (ee, ff) = (&self.elements[e], &self.elements[f]);
        let l = pairing_constraint(&Pose2::IDENTITY, &ee.estimate, ee.kind, &ff.estimate, ff.kind)?;
        let mut noise = Matrix3::zeros();
        if ee.kind == FeatureKind::Segment && ff.kind == FeatureKind::Segment {
            let [sy, st] = self.config.segment_model_noise;
            noise[(0, 0)] = sy * sy;
            noise[(1, 1)] = st * st;
        }
        Ok((
            l.rows,
            l.h,
            noise,
            [
                JacobianBlock { offset: ff.offset, dof: ff.kind.dof(), jacobian: l.wrt_feature },
                JacobianBlock {
                    offset: ee.offset,
                    dof: ee.kind.dof(),
                    jacobian: l.wrt_observation,
                },
            ],
        ))
    }

    /// The segment of the map that segment element `e` duplicates, if any
    /// ([`EkfConfig::merge_duplicates`](crate::EkfConfig::merge_duplicates)): among the
    /// other segments that overlap it within the overlap margin, the one whose noise-free
    /// pairing constraint with `e` has the smallest `hᵀ S⁻¹ h` below `thresholds[rows − 1]`
    /// (rank-revealing at `tol`, as the fusion is).
    ///
    /// # Errors
    /// An unsupported pairing.
    pub(crate) fn duplicate_of(
        &self,
        e: usize,
        thresholds: &[f64; 3],
        tol: f64,
    ) -> Result<Option<usize>, EstimatorError> {
        let ee = &self.elements[e];
        let Some((a, b)) = ee.extent.filter(|_| ee.kind == FeatureKind::Segment) else {
            return Ok(None);
        };
        let Ok(seen) = Segment::new(ee.estimate, a, b) else { return Ok(None) };
        let mut best: Option<(f64, usize)> = None;
        for (f, ff) in self.elements.iter().enumerate() {
            if f == e || ff.kind != FeatureKind::Segment {
                continue;
            }
            let Some((c, d)) = ff.extent else { continue };
            let Ok(map) = Segment::new(ff.estimate, c, d) else { continue };
            if !super::view::faces_agree(&self.config, &map, &seen)
                || !map.overlaps(&seen, self.config.segment_overlap_margin)
            {
                continue;
            }
            let (dim, h, _, blocks) = self.element_pairing(e, f)?;
            let (d2, rows) = self.perfect_distance(&blocks, dim, &h, tol);
            if rows > 0 && d2 < thresholds[rows - 1] && best.is_none_or(|(b, _)| d2 < b) {
                best = Some((d2, f));
            }
        }
        Ok(best.map(|(_, f)| f))
    }

    /// Step 2 of [`join`](Self::join): associates the elements `new` (as observations) with
    /// the elements `old` (as map features) through `associator`. `base` and `base_pbb` (the
    /// base's pose and perturbation covariance before the absorption) widen the segments'
    /// geometric gate by the uncertainty of the absorbed segments' positions along their
    /// lines, which their perturbations do not hold; and, with
    /// [`EkfConfig::join_base_inflation`](crate::EkfConfig::join_base_inflation) `k > 1`, the
    /// association sees the base `k` times as uncertain: `(k² − 1) H_E A_E P_BB A_E'ᵀ H_E'ᵀ`
    /// is added to every innovation and cross covariance (`A_E` the absorbed element's
    /// transfer from the base, as in [`absorb`](Self::absorb)), and the gate's margin
    /// grows with `k² P_BB`. The fusion that follows uses the filter's own covariance.
    ///
    /// # Errors
    /// The associator's error, or a hypothesis that does not fit.
    pub fn associate_elements(
        &self,
        new: &[usize],
        old: &[usize],
        base: &Pose2,
        base_pbb: &Matrix3<f64>,
        associator: &dyn Associator,
    ) -> Result<Hypothesis, EstimatorError> {
        let k2 = self.config.join_base_inflation.powi(2);
        let inflation = (k2 > 1.0).then(|| {
            let base_inv = base.inverse();
            let transfer = new
                .iter()
                .map(|&e| {
                    let el = &self.elements[e];
                    el.kind.bind_rows(&base_inv.compose(&el.estimate).j_transfer())
                })
                .collect();
            BaseInflation { extra: base_pbb * (k2 - 1.0), transfer }
        });
        let view = JoinView {
            filter: self,
            new,
            old,
            base: *base,
            base_cov: perturbation_to_additive(base, base_pbb) * k2,
            inflation,
        };
        let hyp = associator.associate(&view)?;
        super::view::check_hypothesis(&hyp, new.len(), old.len())?;
        Ok(hyp)
    }

    /// Step 3 of [`join`](Self::join): imposes each pairing `(new element, old element)`,
    /// merges each new element's extent into its old one and marginalises the new element
    /// out. Several new elements may pair with the same old one (pieces of one wall). With
    /// a zero segment model noise (and for points) the pairings are perfect constraints
    /// (the rank-revealing update, tolerance `tol`: the paper's fusion); with a segment
    /// model noise they are an EKF update with that noise: the new element is then a
    /// measurement of the old wall, as an observed segment is, and marginalising it keeps
    /// what it told about the old one.
    ///
    /// # Errors
    /// An unsupported pairing, or numerical breakdown.
    pub fn fuse(&mut self, pairs: &[(usize, usize)], tol: f64) -> Result<Fusion, EstimatorError> {
        if pairs.is_empty() {
            return Ok(Fusion::default());
        }
        let mut batch = MeasurementBatch::new();
        let mut noisy = false;
        for &(e, f) in pairs {
            let (dim, h, noise, blocks) = self.element_pairing(e, f)?;
            noisy |= noise.iter().any(|v| *v > 0.0);
            batch.push(dim, &h, &noise, &blocks)?;
        }
        let (applied, dropped) = if noisy {
            let (_, rows) = self.correct(&batch)?;
            (rows, 0)
        } else {
            let outcome = self.correct_perfect(&batch, tol, "map joining")?;
            let applied = outcome.kept.iter().filter(|k| **k).count();
            (applied, outcome.kept.len() - applied)
        };
        let mut ids = Vec::with_capacity(pairs.len());
        for &(e, f) in pairs {
            let (ee, ff) = (self.elements[e], self.elements[f]);
            if let (Some((a, b)), Some((c, d))) = (ee.extent, ff.extent)
                && let (Ok(seen), Ok(map)) =
                    (Segment::new(ee.estimate, a, b), Segment::new(ff.estimate, c, d))
            {
                let grown = map.extended_with(&seen);
                self.elements[f].extent = Some((grown.start(), grown.end()));
            }
            ids.push((ee.id, ff.id));
        }
        let gone: Vec<FeatureId> = pairs.iter().map(|&(e, _)| self.elements[e].id).collect();
        self.remove_many(&gone)?;
        Ok(Fusion { pairs: ids, rows_applied: applied, rows_dropped: dropped })
    }

    /// Joins `local` into this filter: [`absorb`](Self::absorb),
    /// [`associate_elements`](Self::associate_elements) of the absorbed features with this
    /// filter's, [`fuse`](Self::fuse) of the pairings (rank tolerance `tol`). This filter's
    /// robot must be the pose at which `local` started, `local` must have started with zero
    /// robot covariance.
    ///
    /// The association runs again on the absorbed features left unpaired, against the fused
    /// map, until a pass pairs nothing (at most [`MAX_JOIN_PASSES`]): an associator pairs
    /// one-to-one, while one wall of the global map may stand for several local features
    /// (pieces the local map has not merged), and a piece left unfused would become a
    /// duplicate whose information the global map never shares.
    ///
    /// # Errors
    /// As the three steps.
    pub fn join(
        &mut self,
        local: &SpMapFilter,
        associator: &dyn Associator,
        tol: f64,
    ) -> Result<JoinReport, EstimatorError> {
        let base = self.robot;
        let base_pbb = self.block(0, 3, 0, 3);
        let old_ids: Vec<FeatureId> =
            self.elements.iter().filter(|e| e.is_feature()).map(|e| e.id).collect();
        let absorbed = self.absorb(local)?;
        let mut report = JoinReport { absorbed, ..JoinReport::default() };
        let mut waiting: Vec<FeatureId> = report.absorbed.iter().map(|(_, g)| *g).collect();
        while !waiting.is_empty() && report.passes < MAX_JOIN_PASSES {
            report.passes += 1;
            let index = |ids: &[FeatureId]| -> Vec<usize> {
                ids.iter().filter_map(|id| self.element_index(*id)).collect()
            };
            let (new, old) = (index(&waiting), index(&old_ids));
            let hyp = self.associate_elements(&new, &old, &base, &base_pbb, associator)?;
            let pairs: Vec<(usize, usize)> =
                hyp.pairs().map(|p| (new[p.observation], old[p.feature])).collect();
            if pairs.is_empty() {
                break;
            }
            report.distance += hyp.joint_distance;
            let fusion = self.fuse(&pairs, tol)?;
            report.rows_applied += fusion.rows_applied;
            report.rows_dropped += fusion.rows_dropped;
            for (new_id, old_id) in fusion.pairs {
                waiting.retain(|id| *id != new_id);
                if let Some((l, _)) = report.absorbed.iter().find(|(_, g)| *g == new_id) {
                    report.fused.push((*l, old_id));
                }
            }
        }
        Ok(report)
    }
}

/// Most association passes of one [`SpMapFilter::join`].
pub const MAX_JOIN_PASSES: usize = 4;

/// The joined filter seen by an associator: the absorbed features as observations, the old
/// ones as map features.
struct JoinView<'a> {
    filter: &'a SpMapFilter,
    new: &'a [usize],
    old: &'a [usize],
    base: Pose2,
    /// The base's additive covariance for the gate (inflated by `k²`).
    base_cov: Matrix3<f64>,
    /// The base's inflation for the association (`None` for `k = 1`).
    inflation: Option<BaseInflation>,
}

/// What [`EkfConfig::join_base_inflation`](crate::EkfConfig::join_base_inflation) `k > 1`
/// adds to a join's association.
struct BaseInflation {
    /// `(k² − 1) P_BB`: the extra base covariance.
    extra: Matrix3<f64>,
    /// `A_E` of every absorbed element (`new`, in order): its perturbation's transfer from
    /// the base's.
    transfer: Vec<Matrix3<f64>>,
}

impl JoinView<'_> {
    fn pairing(&self, i: usize, j: usize) -> Option<ElementPairing> {
        self.filter.element_pairing(*self.new.get(i)?, *self.old.get(j)?).ok()
    }

    /// `(H_Ea A_Ea) (k² − 1) P_BB (H_Eb A_Eb)ᵀ` for absorbed elements `a` and `b` in
    /// pairings with Jacobian blocks `ba` and `bb` (zero without the inflation).
    fn base_term(
        &self,
        (a, ba): (usize, &[JacobianBlock; 2]),
        (b, bb): (usize, &[JacobianBlock; 2]),
    ) -> Matrix3<f64> {
        self.inflation.as_ref().map_or_else(Matrix3::zeros, |inf| {
            let x = ba[1].jacobian * inf.transfer[a];
            let y = bb[1].jacobian * inf.transfer[b];
            x * inf.extra * y.transpose()
        })
    }
}

impl CompatibilityModel for JoinView<'_> {
    fn num_observations(&self) -> usize {
        self.new.len()
    }

    fn num_features(&self) -> usize {
        self.old.len()
    }

    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let (dim, h, noise, blocks) = self.pairing(observation, feature)?;
        let s = self.filter.innovation_covariance(&blocks, &noise)
            + self.base_term((observation, &blocks), (observation, &blocks));
        Some(Innovation { dim, h, s })
    }

    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        match (self.pairing(a.observation, a.feature), self.pairing(b.observation, b.feature)) {
            (Some((_, _, _, ba)), Some((_, _, _, bb))) => {
                self.filter.cross_covariance(&ba, &bb)
                    + self.base_term((a.observation, &ba), (b.observation, &bb))
            }
            _ => Matrix3::zeros(),
        }
    }

    /// Segments overlap within `segment_overlap_margin + segment_overlap_sigmas · σ`, `σ` the
    /// standard deviation along the old segment of the absorbed segment's farther endpoint
    /// due to the base's uncertainty (as the scan view does with the robot's); other kinds:
    /// open.
    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        let (Some(&e), Some(&f)) = (self.new.get(observation), self.old.get(feature)) else {
            return false;
        };
        let (ee, ff) = (&self.filter.elements[e], &self.filter.elements[f]);
        if ee.kind != FeatureKind::Segment || ff.kind != FeatureKind::Segment {
            return true;
        }
        let (Some((a, b)), Some((c, d))) = (ee.extent, ff.extent) else {
            return true;
        };
        let (Ok(seen), Ok(map)) =
            (Segment::new(ee.estimate, a, b), Segment::new(ff.estimate, c, d))
        else {
            return true;
        };
        super::view::overlap_gate(&self.filter.config, &map, &seen, &self.base, &self.base_cov)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let label = self.filter.elements[*self.new.get(observation)?].label?;
        self.old.iter().position(|&f| self.filter.elements[f].label == Some(label))
    }
}
