//! Scans for the unit tests.

use segslam_geometry::{LaserScan, OdometryNoise, Pose2};

/// A 361-beam scan of a rectangular room `[-w, w] × [-h, h]` from `pose`, noiseless.
pub(crate) fn room_scan(pose: &Pose2, w: f64, h: f64) -> LaserScan {
    room_scan_moving(pose, &Pose2::IDENTITY, w, h)
}

/// [`room_scan`] taken by a sensor that moved by `sweep` (its own frame) from the first beam
/// to the last, uniformly: beam `i` of `n` from `pose ⊕ (f x, f y, f θ)`, `f = i/(n − 1) − ½`.
pub(crate) fn room_scan_moving(pose: &Pose2, sweep: &Pose2, w: f64, h: f64) -> LaserScan {
    let n = 361;
    let a0 = -std::f64::consts::FRAC_PI_2;
    let inc = std::f64::consts::PI / 360.0;
    let ranges = (0..n)
        .map(|i| {
            let f = i as f64 / (n - 1) as f64 - 0.5;
            let pose = pose.compose(&Pose2::new(f * sweep.x, f * sweep.y, f * sweep.theta));
            let a = pose.theta + a0 + i as f64 * inc;
            let (dx, dy) = (a.cos(), a.sin());
            let mut best = f64::INFINITY;
            for (wall, along) in [(w, dx), (-w, dx)] {
                if along.abs() > 1e-12 {
                    let t = (wall - pose.x) / along;
                    if t > 0.0 && (pose.y + t * dy).abs() <= h {
                        best = best.min(t);
                    }
                }
            }
            for (wall, along) in [(h, dy), (-h, dy)] {
                if along.abs() > 1e-12 {
                    let t = (wall - pose.y) / along;
                    if t > 0.0 && (pose.x + t * dx).abs() <= w {
                        best = best.min(t);
                    }
                }
            }
            best
        })
        .collect();
    LaserScan::uniform(0.0, a0, inc, ranges, 0.05, 30.0, Pose2::IDENTITY).expect("valid")
}

/// The wheels' noise of the tests: the simulator's calibrated robot.
pub(crate) fn wheel_noise() -> OdometryNoise {
    segslam_sim::OdometryConfig::calibrated().noise
}
