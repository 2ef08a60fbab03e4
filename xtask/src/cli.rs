//! The command line: the tasks, their arguments, and the choices that come from the
//! estimator registry (`--estimator`, `--estimators`), so that estimators registered by
//! another crate appear without editing this file.

use std::ffi::OsString;

use anyhow::Result;
use clap::builder::{PossibleValue, PossibleValuesParser};
use clap::{Arg, CommandFactory, FromArgMatches, Parser, Subcommand};
use segslam_estimators::Registry;

use crate::{
    compare, convert, demo, estimators, eval, experiments, fuzz, matrix, rbsim, reproduce, run,
    sim, soak,
};

/// segslam's task runner.
#[derive(Debug, Parser)]
#[command(name = "cargo xtask", about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    task: Option<Task>,
}

/// The tasks.
#[derive(Debug, Subcommand)]
enum Task {
    /// The README's main job: simulate the `loop` world, run SLAM with shape constraints,
    /// print the summary and write the outputs (no data needed).
    Demo,
    /// Run SLAM on a dataset, a log file (CARMEN, MCAP, rb-log) or a simulated world.
    Run(Box<run::RunArgs>),
    /// The registered estimators: name, description, what they map (`--markdown`: the
    /// table of docs/architecture.md).
    Estimators(estimators::EstimatorsArgs),
    /// Reproduce the paper's Section 2 figures (inconsistency study).
    Reproduce(reproduce::ReproduceArgs),
    /// Simulate a built-in world, a generated floor or a world file and write a CARMEN log
    /// with ground truth.
    Sim(sim::SimArgs),
    /// Simulate a range-bearing point-landmark run and write it as an rb-log.
    Rbsim(rbsim::RbSimArgs),
    /// Evaluate a trajectory against a relations file (Kümmerle et al. 2009).
    Eval(eval::EvalArgs),
    /// The end-to-end experiments of `docs/results.md` (loops closed, ATE, ANEES, relations).
    Experiment(experiments::ExperimentArgs),
    /// Two folders of JSON outputs compared number by number (timings aside).
    Compare(compare::CompareArgs),
    /// The benchmark matrix: estimators x worlds x datasets x seeds, one JSON per cell, and
    /// its report (Table 1, consistency, accuracy, loops, Fig. 17, cost growth).
    Matrix(matrix::MatrixArgs),
    /// Many short runs on random worlds with random settings, every estimator with NN and
    /// JCBB: counts clean ends and errors by kind, shrinks and writes out the failures.
    Soak(soak::SoakArgs),
    /// Every cargo-fuzz target (nightly, libFuzzer) for `--seconds` each: executions and
    /// crashes per target.
    Fuzz(fuzz::FuzzArgs),
    /// A CARMEN log (or a dataset) to a ROS 2 bag, or a ROS 2 bag to a CARMEN log.
    Convert(convert::ConvertArgs),
}

/// Every task with whether it is built yet and, if not, the issue that builds it.
const TASKS: &[(&str, Option<&str>)] = &[
    ("demo", None),
    ("run", None),
    ("estimators", None),
    ("reproduce", None),
    ("sim", None),
    ("rbsim", None),
    ("eval", None),
    ("experiment", None),
    ("compare", None),
    ("matrix", None),
    ("soak", None),
    ("fuzz", None),
    ("convert", None),
];

fn list_tasks() {
    println!("cargo xtask <task>: the tasks of the segslam workspace\n");
    for (name, pending) in TASKS {
        match pending {
            None => println!("  {name:<10} built"),
            Some(issue) => println!("  {name:<10} NOT BUILT YET ({issue})"),
        }
    }
}

/// The registered names as clap choices, each with its description.
fn choices(registry: &Registry) -> PossibleValuesParser {
    PossibleValuesParser::new(
        registry.iter().map(|r| PossibleValue::new(r.name()).help(r.description())),
    )
}

/// The command line with the registry's names as the choices of `--estimator` and
/// `--estimators`.
fn command(registry: &Registry) -> clap::Command {
    let with_choices = |a: Arg| a.value_parser(choices(registry));
    Cli::command()
        .mut_subcommand("run", |c| c.mut_arg("estimator", with_choices))
        .mut_subcommand("experiment", |c| c.mut_arg("estimators", with_choices))
        .mut_subcommand("matrix", |c| c.mut_arg("estimators", with_choices))
}

/// Parses `args` (the first is the program's name) and runs the task, with the estimators
/// of `registry` (the built-ins, and whatever the caller registered).
///
/// # Errors
/// The task's error; a parse error or `--help` exits the process as clap does.
pub fn run_cli<I, T>(registry: Registry, args: I) -> Result<()>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let matches = command(&registry).get_matches_from(args);
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    match cli.task {
        None => {
            list_tasks();
            Ok(())
        }
        Some(Task::Demo) => demo::run(&registry),
        Some(Task::Run(args)) => {
            // Ctrl-C stops a run cleanly, with every output written (docs/faults.md).
            run::install_interrupt_handler()?;
            run::run(&args, &registry)
        }
        Some(Task::Estimators(args)) => estimators::run(&args, &registry),
        Some(Task::Reproduce(args)) => reproduce::run(&args),
        Some(Task::Sim(args)) => sim::run(&args),
        Some(Task::Rbsim(args)) => rbsim::sim(&args),
        Some(Task::Eval(args)) => eval::run(&args),
        Some(Task::Experiment(args)) => experiments::run(&args, &registry),
        Some(Task::Compare(args)) => compare::run(&args),
        Some(Task::Matrix(args)) => matrix::run(&args, &registry),
        Some(Task::Soak(args)) => soak::run(&args, &registry),
        Some(Task::Fuzz(args)) => fuzz::run(&args),
        Some(Task::Convert(args)) => convert::run(&args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimator_choices_come_from_the_registry() {
        let registry = Registry::builtin();
        let e = command(&registry)
            .try_get_matches_from(["xtask", "run", "--sim", "loop", "--estimator", "ukf"])
            .expect_err("not registered");
        let text = e.to_string();
        for name in registry.names() {
            assert!(text.contains(name), "{text}");
        }
        assert!(
            command(&registry)
                .try_get_matches_from([
                    "xtask",
                    "experiment",
                    "--estimators",
                    "ekf,odometry",
                    "loops"
                ])
                .is_ok()
        );
        let help = command(&registry)
            .find_subcommand_mut("run")
            .map(|c| c.render_long_help().to_string())
            .expect("run");
        assert!(help.contains("ekf-shape") && help.contains("shape constraints"), "{help}");
    }

    #[test]
    fn the_task_list_names_every_task() {
        let cmd = Cli::command();
        let names: Vec<&str> = cmd.get_subcommands().map(|c| c.get_name()).collect();
        assert_eq!(names, TASKS.iter().map(|t| t.0).collect::<Vec<_>>());
    }
}
