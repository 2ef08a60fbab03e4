//! The front end's covariance is honest: on simulated worlds with ground truth, the NEES of
//! the scan-only increments lies inside its χ² band, in the corridor world too, and the
//! corridor's degenerate stretches are detected.

use nalgebra::Matrix3;
use segslam_geometry::{GaussianSpace, chi2_quantile};
use segslam_scanmatch::{FrontEndConfig, IncrementSource, ScanOdometry, StepStatus};
use segslam_sim::{LogConfig, SimulatedLog, simulate_log, worlds};

fn log(world: &str, seed: u64) -> SimulatedLog {
    let world = worlds::by_name(world).expect("a built-in world");
    simulate_log(&world, &LogConfig::standard(seed)).expect("a log")
}

/// What a run of the front end over a simulated log measured.
struct Measured {
    nees: Vec<f64>,
    degenerate: usize,
    failed: usize,
    steps: usize,
    keyframes: usize,
}

fn run(log: &SimulatedLog, source: IncrementSource) -> Measured {
    let noise = log.config.odometry.noise;
    let mut config = FrontEndConfig::default();
    config.calibration.noise = false;
    config.calibration.systematic = false;
    let mut fe = ScanOdometry::new(source, config, noise).expect("valid");
    let mut out = Measured { nees: Vec::new(), degenerate: 0, failed: 0, steps: 0, keyframes: 0 };
    for (k, s) in log.scans.iter().enumerate() {
        let wheel = (k > 0).then(|| {
            let u = log.scans[k - 1].odometry_pose.between(&s.odometry_pose);
            (u, noise.covariance(&u))
        });
        let step = fe.step(&s.scan, wheel).expect("finite input");
        out.steps += 1;
        out.keyframes += usize::from(step.keyframe);
        match step.status {
            StepStatus::Degenerate => out.degenerate += 1,
            StepStatus::Failed | StepStatus::Rejected => out.failed += 1,
            _ => {}
        }
        if k == 0 || step.status != StepStatus::Matched {
            continue;
        }
        let Some((u, cov)) = step.scan_only else { continue };
        let truth = log.scans[k - 1].world_from_robot.between(&s.world_from_robot);
        let e = u.residual(&truth);
        let inv: Matrix3<f64> = cov.try_inverse().expect("invertible");
        out.nees.push((e.transpose() * inv * e)[(0, 0)]);
    }
    out
}

/// The two-sided 99 % band of the mean of `n` independent χ²(3) values.
///
/// The increments matched against one keyframe share its noise, so the NEES values are not
/// independent; the band is taken for as many values as there were keyframes (fewer, so
/// wider).
fn band(n: usize) -> (f64, f64) {
    let dof = 3.0 * n as f64;
    let lo = chi2_quantile(dof, 0.005).expect("quantile") / n as f64;
    let hi = chi2_quantile(dof, 0.995).expect("quantile") / n as f64;
    (lo, hi)
}

fn check(world: &str, seed: u64) -> Measured {
    let m = run(&log(world, seed), IncrementSource::ScanMatched);
    let n = m.nees.len();
    let mean = m.nees.iter().sum::<f64>() / n as f64;
    let (lo, hi) = band(m.keyframes.min(n));
    println!(
        "{world} seed {seed}: {n} matched increments of {} scans ({} keyframes), mean NEES \
         {mean:.2} (99 % band {lo:.2}-{hi:.2}), {} degenerate, {} failed",
        m.steps, m.keyframes, m.degenerate, m.failed
    );
    assert!(
        (n + m.degenerate) * 100 >= m.steps * 97,
        "most scans match: {n} and {} degenerate of {}",
        m.degenerate,
        m.steps
    );
    assert!(mean > lo && mean < hi, "{world}: mean NEES {mean} outside [{lo}, {hi}]");
    m
}

/// The office (seed 1) and the corridor (seed 2) are where `IcpConfig::covariance_scale` was
/// measured; the loop (seed 3) and the triangle (seed 4) are held out.
#[test]
fn scan_only_increments_are_consistent_in_the_office() {
    let m = check("office", 1);
    assert!(m.failed * 100 <= m.steps, "{} of {} matches failed", m.failed, m.steps);
    assert_eq!(m.degenerate, 0, "an office constrains every direction");
}

#[test]
fn scan_only_increments_are_consistent_in_the_corridor_where_some_are_degenerate() {
    let m = check("corridor", 2);
    assert!(m.degenerate * 5 > m.steps, "a corridor is often degenerate: {}", m.degenerate);
}

#[test]
fn scan_only_increments_are_consistent_in_held_out_worlds() {
    check("loop", 3);
    check("triangle", 4);
}
