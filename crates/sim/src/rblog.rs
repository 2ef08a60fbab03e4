//! Range-bearing point-landmark runs, the content of an rb-log (see
//! `segslam_io::rblog`): a random landmark field, a robot driving laps of a rectangle,
//! odometry increments and range-bearing observations with additive Gaussian noise, and the
//! ground truth.
//!
//! The robot starts at `(0, 0, 0)` and drives the rectangle `[0, width] × [0, height]`
//! counter-clockwise: straight steps of `step_length`, then at each corner a turn on the spot
//! of 90° in steps of at most `turn_step` (all steps of a corner equal). The odometry of a step
//! is the true increment plus `N(0, diag(odometry_sd²))`; a landmark is observed when its true
//! range is in `[min_range, max_range]` and its true bearing within half the field of view,
//! with `N(0, range_sd²)` and `N(0, bearing_sd²)` added (bearing wrapped to `(−π, π]`),
//! observations in increasing landmark id. Landmarks are drawn uniformly in the rectangle
//! grown by `field_margin`, at least `min_separation` apart (rejection sampling).
//!
//! Three separate `ChaCha8` streams of the same seed draw the landmarks, the odometry noise and
//! the observation noise: the same configuration and seed give the same run, bit for bit, and
//! changing the sensor noise leaves the landmarks and the odometry unchanged.
//!
//! ```
//! use segslam_sim::rblog::{RbSimConfig, simulate_rb};
//!
//! let mut config = RbSimConfig::standard(7);
//! config.laps = 1;
//! let run = simulate_rb(&config)?;
//! assert_eq!(run.landmarks.len(), 200);
//! assert!(run.steps.iter().all(|s| s.observations.iter().all(|o| o.range <= config.max_range + 1.0)));
//! # Ok::<(), segslam_sim::SimError>(())
//! ```

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::Vector2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use segslam_geometry::{Pose2, angle_diff, wrap_angle};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::error::{check_positive, check_range};

/// `ChaCha8` stream of the landmark field.
const LANDMARK_STREAM: u64 = 1;
/// `ChaCha8` stream of the odometry noise.
const ODOMETRY_STREAM: u64 = 2;
/// `ChaCha8` stream of the observation noise.
const OBSERVATION_STREAM: u64 = 3;
/// Rejection-sampling attempts per landmark before the field is declared too crowded.
const MAX_ATTEMPTS: usize = 10_000;

/// Everything that defines a range-bearing run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbSimConfig {
    /// Number of landmarks.
    pub landmarks: usize,
    /// Width of the driven rectangle, along x (m).
    pub width: f64,
    /// Height of the driven rectangle, along y (m).
    pub height: f64,
    /// Landmarks are drawn in the rectangle grown by this much on every side (m).
    pub field_margin: f64,
    /// Smallest distance between two landmarks (m); 0 for none.
    pub min_separation: f64,
    /// Laps of the rectangle.
    pub laps: usize,
    /// Length of a straight step (m).
    pub step_length: f64,
    /// Largest rotation of one step at a corner (rad).
    pub turn_step: f64,
    /// Odometry noise, standard deviations of `(dx, dy, dφ)` per step (m, m, rad).
    pub odometry_sd: [f64; 3],
    /// Range noise standard deviation (m).
    pub range_sd: f64,
    /// Bearing noise standard deviation (rad).
    pub bearing_sd: f64,
    /// Smallest true range observed (m).
    pub min_range: f64,
    /// Largest true range observed (m).
    pub max_range: f64,
    /// Field of view, centred on the robot's x axis (rad, at most 2π).
    pub field_of_view: f64,
    /// The seed of every random draw.
    pub seed: u64,
}

