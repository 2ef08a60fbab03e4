//! Bad input gives a clear result (no segments, or only the sound ones, and diagnostics that
//! say why), never a panic.

use segslam_extraction::{
    BeamLabel, BeamRejection, ExtractionConfig, ExtractionError, Extractor, PieceRejection,
};
use segslam_geometry::{GeometryError, LaserScan, Pose2};

fn extractor() -> Extractor {
    Extractor::new(ExtractionConfig::for_360_beams()).expect("valid preset")
}

/// 361 beams over 180° looking at the wall y = 2 (the sensor at the origin): beams 203 to
/// 360 see it, the others read no return.
fn wall_scan() -> LaserScan {
    let inc = 0.5f64.to_radians();
    let ranges = (0..361)
        .map(|i| {
            let a = -std::f64::consts::FRAC_PI_2 + i as f64 * inc;
            if a.sin() > 0.2 { 2.0 / a.sin() } else { 30.0 }
        })
        .collect();
    LaserScan::uniform(0.0, -std::f64::consts::FRAC_PI_2, inc, ranges, 0.05, 30.0, Pose2::IDENTITY)
        .expect("valid scan")
}

/// Every beam has one label, and the counts add up.
fn assert_accounted(ex: &segslam_extraction::Extraction) {
    let d = &ex.diagnostics;
    assert_eq!(d.labels.len(), d.num_beams);
    let in_segments: usize = ex.segments.iter().map(|s| s.num_points).sum();
    let in_pieces: usize = d.rejected_pieces.iter().map(|p| p.num_points).sum();
    assert_eq!(in_segments + in_pieces + d.rejected_beams.total(), d.num_beams);
}

#[test]
fn an_empty_scan_gives_nothing() {
    let scan = LaserScan::uniform(0.0, 0.0, 0.01, vec![], 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty());
    assert_eq!(ex.diagnostics.num_beams, 0);
    assert_eq!(ex.diagnostics.malformed, None);
    assert_accounted(&ex);
}

#[test]
fn one_beam_is_a_rejected_piece() {
    let scan =
        LaserScan::uniform(0.0, 0.0, 0.01, vec![2.0], 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty());
    assert_eq!(ex.diagnostics.labels, vec![BeamLabel::RejectedPiece(0)]);
    assert_eq!(ex.diagnostics.rejected_pieces[0].reason, PieceRejection::TooFewPoints);
    assert_accounted(&ex);
}

#[test]
fn all_beams_at_max_range_are_no_returns() {
    let scan = LaserScan::uniform(0.0, -1.5, 0.01, vec![30.0; 300], 0.05, 30.0, Pose2::IDENTITY)
        .expect("ok");
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty());
    assert_eq!(ex.diagnostics.rejected_beams.no_return, 300);
    assert!(
        ex.diagnostics.labels.iter().all(|l| *l == BeamLabel::Rejected(BeamRejection::NoReturn))
    );
    assert_accounted(&ex);
}

#[test]
fn nan_inf_negative_and_out_of_range_readings_are_labelled() {
    let mut scan = wall_scan();
    let clean = extractor().extract(&scan);
    assert_eq!(clean.segments.len(), 1);
    // NaN (erroneous), -inf (too close, REP 117), 0 and negative, below range_min, beyond a
    // trusted range: rejected with their reason; none splits the wall.
    let mid = 280;
    scan.ranges[mid - 40] = f64::NAN;
    scan.ranges[mid - 20] = f64::NEG_INFINITY;
    scan.ranges[mid - 10] = 0.0;
    scan.ranges[mid + 10] = -3.0;
    scan.ranges[mid + 20] = 0.01;
    let ex = extractor().extract(&scan);
    let d = &ex.diagnostics;
    assert_eq!(d.labels[mid - 40], BeamLabel::Rejected(BeamRejection::NotANumber));
    assert_eq!(d.labels[mid - 20], BeamLabel::Rejected(BeamRejection::TooClose));
    assert_eq!(d.labels[mid - 10], BeamLabel::Rejected(BeamRejection::TooClose));
    assert_eq!(d.labels[mid + 10], BeamLabel::Rejected(BeamRejection::TooClose));
    assert_eq!(d.labels[mid + 20], BeamLabel::Rejected(BeamRejection::TooClose));
    assert_eq!((d.rejected_beams.not_a_number, d.rejected_beams.too_close), (1, 4));
    assert_eq!(ex.segments.len(), 1, "unknown readings do not cut the wall");
    assert_eq!(ex.segments[0].num_points, clean.segments[0].num_points - 5);
    assert_accounted(&ex);
    // +inf is a no-return reading: the beam passed through where the wall would be, so it
    // splits the wall in two.
    scan.ranges[mid] = f64::INFINITY;
    let ex = extractor().extract(&scan);
    assert_eq!(ex.diagnostics.labels[mid], BeamLabel::Rejected(BeamRejection::NoReturn));
    assert_eq!(ex.segments.len(), 2);
    assert_accounted(&ex);
    // A trusted range shorter than the wall's distance rejects it all.
    let near = Extractor::new(ExtractionConfig {
        max_range: Some(1.5),
        ..ExtractionConfig::for_360_beams()
    })
    .expect("valid");
    let ex = near.extract(&wall_scan());
    assert!(ex.segments.is_empty());
    assert!(ex.diagnostics.rejected_beams.beyond_trusted_range > 0);
    assert_accounted(&ex);
}

