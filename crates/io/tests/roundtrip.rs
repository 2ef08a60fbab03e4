//! Writers against readers: CARMEN (the simulated-log format), TUM and the simulated-run
//! files; and the synthetic odometry source (deterministic, and consistent with its noise
//! model).

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    clippy::type_complexity,
    reason = "test helpers: a failing unwrap is a failing test; exact values are what is checked"
)]

use std::path::PathBuf;

use nalgebra::Vector3;
use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, OdometryNoise, Pose2};
use segslam_io::carmen::{
    CarmenConfig, CarmenLog, CarmenReader, CarmenRecord, CarmenWriter, CarmenWriterConfig,
    LaserKind, ScanRecord,
};
use segslam_io::datasets::{Dataset, data_root};
use segslam_io::simlog::{SimMessage, write_simulated_log};
use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig, SyntheticOdometrySource};
use segslam_io::tum::read_tum;

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("segslam-io-roundtrip");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A simulated-looking run: a robot on a circle, a 181-beam laser 0.2 m ahead, odometry at
/// twice the scan rate.
fn run() -> (Vec<(f64, Pose2)>, Vec<(LaserScan, Pose2)>) {
    let mut odom = Vec::new();
    let mut scans = Vec::new();
    for k in 0..60 {
        let t = 100.0 + 0.1 * f64::from(k);
        let a = 0.05 * f64::from(k);
        let pose = Pose2::new(3.0 * a.sin(), 3.0 * (1.0 - a.cos()), a);
        odom.push((t, pose));
        if k % 2 == 0 {
            let ranges: Vec<f64> = (0..181)
                .map(|i| match (i + k) % 37 {
                    0 => f64::INFINITY, // a simulated "no return"
                    _ => 1.0 + 0.013 * f64::from(i) + 0.001 * f64::from(k),
                })
                .collect();
            let scan = LaserScan::uniform(
                t,
                -std::f64::consts::FRAC_PI_2,
                std::f64::consts::PI / 180.0,
                ranges,
                0.0,
                8.0,
                Pose2::new(0.2, 0.0, 0.0),
            )
            .unwrap();
            scans.push((scan, pose));
        }
    }
    (odom, scans)
}

#[test]
fn carmen_writer_reads_back_exactly() {
    let (odom, scans) = run();
    let path = tmp("writer.clf");
    let mut w = CarmenWriter::create(&path, CarmenWriterConfig::simulated()).unwrap();
    w.header().unwrap();
    let mut si = scans.iter();
    for (k, (t, p)) in odom.iter().enumerate() {
        w.odometry(*t, p).unwrap();
        if k % 2 == 0 {
            let (scan, pose) = si.next().unwrap();
            w.robot_laser(scan, pose).unwrap();
        }
    }
    w.finish().unwrap();
    let log = CarmenLog::load(&path, CarmenConfig::exact()).unwrap();
    assert_eq!((log.num_odometry(), log.num_scans()), (60, 30));
    for (o, (t, p)) in log.odometry_records().zip(&odom) {
        assert_eq!(o.timestamp.to_bits(), t.to_bits());
        assert_eq!(o.pose, *p);
        assert_eq!(o.host, "segslam-sim");
    }
    for (s, (scan, pose)) in log.scans().zip(&scans) {
        assert_eq!(s.kind, LaserKind::Robot);
        assert_eq!(s.odometry_pose, *pose);
        assert_eq!(s.scan.timestamp.to_bits(), scan.timestamp.to_bits());
        assert_eq!(s.scan.range_max, scan.range_max);
        assert_eq!(s.scan.range_min, 0.0);
        for (a, b) in s.scan.ranges.iter().zip(&scan.ranges) {
            // Non-finite ranges are written as the maximum range: still invalid on reading.
            if b.is_finite() {
                assert_eq!(a.to_bits(), b.to_bits());
            } else {
                assert_eq!(*a, scan.range_max);
                assert!(!s.scan.is_valid_range(*a));
            }
        }
        for (a, b) in s.scan.angles.iter().zip(&scan.angles) {
            assert!((a - b).abs() < 1e-14, "{a} vs {b}");
        }
        let d = s.scan.robot_from_sensor.between(&scan.robot_from_sensor);
        assert!(d.to_vector().norm() < 1e-14);
    }
    // Written again from the records read back, the log reads back to the same records.
    let mut w = CarmenWriter::new(Vec::new(), "mem", CarmenWriterConfig::simulated()).unwrap();
    for r in &log.records {
        w.record(r).unwrap();
    }
    let bytes = w.finish().unwrap();
    let reader =
        CarmenReader::from_reader(std::io::Cursor::new(bytes), "mem", CarmenConfig::exact())
            .unwrap();
    let again: Vec<CarmenRecord> = reader.collect::<Result<_, _>>().unwrap();
    assert_eq!(again.len(), log.records.len());
    for (a, b) in again.iter().zip(&log.records) {
        match (a, b) {
            (CarmenRecord::Odometry(a), CarmenRecord::Odometry(b)) => assert_eq!(a.pose, b.pose),
            (CarmenRecord::Scan(a), CarmenRecord::Scan(b)) => {
                assert_eq!((&a.scan.ranges, a.odometry_pose), (&b.scan.ranges, b.odometry_pose));
            }
            _ => panic!("record kinds differ"),
        }
    }
}

