//! The SLAM loop end to end on simulated logs: a short run of the standard EKF with JCBB,
//! odometry-only runs against the simulator's own noise model, CARMEN and MCAP sources.

use segslam_estimators::EkfConfig;
use segslam_eval::StampedPose;
use segslam_geometry::Pose2;
use segslam_io::carmen::{CarmenConfig, CarmenLog, CarmenReader};
use segslam_pipeline::summary::{estimated_trajectory, odometry_trajectory};
use segslam_pipeline::{
    CarmenOdometry, EstimatorConfig, FinishView, RunConfig, RunOptions, RunResult, RunSummary,
    Slam, Source, StepHook, StepView,
};
use segslam_sim::{LogConfig, SimulatedLog, simulate_log, worlds};

fn simulate(world: &str, seed: u64) -> SimulatedLog {
    let world = worlds::builtin(world).expect("built-in world");
    simulate_log(&world, &LogConfig::standard(seed)).expect("simulates")
}

fn run(config: RunConfig, source: Source, max_scans: Option<usize>) -> RunResult {
    let mut slam = Slam::new(config).expect("valid configuration");
    slam.run(source, &RunOptions { max_scans }, &mut []).expect("runs")
}

/// The deterministic part of a run: everything but the timings.
fn without_timings(result: &RunResult) -> RunResult {
    let mut r = result.clone();
    r.wall_s = 0.0;
    for s in &mut r.records {
        s.predict_ms = 0.0;
        s.front_end_ms = 0.0;
        s.extract_ms = 0.0;
        s.update_ms = 0.0;
        s.step_ms = 0.0;
    }
    r
}

#[test]
fn a_short_simulated_run_builds_a_healthy_map_and_closes_on_the_truth() {
    let log = simulate("loop", 2);
    let mut steps = 0usize;
    let mut hook = |view: &StepView<'_>| {
        steps += 1;
        assert_eq!(view.record.index + 1, steps);
        assert_eq!(view.record.features, view.estimator.num_features());
        Ok(())
    };
    let mut slam = Slam::new(RunConfig::simulator()).expect("valid");
    let result = slam
        .run(Source::simulated(log.clone()), &RunOptions { max_scans: Some(250) }, &mut [&mut hook])
        .expect("runs");
    assert_eq!(steps, 250);
    assert!(result.stopped.is_none(), "{:?}", result.stopped);
    let summary = RunSummary::new(&result, None).expect("summary");
    println!(
        "loop seed 2, 250 scans: {} features, state {}, ATE {:.3} m (odometry {:.3} m), \
         ANEES {:.2}, pairings {:?}",
        summary.features,
        summary.state_dim,
        summary.ate_rmse.unwrap_or(f64::NAN),
        summary.odometry_ate_rmse.unwrap_or(f64::NAN),
        summary.anees.unwrap_or(f64::NAN),
        summary.pairings
    );
    assert_eq!(summary.scans, 250);
    assert!((20..=60).contains(&summary.features), "{} features", summary.features);
    assert_eq!(summary.state_dim, 3 + 2 * summary.features);
    let health = summary.covariance_health.as_ref().expect("checked");
    assert!(health.healthy, "{health:?}");
    for r in &result.records {
        assert!(
            r.robot.is_finite() && r.robot_cov.iter().all(|v| v.is_finite()),
            "step {}",
            r.index
        );
    }
    // SLAM beats dead reckoning, and stays close to the truth.
    let ate = summary.ate_rmse.expect("ground truth");
    assert!(ate < 0.1, "ATE {ate}");
    assert!(ate < summary.odometry_ate_rmse.expect("odometry"), "no better than odometry");
    let pairings = summary.pairings.expect("labelled");
    assert!(pairings.paired > 800, "{pairings:?}");
    assert!(pairings.mismatched * 100 <= pairings.paired, "{pairings:?}");
    // Deterministic: the same input gives the same run, bit for bit.
    let again = run(RunConfig::simulator(), Source::simulated(log), Some(250));
    assert_eq!(without_timings(&again), without_timings(&result));
}