impl RbSimConfig {
    /// The whole-run benchmark of `docs/performance.md`: 200 landmarks around a 20 m x 10 m rectangle
    /// (field grown by 7 m, landmarks at least 0.5 m apart), 2 laps of 0.1 m steps and 0.1 rad
    /// corner steps (1328 steps), odometry noise `(0.01 m, 0.005 m, 0.2°)` per step, a sensor
    /// of 6 m range and 180° field of view with `σ_r = 0.05 m`, `σ_b = 0.5°`. With seed 1:
    /// 168 landmarks seen and 14.5 observations a step (`cargo test --workspace
    /// standard_run_has_the_benchmark_figures -- --nocapture` prints them).
    #[must_use]
    pub fn standard(seed: u64) -> Self {
        Self {
            landmarks: 200,
            width: 20.0,
            height: 10.0,
            field_margin: 7.0,
            min_separation: 0.5,
            laps: 2,
            step_length: 0.1,
            turn_step: 0.1,
            odometry_sd: [0.01, 0.005, 0.2f64.to_radians()],
            range_sd: 0.05,
            bearing_sd: 0.5f64.to_radians(),
            min_range: 0.1,
            max_range: 6.0,
            field_of_view: PI,
            seed,
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        check_positive("width", self.width)?;
        check_positive("height", self.height)?;
        check_range("field_margin", self.field_margin, 0.0, f64::MAX, "[0, ∞)")?;
        check_range("min_separation", self.min_separation, 0.0, f64::MAX, "[0, ∞)")?;
        check_positive("step_length", self.step_length)?;
        check_range("turn_step", self.turn_step, 1e-6, FRAC_PI_2, "[1e-6, π/2]")?;
        for (what, v) in [
            ("odometry_sd dx", self.odometry_sd[0]),
            ("odometry_sd dy", self.odometry_sd[1]),
            ("odometry_sd dphi", self.odometry_sd[2]),
            ("range_sd", self.range_sd),
            ("bearing_sd", self.bearing_sd),
        ] {
            check_range(what, v, 0.0, f64::MAX, "[0, ∞)")?;
        }
        check_range("min_range", self.min_range, 0.0, f64::MAX, "[0, ∞)")?;
        check_positive("max_range", self.max_range)?;
        if self.max_range <= self.min_range {
            return Err(SimError::Config {
                what: "max_range",
                value: self.max_range,
                range: "(min_range, ∞)",
            });
        }
        check_range("field_of_view", self.field_of_view, 1e-6, 2.0 * PI, "[1e-6, 2π]")?;
        let steps = self.laps as f64 * 2.0 * (self.width + self.height) / self.step_length;
        if steps > 1e8 {
            return Err(SimError::Config {
                what: "laps x perimeter / step_length",
                value: steps,
                range: "at most 1e8 steps",
            });
        }
        if self.landmarks > 1_000_000 {
            return Err(SimError::Config {
                what: "landmarks",
                value: self.landmarks as f64,
                range: "at most 1e6",
            });
        }
        Ok(())
    }
}

/// One range-bearing observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RbSimObservation {
    /// The landmark's id (its index in [`RbSimRun::landmarks`]).
    pub id: u64,
    /// Measured range (m), positive.
    pub range: f64,
    /// Measured bearing (rad) in `(−π, π]`.
    pub bearing: f64,
}

/// One step of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RbSimStep {
    /// The measured odometry increment since the previous step (robot frame).
    pub odometry: Pose2,
    /// The true increment.
    pub true_increment: Pose2,
    /// The observations at this step's pose, in increasing id.
    pub observations: Vec<RbSimObservation>,
    /// The true pose at this step.
    pub truth: Pose2,
}

/// A whole range-bearing run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RbSimRun {
    /// The configuration it was made with.
    pub config: RbSimConfig,
    /// The true landmark positions; landmark `i` has id `i`.
    pub landmarks: Vec<Vector2<f64>>,
    /// The steps.
    pub steps: Vec<RbSimStep>,
}