#[test]
fn the_writer_refuses_what_it_cannot_write() {
    let mut w = CarmenWriter::new(Vec::new(), "mem", CarmenWriterConfig::default()).unwrap();
    let uneven =
        LaserScan::new(1.0, vec![0.0, 0.1, 0.3], vec![1.0; 3], 0.0, 5.0, Pose2::IDENTITY).unwrap();
    let e = w.robot_laser(&uneven, &Pose2::IDENTITY).unwrap_err();
    assert!(e.to_string().contains("evenly spaced"), "{e}");
    let e = w.odometry(f64::NAN, &Pose2::IDENTITY).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    assert!(w.finish().unwrap().is_empty());
    let bad = CarmenWriterConfig { hostname: "two words".into() };
    assert!(CarmenWriter::new(Vec::new(), "mem", bad).is_err());
}

#[test]
fn simulated_run_files_read_back() {
    let (odom, scans) = run();
    let mut messages = Vec::new();
    let mut truth = Vec::new();
    let mut si = scans.iter();
    for (k, (t, p)) in odom.iter().enumerate() {
        messages.push(SimMessage::Odometry { timestamp: *t, odom_from_robot: *p });
        if k % 2 == 0 {
            let (scan, pose) = si.next().unwrap();
            messages.push(SimMessage::Scan { scan, odom_from_robot: *pose });
            // Truth: odometry drifts 1 % from it.
            truth.push(StampedPose::new(
                scan.timestamp,
                Pose2::new(pose.x * 1.01, pose.y, pose.theta),
            ));
        }
    }
    let world = serde_json::json!({"walls": [[0.0, 0.0, 5.0, 0.0]]});
    let paths = write_simulated_log(tmp("sim.clf"), &messages, &truth, &world).unwrap();
    assert_eq!(paths.truth, tmp("sim.truth.tum"));
    let log = CarmenLog::load(&paths.log, CarmenConfig::exact()).unwrap();
    assert_eq!(log.num_scans(), truth.len());
    let back = read_tum(&paths.truth).unwrap();
    assert_eq!(back.len(), truth.len());
    for ((a, b), s) in back.iter().zip(&truth).zip(log.scans()) {
        assert_eq!(a.timestamp.to_bits(), s.scan.timestamp.to_bits());
        assert_eq!((a.pose.x, a.pose.y), (b.pose.x, b.pose.y));
        assert!((a.pose.theta - b.pose.theta).abs() < 1e-14);
    }
    let w: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&paths.world).unwrap()).unwrap();
    assert_eq!(w, world);
    // Truth that does not match the scans is refused before anything is written.
    let e = write_simulated_log(tmp("bad.clf"), &messages, &truth[1..], &world).unwrap_err();
    assert!(e.to_string().contains("30 scans but 29 truth poses"), "{e}");
    assert!(!tmp("bad.clf").exists());
}

