//! The consistency scenarios of the paper's Section 2.3, seeded and repeatable.
//!
//! - [`static_robot`]: a static robot at the origin with heading uncertainty only, one
//!   oriented-point landmark, 500 observations (Figs. 1-3), optionally deleting and
//!   re-initialising the landmark every 3 observations (Fig. 4);
//! - [`moving_robot`]: a robot moving 0.1 m per step along x, features at `(i, 1, 0)` each
//!   seen from `x ∈ [i − 1, i]`, 1000 steps (Figs. 5-7).
//!
//! As in the paper, the noise of a run is a [`NormalisedNoise`] sequence of standard normal
//! draws, scaled by each configuration's covariances: the same draws are reused across
//! variations of the parameters (P0, sensor, landmark position, estimator), so that the
//! variations are compared on the same noise.
//!
//! Noise conventions (the SPMap ones the estimators use): an observation's covariance `R`
//! is that of its perturbation, `x_RE = ẑ ⊕ d_E`, so `ẑ = x_RE ⊕ ⊖d_E`; an odometry
//! increment's `Q` is that of its components, `u = û + e`, so `û = u − e`.
//!
//! The module also holds the two analyses of the static runs that the paper reports: the
//! fit of the hyperbolic law of Fig. 4 ([`fit_hyperbolic_law`]) and the spread of sequences
//! across parameters ([`max_relative_spread`]).

use nalgebra::Matrix3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use segslam_geometry::{Gaussian, Observation, Pose2};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// The paper's three sensors (Section 2.3.1): `R = diag(r, r, r)` (m², m², rad²).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sensor {
    /// `r = 24e-4`.
    Sensor1,
    /// `r = 6e-4`.
    Sensor2,
    /// `r = 14e-4`.
    Sensor3,
}

impl Sensor {
    /// All three, in the paper's order.
    pub const ALL: [Sensor; 3] = [Sensor::Sensor1, Sensor::Sensor2, Sensor::Sensor3];

    /// The variance `r` of each component (m², m², rad²).
    #[must_use]
    pub fn variance(self) -> f64 {
        match self {
            Self::Sensor1 => 24e-4,
            Self::Sensor2 => 6e-4,
            Self::Sensor3 => 14e-4,
        }
    }

    /// The paper's name ("Sensor1", ...).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Sensor1 => "Sensor1",
            Self::Sensor2 => "Sensor2",
            Self::Sensor3 => "Sensor3",
        }
    }
}

/// Standard normal draws for one run: per step, three for the odometry and three for each of
/// up to two observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormalisedNoise {
    /// Odometry draws, one triple per step.
    pub odometry: Vec<[f64; 3]>,
    /// Observation draws, two triples per step (first and second observation of the step).
    pub observations: Vec<[[f64; 3]; 2]>,
}

impl NormalisedNoise {
    /// Draws `steps` steps for run `run` of the experiment seeded with `seed`
    /// (`ChaCha8Rng::seed_from_u64(seed)` on stream `run`): the same `(seed, run)` always
    /// gives the same draws.
    #[must_use]
    pub fn draw(seed: u64, run: u64, steps: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(run);
        let triple = |rng: &mut ChaCha8Rng| -> [f64; 3] {
            [rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal)]
        };
        let mut odometry = Vec::with_capacity(steps);
        let mut observations = Vec::with_capacity(steps);
        for _ in 0..steps {
            odometry.push(triple(&mut rng));
            let a = triple(&mut rng);
            let b = triple(&mut rng);
            observations.push([a, b]);
        }
        Self { odometry, observations }
    }

    /// Number of steps.
    #[must_use]
    pub fn len(&self) -> usize {
        self.odometry.len()
    }

    /// Whether there are no steps.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.odometry.is_empty()
    }
}

/// One step of a scenario: what the estimator is given, and the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioStep {
    /// The odometry increment `û` and the covariance `Q` of its components, if the robot
    /// moved.
    pub odometry: Option<(Pose2, Matrix3<f64>)>,
    /// Labels (observation ids) of features to delete before this step's update.
    pub forget: Vec<u64>,
    /// The observations (robot frame), with their true identities as [`Observation::id`].
    pub observations: Vec<Observation>,
    /// The true robot pose after the step.
    pub truth: Pose2,
}

/// A whole scenario run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRun {
    /// The estimators' initial robot estimate (additive covariance).
    pub initial_mean: Pose2,
    /// Its covariance.
    pub initial_cov: Matrix3<f64>,
    /// The true initial pose.
    pub initial_truth: Pose2,
    /// The steps, in order.
    pub steps: Vec<ScenarioStep>,
}

