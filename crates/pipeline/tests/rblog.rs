//! rb-logs (range-bearing point landmarks) through the one SLAM loop: the source hands out
//! ready-made observations, the loop skips extraction, and the result is what driving the
//! estimator by hand gives, bit for bit.

use std::path::Path;

use segslam_association::{AssociatorConfig, KnownCorrespondences};
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, RangeBearing};
use segslam_geometry::nalgebra::Matrix3;
use segslam_geometry::{Gaussian, Observation, Pose2};
use segslam_io::rblog::{RbLog, read_rblog};
use segslam_pipeline::{RunConfig, RunOptions, RunSummary, Slam, Source};

fn fixture() -> RbLog {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/rb/small-seed1.rblog");
    read_rblog(&path).expect("the fixture reads")
}

fn run(log: &RbLog, assoc: &str) -> (segslam_pipeline::RunResult, RunSummary) {
    let noise = log.noise.expect("NOISE");
    let association = AssociatorConfig::from_name(assoc).expect("known");
    let config = RunConfig::range_bearing(noise.odometry, association);
    let mut slam = Slam::new(config).expect("valid");
    let source = Source::rblog(log, "small-seed1").expect("a valid log");
    let result = slam.run(source, &RunOptions::default(), &mut []).expect("runs");
    assert!(result.stopped.is_none(), "{assoc}: {:?}", result.stopped);
    let summary = RunSummary::new(&result, None).expect("summary");
    (result, summary)
}

#[test]
fn the_loop_gives_what_the_estimator_gives_by_hand() {
    let log = fixture();
    let (result, summary) = run(&log, "known");
    // By hand: the estimator at the known start, then per step predict and update.
    let noise = log.noise.expect("NOISE");
    let sensor = RangeBearing::new(noise.range, noise.bearing).expect("sensor");
    let q = Matrix3::from_diagonal(&noise.odometry.map(|s| s * s).into());
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut ekf = GlobalEkf::new(EkfConfig::range_bearing_known(), &start).expect("ekf");
    assert_eq!(result.records.len(), log.steps.len() + 1, "the start, then every step");
    assert_eq!(result.records[0].robot, Pose2::IDENTITY);
    for (k, step) in log.steps.iter().enumerate() {
        if let Some(u) = &step.odometry {
            ekf.predict(u, &q).expect("predict");
        }
        let obs: Vec<Observation> = step
            .observations
            .iter()
            .map(|o| sensor.observation(o.range, o.bearing, Some(o.id)).expect("valid"))
            .collect();
        ekf.update(&obs, &KnownCorrespondences).expect("update");
        let r = &result.records[k + 1];
        assert_eq!(r.robot, ekf.robot().mean, "step {k}");
        assert_eq!(r.robot_cov, ekf.robot().cov, "step {k}");
        assert_eq!(r.observations, obs.len());
    }
    assert_eq!(summary.features, ekf.num_features());
    assert_eq!(summary.state_dim, 3 + 2 * summary.features);
    assert_eq!(summary.source, "rb-log");
    assert_eq!(summary.estimator, "ekf");
}

#[test]
fn every_associator_maps_the_fixture() {
    let log = fixture();
    let seen = log.num_observed_landmarks();
    for assoc in ["known", "nn", "jcbb"] {
        let (_, s) = run(&log, assoc);
        assert_eq!(s.scans, log.steps.len() + 1);
        assert!(s.features >= seen && s.features <= seen + 5, "{assoc}: {} for {seen}", s.features);
        let p = s.pairings.expect("the observations carry their landmark ids");
        assert_eq!(p.labelled, log.num_observations(), "{assoc}");
        assert!(p.mismatched * 200 <= p.paired, "{assoc}: {p:?}");
        let err = s.final_position_error.expect("truth");
        assert!(err < 0.3, "{assoc}: final error {err}");
        let ate = s.ate_rmse.expect("truth");
        assert!(ate < s.odometry_ate_rmse.expect("truth"), "{assoc}: SLAM beats odometry");
        let anees = s.anees.expect("truth");
        assert!(anees > 0.5 && anees < 10.0, "{assoc}: ANEES {anees}");
        assert!(s.covariance_health.expect("checked").healthy);
    }
}

#[test]
fn a_log_without_noise_or_with_a_bad_reading_is_refused_with_where() {
    let mut log = fixture();
    log.noise = None;
    let e = Source::rblog(&log, "x").expect_err("no NOISE");
    assert!(e.to_string().contains("NOISE"), "{e}");
    let mut log = fixture();
    let k = log.steps.iter().position(|s| !s.observations.is_empty()).expect("observations");
    log.steps[k].observations[0].range = f64::NAN;
    let e = Source::rblog(&log, "x").expect_err("a NaN range");
    let text = e.to_string();
    assert!(text.contains(&format!("step {k}")) && text.contains("landmark"), "{text}");
}
