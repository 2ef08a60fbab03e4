//! `cargo xtask reproduce <fig1|fig2|fig3|fig4|fig6|fig7|all>`: the paper's Section 2
//! inconsistency study (Rodriguez-Losada et al. 2007, Figs. 1-7), rerun with the workspace's
//! estimators on the scenarios of `segslam_sim::consistency`.
//!
//! For each figure: `<out>/<fig>.json` (every plotted series and the statistics over the
//! Monte Carlo runs), `<out>/<fig>.png` and `<out>/<fig>.svg`. `all` also writes
//! `<out>/summary.json` (the numbers `docs/experiments.md` quotes). Every task writes
//! `<out>/run_info.json` (the arguments, the wall time and the
//! [`provenance`](crate::report::provenance): host, git revision, time, command; the only
//! output that is not the same bytes for the same seed).
//!
//! The experiments themselves are library code (estimators, scenarios, NEES); this module
//! only loops over parameters and runs, and writes files:
//! - [`static_study`]: the static robot (Figs. 1-4), its statistics in [`static_stats`] and
//!   the three-step analysis of Eqs. 22-26 in [`three_step`];
//! - [`moving_study`]: the moving robot (Figs. 6-7), the estimators built through the
//!   estimator registry.

mod moving_study;
mod static_stats;
mod static_study;
mod three_step;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use clap::{Args, ValueEnum};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, MeasurementForm, StateForm, StepInput};
use segslam_geometry::{Gaussian, Pose2};
use segslam_sim::consistency::{MovingConfig, ScenarioRun, StaticConfig};
use serde_json::{Value, json};

use crate::plot::Figure;
use crate::report;
use moving_study::MovingStudy;
use static_study::StaticStudy;

/// Which figure to reproduce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Which {
    /// Static robot, initial heading variances P0 (Fig. 1).
    Fig1,
    /// Static robot, the three sensors (Fig. 2).
    Fig2,
    /// Static robot, three landmark distances (Fig. 3).
    Fig3,
    /// Static robot with re-initialisation every 3 observations: the hyperbolic law (Fig. 4).
    Fig4,
    /// Moving robot: trajectories and covariances (Fig. 6).
    Fig6,
    /// Moving robot: NEES (Fig. 7).
    Fig7,
    /// Everything, and `summary.json`.
    All,
}

/// Which state form the figures are made with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum FormArg {
    /// The paper's additive world-frame errors (its Eqs. 5-14 as printed).
    Additive,
    /// SPMap perturbations (each element's error in its own frame).
    Perturbation,
    /// Both, side by side.
    Both,
}

impl FormArg {
    /// The state forms to run, perturbation first.
    fn forms(self) -> Vec<StateForm> {
        match self {
            Self::Additive => vec![StateForm::Additive],
            Self::Perturbation => vec![StateForm::Perturbation],
            Self::Both => vec![StateForm::Perturbation, StateForm::Additive],
        }
    }
}

/// The suffix of a figure's name and the words of its title for a state form: nothing for
/// the perturbation form (today's names), `_additive` and "(additive form)" for the other.
pub(super) fn form_suffix(form: StateForm) -> (&'static str, &'static str) {
    match form {
        StateForm::Perturbation => ("", ""),
        StateForm::Additive => ("_additive", " (additive form)"),
    }
}

/// Arguments of `cargo xtask reproduce`.
#[derive(Debug, Clone, Args)]
pub(crate) struct ReproduceArgs {
    /// The figure to reproduce.
    #[arg(value_enum)]
    pub(crate) figure: Which,
    /// Monte Carlo runs (each run draws its own normalised noise sequence).
    #[arg(long, default_value_t = 20)]
    pub(crate) runs: usize,
    /// Seed of the noise (`ChaCha8Rng`; run r uses stream r).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Output directory [default: `target/segslam/reproduce` in the workspace]
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// The state form: the figures of the additive form are named `<fig>_additive`, and
    /// `summary.json` holds their numbers in its `additive` object.
    #[arg(long, value_enum, default_value_t = FormArg::Both)]
    pub(crate) form: FormArg,
}

/// Sizes of the experiments (the paper's by default; tests use smaller ones).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sizes {
    pub(crate) runs: usize,
    pub(crate) seed: u64,
    pub(crate) static_steps: usize,
    pub(crate) moving_steps: usize,
}

impl Sizes {
    fn paper(runs: usize, seed: u64) -> Self {
        Self {
            runs,
            seed,
            static_steps: StaticConfig::paper().steps,
            moving_steps: MovingConfig::paper().steps,
        }
    }
}