impl ScenarioRun {
    /// The initial estimate as a Gaussian.
    #[must_use]
    pub fn initial(&self) -> Gaussian<Pose2> {
        Gaussian { mean: self.initial_mean, cov: self.initial_cov }
    }
}

fn check(what: &'static str, value: f64, ok: bool, range: &'static str) -> Result<(), SimError> {
    if ok && value.is_finite() { Ok(()) } else { Err(SimError::Config { what, value, range }) }
}

/// `ẑ = x_RE ⊕ ⊖d`, `d = sqrt(noise_r) n`: an oriented-point observation with `R = r I`.
fn observe(
    truth: &Pose2,
    r: f64,
    noise_r: f64,
    n: &[f64; 3],
    id: u64,
) -> Result<Observation, SimError> {
    let s = noise_r.sqrt();
    let d = Pose2::new(s * n[0], s * n[1], s * n[2]);
    let z = truth.compose(&d.inverse());
    Ok(Observation::oriented_point(&z, &(Matrix3::identity() * r))?.with_id(id))
}

/// The static-robot experiment of Section 2.3.1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StaticConfig {
    /// Initial robot heading variance `P_θR(0|0)` (rad²); x and y are known exactly.
    pub p0: f64,
    /// Sensor variance `r` of each component (`R = diag(r, r, r)`).
    pub r: f64,
    /// The landmark's true location (the robot sits at the origin).
    pub landmark: Pose2,
    /// Number of observations (time steps).
    pub steps: usize,
    /// Delete the landmark after every `n`-th observation, so that the next one
    /// re-initialises it (Fig. 4 uses 3); `None` never deletes.
    pub reinit_every: Option<usize>,
    /// The variance the observation noise is drawn with, when it differs from the sensor
    /// model `r` the estimator is told (`None`: the same, a consistent sensor model). Lets
    /// one experiment feed the same noise values to filters with different `R`.
    #[serde(default)]
    pub noise_r: Option<f64>,
}

impl StaticConfig {
    /// Fig. 1's setting with `P0 = 0.01`: Sensor1, landmark at `(1, 1, 0)`, 500 steps.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            p0: 0.01,
            r: Sensor::Sensor1.variance(),
            landmark: Pose2::new(1.0, 1.0, 0.0),
            steps: 500,
            reinit_every: None,
            noise_r: None,
        }
    }

    /// The paper's initial heading variances, `{0, 2, 4, 6, 8, 10} × 1e-3` rad².
    pub const P0S: [f64; 6] = [0.0, 2e-3, 4e-3, 6e-3, 8e-3, 10e-3];

    /// The paper's landmark positions for Fig. 3.
    #[must_use]
    pub fn landmarks() -> [Pose2; 3] {
        [Pose2::new(1.0, 1.0, 0.0), Pose2::new(2.0, 2.0, 0.0), Pose2::new(3.0, 3.0, 0.0)]
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        check("p0", self.p0, self.p0 >= 0.0, "[0, ∞)")?;
        check("r", self.r, self.r > 0.0, "(0, ∞)")?;
        check("landmark x", self.landmark.x, true, "finite")?;
        check("landmark y", self.landmark.y, true, "finite")?;
        check("landmark theta", self.landmark.theta, true, "finite")?;
        check("steps", self.steps as f64, self.steps > 0, "[1, ∞)")?;
        if let Some(v) = self.noise_r {
            check("noise_r", v, v >= 0.0, "[0, ∞)")?;
        }
        if let Some(n) = self.reinit_every {
            check("reinit_every", n as f64, n >= 2, "[2, ∞) (one initialisation and an update)")?;
        }
        Ok(())
    }
}

/// The static-robot scenario: the robot at the origin, heading estimate 0 with variance
/// `p0`, one observation of the landmark per step, no motion (paper Eq. 16). Observation
/// `k` (from 1) uses `noise.observations[k − 1][0]`. The landmark's label is 0.
///
/// # Errors
/// A bad configuration, or a noise sequence shorter than `config.steps`.
pub fn static_robot(
    config: &StaticConfig,
    noise: &NormalisedNoise,
) -> Result<ScenarioRun, SimError> {
    config.validate()?;
    if noise.len() < config.steps {
        return Err(SimError::NoiseTooShort { have: noise.len(), need: config.steps });
    }
    let truth = Pose2::IDENTITY;
    let relative = truth.between(&config.landmark);
    let noise_r = config.noise_r.unwrap_or(config.r);
    let mut steps = Vec::with_capacity(config.steps);
    for k in 0..config.steps {
        let forget = match config.reinit_every {
            Some(n) if k > 0 && k % n == 0 => vec![0],
            _ => Vec::new(),
        };
        steps.push(ScenarioStep {
            odometry: None,
            forget,
            observations: vec![observe(
                &relative,
                config.r,
                noise_r,
                &noise.observations[k][0],
                0,
            )?],
            truth,
        });
    }
    Ok(ScenarioRun {
        initial_mean: Pose2::IDENTITY,
        initial_cov: Matrix3::from_diagonal(&[0.0, 0.0, config.p0].into()),
        initial_truth: truth,
        steps,
    })
}

