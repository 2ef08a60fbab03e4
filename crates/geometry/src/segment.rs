//! Segments carried in their own frame, and the queries on them that association and the
//! geometric map update need.

use std::f64::consts::PI;

use nalgebra::Vector2;
use parry2d_f64::math::Vector as PVec;
use parry2d_f64::query::closest_points::closest_points_segment_segment_2d;
use parry2d_f64::shape::{Segment as PSegment, SegmentPointLocation};
use parry2d_f64::utils::{SegmentsIntersection, segments_intersection2d};
use serde::{Deserialize, Serialize};

use crate::{GeometryError, Pose2};

/// A 2D segment carried in its own frame.
///
/// `frame` is the location of the segment's frame S in a parent frame (the world for a map
/// segment, the robot for an observation). S's x axis runs along the segment and its origin
/// lies on the supporting line; the segment covers `start ≤ x ≤ end` along that axis. This is
/// the SPMap convention: the perturbation of a segment is `(dy, dθ)` of S, and `start`/`end`
/// are geometric information kept outside the filter.
///
/// Invariant: `start ≤ end`, both finite, `frame` finite (checked by every constructor,
/// including deserialisation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SegmentRepr")]
pub struct Segment {
    frame: Pose2,
    start: f64,
    end: f64,
}

#[derive(Deserialize)]
struct SegmentRepr {
    frame: Pose2,
    start: f64,
    end: f64,
}

impl TryFrom<SegmentRepr> for Segment {
    type Error = GeometryError;
    fn try_from(r: SegmentRepr) -> Result<Self, Self::Error> {
        Segment::new(r.frame, r.start, r.end)
    }
}

/// The intersection of two segments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SegmentIntersection {
    /// They do not meet.
    None,
    /// They meet at one point (crossing, or touching at an endpoint).
    Point(Vector2<f64>),
    /// They are colinear and share a stretch from the first point to the second.
    Overlap(Vector2<f64>, Vector2<f64>),
}

#[inline]
fn to_parry(p: &Vector2<f64>) -> PVec {
    PVec::new(p.x, p.y)
}

#[inline]
fn from_parry(p: PVec) -> Vector2<f64> {
    Vector2::new(p.x, p.y)
}

fn point_at(seg: &PSegment, loc: &SegmentPointLocation) -> Vector2<f64> {
    from_parry(seg.point_at(loc))
}

fn check_finite(what: &'static str, value: f64) -> Result<(), GeometryError> {
    if value.is_finite() { Ok(()) } else { Err(GeometryError::NonFinite { what, value }) }
}

impl Segment {
    /// A segment in frame `frame` covering `[min(a, b), max(a, b)]` along its x axis.
    /// A zero-length segment (`a == b`) is allowed: its direction is the frame's.
    ///
    /// # Errors
    /// [`GeometryError::NonFinite`] if any value is NaN or infinite.
    pub fn new(frame: Pose2, a: f64, b: f64) -> Result<Self, GeometryError> {
        check_finite("segment frame x", frame.x)?;
        check_finite("segment frame y", frame.y)?;
        check_finite("segment frame theta", frame.theta)?;
        check_finite("segment start", a)?;
        check_finite("segment end", b)?;
        Ok(Self { frame, start: a.min(b), end: a.max(b) })
    }

    /// The segment from `a` to `b`, with its frame at the midpoint and its x axis pointing
    /// from `a` to `b`.
    ///
    /// # Errors
    /// [`GeometryError::DegenerateSegment`] if `a == b` (no direction); `NonFinite` for NaN.
    pub fn from_endpoints(a: Vector2<f64>, b: Vector2<f64>) -> Result<Self, GeometryError> {
        for v in [a.x, a.y, b.x, b.y] {
            check_finite("segment endpoint", v)?;
        }
        let d = b - a;
        let length = d.norm();
        if length == 0.0 {
            return Err(GeometryError::DegenerateSegment { x: a.x, y: a.y });
        }
        let mid = (a + b) * 0.5;
        let frame = Pose2::new(mid.x, mid.y, d.y.atan2(d.x));
        Ok(Self { frame, start: -0.5 * length, end: 0.5 * length })
    }