#[test]
fn odometry_only_reproduces_dead_reckoning_and_its_covariance_is_consistent() {
    // The simulator preset's noise is the simulator's, so the integrated covariance is the
    // true one to first order: over 20 seeds the NEES of the final pose averages 3.
    let mut config = RunConfig::simulator();
    config.estimator = EstimatorConfig::from_name("odometry").expect("built-in");
    let mut finals = Vec::new();
    for seed in 0..20 {
        let log = simulate("corridor", 100 + seed);
        let result = run(config.clone(), Source::simulated(log), Some(150));
        let estimate = estimated_trajectory(&result.records);
        let odometry = odometry_trajectory(&result.records);
        assert_eq!(estimate.len(), odometry.len());
        for (e, o) in estimate.iter().zip(&odometry) {
            assert!(e.pose.between(&o.pose).to_vector().norm() < 1e-9, "t = {}", e.timestamp);
        }
        finals.push(result.records.last().and_then(|r| r.nees).expect("a NEES"));
    }
    let mean = finals.iter().sum::<f64>() / finals.len() as f64;
    // χ²(60) / 20 two-sided 99 % interval: [1.83, 4.59].
    println!("odometry-only NEES of the final pose over 20 seeds: mean {mean:.3}");
    assert!((1.83..=4.59).contains(&mean), "mean NEES {mean}");
}

#[test]
fn every_estimator_runs() {
    let log = simulate("office", 5);
    for name in segslam_pipeline::Registry::builtin().names() {
        let mut config = RunConfig::simulator();
        config.estimator = EstimatorConfig::from_name(name).expect("known");
        let result = run(config, Source::simulated(log.clone()), Some(40));
        assert!(result.stopped.is_none(), "{name}: {:?}", result.stopped);
        assert_eq!(result.records.len(), 40);
        assert_eq!(result.estimator, name);
        assert!(result.health.as_ref().expect("checked").healthy, "{name}");
    }
    let mut explicit = RunConfig::simulator();
    explicit.estimator = EstimatorConfig::new("ekf", &EkfConfig::explicit()).expect("valid");
    let result = run(explicit, Source::simulated(log), Some(40));
    assert!(result.stopped.is_none());
}

/// Counts the steps and records what `finish()` reported.
#[derive(Default)]
struct FinishLog {
    steps: usize,
    finished: Vec<(usize, usize, bool, Pose2)>,
}

impl StepHook for FinishLog {
    fn on_step(&mut self, _view: &StepView<'_>) -> Result<(), String> {
        self.steps += 1;
        Ok(())
    }

    fn on_finish(&mut self, view: &FinishView<'_>) -> Result<(), String> {
        let robot = view.estimator.robot().mean;
        self.finished.push((
            view.last_step,
            view.report.fused.len(),
            view.report.base_changed,
            robot,
        ));
        Ok(())
    }
}

#[test]
fn hooks_see_the_last_join_of_map_joining_after_the_last_step() {
    let log = simulate("loop", 2);
    for (name, deferred) in [("local-maps", true), ("ekf", false)] {
        let mut config = RunConfig::simulator();
        config.estimator = EstimatorConfig::from_name(name).expect("known");
        let mut hook = FinishLog::default();
        let mut slam = Slam::new(config).expect("valid");
        let result = slam
            .run(
                Source::simulated(log.clone()),
                &RunOptions { max_scans: Some(120) },
                &mut [&mut hook],
            )
            .expect("runs");
        assert_eq!(hook.steps, 120);
        assert_eq!(hook.finished.len(), 1, "{name}: on_finish called once");
        let (last, fused, changed, robot) = hook.finished[0];
        assert_eq!(last, 119, "{name}");
        // Map joining joined its last local map there (the walls it shares with the global
        // map fused); the standard EKF had nothing left to do.
        assert_eq!((fused > 0, changed), (deferred, deferred), "{name}: {:?}", hook.finished);
        assert_eq!(result.final_robot, Some(robot), "{name}");
        if !deferred {
            assert_eq!(result.final_robot, Some(result.records[119].robot), "{name}");
        }
    }
}

/// A small CARMEN log: ODOM lines at 10 Hz, FLASER lines at 5 Hz half-way between them, the
/// robot driving along a corridor (walls at y = ±1.5), with the embedded odometry of each
/// laser line the interpolation of the ODOM lines.
fn corridor_log() -> String {
    let mut s = String::new();
    let pose = |t: f64| Pose2::new(0.3 * t, 0.02 * t, 0.01 * t);
    let n = 181;
    for k in 0..40 {
        let t = 0.1 * f64::from(k);
        let p = pose(t);
        s += &format!("ODOM {} {} {} 0 0 0 {t:.6} host {t:.6}\n", p.x, p.y, p.theta);
        if k % 2 == 1 {
            let ts = t + 0.05;
            let q = pose(ts);
            let ranges: Vec<String> = (0..n)
                .map(|i| {
                    let a = q.theta - std::f64::consts::FRAC_PI_2 + (i as f64).to_radians();
                    let (sa, ca) = (a.sin(), a.cos());
                    let r = if sa > 1e-3 {
                        (1.5 - q.y) / sa
                    } else if sa < -1e-3 {
                        (-1.5 - q.y) / sa
                    } else {
                        81.0
                    };
                    let _ = ca;
                    format!("{:.3}", r.min(81.0))
                })
                .collect();
            s += &format!(
                "FLASER {n} {} {} {} {} {} {} {} {ts:.6} host {ts:.6}\n",
                ranges.join(" "),
                q.x,
                q.y,
                q.theta,
                q.x,
                q.y,
                q.theta
            );
        }
    }
    s
}