#[test]
fn a_real_log_rewritten_as_robotlaser_reads_back() {
    let Some(root) = data_root() else {
        println!("skipped: SEGSLAM_DATA is unset");
        return;
    };
    for name in ["fr-clinic", "mit-csail"] {
        let d = Dataset::open(&root, name).unwrap();
        let mut w = CarmenWriter::new(Vec::new(), "mem", CarmenWriterConfig::default()).unwrap();
        let originals: Vec<&ScanRecord> = d.log.scans().take(200).collect();
        for s in &originals {
            w.robot_laser(&s.scan, &s.odometry_pose).unwrap();
        }
        let bytes = w.finish().unwrap();
        let config = CarmenConfig { max_range_fraction: 1.0, ..CarmenConfig::default() };
        let reader = CarmenReader::from_reader(std::io::Cursor::new(bytes), "mem", config).unwrap();
        let back: Vec<CarmenRecord> = reader.collect::<Result<_, _>>().unwrap();
        assert_eq!(back.len(), originals.len());
        for (b, s) in back.iter().zip(&originals) {
            let CarmenRecord::Scan(b) = b else { panic!() };
            assert_eq!(b.scan.ranges, s.scan.ranges, "{name}");
            assert_eq!(b.odometry_pose, s.odometry_pose);
            assert_eq!(b.scan.range_max, s.scan.range_max);
            for (x, y) in b.scan.angles.iter().zip(&s.scan.angles) {
                assert!((x - y).abs() < 1e-12);
            }
        }
    }
}

fn straight_line_scans(n: usize) -> Vec<ScanRecord> {
    (0..n)
        .map(|k| {
            let t = k as f64;
            let pose = Pose2::new(0.4 * t, 0.05 * (0.3 * t).sin(), 0.2 * (0.1 * t).sin());
            ScanRecord {
                kind: LaserKind::Front,
                scan: LaserScan::uniform(t, -1.0, 0.5, vec![1.0; 5], 0.0, 80.0, Pose2::IDENTITY)
                    .unwrap(),
                odometry_pose: pose,
                laser_pose: pose,
                maximum_range: 80.0,
                host: "h".into(),
                logger_timestamp: t,
                line: k as u64 + 1,
            }
        })
        .collect()
}

#[test]
fn synthetic_odometry_is_deterministic_and_consistent_with_its_noise() {
    let scans = straight_line_scans(3001);
    let config = SyntheticOdometryConfig::default();
    let a: Vec<_> =
        SyntheticOdometrySource::new(scans.clone().into_iter(), config).unwrap().collect();
    let b: Vec<_> =
        SyntheticOdometrySource::new(scans.clone().into_iter(), config).unwrap().collect();
    assert_eq!(a, b);
    let other = SyntheticOdometryConfig { seed: 1, ..config };
    let c: Vec<_> =
        SyntheticOdometrySource::new(scans.clone().into_iter(), other).unwrap().collect();
    assert_ne!(a[5].increment, c[5].increment);
    // Normalised squared errors of the increments: mean 3 (chi-square, 3 dof) for a noise
    // drawn from Q. 3000 samples: standard error sqrt(6/3000) ≈ 0.045.
    let mut sum = 0.0;
    for s in &a[1..] {
        let e = Vector3::new(
            s.increment.x - s.true_increment.x,
            s.increment.y - s.true_increment.y,
            segslam_geometry::angle_diff(s.increment.theta, s.true_increment.theta),
        );
        let q = s.covariance.cholesky().expect("Q is positive definite (floor)");
        sum += e.dot(&q.solve(&e));
    }
    let mean = sum / 3000.0;
    assert!((mean - 3.0).abs() < 0.2, "mean NEES of the increments {mean}");
    // Reference = the corrected poses; timestamps synthetic at 1 s; odometry chains.
    assert_eq!(a[10].reference, scans[10].odometry_pose);
    assert_eq!(a[10].scan.timestamp, 10.0);
    assert_eq!(a[0].odometry_pose, scans[0].odometry_pose);
    assert_eq!(a[10].odometry_pose, a[9].odometry_pose.compose(&a[10].increment));
    // Noise off: the odometry is the reference.
    let exact = SyntheticOdometryConfig { noise: OdometryNoise::constant([0.0; 3]), ..config };
    let z: Vec<_> = SyntheticOdometrySource::new(scans.into_iter(), exact).unwrap().collect();
    let last = z.last().unwrap();
    assert!(last.odometry_pose.between(&last.reference).to_vector().norm() < 1e-9);
}

