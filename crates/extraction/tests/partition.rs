//! Property tests: whatever the scan, every beam ends up in exactly one place (a segment, a
//! rejected piece, or rejected with a reason), the pieces are contiguous runs of the scan, and
//! each segment was fitted to exactly its own points. This is the "points lost or counted
//! twice at split boundaries" failure mode of public extractors, tested on random input.

use std::collections::HashMap;

use nalgebra::Vector2;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use segslam_extraction::{BeamLabel, BeamRejection, Extraction, ExtractionConfig, Extractor};
use segslam_geometry::{LaserScan, Pose2};
use segslam_sim::{LaserConfig, take_scan, worlds};

/// The checks, for any scan and its extraction.
fn check_partition(scan: &LaserScan, ex: &Extraction) {
    let d = &ex.diagnostics;
    let n = scan.ranges.len();
    assert_eq!(d.labels.len(), n);
    let in_segments: usize = ex.segments.iter().map(|s| s.num_points).sum();
    let in_pieces: usize = d.rejected_pieces.iter().map(|p| p.num_points).sum();
    assert_eq!(
        in_segments + in_pieces + d.rejected_beams.total(),
        n,
        "beams lost or counted twice"
    );
    if d.malformed.is_some() {
        return;
    }
    // Rejections agree with the readings.
    for (i, l) in d.labels.iter().enumerate() {
        let r = scan.ranges[i];
        if let BeamLabel::Rejected(why) = l {
            let expected = match *why {
                BeamRejection::NotANumber => r.is_nan(),
                BeamRejection::NoReturn => r == f64::INFINITY || r >= scan.range_max,
                BeamRejection::TooClose => r == f64::NEG_INFINITY || r <= 0.0 || r < scan.range_min,
                BeamRejection::Duplicate => scan.is_valid_range(r),
                BeamRejection::BeyondTrustedRange | BeamRejection::Malformed => false,
            };
            assert!(expected, "beam {i} (range {r}) rejected as {why:?}");
        } else {
            assert!(scan.is_valid_range(r), "beam {i} (range {r}) used");
        }
    }
    // The points in processing order: by angle (stable), rejected beams left out.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| scan.angles[a].total_cmp(&scan.angles[b]));
    let seq: Vec<(usize, BeamLabel)> = order
        .iter()
        .map(|&i| (i, d.labels[i]))
        .filter(|(_, l)| !matches!(l, BeamLabel::Rejected(_)))
        .collect();
    let m = seq.len();
    assert_eq!(m, d.num_points);
    // Every segment and rejected piece is one contiguous run (circularly, for a 360° scan).
    let mut runs: HashMap<BeamLabel, (usize, usize)> = HashMap::new(); // label -> (count, starts)
    for k in 0..m {
        let entry = runs.entry(seq[k].1).or_insert((0, 0));
        entry.0 += 1;
        let prev = if k > 0 {
            Some(seq[k - 1].1)
        } else if d.full_circle {
            Some(seq[m - 1].1)
        } else {
            None
        };
        if prev != Some(seq[k].1) {
            entry.1 += 1;
        }
    }
    for (label, (count, starts)) in &runs {
        assert!(*starts == 1 || (*starts == 0 && *count == m), "{label:?} is {starts} runs");
        match *label {
            BeamLabel::Segment(j) => assert_eq!(ex.segments[j].num_points, *count),
            BeamLabel::RejectedPiece(j) => assert_eq!(d.rejected_pieces[j].num_points, *count),
            BeamLabel::Rejected(_) => unreachable!("filtered out"),
        }
    }
    assert_eq!(
        runs.keys().filter(|l| matches!(l, BeamLabel::Segment(_))).count(),
        ex.segments.len()
    );
    // Each segment was fitted to exactly its points: their centroid lies on its line and
    // their projections span its extent; its first and last beams bound the run.
    for (j, seg) in ex.segments.iter().enumerate() {
        let beams: Vec<usize> =
            seq.iter().filter(|(_, l)| *l == BeamLabel::Segment(j)).map(|(i, _)| *i).collect();
        let points: Vec<Vector2<f64>> = beams
            .iter()
            .map(|&i| scan.robot_from_sensor.transform_point(&scan.point(i).expect("valid")))
            .collect();
        let centroid = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
        let scale = 1.0 + centroid.norm();
        assert!(
            seg.segment.offset_of(&centroid).abs() < 1e-9 * scale,
            "segment {j}: centroid off its line"
        );
        let (lo, hi) = points
            .iter()
            .map(|p| seg.segment.coordinate_of(p))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| (a.min(t), b.max(t)));
        let tol = 1e-6 * (scale + seg.segment.length());
        assert!(
            (lo - seg.segment.start()).abs() < tol && (hi - seg.segment.end()).abs() < tol,
            "segment {j}: extent"
        );
        assert!(beams.contains(&seg.first_beam) && beams.contains(&seg.last_beam));
    }
}

