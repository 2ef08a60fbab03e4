//! `cargo xtask matrix`: the benchmark matrix, every estimator on every source with every
//! seed, one JSON file per cell, and the report over them (the paper's Table 1 for every
//! source, consistency, accuracy, loops closed, Fig. 17, cost growth).
//!
//! ```text
//! cargo xtask matrix [--estimators A,B] [--worlds loop,floor-4,FILE.json]
//!     [--datasets belgioioso,intel] [--seeds 10] [--assoc known|nn|jcbb]
//!     [--config FILE.toml] [--jobs 2] [--resume] [--shard K/N] [--quick] [--out DIR]
//! cargo xtask matrix report DIR
//! ```
//!
//! A **cell** is an estimator on a source with a seed: a simulated world (built-in,
//! generated `floor-<n>`, or a world file) with seeds `1..=S` of the simulation,
//! Belgioioso with seeds `0..S` of its synthetic odometry, or a real log (one cell, no seed).
//! Each cell writes `cells/<source>/<estimator>/seed-<s>.json` (real logs: `.../log.json`):
//! every number of the run summary, the loop closures, the NEES per step, the step-time
//! profile, and the hash of the configuration, the source and the seed. The run's own files
//! (trajectory, steps, map) go under `runs/`.
//!
//! - Defaults: every registered estimator (new registrations appear without editing this
//!   file), the five built-in worlds, 10 seeds, and when `$SEGSLAM_DATA` is set, Belgioioso
//!   and the five real logs with relations.
//! - `--jobs N` (default: the machine's cores) runs cells in parallel on a rayon pool; a
//!   cell's numbers do not depend on the job count (only its timings do).
//! - `--resume` skips a cell whose JSON exists with the same configuration hash and no error.
//! - `--shard K/N` runs the cells whose index in the sorted cell list is `K-1` modulo `N`:
//!   shards run on different machines into copies of one folder, the `cells/` trees are
//!   copied together, and `cargo xtask matrix report DIR` writes the report over all of them
//!   (see `docs/experiments.md`, "The benchmark matrix").
//! - `--quick`: 2 seeds and the first 1500 scans of each real log.
//!
//! The report (`report.md`, `report.json`, `figures/*.png|svg`) is written after every run
//! but a shard's over every cell in the folder, and by `matrix report`.

mod cell;
mod plots;
mod report;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use segslam_io::datasets::data_root;
use segslam_pipeline::Registry;
use segslam_sim::worlds;

pub(crate) use cell::{Cell, CellKey, CellOptions, CellResult, SourceSpec};

use crate::report::{workspace_target, write_json};

/// The real logs of the default matrix (those with relations, `docs/datasets.md`).
pub(crate) const REAL_LOGS: [&str; 5] = ["intel", "mit-csail", "aces", "fr079", "fr-clinic"];

/// Scans of each real log in a `--quick` matrix.
const QUICK_SCANS: usize = 1500;

/// Seeds of a `--quick` matrix.
const QUICK_SEEDS: u64 = 2;

/// Seeds of the default matrix.
const DEFAULT_SEEDS: u64 = 10;