#[cfg(test)]
impl Sizes {
    /// The sizes of the tests: 4 runs, 120 static and 400 moving steps.
    fn small() -> Self {
        Self { runs: 4, seed: 1, static_steps: 120, moving_steps: 400 }
    }
}

/// Runs `cargo xtask reproduce`.
///
/// # Errors
/// Bad arguments, an estimator error, or a file that cannot be written.
pub(crate) fn run(args: &ReproduceArgs) -> Result<()> {
    if args.runs == 0 {
        return Err(anyhow!("--runs must be at least 1"));
    }
    let start = Instant::now();
    let sizes = Sizes::paper(args.runs, args.seed);
    // The default is in the workspace's target directory, wherever the task runs from.
    let out = args.out.clone().unwrap_or_else(|| report::workspace_target("reproduce"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let out = &out.canonicalize().unwrap_or(out);
    let mut summary = serde_json::Map::new();
    summary.insert("seed".into(), json!(args.seed));
    summary.insert("runs".into(), json!(args.runs));
    for form in args.form.forms() {
        let part = figures(args, &sizes, form, out)?;
        match form {
            StateForm::Perturbation => summary.extend(part),
            StateForm::Additive => {
                summary.insert("additive".into(), Value::Object(part));
            }
        }
    }
    if args.figure == Which::All {
        report::write_json(&out.join("summary.json"), &Value::Object(summary))?;
    }
    let wall = start.elapsed().as_secs_f64();
    report::write_json(&out.join("run_info.json"), &run_info(args, wall))?;
    println!(
        "reproduce {:?}: {} run(s), seed {}, wrote {} in {wall:.2} s",
        args.figure,
        args.runs,
        args.seed,
        out.display()
    );
    Ok(())
}

/// The figures of one state form, written, and their part of `summary.json`.
fn figures(
    args: &ReproduceArgs,
    sizes: &Sizes,
    form: StateForm,
    out: &Path,
) -> Result<serde_json::Map<String, Value>> {
    let want = |w: Which| args.figure == w || args.figure == Which::All;
    let mut summary = serde_json::Map::new();
    if want(Which::Fig1) || want(Which::Fig2) || want(Which::Fig3) || want(Which::Fig4) {
        let st = StaticStudy::compute(sizes, form)?;
        if want(Which::Fig1) {
            emit(out, &st.fig1(), &st.fig1_stats())?;
        }
        if want(Which::Fig2) {
            emit(out, &st.fig2(), &st.fig2_stats())?;
        }
        if want(Which::Fig3) {
            emit(out, &st.fig3(), &st.fig3_stats())?;
        }
        if want(Which::Fig4) {
            emit(out, &st.fig4(), &st.fig4_stats()?)?;
        }
        if args.figure == Which::All {
            for (k, v) in st.summary()? {
                summary.insert(k, v);
            }
        }
    }
    if want(Which::Fig6) || want(Which::Fig7) {
        let mv = MovingStudy::compute(sizes, form)?;
        if want(Which::Fig6) {
            emit(out, &mv.fig6(), &mv.fig6_stats())?;
        }
        if want(Which::Fig7) {
            emit(
                out,
                &mv.fig7(MeasurementForm::Implicit)?,
                &mv.fig7_stats(MeasurementForm::Implicit)?,
            )?;
            emit(
                out,
                &mv.fig7(MeasurementForm::Explicit)?,
                &mv.fig7_stats(MeasurementForm::Explicit)?,
            )?;
        }
        if args.figure == Which::All {
            summary.insert("moving".into(), mv.summary(MeasurementForm::Implicit)?);
            summary.insert("moving_explicit".into(), mv.summary(MeasurementForm::Explicit)?);
        }
    }
    Ok(summary)
}

/// Writes `<fig>.json` (series and statistics), `<fig>.png` and `<fig>.svg`.
fn emit(out: &Path, fig: &Figure, stats: &Value) -> Result<()> {
    let value = json!({ "figure": fig, "stats": stats });
    report::write_json(&out.join(format!("{}.json", fig.name)), &value)?;
    crate::plot::write(fig, out)?;
    println!("  {}: {}", fig.name, fig.title);
    Ok(())
}

/// What `run_info.json` holds: the task, the arguments, the wall time and the build profile,
/// with the report's provenance, whose host, git revision and time are also repeated at the
/// top level (the keys this file had before the provenance object).
fn run_info(args: &ReproduceArgs, wall: f64) -> Value {
    let provenance = report::provenance("cargo xtask reproduce");
    json!({
        "task": "reproduce",
        "figure": format!("{:?}", args.figure),
        "runs": args.runs,
        "seed": args.seed,
        "form": format!("{:?}", args.form).to_lowercase(),
        "git_revision": provenance.git_revision,
        "host": provenance.host,
        "unix_time": provenance.unix_time,
        "wall_seconds": wall,
        "release": !cfg!(debug_assertions),
        "provenance": provenance,
    })
}

/// Runs an estimator over a scenario: the robot estimate before the first step, then after
/// every step.
fn trace(est: &mut dyn Estimator, run: &ScenarioRun) -> Result<Vec<Gaussian<Pose2>>> {
    let mut out = Vec::with_capacity(run.steps.len() + 1);
    out.push(est.robot());
    for (k, s) in run.steps.iter().enumerate() {
        let input = StepInput {
            odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
            forget: &s.forget,
            observations: &s.observations,
        };
        est.step(&input, &KnownCorrespondences)
            .with_context(|| format!("{} at step {k}", est.name()))?;
        out.push(est.robot());
    }
    Ok(out)
}

/// The EKF configuration of the whole study: the paper's, with the measurement equation
/// `form` and the state form `state_form`.
fn config(form: MeasurementForm, state_form: StateForm) -> EkfConfig {
    EkfConfig { measurement: form, state_form, ..EkfConfig::paper() }
}

/// The time steps `0, 1, ..., n - 1` as a plot axis.
fn steps_axis(n: usize) -> Vec<f64> {
    (0..n).map(|k| k as f64).collect()
}

/// The mean of `v` (NaN when empty).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduce_writes_every_output_deterministically() {
        let dir =
            std::env::temp_dir().join(format!("segslam-reproduce-test-{}", std::process::id()));
        let args = ReproduceArgs {
            figure: Which::Fig4,
            runs: 2,
            seed: 3,
            out: Some(dir.clone()),
            form: FormArg::Both,
        };
        // Full-size static study (500 steps) with 2 runs is quick even in the test profile.
        run(&args).expect("reproduces");
        let first = std::fs::read(dir.join("fig4.json")).expect("json");
        assert!(dir.join("fig4.png").exists() && dir.join("fig4.svg").exists());
        assert!(dir.join("fig4_additive.json").exists() && dir.join("fig4_additive.png").exists());
        run(&args).expect("reproduces");
        assert_eq!(
            first,
            std::fs::read(dir.join("fig4.json")).expect("json"),
            "same seed, same bytes"
        );
        let info: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("run_info.json")).expect("info"),
        )
        .expect("json");
        for key in ["task", "figure", "runs", "seed", "git_revision", "host", "unix_time"] {
            assert!(!info[key].is_null(), "run_info.json has no {key}");
        }
        assert!(info["wall_seconds"].is_f64() && info["release"].is_boolean());
        assert_eq!(info["provenance"]["tool"], "cargo xtask reproduce");
        assert_eq!(info["host"], info["provenance"]["host"]);
        assert!(run(&ReproduceArgs { runs: 0, ..args }).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn both_forms_write_their_figures_and_their_summary() {
        let dir =
            std::env::temp_dir().join(format!("segslam-reproduce-forms-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let args = ReproduceArgs {
            figure: Which::All,
            runs: 4,
            seed: 1,
            out: Some(dir.clone()),
            form: FormArg::Both,
        };
        let sizes = Sizes::small();
        let perturbation = figures(&args, &sizes, StateForm::Perturbation, &dir).expect("runs");
        let additive = figures(&args, &sizes, StateForm::Additive, &dir).expect("runs");
        // The same keys in both forms.
        let keys = |m: &serde_json::Map<String, Value>| m.keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys(&perturbation), keys(&additive));
        for f in ["fig1", "fig4", "fig6", "fig7", "fig7_explicit"] {
            assert!(dir.join(format!("{f}.json")).is_file(), "{f}");
            assert!(dir.join(format!("{f}_additive.json")).is_file(), "{f}_additive");
        }
        // The paper's claims in the additive form, at small size: one re-initialisation law
        // for every landmark and sensor, and a higher variance ceiling than the perturbation
        // form's.
        let sr = &additive["static_reinit"];
        let num = |v: &Value| v.as_f64().expect("number");
        assert!(num(&sr["max_rel_spread_across_landmarks"]) < 1e-10, "{sr}");
        assert!(num(&sr["max_rel_spread_across_sensors"]) < 0.02, "{sr}");
        assert!(num(&perturbation["static_reinit"]["max_rel_spread_across_landmarks"]) > 0.1);
        let var = |m: &serde_json::Map<String, Value>| {
            num(&m["moving"]["global_ekf"]["final_angular_var"])
        };
        assert!(
            var(&additive) > 2.0 * var(&perturbation),
            "{} {}",
            var(&additive),
            var(&perturbation)
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