fn carmen_source(text: &str, odometry: CarmenOdometry) -> Source {
    let reader = CarmenReader::from_reader(
        std::io::Cursor::new(text.as_bytes().to_vec()),
        "corridor.clf",
        CarmenConfig::default(),
    )
    .expect("reader");
    let log = CarmenLog::from_carmen_reader(reader).expect("log");
    Source::carmen(log, "corridor", odometry).expect("source")
}

#[test]
fn carmen_odom_lines_are_interpolated_to_the_embedded_odometry() {
    let text = corridor_log();
    let mut config = RunConfig::real();
    config.estimator = EstimatorConfig::from_name("odometry").expect("built-in");
    let lines = run(config.clone(), carmen_source(&text, CarmenOdometry::OdomLines), None);
    let embedded = run(config.clone(), carmen_source(&text, CarmenOdometry::Embedded), None);
    assert_eq!(lines.records.len(), 20);
    // The last scan comes after the last ODOM line: it keeps that line's pose.
    assert_eq!((lines.odometry.interpolated, lines.odometry.held), (19, 1), "{:?}", lines.odometry);
    assert_eq!(embedded.odometry.at_message, 20, "{:?}", embedded.odometry);
    let a: Vec<StampedPose> = estimated_trajectory(&lines.records);
    let b: Vec<StampedPose> = estimated_trajectory(&embedded.records);
    for (x, y) in a.iter().zip(&b).take(19) {
        // Linear interpolation of a motion linear in (x, y, θ): exact.
        assert!(x.pose.between(&y.pose).translation().norm() < 1e-9, "{} vs {}", x.pose, y.pose);
    }
    // And the whole loop runs on it: two walls, seen at every scan.
    config.estimator = EstimatorConfig::default();
    let slam = run(config, carmen_source(&text, CarmenOdometry::Auto), None);
    assert!(slam.stopped.is_none(), "{:?}", slam.stopped);
    assert!((2..=6).contains(&slam.features.len()), "{} features", slam.features.len());
    let e = CarmenReader::from_reader(
        std::io::Cursor::new(b"FLASER 3 1 1 1 0 0 0 0 0 0 1.0 host 1.0\n".to_vec()),
        "x.clf",
        CarmenConfig::default(),
    )
    .and_then(CarmenLog::from_carmen_reader)
    .map(|log| Source::carmen(log, "x", CarmenOdometry::OdomLines));
    assert!(matches!(e, Ok(Err(_))), "ODOM lines asked for, none in the log");
}

