//! One soak run: its settings from the soak's seed ([`Case`]), the run itself in memory
//! through the pipeline, under `catch_unwind`, and what came out of it ([`Outcome`]).

use std::cell::{Cell, RefCell};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Once;

use anyhow::Context;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use segslam_association::AssociatorConfig;
use segslam_pipeline::{Registry, RunConfig, RunOptions, RunResult, Slam, Source};
use segslam_sim::random::{layout_of, random_world, shorten_route};
use segslam_sim::{LaserConfig, LogConfig, RouteCheck, World, simulate_log};
use serde::{Deserialize, Serialize};

use crate::run::scaled_noise;

/// The laser presets a case draws from.
pub(crate) const BEAMS: [usize; 3] = [180, 361, 720];

/// Path driven per scan with the simulator's defaults (0.5 m/s, a scan every 0.2 s), m.
const METRES_PER_SCAN: f64 = 0.1;

/// Everything that defines one soak run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Case {
    /// The run's index in the soak.
    pub(crate) index: usize,
    /// The run's seed: the random world's ([`random_world`]) and the simulation's.
    pub(crate) seed: u64,
    /// The world's layout (`ring`, `corridor`, `hall`), for the tables.
    pub(crate) layout: String,
    /// Scans to process (the route is cut to a little more than they need).
    pub(crate) steps: usize,
    /// The odometry noise, simulated and modelled: the calibrated model's standard
    /// deviations times this.
    pub(crate) noise_scale: f64,
    /// The laser preset (180, 361 or 720 beams).
    pub(crate) beams: usize,
    /// The estimator's registered name.
    pub(crate) estimator: String,
    /// The data association, `nn` or `jcbb`.
    pub(crate) assoc: String,
}

impl Case {
    /// Run `index` of the soak with seed `soak_seed`: the estimator cycles through `names`
    /// (every registered one), the association alternates between JCBB and NN every cycle,
    /// the rest is drawn from the `ChaCha8` stream `index` of `soak_seed`, so that a case
    /// depends on nothing but the soak's seed and its index.
    pub(crate) fn new(soak_seed: u64, index: usize, names: &[&str], max_steps: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(soak_seed);
        rng.set_stream(index as u64);
        let seed: u64 = rng.random();
        let steps = rng.random_range(max_steps.min(30)..=max_steps);
        // Log-uniform from 0.5 to 3, to the hundredth.
        let noise_scale = (uniform(&mut rng, 0.5f64.ln(), 3f64.ln()).exp() * 100.0).round() / 100.0;
        let beams = BEAMS[rng.random_range(0..BEAMS.len())];
        let n = names.len().max(1);
        Self {
            index,
            seed,
            layout: layout_of(seed).name().to_owned(),
            steps,
            noise_scale,
            beams,
            estimator: names.get(index % n).copied().unwrap_or_default().to_owned(),
            assoc: if (index / n).is_multiple_of(2) { "jcbb" } else { "nn" }.to_owned(),
        }
    }
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "class", rename_all = "kebab-case")]
pub(crate) enum Outcome {
    /// To the end (or its last step): finite trajectory, healthy covariance.
    Clean,
    /// The pipeline stopped the run with an error ([`segslam_pipeline::StopReason`]).
    Stopped {
        /// The error's kind (`estimator/diverged`, ...).
        kind: String,
        /// The failed step.
        step: usize,
        /// The error, printed.
        error: String,
    },
    /// Setting the run up or running it returned an error (not a stop): a bug of the soak,
    /// the world generator or the pipeline.
    Error {
        /// Where: `world`, `simulation`, `config`, or the pipeline error's kind.
        kind: String,
        /// The error, printed.
        error: String,
    },
    /// A pose or a robot covariance of the trajectory that is not finite.
    NonFinite {
        /// Which: `pose`, `covariance` or `final-pose`.
        kind: String,
        /// Where, in words.
        what: String,
    },
    /// The final covariance is not symmetric positive semi-definite.
    BadCovariance {
        /// `non-finite`, `asymmetric` or `indefinite`.
        kind: String,
        /// The health's numbers, in words.
        why: String,
    },
    /// A panic, caught.
    Panic {
        /// Where it panicked (`file:line:column`).
        kind: String,
        /// Its message.
        message: String,
    },
}

