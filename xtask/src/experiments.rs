//! `cargo xtask experiment`: the end-to-end experiments of `docs/results.md`, each a batch
//! of `cargo xtask run`s with one table out.
//!
//! ```text
//! cargo xtask experiment loops [--seeds 20] [--worlds loop,two-loops] [--uncalibrated]
//! cargo xtask experiment belgioioso [--seeds 10]
//! cargo xtask experiment real [--datasets intel,mit-csail,fr-clinic]
//! cargo xtask experiment corridor [--seed 1]
//! ```
//!
//! Every experiment runs each estimator of `--estimators` (default `ekf,ekf-shape`) with its
//! preset configuration (`simulator` for simulated worlds, `real` for everything else: one
//! parameter set for every real log), writes every run's outputs under
//! `target/segslam/experiments/<experiment>/` and, there, `results.md` (the tables) and
//! `results.json` (every number, and the provenance).
//!
//! **Did a loop close?** The revisits of the reference trajectory
//! ([`segslam_eval::loops`]) are the loop closures; at each, the closure is judged over the
//! window of 15 m of path that follows the return. A loop is **closed** when, in the window,
//! (a) at least [`MIN_OLD_PAIRINGS`] observations paired with features mapped before the
//! loop (at least 30 m of path earlier; with map joining, an observation paired with a local
//! feature counts when the window's joins fused that feature into such an old one), (b) no observation paired with a feature of another
//! wall line (simulated worlds, where the walls are known), and (c) the closure error of
//! the estimate (its relative pose to the old step against the reference's) is under
//! [`MAX_CLOSURE_M`] and [`MAX_CLOSURE_DEG`]. A missed closure fails (a), a wrong one (b)
//! or (c).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::builder::PossibleValuesParser;
use clap::{Args, Subcommand};
use segslam_eval::loops::{RevisitConfig, closure_error, find_revisits, path_lengths};
use segslam_geometry::Pose2;
use segslam_pipeline::{FinishView, IncrementSource, Registry, StepHook, StepView};
use serde::{Deserialize, Serialize};

pub(crate) mod corridor;
mod monte_carlo;
mod tables;

pub(crate) use monte_carlo::monte_carlo_nees;
use tables::{loop_table, opt, real_table};

use crate::report::{Provenance, provenance, workspace_target, write_json};
use crate::run::{Finished, Outputs, RunArgs, execute_with, prepare};

/// Fewest pairings with old features in a closure window for the loop to count as closed.
pub(crate) const MIN_OLD_PAIRINGS: usize = 5;
/// Largest closure error (m) of a closed loop.
pub(crate) const MAX_CLOSURE_M: f64 = 0.5;
/// Largest closure error (degrees) of a closed loop.
pub(crate) const MAX_CLOSURE_DEG: f64 = 2.0;

/// Arguments of `cargo xtask experiment`.
#[derive(Debug, Args)]
pub(crate) struct ExperimentArgs {
    /// Which experiment.
    #[command(subcommand)]
    which: Which,
    /// Estimators to compare (registered names).
    #[arg(long, value_delimiter = ',', default_value = "ekf,ekf-shape", global = true)]
    estimators: Vec<String>,
    /// A run configuration (TOML) for every run instead of the presets.
    #[arg(long, value_name = "FILE.toml", global = true)]
    config: Option<PathBuf>,
    /// Output folder (default: `target/segslam/experiments/<experiment>`).
    #[arg(long, value_name = "DIR", global = true)]
    out: Option<PathBuf>,
    /// Where the estimators' increments come from (overrides the configuration's).
    #[arg(long, global = true, value_parser = PossibleValuesParser::new(IncrementSource::NAMES))]
    increments: Option<String>,
}