/// A reading: mostly from a few straight walls (so that there are segments), sometimes
/// garbage.
fn reading() -> impl Strategy<Value = u8> {
    0u8..100
}

prop_compose! {
    fn raw_scan()(
        n in 0usize..420,
        fov_deg in 10.0f64..360.0,
        full in any::<bool>(),
        walls in prop::collection::vec((0.5f64..8.0, -3.2f64..3.2), 1..6),
        kinds in prop::collection::vec(reading(), 420),
        noise in prop::collection::vec(-0.02f64..0.02, 420),
        shuffle in any::<bool>(),
        doubled in any::<bool>(),
        sensor in (-0.5f64..0.5, -0.5f64..0.5, -3.2f64..3.2),
    ) -> LaserScan {
        let fov = if full { std::f64::consts::TAU } else { fov_deg.to_radians() };
        let inc = if n > 0 { fov / n as f64 } else { 0.01 };
        let mut angles: Vec<f64> = (0..n).map(|i| -0.5 * fov + i as f64 * inc).collect();
        let mut ranges: Vec<f64> = (0..n)
            .map(|i| {
                let (rho, alpha) = walls[i * walls.len() / n.max(1)];
                let c = (angles[i] - alpha).cos();
                let wall = if c > 0.05 { rho / c } else { 25.0 };
                match kinds[i] {
                    0 => f64::NAN,
                    1 => f64::INFINITY,
                    2 => f64::NEG_INFINITY,
                    3 => 0.0,
                    4 => -1.0,
                    5 => 30.0,
                    6..=8 => 0.3 + 10.0 * kinds[(i + 1) % 420] as f64 / 100.0,
                    _ => (wall + noise[i]).min(29.0),
                }
            })
            .collect();
        if doubled {
            let a: Vec<f64> = angles.iter().flat_map(|a| [*a, *a]).collect();
            let r: Vec<f64> = ranges.iter().flat_map(|r| [*r, *r]).collect();
            angles = a;
            ranges = r;
        }
        if shuffle && angles.len() > 1 {
            // A deterministic shuffle (reversal of halves): angles are not sorted.
            let h = angles.len() / 2;
            angles.rotate_left(h);
            ranges.rotate_left(h);
        }
        LaserScan::new(0.0, angles, ranges, 0.05, 30.0, Pose2::new(sensor.0, sensor.1, sensor.2))
            .expect("valid structure")
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_scans_partition_their_beams(scan in raw_scan(), preset in 0usize..3) {
        let config = [ExtractionConfig::for_180_beams(), ExtractionConfig::for_360_beams(), ExtractionConfig::for_720_beams()][preset];
        let ex = Extractor::new(config).expect("preset").extract(&scan);
        check_partition(&scan, &ex);
    }

    #[test]
    fn simulated_scans_partition_their_beams(
        x in 0.5f64..19.5, y in 0.5f64..13.5, heading in -3.2f64..3.2, seed in any::<u64>(), beams in 0usize..3,
    ) {
        let world = worlds::builtin("office").expect("world");
        let laser = [LaserConfig::beams_180(), LaserConfig::beams_361(), LaserConfig::beams_720()][beams];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = take_scan(&laser, &world, &Pose2::new(x, y, heading), 0.0, &mut rng).expect("scan");
        let ex = Extractor::new(ExtractionConfig::for_beam_count(laser.num_beams)).expect("preset").extract(&s.scan);
        check_partition(&s.scan, &ex);
    }
}
