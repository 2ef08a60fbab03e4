//! MCAP: a recorded run reads back equal; every JSON message validates against the JSON
//! schema stored in the file for its channel (and that schema is segslam's copy of the
//! Foxglove one); foxglove.LaserScan channels of other producers are read; broken files give
//! errors, not panics.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    clippy::type_complexity,
    reason = "test helpers: a failing unwrap is a failing test; exact values are what is checked"
)]
#![cfg(feature = "mcap")]

use std::collections::{BTreeMap, BTreeSet};
use std::io::Cursor;

use nalgebra::{Matrix2, Matrix3, Vector2};
use proptest::prelude::*;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2, Segment};
use segslam_io::IoError;
use segslam_io::map::{MapSegment, MapSnapshot};
use segslam_io::mcap::schema::{schema, validate};
use segslam_io::mcap::{
    McapCompression, McapItem, McapReadConfig, McapRun, McapSource, RecorderConfig, RunRecorder,
    ScanOrigin,
};

struct Run {
    scans: Vec<LaserScan>,
    odometry: Vec<Odometry>,
    estimates: Vec<(f64, Pose2, Option<Matrix3<f64>>)>,
    reference: Vec<(f64, Pose2)>,
    maps: Vec<MapSnapshot>,
}

fn run() -> Run {
    let mut r =
        Run { scans: vec![], odometry: vec![], estimates: vec![], reference: vec![], maps: vec![] };
    let mut segments = Vec::new();
    for k in 0..25u32 {
        let t = 976_052_857.337_284 + 0.2 * f64::from(k);
        let a = 0.1 * f64::from(k);
        let truth = Pose2::new(2.0 * a.cos(), 2.0 * a.sin(), a + 1.5);
        let est = truth.compose(&Pose2::new(0.01 * a, -0.02, 0.003));
        let ranges: Vec<f64> = (0..361)
            .map(|i| if (i + k) % 50 == 0 { 81.91 } else { 0.5 + 0.01 * f64::from(i) })
            .collect();
        r.scans.push(
            LaserScan::uniform(
                t,
                -std::f64::consts::FRAC_PI_2,
                std::f64::consts::PI / 360.0,
                ranges,
                0.001,
                81.09,
                Pose2::new(0.04, 0.0, 0.0),
            )
            .unwrap(),
        );
        r.odometry.push(Odometry { timestamp: t - 0.05, reading: OdometryReading::Pose(truth) });
        r.odometry.push(Odometry {
            timestamp: t,
            reading: OdometryReading::Increment(Pose2::new(0.1, 0.0, 0.02)),
        });
        let cov = (k % 3 != 0)
            .then(|| Matrix3::new(0.01, 0.002, 0.0, 0.002, 0.02, 0.001, 0.0, 0.001, 0.003));
        r.estimates.push((t, est, cov));
        r.reference.push((t, truth));
        if k % 5 == 4 {
            let id = u64::from(k);
            let seg = Segment::from_endpoints(Vector2::new(a, 1.0), Vector2::new(a + 1.0, 2.0 + a))
                .unwrap();
            segments.push(MapSegment::new(id, seg, Matrix2::new(1e-3, 1e-4, 1e-4, 2e-4)).unwrap());
            r.maps.push(MapSnapshot { timestamp: t, segments: segments.clone() });
        }
    }
    r
}

fn record(r: &Run, config: RecorderConfig) -> Vec<u8> {
    let mut rec = RunRecorder::new(Cursor::new(Vec::new()), "mem.mcap", config).unwrap();
    let mut maps = r.maps.iter().peekable();
    for (i, scan) in r.scans.iter().enumerate() {
        rec.odometry(&r.odometry[2 * i]).unwrap();
        rec.odometry(&r.odometry[2 * i + 1]).unwrap();
        rec.scan(scan).unwrap();
        let (t, p, c) = &r.estimates[i];
        rec.estimate(*t, p, c.as_ref()).unwrap();
        rec.reference(r.reference[i].0, &r.reference[i].1).unwrap();
        if maps.peek().is_some_and(|m| m.timestamp == scan.timestamp) {
            rec.map(maps.next().unwrap()).unwrap();
        }
    }
    rec.finish().unwrap().into_inner()
}