    /// The location of the segment's frame in its parent frame.
    #[inline]
    #[must_use]
    pub fn frame(&self) -> Pose2 {
        self.frame
    }

    /// Lower end of the extent along the frame's x axis (m).
    #[inline]
    #[must_use]
    pub fn start(&self) -> f64 {
        self.start
    }

    /// Upper end of the extent along the frame's x axis (m).
    #[inline]
    #[must_use]
    pub fn end(&self) -> f64 {
        self.end
    }

    /// Length (m).
    #[inline]
    #[must_use]
    pub fn length(&self) -> f64 {
        self.end - self.start
    }

    /// Unit direction of the frame's x axis in the parent frame.
    #[inline]
    #[must_use]
    pub fn direction(&self) -> Vector2<f64> {
        let (s, c) = self.frame.theta.sin_cos();
        Vector2::new(c, s)
    }

    /// Unit normal (the frame's y axis) in the parent frame.
    #[inline]
    #[must_use]
    pub fn normal(&self) -> Vector2<f64> {
        let (s, c) = self.frame.theta.sin_cos();
        Vector2::new(-s, c)
    }

    /// The point at coordinate `t` along the segment's axis, in the parent frame.
    #[inline]
    #[must_use]
    pub fn point_at(&self, t: f64) -> Vector2<f64> {
        self.frame.translation() + self.direction() * t
    }

    /// Both endpoints in the parent frame, `[at start, at end]`.
    #[inline]
    #[must_use]
    pub fn endpoints(&self) -> [Vector2<f64>; 2] {
        [self.point_at(self.start), self.point_at(self.end)]
    }

    /// The midpoint in the parent frame.
    #[inline]
    #[must_use]
    pub fn midpoint(&self) -> Vector2<f64> {
        self.point_at(0.5 * (self.start + self.end))
    }

    /// Coordinate of the orthogonal projection of `p` (parent frame) along the axis.
    #[inline]
    #[must_use]
    pub fn coordinate_of(&self, p: &Vector2<f64>) -> f64 {
        (p - self.frame.translation()).dot(&self.direction())
    }

    /// Signed distance of `p` (parent frame) from the supporting line, positive on the side
    /// of the frame's y axis.
    #[inline]
    #[must_use]
    pub fn offset_of(&self, p: &Vector2<f64>) -> f64 {
        (p - self.frame.translation()).dot(&self.normal())
    }

    /// Orthogonal projection of `p` onto the supporting (infinite) line.
    #[inline]
    #[must_use]
    pub fn project(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.point_at(self.coordinate_of(p))
    }

