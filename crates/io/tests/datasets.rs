//! Every dataset under `$SEGSLAM_DATA` reads completely, with the counts, time spans, beam
//! layouts and no-return shares that `../shared/datasets/README.md` (and
//! `belgioioso/README.md`) give. One test per dataset: each skips, saying why, when
//! `SEGSLAM_DATA` is unset, and fails when it is set but the data is missing or broken.

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    clippy::type_complexity,
    reason = "test helpers: a failing unwrap is a failing test; exact values are what is checked"
)]

use segslam_io::carmen::{CarmenReader, CarmenRecord, LaserKind};
use segslam_io::datasets::{Dataset, data_root, spec};

/// What the README says about one log.
struct Expected {
    name: &'static str,
    lines: u64,
    comments: u64,
    scans: usize,
    kind: LaserKind,
    odometry: usize,
    /// First and last `ipc_timestamp` as printed in the README, and the decimals printed.
    span: (f64, f64),
    span_decimals: i32,
    /// Beam counts that occur.
    beams: &'static [usize],
    /// The largest reading of the log (the no-return value, except for mit-killian).
    max_reading: f64,
    /// Readings at or above this are "no return" (the README's count).
    no_return_from: f64,
    /// Share (%) of those readings, as printed, with its tolerance.
    no_return_percent: f64,
    no_return_tolerance: f64,
    relations: Option<usize>,
}

fn check(e: &Expected) {
    let Some(root) = data_root() else {
        println!("skipped: SEGSLAM_DATA is unset (set it to the folder holding `{}`)", e.name);
        return;
    };
    let d = Dataset::open(&root, e.name)
        .unwrap_or_else(|err| panic!("SEGSLAM_DATA is set but {} does not read: {err}", e.name));
    let log = &d.log;
    let st = &log.stats;
    assert_eq!(st.lines, e.lines, "{}: lines", e.name);
    assert_eq!(st.comments, e.comments, "{}: comments", e.name);
    assert_eq!(log.num_scans(), e.scans, "{}: scans", e.name);
    assert!(log.scans().all(|s| s.kind == e.kind), "{}: laser message kind", e.name);
    assert_eq!(log.num_odometry(), e.odometry, "{}: ODOM lines", e.name);
    assert_eq!(
        st.lines,
        st.comments + st.blank + st.scans() + st.odometry + st.unknown_total(),
        "{}: every line accounted for",
        e.name
    );
    let (t0, t1) = log.scan_time_span().expect("scans");
    let (a0, a1) = log.time_span().expect("records");
    let scale = 10f64.powi(e.span_decimals);
    let round = |t: f64| (t * scale).round() / scale;
    // The README prints the span of the scan timestamps, to `span_decimals` decimals.
    for (got, want, what) in [(t0, e.span.0, "first"), (t1, e.span.1, "last")] {
        assert!(
            (round(got) - want).abs() <= 1.01 / scale,
            "{}: {what} timestamp {got} vs README {want}",
            e.name
        );
    }
    assert!(t0 >= a0 && t1 <= a1);
    for s in log.scans() {
        assert!(
            e.beams.contains(&s.scan.len()),
            "{}: {} beams at line {}",
            e.name,
            s.scan.len(),
            s.line
        );
    }
    // The max-range rule: the README's no-return readings are all invalid.
    let (mut total, mut no_return, mut max) = (0usize, 0usize, f64::MIN);
    for s in log.scans() {
        total += s.scan.len();
        for &r in &s.scan.ranges {
            max = max.max(r);
            if r >= e.no_return_from {
                no_return += 1;
                assert!(!s.scan.is_valid_range(r), "{}: line {}: {r} is valid", e.name, s.line);
            }
        }
    }
    assert!((max - e.max_reading).abs() < 1e-9, "{}: largest reading {max}", e.name);
    let pct = 100.0 * no_return as f64 / total as f64;
    assert!(
        (pct - e.no_return_percent).abs() <= e.no_return_tolerance,
        "{}: {pct:.3} % of readings >= {}, README {} %",
        e.name,
        e.no_return_from,
        e.no_return_percent
    );
    // Sorted (or file order for Belgioioso): non-decreasing timestamps after loading.
    if spec(e.name).expect("preset").order == segslam_io::carmen::RecordOrder::Timestamp {
        assert!(log.records.windows(2).all(|w| w[0].timestamp() <= w[1].timestamp()));
    }
    match (e.relations, &d.relations) {
        (Some(n), Some(r)) => assert_eq!(r.len(), n, "{}: relations", e.name),
        (None, None) => {}
        (want, got) => panic!("{}: relations {want:?} vs {:?}", e.name, got.as_ref().map(Vec::len)),
    }
    println!(
        "{}: {} lines, {} scans, {} ODOM, scans {:.6} -> {:.6} ({:.1} s), all records {:.6} -> {:.6}, {:.2} % no-return readings, unknown {:?}",
        e.name,
        st.lines,
        log.num_scans(),
        log.num_odometry(),
        t0,
        t1,
        t1 - t0,
        a0,
        a1,
        pct,
        st.unknown
    );
}