#[test]
fn duplicate_beams_are_used_once() {
    let scan = wall_scan();
    let mut angles = Vec::new();
    let mut ranges = Vec::new();
    for (a, r) in scan.angles.iter().zip(&scan.ranges) {
        angles.extend([*a, *a]);
        ranges.extend([*r, *r]);
    }
    let doubled = LaserScan::new(0.0, angles, ranges, 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let once = extractor().extract(&scan);
    let twice = extractor().extract(&doubled);
    assert_eq!(twice.segments.len(), 1);
    assert_eq!(twice.segments[0].num_points, once.segments[0].num_points);
    assert_eq!(twice.diagnostics.rejected_beams.duplicate, once.segments[0].num_points);
    assert!((twice.segments[0].segment.length() - once.segments[0].segment.length()).abs() < 1e-12);
    assert_accounted(&twice);
}

#[test]
fn a_blob_of_points_is_not_a_segment() {
    // 200 beams all ending within a centimetre of (3, 0): one tight cloud of points.
    let n = 200;
    let angles: Vec<f64> = (0..n).map(|i| 0.003 * (i as f64 / n as f64 - 0.5)).collect();
    let ranges: Vec<f64> =
        (0..n).map(|i| 3.0 + 0.004 * ((i * 37 % 11) as f64 / 11.0 - 0.5)).collect();
    let scan = LaserScan::new(0.0, angles, ranges, 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty(), "{:?}", ex.segments);
    assert!(!ex.diagnostics.rejected_pieces.is_empty());
    assert_accounted(&ex);
    // Exactly coincident points: one point, the rest duplicates.
    let same =
        LaserScan::new(0.0, vec![0.1; 50], vec![2.0; 50], 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let ex = extractor().extract(&same);
    assert!(ex.segments.is_empty());
    assert_eq!(ex.diagnostics.rejected_beams.duplicate, 49);
    assert_accounted(&ex);
}

#[test]
fn malformed_scans_are_reported_not_panicked_on() {
    let mut scan = wall_scan();
    scan.ranges.pop();
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty());
    assert!(matches!(ex.diagnostics.malformed, Some(GeometryError::DimensionMismatch { .. })));
    assert_eq!(ex.diagnostics.rejected_beams.malformed, 360);
    assert_accounted(&ex);

    let mut scan = wall_scan();
    scan.angles[7] = f64::NAN;
    let ex = extractor().extract(&scan);
    assert!(ex.segments.is_empty());
    assert!(matches!(
        ex.diagnostics.malformed,
        Some(GeometryError::NonFinite { what: "beam angle", .. })
    ));

    let mut scan = wall_scan();
    scan.robot_from_sensor.theta = f64::INFINITY;
    let ex = extractor().extract(&scan);
    assert!(matches!(ex.diagnostics.malformed, Some(GeometryError::NonFinite { .. })));

    let mut scan = wall_scan();
    scan.range_min = 40.0;
    let ex = extractor().extract(&scan);
    assert!(matches!(
        ex.diagnostics.malformed,
        Some(GeometryError::OutOfRange { what: "range_min", .. })
    ));
}

#[test]
fn a_clockwise_scan_gives_the_same_segments() {
    let scan = wall_scan();
    let reversed = LaserScan::new(
        0.0,
        scan.angles.iter().rev().copied().collect(),
        scan.ranges.iter().rev().copied().collect(),
        0.05,
        30.0,
        Pose2::IDENTITY,
    )
    .expect("ok");
    let a = extractor().extract(&scan);
    let b = extractor().extract(&reversed);
    assert_eq!(a.segments.len(), b.segments.len());
    for (s, t) in a.segments.iter().zip(&b.segments) {
        assert_eq!(s.num_points, t.num_points);
        assert!((s.segment.frame().to_vector() - t.segment.frame().to_vector()).norm() < 1e-9);
        assert_eq!((s.first_beam, s.last_beam), (360 - t.first_beam, 360 - t.last_beam));
    }
}

#[test]
fn bad_configurations_name_the_parameter() {
    let base = ExtractionConfig::for_180_beams();
    for (bad, what) in [
        (ExtractionConfig { range_sigma: 0.0, ..base }, "range_sigma"),
        (ExtractionConfig { bearing_sigma: f64::NAN, ..base }, "bearing_sigma"),
        (ExtractionConfig { max_range: Some(-1.0), ..base }, "max_range"),
        (ExtractionConfig { breakpoint_lambda: 2.0, ..base }, "breakpoint_lambda"),
        (ExtractionConfig { max_gap: 0.0, ..base }, "max_gap"),
        (ExtractionConfig { split_distance: f64::INFINITY, ..base }, "split_distance"),
        (ExtractionConfig { line_confidence: 1.0, ..base }, "line_confidence"),
        (ExtractionConfig { merge_confidence: 0.0, ..base }, "merge_confidence"),
        (ExtractionConfig { min_points: 1, ..base }, "min_points"),
        (ExtractionConfig { min_length: -0.1, ..base }, "min_length"),
    ] {
        assert!(
            matches!(Extractor::new(bad), Err(ExtractionError::Config { what: w, .. }) if w == what),
            "{what}"
        );
    }
}

/// A full-circle scan of `n` beams in a 0.6 x 8.975 m room (the sensor at its centre), with
/// `comb`: every 48 beams, 31 read 2.5 cm short and three no return (the pattern of the
/// fuzzer's input that made the split cut one point at a time off a 94 000-point piece).
fn comb_room(n: usize, comb: bool) -> LaserScan {
    let inc = 2.0 * std::f64::consts::PI / n as f64;
    let ranges = (0..n)
        .map(|i| {
            let a = i as f64 * inc;
            let (c, s) = (a.cos().abs().max(1e-9), a.sin().abs().max(1e-9));
            let wall = (0.3 / c).min(4.4875 / s);
            match (comb, i % 48) {
                (true, 9 | 10 | 13) => f64::NAN,
                (true, 15..=45) => wall - 0.025,
                _ => wall,
            }
        })
        .collect();
    LaserScan::uniform(0.0, 0.0, inc, ranges, 0.05, 30.0, Pose2::IDENTITY).expect("valid scan")
}

/// The extraction of [`comb_room`] with the preset for its beam count, every beam accounted
/// for.
fn extract_comb_room(n: usize, comb: bool) -> segslam_extraction::Extraction {
    let extractor = Extractor::new(ExtractionConfig::for_beam_count(n)).expect("preset");
    let ex = extractor.extract(&comb_room(n, comb));
    assert_accounted(&ex);
    ex
}

/// Points left out because the split ran out of its budget.
fn left_unsplit(ex: &segslam_extraction::Extraction) -> usize {
    ex.diagnostics
        .rejected_pieces
        .iter()
        .filter(|p| p.reason == PieceRejection::SplitBudget)
        .map(|p| p.num_points)
        .sum()
}

/// The split's work is bounded: a scan built to make it quadratic runs out of its budget,
/// and the unsplit rest is left out as `split-budget` (not reported as lines), every beam
/// still accounted for. (The fuzzer's input, 100 000 beams of this pattern: 2.9 s in release
/// without the budget, 0.26 s with it.)
#[test]
fn a_scan_built_to_make_the_split_quadratic_is_cut_short_and_says_so() {
    let n = 20_000;
    let ex = extract_comb_room(n, true);
    let budget = left_unsplit(&ex);
    assert!(budget > n / 2, "most of the comb is left unsplit: {budget} of {n}");
    for (k, s) in ex.segments.iter().enumerate() {
        let labelled =
            ex.diagnostics.labels.iter().filter(|l| **l == BeamLabel::Segment(k)).count();
        assert_eq!(labelled, s.num_points, "segment {k}");
    }
}

/// The budget is not reached by a large clean scan: 100 000 beams of the same room without
/// the comb give its four walls.
#[test]
fn a_large_clean_scan_stays_within_the_split_budget() {
    let n = 100_000;
    let ex = extract_comb_room(n, false);
    assert_eq!(left_unsplit(&ex), 0, "{:?}", ex.diagnostics.rejected_pieces);
    assert_eq!(ex.segments.len(), 4, "the four walls");
}
