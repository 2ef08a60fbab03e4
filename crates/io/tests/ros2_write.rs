//! segslam's own ROS 2 bags: a CARMEN log written as a bag reads back as the same log
//! (through segslam's reader, and through an independent one, the `rosbags` Python package,
//! when it is installed), and back to CARMEN.
#![cfg(feature = "mcap")]
#![allow(clippy::unwrap_used, clippy::float_cmp, reason = "tests compare exact values")]

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::process::Command;

use segslam_geometry::OdometryReading;
use segslam_io::IoError;
use segslam_io::carmen::{CarmenConfig, CarmenLog, CarmenReader};
use segslam_io::ros2::{
    Header, MarkerMsg, PathMsg, PoseStampedMsg, Ros2Bag, Ros2BagWriter, Ros2Log, Ros2LogConfig,
    Ros2Message, Time, Transform3, bag_to_carmen, carmen_to_bag,
};
use serde_json::Value;

fn temp(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("segslam-ros2-write-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A small CARMEN log: ODOM lines every 0.05 s, a FLASER line (180 beams, one `nan`, one
/// at the maximum) every 0.2 s, microsecond timestamps, ranges of two decimals.
fn carmen_text() -> String {
    let mut s = String::from("# a test log\n");
    for k in 0..40 {
        let t = 976_052_857.337_53 + 0.05 * f64::from(k);
        let (x, y, th) =
            (0.1 * f64::from(k), 0.01 * f64::from(k), -0.002_458 + 0.01 * f64::from(k));
        s += &format!("ODOM {x:.6} {y:.6} {th:.6} 0.5 0.1 0 {t:.6} nohost {t:.6}\n");
        if k % 4 == 2 {
            let ranges: Vec<String> = (0..180)
                .map(|i| match i {
                    17 => "nan".to_string(),
                    90 => "81.83".to_string(),
                    _ => format!("{:.2}", 1.0 + f64::from((i * 7 + k) % 500) / 100.0),
                })
                .collect();
            s += &format!(
                "FLASER 180 {} {x:.6} {y:.6} {th:.6} {x:.6} {y:.6} {th:.6} {t:.6} nohost {t:.6}\n",
                ranges.join(" ")
            );
        }
    }
    s
}

fn carmen_log() -> CarmenLog {
    let config = CarmenConfig { flaser_max_range: 81.83, ..CarmenConfig::default() };
    let reader =
        CarmenReader::from_reader(Cursor::new(carmen_text().into_bytes()), "test.clf", config)
            .unwrap();
    CarmenLog::from_carmen_reader(reader).unwrap()
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn a_carmen_log_written_as_a_bag_reads_back_as_the_same_log() {
    let log = carmen_log();
    let dir = temp("carmen");
    let conversion = carmen_to_bag(&log, &dir).unwrap();
    assert_eq!((conversion.scans, conversion.odometry, conversion.static_transforms), (10, 40, 1));
    assert!(dir.join("metadata.yaml").is_file());
    let bag = Ros2Bag::open(&dir).unwrap();
    let back = Ros2Log::from_bag(&bag, &Ros2LogConfig::default()).unwrap();
    let scans: Vec<_> = log.scans().collect();
    assert_eq!(back.scans.len(), scans.len());
    for (b, c) in back.scans.iter().zip(&scans) {
        let c = &c.scan;
        // Stamps and ranges bit for bit (NaN kept), angles to float32 precision.
        assert!(same(b.timestamp, c.timestamp), "{} vs {}", b.timestamp, c.timestamp);
        assert_eq!(b.ranges.len(), c.ranges.len());
        assert!(b.ranges.iter().zip(&c.ranges).all(|(x, y)| same(*x, *y)));
        assert!(b.ranges[17].is_nan());
        // range_max is 0.99 x the maximum, not a short decimal: to float32 precision.
        assert!(same(b.range_min, c.range_min));
        assert!((b.range_max - c.range_max).abs() < 1e-5, "{} vs {}", b.range_max, c.range_max);
        let worst = b.angles.iter().zip(&c.angles).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(worst < 3e-7, "angles differ by {worst} rad");
        // One mounting for the bag; CARMEN's is per line (here zero up to rounding, 1e-18).
        let (m, n) = (b.robot_from_sensor, c.robot_from_sensor);
        assert!((m.x - n.x).abs() < 1e-12 && (m.y - n.y).abs() < 1e-12 && m.theta == n.theta);
    }
    let odometry = log.odometry();
    assert_eq!(back.odometry.len(), odometry.len());
    for (b, c) in back.odometry.iter().zip(&odometry) {
        assert!(same(b.timestamp, c.timestamp));
        let (OdometryReading::Pose(pb), OdometryReading::Pose(pc)) = (b.reading, c.reading) else {
            panic!("pose readings expected");
        };
        assert!(same(pb.x, pc.x) && same(pb.y, pc.y), "{pb} vs {pc}");
        assert!((pb.theta - pc.theta).abs() < 1e-15, "{pb} vs {pc}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bag_written_back_to_carmen_keeps_its_scans_and_odometry() {
    let log = carmen_log();
    let dir = temp("back");
    carmen_to_bag(&log, &dir).unwrap();
    let bag = Ros2Log::from_bag(&Ros2Bag::open(&dir).unwrap(), &Ros2LogConfig::default()).unwrap();
    let clf = dir.join("back.clf");
    let conversion = bag_to_carmen(&bag, &clf).unwrap();
    assert_eq!((conversion.scans, conversion.odometry), (10, 40));
    let again = CarmenLog::load(&clf, CarmenConfig::default()).unwrap();
    assert_eq!((again.num_scans(), again.num_odometry()), (10, 40));
    for (a, b) in again.scans().zip(&bag.scans) {
        assert!(same(a.scan.timestamp, b.timestamp));
        // ROBOTLASER1 writes a reading without return as the maximum range.
        for (x, y) in a.scan.ranges.iter().zip(&b.ranges) {
            assert!(same(*x, *y) || (y.is_nan() && same(*x, b.range_max)), "{x} vs {y}");
        }
        let worst =
            a.scan.angles.iter().zip(&b.angles).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-12, "angles differ by {worst}");
        // The scans were taken at ODOM times: the interpolated pose is the ODOM pose.
        let o = bag.odometry.iter().find(|o| same(o.timestamp, b.timestamp)).unwrap();
        let OdometryReading::Pose(p) = o.reading else { panic!() };
        assert!(a.odometry_pose.x == p.x && a.odometry_pose.y == p.y);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_writer_refuses_an_existing_folder_and_a_topic_of_two_types() {
    let dir = temp("refuse");
    std::fs::create_dir_all(&dir).unwrap();
    let e = Ros2BagWriter::create(&dir).unwrap_err();
    assert!(matches!(e, IoError::Bag { .. }) && e.to_string().contains("already exists"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    let mut w = Ros2BagWriter::create(&dir).unwrap();
    let pose = Ros2Message::Pose(PoseStampedMsg {
        header: Header { stamp: Time { sec: 1, nanosec: 0 }, frame_id: "map".into() },
        pose: Transform3 { translation: [0.0; 3], rotation: [0.0, 0.0, 0.0, 1.0] },
        covariance: None,
    });
    w.write("/pose", &pose, 1).unwrap();
    let e = w.write("/pose", &Ros2Message::Tf(vec![]), 2).unwrap_err();
    assert!(e.to_string().contains("/pose is geometry_msgs/msg/PoseStamped"), "{e}");
    w.finish().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A Python with `rosbags`: `SEGSLAM_ROSBAGS_PYTHON`, else `python3` if it has the package.
fn rosbags_python() -> Result<String, String> {
    let python = std::env::var("SEGSLAM_ROSBAGS_PYTHON").unwrap_or_else(|_| "python3".into());
    match Command::new(&python).args(["-c", "import rosbags, numpy"]).output() {
        Ok(o) if o.status.success() => Ok(python),
        Ok(_) => Err(format!("{python} has no rosbags package (pip install rosbags)")),
        Err(e) => Err(format!("cannot run {python}: {e}")),
    }
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/ros2/make_bags.py")
}

fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) if s == "nan" => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        _ => v.as_f64().unwrap(),
    }
}

#[test]
fn rosbags_reads_every_message_segslam_writes() {
    let python = match rosbags_python() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIPPED: the independent reader is not installed: {why}");
            return;
        }
    };
    let dir = temp("rosbags");
    let log = carmen_log();
    carmen_to_bag(&log, &dir).unwrap();
    // Append the output types to a second bag written directly.
    let out = temp("rosbags-out");
    let mut w = Ros2BagWriter::create(&out).unwrap();
    let h = |sec| Header { stamp: Time { sec, nanosec: 5 }, frame_id: "map".into() };
    let tf = |x: f64| Transform3 { translation: [x, 2.0, 0.0], rotation: [0.0, 0.0, 0.6, 0.8] };
    let path = Ros2Message::Path(PathMsg {
        header: h(3),
        poses: (0..3)
            .map(|i| PoseStampedMsg { header: h(i), pose: tf(f64::from(i)), covariance: None })
            .collect(),
    });
    let mut cov = [0.0; 36];
    cov[7] = 0.5;
    let pose = Ros2Message::Pose(PoseStampedMsg {
        header: h(3),
        pose: tf(9.0),
        covariance: Some(Box::new(cov)),
    });
    let markers = Ros2Message::Markers(vec![MarkerMsg {
        header: h(3),
        ns: "segments".into(),
        id: 4,
        marker_type: MarkerMsg::LINE_LIST,
        action: MarkerMsg::ADD,
        pose: tf(0.0),
        scale: [0.05, 0.0, 0.0],
        color: [0.25, 0.5, 1.0, 1.0],
        lifetime: Time { sec: 0, nanosec: 0 },
        frame_locked: false,
        points: vec![[1.0, 2.0, 0.0], [3.0, 4.0, 0.0]],
        colors: vec![],
        text: "wall".into(),
    }]);
    w.write("/segslam/path", &path, 3_000_000_005).unwrap();
    w.write("/segslam/pose", &pose, 3_000_000_005).unwrap();
    w.write("/segslam/map", &markers, 3_000_000_005).unwrap();
    w.finish().unwrap();

    for bag in [&dir, &out] {
        let dump = bag.with_extension("json");
        let run = Command::new(&python).arg(script()).arg("check").arg(bag).arg(&dump).output();
        let run = run.unwrap();
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let text = std::fs::read_to_string(&dump).unwrap();
        let doc: Value = serde_json::from_str(&text).unwrap();
        let messages = doc["messages"].as_array().unwrap();
        if bag == &dir {
            let scans: Vec<&Value> = messages.iter().filter(|m| m["topic"] == "/scan").collect();
            assert_eq!(scans.len(), log.num_scans());
            for (m, c) in scans.iter().zip(log.scans()) {
                let ranges = m["msg"]["ranges"].as_array().unwrap();
                for (r, c) in ranges.iter().zip(&c.scan.ranges) {
                    // rosbags gives the float32 exactly: compare as float32.
                    let (r, c) = (num(r) as f32, *c as f32);
                    assert!(r == c || (r.is_nan() && c.is_nan()), "{r} vs {c}");
                }
                let stamp = &m["msg"]["header"]["stamp"];
                let t = Time {
                    sec: i32::try_from(stamp["sec"].as_i64().unwrap()).unwrap(),
                    nanosec: u32::try_from(stamp["nanosec"].as_u64().unwrap()).unwrap(),
                };
                assert!(same(t.seconds(), c.scan.timestamp));
            }
            let odom = messages.iter().filter(|m| m["topic"] == "/odom").count();
            assert_eq!(odom, log.num_odometry());
            let statics: Vec<&Value> =
                messages.iter().filter(|m| m["topic"] == "/tf_static").collect();
            assert_eq!(statics.len(), 1);
            assert_eq!(statics[0]["msg"]["transforms"][0]["child_frame_id"], "laser");
        } else {
            let find = |topic: &str| messages.iter().find(|m| m["topic"] == topic).unwrap();
            let poses = find("/segslam/path")["msg"]["poses"].as_array().unwrap();
            assert_eq!(poses.len(), 3);
            assert_eq!(num(&poses[2]["pose"]["position"]["x"]), 2.0);
            let p = &find("/segslam/pose")["msg"]["pose"];
            assert_eq!(num(&p["covariance"][7]), 0.5);
            assert_eq!(num(&p["pose"]["position"]["x"]), 9.0);
            let marker = &find("/segslam/map")["msg"]["markers"][0];
            assert_eq!(marker["ns"], "segments");
            assert_eq!(marker["type"], 5);
            assert_eq!(num(&marker["points"][1]["y"]), 4.0);
            assert_eq!(marker["text"], "wall");
        }
        std::fs::remove_file(&dump).unwrap();
    }
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}