/// The moving-robot experiment of Section 2.3.2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MovingConfig {
    /// Distance travelled along x per step (m).
    pub step_length: f64,
    /// Number of motion steps (the run has one more: the first observation at the start).
    pub steps: usize,
    /// Odometry variances `(Q_x, Q_y, Q_θ)` per step (m², m², rad²).
    pub q: [f64; 3],
    /// Sensor variance `r` (`R = diag(r, r, r)`).
    pub r: f64,
    /// Feature `i ≥ 1` sits at `(i · spacing, offset, 0)` and is seen from robot
    /// `x ∈ [(i − 1) · spacing, i · spacing]`.
    pub spacing: f64,
    /// Lateral offset of the features (m).
    pub offset: f64,
}

impl MovingConfig {
    /// The paper's setting: 0.1 m per step, 1000 steps (100 m), `Q = diag(2.5e-5)`,
    /// Sensor2, features every metre at y = 1.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            step_length: 0.1,
            steps: 1000,
            q: [2.5e-5; 3],
            r: Sensor::Sensor2.variance(),
            spacing: 1.0,
            offset: 1.0,
        }
    }

    /// Steps between features, `spacing / step_length` rounded (10 in the paper).
    #[must_use]
    pub fn steps_per_feature(&self) -> usize {
        (self.spacing / self.step_length).round() as usize
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        check("step_length", self.step_length, self.step_length > 0.0, "(0, ∞)")?;
        check("steps", self.steps as f64, self.steps > 0, "[1, ∞)")?;
        for (what, q) in [("q x", self.q[0]), ("q y", self.q[1]), ("q theta", self.q[2])] {
            check(what, q, q >= 0.0, "[0, ∞)")?;
        }
        check("r", self.r, self.r > 0.0, "(0, ∞)")?;
        check("offset", self.offset, true, "finite")?;
        let ratio = self.spacing / self.step_length;
        check(
            "spacing",
            self.spacing,
            ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9,
            "a whole number (≥ 1) of steps",
        )?;
        Ok(())
    }
}

/// The moving-robot scenario. Step 0 is the first observation at the origin (no motion);
/// step `k ≥ 1` moves the true robot by exactly `(step_length, 0, 0)` with the odometry
/// reading `û = u − e`, `e = sqrt(Q) n`, then observes every feature in range. A feature
/// is forgotten at the first step it is out of range (before the update; the paper deletes
/// it "when it becomes out of range and just before adding the next one", which gives the
/// same marginal). The label of feature `i` is `i`. Step `k` uses the noise of index `k`.
///
/// # Errors
/// A bad configuration, or a noise sequence shorter than `config.steps + 1`.
pub fn moving_robot(
    config: &MovingConfig,
    noise: &NormalisedNoise,
) -> Result<ScenarioRun, SimError> {
    config.validate()?;
    let need = config.steps + 1;
    if noise.len() < need {
        return Err(SimError::NoiseTooShort { have: noise.len(), need });
    }
    let per = config.steps_per_feature();
    // Features seen at step k: i with per (i − 1) ≤ k ≤ per i.
    let seen = |k: usize| -> Vec<u64> {
        let lo = k.div_ceil(per).max(1);
        let hi = k / per + 1;
        (lo..=hi).map(|i| i as u64).collect()
    };
    let q = Matrix3::from_diagonal(&config.q.into());
    let sq = config.q.map(f64::sqrt);
    let u_true = Pose2::new(config.step_length, 0.0, 0.0);
    let mut truth = Pose2::IDENTITY;
    let mut steps = Vec::with_capacity(need);
    let mut previous: Vec<u64> = Vec::new();
    for k in 0..need {
        let odometry = (k > 0).then(|| {
            truth = truth.compose(&u_true);
            let n = noise.odometry[k];
            let u = Pose2::new(
                u_true.x - sq[0] * n[0],
                u_true.y - sq[1] * n[1],
                u_true.theta - sq[2] * n[2],
            );
            (u, q)
        });
        let now = seen(k);
        let mut observations = Vec::with_capacity(now.len());
        for (slot, &i) in now.iter().enumerate() {
            let feature = Pose2::new(i as f64 * config.spacing, config.offset, 0.0);
            let n = &noise.observations[k][slot.min(1)];
            observations.push(observe(&truth.between(&feature), config.r, config.r, n, i)?);
        }
        let forget = previous.iter().copied().filter(|i| !now.contains(i)).collect();
        previous = now;
        steps.push(ScenarioStep { odometry, forget, observations, truth });
    }
    Ok(ScenarioRun {
        initial_mean: Pose2::IDENTITY,
        initial_cov: Matrix3::zeros(),
        initial_truth: Pose2::IDENTITY,
        steps,
    })
}

