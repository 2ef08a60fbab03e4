//! ROS 2 messages against bags written by an independent implementation (the `rosbags` Python
//! package, `fixtures/ros2/make_bags.py`): every message of the MCAP bag decoded and compared,
//! field by field, with what the script says it wrote (`expected.json`).

#![cfg(feature = "mcap")]
#![allow(clippy::unwrap_used, clippy::float_cmp, reason = "test code: exact values are checked")]

use std::path::PathBuf;

use segslam_io::ros2::{
    CdrReader, Endianness, Header, Ros2Bag, Ros2Message, Storage, Transform3, decode,
};
use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/ros2").join(name)
}

/// A float of `expected.json`: a number, or `"nan"`, `"inf"`, `"-inf"`.
fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) if s == "nan" => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        _ => v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")),
    }
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(num).collect()
}

fn check_header(h: &Header, f: &Value) {
    assert_eq!(h.stamp.nanos(), f["stamp_ns"].as_i64().unwrap());
    assert_eq!(h.frame_id, f["frame_id"].as_str().unwrap());
}

fn check_pose(p: &Transform3, position: &Value, orientation: &Value) {
    assert_eq!(p.translation.to_vec(), nums(position));
    assert_eq!(p.rotation.to_vec(), nums(orientation));
}

fn check(msg: &Ros2Message, f: &Value) {
    match msg {
        Ros2Message::LaserScan(s) => {
            check_header(&s.header, f);
            for (got, key) in [
                (s.angle_min, "angle_min"),
                (s.angle_max, "angle_max"),
                (s.angle_increment, "angle_increment"),
                (s.time_increment, "time_increment"),
                (s.scan_time, "scan_time"),
                (s.range_min, "range_min"),
                (s.range_max, "range_max"),
            ] {
                assert_eq!(f64::from(got), num(&f[key]), "{key}");
            }
            let (ranges, expected) = (&s.ranges, nums(&f["ranges"]));
            assert_eq!(ranges.len(), expected.len());
            assert!(ranges.iter().zip(&expected).all(|(a, b)| same(f64::from(*a), *b)));
            assert!(ranges.iter().any(|r| r.is_nan()) && ranges.iter().any(|r| r.is_infinite()));
            let intensities: Vec<f64> = s.intensities.iter().map(|v| f64::from(*v)).collect();
            assert_eq!(intensities, nums(&f["intensities"]));
        }
        Ros2Message::Odometry(o) => {
            check_header(&o.header, f);
            assert_eq!(o.child_frame_id, f["child_frame_id"].as_str().unwrap());
            check_pose(&o.pose, &f["position"], &f["orientation"]);
            assert_eq!(o.pose_covariance.to_vec(), nums(&f["pose_covariance"]));
        }
        Ros2Message::Tf(transforms) => {
            let expected = f["transforms"].as_array().unwrap();
            assert_eq!(transforms.len(), expected.len());
            for (t, e) in transforms.iter().zip(expected) {
                check_header(&t.header, e);
                assert_eq!(t.child_frame_id, e["child_frame_id"].as_str().unwrap());
                check_pose(&t.transform, &e["translation"], &e["rotation"]);
            }
        }
        Ros2Message::Pose(p) => {
            check_header(&p.header, f);
            check_pose(&p.pose, &f["position"], &f["orientation"]);
            assert!(p.covariance.is_none());
        }
        other => panic!("the fixtures hold no {other:?}"),
    }
}

/// Reads a fixture bag folder and checks every message against `expected.json`; returns the
/// laser's mounting from `/tf_static` and how many messages were big-endian.
fn check_bag(name: &str) -> (usize, Transform3, usize, Vec<i64>) {
    let dir = fixture(name);
    let bag = Ros2Bag::open(&dir).unwrap();
    let expected: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let expected = expected["messages"].as_array().unwrap();
    assert_eq!(bag.messages.len(), expected.len(), "{name}");
    let mut laser = None;
    let mut big = 0;
    let mut scan_times = Vec::new();
    for (m, e) in bag.messages.iter().zip(expected) {
        assert_eq!(m.topic, e["topic"].as_str().unwrap());
        assert_eq!(m.msgtype, e["type"].as_str().unwrap());
        assert_eq!(m.bag_time_ns, e["bag_time_ns"].as_i64().unwrap());
        let endianness = CdrReader::new(&m.data).unwrap().endianness();
        let is_big = endianness == Endianness::Big;
        assert_eq!(is_big, e["big_endian"].as_bool().unwrap(), "{}", m.topic);
        big += usize::from(is_big);
        let msg = decode(&m.msgtype, &m.data).unwrap().expect("a known type");
        check(&msg, &e["fields"]);
        match &msg {
            Ros2Message::Tf(t) if m.topic == "/tf_static" => laser = Some(t[0].transform),
            Ros2Message::LaserScan(s) => scan_times.push(s.header.stamp.nanos()),
            _ => {}
        }
    }
    for t in &bag.topics {
        assert_eq!(t.count, bag.messages.iter().filter(|m| m.topic == t.name).count());
    }
    (bag.messages.len(), laser.unwrap(), big, scan_times)
}