#[test]
fn intel() {
    check(&Expected {
        name: "intel",
        lines: 40_557,
        comments: 11,
        scans: 13_631,
        kind: LaserKind::Front,
        odometry: 26_915,
        span: (976_052_857.3, 976_055_548.6),
        span_decimals: 1,
        beams: &[180],
        max_reading: 81.83,
        no_return_from: 81.83,
        no_return_percent: 2.8,
        no_return_tolerance: 0.05,
        relations: Some(2_984),
    });
    // "631 scan and 602 ODOM timestamps go backwards" in file order.
    let Some(root) = data_root() else { return };
    let reader =
        CarmenReader::open(root.join("intel/intel.clf.gz"), spec("intel").unwrap().config())
            .unwrap();
    let (mut last_scan, mut last_odom, mut back_scan, mut back_odom) = (f64::MIN, f64::MIN, 0, 0);
    for r in reader {
        match r.unwrap() {
            CarmenRecord::Scan(s) => {
                back_scan += usize::from(s.scan.timestamp < last_scan);
                last_scan = s.scan.timestamp;
            }
            CarmenRecord::Odometry(o) => {
                back_odom += usize::from(o.timestamp < last_odom);
                last_odom = o.timestamp;
            }
        }
    }
    assert_eq!((back_scan, back_odom), (631, 602));
}

#[test]
fn aces() {
    check(&Expected {
        name: "aces",
        lines: 14_760,
        comments: 11,
        scans: 7_374,
        kind: LaserKind::Front,
        odometry: 7_375,
        span: (70.29, 1435.81),
        span_decimals: 2,
        beams: &[180],
        max_reading: 50.0,
        no_return_from: 50.0,
        no_return_percent: 0.8,
        no_return_tolerance: 0.05,
        relations: Some(1_279),
    });
}

#[test]
fn fr079() {
    check(&Expected {
        name: "fr079",
        lines: 13_896,
        comments: 11,
        scans: 4_934,
        kind: LaserKind::Front,
        odometry: 8_951,
        span: (1211.52, 2272.97),
        span_decimals: 2,
        beams: &[360],
        max_reading: 81.91,
        no_return_from: 81.91,
        no_return_percent: 2.1,
        no_return_tolerance: 0.05,
        relations: Some(1_685),
    });
}

#[test]
fn mit_csail() {
    check(&Expected {
        name: "mit-csail",
        lines: 1_991,
        comments: 3,
        scans: 1_988,
        kind: LaserKind::Front,
        odometry: 0,
        span: (1_134_864_629.9, 1_134_865_053.9),
        span_decimals: 1,
        beams: &[361],
        max_reading: 81.91,
        no_return_from: 81.91,
        no_return_percent: 3.3,
        no_return_tolerance: 0.05,
        relations: Some(1_172),
    });
}