/// The hyperbolic law `P(k) = P0 / (1 + c k P0)` fitted to a variance sequence, where
/// `samples` holds `(k, P(k))` with `k` counting EKF updates. In `1/P` the law is linear,
/// `1/P − 1/P0 = c k`; `c` is its least-squares slope through the origin.
///
/// This is the solution of `dP/dk = −c P²`: the covariance lost per update grows with the
/// square of the covariance, the paper's Eq. 28.
///
/// # Errors
/// [`SimError::Config`] for `p0 ≤ 0`; [`SimError::NotEnoughData`] without a sample
/// at `k > 0` or with a non-positive variance.
pub fn fit_hyperbolic_law(p0: f64, samples: &[(f64, f64)]) -> Result<HyperbolicFit, SimError> {
    check("p0", p0, p0 > 0.0, "(0, ∞)")?;
    let (mut num, mut den) = (0.0, 0.0);
    for &(k, p) in samples {
        if !(p > 0.0 && p.is_finite() && k.is_finite()) {
            return Err(SimError::NotEnoughData("hyperbolic fit: a variance is not positive"));
        }
        num += k * (1.0 / p - 1.0 / p0);
        den += k * k;
    }
    if den <= 0.0 {
        return Err(SimError::NotEnoughData("hyperbolic fit: no sample with k > 0"));
    }
    let c = num / den;
    let mut worst: f64 = 0.0;
    for &(k, p) in samples {
        let model = p0 / (1.0 + c * k * p0);
        worst = worst.max((model - p).abs() / p);
    }
    Ok(HyperbolicFit { c, max_rel_error: worst })
}

/// The result of [`fit_hyperbolic_law`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperbolicFit {
    /// The constant `c` of `P(k) = P0 / (1 + c k P0)` (1/rad² per update).
    pub c: f64,
    /// The largest relative difference between the law and the samples.
    pub max_rel_error: f64,
}

