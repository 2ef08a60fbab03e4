//! `cargo xtask soak --runs N --seed S [--jobs J] [--out DIR] [--max-steps M]`: many short
//! runs on random worlds with random settings, every registered estimator with NN and JCBB,
//! each of which must end clean (no panic, a finite trajectory, a symmetric positive
//! semi-definite covariance) or with a clear error, counted by kind (`docs/soak.md`).
//!
//! Run `i` ([`case::Case::new`]) draws from the `ChaCha8` stream `i` of `S`: its seed (the
//! random world of [`segslam_sim::random`] and the simulation), its length (30 to `M`
//! scans), the odometry noise (0.5 to 3 times the calibrated model's standard deviations,
//! simulated and modelled alike) and the laser preset (180, 361 or 720 beams); the
//! estimator cycles through the registry's names and the association alternates between
//! JCBB and NN every cycle. Each run goes through the pipeline in memory, under
//! `catch_unwind` with a quiet panic hook, on a rayon pool of `J` threads; the results do
//! not depend on `J`.
//!
//! A run that does not end clean is shrunk ([`shrink`]: the fewest scans, then simpler
//! settings) and written to `DIR/failures/<seed>/` (`world.json`, `config.toml`, the
//! `cargo xtask run` command that reproduces it, `failure.json`), up to `--shrink` runs per
//! outcome class and kind. `DIR/soak.json` holds the counts by outcome, by kind, by
//! estimator and by association, every run that did not end clean, the seed and the wall
//! time; a table is printed. The task fails when a run broke the contract (a panic, a
//! non-finite trajectory, a bad covariance, an error that is not a stop).

mod case;
mod shrink;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use segslam_pipeline::Registry;
use serde::Serialize;

use self::case::{Case, Outcome, execute};
use self::shrink::Shrunk;
use crate::report::{Provenance, provenance, workspace_target, write_json};

/// Arguments of `cargo xtask soak`.
#[derive(Debug, Clone, Args)]
pub(crate) struct SoakArgs {
    /// Number of runs.
    #[arg(long, default_value_t = 1000)]
    pub(crate) runs: usize,
    /// The soak's seed: the same seed gives the same runs and the same `soak.json` (timings
    /// aside).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Runs at once (default: the machine's cores).
    #[arg(long)]
    pub(crate) jobs: Option<usize>,
    /// Output folder (default `target/segslam/soak`).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Most scans of one run (each run draws its length from 30, or M if smaller, to M).
    #[arg(long, value_name = "M", default_value_t = 150)]
    pub(crate) max_steps: usize,
    /// Runs shrunk and written out per outcome class and kind (the rest are listed in
    /// `soak.json` with their settings).
    #[arg(long, value_name = "K", default_value_t = 10)]
    pub(crate) shrink: usize,
}

/// Counts by outcome class (every class present, zeros included).
type Counts = BTreeMap<String, usize>;

fn zero_counts() -> Counts {
    Outcome::CLASSES.iter().map(|c| ((*c).to_owned(), 0)).collect()
}

/// A run that did not end clean.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct NotClean {
    /// The run.
    pub(crate) case: Case,
    /// How it ended.
    pub(crate) outcome: Outcome,
    /// Its reproduction, if it was shrunk.
    pub(crate) shrunk: Option<Shrunk>,
    /// Its folder under the output folder (`failures/<seed>`), if written.
    pub(crate) dir: Option<String>,
}

/// Times of the soak: everything in `soak.json` that changes between two runs of the same
/// seed.
#[derive(Debug, Clone, Default, Serialize)]
pub(crate) struct Timing {
    /// Wall time of the runs (s).
    pub(crate) runs_s: f64,
    /// Wall time of the shrinking and writing (s).
    pub(crate) shrink_s: f64,
    /// Wall time of the whole soak (s).
    pub(crate) wall_s: f64,
    /// Threads.
    pub(crate) jobs: usize,
    /// Time summed over each estimator's runs (s, thread time).
    pub(crate) per_estimator_s: BTreeMap<String, f64>,
}