/// Arguments of `cargo xtask matrix`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub(crate) struct MatrixArgs {
    /// `report DIR`: write the report over the cells of a folder.
    #[command(subcommand)]
    sub: Option<Sub>,
    /// Estimators (registered names; default: every registered one).
    #[arg(long, value_delimiter = ',')]
    pub(crate) estimators: Option<Vec<String>>,
    /// Simulated worlds: built-in names, `floor-<n>`, or world files (`.json`; default: the
    /// five built-in worlds).
    #[arg(long, value_delimiter = ',')]
    worlds: Option<Vec<String>>,
    /// Datasets under `$SEGSLAM_DATA`: `belgioioso` (seeded) and real logs (default:
    /// belgioioso and the five real logs when `$SEGSLAM_DATA` is set, none otherwise;
    /// `--datasets none` for none).
    #[arg(long, value_delimiter = ',')]
    datasets: Option<Vec<String>>,
    /// Seeds per seeded source (simulations 1..=N, Belgioioso 0..N; default 10, `--quick` 2).
    #[arg(long)]
    seeds: Option<u64>,
    /// The association for every cell (`known` leaves out the sources without labels).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(segslam_association::AssociatorConfig::NAMES))]
    assoc: Option<String>,
    /// A run configuration (TOML) for every cell instead of the presets.
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Cells run at once (default: the machine's cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Skip the cells already done with the same configuration.
    #[arg(long)]
    resume: bool,
    /// Run one slice of the cells: `K/N` (1 ≤ K ≤ N).
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    shard: Option<(usize, usize)>,
    /// Process only the first N scans of every source.
    #[arg(long, value_name = "N")]
    max_scans: Option<usize>,
    /// Few seeds and short logs (a check that everything runs, in about two minutes).
    #[arg(long)]
    quick: bool,
    /// Output folder (default `target/segslam/matrix`, `--quick`: `target/segslam/matrix-quick`).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// The sub-tasks.
#[derive(Debug, Subcommand)]
enum Sub {
    /// Write `report.md`, `report.json` and the figures over every cell under DIR (merging
    /// shards).
    Report {
        /// A matrix folder (with `cells/`).
        dir: PathBuf,
    },
}

fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let (k, n) = text.split_once('/').ok_or_else(|| format!("`{text}`: expected K/N, e.g. 1/4"))?;
    let k: usize = k.trim().parse().map_err(|_| format!("`{text}`: K is not a whole number"))?;
    let n: usize = n.trim().parse().map_err(|_| format!("`{text}`: N is not a whole number"))?;
    if n == 0 || k == 0 || k > n {
        return Err(format!("`{text}`: needs 1 ≤ K ≤ N"));
    }
    Ok((k, n))
}

/// A world argument as a source: a file when it ends in `.json`, else a built-in or
/// generated world's name.
fn world_source(arg: &str) -> Result<SourceSpec> {
    if arg.ends_with(".json") {
        // Checked now, so that a malformed file stops the matrix before it starts.
        let path = PathBuf::from(arg);
        let check = segslam_sim::RouteCheck::along(segslam_sim::LogConfig::standard(1).trajectory);
        crate::run::load_world_file(&path, &check).with_context(|| format!("--worlds {arg}"))?;
        return Ok(SourceSpec::WorldFile { path });
    }
    worlds::by_name(arg).with_context(|| format!("--worlds {arg}"))?;
    Ok(SourceSpec::World { name: arg.to_string() })
}

impl MatrixArgs {
    fn seeds(&self) -> u64 {
        self.seeds.unwrap_or(if self.quick { QUICK_SEEDS } else { DEFAULT_SEEDS })
    }

