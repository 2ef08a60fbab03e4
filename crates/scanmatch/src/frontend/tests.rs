//! The front end's tests.

use super::*;
use crate::test_scans::room_scan;

fn noise() -> OdometryNoise {
    crate::test_scans::wheel_noise()
}

fn fixed(source: IncrementSource) -> ScanOdometry {
    let mut config = FrontEndConfig::default();
    config.calibration.noise = false;
    config.calibration.systematic = false;
    ScanOdometry::new(source, config, noise()).expect("valid")
}

fn wheel(u: Pose2) -> Option<(Pose2, Matrix3<f64>)> {
    Some((u, noise().covariance(&u)))
}

#[test]
fn in_a_room_the_laser_decides_and_in_a_corridor_the_wheels_fill_in_along_it() {
    let truth = Pose2::new(0.2, 0.03, 0.05);
    let odo = Pose2::new(0.23, 0.0, 0.04); // the wheels are off by 3 cm, 3 cm, 0.01 rad
    for (w, h, degenerate) in [(4.0, 3.0, false), (1000.0, 1.0, true)] {
        let mut fe = fixed(IncrementSource::Fused);
        let first = fe.step(&room_scan(&Pose2::IDENTITY, w, h), None).expect("ok");
        assert_eq!(first.status, StepStatus::First);
        assert!(first.increment.is_none() && first.keyframe);
        let step = fe.step(&room_scan(&truth, w, h), wheel(odo)).expect("ok");
        let (u, cov) = step.increment.expect("an increment");
        assert!((u.y - truth.y).abs() < 1e-3 && (u.theta - truth.theta).abs() < 1e-4, "{u}");
        if degenerate {
            assert_eq!(step.status, StepStatus::Degenerate);
            // Along the corridor only the wheels know: the fused x is theirs.
            assert!((u.x - odo.x).abs() < 1e-3, "{u}");
            assert!((cov[(0, 0)] - noise().covariance(&odo)[(0, 0)]).abs() < 1e-6);
        } else {
            assert_eq!(step.status, StepStatus::Fused);
            assert!((u.x - truth.x).abs() < 1e-3, "{u}");
            assert!(cov[(0, 0)] < 1e-2 * noise().covariance(&odo)[(0, 0)]);
        }
    }
}

