//! The geometric update of segment extents (paper Fig. 9, `GeometricUpdateStep`) and the
//! re-centring of segment frames.

use segslam_geometry::{FeatureKind, Observation, Pose2, Segment};

use super::SpMapFilter;
use crate::EstimatorError;

impl SpMapFilter {
    /// The geometric update of a paired segment: its extent grows to cover the observed
    /// segment's endpoints, projected on the (corrected) map segment's line and expressed
    /// along its own frame's x axis. Extents never shrink; the filter itself never moves a
    /// segment along its line (no perturbation there). Returns whether the extent grew
    /// (false for an element that is not a segment or an observation without extent).
    pub fn extend(&mut self, e: usize, obs: &Observation) -> bool {
        let robot = self.robot;
        self.extend_seen_from(e, obs, &robot)
    }

    /// [`extend`](Self::extend) with the observation seen from `robot`, the robot's pose in
    /// the element's reference frame (the tree of transformations: the composition of the
    /// links from the feature's frame to the robot).
    pub fn extend_seen_from(&mut self, e: usize, obs: &Observation, robot: &Pose2) -> bool {
        let el = &mut self.elements[e];
        let (Some((a, b)), Some(seen)) = (el.extent, obs.segment_geometry()) else {
            return false;
        };
        let Ok(map) = Segment::new(el.estimate, a, b) else {
            return false;
        };
        let grown = map.extended_with(&seen.in_frame(robot));
        el.extent = Some((grown.start(), grown.end()));
        grown.start() < a || grown.end() > b
    }

    /// Slides segment element `e`'s frame to the middle of its extent when that is farther
    /// than `threshold` from the origin: `x̂ ← x̂ ⊕ (t, 0, 0)`, extent shifted by `−t`, and its
    /// perturbation `p' = J p` with `J = FeatureKind::Segment.self_binding((t, 0, 0)) =
    /// [[1, t], [0, 1]]` applied to its covariance rows and columns (`O(N)`). Returns whether
    /// it moved.
    ///
    /// # Errors
    /// [`EstimatorError::Geometry`] from the binding, `Diverged` for a non-finite result.
    pub fn recenter(&mut self, e: usize, threshold: f64) -> Result<bool, EstimatorError> {
        let el = self.elements[e];
        let Some((a, b)) = el.extent else {
            return Ok(false);
        };
        let t = 0.5 * (a + b);
        if el.kind != FeatureKind::Segment || t.abs() <= threshold {
            return Ok(false);
        }
        let slide = Pose2::new(t, 0.0, 0.0);
        let j = FeatureKind::Segment.self_binding(&slide)?;
        let (o, n) = (el.offset, self.dim());
        self.touch();
        // The feature's rows (and, mirrored, columns) become J P_F·; its diagonal block
        // J P_FF Jᵀ.
        for c in (0..n).filter(|&c| c != o && c != o + 1) {
            let (p0, p1) = (self.get(o, c), self.get(o + 1, c));
            self.set(o, c, j[(0, 0)] * p0 + j[(0, 1)] * p1);
            self.set(o + 1, c, j[(1, 0)] * p0 + j[(1, 1)] * p1);
        }
        let jj = j.fixed_view::<2, 2>(0, 0);
        let pff = nalgebra::Matrix2::new(
            self.get(o, o),
            self.get(o, o + 1),
            self.get(o + 1, o),
            self.get(o + 1, o + 1),
        );
        let block = jj * pff * jj.transpose();
        self.set(o, o, block[(0, 0)]);
        self.set(o + 1, o + 1, block[(1, 1)]);
        self.set(o + 1, o, 0.5 * (block[(0, 1)] + block[(1, 0)]));
        if let Some(anchor) = self.anchors.get_mut(&el.id) {
            // The same line in the slid frame: its nullspace rows change as the covariance's.
            *anchor = anchor.compose(&slide);
        }
        let el = &mut self.elements[e];
        el.estimate = el.estimate.compose(&slide);
        el.extent = Some((a - t, b - t));
        self.check_finite("re-centring", o..o + 2)?;
        Ok(true)
    }
}