/// What `soak.json` holds.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct SoakReport {
    /// The soak's seed.
    pub(crate) seed: u64,
    /// Runs.
    pub(crate) runs: usize,
    /// Most scans per run.
    pub(crate) max_steps: usize,
    /// Scans asked for over all runs.
    pub(crate) scans: usize,
    /// The estimators soaked, in registry order.
    pub(crate) estimators: Vec<String>,
    /// Runs by outcome class.
    pub(crate) outcomes: Counts,
    /// Runs by outcome class and kind (clean runs aside).
    pub(crate) kinds: BTreeMap<String, BTreeMap<String, usize>>,
    /// Runs by estimator and outcome class.
    pub(crate) by_estimator: BTreeMap<String, Counts>,
    /// Runs by association and outcome class.
    pub(crate) by_association: BTreeMap<String, Counts>,
    /// Runs by world layout and outcome class.
    pub(crate) by_layout: BTreeMap<String, Counts>,
    /// Runs by laser preset and outcome class.
    pub(crate) by_beams: BTreeMap<String, Counts>,
    /// Runs that broke the contract (see [`Outcome::is_failure`]).
    pub(crate) failures: usize,
    /// Every run that did not end clean, in run order.
    pub(crate) not_clean: Vec<NotClean>,
    /// Times.
    pub(crate) timing: Timing,
    /// Where and when.
    pub(crate) provenance: Option<Provenance>,
}

/// Runs the soak, writes `soak.json` and the shrunk reproductions, prints the table, and
/// returns the report.
///
/// # Errors
/// Bad arguments (no runs, no steps, no jobs, an empty registry), a thread pool that does
/// not start, files that cannot be written.
pub(crate) fn soak(args: &SoakArgs, registry: &Registry) -> Result<SoakReport> {
    if args.runs == 0 {
        bail!("--runs 0: a soak needs at least one run");
    }
    if args.max_steps == 0 {
        bail!("--max-steps 0: a run needs at least one scan");
    }
    if args.jobs == Some(0) {
        bail!("--jobs 0: at least one job");
    }
    let names = registry.names();
    if names.is_empty() {
        bail!("the registry has no estimator to soak");
    }
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get));
    let out = args.out.clone().unwrap_or_else(|| workspace_target("soak"));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the thread pool")?;
    let cases: Vec<Case> =
        (0..args.runs).map(|i| Case::new(args.seed, i, &names, args.max_steps)).collect();
    eprintln!(
        "soak: {} runs (seed {}, at most {} scans each, {} estimators x NN/JCBB), {jobs} jobs, \
         into {}",
        args.runs,
        args.seed,
        args.max_steps,
        names.len(),
        out.display()
    );
    let start = Instant::now();
    let bar = ProgressBar::new(args.runs as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} ({eta} left) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let results: Vec<(Outcome, f64)> = pool.install(|| {
        cases
            .par_iter()
            .map(|c| {
                let t = Instant::now();
                let o = execute(c, registry, c.steps);
                bar.inc(1);
                (o, t.elapsed().as_secs_f64())
            })
            .collect()
    });
    bar.finish_and_clear();
    let runs_s = start.elapsed().as_secs_f64();
    // Shrink the first `--shrink` runs of each class and kind, in run order.
    let mut taken: BTreeMap<(String, String), usize> = BTreeMap::new();
    let mut chosen = Vec::new();
    for (c, (o, _)) in cases.iter().zip(&results) {
        if matches!(o, Outcome::Clean) {
            continue;
        }
        let n = taken.entry((o.class().to_owned(), o.kind().to_owned())).or_insert(0);
        if *n < args.shrink {
            *n += 1;
            chosen.push(c.index);
        }
    }
    let shrink_start = Instant::now();
    let shrunk: Vec<(usize, Shrunk)> = pool.install(|| {
        chosen
            .par_iter()
            .map(|&i| (i, shrink::shrink(&cases[i], &results[i].0, registry)))
            .collect()
    });
    let mut shrunk: BTreeMap<usize, Shrunk> = shrunk.into_iter().collect();
    let mut not_clean = Vec::new();
    for (c, (o, _)) in cases.iter().zip(&results) {
        if matches!(o, Outcome::Clean) {
            continue;
        }
        let s = shrunk.remove(&c.index);
        let dir = match &s {
            Some(s) => {
                let rel = format!("failures/{}", c.seed);
                shrink::write(&out.join(&rel), c, o, s, registry)?;
                Some(rel)
            }
            None => None,
        };
        not_clean.push(NotClean { case: c.clone(), outcome: o.clone(), shrunk: s, dir });
    }
    let shrink_s = shrink_start.elapsed().as_secs_f64();
    let mut report = tally(args, &names, &cases, &results);
    report.not_clean = not_clean;
    report.timing.jobs = jobs;
    report.timing.runs_s = runs_s;
    report.timing.shrink_s = shrink_s;
    report.timing.wall_s = start.elapsed().as_secs_f64();
    report.provenance = Some(provenance("cargo xtask soak"));
    write_json(&out.join("soak.json"), &report)?;
    print_table(&report, &out);
    Ok(report)
}