#[test]
fn belgioioso_synthetic_odometry() {
    let Some(root) = data_root() else {
        println!("skipped: SEGSLAM_DATA is unset");
        return;
    };
    let d = Dataset::open(&root, "belgioioso").unwrap();
    let run = SyntheticOdometry::from_log(&d.log, &SyntheticOdometryConfig::default()).unwrap();
    assert_eq!(run.steps.len(), 395);
    let reference = run.reference_trajectory();
    let first = d.log.scans().next().unwrap().odometry_pose;
    assert_eq!(reference[0].pose, first);
    let odo = run.odometry_trajectory();
    let end_error = odo[394].pose.translation() - reference[394].pose.translation();
    println!(
        "belgioioso synthetic odometry (seed 0): end position error {:.2} m",
        end_error.norm()
    );
    assert!(end_error.norm() > 0.1, "noise must show");
    let again = SyntheticOdometry::from_log(&d.log, &SyntheticOdometryConfig::default()).unwrap();
    assert_eq!(again, run);
}

#[test]
fn belgioioso_map_export() {
    use nalgebra::{Matrix2, Vector2};
    use segslam_io::map::{MapSegment, MapSnapshot, MapSvg, SvgStyle};
    let Some(root) = data_root() else {
        println!("skipped: SEGSLAM_DATA is unset");
        return;
    };
    let d = Dataset::open(&root, "belgioioso").unwrap();
    let run = SyntheticOdometry::from_log(&d.log, &SyntheticOdometryConfig::default()).unwrap();
    // A stand-in map (no extraction here): one segment per 40th scan, from its first to its
    // last valid beam end point in the world frame.
    let mut segments = Vec::new();
    for (k, s) in run.steps.iter().enumerate().step_by(40) {
        let pts: Vec<Vector2<f64>> = (0..s.scan.len()).filter_map(|i| s.scan.point(i)).collect();
        if let (Some(a), Some(b)) = (pts.first(), pts.last()) {
            let world = s.reference.compose(&s.scan.robot_from_sensor);
            let (a, b) = (world.transform_point(a), world.transform_point(b));
            if let Ok(seg) = segslam_geometry::Segment::from_endpoints(a, b) {
                let cov = Matrix2::new(1e-3 * (k as f64 + 1.0), 1e-5, 1e-5, 1e-5);
                segments.push(MapSegment::new(k as u64, seg, cov).unwrap());
            }
        }
    }
    let map = MapSnapshot { timestamp: 0.0, segments };
    let json = tmp("belgioioso.map.json");
    map.write_json(&json).unwrap();
    assert_eq!(MapSnapshot::read_json(&json).unwrap(), map);
    let reference: Vec<Pose2> = run.steps.iter().map(|s| s.reference).collect();
    let odometry: Vec<Pose2> = run.steps.iter().map(|s| s.odometry_pose).collect();
    let svg = tmp("belgioioso.svg");
    MapSvg::new(&map, SvgStyle { labels: true, ..SvgStyle::default() })
        .trajectory("corrected poses", "#2ca02c", &reference)
        .trajectory("synthetic odometry", "#d62728", &odometry)
        .write(&svg)
        .unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(text.matches("<polyline").count(), 2);
    assert_eq!(text.matches("<line ").count(), map.segments.len());
    println!("wrote {} and {}", json.display(), svg.display());
}