fn read(bytes: Vec<u8>) -> Result<McapRun, IoError> {
    McapRun::collect(McapSource::from_reader(
        Cursor::new(bytes),
        "mem.mcap",
        McapReadConfig::default(),
    )?)
}

#[test]
fn a_run_reads_back_equal() {
    let r = run();
    for compression in [McapCompression::None, McapCompression::Zstd, McapCompression::Lz4] {
        let bytes = record(&r, RecorderConfig { compression, ..RecorderConfig::default() });
        let back = read(bytes).unwrap();
        assert_eq!(back.scans, r.scans, "{compression:?}");
        assert_eq!(back.odometry, r.odometry);
        assert_eq!(back.maps, r.maps);
        assert_eq!(back.estimates.len(), r.estimates.len());
        for (b, (t, p, c)) in back.estimates.iter().zip(&r.estimates) {
            assert_eq!((b.stamped.timestamp, b.stamped.pose, b.covariance), (*t, *p, *c));
            assert_eq!(b.frame_id, "map");
        }
        for (b, (t, p)) in back.reference.iter().zip(&r.reference) {
            assert_eq!((b.stamped.timestamp, b.stamped.pose), (*t, *p));
        }
        // The foxglove channels read back too (angles and poses to rounding; invalid
        // readings hidden as 0).
        let fox = &back.foxglove_scans["/scan"];
        assert_eq!(fox.len(), r.scans.len());
        for (f, s) in fox.iter().zip(&r.scans) {
            assert!((f.timestamp - s.timestamp).abs() < 1e-6);
            for ((fa, sa), (fr, sr)) in
                f.angles.iter().zip(&s.angles).zip(f.ranges.iter().zip(&s.ranges))
            {
                assert!((fa - sa).abs() < 1e-12);
                assert_eq!(*fr, if s.is_valid_range(*sr) { *sr } else { 0.0 });
            }
        }
        let poses = &back.foxglove_poses["/pose"];
        for (f, (_, p, _)) in poses.iter().zip(&r.estimates) {
            assert!(f.stamped.pose.between(p).to_vector().norm() < 1e-12);
        }
        assert!(back.skipped.contains_key("/tf") && back.skipped.contains_key("/map"));
    }
}

#[test]
fn the_same_run_gives_the_same_bytes() {
    let r = run();
    assert_eq!(record(&r, RecorderConfig::default()), record(&r, RecorderConfig::default()));
}

#[test]
fn every_message_validates_against_its_foxglove_schema() {
    let bytes = record(&run(), RecorderConfig::default());
    let mut per_schema: BTreeMap<String, usize> = BTreeMap::new();
    let mut topics = BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(m.channel.message_encoding, "json");
        assert_eq!(s.encoding, "jsonschema");
        // The schema in the file is the crate's, and parses as JSON.
        let stored: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
        assert_eq!(Some(&stored), schema(&s.name).as_ref(), "{}", s.name);
        assert_eq!(stored["title"], s.name.as_str());
        let msg: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if let Err(e) = validate(&stored, &msg, true) {
            panic!("{} on {}: {e}\n{msg}", s.name, m.channel.topic);
        }
        *per_schema.entry(s.name.clone()).or_default() += 1;
        topics.insert(m.channel.topic.clone());
    }
    println!("validated: {per_schema:?}");
    for name in [
        "foxglove.LaserScan",
        "foxglove.PoseInFrame",
        "foxglove.FrameTransform",
        "foxglove.SceneUpdate",
        "segslam.LaserScan",
        "segslam.Odometry",
        "segslam.PoseEstimate",
        "segslam.MapSnapshot",
    ] {
        assert!(per_schema.get(name).is_some_and(|n| *n > 0), "no {name} message");
    }
    let expected = [
        "/map",
        "/pose",
        "/pose/covariance",
        "/scan",
        "/segslam/estimate",
        "/segslam/map",
        "/segslam/odometry",
        "/segslam/reference",
        "/segslam/scan",
        "/tf",
        "/truth/pose",
    ];
    assert_eq!(topics.iter().map(String::as_str).collect::<Vec<_>>(), expected);
}