impl RbSimRun {
    /// The number of distinct landmarks observed at least once.
    #[must_use]
    pub fn landmarks_seen(&self) -> usize {
        let mut seen = vec![false; self.landmarks.len()];
        for o in self.steps.iter().flat_map(|s| &s.observations) {
            if let Some(s) = usize::try_from(o.id).ok().and_then(|i| seen.get_mut(i)) {
                *s = true;
            }
        }
        seen.iter().filter(|s| **s).count()
    }

    /// Mean observations per step.
    #[must_use]
    pub fn mean_observations(&self) -> f64 {
        let n: usize = self.steps.iter().map(|s| s.observations.len()).sum();
        n as f64 / self.steps.len().max(1) as f64
    }
}

/// The true increments of `laps` laps of the rectangle.
fn true_increments(c: &RbSimConfig) -> Vec<Pose2> {
    let mut out = Vec::new();
    let turns = (FRAC_PI_2 / c.turn_step).ceil().max(1.0) as usize;
    let turn = FRAC_PI_2 / turns as f64;
    for _ in 0..c.laps {
        for side in [c.width, c.height, c.width, c.height] {
            let n = (side / c.step_length).round().max(1.0) as usize;
            let step = side / n as f64;
            out.extend(std::iter::repeat_n(Pose2::new(step, 0.0, 0.0), n));
            out.extend(std::iter::repeat_n(Pose2::new(0.0, 0.0, turn), turns));
        }
    }
    out
}

/// The landmark field.
fn landmark_field(c: &RbSimConfig) -> Result<Vec<Vector2<f64>>, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
    rng.set_stream(LANDMARK_STREAM);
    let (x0, y0) = (-c.field_margin, -c.field_margin);
    let (w, h) = (c.width + 2.0 * c.field_margin, c.height + 2.0 * c.field_margin);
    let mut out: Vec<Vector2<f64>> = Vec::with_capacity(c.landmarks);
    let sep2 = c.min_separation * c.min_separation;
    while out.len() < c.landmarks {
        let mut placed = false;
        for _ in 0..MAX_ATTEMPTS {
            let p = Vector2::new(x0 + w * rng.random::<f64>(), y0 + h * rng.random::<f64>());
            if out.iter().all(|q| (p - q).norm_squared() >= sep2) {
                out.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(SimError::Config {
                what: "min_separation",
                value: c.min_separation,
                range: "small enough for the landmarks to fit in the field",
            });
        }
    }
    Ok(out)
}

