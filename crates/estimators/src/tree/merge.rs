//! A wall mapped twice, merged in the tree ([`EkfConfig::merge_duplicates`]): the two
//! segments may live in different frames, so the pairing constraint between them goes through
//! the links from the older one's frame `Fa` to the newer one's `Fb`.
//!
//! With the links `l_a = x_FaF(a+1), …, l_(b−1) = x_F(b−1)Fb`, the newer segment E (in Fb)
//! seen from Fa is `x_FaFb ⊕ x_FbE`, `x_FaFb = l_a ⊕ … ⊕ l_(b−1)`: the ordinary pairing of E,
//! as an observation made from a "robot" at `x_FaFb`, with the older segment F. A perturbation
//! of link `i` moves to Fb's end through the links after it (`J_{s_i}`, `s_i = x_F(i+1)Fb`),
//! exactly as a measurement's links move to the robot ([`crate::linearize_chain_pairing`]),
//! so the constraint's row has one block per link besides E's and F's. It is imposed as a
//! perfect constraint (the rank-revealing update of the shape constraints and of map
//! joining's fusion), E's extent is merged into F's and E is marginalised out.
//!
//! [`EkfConfig::merge_duplicates`]: crate::EkfConfig::merge_duplicates

use nalgebra::{Matrix2, Vector3};
use segslam_geometry::{FeatureKind, Observation, Pose2, Segment, pairing_constraint};

use super::Tree;
use crate::filter::{JacobianBlock, MERGE_TOLERANCE, MeasurementBatch, faces_agree};
use crate::{EstimatorError, FeatureId};

/// The constraint that two segments are one wall: its rows, `ĥ` and its Jacobian blocks.
struct Constraint {
    dim: usize,
    h: Vector3<f64>,
    blocks: Vec<JacobianBlock>,
    /// `x̂_FaFb`: the newer segment's frame seen from the older's.
    older_from_newer: Pose2,
}

impl Tree {
    /// The chain index of a feature's frame (`0` the world, `k + 1` for `frames[k]`), as the
    /// update and the view index `Chain::poses`.
    pub(super) fn chain_index(&self, id: FeatureId) -> Option<usize> {
        self.frame_of.get(&id).map(|k| k + 1)
    }

    /// Merges each segment of `grown` (ids of segments whose extent grew at this scan) with
    /// the segment it duplicates, if any: one that it overlaps (within the overlap margin),
    /// that faces its way under [`EkfConfig::one_sided_segments`](crate::EkfConfig), and
    /// whose noise-free pairing constraint with it is below `thresholds` (the duplicate
    /// guard's `χ²`, by rows). The newer is fused into the older. Returns the fused pairs,
    /// `(newer, older)`.
    ///
    /// # Errors
    /// An unsupported pairing or a numerical breakdown of the constraint.
    pub(super) fn merge_grown(
        &mut self,
        grown: &[FeatureId],
        thresholds: &[f64; 3],
    ) -> Result<Vec<(FeatureId, FeatureId)>, EstimatorError> {
        let mut fused = Vec::new();
        for &id in grown {
            if self.filter.element_index(id).is_none() {
                continue;
            }
            let Some((newer, older, c)) = self.duplicate_of(id, thresholds)? else { continue };
            self.fuse_pair(newer, older, &c)?;
            fused.push((newer, older));
        }
        Ok(fused)
    }

