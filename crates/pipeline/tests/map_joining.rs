//! Local map joining on a real log with the scan-matching front end (the `real` preset).

use segslam_pipeline::{RunConfig, RunOptions, RunSummary, Slam, Source};

/// The whole intel log, `local-maps` and `ekf-shape` with the `real` preset (the front end's
/// fused increments): map joining's relations error below the shape-constrained EKF's, and
/// below 0.15 m (0.076 against 0.252 m at 956a68f, `docs/results.md`, local map joining).
/// With the wheels' wall model noise a new local map's walls held its heading so loosely
/// that `local-maps` drifted 20° over the log (0.90 m); this guards against that. Skips when
/// `SEGSLAM_DATA` is unset; fails when it is set and intel is missing or broken.
#[test]
fn intel_local_maps_with_the_front_end_beat_ekf_shape() {
    let Some(d) = segslam_io::datasets::open_if_configured("intel").expect("intel") else {
        return;
    };
    let relations = d.relations.clone().expect("intel has relations");
    let mut error = Vec::new();
    for name in ["local-maps", "ekf-shape"] {
        let mut config = RunConfig::real();
        config.estimator = config.estimator.with_kind(name).expect("registered");
        let source = Source::carmen(d.log.clone(), "intel", config.odometry.carmen).expect("ok");
        let mut slam = Slam::new(config).expect("valid configuration");
        let result = slam.run(source, &RunOptions { max_scans: None }, &mut []).expect("runs");
        assert!(result.stopped.is_none(), "{name}: {:?}", result.stopped);
        let summary = RunSummary::new(&result, Some(&relations)).expect("summary");
        let rel = summary.relations.as_ref().expect("relations");
        println!(
            "intel, {name}, front end: relations {:.3} m {:.2}° (n {}), {} features",
            rel.trans_mean, rel.rot_mean_deg, rel.n, summary.features
        );
        assert_eq!(rel.n, 2984, "{name}: every relation of intel is among its scans");
        error.push(rel.trans_mean);
    }
    assert!(error[0] < error[1], "local-maps {} m against ekf-shape {} m", error[0], error[1]);
    assert!(error[0] < 0.15, "local-maps {} m", error[0]);
}