#[test]
fn a_recorded_mcap_run_is_a_source_again() {
    use segslam_io::mcap::{McapReadConfig, McapRun, RecorderConfig, RunRecorder};
    let log = simulate("corridor", 9);
    let dir = std::env::temp_dir().join(format!("segslam-pipeline-mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("run.mcap");
    let mut rec = RunRecorder::create(&path, RecorderConfig::default()).expect("create");
    for o in log.odometry.iter().take(200) {
        rec.odometry(o).expect("odometry");
    }
    let end = log.odometry[199].timestamp;
    let mut num_scans = 0;
    for s in log.scans.iter().filter(|s| s.scan.timestamp <= end) {
        rec.scan(&s.scan).expect("scan");
        rec.reference(s.scan.timestamp, &s.world_from_robot).expect("reference");
        num_scans += 1;
    }
    rec.finish().expect("finish");
    let source =
        Source::mcap(McapRun::read(&path, McapReadConfig::default()).expect("read"), "run")
            .expect("source");
    assert_eq!(source.info().num_scans, Some(num_scans));
    let result = run(RunConfig::simulator(), source, None);
    assert_eq!(result.records.len(), num_scans);
    assert!(
        result.records.iter().all(|r| r.reference.is_some() && r.nees.is_some() || r.index == 0)
    );
    let direct = run(RunConfig::simulator(), Source::simulated(log), Some(num_scans));
    let (a, b) = (estimated_trajectory(&result.records), estimated_trajectory(&direct.records));
    for (x, y) in a.iter().zip(&b) {
        assert!(x.pose.between(&y.pose).to_vector().norm() < 1e-6, "{} vs {}", x.pose, y.pose);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The first 500 scans of intel with the real preset and both estimators: no panic, a
/// bounded number of features, a healthy full covariance, finite estimates, and the
/// relations among those scans no worse than dead reckoning's. Skips when `SEGSLAM_DATA` is
/// unset; fails when it is set and intel is missing or broken.
#[test]
fn the_first_500_scans_of_intel() {
    let Some(d) = segslam_io::datasets::open_if_configured("intel").expect("intel") else {
        return;
    };
    let relations = d.relations.clone().expect("intel has relations");
    for name in ["ekf", "ekf-shape"] {
        let mut config = RunConfig::real();
        config.estimator = config.estimator.with_kind(name).expect("known");
        let source =
            Source::carmen(d.log.clone(), "intel", config.odometry.carmen).expect("a source");
        let result = run(config, source, Some(500));
        assert!(result.stopped.is_none(), "{name}: {:?}", result.stopped);
        assert_eq!(result.records.len(), 500);
        let summary = RunSummary::new(&result, Some(&relations)).expect("summary");
        let health = summary.covariance_health.as_ref().expect("checked");
        let rel = summary.relations.as_ref().expect("relations among the first scans");
        let odo = summary.relations_odometry.as_ref().expect("dead reckoning's");
        println!(
            "intel, 500 scans, {name}: {} features, state {}, relations {:.3} m {:.2}° (n {}), \
             odometry {:.3} m {:.2}°, smallest eigenvalue {:.2e}",
            summary.features,
            summary.state_dim,
            rel.trans_mean,
            rel.rot_mean_deg,
            rel.n,
            odo.trans_mean,
            odo.rot_mean_deg,
            health.min_eigenvalue
        );
        assert!(health.healthy && health.full_matrix, "{name}: {health:?}");
        assert!((10..=120).contains(&summary.features), "{name}: {} features", summary.features);
        for r in &result.records {
            assert!(r.robot.is_finite() && r.robot_cov.iter().all(|v| v.is_finite()));
        }
        assert!(rel.n >= 20, "{name}: {rel:?}");
        assert!(rel.rot_mean_deg <= odo.rot_mean_deg, "{name}: {rel:?} vs {odo:?}");
        assert!(rel.trans_mean <= 2.0 * odo.trans_mean + 0.02, "{name}: {rel:?} vs {odo:?}");
    }
}

/// `auto` takes the ODOM lines while the scans' timestamps never go back, and the odometry
/// embedded in the laser lines otherwise (a scan whose timestamp is wrong would be given the
/// wheels' pose of another instant), read in file order.
#[test]
fn auto_odometry_falls_back_to_the_embedded_poses_when_scan_timestamps_go_back() {
    let text = corridor_log();
    let reader = |text: &str| {
        let config = CarmenConfig {
            order: segslam_io::carmen::RecordOrder::File,
            ..CarmenConfig::default()
        };
        let reader = CarmenReader::from_reader(
            std::io::Cursor::new(text.as_bytes().to_vec()),
            "c.clf",
            config,
        )
        .expect("reader");
        CarmenLog::from_carmen_reader(reader).expect("log")
    };
    let source = Source::carmen(reader(&text), "c", CarmenOdometry::Auto).expect("source");
    assert_eq!(source.info().odometry, segslam_pipeline::OdometryOrigin::Messages);
    // The third scan's timestamp moved 0.5 s back, behind the second's.
    let mut seen = 0;
    let shifted: String = text
        .lines()
        .map(|l| {
            if !l.starts_with("FLASER") {
                return format!("{l}\n");
            }
            seen += 1;
            if seen != 3 {
                return format!("{l}\n");
            }
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            let n = f.len();
            for i in [n - 3, n - 1] {
                let t: f64 = f[i].parse().expect("timestamp");
                f[i] = format!("{:.6}", t - 0.5);
            }
            format!("{}\n", f.join(" "))
        })
        .collect();
    let log = reader(&shifted);
    let source = Source::carmen(log, "c", CarmenOdometry::Auto).expect("source");
    assert_eq!(source.info().odometry, segslam_pipeline::OdometryOrigin::Embedded);
    // Asked for, the ODOM lines are still taken.
    let source = Source::carmen(reader(&shifted), "c", CarmenOdometry::OdomLines).expect("ok");
    assert_eq!(source.info().odometry, segslam_pipeline::OdometryOrigin::Messages);
}
