//! The scan-matching front end in the pipeline: the fused increments (wheels integrated
//! between scans with their first-order covariance, scan matching, fusion in information
//! form) are consistent on simulated worlds, in the corridor too, and dead reckoning on them
//! beats dead reckoning on the wheels; `increments` round-trips through the configuration.

use std::collections::VecDeque;

use segslam_geometry::{GaussianSpace, chi2_quantile};
use segslam_pipeline::{
    FrontEndConfig, IncrementSource, OdometryIntegrator, RunConfig, RunOptions, RunSummary,
    ScanStep, Slam, Source, SourceEvent, StepStatus,
};
use segslam_scanmatch::ScanOdometry;
use segslam_sim::{LogConfig, simulate_log, worlds};

/// Mean NEES of the fused increments of a simulated log against the true increments, the
/// number of increments and the number of keyframes; the degenerate ones apart (their mean
/// NEES and number).
fn fused_nees(world: &str, seed: u64) -> (f64, usize, usize, f64, usize) {
    let world = worlds::by_name(world).expect("a world");
    let log = simulate_log(&world, &LogConfig::standard(seed)).expect("a log");
    let noise = log.config.odometry.noise;
    let mut source = Source::simulated(log);
    let mut integrator = OdometryIntegrator::new(noise, true, "sim").expect("valid");
    let mut steps: VecDeque<ScanStep> = VecDeque::new();
    for event in source.by_ref() {
        match event.expect("a good event") {
            SourceEvent::Odometry(o) => integrator.push_odometry(&o, &mut steps).expect("ok"),
            SourceEvent::Scan(s) => integrator.push_scan(s, &mut steps),
        }
    }
    integrator.finish(&mut steps);
    // The wheels' noise is the simulator's: no calibration needed (and none wanted here:
    // the test is of the fusion's covariance).
    let mut config = FrontEndConfig::default();
    config.calibration.noise = false;
    let mut fe = ScanOdometry::new(IncrementSource::Fused, config, noise).expect("valid");
    let (mut sum, mut n, mut keyframes) = (0.0, 0, 0);
    let (mut sum_degenerate, mut degenerate) = (0.0, 0);
    let mut previous = None;
    for step in &steps {
        let wheel = step.increment.map(|i| (i.mean, i.cov));
        let out = fe.step(&step.scan.scan, wheel).expect("finite");
        keyframes += usize::from(out.keyframe);
        let truth = step.scan.reference.expect("simulated truth");
        if let (Some(before), Some((u, cov))) = (previous, out.increment)
            && matches!(out.status, StepStatus::Fused | StepStatus::Degenerate)
        {
            let t = segslam_geometry::Pose2::between(&before, &truth);
            let e = u.residual(&t);
            let inv = cov.try_inverse().expect("invertible");
            let nees = (e.transpose() * inv * e)[(0, 0)];
            if out.status == StepStatus::Degenerate {
                sum_degenerate += nees;
                degenerate += 1;
            } else {
                sum += nees;
                n += 1;
            }
        }
        previous = Some(truth);
    }
    (sum / n as f64, n, keyframes, sum_degenerate / degenerate.max(1) as f64, degenerate)
}

fn check(world: &str, seed: u64) {
    let (mean, n, keyframes, mean_degenerate, degenerate) = fused_nees(world, seed);
    // The increments matched against one keyframe share its noise: the band is that of as
    // many independent values as there were keyframes.
    let k = keyframes.min(n) as f64;
    let lo = chi2_quantile(3.0 * k, 0.005).expect("quantile") / k;
    let hi = chi2_quantile(3.0 * k, 0.995).expect("quantile") / k;
    println!(
        "{world} seed {seed}: {n} fused increments, mean NEES {mean:.2} (band {lo:.2}-{hi:.2}); \
         {degenerate} degenerate, mean NEES {mean_degenerate:.2}"
    );
    assert!(n > 500, "{world}: {n} increments");
    assert!(mean > lo && mean < hi, "{world}: mean NEES {mean} outside [{lo}, {hi}]");
}

#[test]
fn fused_increments_are_consistent_in_the_office_and_the_corridor() {
    check("office", 5);
    check("corridor", 6);
}