    /// The segment that `id` duplicates (see [`merge_grown`](Self::merge_grown)), as
    /// `(newer, older, constraint)`, the most compatible one.
    fn duplicate_of(
        &self,
        id: FeatureId,
        thresholds: &[f64; 3],
    ) -> Result<Option<(FeatureId, FeatureId, Constraint)>, EstimatorError> {
        let chain = self.chain()?;
        let world_from_frame = |a: usize| chain.poses[0].compose(&chain.poses[a].inverse());
        let world_segment = |e: usize| -> Option<Segment> {
            let el = &self.filter.elements()[e];
            let (a, b) = el.extent.filter(|_| el.kind == FeatureKind::Segment)?;
            let frame = world_from_frame(self.chain_index(el.id)?);
            Segment::new(frame.compose(&el.estimate), a, b).ok()
        };
        let Some(e) = self.filter.element_index(id) else { return Ok(None) };
        let Some(seen) = world_segment(e) else { return Ok(None) };
        let config = self.filter.config();
        let mut best: Option<(f64, FeatureId, FeatureId, Constraint)> = None;
        for (f, el) in self.filter.elements().iter().enumerate() {
            if f == e || !el.is_feature() {
                continue;
            }
            let Some(map) = world_segment(f) else { continue };
            if !faces_agree(config, &map, &seen)
                || !map.overlaps(&seen, config.segment_overlap_margin)
            {
                continue;
            }
            // The older by frame (then by id): the newer is the one marginalised out.
            let key = |x: FeatureId| (self.chain_index(x), x.0);
            let (newer, older) = if key(id) > key(el.id) { (id, el.id) } else { (el.id, id) };
            let c = self.constraint(newer, older)?;
            let (d2, rows) = self.filter.perfect_distance(&c.blocks, c.dim, &c.h, MERGE_TOLERANCE);
            if rows > 0 && d2 < thresholds[rows - 1] && best.as_ref().is_none_or(|b| d2 < b.0) {
                best = Some((d2, newer, older, c));
            }
        }
        Ok(best.map(|(_, n, o, c)| (n, o, c)))
    }

    /// The pairing constraint of segment `newer` (in frame Fb) with `older` (in Fa, `a ≤ b`)
    /// through the links between their frames (see the module docs).
    fn constraint(&self, newer: FeatureId, older: FeatureId) -> Result<Constraint, EstimatorError> {
        let chain = self.chain()?;
        let index =
            |id: FeatureId| self.filter.element_index(id).ok_or(EstimatorError::UnknownFeature(id));
        let (e, f) = (index(newer)?, index(older)?);
        let (ee, ff) = (&self.filter.elements()[e], &self.filter.elements()[f]);
        let frame = |id: FeatureId| self.chain_index(id).ok_or(EstimatorError::UnknownFeature(id));
        let (a, b) = (frame(older)?, frame(newer)?);
        let fb_inv = chain.poses[b].inverse();
        let older_from_newer = chain.poses[a].compose(&fb_inv);
        let l =
            pairing_constraint(&older_from_newer, &ee.estimate, ee.kind, &ff.estimate, ff.kind)?;
        let mut blocks: Vec<JacobianBlock> = (a..b)
            .map(|i| JacobianBlock {
                offset: chain.offsets[i],
                dof: 3,
                jacobian: l.wrt_robot * chain.poses[i + 1].compose(&fb_inv).j_transfer(),
            })
            .collect();
        blocks.push(JacobianBlock {
            offset: ee.offset,
            dof: ee.kind.dof(),
            jacobian: l.wrt_observation,
        });
        blocks.push(JacobianBlock {
            offset: ff.offset,
            dof: ff.kind.dof(),
            jacobian: l.wrt_feature,
        });
        Ok(Constraint { dim: l.rows, h: l.h, blocks, older_from_newer })
    }

