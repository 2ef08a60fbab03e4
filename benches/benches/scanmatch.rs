//! Benchmarks of the scan-matching front end on a simulated office log (361 beams, 1 cm range
//! noise, `LogConfig::standard(1)`), round-robin over 64 consecutive scan pairs:
//!
//! - `scanmatch/match/361`: one point-to-line ICP match of a scan against the previous one
//!   (its points, normals and k-d tree built beforehand), from the wheel odometry's guess;
//! - `scanmatch/points/361`: a scan's points and normals (done once per scan);
//! - `scanmatch/points-deskewed/361`: the same, de-skewed for the sensor's motion over its
//!   sweep (the `real` preset);
//! - `scanmatch/frontend/361`: one whole front-end step (points, match, fusion, calibration,
//!   keyframes), over the log in order.

use std::hint::black_box;

use criterion::criterion_main;
use segslam_geometry::Pose2;
use segslam_scanmatch::{
    FrontEndConfig, IcpConfig, IncrementSource, PointsConfig, Reference, ScanOdometry, ScanPoints,
    match_scan,
};
use segslam_sim::{LogConfig, simulate_log, worlds};

const PAIRS: usize = 64;

fn benches() {
    let mut c = segslam_benches::criterion();
    let world = worlds::by_name("office").expect("a world");
    let log = simulate_log(&world, &LogConfig::standard(1)).expect("a log");
    let pc = PointsConfig::default();
    let icp = IcpConfig::default();
    let scans: Vec<_> = log.scans.iter().skip(100).take(PAIRS + 1).collect();
    let points: Vec<ScanPoints> =
        scans.iter().map(|s| ScanPoints::from_scan(&s.scan, &pc)).collect();
    let pairs: Vec<(Reference, Pose2)> = (0..PAIRS)
        .map(|k| {
            let guess = scans[k].odometry_pose.between(&scans[k + 1].odometry_pose);
            (Reference::new([(&points[k], Pose2::IDENTITY)]), guess)
        })
        .collect();
    let mut k = 0;
    c.bench_function("scanmatch/match/361", |b| {
        b.iter(|| {
            k = (k + 1) % PAIRS;
            let (reference, guess) = &pairs[k];
            black_box(match_scan(reference, &points[k + 1], guess, &icp).ok())
        });
    });
    let mut k = 0;
    c.bench_function("scanmatch/points/361", |b| {
        b.iter(|| {
            k = (k + 1) % PAIRS;
            black_box(ScanPoints::from_scan(&scans[k].scan, &pc))
        });
    });
    // The `real` preset's path: de-skewed for a robot at 0.5 m/s and 90°/s over a SICK
    // LMS's sweep.
    let t = segslam_scanmatch::SICK_LMS_SWEEP_TIME;
    let sweep = Pose2::new(0.5 * t, 0.0, std::f64::consts::FRAC_PI_2 * t);
    let mut k = 0;
    c.bench_function("scanmatch/points-deskewed/361", |b| {
        b.iter(|| {
            k = (k + 1) % PAIRS;
            black_box(ScanPoints::from_moving_scan(&scans[k].scan, &pc, &sweep))
        });
    });
    let noise = log.config.odometry.noise;
    let mut fe =
        ScanOdometry::new(IncrementSource::Fused, FrontEndConfig::default(), noise).expect("valid");
    let mut k = 0;
    c.bench_function("scanmatch/frontend/361", |b| {
        b.iter(|| {
            k = (k + 1) % log.scans.len();
            let wheel = (k > 0).then(|| {
                let u = log.scans[k - 1].odometry_pose.between(&log.scans[k].odometry_pose);
                (u, noise.covariance(&u))
            });
            black_box(fe.step(&log.scans[k].scan, wheel).expect("finite"))
        });
    });
    c.final_summary();
}

criterion_main!(benches);