#[test]
fn fr_clinic() {
    check(&Expected {
        name: "fr-clinic",
        lines: 6_929,
        comments: 12,
        scans: 6_917,
        kind: LaserKind::Robot,
        odometry: 0,
        span: (1_232_658_478.2, 1_232_663_298.3),
        span_decimals: 1,
        beams: &[180, 181],
        max_reading: 81.91,
        no_return_from: 81.8,
        no_return_percent: 12.5,
        no_return_tolerance: 0.05,
        // 2 821 lines, one of them the `#` header.
        relations: Some(2_820),
    });
    let Some(root) = data_root() else { return };
    let d = Dataset::open(&root, "fr-clinic").unwrap();
    let n181 = d.log.scans().filter(|s| s.scan.len() == 181).count();
    assert_eq!((n181, d.log.num_scans() - n181), (1_748, 5_169));
    // The laser is 0.22 m ahead of the robot (laser_pose = robot_pose ⊕ (0.22, 0, 0)).
    for s in d.log.scans() {
        let o = s.scan.robot_from_sensor;
        assert!((o.x - 0.22).abs() < 1e-5 && o.y.abs() < 1e-5 && o.theta.abs() < 1e-5, "{o}");
    }
}

#[test]
fn mit_killian() {
    check(&Expected {
        name: "mit-killian",
        lines: 17_492,
        comments: 12,
        scans: 17_480,
        kind: LaserKind::Front,
        odometry: 0,
        // Synthetic timestamps: 1e9 + 0.1 s × index.
        span: (1e9, 1e9 + 1747.9),
        span_decimals: 1,
        beams: &[180],
        // The README gives no share for Killian; what the preset (51.1 m) rejects.
        max_reading: 51.22,
        no_return_from: 51.06,
        no_return_percent: 0.0,
        no_return_tolerance: 100.0,
        relations: Some(4_677),
    });
}

#[test]
fn belgioioso() {
    check(&Expected {
        name: "belgioioso",
        lines: 5_407,
        comments: 4,
        scans: 395,
        kind: LaserKind::Front,
        odometry: 4_442,
        // Every scan is stamped `1.01893e+09` (checked exactly below).
        span: (1.01893e9, 1.01893e9),
        span_decimals: 0,
        beams: &[361],
        // 699 of 142 595 readings (0.49 %) are exactly 81.91.
        max_reading: 81.91,
        no_return_from: 81.91,
        no_return_percent: 100.0 * 699.0 / 142_595.0,
        no_return_tolerance: 1e-9,
        relations: None,
    });
    let Some(root) = data_root() else { return };
    let d = Dataset::open(&root, "belgioioso").unwrap();
    let st = &d.log.stats;
    assert_eq!(st.unknown.get("PARAM"), Some(&171));
    assert_eq!(st.unknown.get("NEFF"), Some(&395));
    // Every scan timestamp is the truncated `1.01893e+09`: a span of 0, file order kept.
    assert_eq!(d.log.scan_time_span(), Some((1.01893e9, 1.01893e9)));
    assert!(d.log.records.windows(2).all(|w| w[0].line() < w[1].line()));
    let first = d.log.scans().next().unwrap().odometry_pose;
    let last = d.log.scans().last().unwrap().odometry_pose;
    assert!(
        (first.x - 0.067).abs() < 5e-4
            && (first.y + 0.041).abs() < 5e-4
            && (first.theta + 0.507).abs() < 5e-4
    );
    assert!(
        (last.x - 1.440).abs() < 5e-4
            && (last.y - 0.495).abs() < 5e-4
            && (last.theta + 1.866).abs() < 5e-4
    );
    // The corrected trajectory is 219.0 m long.
    let poses: Vec<_> = d.log.scans().map(|s| s.odometry_pose).collect();
    let length: f64 =
        poses.windows(2).map(|w| (w[1].translation() - w[0].translation()).norm()).sum();
    assert!((length - 219.0).abs() < 0.05, "{length}");
}
