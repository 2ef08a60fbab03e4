//! The failure modes that public line extractors are known for (from their issue trackers),
//! each tested: lines cut in two at the seam of a 360° scan, endpoint formulas that divide by
//! `tan` or `sin` of the line angle, points lost or counted twice at split boundaries; and the
//! frame conventions of the output.

use std::collections::HashMap;
use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use segslam_extraction::{BeamLabel, Extraction, ExtractionConfig, Extractor, PieceRejection};
use segslam_geometry::Pose2;
use segslam_sim::{LaserConfig, SimulatedBeams, World, take_scan};

fn room(doors: bool) -> World {
    // A 10 x 8 m room; with `doors`, a 1 m gap in the north wall opening onto nothing.
    let json = if doors {
        r#"{"name": "room", "walls": [[[-2, 4], [-5, 4], [-5, -4], [5, -4], [5, 4], [-1, 4]]]}"#
    } else {
        r#"{"name": "room", "walls": [[[-5, -4], [5, -4], [5, 4], [-5, 4], [-5, -4]]]}"#
    };
    World::from_json_str(json).expect("valid world")
}

fn scan(world: &World, laser: &LaserConfig, pose: &Pose2, seed: u64) -> SimulatedBeams {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    take_scan(laser, world, pose, 0.0, &mut rng).expect("scan")
}

/// The world segment most of each segment's beams hit.
fn walls_of(ex: &Extraction, s: &SimulatedBeams) -> Vec<usize> {
    (0..ex.segments.len())
        .map(|j| {
            let mut counts = HashMap::new();
            for (b, l) in ex.diagnostics.labels.iter().enumerate() {
                if *l == BeamLabel::Segment(j) {
                    *counts.entry(s.hits[b].expect("valid beams hit")).or_insert(0usize) += 1;
                }
            }
            counts.into_iter().max_by_key(|(w, c)| (*c, usize::MAX - w)).expect("points").0
        })
        .collect()
}

/// A full-circle scanner whose seam (beams 0 and 719, at ±180°) lies across a wall: for 72
/// headings, every wall of the room is one segment, also the one the seam crosses, with and
/// without a breakpoint elsewhere (a door), and when the seam falls on a corner.
#[test]
fn a_360_scan_does_not_cut_a_line_at_its_seam() {
    let laser = LaserConfig::beams_720();
    let extractor = Extractor::new(ExtractionConfig::for_720_beams()).expect("preset");
    for doors in [false, true] {
        let world = room(doors);
        let mut wrapped = 0;
        for k in 0..72 {
            let heading = -PI + k as f64 * 5f64.to_radians();
            let pose = Pose2::new(0.7, -0.4, heading);
            let s = scan(&world, &laser, &pose, k);
            let ex = extractor.extract(&s.scan);
            assert!(ex.diagnostics.full_circle);
            assert_eq!(ex.diagnostics.closed_contour, !doors, "heading {heading}");
            let walls = walls_of(&ex, &s);
            let mut per_wall = HashMap::new();
            for w in &walls {
                *per_wall.entry(*w).or_insert(0) += 1;
            }
            let expected = world.segments().len();
            assert_eq!(per_wall.len(), expected, "heading {heading}: walls {walls:?}");
            assert!(
                per_wall.values().all(|c| *c == 1),
                "heading {heading}: a wall cut in two: {walls:?}"
            );
            wrapped += ex.segments.iter().filter(|s| s.first_beam > s.last_beam).count();
        }
        // The seam lies across a wall for most headings: those segments wrap around it.
        assert!(wrapped > 50, "only {wrapped} segments across the seam");
    }
}