/// The experiments.
#[derive(Debug, Subcommand)]
enum Which {
    /// Simulated worlds, several seeds: ATE, ANEES, loops closed.
    Loops {
        /// Seeds 1..=N.
        #[arg(long, default_value_t = 20)]
        seeds: u64,
        /// Built-in worlds.
        #[arg(long, value_delimiter = ',', default_value = "loop,two-loops")]
        worlds: Vec<String>,
        /// Odometry with the paper's uncalibrated systematic error.
        #[arg(long)]
        uncalibrated: bool,
    },
    /// Belgioioso (real scans, synthetic odometry), several odometry seeds: loops closed, ATE.
    Belgioioso {
        /// Seeds 0..N.
        #[arg(long, default_value_t = 10)]
        seeds: u64,
    },
    /// Range-bearing point landmarks, several seeds of the rb-log simulator's standard run
    /// (200 landmarks, 2 laps; `cargo xtask rbsim`): ATE, ANEES.
    Points {
        /// Seeds 1..=N.
        #[arg(long, default_value_t = 50)]
        seeds: u64,
        /// The association (`known`, `nn`, `jcbb`).
        #[arg(long, default_value = "known")]
        assoc: String,
    },
    /// Real datasets with relations: relations error against dead reckoning.
    Real {
        /// Datasets under `$SEGSLAM_DATA`.
        #[arg(long, value_delimiter = ',', default_value = "intel,mit-csail,fr-clinic")]
        datasets: Vec<String>,
    },
    /// The `corridor` world there and back (the paper's Fig. 17): the robot's heading
    /// variance along the route, one run per estimator.
    Corridor {
        /// The simulation seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

impl ExperimentArgs {
    /// The command line that reproduces this experiment (for the results' provenance).
    fn command(&self, what: &str) -> String {
        let mut c =
            format!("cargo xtask experiment {what} --estimators {}", self.estimators.join(","));
        if let Some(config) = &self.config {
            let _ = write!(c, " --config {}", config.display());
        }
        if let Some(increments) = &self.increments {
            let _ = write!(c, " --increments {increments}");
        }
        c
    }

    /// The arguments of one run of the experiment: `base` with `estimator`, this
    /// experiment's configuration and increments, quiet.
    fn run_args(&self, base: RunArgs, estimator: &str) -> RunArgs {
        let mut a = quiet(base, estimator, self.config.as_ref());
        a.increments.clone_from(&self.increments);
        a
    }
}

/// Which map features each step paired with, when each was made and (map joining) which
/// features merged into which.
#[derive(Default)]
pub(crate) struct PairingLog {
    /// Feature ids paired at each step.
    paired: Vec<Vec<u64>>,
    /// Step at which each feature was added.
    created: HashMap<u64, usize>,
    /// Features fused into another: `id -> (the id it merged into, step)`.
    fused_into: HashMap<u64, (u64, usize)>,
}

impl PairingLog {
    /// The feature `id` stands for at step `by`: itself, or (map joining) the feature it was
    /// fused into at or before `by`, followed through chains of fusions.
    fn resolve(&self, mut id: u64, by: usize) -> u64 {
        for _ in 0..self.fused_into.len() {
            match self.fused_into.get(&id) {
                Some(&(into, k)) if k <= by => id = into,
                _ => break,
            }
        }
        id
    }
}

impl StepHook for PairingLog {
    fn name(&self) -> &str {
        "pairing log"
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        let k = view.record.index;
        let ids = view.report.map_or_else(Vec::new, |r| r.paired.iter().map(|p| p.1.0).collect());
        if let Some(r) = view.report {
            for (_, id) in &r.added {
                self.created.insert(id.0, k);
            }
            for (from, into) in &r.fused {
                self.fused_into.insert(from.0, (into.0, k));
            }
        }
        self.paired.push(ids);
        Ok(())
    }

    /// The fusions of the last join (map joining's `finish()`), at the last step.
    fn on_finish(&mut self, view: &FinishView<'_>) -> Result<(), String> {
        for (from, into) in &view.report.fused {
            self.fused_into.insert(from.0, (into.0, view.last_step));
        }
        Ok(())
    }
}

/// One loop closure of one run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Closure {
    /// Path (m) of the reference at the return.
    pub(crate) path_m: f64,
    /// Steps of the window.
    pub(crate) start: usize,
    pub(crate) end: usize,
    /// The old step the closure is judged against.
    pub(crate) old: usize,
    /// Pairings in the window with features made at least `min_gap` of path before it.
    pub(crate) old_pairings: usize,
    /// Pairings in the window with features of another wall line (simulated only).
    pub(crate) mismatched: Option<usize>,
    /// Closure error (m, degrees).
    pub(crate) error_m: f64,
    pub(crate) error_deg: f64,
    /// The verdict.
    pub(crate) closed: bool,
}

/// One run's numbers.
#[derive(Debug, Clone, Serialize)]
struct RunRow {
    group: String,
    estimator: String,
    seed: Option<u64>,
    out: PathBuf,
    scans: usize,
    features: usize,
    state_dim: usize,
    wall_s: f64,
    /// The estimator's own time (s): the run's steps without the front end and extraction.
    estimator_s: f64,
    realtime_factor: f64,
    /// Time covered by the processed scans (s).
    log_duration_s: f64,
    step_ms_p50: f64,
    step_ms_p95: f64,
    step_ms_max: f64,
    ate_rmse: Option<f64>,
    odometry_ate_rmse: Option<f64>,
    anees: Option<f64>,
    mismatched: Option<usize>,
    relations_trans_mean: Option<f64>,
    relations_trans_std: Option<f64>,
    relations_rot_mean_deg: Option<f64>,
    relations_n: Option<usize>,
    odometry_relations_trans_mean: Option<f64>,
    odometry_relations_rot_mean_deg: Option<f64>,
    healthy: Option<bool>,
    stopped: Option<String>,
    closures: Vec<Closure>,
    /// NEES per step (for the Monte Carlo statistics; not written).
    #[serde(skip)]
    nees: Vec<Option<f64>>,
    /// Each axis's squared error over its variance per step (`axis_nees`; not written).
    #[serde(skip)]
    axes: Vec<Option<[f64; 3]>>,
}

pub(crate) fn closures(
    finished: &Finished,
    log: &PairingLog,
    labelled: bool,
) -> Result<Vec<Closure>> {
    let records = &finished.records;
    let Some(reference) = records.iter().map(|r| r.reference).collect::<Option<Vec<Pose2>>>()
    else {
        return Ok(Vec::new());
    };
    // The estimate at each step; at the last, the one after `finish()` (map joining: a
    // loop closed by the join of the last local map is judged with that join done).
    let mut estimate: Vec<Pose2> = records.iter().map(|r| r.robot).collect();
    if let (Some(last), Some(end)) = (estimate.last_mut(), finished.final_robot) {
        *last = end;
    }
    let config = RevisitConfig::default();
    let s = path_lengths(&reference);
    let mut out = Vec::new();
    for r in find_revisits(&reference, &config)? {
        let before = r.path_at_start - config.min_gap;
        // An observation paired with a feature made before the loop, or (map joining) with a
        // local feature that was fused into one by the window's end.
        let old_pairings = (r.start..=r.end)
            .flat_map(|k| log.paired[k].iter())
            .map(|&id| log.resolve(id, r.end))
            .filter(|id| log.created.get(id).is_some_and(|&c| s[c] < before))
            .count();
        let mismatched =
            labelled.then(|| (r.start..=r.end).map(|k| records[k].mismatched).sum::<usize>());
        let (et, er) = closure_error(&estimate, &reference, &r)?;
        let closed = old_pairings >= MIN_OLD_PAIRINGS
            && mismatched.unwrap_or(0) == 0
            && et <= MAX_CLOSURE_M
            && er.to_degrees() <= MAX_CLOSURE_DEG;
        out.push(Closure {
            path_m: r.path_at_start,
            start: r.start,
            end: r.end,
            old: r.old,
            old_pairings,
            mismatched,
            error_m: et,
            error_deg: er.to_degrees(),
            closed,
        });
    }
    Ok(out)
}

fn one_run(
    args: &RunArgs,
    registry: &Registry,
    group: &str,
    out: &Path,
    plots: bool,
) -> Result<RunRow> {
    let prepared = prepare(args, registry)?;
    let labelled = args.sim.is_some() || args.world.is_some();
    let outputs = Outputs {
        mcap: false,
        ros2_out: None,
        plots,
        progress: false,
        map_every: 0,
        max_scans: None,
        interruptible: false,
    };
    let mut log = PairingLog::default();
    let finished = execute_with(prepared, outputs, out, &mut [&mut log])?;
    let closures = closures(&finished, &log, labelled)?;
    let s = &finished.summary;
    let rel = s.relations.as_ref();
    let odo = s.relations_odometry.as_ref();
    Ok(RunRow {
        group: group.to_string(),
        estimator: s.estimator.clone(),
        seed: args.seed,
        out: out.to_path_buf(),
        scans: s.scans,
        features: s.features,
        state_dim: s.state_dim,
        wall_s: s.wall_s,
        estimator_s: s.estimator_s,
        realtime_factor: s.realtime_factor,
        log_duration_s: s.log_duration_s,
        step_ms_p50: s.step_ms.p50,
        step_ms_p95: s.step_ms.p95,
        step_ms_max: s.step_ms.max,
        ate_rmse: s.ate_rmse,
        odometry_ate_rmse: s.odometry_ate_rmse,
        anees: s.anees,
        mismatched: s.pairings.as_ref().map(|p| p.mismatched),
        relations_trans_mean: rel.map(|r| r.trans_mean),
        relations_trans_std: rel.map(|r| r.trans_std),
        relations_rot_mean_deg: rel.map(|r| r.rot_mean_deg),
        relations_n: rel.map(|r| r.n),
        odometry_relations_trans_mean: odo.map(|r| r.trans_mean),
        odometry_relations_rot_mean_deg: odo.map(|r| r.rot_mean_deg),
        healthy: s.covariance_health.as_ref().map(|h| h.healthy),
        stopped: s.stopped.as_ref().map(|r| r.error.clone()),
        closures,
        nees: finished.records.iter().map(|r| r.nees).collect(),
        axes: finished
            .records
            .iter()
            .map(|r| {
                let estimate = segslam_geometry::Gaussian { mean: r.robot, cov: r.robot_cov };
                r.reference.and_then(|t| segslam_eval::nees::axis_nees(&estimate, &t).ok())
            })
            .collect(),
    })
}

fn quiet(mut args: RunArgs, estimator: &str, config: Option<&PathBuf>) -> RunArgs {
    args.estimator = Some(estimator.to_string());
    args.config = config.cloned();
    args.quiet = true;
    args.no_mcap = true;
    args
}

/// The results of an experiment, as written to `results.json`.
#[derive(Debug, Serialize)]
struct Results<'a> {
    experiment: &'a str,
    criteria: Criteria,
    runs: &'a [RunRow],
    provenance: Provenance,
}