    /// The point of the segment closest to `p`.
    #[inline]
    #[must_use]
    pub fn closest_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        self.point_at(self.coordinate_of(p).clamp(self.start, self.end))
    }

    /// Distance from `p` to the segment (not the line).
    #[inline]
    #[must_use]
    pub fn distance_to_point(&self, p: &Vector2<f64>) -> f64 {
        (p - self.closest_point(p)).norm()
    }

    /// Grows the extent so that it covers the projections of `points` (parent frame). The
    /// extent never shrinks: this is the geometric update of a map segment with the endpoints
    /// of an observation paired with it. Non-finite points are ignored.
    pub fn extend_to_include<'a>(&mut self, points: impl IntoIterator<Item = &'a Vector2<f64>>) {
        for p in points {
            let t = self.coordinate_of(p);
            if t.is_finite() {
                self.start = self.start.min(t);
                self.end = self.end.max(t);
            }
        }
    }

    /// This segment with its extent grown to cover the projected endpoints of `other`
    /// (same parent frame).
    #[must_use]
    pub fn extended_with(&self, other: &Segment) -> Segment {
        let mut s = *self;
        s.extend_to_include(other.endpoints().iter());
        s
    }

    /// The same segment with its frame turned by π (x axis reversed). Same points.
    #[must_use]
    pub fn flipped(&self) -> Segment {
        Segment {
            frame: self.frame.compose(&Pose2::new(0.0, 0.0, PI)),
            start: -self.end,
            end: -self.start,
        }
    }

    /// The same segment with its frame origin slid along the axis to the midpoint.
    /// Returns it with the slide `t` (the new origin is at old coordinate `t`): the frame
    /// change is `(t, 0, 0)`, whose perturbation Jacobian is
    /// [`FeatureKind::Segment.self_binding`](crate::FeatureKind::self_binding).
    #[must_use]
    pub fn recentered(&self) -> (Segment, f64) {
        let t = 0.5 * (self.start + self.end);
        let half = 0.5 * self.length();
        (
            Segment {
                frame: self.frame.compose(&Pose2::new(t, 0.0, 0.0)),
                start: -half,
                end: half,
            },
            t,
        )
    }

    /// The same segment with its frame replaced by `frame` (same points when `frame`
    /// lies on the supporting line with the same or opposite direction; in general the
    /// endpoints are projected onto the new axis).
    #[must_use]
    pub fn reframed(&self, frame: Pose2) -> Segment {
        let [a, b] = self.endpoints();
        let mut s = Segment { frame, start: 0.0, end: 0.0 };
        let (ta, tb) = (s.coordinate_of(&a), s.coordinate_of(&b));
        s.start = ta.min(tb);
        s.end = ta.max(tb);
        s
    }

    /// The segment expressed in another parent frame: `new_parent_from_parent` is the
    /// location of the current parent in the new one (e.g. `world_from_robot` takes an
    /// observed segment to the world).
    #[must_use]
    pub fn in_frame(&self, new_parent_from_parent: &Pose2) -> Segment {
        Segment { frame: new_parent_from_parent.compose(&self.frame), ..*self }
    }

    /// The stretch of this segment's axis that `other` (same parent frame) covers when its
    /// endpoints are projected orthogonally onto it, intersected with this segment's extent
    /// widened by `margin` at each end. `Some((t0, t1))` (coordinates along this segment,
    /// `t0 ≤ t1`) when they overlap; `None` when the gap is larger than `margin`.
    #[must_use]
    pub fn longitudinal_overlap(&self, other: &Segment, margin: f64) -> Option<(f64, f64)> {
        let [a, b] = other.endpoints();
        let (ta, tb) = (self.coordinate_of(&a), self.coordinate_of(&b));
        let lo = ta.min(tb).max(self.start - margin);
        let hi = ta.max(tb).min(self.end + margin);
        (lo <= hi).then_some((lo, hi))
    }

    /// True when [`longitudinal_overlap`](Self::longitudinal_overlap) is not `None`: the test
    /// that an observed segment (brought to the map's frame with [`in_frame`](Self::in_frame))
    /// overlaps a map segment's extent.
    #[inline]
    #[must_use]
    pub fn overlaps(&self, other: &Segment, margin: f64) -> bool {
        self.longitudinal_overlap(other, margin).is_some()
    }

    fn to_parry(self) -> PSegment {
        let [a, b] = self.endpoints();
        PSegment::new(to_parry(&a), to_parry(&b))
    }

    /// Closest points between the two segments (same parent frame), on `self` then on
    /// `other` (parry2d-f64).
    #[must_use]
    pub fn closest_points(&self, other: &Segment) -> (Vector2<f64>, Vector2<f64>) {
        let (s1, s2) = (self.to_parry(), other.to_parry());
        let (l1, l2) = closest_points_segment_segment_2d((&s1.a, &s1.b), (&s2.a, &s2.b));
        (point_at(&s1, &l1), point_at(&s2, &l2))
    }

    /// Distance between the two segments (same parent frame).
    #[must_use]
    pub fn distance_to(&self, other: &Segment) -> f64 {
        let (p, q) = self.closest_points(other);
        (p - q).norm()
    }

    /// The intersection of two segments (same parent frame), with parry2d-f64's
    /// `segments_intersection2d`. Touching within `1e-9 × (1 + scale)` counts as meeting,
    /// so that rounding does not lose a contact at an endpoint.
    #[must_use]
    pub fn intersection(&self, other: &Segment) -> SegmentIntersection {
        let (s1, s2) = (self.to_parry(), other.to_parry());
        let scale = 1.0
            + [s1.a, s1.b, s2.a, s2.b].iter().map(|p| p.x.abs().max(p.y.abs())).fold(0.0, f64::max);
        let eps = 1e-9 * scale;
        match segments_intersection2d(s1.a, s1.b, s2.a, s2.b, eps * scale) {
            Some(SegmentsIntersection::Point { loc1, .. }) => {
                SegmentIntersection::Point(point_at(&s1, &loc1))
            }
            Some(SegmentsIntersection::Segment { first_loc1, second_loc1, .. }) => {
                let (p, q) = (point_at(&s1, &first_loc1), point_at(&s1, &second_loc1));
                if (p - q).norm() <= eps {
                    SegmentIntersection::Point(p)
                } else {
                    SegmentIntersection::Overlap(p, q)
                }
            }
            None => {
                let (p, q) = self.closest_points(other);
                if (p - q).norm() <= eps {
                    SegmentIntersection::Point((p + q) * 0.5)
                } else {
                    SegmentIntersection::None
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "exact values are what these tests check")]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    fn seg(a: (f64, f64), b: (f64, f64)) -> Segment {
        Segment::from_endpoints(v(a.0, a.1), v(b.0, b.1)).expect("valid segment")
    }

    fn close(a: Vector2<f64>, b: Vector2<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    #[test]
    fn endpoints_length_midpoint() {
        let s = seg((1.0, 1.0), (4.0, 5.0));
        assert!((s.length() - 5.0).abs() < 1e-12);
        assert!(close(s.midpoint(), v(2.5, 3.0)));
        let [a, b] = s.endpoints();
        assert!(close(a, v(1.0, 1.0)) && close(b, v(4.0, 5.0)));
        assert!((s.frame().theta - (4.0f64).atan2(3.0)).abs() < 1e-12);
    }

    #[test]
    fn zero_length_is_an_error_from_endpoints_but_allowed_in_a_frame() {
        let e = Segment::from_endpoints(v(1.0, 2.0), v(1.0, 2.0));
        assert_eq!(e, Err(GeometryError::DegenerateSegment { x: 1.0, y: 2.0 }));
        let p = Segment::new(Pose2::new(1.0, 2.0, 0.3), 0.5, 0.5).expect("point segment");
        assert_eq!(p.length(), 0.0);
        // A zero-length segment on another one intersects it at that point.
        let q = p.point_at(0.5);
        let other = Segment::from_endpoints(q - p.normal(), q + p.normal()).expect("ok");
        assert_eq!(p.intersection(&other), SegmentIntersection::Point(q));
        assert!(p.distance_to(&other) < 1e-12);
        // and misses one that passes by.
        let far = Segment::from_endpoints(q + p.normal(), q + 2.0 * p.normal()).expect("ok");
        assert_eq!(p.intersection(&far), SegmentIntersection::None);
        assert!((p.distance_to(&far) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn nan_is_rejected() {
        assert!(matches!(
            Segment::from_endpoints(v(f64::NAN, 0.0), v(1.0, 0.0)),
            Err(GeometryError::NonFinite { .. })
        ));
        assert!(Segment::new(Pose2::IDENTITY, 0.0, f64::INFINITY).is_err());
    }

    #[test]
    fn new_sorts_the_extent() {
        let s = Segment::new(Pose2::IDENTITY, 3.0, -1.0).expect("ok");
        assert_eq!((s.start(), s.end()), (-1.0, 3.0));
    }

    #[test]
    fn projection_and_offset() {
        // Horizontal segment (angle exactly 0).
        let s = seg((0.0, 0.0), (2.0, 0.0));
        assert_eq!(s.frame().theta, 0.0);
        let p = v(0.5, 3.0);
        assert!(close(s.project(&p), v(0.5, 0.0)));
        assert!((s.offset_of(&p) - 3.0).abs() < 1e-12);
        assert!(close(s.closest_point(&v(5.0, 1.0)), v(2.0, 0.0)));
        // Vertical segment (angle exactly π/2): no division by tan or sin anywhere.
        let s = seg((1.0, 0.0), (1.0, 2.0));
        assert!((s.frame().theta - FRAC_PI_2).abs() < 1e-15);
        assert!(close(s.project(&v(-3.0, 0.5)), v(1.0, 0.5)));
        assert!((s.offset_of(&v(-3.0, 0.5)) - 4.0).abs() < 1e-12);
        // Angle exactly π.
        let s = seg((2.0, 0.0), (0.0, 0.0));
        assert!((s.frame().theta - PI).abs() < 1e-15);
        assert!(close(s.project(&v(0.5, 3.0)), v(0.5, 0.0)));
        assert!((s.offset_of(&v(0.5, 3.0)) + 3.0).abs() < 1e-12);
    }

    #[test]
    fn extent_only_grows() {
        let mut s = seg((0.0, 0.0), (2.0, 0.0));
        s.extend_to_include([v(1.0, 0.1), v(3.0, -0.2)].iter());
        assert!(close(s.endpoints()[0], v(0.0, 0.0)));
        assert!(close(s.endpoints()[1], v(3.0, 0.0)));
        let t = s.extended_with(&seg((-1.0, 0.05), (0.5, 0.0)));
        assert!(close(t.endpoints()[0], v(-1.0, 0.0)));
        s.extend_to_include([v(f64::NAN, 0.0)].iter());
        assert!(s.length().is_finite());
    }

    #[test]
    fn flip_and_recenter_keep_the_points() {
        let s = Segment::new(Pose2::new(1.0, 1.0, 0.4), 0.5, 2.5).expect("ok");
        let f = s.flipped();
        let [a, b] = s.endpoints();
        let [fa, fb] = f.endpoints();
        assert!(close(a, fb) && close(b, fa));
        let (r, t) = s.recentered();
        assert!((t - 1.5).abs() < 1e-12);
        assert!((r.start() + 1.0).abs() < 1e-12 && (r.end() - 1.0).abs() < 1e-12);
        assert!(close(r.endpoints()[0], a) && close(r.endpoints()[1], b));
        let g = s.reframed(Pose2::new(1.0, 1.0, 0.4 + PI));
        assert!(close(g.endpoints()[0], b) && close(g.endpoints()[1], a));
    }

    #[test]
    fn in_frame_moves_the_points() {
        let robot_from_seg = seg((1.0, 0.0), (1.0, 1.0));
        let world_from_robot = Pose2::new(2.0, 0.0, FRAC_PI_2);
        let w = robot_from_seg.in_frame(&world_from_robot);
        assert!(close(w.endpoints()[0], v(2.0, 1.0)));
        assert!(close(w.endpoints()[1], v(1.0, 1.0)));
    }

    #[test]
    fn overlap_with_margin() {
        // Coordinates are along the segment's own frame, whose origin is the midpoint (1, 0).
        let s = seg((0.0, 0.0), (2.0, 0.0));
        assert_eq!(s.longitudinal_overlap(&seg((1.0, 0.5), (3.0, 0.5)), 0.0), Some((0.0, 1.0)));
        // Disjoint along the line: 0.5 m gap.
        let far = seg((2.5, 0.0), (4.0, 0.0));
        assert!(!s.overlaps(&far, 0.4));
        assert!(s.overlaps(&far, 0.6));
        // Touching at an endpoint overlaps in a single coordinate.
        let touch = seg((2.0, 0.0), (3.0, 0.0));
        assert_eq!(s.longitudinal_overlap(&touch, 0.0), Some((1.0, 1.0)));
        // A perpendicular segment projects to a point.
        let perp = seg((1.0, 1.0), (1.0, 2.0));
        let (t0, t1) = s.longitudinal_overlap(&perp, 0.0).expect("overlap");
        assert!(t0.abs() < 1e-12 && t1.abs() < 1e-12);
        // Opposite directions do not matter.
        assert!(s.overlaps(&seg((1.5, 0.0), (0.5, 0.0)), 0.0));
    }

    #[test]
    fn intersections() {
        // Crossing at right angles.
        let a = seg((0.0, 0.0), (2.0, 0.0));
        let b = seg((1.0, -1.0), (1.0, 1.0));
        match a.intersection(&b) {
            SegmentIntersection::Point(p) => assert!(close(p, v(1.0, 0.0))),
            other => panic!("expected a point, got {other:?}"),
        }
        // Parallel, apart.
        assert_eq!(a.intersection(&seg((0.0, 1.0), (2.0, 1.0))), SegmentIntersection::None);
        // Colinear and disjoint.
        assert_eq!(a.intersection(&seg((3.0, 0.0), (4.0, 0.0))), SegmentIntersection::None);
        // Colinear, overlapping from 1 to 2.
        match a.intersection(&seg((1.0, 0.0), (5.0, 0.0))) {
            SegmentIntersection::Overlap(p, q) => {
                let (lo, hi) = if p.x < q.x { (p, q) } else { (q, p) };
                assert!(close(lo, v(1.0, 0.0)) && close(hi, v(2.0, 0.0)));
            }
            other => panic!("expected an overlap, got {other:?}"),
        }
        // Colinear, touching at an endpoint.
        match a.intersection(&seg((2.0, 0.0), (3.0, 0.0))) {
            SegmentIntersection::Point(p) => assert!(close(p, v(2.0, 0.0))),
            other => panic!("expected a point, got {other:?}"),
        }
        // Touching at an endpoint at an angle (a T at the end), with awkward numbers.
        let c = seg((0.1, 0.3), (0.7, 0.9));
        let d = seg((0.7, 0.9), (1.3, -0.2));
        match c.intersection(&d) {
            SegmentIntersection::Point(p) => assert!(close(p, v(0.7, 0.9))),
            other => panic!("expected a point, got {other:?}"),
        }
        // Non-crossing segments whose lines cross.
        assert_eq!(a.intersection(&seg((3.0, -1.0), (3.0, 1.0))), SegmentIntersection::None);
        // Angle exactly π against angle exactly 0, colinear: the shared stretch.
        let rev = seg((1.5, 0.0), (0.5, 0.0));
        assert!(matches!(a.intersection(&rev), SegmentIntersection::Overlap(..)));
    }

    #[test]
    fn distance_between_segments() {
        let a = seg((0.0, 0.0), (2.0, 0.0));
        assert!((a.distance_to(&seg((3.0, 1.0), (3.0, 2.0))) - 2f64.sqrt()).abs() < 1e-12);
        assert!((a.distance_to(&seg((0.0, 0.5), (2.0, 0.5))) - 0.5).abs() < 1e-12);
        assert!(a.distance_to(&seg((1.0, -1.0), (1.0, 1.0))) < 1e-12);
    }

    #[test]
    fn serde_round_trip_and_validation() {
        let s = seg((0.0, 0.0), (2.0, 1.0));
        let j = serde_json::to_string(&s).expect("serialise");
        let back: Segment = serde_json::from_str(&j).expect("deserialise");
        assert_eq!(s, back);
        let bad = r#"{"frame":{"x":0.0,"y":0.0,"theta":0.0},"start":2.0,"end":1.0}"#;
        let sorted: Segment = serde_json::from_str(bad).expect("sorted on read");
        assert_eq!((sorted.start(), sorted.end()), (1.0, 2.0));
    }
}