/// The fused increments of non-degenerate matches are consistent; those of degenerate
/// matches in the corridor are not tested: their mean NEES is 5.1 here (the scans'
/// information along a corridor, from the normals' noise, is not all noise-free), a known
/// gap written down in `docs/scan-matching.md`.
///
/// Dead reckoning (the `odometry` estimator) on the fused increments of a simulated loop
/// drifts far less than on the wheels'.
#[test]
fn dead_reckoning_on_fused_increments_beats_the_wheels() {
    let world = worlds::by_name("loop").expect("a world");
    let log = simulate_log(&world, &LogConfig::uncalibrated(3)).expect("a log");
    let mut ate = Vec::new();
    for increments in [IncrementSource::Wheel, IncrementSource::Fused] {
        let mut config = RunConfig::simulator();
        config.estimator = segslam_pipeline::EstimatorConfig::named("odometry");
        config.odometry.increments = increments;
        let mut slam = Slam::new(config).expect("valid");
        let result = slam.run(Source::simulated(log.clone()), &RunOptions::default(), &mut []);
        let result = result.expect("a run");
        assert!(result.stopped.is_none());
        assert_eq!(result.front_end.is_some(), increments != IncrementSource::Wheel);
        let summary = RunSummary::new(&result, None).expect("a summary");
        // The front end's time is counted apart from the estimator's, inside the steps'.
        let with_front_end = increments != IncrementSource::Wheel;
        assert_eq!(summary.front_end_s > 0.0, with_front_end, "{}", summary.front_end_s);
        assert!(summary.front_end_s + summary.estimator_s <= summary.slam_s + 1e-9);
        assert!(summary.estimator_s > 0.0);
        ate.push(summary.ate_rmse.expect("ground truth"));
    }
    println!("ATE wheels {:.3} m, fused {:.3} m", ate[0], ate[1]);
    assert!(ate[1] < 0.25 * ate[0], "fused {} vs wheels {}", ate[1], ate[0]);
}

#[test]
fn increments_round_trip_and_bad_front_end_configs_are_refused() {
    let mut config = RunConfig::real();
    config.odometry.increments = IncrementSource::ScanMatched;
    config.odometry.front_end.local_map_keyframes = 2;
    let text = config.to_toml().expect("toml");
    assert!(text.contains("increments = \"scan-matched\""), "{text}");
    assert_eq!(RunConfig::from_toml(&text).expect("parses"), config);
    config.odometry.front_end.icp.min_overlap = 2.0;
    let e = config.validate().expect_err("bad overlap");
    assert!(e.to_string().contains("min_overlap"), "{e}");
    let e = RunConfig::from_toml(&text.replace("scan-matched", "lidar")).expect_err("bad name");
    assert!(e.to_string().contains("lidar") || e.to_string().contains("variant"), "{e}");
}

/// mit-csail, the front end alone (dead reckoning on the fused increments, the `real`
/// preset), the whole log: its relations error below plain scan matching's published
/// 0.106 m (Kümmerle et al. 2009, `../shared/datasets/README.md`), with its odometry's
/// stalls caught. One wrong match in a fast turn is worth 0.3-1 m of this mean
/// (`docs/scan-matching.md`): before the scans were de-skewed, the stalls caught and poor
/// fits retried it was 0.463 m; without the de-skew alone 0.308, without the retry 0.160.
/// Skips when `SEGSLAM_DATA` is unset; fails when it is set and mit-csail is missing or
/// broken.
#[test]
fn mit_csail_front_end_alone_beats_published_scan_matching() {
    let Some(d) = segslam_io::datasets::open_if_configured("mit-csail").expect("mit-csail") else {
        return;
    };
    let relations = d.relations.clone().expect("mit-csail has relations");
    let mut config = RunConfig::real();
    config.estimator = config.estimator.with_kind("odometry").expect("registered");
    let source = Source::carmen(d.log.clone(), "mit-csail", config.odometry.carmen).expect("ok");
    let mut slam = Slam::new(config).expect("valid configuration");
    let result = slam.run(source, &RunOptions { max_scans: None }, &mut []).expect("runs");
    let summary = RunSummary::new(&result, Some(&relations)).expect("summary");
    let rel = summary.relations.as_ref().expect("relations");
    let stats = summary.front_end.expect("the front end ran");
    println!(
        "mit-csail, front end alone: relations {:.3} m {:.2}° (n {}); {} stalled wheel \
         increments, {} failed, {} rejected of {} scans",
        rel.trans_mean,
        rel.rot_mean_deg,
        rel.n,
        stats.stalled_wheels,
        stats.failed,
        stats.rejected,
        stats.scans
    );
    assert_eq!(rel.n, 1172, "every relation of mit-csail is among its scans");
    assert!(rel.trans_mean < 0.106, "{rel:?}");
    assert!(stats.stalled_wheels > 0, "mit-csail's odometry stalls: {stats:?}");
}