/// The largest relative spread across sequences of the same length:
/// `max_k (max_s x_s(k) − min_s x_s(k)) / max_s |x_s(k)|` (0 where all are 0).
///
/// # Errors
/// [`SimError::NotEnoughData`] for fewer than two sequences or different lengths.
pub fn max_relative_spread(sequences: &[&[f64]]) -> Result<f64, SimError> {
    let Some(first) = sequences.first() else {
        return Err(SimError::NotEnoughData("spread: no sequences"));
    };
    if sequences.len() < 2 || sequences.iter().any(|s| s.len() != first.len()) {
        return Err(SimError::NotEnoughData("spread: need two sequences of one length"));
    }
    let mut worst: f64 = 0.0;
    for k in 0..first.len() {
        let (lo, hi, mag) =
            sequences.iter().fold((f64::INFINITY, f64::NEG_INFINITY, 0.0f64), |acc, s| {
                (acc.0.min(s[k]), acc.1.max(s[k]), acc.2.max(s[k].abs()))
            });
        if mag > 0.0 {
            worst = worst.max((hi - lo) / mag);
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_and_streams_differ() {
        let a = NormalisedNoise::draw(7, 0, 50);
        let b = NormalisedNoise::draw(7, 0, 50);
        let c = NormalisedNoise::draw(7, 1, 50);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let all: Vec<f64> = a.odometry.iter().flatten().copied().collect();
        let mean = all.iter().sum::<f64>() / all.len() as f64;
        assert!(mean.abs() < 0.5, "standard normal draws, mean {mean}");
    }

    #[test]
    fn static_scenario_follows_the_config() {
        let noise = NormalisedNoise::draw(1, 0, 10);
        let cfg = StaticConfig { steps: 10, reinit_every: Some(3), ..StaticConfig::paper() };
        let run = static_robot(&cfg, &noise).expect("valid");
        assert_eq!(run.steps.len(), 10);
        let forgets: Vec<usize> = run
            .steps
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.forget.is_empty())
            .map(|(k, _)| k)
            .collect();
        assert_eq!(forgets, vec![3, 6, 9]);
        assert!(run.steps.iter().all(|s| s.odometry.is_none() && s.observations.len() == 1));
        // The observation is the landmark perturbed by exactly the scaled draw:
        // x_RE = ẑ ⊕ d.
        let z = run.steps[0].observations[0].robot_from_feature;
        let n = noise.observations[0][0];
        let s = cfg.r.sqrt();
        let back = z.compose(&Pose2::new(s * n[0], s * n[1], s * n[2]));
        assert!((back.to_vector() - cfg.landmark.to_vector()).norm() < 1e-12);
        assert!((run.initial_cov[(2, 2)] - 0.01).abs() < 1e-15);
        // The same noise with another sensor scales the same draws.
        let other = static_robot(&StaticConfig { r: 6e-4, ..cfg }, &noise).expect("valid");
        let z2 = other.steps[0].observations[0].robot_from_feature;
        let ratio = (z2.theta - cfg.landmark.theta) / (z.theta - cfg.landmark.theta);
        assert!((ratio - (6e-4f64 / 24e-4).sqrt()).abs() < 1e-9, "{ratio}");
        // Or the same noise values, with another sensor model.
        let same = static_robot(&StaticConfig { r: 6e-4, noise_r: Some(cfg.r), ..cfg }, &noise)
            .expect("valid");
        let o = same.steps[0].observations[0];
        assert_eq!(o.robot_from_feature, z);
        assert!((o.cov[(0, 0)] - 6e-4).abs() < 1e-18);
        assert!(matches!(
            static_robot(&StaticConfig { p0: -1.0, ..cfg }, &noise),
            Err(SimError::Config { what: "p0", .. })
        ));
        assert!(matches!(
            static_robot(&StaticConfig { steps: 11, ..cfg }, &noise),
            Err(SimError::NoiseTooShort { have: 10, need: 11 })
        ));
    }

    #[test]
    fn moving_scenario_visibility_and_forgetting() {
        let cfg = MovingConfig { steps: 30, ..MovingConfig::paper() };
        let noise = NormalisedNoise::draw(3, 0, 31);
        let run = moving_robot(&cfg, &noise).expect("valid");
        assert_eq!(run.steps.len(), 31);
        let ids = |k: usize| -> Vec<u64> {
            run.steps[k].observations.iter().map(|o| o.id.expect("labelled")).collect()
        };
        assert_eq!(ids(0), vec![1]);
        assert_eq!(ids(5), vec![1]);
        assert_eq!(ids(10), vec![1, 2]);
        assert_eq!(ids(11), vec![2]);
        assert_eq!(ids(20), vec![2, 3]);
        assert_eq!(run.steps[11].forget, vec![1]);
        assert!(run.steps[10].forget.is_empty());
        assert!(run.steps[0].odometry.is_none());
        assert!((run.steps[30].truth.x - 3.0).abs() < 1e-12);
        let (u, q) = run.steps[1].odometry.expect("moves");
        assert!((u.x - 0.1).abs() < 0.05 && (q[(2, 2)] - 2.5e-5).abs() < 1e-18);
        assert!(moving_robot(&MovingConfig { spacing: 1.05, ..cfg }, &noise).is_err());
    }

    #[test]
    fn hyperbolic_fit_recovers_the_constant() {
        let (p0, c) = (0.01, 40.0);
        let samples: Vec<(f64, f64)> =
            (0..300).map(|k| (k as f64, p0 / (1.0 + c * k as f64 * p0))).collect();
        let fit = fit_hyperbolic_law(p0, &samples).expect("fits");
        assert!((fit.c - c).abs() < 1e-9 && fit.max_rel_error < 1e-9, "{fit:?}");
        assert!(fit_hyperbolic_law(0.0, &samples).is_err());
        assert!(fit_hyperbolic_law(p0, &[(0.0, p0)]).is_err());
    }

    #[test]
    fn spread_of_sequences() {
        let a = [1.0, 2.0, 0.0];
        let b = [1.0, 1.0, 0.0];
        assert!((max_relative_spread(&[&a, &b]).expect("ok") - 0.5).abs() < 1e-15);
        assert!(max_relative_spread(&[&a]).is_err());
    }
}