/// Walls at exactly 0, π/2, π and −π/2 in the sensor frame (the endpoint formulas of some
/// extractors divide by `tan θ` or `sin θ` there): noise-free endpoints are the extreme hit
/// points, to 1e-9.
#[test]
fn endpoints_of_axis_aligned_walls_are_exact() {
    let laser = LaserConfig { range_sigma: 0.0, ..LaserConfig::beams_720() };
    // Noise-free data: tell the extractor (its bias correction assumes the configured noise).
    let config = ExtractionConfig { range_sigma: 1e-7, ..ExtractionConfig::for_720_beams() };
    let extractor = Extractor::new(config).expect("valid");
    let world = room(false);
    for heading in [0.0, FRAC_PI_2, PI, -FRAC_PI_2] {
        let pose = Pose2::new(0.5, 0.3, heading);
        let s = scan(&world, &laser, &pose, 1);
        let ex = extractor.extract(&s.scan);
        assert_eq!(ex.segments.len(), 4);
        for (j, seg) in ex.segments.iter().enumerate() {
            let theta = seg.segment.frame().theta;
            let axis = (theta / FRAC_PI_2).round() * FRAC_PI_2;
            assert!((theta - axis).abs() < 1e-12, "angle {theta} is not on an axis");
            // The extreme points of the segment (in scan order: its first and last beams).
            let beams: Vec<usize> = (0..s.hits.len())
                .filter(|b| ex.diagnostics.labels[*b] == BeamLabel::Segment(j))
                .collect();
            let p = |b: usize| seg_point(&s, b);
            let along = |q: Vector2<f64>| seg.segment.coordinate_of(&q);
            let (lo, hi) = beams
                .iter()
                .map(|b| along(p(*b)))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| (a.min(t), b.max(t)));
            let [a, b] = seg.segment.endpoints();
            assert!(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite());
            assert!((along(a) - lo).abs() < 1e-9 && (along(b) - hi).abs() < 1e-9);
            for q in [a, b] {
                assert!(seg.segment.offset_of(&q).abs() < 1e-9);
                let extreme =
                    beams.iter().map(|b| (p(*b) - q).norm()).fold(f64::INFINITY, f64::min);
                assert!(extreme < 1e-9, "endpoint {q:?} is {extreme} from the nearest point");
            }
        }
    }
}

/// A beam's point in the robot frame.
fn seg_point(s: &SimulatedBeams, b: usize) -> Vector2<f64> {
    s.scan.robot_from_sensor.transform_point(&s.scan.point(b).expect("valid"))
}

