//! `ekf-sequential` against the built-in batched `ekf`: the same to rounding where the model
//! is linear, close where it is not, and run end to end by the pipeline on a simulated world.

use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, EstimatorConfig, GlobalEkf};
use segslam_example_estimator::{SequentialEkf, registry};
use segslam_geometry::nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{Gaussian, Observation, Pose2};
use segslam_pipeline::{RunConfig, RunOptions, RunSummary, Slam, Source};
use segslam_sim::{LogConfig, simulate_log, worlds};

/// Points seen from a robot whose heading is known exactly (no heading noise, no initial
/// heading uncertainty): the pairing constraint is then linear in the positions, and
/// sequential Kalman updates equal the batched one.
#[test]
fn sequential_equals_batched_where_the_model_is_linear() {
    let gap = compare(0.0);
    assert!(gap < 1e-12, "linear: the two differ by {gap:e}");
    // With an uncertain heading the model is not linear, and the relinearisation shows.
    let gap = compare(1e-2);
    assert!(gap > 1e-6, "nonlinear: the two differ by only {gap:e}");
}

/// Runs both filters on the same points with the given heading variance (initial and per
/// step), asserting they pair alike; returns the largest difference of their robots and
/// features over the run.
fn compare(heading_var: f64) -> f64 {
    let start =
        Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&[1e-2, 1e-2, heading_var].into()))
            .expect("valid");
    let config = EkfConfig::paper();
    let mut batched = GlobalEkf::new(config, &start).expect("ekf");
    let mut sequential = SequentialEkf::new(&config, &start, "ekf-sequential").expect("ekf");
    let r = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
    let q = Matrix3::from_diagonal(&[4e-4, 1e-4, 0.1 * heading_var].into());
    let mut gap = 0.0f64;
    let landmarks: Vec<Pose2> = (0..8)
        .map(|i| Pose2::new(1.0 + f64::from(i), if i % 2 == 0 { 2.0 } else { -1.5 }, 0.0))
        .collect();
    let mut truth = Pose2::IDENTITY;
    for step in 0..12 {
        if step > 0 {
            let u = Pose2::new(0.5, 0.02 * f64::from(step % 3), 0.0);
            truth = truth.compose(&u);
            // The odometry reads a little off; both filters get the same reading.
            let read = Pose2::new(u.x + 0.01, u.y - 0.005, 0.0);
            batched.predict(&read, &q).expect("predict");
            sequential.predict(&read, &q).expect("predict");
        }
        let seen: Vec<Observation> = landmarks
            .iter()
            .enumerate()
            .filter(|(_, l)| (l.translation() - truth.translation()).norm() < 4.0)
            .map(|(i, l)| {
                let z = truth.between(l).translation() + Vector2::new(0.01, -0.02);
                Observation::point(&z, &r).expect("valid").with_id(i as u64)
            })
            .collect();
        let a = batched.update(&seen, &KnownCorrespondences).expect("update");
        let b = sequential.update(&seen, &KnownCorrespondences).expect("update");
        assert_eq!(a.paired, b.paired);
        assert_eq!(a.added, b.added);
        if heading_var == 0.0 {
            assert!((a.nis - b.nis).abs() < 1e-9 * (1.0 + a.nis), "NIS {} vs {}", a.nis, b.nis);
        }
        let (ra, rb) = (batched.robot(), sequential.robot());
        gap = gap.max((ra.mean.to_vector() - rb.mean.to_vector()).amax());
        gap = gap.max((ra.cov - rb.cov).amax());
        for (fa, fb) in batched.features().iter().zip(sequential.features()) {
            gap = gap.max(
                (fa.world_from_feature.to_vector() - fb.world_from_feature.to_vector()).amax(),
            );
            gap = gap.max((fa.cov - fb.cov).amax());
        }
    }
    assert!(batched.num_features() == 8 && sequential.num_features() == 8);
    gap
}

/// The pipeline runs the estimator from its registry on a simulated world, as it runs the
/// built-ins; `cargo xtask run` does the same through `xtask::run_cli` with this registry
/// (`tests/xtask.rs`).
#[test]
fn the_pipeline_runs_it_on_a_simulated_world() {
    let registry = registry().expect("registers");
    let world = worlds::builtin("loop").expect("built-in");
    let log = simulate_log(&world, &LogConfig::standard(2)).expect("simulates");
    let mut summaries = Vec::new();
    for name in ["ekf", "ekf-sequential"] {
        let mut config = RunConfig::simulator();
        config.estimator = registry.with_kind(&config.estimator, name).expect("registered");
        let default = registry.normalize(&EstimatorConfig::named(name)).expect("valid");
        assert_eq!(config.estimator, default);
        let mut slam = Slam::with_registry(config, registry.clone()).expect("valid");
        let result = slam
            .run(Source::simulated(log.clone()), &RunOptions::default(), &mut [])
            .expect("runs");
        assert!(result.stopped.is_none(), "{name}: {:?}", result.stopped);
        let summary = RunSummary::new(&result, None).expect("summary");
        assert_eq!(summary.estimator, name);
        let health = summary.covariance_health.as_ref().expect("checked");
        assert!(health.healthy && health.full_matrix, "{name}: {health:?}");
        assert!(health.scope.contains(name), "{}", health.scope);
        summaries.push(summary);
    }
    let (batched, sequential) = (&summaries[0], &summaries[1]);
    println!(
        "loop, seed 2: ATE ekf {:.4} m, ekf-sequential {:.4} m (odometry {:.3} m); ANEES {:.2} \
         vs {:.2}; features {} vs {}",
        batched.ate_rmse.unwrap_or(f64::NAN),
        sequential.ate_rmse.unwrap_or(f64::NAN),
        sequential.odometry_ate_rmse.unwrap_or(f64::NAN),
        batched.anees.unwrap_or(f64::NAN),
        sequential.anees.unwrap_or(f64::NAN),
        batched.features,
        sequential.features
    );
    let ate = sequential.ate_rmse.expect("ground truth");
    assert!(ate < 0.1 && ate < 0.5 * sequential.odometry_ate_rmse.expect("truth"), "ATE {ate}");
    let pairings = sequential.pairings.expect("simulated walls");
    assert_eq!(pairings.mismatched, 0, "no pairing with another wall");
    let ratio = sequential.features as f64 / batched.features as f64;
    assert!(
        (0.8..1.25).contains(&ratio),
        "{} vs {} features",
        sequential.features,
        batched.features
    );
}