impl Outcome {
    /// Every class, in table order.
    pub(crate) const CLASSES: [&'static str; 6] =
        ["clean", "stopped", "error", "non-finite", "bad-covariance", "panic"];

    /// The class: one of [`CLASSES`](Self::CLASSES).
    pub(crate) fn class(&self) -> &'static str {
        match self {
            Self::Clean => "clean",
            Self::Stopped { .. } => "stopped",
            Self::Error { .. } => "error",
            Self::NonFinite { .. } => "non-finite",
            Self::BadCovariance { .. } => "bad-covariance",
            Self::Panic { .. } => "panic",
        }
    }

    /// The kind within the class (empty for a clean run).
    pub(crate) fn kind(&self) -> &str {
        match self {
            Self::Clean => "",
            Self::Stopped { kind, .. }
            | Self::Error { kind, .. }
            | Self::NonFinite { kind, .. }
            | Self::BadCovariance { kind, .. }
            | Self::Panic { kind, .. } => kind,
        }
    }

    /// A broken contract: a panic, a non-finite trajectory, a bad covariance or an error
    /// that is not a stop. A stop with a clear error is counted, not a failure.
    pub(crate) fn is_failure(&self) -> bool {
        !matches!(self, Self::Clean | Self::Stopped { .. })
    }

    /// The same class and kind (what a shrunk reproduction must keep).
    pub(crate) fn same_as(&self, other: &Self) -> bool {
        self.class() == other.class() && self.kind() == other.kind()
    }
}

/// A case made concrete: the world file's text, the configuration's, and what the run
/// consumes.
pub(crate) struct Setup {
    /// The world (its route cut to the case's length), as a world file.
    pub(crate) world_json: String,
    /// The run configuration, as a configuration file.
    pub(crate) config_toml: String,
    /// The configuration, read back from `config_toml`.
    config: RunConfig,
    /// The simulation's configuration.
    log_config: LogConfig,
    /// The world, read back from `world_json`.
    world: World,
}

/// What a setup step failed at, and why.
type SetupError = (&'static str, anyhow::Error);

/// Builds the case's world, simulation and configuration. The world and the configuration
/// go through their file formats and back, so that the run sees exactly what
/// `cargo xtask run --world FILE --config FILE` reads.
pub(crate) fn setup(case: &Case, registry: &Registry) -> Result<Setup, SetupError> {
    let (world, world_json) = world(case).map_err(|e| ("world", e))?;
    let log_config = log_config(case).map_err(|e| ("simulation", e))?;
    let (config, config_toml) = config(case, registry).map_err(|e| ("config", e))?;
    Ok(Setup { world_json, config_toml, config, log_config, world })
}

/// The case's random world with its route cut to the case's length, and its world file.
fn world(case: &Case) -> anyhow::Result<(World, String)> {
    let world = random_world(case.seed)?;
    let length = case.steps as f64 * METRES_PER_SCAN + 5.0;
    let spec = shorten_route(world.spec(), length)?;
    let world_json = World::new(spec)?.to_json_string();
    let world = World::from_world_file("world.json", &world_json, &RouteCheck::standard())?;
    Ok((world, world_json))
}

/// The simulation: `cargo xtask run`'s for `--seed`, `--beams` and `--noise-scale`.
fn log_config(case: &Case) -> anyhow::Result<LogConfig> {
    let mut log_config = LogConfig::standard(case.seed);
    log_config.laser = LaserConfig::preset(case.beams)
        .with_context(|| format!("no laser preset of {} beams", case.beams))?;
    log_config.odometry.noise = scaled_noise(&log_config.odometry.noise, case.noise_scale);
    Ok(log_config)
}

/// The `simulator` preset with the case's estimator (the preset's EKF parameters kept, as
/// `--estimator` does), association and noise model, read back from its TOML.
fn config(case: &Case, registry: &Registry) -> anyhow::Result<(RunConfig, String)> {
    let mut config = RunConfig::simulator();
    config.estimator = if registry.contains(config.estimator.kind()) {
        registry.with_kind(&config.estimator, &case.estimator)?
    } else {
        registry.config(&case.estimator)?
    };
    config.association = AssociatorConfig::from_name(&case.assoc)?;
    config.odometry.noise = scaled_noise(&config.odometry.noise, case.noise_scale);
    let text = config.to_toml()?;
    let config = RunConfig::from_toml_with(&text, registry)?;
    Ok((config, text))
}

/// Simulates and runs a set-up case for at most `max_scans` scans.
fn run_setup(
    setup: &Setup,
    registry: &Registry,
    max_scans: usize,
) -> Result<RunResult, SetupError> {
    let log =
        simulate_log(&setup.world, &setup.log_config).map_err(|e| ("simulation", e.into()))?;
    let mut slam = Slam::with_registry(setup.config.clone(), registry.clone())
        .map_err(|e| ("config", e.into()))?;
    slam.run(Source::simulated(log), &RunOptions { max_scans: Some(max_scans) }, &mut [])
        .map_err(|e| ("run", e.into()))
}

/// What the run's result says: a stop, a non-finite trajectory, a bad covariance, or
/// clean.
pub(crate) fn classify(result: &RunResult) -> Outcome {
    if let Some(stop) = &result.stopped {
        return Outcome::Stopped {
            kind: if stop.error_kind.is_empty() {
                "unknown".into()
            } else {
                stop.error_kind.clone()
            },
            step: stop.step,
            error: stop.error.clone(),
        };
    }
    for r in &result.records {
        let p = r.robot;
        if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
            return Outcome::NonFinite {
                kind: "pose".into(),
                what: format!("the robot's pose at step {}: {p:?}", r.index),
            };
        }
        if r.robot_cov.iter().any(|v| !v.is_finite()) {
            return Outcome::NonFinite {
                kind: "covariance".into(),
                what: format!("the robot's covariance at step {}", r.index),
            };
        }
    }
    if let Some(p) = result.final_robot
        && !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite())
    {
        return Outcome::NonFinite { kind: "final-pose".into(), what: format!("{p:?}") };
    }
    if let Some(h) = &result.health
        && !h.healthy
    {
        let kind = if !h.finite {
            "non-finite"
        } else if !h.symmetric {
            "asymmetric"
        } else {
            "indefinite"
        };
        return Outcome::BadCovariance {
            kind: kind.into(),
            why: format!(
                "{}: asymmetry {:e}, smallest eigenvalue {:e} ({:e} of the scale) at {}",
                h.scope,
                h.max_asymmetry,
                h.min_eigenvalue,
                h.min_eigenvalue_relative,
                h.min_eigenvalue_at
            ),
        };
    }
    Outcome::Clean
}

