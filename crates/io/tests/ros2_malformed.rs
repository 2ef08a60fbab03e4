//! Damaged and odd ROS 2 bags: each case gets a clear error that names the bag, the topic
//! and what is wrong (or, for "no return" ranges, is read with them as invalid beams). The
//! messages are listed in `docs/ros2.md`: `cargo test -p segslam-io --test ros2_malformed
//! -- --nocapture` prints them.
#![cfg(feature = "mcap")]
#![allow(clippy::unwrap_used, reason = "test code")]

use std::path::PathBuf;

use segslam_geometry::{OdometryReading, Pose2};
use segslam_io::ros2::{
    Endianness, Header, LaserScanMsg, OdometryMsg, Ros2Bag, Ros2BagWriter, Ros2Log, Ros2LogConfig,
    Ros2Message, Time, Transform3, encode,
};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("segslam-ros2-bad-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn scan(sec: i32, ranges: Vec<f32>) -> LaserScanMsg {
    let n = ranges.len() as f32;
    LaserScanMsg {
        header: Header { stamp: Time { sec, nanosec: 0 }, frame_id: "laser".into() },
        angle_min: -1.5,
        angle_max: -1.5 + (n - 1.0) * 0.1,
        angle_increment: 0.1,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        intensities: vec![],
    }
}

fn odometry(sec: i32, x: f64) -> OdometryMsg {
    OdometryMsg {
        header: Header { stamp: Time { sec, nanosec: 0 }, frame_id: "odom".into() },
        child_frame_id: "base_link".into(),
        pose: Transform3 { translation: [x, 0.0, 0.0], rotation: [0.0, 0.0, 0.0, 1.0] },
        pose_covariance: [0.0; 36],
        linear: [0.0; 3],
        angular: [0.0; 3],
        twist_covariance: [0.0; 36],
    }
}

/// A bag of (topic, type, CDR bytes) at seconds 1, 2, …
fn bag(name: &str, messages: &[(&str, &str, Vec<u8>)]) -> PathBuf {
    let d = dir(name);
    let mut w = Ros2BagWriter::create(&d).unwrap();
    for (i, (topic, ty, data)) in messages.iter().enumerate() {
        w.write_cdr(topic, ty, data, (i as u64 + 1) * 1_000_000_000).unwrap();
    }
    w.finish().unwrap();
    d
}

fn cdr(m: &Ros2Message) -> Vec<u8> {
    encode(m, Endianness::Little)
}

fn laser(sec: i32) -> Vec<u8> {
    cdr(&Ros2Message::LaserScan(scan(sec, vec![1.0, 2.0, 3.0])))
}

/// Reads a bag as a laser log; the error, printed with its case.
fn refused(case: &str, path: &PathBuf) -> String {
    let e = Ros2Bag::open(path)
        .and_then(|b| Ros2Log::from_bag(&b, &Ros2LogConfig::default()))
        .unwrap_err()
        .to_string();
    println!("| {case} | `{e}` |");
    e
}