fn check_laser(laser: &Transform3) {
    // The laser's mounting: 0.12 m ahead, 0.05 m left, turned 0.02 rad.
    assert_eq!(laser.translation, [0.12, 0.05, 0.0]);
    assert!((laser.yaw().unwrap() - 0.02).abs() < 1e-15);
}

#[test]
fn the_independently_written_mcap_bag_decodes_message_by_message() {
    let (n, laser, big, times) = check_bag("corridor-mcap");
    assert_eq!(n, 121, "1 static TF, 40 odometry, 40 TF, 20 scans, 20 reference poses");
    assert_eq!(big, 0);
    assert!(times.windows(2).all(|w| w[0] < w[1]));
    check_laser(&laser);
    let bag = Ros2Bag::open(fixture("corridor-mcap")).unwrap();
    assert_eq!(bag.storage, Storage::Mcap);
    // The single file reads the same as its folder.
    let file = Ros2Bag::open(fixture("corridor-mcap/corridor-mcap.mcap")).unwrap();
    assert_eq!(file.messages, bag.messages);
}

#[test]
fn the_independently_written_sqlite_bag_decodes_big_endian_and_out_of_order() {
    let (n, laser, big, times) = check_bag("corridor-sqlite");
    assert_eq!(n, 61, "1 static TF, 40 TF, 20 scans");
    assert_eq!(big, 10, "every other scan big-endian");
    // Scans 7 and 8 were written out of time order.
    assert!(times[7] > times[8], "{times:?}");
    check_laser(&laser);
    let bag = Ros2Bag::open(fixture("corridor-sqlite")).unwrap();
    assert_eq!(bag.storage, Storage::Sqlite);
    assert!(bag.topics_of("nav_msgs/msg/Odometry").next().is_none());
}