/// At a corner the split leaves every point in exactly one place: one of the two segments,
/// or a one-point piece of its own (a corner point that fits both lines, or an end point that
/// fits neither); the two walls give two segments, which reach the corner.
#[test]
fn corners_lose_no_point_and_count_none_twice() {
    let world = World::from_json_str(r#"{"name": "l", "walls": [[[4, -6], [4, 3], [-6, 3]]]}"#)
        .expect("valid");
    let laser = LaserConfig { robot_from_sensor: Pose2::IDENTITY, ..LaserConfig::beams_361() };
    let extractor = Extractor::new(ExtractionConfig::for_360_beams()).expect("preset");
    let corner = Vector2::new(4.0, 3.0);
    let mut corner_points = 0;
    for k in 0..200 {
        let pose = Pose2::new(0.01 * k as f64, -0.02 * k as f64, 0.6 + 0.002 * k as f64);
        let s = scan(&world, &laser, &pose, k);
        let ex = extractor.extract(&s.scan);
        assert_eq!(ex.segments.len(), 2, "pose {pose}: {:?}", ex.diagnostics.rejected_pieces);
        let valid = (0..s.scan.len()).filter(|i| s.scan.point(*i).is_some()).count();
        let in_segments: usize = ex.segments.iter().map(|s| s.num_points).sum();
        let left_out = &ex.diagnostics.rejected_pieces;
        assert!(left_out.iter().all(|p| {
            p.num_points == 1
                && matches!(p.reason, PieceRejection::CornerPoint | PieceRejection::Outlier)
        }));
        assert_eq!(in_segments + left_out.len(), valid, "pose {pose}");
        corner_points += left_out.len();
        for (j, seg) in ex.segments.iter().enumerate() {
            let n = ex.diagnostics.labels.iter().filter(|l| **l == BeamLabel::Segment(j)).count();
            assert_eq!(n, seg.num_points);
            // One end reaches the corner: within three point spacings of the wall's points
            // nearest to it (a corner point may be left out, the next point may be the other
            // wall's), plus the noise.
            let c = pose.inverse_transform_point(&corner);
            let mut near: Vec<f64> = (0..s.scan.len())
                .filter(|b| ex.diagnostics.labels[*b] == BeamLabel::Segment(j))
                .map(|b| (seg_point(&s, b) - c).norm())
                .collect();
            near.sort_by(f64::total_cmp);
            let spacing = near[1] - near[0];
            let gap = seg
                .segment
                .endpoints()
                .iter()
                .map(|q| (q - c).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                gap < near[0] + 3.0 * spacing + 0.03,
                "pose {pose}: segment {j} ends {gap:.3} m from the corner"
            );
            assert!(
                near[0] < 4.0 * spacing + 0.05,
                "pose {pose}: segment {j}'s points stop {:.3} m short",
                near[0]
            );
        }
    }
    eprintln!("{corner_points} corner points left out of 200 scans");
}

/// The output frames: the segment frame's y axis points to the sensor's side, the covariance
/// is symmetric positive definite, and the sensor's mounting is applied (here a laser mounted
/// backwards and off-centre).
#[test]
fn segments_are_in_the_robot_frame_facing_the_sensor() {
    let robot_from_sensor = Pose2::new(-0.3, 0.1, PI);
    let laser = LaserConfig { robot_from_sensor, range_sigma: 0.0, ..LaserConfig::beams_361() };
    let config = ExtractionConfig { range_sigma: 1e-7, ..ExtractionConfig::for_360_beams() };
    let extractor = Extractor::new(config).expect("valid");
    let world = room(false);
    let pose = Pose2::new(1.0, 0.5, 0.3);
    let s = scan(&world, &laser, &pose, 3);
    let ex = extractor.extract(&s.scan);
    assert!(ex.segments.len() >= 2);
    let sensor = robot_from_sensor.translation();
    let walls = walls_of(&ex, &s);
    for (seg, wall) in ex.segments.iter().zip(walls) {
        assert!(seg.segment.offset_of(&sensor) > 0.0, "the sensor is not on the y side");
        let c = seg.cov;
        assert!(
            c[(0, 0)] > 0.0 && c[(1, 1)] > 0.0 && c[(0, 0)] * c[(1, 1)] > c[(0, 1)] * c[(1, 0)]
        );
        assert!((c[(0, 1)] - c[(1, 0)]).abs() < 1e-18);
        assert_eq!(seg.observation.robot_from_feature, seg.segment.frame());
        // In the world (through the true robot pose), noise-free: on the true wall.
        let truth = world.segments()[wall].segment;
        for q in seg.segment.in_frame(&pose).endpoints() {
            assert!(
                truth.offset_of(&q).abs() < 1e-9,
                "endpoint off the wall by {}",
                truth.offset_of(&q)
            );
        }
    }
}

/// A laser that sweeps clockwise (a negative angle increment, as a laser mounted upside down
/// reports) gives the same segments with the same frames, directed with the sensor on their
/// left: a wall's face has one direction whatever the laser, which the estimators'
/// one-sided segments rely on (the clustering puts the beams in angular order and the fit
/// directs each line by the sensor's side).
#[test]
fn a_clockwise_sweep_gives_the_same_segment_frames() {
    let laser = LaserConfig { range_sigma: 0.0, ..LaserConfig::beams_361() };
    let config = ExtractionConfig { range_sigma: 1e-7, ..ExtractionConfig::for_360_beams() };
    let extractor = Extractor::new(config).expect("valid");
    let world = room(true);
    for (k, pose) in
        [Pose2::new(1.0, 0.5, 0.3), Pose2::new(-3.0, 2.0, 2.5), Pose2::new(2.0, -2.0, -1.2)]
            .iter()
            .enumerate()
    {
        let s = scan(&world, &laser, pose, k as u64);
        let ccw = extractor.extract(&s.scan);
        let mut angles = s.scan.angles.clone();
        let mut ranges = s.scan.ranges.clone();
        angles.reverse();
        ranges.reverse();
        let reversed = segslam_geometry::LaserScan::new(
            s.scan.timestamp,
            angles,
            ranges,
            s.scan.range_min,
            s.scan.range_max,
            s.scan.robot_from_sensor,
        )
        .expect("valid scan");
        let cw = extractor.extract(&reversed);
        assert!(ccw.segments.len() >= 2, "pose {k}: {} segments", ccw.segments.len());
        assert_eq!(ccw.segments.len(), cw.segments.len(), "pose {k}");
        let sensor = s.scan.robot_from_sensor.translation();
        for a in &ccw.segments {
            let fa = a.segment.frame();
            // Its twin: the segment of the clockwise scan on the same line.
            let b = cw
                .segments
                .iter()
                .find(|b| {
                    let m = fa.translation();
                    b.segment.offset_of(&m).abs() < 1e-6
                        && (b.segment.frame().theta - fa.theta).sin().abs() < 1e-6
                })
                .unwrap_or_else(|| panic!("pose {k}: no twin of {fa:?}"));
            let d = segslam_geometry::angle_diff(b.segment.frame().theta, fa.theta);
            assert!(d.abs() < 1e-6, "pose {k}: the clockwise segment faces the other way");
            assert!(b.segment.offset_of(&sensor) > 0.0 && a.segment.offset_of(&sensor) > 0.0);
        }
    }
}