#[test]
fn damaged_bags_get_clear_errors() {
    const SCAN: &str = "sensor_msgs/msg/LaserScan";
    const ODOM: &str = "nav_msgs/msg/Odometry";
    let mut cut = laser(1);
    cut.truncate(cut.len() / 2);
    let e = refused("a `LaserScan` cut in half", &bag("cut", &[("/scan", SCAN, cut)]));
    assert!(e.contains("topic /scan") && e.contains("the message ends"), "{e}");

    let odom = cdr(&Ros2Message::Odometry(Box::new(odometry(1, 0.0))));
    let e = refused(
        "an `Odometry` message on a topic typed `LaserScan`",
        &bag("mistyped", &[("/scan", SCAN, odom)]),
    );
    assert!(e.contains("topic /scan") && e.contains("bag time 1000000000 ns"), "{e}");

    let e = refused(
        "a ROS 1 type name (`sensor_msgs/LaserScan`)",
        &bag("ros1-name", &[("/scan", "sensor_msgs/LaserScan", laser(1))]),
    );
    assert!(e.contains("no sensor_msgs/msg/LaserScan topic"), "{e}");

    let e = refused(
        "two `LaserScan` topics, none named `/scan`",
        &bag("two-scans", &[("/front", SCAN, laser(1)), ("/rear", SCAN, laser(2))]),
    );
    assert!(e.contains("several sensor_msgs/msg/LaserScan topics"), "{e}");

    let mut bad_stamp = laser(1);
    bad_stamp[8..12].copy_from_slice(&1_500_000_000u32.to_le_bytes());
    let e = refused("a stamp with 1.5e9 nanoseconds", &bag("stamp", &[("/scan", SCAN, bad_stamp)]));
    assert!(e.contains("header.stamp") && e.contains("expected below 10^9"), "{e}");

    let mut header = laser(1);
    header[1] = 0x07;
    let e = refused(
        "an unknown CDR encapsulation (`00 07`)",
        &bag("encapsulation", &[("/scan", SCAN, header)]),
    );
    assert!(e.contains("encapsulation"), "{e}");

    let mut nan_pose = odometry(1, f64::NAN);
    nan_pose.pose.translation[0] = f64::NAN;
    let nan_pose = cdr(&Ros2Message::Odometry(Box::new(nan_pose)));
    let e = refused(
        "an `Odometry` pose with NaN",
        &bag("nan-pose", &[("/odom", ODOM, nan_pose), ("/scan", SCAN, laser(1))]),
    );
    assert!(e.contains("the pose not finite"), "{e}");

    let e = refused(
        "a bag of odometry only",
        &bag(
            "no-scan",
            &[("/odom", ODOM, cdr(&Ros2Message::Odometry(Box::new(odometry(1, 0.0)))))],
        ),
    );
    assert!(e.contains("no sensor_msgs/msg/LaserScan topic"), "{e}");

    let gone = bag("gone", &[("/scan", SCAN, laser(1))]);
    for entry in std::fs::read_dir(&gone).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|x| x == "mcap") {
            std::fs::remove_file(p).unwrap();
        }
    }
    let e = refused("`metadata.yaml` naming a file that is not there", &gone);
    assert!(e.contains("which is not in the folder"), "{e}");

    let empty = dir("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = refused("an empty folder", &empty);
    assert!(e.contains("without metadata.yaml and without .mcap or .db3 files"), "{e}");

    let yaml = dir("bad-yaml");
    std::fs::create_dir_all(&yaml).unwrap();
    std::fs::write(yaml.join("metadata.yaml"), "rosbag2_bagfile_information:\n  version: 5\n")
        .unwrap();
    let e = refused("`metadata.yaml` without `relative_file_paths`", &yaml);
    assert!(e.contains("no `relative_file_paths` entries"), "{e}");

    for d in [gone, empty, yaml] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn odd_but_valid_bags_are_read() {
    const SCAN: &str = "sensor_msgs/msg/LaserScan";
    // "No return" ranges (REP 117): NaN and infinities are kept as invalid beams.
    let nan = cdr(&Ros2Message::LaserScan(scan(1, vec![f32::NAN, 2.0, f32::INFINITY])));
    let d = bag("nan", &[("/scan", SCAN, nan)]);
    let log = Ros2Log::from_bag(&Ros2Bag::open(&d).unwrap(), &Ros2LogConfig::default()).unwrap();
    let s = &log.scans[0];
    assert!(s.ranges[0].is_nan() && s.ranges[2].is_infinite());
    assert!(!s.is_valid_range(s.ranges[0]) && s.is_valid_range(s.ranges[1]));
    println!("| a scan with NaN and infinite ranges | read: invalid beams (REP 117) |");
    // A folder without metadata.yaml: its MCAP files, in name order.
    std::fs::remove_file(d.join("metadata.yaml")).unwrap();
    let log = Ros2Log::from_bag(&Ros2Bag::open(&d).unwrap(), &Ros2LogConfig::default()).unwrap();
    assert_eq!(log.scans.len(), 1);
    println!("| a folder without `metadata.yaml` | read: its `.mcap`/`.db3` files in name order |");
    // Without odometry the robot's pose comes from nowhere: said in the notes.
    assert!(log.notes.iter().any(|n| n.contains("no odometry")), "{:?}", log.notes);
    assert!(log.odometry.iter().all(|o| matches!(o.reading, OdometryReading::Pose(_))));
    assert_eq!(log.robot_from_sensor, Pose2::IDENTITY);
    std::fs::remove_dir_all(&d).unwrap();
}