thread_local! {
    /// Set while this thread runs a soak case: the panic hook records instead of printing.
    static IN_CASE: Cell<bool> = const { Cell::new(false) };
    /// The last panic of this thread's case: where, and the message.
    static LAST_PANIC: RefCell<Option<(String, String)>> = const { RefCell::new(None) };
}

/// Installs (once) a panic hook that records the panics of soak cases, silently, and hands
/// every other panic to the hook that was there before.
fn install_hook() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(Cell::get) {
                let at = info.location().map_or_else(
                    || "unknown".into(),
                    |l| format!("{}:{}:{}", l.file(), l.line(), l.column()),
                );
                let message = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "(no message)".into());
                LAST_PANIC.with(|p| *p.borrow_mut() = Some((at, message)));
            } else {
                previous(info);
            }
        }));
    });
}

/// Runs `case` for at most `max_scans` scans and says how it ended; a panic anywhere
/// (world, simulation, run) is caught and reported.
pub(crate) fn execute(case: &Case, registry: &Registry, max_scans: usize) -> Outcome {
    install_hook();
    IN_CASE.with(|f| f.set(true));
    let caught = catch_unwind(AssertUnwindSafe(|| {
        let setup = setup(case, registry)?;
        run_setup(&setup, registry, max_scans)
    }));
    IN_CASE.with(|f| f.set(false));
    match caught {
        Ok(Ok(result)) => classify(&result),
        Ok(Err((stage, e))) => {
            let kind = match e.downcast_ref::<segslam_pipeline::PipelineError>() {
                Some(p) => format!("{stage}/{}", p.kind()),
                None => stage.to_owned(),
            };
            Outcome::Error { kind, error: format!("{e:#}") }
        }
        Err(_) => {
            let (kind, message) = LAST_PANIC
                .with(|p| p.borrow_mut().take())
                .unwrap_or_else(|| ("unknown".into(), "(no message)".into()));
            Outcome::Panic { kind, message }
        }
    }
}