/// Simulates a run.
///
/// # Errors
/// [`SimError::Config`] for an invalid configuration (see [`RbSimConfig::validate`]).
pub fn simulate_rb(config: &RbSimConfig) -> Result<RbSimRun, SimError> {
    config.validate()?;
    let landmarks = landmark_field(config)?;
    let mut odo_rng = ChaCha8Rng::seed_from_u64(config.seed);
    odo_rng.set_stream(ODOMETRY_STREAM);
    let mut obs_rng = ChaCha8Rng::seed_from_u64(config.seed);
    obs_rng.set_stream(OBSERVATION_STREAM);
    let normal = |rng: &mut ChaCha8Rng| -> f64 { rng.sample(StandardNormal) };
    let half_fov = 0.5 * config.field_of_view;
    let [sx, sy, st] = config.odometry_sd;
    let mut truth = Pose2::IDENTITY;
    let mut steps = Vec::new();
    for u in true_increments(config) {
        truth = truth.compose(&u);
        truth.theta = wrap_angle(truth.theta);
        let odometry = Pose2::new(
            u.x + sx * normal(&mut odo_rng),
            u.y + sy * normal(&mut odo_rng),
            u.theta + st * normal(&mut odo_rng),
        );
        let mut observations = Vec::new();
        for (id, p) in landmarks.iter().enumerate() {
            let rel = truth.inverse_transform_point(p);
            let range = rel.norm();
            let bearing = rel.y.atan2(rel.x);
            if range < config.min_range || range > config.max_range || bearing.abs() > half_fov {
                continue;
            }
            let (nr, nb) = (normal(&mut obs_rng), normal(&mut obs_rng));
            let range = range + config.range_sd * nr;
            if range <= 0.0 {
                continue;
            }
            let bearing = wrap_angle(bearing + config.bearing_sd * nb);
            observations.push(RbSimObservation { id: id as u64, range, bearing });
        }
        steps.push(RbSimStep { odometry, true_increment: u, observations, truth });
    }
    debug_assert!(steps.iter().all(|s| angle_diff(s.truth.theta, s.truth.theta) == 0.0));
    Ok(RbSimRun { config: *config, landmarks, steps })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_run_has_the_benchmark_figures() {
        let run = simulate_rb(&RbSimConfig::standard(1)).expect("valid");
        let (seen, per_step) = (run.landmarks_seen(), run.mean_observations());
        println!(
            "steps {}, landmarks seen {seen}, observations per step {per_step:.2}",
            run.steps.len()
        );
        assert!((1250..=1400).contains(&run.steps.len()), "{}", run.steps.len());
        assert!((140..=185).contains(&seen), "{seen}");
        assert!((11.0..=17.0).contains(&per_step), "{per_step}");
        // Two laps end where they started.
        let last = run.steps.last().expect("steps").truth;
        assert!(
            last.translation().norm() < 1e-9 && angle_diff(last.theta, 0.0).abs() < 1e-9,
            "{last}"
        );
    }

    #[test]
    fn observations_are_what_the_sensor_sees() {
        let mut c = RbSimConfig::standard(3);
        c.laps = 1;
        c.range_sd = 0.0;
        c.bearing_sd = 0.0;
        let run = simulate_rb(&c).expect("valid");
        for s in &run.steps {
            for o in &s.observations {
                let p = run.landmarks[o.id as usize];
                let seen = s.truth.transform_point(&Vector2::new(
                    o.range * o.bearing.cos(),
                    o.range * o.bearing.sin(),
                ));
                assert!((seen - p).norm() < 1e-9);
                assert!(o.range <= c.max_range && o.bearing.abs() <= 0.5 * c.field_of_view);
            }
            assert!(s.observations.windows(2).all(|w| w[0].id < w[1].id));
        }
        for (i, p) in run.landmarks.iter().enumerate() {
            for q in &run.landmarks[..i] {
                assert!((p - q).norm() >= c.min_separation);
            }
        }
    }

    #[test]
    fn same_seed_same_run_and_noise_streams_are_separate() {
        let c = RbSimConfig { laps: 1, ..RbSimConfig::standard(5) };
        let a = simulate_rb(&c).expect("valid");
        assert_eq!(a, simulate_rb(&c).expect("valid"));
        let other = simulate_rb(&RbSimConfig { seed: 6, ..c }).expect("valid");
        assert_ne!(a.landmarks, other.landmarks);
        // More sensor noise: the same landmarks and odometry.
        let noisy = simulate_rb(&RbSimConfig { range_sd: 0.2, ..c }).expect("valid");
        assert_eq!(a.landmarks, noisy.landmarks);
        assert!(a.steps.iter().zip(&noisy.steps).all(|(x, y)| x.odometry == y.odometry));
    }

    #[test]
    fn bad_configurations_are_named() {
        let c = RbSimConfig::standard(1);
        let bad = |c: RbSimConfig| match simulate_rb(&c) {
            Err(SimError::Config { what, .. }) => what,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert_eq!(bad(RbSimConfig { width: 0.0, ..c }), "width");
        assert_eq!(bad(RbSimConfig { range_sd: f64::NAN, ..c }), "range_sd");
        assert_eq!(bad(RbSimConfig { max_range: 0.05, ..c }), "max_range");
        assert_eq!(bad(RbSimConfig { min_separation: 50.0, ..c }), "min_separation");
        assert_eq!(bad(RbSimConfig { step_length: 1e-9, ..c }), "laps x perimeter / step_length");
    }
}