    /// Imposes `c` (segment `newer` is segment `older`), merges `newer`'s extent into
    /// `older`'s and removes `newer`.
    fn fuse_pair(
        &mut self,
        newer: FeatureId,
        older: FeatureId,
        c: &Constraint,
    ) -> Result<(), EstimatorError> {
        let mut batch = MeasurementBatch::new();
        batch.push(c.dim, &c.h, &nalgebra::Matrix3::zeros(), &c.blocks)?;
        self.cache.take();
        self.filter.correct_perfect(&batch, MERGE_TOLERANCE, "merge of duplicates")?;
        let touched: Vec<usize> = c.blocks.iter().map(|b| b.offset).collect();
        self.drop_cross_frame_blocks(&touched)?;
        // The extent: the newer segment, seen from Fb (through the corrected links), merged
        // into the older one's.
        let older_from_newer = self.constraint(newer, older)?.older_from_newer;
        let index = |id: FeatureId| self.filter.element_index(id);
        if let (Some(e), Some(f)) = (index(newer), index(older)) {
            let el = &self.filter.elements()[e];
            if let Some(seg) = el.extent.and_then(|(s, t)| Segment::new(el.estimate, s, t).ok())
                && let Ok(obs) = Observation::segment(&seg, &(Matrix2::identity() * 1e-12))
            {
                self.filter.extend_seen_from(f, &obs, &older_from_newer);
            }
        }
        self.filter.remove(newer)?;
        self.frame_of.remove(&newer);
        self.cache.take();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Vector3};
    use segslam_association::KnownCorrespondences;
    use segslam_geometry::{Gaussian, Observation, Pose2, Segment, pairing_constraint};

    use super::super::{Tree, TreeConfig};
    use crate::{EkfConfig, Estimator, FeatureId};

    fn wall(robot_from_wall: Pose2, id: u64) -> Observation {
        let r = nalgebra::Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
        let seg = Segment::new(robot_from_wall, -1.0, 1.0).expect("segment");
        Observation::segment(&seg, &r).expect("valid").with_id(id)
    }