/// The counts of a soak's results.
fn tally(
    args: &SoakArgs,
    names: &[&str],
    cases: &[Case],
    results: &[(Outcome, f64)],
) -> SoakReport {
    let mut report = SoakReport {
        seed: args.seed,
        runs: args.runs,
        max_steps: args.max_steps,
        scans: cases.iter().map(|c| c.steps).sum(),
        estimators: names.iter().map(|n| (*n).to_owned()).collect(),
        outcomes: zero_counts(),
        kinds: BTreeMap::new(),
        by_estimator: names.iter().map(|n| ((*n).to_owned(), zero_counts())).collect(),
        by_association: BTreeMap::new(),
        by_layout: BTreeMap::new(),
        by_beams: BTreeMap::new(),
        failures: 0,
        not_clean: Vec::new(),
        timing: Timing::default(),
        provenance: None,
    };
    for (c, (o, seconds)) in cases.iter().zip(results) {
        let class = o.class().to_owned();
        let count = |m: &mut BTreeMap<String, Counts>, key: String| {
            *m.entry(key).or_insert_with(zero_counts).entry(class.clone()).or_insert(0) += 1;
        };
        *report.outcomes.entry(class.clone()).or_insert(0) += 1;
        count(&mut report.by_estimator, c.estimator.clone());
        count(&mut report.by_association, c.assoc.clone());
        count(&mut report.by_layout, c.layout.clone());
        count(&mut report.by_beams, c.beams.to_string());
        if !matches!(o, Outcome::Clean) {
            *report
                .kinds
                .entry(class.clone())
                .or_default()
                .entry(o.kind().to_owned())
                .or_insert(0) += 1;
        }
        report.failures += usize::from(o.is_failure());
        *report.timing.per_estimator_s.entry(c.estimator.clone()).or_insert(0.0) += seconds;
    }
    report
}

fn print_table(report: &SoakReport, out: &Path) {
    let t = &report.timing;
    println!(
        "soak: {} runs (seed {}, {} scans in all) in {:.1} s wall ({:.1} s runs, {:.1} s \
         shrinking; {} jobs)",
        report.runs, report.seed, report.scans, t.wall_s, t.runs_s, t.shrink_s, t.jobs
    );
    println!("\n| outcome | kind | runs |\n|---|---|---:|");
    for class in Outcome::CLASSES {
        println!("| {class} | | {} |", report.outcomes.get(class).copied().unwrap_or(0));
        for (kind, n) in report.kinds.get(class).into_iter().flatten() {
            println!("| | {kind} | {n} |");
        }
    }
    let header = Outcome::CLASSES.join(" | ");
    println!("\n| estimator | {header} | s |\n|---|{}---:|", "---:|".repeat(6));
    for (name, counts) in &report.by_estimator {
        let cells: Vec<String> = Outcome::CLASSES
            .iter()
            .map(|c| counts.get(*c).copied().unwrap_or(0).to_string())
            .collect();
        let seconds = t.per_estimator_s.get(name).copied().unwrap_or(0.0);
        println!("| {name} | {} | {seconds:.1} |", cells.join(" | "));
    }
    for (what, table) in [("association", &report.by_association), ("beams", &report.by_beams)] {
        println!("\n| {what} | {header} |\n|---|{}", "---:|".repeat(6));
        for (key, counts) in table {
            let cells: Vec<String> = Outcome::CLASSES
                .iter()
                .map(|c| counts.get(*c).copied().unwrap_or(0).to_string())
                .collect();
            println!("| {key} | {} |", cells.join(" | "));
        }
    }
    let written = report.not_clean.iter().filter(|n| n.dir.is_some()).count();
    println!(
        "\n{} failures (panic, non-finite, bad covariance, error); {} runs not clean, {written} \
         shrunk into {}; {}",
        report.failures,
        report.not_clean.len(),
        out.join("failures").display(),
        out.join("soak.json").display()
    );
}

/// `cargo xtask soak`: fails when a run broke the contract.
pub(crate) fn run(args: &SoakArgs, registry: &Registry) -> Result<()> {
    let report = soak(args, registry)?;
    if report.failures > 0 {
        bail!(
            "{} of {} runs broke the contract (see the table; reproductions under {})",
            report.failures,
            report.runs,
            args.out.clone().unwrap_or_else(|| workspace_target("soak")).join("failures").display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
