//! # xtask
//!
//! The task runner of the segslam workspace (`cargo xtask <task>`, always in release mode,
//! see `.cargo/config.toml`). A thin command-line layer over the library crates: flags,
//! progress bars and files; no algorithm lives here.
//!
//! `cargo xtask` with no arguments lists the tasks and says which are built.

mod demo;
mod eval;
mod experiments;
mod mapplot;
mod plot;
mod rbrun;
mod report;
mod reproduce;
mod run;
mod sim;

use anyhow::Result;
use clap::{Parser, Subcommand};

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
    /// Run SLAM on a dataset, a log file or a simulated world.
    Run(Box<run::RunArgs>),
    /// Reproduce the paper's Section 2 figures (inconsistency study).
    Reproduce(reproduce::ReproduceArgs),
    /// Simulate a built-in world and write a CARMEN log with ground truth.
    Sim(sim::SimArgs),
    /// Simulate a range-bearing point-landmark run and write it as an rb-log.
    Rbsim(rbrun::RbSimArgs),
    /// Evaluate a trajectory against a relations file (Kümmerle et al. 2009).
    Eval(eval::EvalArgs),
    /// The end-to-end experiments of `docs/results.md` (loops closed, ATE, ANEES, relations).
    Experiment(experiments::ExperimentArgs),
}

impl Task {
    /// Every task with whether it is built yet and, if not, the issue that builds it.
    const ALL: &'static [(&'static str, Option<&'static str>)] = &[
        ("demo", None),
        ("run", None),
        ("reproduce", None),
        ("sim", None),
        ("rbsim", None),
        ("eval", None),
        ("experiment", None),
    ];
}

fn list_tasks() {
    println!("cargo xtask <task>: the tasks of the segslam workspace\n");
    for (name, pending) in Task::ALL {
        match pending {
            None => println!("  {name:<10} built"),
            Some(issue) => println!("  {name:<10} NOT BUILT YET ({issue})"),
        }
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.task {
        None => {
            list_tasks();
            Ok(())
        }
        Some(Task::Demo) => demo::run(),
        Some(Task::Run(args)) => run::run(&args),
        Some(Task::Reproduce(args)) => reproduce::run(&args),
        Some(Task::Sim(args)) => sim::run(&args),
        Some(Task::Rbsim(args)) => rbrun::sim(&args),
        Some(Task::Eval(args)) => eval::run(&args),
        Some(Task::Experiment(args)) => experiments::run(&args),
    }
}