#[test]
fn bags_that_are_not_say_why() {
    let e = Ros2Bag::open(fixture("no-such-bag")).unwrap_err();
    assert!(e.to_string().contains("no such bag folder or file"), "{e}");
    let e = Ros2Bag::open(fixture("make_bags.py")).unwrap_err();
    assert!(e.to_string().contains("expected a .mcap or .db3 file"), "{e}");
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("ros2-bad-bags");
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.db3");
    std::fs::write(&junk, b"not a database at all, just text").unwrap();
    let e = Ros2Bag::open(&junk).unwrap_err();
    assert!(e.to_string().contains("SQLite"), "{e}");
    let cut = dir.join("cut.mcap");
    let bytes = std::fs::read(fixture("corridor-mcap/corridor-mcap.mcap")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = Ros2Bag::open(&cut).unwrap_err();
    assert!(e.to_string().contains("MCAP"), "{e}");
    let folder = dir.join("missing-file");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::write(
        folder.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  relative_file_paths:\n  - gone.db3\n",
    )
    .unwrap();
    let e = Ros2Bag::open(&folder).unwrap_err();
    assert!(e.to_string().contains("names gone.db3"), "{e}");
}

#[test]
fn a_message_decoded_as_another_type_is_an_error_not_garbage() {
    let dir = fixture("corridor-mcap");
    let bytes = std::fs::read(dir.join("corridor-mcap.mcap")).unwrap();
    let scan = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .find(|m| m.channel.topic == "/scan")
        .unwrap();
    for other in
        ["nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage", "geometry_msgs/msg/PoseStamped"]
    {
        let e = decode(other, &scan.data).unwrap_err();
        assert!(!e.why.is_empty(), "{other}: {e}");
    }
    // Every cut of a scan fails cleanly.
    for cut in 0..scan.data.len() {
        assert!(decode("sensor_msgs/msg/LaserScan", &scan.data[..cut]).is_err(), "cut at {cut}");
    }
    assert_eq!(decode("std_msgs/msg/String", &scan.data).unwrap(), None);
}

#[test]
fn both_bags_read_as_the_same_laser_log() {
    use segslam_geometry::OdometryReading;
    use segslam_io::ros2::{OdometrySource, Ros2Log, Ros2LogConfig};
    let config = Ros2LogConfig::default();
    let mcap =
        Ros2Log::from_bag(&Ros2Bag::open(fixture("corridor-mcap")).unwrap(), &config).unwrap();
    let sqlite =
        Ros2Log::from_bag(&Ros2Bag::open(fixture("corridor-sqlite")).unwrap(), &config).unwrap();
    println!("mcap: {:?}\nsqlite: {:?}", mcap.notes, sqlite.notes);
    assert!(mcap.notes.iter().any(|n| n == "odometry from /odom"));
    assert!(sqlite.notes.iter().any(|n| n == "odometry from /tf (odom -> base_link)"));
    assert!(sqlite.notes.iter().any(|n| n.contains("1 scans out of time order")));
    for log in [&mcap, &sqlite] {
        assert_eq!(log.scans.len(), 20);
        assert_eq!(log.odometry.len(), 40);
        assert!(log.scans.windows(2).all(|w| w[0].timestamp < w[1].timestamp));
        let m = log.robot_from_sensor;
        assert!(
            (m.x - 0.12).abs() < 1e-15
                && (m.y - 0.05).abs() < 1e-15
                && (m.theta - 0.02).abs() < 1e-15
        );
        assert!(log.scans.iter().all(|s| s.robot_from_sensor == m && s.ranges.len() == 181));
    }
    // The same drive: the same scans (big-endian or not) and the same odometry, from /odom
    // in one bag and from TF in the other.
    assert_eq!(mcap.scans.len(), sqlite.scans.len());
    for (a, b) in mcap.scans.iter().zip(&sqlite.scans) {
        assert_eq!(a.timestamp, b.timestamp);
        assert!(a.ranges.iter().zip(&b.ranges).all(|(x, y)| same(*x, *y)));
    }
    let poses = |log: &Ros2Log| -> Vec<(f64, f64, f64, f64)> {
        log.odometry
            .iter()
            .map(|o| match o.reading {
                OdometryReading::Pose(p) => (o.timestamp, p.x, p.y, p.theta),
                OdometryReading::Increment(_) => panic!("poses expected"),
            })
            .collect()
    };
    let (pa, pb) = (poses(&mcap), poses(&sqlite));
    for (a, b) in pa.iter().zip(&pb) {
        assert_eq!(a.0, b.0);
        assert!(
            (a.1 - b.1).abs() < 1e-12 && (a.2 - b.2).abs() < 1e-12 && (a.3 - b.3).abs() < 1e-12
        );
    }
    assert_eq!(mcap.reference.len(), 20);
    assert!(sqlite.reference.is_empty());
    // Odometry from TF asked for on the MCAP bag: the same poses as from /odom.
    let tf = Ros2LogConfig { odometry: OdometrySource::Tf, ..Ros2LogConfig::default() };
    let mcap_tf =
        Ros2Log::from_bag(&Ros2Bag::open(fixture("corridor-mcap")).unwrap(), &tf).unwrap();
    assert_eq!(poses(&mcap_tf), pa);
    // Topics that are not there.
    let named =
        Ros2LogConfig { scan_topic: Some("/front_scan".into()), ..Ros2LogConfig::default() };
    let e =
        Ros2Log::from_bag(&Ros2Bag::open(fixture("corridor-mcap")).unwrap(), &named).unwrap_err();
    assert!(e.to_string().contains("no sensor_msgs/msg/LaserScan topic /front_scan"), "{e}");
    let topic = Ros2LogConfig { odometry: OdometrySource::Topic, ..Ros2LogConfig::default() };
    let e =
        Ros2Log::from_bag(&Ros2Bag::open(fixture("corridor-sqlite")).unwrap(), &topic).unwrap_err();
    assert!(e.to_string().contains("no nav_msgs/msg/Odometry topic"), "{e}");
}