    /// A tree of three frames: wall 1 in F1, wall 2 in F2, wall 3 in F3 (a new frame at
    /// every scan that adds a wall).
    fn three_frames(ekf: EkfConfig) -> Tree {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-4).expect("valid");
        let config = TreeConfig { min_frame_distance: 0.0, ekf, ..TreeConfig::robust() };
        let mut tree = Tree::new(config, &start).expect("tree");
        let q = Matrix3::from_diagonal(&[1e-3, 5e-4, 2e-4].into());
        tree.update(&[wall(Pose2::new(1.0, 2.0, 0.1), 1)], &KnownCorrespondences).expect("F1");
        tree.predict(&Pose2::new(1.0, 0.2, 0.1), &q).expect("predict");
        let seen = [wall(Pose2::new(0.0, 1.9, 0.0), 1), wall(Pose2::new(2.0, -2.0, 0.3), 2)];
        tree.update(&seen, &KnownCorrespondences).expect("F2");
        tree.predict(&Pose2::new(1.0, -0.1, 0.2), &q).expect("predict");
        let seen = [wall(Pose2::new(1.0, -1.8, 0.2), 2), wall(Pose2::new(0.5, 1.5, -0.2), 3)];
        tree.update(&seen, &KnownCorrespondences).expect("F3");
        assert_eq!(tree.num_frames(), 3);
        tree
    }

    /// The merge constraint's blocks over the links between two frames, and at the two
    /// segments, against central finite differences of `h` (links perturbed in their own
    /// frames, segments by their bound perturbation `(dy, dθ)`).
    #[test]
    fn the_chained_merge_constraint_matches_finite_differences() {
        let tree = three_frames(EkfConfig::robust());
        let (newer, older) = (FeatureId(tree_id(&tree, 3)), FeatureId(tree_id(&tree, 1)));
        let c = tree.constraint(newer, older).expect("constraint");
        let (a, b) = (tree.chain_index(older).expect("a"), tree.chain_index(newer).expect("b"));
        assert_eq!((a, b), (1, 3));
        assert_eq!(c.blocks.len(), (b - a) + 2);
        let est = |id: FeatureId| {
            tree.filter.elements()[tree.filter.element_index(id).expect("in")].estimate
        };
        let links: Vec<Pose2> = tree.frames.iter().map(|id| est(*id)).collect();
        let (xe, xf) = (est(newer), est(older));
        // h with link `i` (chain index) turned by `dl`, and the segments by `de`, `df`.
        let h = |i: usize, dl: Vector3<f64>, de: Vector3<f64>, df: Vector3<f64>| {
            let mut c = Pose2::IDENTITY;
            for (k, l) in links.iter().enumerate().take(b).skip(a) {
                let l = if k == i { l.compose(&Pose2::new(dl.x, dl.y, dl.z)) } else { *l };
                c = c.compose(&l);
            }
            let e = xe.compose(&Pose2::new(de.x, de.y, de.z));
            let f = xf.compose(&Pose2::new(df.x, df.y, df.z));
            let l = pairing_constraint(
                &c,
                &e,
                segslam_geometry::FeatureKind::Segment,
                &f,
                segslam_geometry::FeatureKind::Segment,
            )
            .expect("pairs");
            l.h
        };
        let eps = 1e-6;
        let z = Vector3::zeros();
        for i in a..b {
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = eps;
                let num = (h(i, d, z, z) - h(i, -d, z, z)) / (2.0 * eps);
                let ana = c.blocks[i - a].jacobian.column(k);
                for r in 0..c.dim {
                    assert!(
                        (num[r] - ana[r]).abs() < 1e-6,
                        "link {i} col {k} row {r}: {num} {ana}"
                    );
                }
            }
        }
        // A segment's perturbation (dy, dθ) is the location (0, dy, dθ).
        for (block, which) in [(b - a, 0), (b - a + 1, 1)] {
            for k in 0..2 {
                let mut d = Vector3::zeros();
                d[k + 1] = eps;
                let (p, m) = if which == 0 {
                    (h(0, z, d, z), h(0, z, -d, z))
                } else {
                    (h(0, z, z, d), h(0, z, z, -d))
                };
                let num = (p - m) / (2.0 * eps);
                let ana = c.blocks[block].jacobian.column(k);
                for r in 0..c.dim {
                    assert!((num[r] - ana[r]).abs() < 1e-6, "segment {which} col {k} row {r}");
                }
            }
        }
    }

    /// The id of the feature labelled `label`.
    fn tree_id(tree: &Tree, label: u64) -> u64 {
        tree.features().iter().find(|f| f.label == Some(label)).expect("mapped").id.0
    }

    /// Wall 1 mapped a second time (labelled 4, from a scan the duplicate guard does not
    /// see: `guard_unpaired_scans` off) and then seen growing: the merge fuses the copy into
    /// the original through the chain, and the original takes the copy's extent; without
    /// `merge_duplicates` both stay.
    #[test]
    fn a_wall_mapped_twice_is_fused_through_the_chain() {
        for merge in [false, true] {
            let ekf = EkfConfig {
                merge_duplicates: merge,
                guard_unpaired_scans: false,
                ..EkfConfig::robust()
            };
            let mut tree = three_frames(ekf);
            // The copy, seen exactly where the map has wall 1, from the robot's estimate.
            let w1 = tree.features().into_iter().find(|f| f.label == Some(1)).expect("1");
            let robot = tree.robot().mean;
            let on_w1 = robot.between(&w1.world_from_feature);
            tree.update(&[wall(on_w1, 4)], &KnownCorrespondences).expect("the copy");
            assert_eq!(tree.num_features(), 4);
            assert_eq!(tree.num_frames(), 4);
            // Seen again, longer (it grows), labelled as the copy: paired with it, then merged.
            let seg = Segment::new(on_w1, -1.0, 2.5).expect("segment");
            let r = nalgebra::Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
            let longer = Observation::segment(&seg, &r).expect("valid").with_id(4);
            let report = tree.update(&[longer], &KnownCorrespondences).expect("merge");
            assert_eq!(report.paired.len(), 1);
            if merge {
                assert_eq!(report.fused.len(), 1, "{report:?}");
                assert_eq!(tree.num_features(), 3);
                let f = tree.features().into_iter().find(|f| f.label == Some(1)).expect("1");
                let (s, e) = f.extent.expect("extent");
                assert!(e - s > 3.4, "the original took the copy's extent: {s} {e}");
                assert!(tree.covariance_health().healthy);
            } else {
                assert!(report.fused.is_empty());
                assert_eq!(tree.num_features(), 4);
            }
        }
    }
}
