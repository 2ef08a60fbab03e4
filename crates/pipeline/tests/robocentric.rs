//! The robocentric EKF against the global one on a simulated segment map (the `office`
//! world, known ids), step by step: with exact odometry the two estimate the same robot;
//! with the simulator's noisy odometry they drift apart (docs/results.md, "Robocentric
//! mapping").

use segslam_association::AssociatorConfig;
use segslam_geometry::Pose2;
use segslam_pipeline::{EstimatorConfig, RunConfig, RunOptions, Slam, Source, StepView};
use segslam_sim::{LogConfig, OdometryConfig, simulate_log, worlds};

const SCANS: usize = 160;

/// The robot estimate after every scan, and the number of features at the end.
fn robots(estimator: &str, odometry: OdometryConfig) -> (Vec<Pose2>, usize) {
    let world = worlds::builtin("office").expect("built-in world");
    let log =
        simulate_log(&world, &LogConfig { odometry, ..LogConfig::standard(1) }).expect("simulates");
    let mut config = RunConfig::simulator();
    config.estimator = EstimatorConfig::from_name(estimator).expect("known");
    config.association = AssociatorConfig::from_name("known").expect("known");
    let mut out = Vec::new();
    let mut features = 0;
    let mut hook = |v: &StepView<'_>| {
        out.push(v.estimator.robot().mean);
        features = v.estimator.num_features();
        Ok(())
    };
    let mut slam = Slam::new(config).expect("valid configuration");
    slam.run(Source::simulated(log), &RunOptions { max_scans: Some(SCANS) }, &mut [&mut hook])
        .expect("runs");
    (out, features)
}

/// The largest distance between the two estimators' robots over the run.
fn largest_gap(odometry: OdometryConfig) -> f64 {
    let (a, fa) = robots("ekf", odometry);
    let (b, fb) = robots("robocentric", odometry);
    assert_eq!((a.len(), fa), (b.len(), fb), "the same scans and the same map");
    a.iter().zip(&b).map(|(p, q)| (p.translation() - q.translation()).norm()).fold(0.0, f64::max)
}

#[test]
fn robocentric_tracks_the_global_ekf_with_exact_odometry_only() {
    let exact = largest_gap(OdometryConfig::exact());
    let noisy = largest_gap(OdometryConfig::calibrated());
    println!(
        "office, known ids, {SCANS} scans: largest robot gap ekf vs robocentric, exact \
         odometry {exact:.2e} m, calibrated odometry {noisy:.2e} m"
    );
    assert!(exact < 1e-3, "exact odometry: {exact:e} m");
    assert!(noisy > 3.0 * exact, "noisy {noisy:e} m, exact {exact:e} m");
}
