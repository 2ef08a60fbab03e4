//! The simulated runs the checks drive estimators through: benign enough that a consistent
//! estimator stays inside its chi-square bounds, with the true identity of every
//! observation (for known correspondences, and to check pairings made by NN and JCBB).

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{Observation, Pose2, Segment};
use segslam_sim::consistency::{
    MovingConfig, NormalisedNoise, ScenarioRun, ScenarioStep, moving_robot,
};

/// The paper's moving scenario (Section 2.3.2) made benign: oriented points every metre,
/// little heading noise, 200 steps of 0.1 m. Run `run` of the noise seeded `seed`.
///
/// # Panics
/// Never for this fixed, valid configuration.
#[must_use]
pub fn benign_points(seed: u64, run: u64) -> ScenarioRun {
    let cfg = MovingConfig { steps: 200, q: [2.5e-5, 2.5e-5, 1e-6], ..MovingConfig::paper() };
    moving_robot(&cfg, &NormalisedNoise::draw(seed, run, cfg.steps + 1))
        .unwrap_or_else(|e| unreachable!("a valid fixed scenario: {e}"))
}

/// A corridor of wall segments: two long walls at `y = ±1.5` and cross walls every 2 m
/// (`x = 3, 5, ..., 13`); the robot drives 0.1 m per step along x for 100 steps and sees
/// the long walls beside it and the cross walls ahead of it within 3 m, each as a 1 m piece
/// around the foot of the robot on the wall, with `(dy, dθ)` noise of standard deviations
/// (0.01 m, 0.01 rad). Returns the run and the true walls `(label, frame)`.
///
/// # Panics
/// Never: every segment built here is valid.
#[must_use]
pub fn corridor(seed: u64, run: u64) -> (ScenarioRun, Vec<(u64, Pose2)>) {
    let steps = 100;
    let noise = NormalisedNoise::draw(seed, run, steps + 1);
    let mut walls: Vec<(u64, Pose2)> =
        vec![(1, Pose2::new(0.0, 1.5, 0.0)), (2, Pose2::new(0.0, -1.5, 0.0))];
    for j in 1..7u64 {
        walls.push((100 + j, Pose2::new(2.0 * j as f64 + 1.0, 0.0, FRAC_PI_2)));
    }
    // One independent pair of draws per wall and step.
    let wall_noise = NormalisedNoise::draw(seed ^ 0x5eed, run, (steps + 1) * walls.len());
    let r = Matrix2::new(1e-4, 0.0, 0.0, 1e-4);
    let q = Matrix3::from_diagonal(&[1e-5, 1e-5, 1e-6].into());
    let mut truth = Pose2::IDENTITY;
    let mut out = Vec::new();
    for k in 0..=steps {
        let odometry = (k > 0).then(|| {
            truth = truth.compose(&Pose2::new(0.1, 0.0, 0.0));
            let n = noise.odometry[k];
            (Pose2::new(0.1 - 1e-5f64.sqrt() * n[0], -1e-5f64.sqrt() * n[1], -1e-3 * n[2]), q)
        });
        let mut observations = Vec::new();
        for (slot, &(id, wall)) in walls.iter().enumerate() {
            // Slide the wall's frame to the foot of the robot on its line.
            let t = (truth.translation() - wall.translation())
                .dot(&Vector2::new(wall.theta.cos(), wall.theta.sin()));
            let foot = wall.compose(&Pose2::new(t, 0.0, 0.0));
            let rel = truth.between(&foot);
            // Cross walls are seen ahead only, within 3 m.
            if rel.translation().norm() > 3.0 || (slot >= 2 && rel.x < 0.5) {
                continue;
            }
            let n = wall_noise.observations[k * walls.len() + slot][0];
            let d = Pose2::new(0.0, 0.01 * n[0], 0.01 * n[1]);
            let seen = Segment::new(rel.compose(&d.inverse()), -0.5, 0.5)
                .unwrap_or_else(|e| unreachable!("a valid segment: {e}"));
            let obs = Observation::segment(&seen, &r)
                .unwrap_or_else(|e| unreachable!("a valid observation: {e}"));
            observations.push(obs.with_id(id));
        }
        out.push(ScenarioStep { odometry, forget: Vec::new(), observations, truth });
    }
    let run = ScenarioRun {
        initial_mean: Pose2::IDENTITY,
        initial_cov: Matrix3::zeros(),
        initial_truth: Pose2::IDENTITY,
        steps: out,
    };
    (run, walls)
}

/// The perturbation error `(dy, dθ)` of an estimated segment against the true line (the
/// true line in the estimate's frame, where it crosses the frame's y axis).
#[must_use]
pub fn segment_error(est: &Pose2, truth: &Pose2) -> Vector2<f64> {
    let mut rel = est.between(truth);
    if rel.theta.abs() > FRAC_PI_2 {
        rel = rel.compose(&Pose2::new(0.0, 0.0, std::f64::consts::PI));
    }
    Vector2::new(rel.y - rel.x * rel.theta.tan(), rel.theta)
}