#[test]
fn failed_and_rejected_matches_fall_back_to_the_wheels() {
    let mut fe = fixed(IncrementSource::ScanMatched);
    fe.step(&room_scan(&Pose2::IDENTITY, 4.0, 3.0), None).expect("ok");
    // An empty scan: nothing to match.
    let empty = LaserScan::new(1.0, vec![], vec![], 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let odo = Pose2::new(0.1, 0.0, 0.0);
    let step = fe.step(&empty, wheel(odo)).expect("ok");
    assert_eq!(step.status, StepStatus::Failed);
    assert!(matches!(step.failure, Some(MatchFailure::TooFewPoints { have: 0, .. })));
    assert_eq!(step.increment, wheel(odo));
    // The wheels say 0.1 m; the scans say 0.5 m: far outside the gate (and the match is
    // not trusted whatever its overlap).
    let mut config = FrontEndConfig { trusted_overlap: 1.0, ..FrontEndConfig::default() };
    config.calibration.noise = false;
    let mut fe = ScanOdometry::new(IncrementSource::ScanMatched, config, noise()).expect("ok");
    fe.step(&room_scan(&Pose2::IDENTITY, 4.0, 3.0), None).expect("ok");
    let step = fe.step(&room_scan(&Pose2::new(0.5, 0.0, 0.0), 4.0, 3.0), wheel(odo));
    let step = step.expect("ok");
    assert_eq!(step.status, StepStatus::Rejected);
    assert_eq!(step.increment, wheel(odo));
    let stats = fe.stats();
    assert_eq!((stats.rejected, stats.scans), (1, 2));
}

/// A scan that cannot be matched between two that can, with wheels that are 0.1 rad off
/// on it: with the reference kept, the next scan is matched against the old keyframe
/// from the wheels' guess and its increment takes the wheels' error back, so the chain
/// ends where the robot is; restarted at the failed scan (`max_skipped_scans = 0`), the
/// wheels' error stays in it.
#[test]
fn a_failed_scan_keeps_the_reference_and_the_next_match_corrects_the_wheels() {
    let empty = LaserScan::new(1.0, vec![], vec![], 0.05, 30.0, Pose2::IDENTITY).expect("ok");
    let step_u = Pose2::new(0.1, 0.0, 0.05);
    let (mut kept_end, mut restarted_end) = (Pose2::IDENTITY, Pose2::IDENTITY);
    for max_skipped_scans in [3, 0] {
        let mut config = FrontEndConfig { max_skipped_scans, ..FrontEndConfig::default() };
        config.calibration.noise = false;
        let mut fe = ScanOdometry::new(IncrementSource::Fused, config, noise()).expect("ok");
        let mut pose = Pose2::IDENTITY;
        let mut estimate = Pose2::IDENTITY;
        fe.step(&room_scan(&pose, 4.0, 3.0), None).expect("ok");
        for k in 0..3 {
            pose = pose.compose(&step_u);
            let (scan, odo) = if k == 1 {
                (empty.clone(), Pose2::new(0.1, 0.0, 0.15)) // wheels 0.1 rad off
            } else {
                (room_scan(&pose, 4.0, 3.0), step_u)
            };
            let s = fe.step(&scan, wheel(odo)).expect("ok");
            if k == 1 {
                assert_eq!(s.status, StepStatus::Failed);
                assert_eq!(s.keyframe, max_skipped_scans == 0, "{s:?}");
            }
            estimate = estimate.compose(&s.increment.expect("an increment").0);
        }
        let error = estimate.between(&pose);
        if max_skipped_scans > 0 {
            kept_end = error;
        } else {
            restarted_end = error;
        }
    }
    assert!(kept_end.to_vector().norm() < 2e-3, "{kept_end}");
    assert!(restarted_end.theta.abs() > 0.05, "{restarted_end}");
}

#[test]
fn bad_input_is_an_error_and_bad_configs_are_refused() {
    let mut fe = fixed(IncrementSource::Fused);
    let scan = room_scan(&Pose2::IDENTITY, 4.0, 3.0);
    let e = fe.step(&scan, Some((Pose2::new(f64::NAN, 0.0, 0.0), Matrix3::identity())));
    assert!(matches!(e, Err(ScanMatchError::Input { what: "wheel increment", .. })));
    let bad = FrontEndConfig { gate_confidence: 1.0, ..FrontEndConfig::default() };
    assert!(ScanOdometry::new(IncrementSource::Fused, bad, noise()).is_err());
    let bad = FrontEndConfig { local_map_keyframes: 0, ..FrontEndConfig::default() };
    assert!(bad.validate().is_err());
    assert_eq!(IncrementSource::from_name("fused"), Some(IncrementSource::Fused));
    for name in IncrementSource::NAMES {
        assert_eq!(IncrementSource::from_name(name).map(IncrementSource::name), Some(name));
    }
}

#[test]
fn a_local_map_of_keyframes_tracks_a_room_exactly() {
    let mut config = FrontEndConfig { local_map_keyframes: 3, ..FrontEndConfig::default() };
    config.calibration.noise = false;
    let mut fe = ScanOdometry::new(IncrementSource::Fused, config, noise()).expect("ok");
    let mut pose = Pose2::IDENTITY;
    let mut estimate = Pose2::IDENTITY;
    let step_u = Pose2::new(0.12, 0.0, 0.06);
    fe.step(&room_scan(&pose, 4.0, 3.0), None).expect("ok");
    for _ in 0..20 {
        pose = pose.compose(&step_u);
        let odo = Pose2::new(step_u.x * 1.1, 0.01, step_u.theta * 0.9);
        let s = fe.step(&room_scan(&pose, 4.0, 3.0), wheel(odo)).expect("ok");
        estimate = estimate.compose(&s.increment.expect("an increment").0);
    }
    assert!(estimate.between(&pose).to_vector().norm() < 2e-3, "{estimate} vs {pose}");
    assert!(fe.stats().keyframes > 3);
}

/// The heading error after a robot turned on the spot in a room for `scans` scans of `delta`
/// rad each, `dt` apart, with a laser that sweeps in `sweep_time`; the front end de-skews
/// with `deskew` as its sweep time. Scan-matched increments (the wheels, exact here, would
/// pull a fused increment to the truth).
fn heading_drift(scans: usize, delta: f64, dt: f64, sweep_time: f64, deskew: f64) -> f64 {
    let config = FrontEndConfig { sweep_time: deskew, ..FrontEndConfig::default() };
    let mut fe = ScanOdometry::new(IncrementSource::ScanMatched, config, noise()).expect("ok");
    let sweep = Pose2::new(0.0, 0.0, delta * sweep_time / dt);
    let u = Pose2::new(0.0, 0.0, delta);
    let mut pose = Pose2::new(0.3, 0.2, 0.0);
    let mut estimate = pose;
    for k in 0..=scans {
        let mut scan = crate::test_scans::room_scan_moving(&pose, &sweep, 4.0, 3.0);
        scan.timestamp = k as f64 * dt;
        let s = fe.step(&scan, (k > 0).then(|| (u, noise().covariance(&u)))).expect("ok");
        if k > 0 {
            assert_eq!(s.status, StepStatus::Matched, "scan {k}: {s:?}");
            estimate = estimate.compose(&s.increment.expect("an increment").0);
        }
        pose = pose.compose(&u);
    }
    segslam_geometry::wrap_angle(estimate.theta - (pose.theta - delta))
}

#[test]
fn a_laser_that_sweeps_while_the_robot_turns_drifts_clockwise_unless_the_scans_are_deskewed() {
    // 9° a scan at 5 Hz (45°/s), a SICK LMS's sweep: each match reads the turn δ short
    // by δ²T/(πΔt), whichever way the robot turns.
    let (scans, delta, dt, t) = (30, 0.15, 0.2, SICK_LMS_SWEEP_TIME);
    let predicted = scans as f64 * delta * delta * t / (std::f64::consts::PI * dt);
    for sign in [1.0, -1.0] {
        let skewed = heading_drift(scans, sign * delta, dt, t, 0.0);
        assert!(
            skewed < 0.0 && (skewed.abs() - predicted).abs() < 0.1 * predicted,
            "turning {sign}: drift {skewed} against −{predicted}"
        );
        let deskewed = heading_drift(scans, sign * delta, dt, t, t);
        assert!(deskewed.abs() < 0.05 * predicted, "turning {sign}: {deskewed} ({predicted})");
    }
    // A laser that takes its scan at once is left alone.
    assert!(heading_drift(scans, delta, dt, 0.0, 0.0).abs() < 1e-4);
}

#[test]
fn wheels_that_stall_then_catch_up_do_not_count_the_motion_twice() {
    let mut config = FrontEndConfig::default();
    config.calibration.noise = false;
    let mut fe = ScanOdometry::new(IncrementSource::Fused, config, noise()).expect("ok");
    let u = Pose2::new(0.1, 0.0, 0.04);
    let mut pose = Pose2::new(-1.0, -0.5, 0.0);
    let mut estimate = pose;
    fe.step(&room_scan(&pose, 4.0, 3.0), None).expect("ok");
    // The wheels report nothing for three scans, then the four scans' motion at once.
    let catch_up = u.compose(&u).compose(&u).compose(&u);
    for k in 0..8 {
        pose = pose.compose(&u);
        let odo = match k {
            1..=3 => Pose2::IDENTITY,
            4 => catch_up,
            _ => u,
        };
        let s = fe.step(&room_scan(&pose, 4.0, 3.0), wheel(odo)).expect("ok");
        assert!(matches!(s.status, StepStatus::Fused | StepStatus::Matched), "{k}: {s:?}");
        estimate = estimate.compose(&s.increment.expect("an increment").0);
    }
    assert_eq!(fe.stats().stalled_wheels, 3);
    let error = estimate.between(&pose);
    assert!(error.to_vector().norm() < 2e-3, "{error}");
    // A robot that stands still reports no motion too, and its scans agree: not a stall.
    let mut fe = fixed(IncrementSource::Fused);
    let scan = room_scan(&pose, 4.0, 3.0);
    fe.step(&scan, None).expect("ok");
    for _ in 0..3 {
        let s = fe.step(&scan, wheel(Pose2::IDENTITY)).expect("ok");
        let (v, status) = (s.increment.expect("an increment").0, s.status);
        assert!(v.to_vector().norm() < 1e-4, "{v} {status:?}");
    }
    assert_eq!(fe.stats().stalled_wheels, 0);
}