#[derive(Debug, Serialize)]
struct Criteria {
    revisit: RevisitConfig,
    min_old_pairings: usize,
    max_closure_m: f64,
    max_closure_deg: f64,
}

fn write_results(out: &Path, name: &str, command: &str, rows: &[RunRow], md: &str) -> Result<()> {
    let results = Results {
        experiment: name,
        criteria: Criteria {
            revisit: RevisitConfig::default(),
            min_old_pairings: MIN_OLD_PAIRINGS,
            max_closure_m: MAX_CLOSURE_M,
            max_closure_deg: MAX_CLOSURE_DEG,
        },
        runs: rows,
        provenance: provenance("cargo xtask experiment"),
    };
    write_json(&out.join("results.json"), &results)?;
    let text = format!("<!-- {command} -->\n{md}");
    std::fs::write(out.join("results.md"), &text)
        .with_context(|| format!("writing {}", out.join("results.md").display()))?;
    println!("{md}");
    println!("wrote {} and results.json", out.join("results.md").display());
    Ok(())
}

/// Runs `cargo xtask experiment`.
pub(crate) fn run(args: &ExperimentArgs, registry: &Registry) -> Result<()> {
    for e in &args.estimators {
        registry.get(e)?;
    }
    match &args.which {
        Which::Loops { seeds, worlds, uncalibrated } => {
            let name = if *uncalibrated { "loops-uncalibrated" } else { "loops" };
            let out = args
                .out
                .clone()
                .unwrap_or_else(|| workspace_target(&format!("experiments/{name}")));
            let mut rows = Vec::new();
            for w in worlds {
                for e in &args.estimators {
                    for seed in 1..=*seeds {
                        let mut a = args.run_args(RunArgs::sim(w), e);
                        a.seed = Some(seed);
                        a.uncalibrated = *uncalibrated;
                        let dir = out.join(w).join(e).join(format!("seed-{seed}"));
                        let row = one_run(&a, registry, w, &dir, seed == 1)?;
                        eprintln!(
                            "{w} {e} seed {seed}: ATE {} m, ANEES {}, closed {:?}",
                            opt(row.ate_rmse, 3),
                            opt(row.anees, 1),
                            row.closures.iter().map(|c| c.closed).collect::<Vec<_>>()
                        );
                        rows.push(row);
                    }
                }
            }
            let md = loop_table(&rows, worlds, &args.estimators);
            let command = args.command(&format!(
                "loops --seeds {seeds} --worlds {}{}",
                worlds.join(","),
                if *uncalibrated { " --uncalibrated" } else { "" }
            ));
            write_results(&out, name, &command, &rows, &md)
        }
        Which::Belgioioso { seeds } => {
            let out =
                args.out.clone().unwrap_or_else(|| workspace_target("experiments/belgioioso"));
            let mut rows = Vec::new();
            for e in &args.estimators {
                for seed in 0..*seeds {
                    let mut a = args.run_args(RunArgs::sim("loop"), e);
                    a.sim = None;
                    a.dataset = Some("belgioioso".into());
                    a.seed = Some(seed);
                    let dir = out.join(e).join(format!("seed-{seed}"));
                    let row = one_run(&a, registry, "belgioioso", &dir, seed == 0)?;
                    eprintln!(
                        "belgioioso {e} seed {seed}: ATE {} m, closures {:?}",
                        opt(row.ate_rmse, 3),
                        row.closures
                            .iter()
                            .map(|c| format!(
                                "{:.0} m: {} ({} old, {:.2} m {:.1}°)",
                                c.path_m, c.closed, c.old_pairings, c.error_m, c.error_deg
                            ))
                            .collect::<Vec<_>>()
                    );
                    rows.push(row);
                }
            }
            let md = loop_table(&rows, &["belgioioso".to_string()], &args.estimators);
            let command = args.command(&format!("belgioioso --seeds {seeds}"));
            write_results(&out, "belgioioso", &command, &rows, &md)
        }
        Which::Points { seeds, assoc } => {
            let out = args.out.clone().unwrap_or_else(|| workspace_target("experiments/points"));
            let group = format!("rb-{assoc}");
            let mut rows = Vec::new();
            for seed in 1..=*seeds {
                let log = out.join("logs").join(format!("seed-{seed}.rblog"));
                crate::rbsim::sim(&crate::rbsim::RbSimArgs {
                    out: log.clone(),
                    seed,
                    laps: None,
                    landmarks: None,
                })?;
                for e in &args.estimators {
                    let mut a = args.run_args(RunArgs::sim("loop"), e);
                    a.sim = None;
                    a.input = Some(log.clone());
                    a.assoc = Some(assoc.clone());
                    let dir = out.join(e).join(format!("seed-{seed}"));
                    let row = one_run(&a, registry, &group, &dir, seed == 1)?;
                    eprintln!(
                        "points {e} seed {seed}: ATE {} m, ANEES {}",
                        opt(row.ate_rmse, 3),
                        opt(row.anees, 2)
                    );
                    rows.push(row);
                }
            }
            let md = loop_table(&rows, &[group], &args.estimators);
            let command = args.command(&format!("points --seeds {seeds} --assoc {assoc}"));
            write_results(&out, "points", &command, &rows, &md)
        }
        Which::Real { datasets } => {
            let out = args.out.clone().unwrap_or_else(|| workspace_target("experiments/real"));
            let mut rows = Vec::new();
            for d in datasets {
                for e in &args.estimators {
                    let mut a = args.run_args(RunArgs::sim("loop"), e);
                    a.sim = None;
                    a.dataset = Some(d.clone());
                    let dir = out.join(d).join(e);
                    let row = one_run(&a, registry, d, &dir, true)?;
                    eprintln!(
                        "{d} {e}: relations {} m {}°, {:.1} s",
                        opt(row.relations_trans_mean, 3),
                        opt(row.relations_rot_mean_deg, 2),
                        row.wall_s
                    );
                    rows.push(row);
                }
            }
            if rows.is_empty() {
                bail!("no runs");
            }
            let md = real_table(&rows);
            let command = args.command(&format!("real --datasets {}", datasets.join(",")));
            write_results(&out, "real", &command, &rows, &md)
        }
        Which::Corridor { seed } => {
            let out = args.out.clone().unwrap_or_else(|| workspace_target("experiments/corridor"));
            let command = args.command(&format!("corridor --seed {seed}"));
            corridor::run(&args.estimators, args.config.as_ref(), *seed, &out, registry, &command)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_simulated_loop_closes_once_with_the_shape_ekf() {
        // The `loop` world with every 4th scan kept would be faster, but the run command
        // takes whole logs; the loop world runs in about a second in debug builds.
        let dir = std::env::temp_dir().join(format!("segslam-exp-{}", std::process::id()));
        let mut a = quiet(RunArgs::sim("loop"), "ekf-shape", None);
        a.seed = Some(3);
        let row = one_run(&a, &Registry::builtin(), "loop", &dir, false).expect("runs");
        assert_eq!(row.closures.len(), 1, "{:?}", row.closures);
        let c = &row.closures[0];
        assert!(c.closed, "{c:?}");
        assert!(c.old_pairings >= MIN_OLD_PAIRINGS && c.mismatched == Some(0), "{c:?}");
        assert!(c.path_m > 90.0 && c.path_m < 100.0, "{c:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The committed model-noise configuration is the simulator preset but for the segment
    /// model noise, so that the two tables of `docs/results.md` differ in that alone.
    #[test]
    fn the_model_noise_fixture_is_the_simulator_preset_but_for_the_noise() {
        use segslam_estimators::{EkfConfig, EstimatorConfig};
        use segslam_pipeline::RunConfig;
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/configs/simulator-model-noise.toml");
        let text = std::fs::read_to_string(&path).expect("the fixture is committed");
        let config = RunConfig::from_toml(&text).expect("valid");
        let ekf =
            EkfConfig { segment_model_noise: [0.01, 0.2f64.to_radians()], ..EkfConfig::robust() };
        let mut expected = RunConfig::simulator();
        expected.estimator = EstimatorConfig::new("ekf", &ekf).expect("serialises");
        assert_eq!(config, expected);
    }

    /// The known-correspondences configuration is the simulator preset but for the
    /// association.
    #[test]
    fn the_known_association_fixture_is_the_simulator_preset_but_for_the_association() {
        use segslam_association::AssociatorConfig;
        use segslam_estimators::{EkfConfig, EstimatorConfig};
        use segslam_pipeline::RunConfig;
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/configs/simulator-known.toml");
        let text = std::fs::read_to_string(&path).expect("the fixture is committed");
        let config = RunConfig::from_toml(&text).expect("valid");
        let mut expected = RunConfig::simulator();
        expected.association = AssociatorConfig::Known;
        expected.estimator = EstimatorConfig::new("ekf", &EkfConfig::robust()).expect("serialises");
        assert_eq!(config, expected);
    }

    /// The wide-gates configuration is the simulator preset but for JCBB's two
    /// confidences.
    #[test]
    fn the_wide_gates_fixture_is_the_simulator_preset_but_for_the_gates() {
        use segslam_association::{AssociatorConfig, JcbbConfig};
        use segslam_estimators::{EkfConfig, EstimatorConfig};
        use segslam_pipeline::RunConfig;
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/configs/simulator-wide-gates.toml");
        let text = std::fs::read_to_string(&path).expect("the fixture is committed");
        let config = RunConfig::from_toml(&text).expect("valid");
        let mut jcbb = JcbbConfig::paper();
        jcbb.gating.confidence = 0.999;
        jcbb.joint_confidence = 0.999;
        let mut expected = RunConfig::simulator();
        expected.association = AssociatorConfig::Jcbb(jcbb);
        expected.estimator = EstimatorConfig::new("ekf", &EkfConfig::robust()).expect("serialises");
        assert_eq!(config, expected);
    }

    /// Each at-the-observation fixture is its base configuration (the preset, the known
    /// ids, the wide gates) but for `segment_jacobians_on_line`, off as in the paper's EKF.
    #[test]
    fn the_at_observation_fixtures_are_their_bases_but_for_the_segment_jacobians() {
        use segslam_estimators::{EkfConfig, EstimatorConfig};
        use segslam_pipeline::RunConfig;
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/configs");
        let read = |name: &str| {
            let text = std::fs::read_to_string(dir.join(name)).expect("the fixture is committed");
            RunConfig::from_toml(&text).expect("valid")
        };
        assert!(EkfConfig::robust().segment_jacobians_on_line, "the presets take the line");
        let at = EkfConfig { segment_jacobians_on_line: false, ..EkfConfig::robust() };
        let at = EstimatorConfig::new("ekf", &at).expect("serialises");
        for (fixture, base) in [
            ("simulator-at-observation.toml", RunConfig::simulator()),
            ("simulator-known-at-observation.toml", read("simulator-known.toml")),
            ("simulator-wide-gates-at-observation.toml", read("simulator-wide-gates.toml")),
        ] {
            assert_ne!(read(fixture), base, "{fixture}");
            let mut expected = base;
            expected.estimator = at.clone();
            assert_eq!(read(fixture), expected, "{fixture}");
        }
    }

    /// A loop closed by the join of the last local map, in `finish()`, is credited: the
    /// hook records that join's fusions at the last step.
    #[test]
    fn the_last_join_is_logged_at_the_last_step() {
        use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, UpdateReport};
        use segslam_geometry::Gaussian;
        use segslam_pipeline::FinishView;
        let ekf = GlobalEkf::new(
            EkfConfig::robust(),
            &Gaussian::new(Pose2::IDENTITY, nalgebra::Matrix3::identity()).expect("valid"),
        )
        .expect("ekf");
        let report = UpdateReport {
            fused: vec![(segslam_estimators::FeatureId(7), segslam_estimators::FeatureId(3))],
            base_changed: true,
            ..UpdateReport::default()
        };
        let mut log = PairingLog::default();
        let view = FinishView { last_step: 41, report: &report, estimator: &ekf as &dyn Estimator };
        log.on_finish(&view).expect("logs");
        assert_eq!(log.resolve(7, 40), 7, "not before the last step");
        assert_eq!(log.resolve(7, 41), 3);
    }

    #[test]
    fn fusions_resolve_to_the_feature_they_merged_into_by_the_step() {
        let mut log = PairingLog::default();
        log.fused_into.insert(7, (3, 10));
        log.fused_into.insert(3, (1, 20));
        assert_eq!(log.resolve(7, 5), 7, "not fused yet");
        assert_eq!(log.resolve(7, 10), 3);
        assert_eq!(log.resolve(7, 25), 1, "through the chain");
        assert_eq!(log.resolve(9, 25), 9);
    }

    /// With map joining (plain and robocentric) the observations of the return pair with
    /// local features; the loop counts as closed through the joins that fused them into the
    /// old walls.
    #[test]
    fn a_short_simulated_loop_closes_with_local_maps() {
        let config = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../fixtures/configs/simulator-model-noise.toml");
        for estimator in ["local-maps", "robocentric-maps"] {
            let dir = std::env::temp_dir()
                .join(format!("segslam-exp-{estimator}-{}", std::process::id()));
            let mut a = quiet(RunArgs::sim("loop"), estimator, Some(&config));
            a.seed = Some(3);
            let row = one_run(&a, &Registry::builtin(), "loop", &dir, false).expect("runs");
            assert_eq!(row.closures.len(), 1, "{estimator}: {:?}", row.closures);
            let c = &row.closures[0];
            assert!(c.closed, "{estimator}: {c:?}");
            assert!(
                c.old_pairings >= MIN_OLD_PAIRINGS && c.mismatched == Some(0),
                "{estimator}: {c:?}"
            );
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}