#[test]
fn scene_update_draws_segments_and_bands() {
    let r = run();
    let bytes = record(&r, RecorderConfig::default());
    let last_map = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/map")
        .last()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&last_map.data).unwrap();
    let n = r.maps.last().unwrap().segments.len();
    let segs = &v["entities"][0];
    assert_eq!(segs["id"], "map_segments");
    assert_eq!(segs["lines"][0]["type"], 2); // LINE_LIST
    assert_eq!(segs["lines"][0]["points"].as_array().unwrap().len(), 2 * n);
    let bands = &v["entities"][1];
    assert_eq!(bands["lines"].as_array().unwrap().len(), n);
    assert_eq!(bands["lines"][0]["type"], 1); // LINE_LOOP
}

#[test]
fn foxglove_laserscan_channels_of_other_producers_are_read() {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let sid = w.add_schema("foxglove.LaserScan", "jsonschema", b"{}").unwrap();
    let ch = w.add_channel(sid, "/front", "json", &BTreeMap::new()).unwrap();
    let other_sid = w.add_schema("foxglove.LaserScan", "protobuf", b"\x00").unwrap();
    let other = w.add_channel(other_sid, "/proto", "protobuf", &BTreeMap::new()).unwrap();
    let msg = serde_json::json!({
        "timestamp": {"sec": 12, "nsec": 500_000_000},
        "frame_id": "lidar",
        "pose": {"position": {"x": 0.3, "y": 0.0, "z": 0.1}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "start_angle": -1.0, "end_angle": 1.0, "ranges": [1.0, 2.0, 0.0, 4.0, 5.0], "intensities": []
    });
    let header = |channel_id| mcap::records::MessageHeader {
        channel_id,
        sequence: 0,
        log_time: 12_500_000_000,
        publish_time: 0,
    };
    w.write_to_known_channel(&header(ch), &serde_json::to_vec(&msg).unwrap()).unwrap();
    w.write_to_known_channel(&header(other), b"\x01\x02").unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let items: Vec<McapItem> =
        McapSource::from_reader(Cursor::new(bytes.clone()), "x.mcap", McapReadConfig::default())
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
    assert_eq!(items.len(), 2);
    let McapItem::Scan { topic, origin, scan } = &items[0] else { panic!("{:?}", items[0]) };
    assert_eq!(
        (topic.as_str(), origin),
        ("/front", &ScanOrigin::Foxglove { frame_id: "lidar".into() })
    );
    assert_eq!(scan.timestamp, 12.5);
    assert_eq!(scan.angles, vec![-1.0, -0.5, 0.0, 0.5, 1.0]);
    assert_eq!(scan.robot_from_sensor, Pose2::new(0.3, 0.0, 0.0));
    assert!(!scan.is_valid_range(0.0) && scan.is_valid_range(4.0));
    assert!(matches!(&items[1], McapItem::Other { encoding, .. } if encoding == "protobuf"));
    let run = read(bytes).unwrap();
    assert_eq!(run.any_scans().len(), 1);
}

#[test]
fn read_configurations_are_validated() {
    let bad = McapReadConfig { range_min: 5.0, range_max: 1.0, ..McapReadConfig::default() };
    let e = McapSource::from_reader(Cursor::new(Vec::new()), "x", bad).unwrap_err();
    assert!(matches!(e, IoError::Config { .. }), "{e}");
}

#[test]
fn broken_messages_and_files_are_errors() {
    let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
    let sid = w.add_schema("segslam.LaserScan", "jsonschema", b"{}").unwrap();
    let ch = w.add_channel(sid, "/segslam/scan", "json", &BTreeMap::new()).unwrap();
    let h =
        mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 7, publish_time: 0 };
    w.write_to_known_channel(&h, br#"{"timestamp": 1.0, "angles": [0.0], "ranges": []}"#).unwrap();
    w.finish().unwrap();
    let e = read(w.into_inner().into_inner()).unwrap_err();
    match &e {
        IoError::McapMessage { topic, log_time, why, .. } => {
            assert_eq!((topic.as_str(), *log_time), ("/segslam/scan", 7));
            assert!(why.contains("range_min"), "{why}");
        }
        other => panic!("{other}"),
    }
    let good = record(&run(), RecorderConfig::default());
    for cut in [0, 7, good.len() / 3, good.len() - 9] {
        let e = read(good[..cut].to_vec());
        assert!(matches!(e, Err(IoError::Mcap { .. })), "cut at {cut}: {e:?}");
    }
    // Negative or non-finite times cannot be written.
    let mut rec =
        RunRecorder::new(Cursor::new(Vec::new()), "mem", RecorderConfig::default()).unwrap();
    assert!(rec.estimate(-1.0, &Pose2::IDENTITY, None).is_err());
    assert!(rec.estimate(f64::NAN, &Pose2::IDENTITY, None).is_err());
    assert!(rec.estimate(1.0, &Pose2::new(f64::NAN, 0.0, 0.0), None).is_err());
}

#[test]
fn a_cut_recording_reads_up_to_the_cut_with_read_partial() {
    let r = run();
    let good = record(&r, RecorderConfig::default());
    let whole = read(good.clone()).unwrap();
    assert!(whole.truncated.is_none());
    let partial = |bytes: Vec<u8>| {
        McapRun::collect_up_to_error(McapSource::from_reader(
            Cursor::new(bytes),
            "cut.mcap",
            McapReadConfig::default(),
        )?)
    };
    assert_eq!(partial(good.clone()).unwrap(), whole);
    let mut kept_some = false;
    for cut in [good.len() / 4, good.len() / 2, good.len() * 3 / 4, good.len() - 9] {
        match partial(good[..cut].to_vec()) {
            Ok(back) => {
                // What was kept is the start of the run, in order, and says where it stopped.
                let why = back.truncated.as_deref().expect("cut");
                assert!(why.contains("cut.mcap") && why.contains("stopped after"), "{why}");
                let n = back.scans.len();
                assert!(n <= 25);
                assert_eq!(back.scans[..], whole.scans[..n], "cut at {cut}");
                assert_eq!(back.estimates[..], whole.estimates[..back.estimates.len()]);
                kept_some |= n > 0;
            }
            // A cut inside the first chunk leaves no message to keep: still an error.
            Err(e) => assert!(matches!(e, IoError::Mcap { .. }), "cut at {cut}: {e}"),
        }
    }
    assert!(kept_some, "some cut keeps scans");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_the_mcap_reader(mut bytes in proptest::collection::vec(any::<u8>(), 0..1024), magic in any::<bool>()) {
        if magic {
            let mut with = mcap::MAGIC.to_vec();
            with.append(&mut bytes);
            bytes = with;
        }
        let _ = read(bytes);
    }

    #[test]
    fn corrupted_recordings_never_panic(at in any::<proptest::sample::Index>(), byte in any::<u8>()) {
        static GOOD: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        let good = GOOD.get_or_init(|| record(&run(), RecorderConfig { compression: McapCompression::None, ..RecorderConfig::default() }));
        let mut bytes = good.clone();
        let i = at.index(bytes.len());
        bytes[i] ^= byte | 1;
        let _ = read(bytes);
    }
}

#[test]
fn a_real_log_round_trips_through_mcap() {
    let Some(root) = segslam_io::datasets::data_root() else {
        println!("skipped: SEGSLAM_DATA is unset");
        return;
    };
    for name in ["intel", "fr-clinic"] {
        let d = segslam_io::Dataset::open(&root, name).unwrap();
        let scans: Vec<_> = d.log.scans().take(300).collect();
        let mut rec =
            RunRecorder::new(Cursor::new(Vec::new()), "mem", RecorderConfig::default()).unwrap();
        for s in &scans {
            rec.scan(&s.scan).unwrap();
            rec.odometry(&s.odometry()).unwrap();
            rec.estimate(s.scan.timestamp, &s.odometry_pose, None).unwrap();
        }
        let bytes = rec.finish().unwrap().into_inner();
        let back = read(bytes).unwrap();
        assert_eq!(back.scans.len(), scans.len());
        for (b, s) in back.scans.iter().zip(&scans) {
            assert_eq!(b, &s.scan, "{name}");
        }
        assert_eq!(back.odometry, scans.iter().map(|s| s.odometry()).collect::<Vec<_>>());
    }
}