    fn out(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| workspace_target(if self.quick { "matrix-quick" } else { "matrix" }))
    }

    /// The sources, with notes on what was left out and why.
    fn sources(&self) -> Result<(Vec<SourceSpec>, Vec<String>)> {
        let mut notes = Vec::new();
        let mut sources = Vec::new();
        match &self.worlds {
            Some(w) => {
                for arg in w.iter().filter(|a| a.as_str() != "none") {
                    sources.push(world_source(arg)?);
                }
            }
            None => {
                sources
                    .extend(worlds::NAMES.iter().map(|n| SourceSpec::World { name: (*n).into() }));
            }
        }
        let datasets: Vec<String> = match &self.datasets {
            Some(d) => d.iter().filter(|a| a.as_str() != "none").cloned().collect(),
            None if data_root().is_some() => {
                std::iter::once("belgioioso").chain(REAL_LOGS).map(String::from).collect()
            }
            None => {
                notes.push(
                    "SEGSLAM_DATA is unset: Belgioioso and the real logs are left out".into(),
                );
                Vec::new()
            }
        };
        if !datasets.is_empty() && data_root().is_none() {
            bail!("--datasets {}: SEGSLAM_DATA is unset", datasets.join(","));
        }
        for d in datasets {
            if self.assoc.as_deref() == Some("known") {
                notes.push(format!("{d}: no true labels for --assoc known (left out)"));
                continue;
            }
            sources.push(if d == "belgioioso" {
                SourceSpec::Belgioioso
            } else {
                SourceSpec::Dataset { name: d }
            });
        }
        if sources.is_empty() {
            bail!("no source: give --worlds or --datasets");
        }
        Ok((sources, notes))
    }

    /// Every cell of the matrix, sorted by key.
    fn cells(&self, registry: &Registry) -> Result<(Vec<Cell>, Vec<String>)> {
        let estimators: Vec<String> = match &self.estimators {
            Some(e) => e.clone(),
            None => registry.names().iter().map(|n| (*n).to_string()).collect(),
        };
        for e in &estimators {
            registry.get(e)?;
        }
        let (sources, notes) = self.sources()?;
        let seeds = self.seeds();
        let mut cells = Vec::new();
        for spec in &sources {
            let seed_list: Vec<Option<u64>> = match spec {
                SourceSpec::Belgioioso => (0..seeds).map(Some).collect(),
                s if s.seeded() => (1..=seeds).map(Some).collect(),
                _ => vec![None],
            };
            for e in &estimators {
                for &seed in &seed_list {
                    let key = CellKey { source: spec.name(), estimator: e.clone(), seed };
                    cells.push(Cell { key, spec: spec.clone() });
                }
            }
        }
        cells.sort_by(|a, b| a.key.cmp(&b.key));
        if cells.windows(2).any(|w| w[0].key == w[1].key) {
            bail!("two sources have the same name (world files with the same stem?)");
        }
        Ok((cells, notes))
    }

    fn options(&self) -> CellOptions {
        CellOptions {
            config: self.config.clone(),
            assoc: self.assoc.clone(),
            max_scans: self.max_scans,
            max_scans_real: self.quick.then_some(QUICK_SCANS),
        }
    }

    /// The command line that reproduces this matrix.
    fn command(&self) -> String {
        std::iter::once("cargo xtask matrix".to_string())
            .chain(std::env::args().skip(2))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// The cell's JSON file under a matrix folder.
pub(crate) fn cell_file(dir: &Path, key: &CellKey) -> PathBuf {
    dir.join("cells").join(key.rel_path()).with_extension("json")
}

/// Whether a cell is done: its JSON reads, with `hash` and no error.
fn done(dir: &Path, key: &CellKey, hash: &str) -> bool {
    std::fs::read_to_string(cell_file(dir, key))
        .ok()
        .and_then(|t| serde_json::from_str::<CellResult>(&t).ok())
        .is_some_and(|c| c.config_hash == hash && c.error.is_none() && c.key == *key)
}

/// Runs `cargo xtask matrix`.
pub(crate) fn run(args: &MatrixArgs, registry: &Registry) -> Result<()> {
    if let Some(Sub::Report { dir }) = &args.sub {
        return report::write_report(
            dir,
            registry,
            &format!("cargo xtask matrix report {}", dir.display()),
        );
    }
    let start = Instant::now();
    let out = args.out();
    let (cells, notes) = args.cells(registry)?;
    for n in &notes {
        eprintln!("note: {n}");
    }
    let total = cells.len();
    let mine: Vec<&Cell> = match args.shard {
        Some((k, n)) => {
            cells.iter().enumerate().filter(|(i, _)| i % n == k - 1).map(|p| p.1).collect()
        }
        None => cells.iter().collect(),
    };
    let options = args.options();
    let mut todo = Vec::new();
    let mut skipped = 0;
    for cell in mine {
        if args.resume {
            let (_, hash) = cell.configuration(&options, registry)?;
            if done(&out, &cell.key, &hash) {
                skipped += 1;
                continue;
            }
        }
        todo.push(cell);
    }
    // A queue that hands out the longest cells first (the real logs, then Belgioioso, then
    // the simulations), so that the pool ends evenly: a long cell left for the end would run
    // alone.
    todo.sort_by_key(|c| match c.spec {
        SourceSpec::Dataset { .. } => 0,
        SourceSpec::Belgioioso => 1,
        _ => 2,
    });
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get))
        .max(1);
    eprintln!(
        "matrix: {total} cells{}, {} to run, {skipped} done already, {jobs} jobs, into {}",
        args.shard.map_or(String::new(), |(k, n)| format!(" (shard {k}/{n})")),
        todo.len(),
        out.display()
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the thread pool")?;
    let finished = AtomicUsize::new(0);
    let runs = out.join("runs");
    let next = AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    let one = |cell: &Cell| -> Result<Option<String>> {
        let t = Instant::now();
        let result = cell.run(&options, registry, &runs);
        write_json(&cell_file(&out, &cell.key), &result)?;
        let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
        let what = match (&result.error, &result.summary) {
            (Some(e), _) => format!("FAILED: {e}"),
            (None, Some(s)) => format!(
                "{} features, ATE {}, relations {}",
                s.features,
                s.ate_rmse.map_or("–".into(), |a| format!("{a:.3} m")),
                s.relations.as_ref().map_or("–".into(), |r| format!("{:.3} m", r.trans_mean))
            ),
            (None, None) => "no summary".into(),
        };
        eprintln!(
            "[{k}/{}] {} {} {}: {:.1} s, {what}",
            todo.len(),
            cell.key.source,
            cell.key.estimator,
            cell.key.seed.map_or("log".into(), |s| format!("seed {s}")),
            t.elapsed().as_secs_f64()
        );
        Ok(result.error.map(|e| format!("{}: {e}", cell.key.rel_path().display())))
    };
    pool.scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|_| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(cell) = todo.get(i) else { break };
                    let r = one(cell);
                    if let Ok(mut v) = results.lock() {
                        v.push((i, r));
                    }
                }
            });
        }
    });
    let mut results = results.into_inner().map_err(|_| anyhow::anyhow!("a cell panicked"))?;
    results.sort_by_key(|r| r.0);
    let results = results.into_iter().map(|r| r.1);
    let mut failed = Vec::new();
    for r in results {
        if let Some(e) = r? {
            failed.push(e);
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let run_note = report::RunNote {
        command: args.command(),
        cells: total,
        ran: todo.len(),
        skipped,
        jobs,
        shard: args.shard,
        wall_s: wall,
        notes,
    };
    write_json(&out.join("runs").join(run_file(args.shard, &cells)), &run_note)?;
    // A shard's folder may be shared with the other shards still running: the report is
    // written once they are all done, by `matrix report`.
    match args.shard {
        None => report::write_report(&out, registry, &args.command())?,
        Some((k, n)) => eprintln!(
            "matrix: shard {k}/{n} done; when every shard is, `cargo xtask matrix report {}`",
            out.display()
        ),
    }
    eprintln!("matrix: {} cells in {wall:.0} s wall ({jobs} jobs)", todo.len());
    if !failed.is_empty() {
        for f in &failed {
            eprintln!("  failed: {f}");
        }
        bail!("{} of {} cells failed (see the report)", failed.len(), todo.len());
    }
    Ok(())
}

/// The file recording one invocation's wall time: one per shard, and otherwise one per set of
/// cells (named by the hash of their paths), so that invocations adding other cells to a
/// folder (a floor after the default matrix) each keep their note for the report, and one
/// re-running the same cells (`--resume`, another configuration) replaces its own, as it
/// replaces their cells' files.
fn run_file(shard: Option<(usize, usize)>, cells: &[Cell]) -> String {
    match shard {
        Some((k, n)) => format!("matrix-run-shard-{k}-of-{n}.json"),
        None => {
            let paths: Vec<String> =
                cells.iter().map(|c| c.key.rel_path().display().to_string()).collect();
            let parts: Vec<&[u8]> = paths.iter().map(|p| p.as_bytes()).collect();
            format!("matrix-run-{}.json", cell::fnv1a(&parts))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_bad_ones_say_why() {
        assert_eq!(parse_shard("1/2"), Ok((1, 2)));
        assert_eq!(parse_shard("3/3"), Ok((3, 3)));
        for bad in ["0/2", "3/2", "1/0", "a/2", "12"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    fn args(extra: &[&str]) -> MatrixArgs {
        use clap::{FromArgMatches, Parser};
        #[derive(Debug, Parser)]
        struct Wrap {
            #[command(flatten)]
            m: MatrixArgs,
        }
        let mut argv = vec!["matrix"];
        argv.extend_from_slice(extra);
        let m = <Wrap as clap::CommandFactory>::command().get_matches_from(argv);
        Wrap::from_arg_matches(&m).expect("parses").m
    }

    #[test]
    fn the_default_cells_are_every_estimator_on_every_world_and_seed() {
        let registry = Registry::builtin();
        let a = args(&["--datasets", "none"]);
        let (cells, _) = a.cells(&registry).expect("cells");
        assert_eq!(cells.len(), registry.names().len() * worlds::NAMES.len() * 10);
        let mut keys: Vec<&CellKey> = cells.iter().map(|c| &c.key).collect();
        keys.dedup();
        assert_eq!(keys.len(), cells.len(), "no cell twice");
        // The shards partition the cells.
        let n = 3;
        let mut covered = 0;
        for k in 1..=n {
            covered += cells.iter().enumerate().filter(|(i, _)| i % n == k - 1).count();
        }
        assert_eq!(covered, cells.len());
        let quick = args(&["--quick", "--datasets", "none", "--estimators", "ekf,odometry"]);
        assert_eq!(quick.cells(&registry).expect("cells").0.len(), 2 * 5 * 2);
        assert!(args(&["--worlds", "atlantis", "--datasets", "none"]).cells(&registry).is_err());
        assert!(args(&["--estimators", "ukf", "--datasets", "none"]).cells(&registry).is_err());
    }

    /// A world file is checked before any cell runs: a malformed one stops the matrix with
    /// the file and the reason; a good one is a source named after its file.
    #[test]
    fn world_files_are_checked_before_the_matrix_starts() {
        let registry = Registry::builtin();
        let dir =
            std::env::temp_dir().join(format!("segslam-matrix-worlds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("mkdir");
        let bad = dir.join("bad.json");
        std::fs::write(
            &bad,
            r#"{"name":"x","walls":[[[0,0],[4,0]]],"route":[[1,1],[3,1]],"colour":2}"#,
        )
        .expect("write");
        let bad_s = bad.display().to_string();
        let e = args(&["--worlds", &bad_s, "--datasets", "none"])
            .cells(&registry)
            .expect_err("an unknown field");
        let text = format!("{e:#}");
        assert!(text.contains("bad.json") && text.contains("unknown field `colour`"), "{text}");
        let missing = dir.join("missing.json").display().to_string();
        let e = args(&["--worlds", &missing, "--datasets", "none"]).cells(&registry);
        assert!(format!("{:#}", e.expect_err("no file")).contains("missing.json"));
        let lab = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world-files/l-lab.json");
        let lab_s = lab.display().to_string();
        let (cells, _) = args(&["--worlds", &lab_s, "--datasets", "none", "--estimators", "ekf"])
            .cells(&registry)
            .expect("the example file");
        assert_eq!(cells.len(), 10);
        assert!(cells.iter().all(|c| c.key.source == "file-l-lab"));
        std::fs::remove_dir_all(&dir).ok();
    }

    fn json(path: &Path) -> serde_json::Value {
        let text = std::fs::read_to_string(path).expect("written");
        serde_json::from_str(&text).expect("json")
    }

    /// Two invocations adding different cells to one folder each keep their note, and the
    /// report lists both.
    #[test]
    fn invocations_adding_cells_to_a_folder_are_all_in_the_report() {
        let registry = Registry::builtin();
        let out = std::env::temp_dir().join(format!("segslam-matrix-notes-{}", std::process::id()));
        let out_s = out.display().to_string();
        for world in ["loop", "office"] {
            let v = [
                "--estimators",
                "odometry",
                "--worlds",
                world,
                "--datasets",
                "none",
                "--seeds",
                "1",
                "--max-scans",
                "40",
                "--jobs",
                "1",
                "--out",
                &out_s,
            ];
            run(&args(&v), &registry).expect("the matrix runs");
        }
        let notes = report::read_run_notes(&out);
        assert_eq!(notes.len(), 2, "{notes:?}");
        let md = std::fs::read_to_string(out.join("report.md")).expect("report");
        // (The command line is the process's: the test harness's here.)
        assert_eq!(md.matches(": 1 cells run, 0 skipped as done").count(), 2, "{md}");
        assert_eq!(read_cells_count(&out), 2);
        std::fs::remove_dir_all(&out).ok();
    }

    /// The same cells with one job and two, run in two shards and merged, and resumed: the
    /// same numbers (timings aside), and the same report.
    #[test]
    fn job_counts_shards_and_resume_give_the_same_cells_and_report() {
        let registry = Registry::builtin();
        let base = std::env::temp_dir().join(format!("segslam-matrix-{}", std::process::id()));
        let common = [
            "--estimators",
            "ekf,odometry",
            "--worlds",
            "loop",
            "--datasets",
            "none",
            "--seeds",
            "2",
            "--max-scans",
            "150",
        ];
        let with = |extra: &[&str], dir: &str| {
            let out = base.join(dir);
            let mut v: Vec<&str> = common.to_vec();
            v.extend_from_slice(extra);
            let out_s = out.display().to_string();
            v.extend_from_slice(&["--out", &out_s]);
            run(&args(&v), &registry).expect("the matrix runs");
            out
        };
        let one = with(&["--jobs", "1"], "one");
        let two = with(&["--jobs", "2"], "two");
        let shards = with(&["--jobs", "1", "--shard", "1/2"], "shards");
        let shard_cells = read_cells_count(&shards);
        assert_eq!(shard_cells, 2, "half of the four cells");
        with(&["--jobs", "1", "--shard", "2/2"], "shards");
        report::write_report(&shards, &registry, "merged").expect("report");
        let (cells, _) = args(&common).cells(&registry).expect("cells");
        assert_eq!(cells.len(), 4);
        for c in &cells {
            let a = json(&cell_file(&one, &c.key));
            for other in [&two, &shards] {
                let d = crate::compare::differences(&a, &json(&cell_file(other, &c.key)));
                assert!(d.is_empty(), "{}: {d:?}", c.key.rel_path().display());
            }
            assert!(a["summary"]["scans"].as_u64() == Some(150), "{a}");
        }
        let strip = |mut v: serde_json::Value| {
            v["command"] = serde_json::Value::Null;
            v
        };
        let r1 = strip(json(&one.join("report.json")));
        let rs = strip(json(&shards.join("report.json")));
        let d = crate::compare::differences(&r1, &rs);
        assert!(d.is_empty(), "{d:?}");
        assert!(r1["table1"].as_array().is_some_and(|t| t.len() == 2), "{r1}");
        // Resume: nothing to run; a removed cell is run again, with the same numbers.
        let before = json(&cell_file(&one, &cells[0].key));
        std::fs::remove_file(cell_file(&one, &cells[0].key)).expect("remove");
        with(&["--jobs", "1", "--resume"], "one");
        let notes = report::read_run_notes(&one);
        assert_eq!(notes.len(), 1, "the same cells keep one note: {notes:?}");
        assert_eq!(notes[0].ran, 1, "{notes:?}");
        assert_eq!(notes[0].skipped, 3, "{notes:?}");
        let after = json(&cell_file(&one, &cells[0].key));
        assert!(crate::compare::differences(&before, &after).is_empty());
        std::fs::remove_dir_all(&base).ok();
    }

    fn read_cells_count(dir: &Path) -> usize {
        report::read_cells(dir).expect("cells").len()
    }
}
