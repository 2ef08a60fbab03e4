//! `cargo xtask fuzz`: every cargo-fuzz target of `fuzz/` (libFuzzer, nightly), one after the
//! other, each for `--seconds`; per target the executions run and whether it crashed.
//!
//! ```text
//! cargo xtask fuzz --seconds 600                 # every target, 10 minutes each
//! cargo xtask fuzz --seconds 5 --targets tum,mcap
//! cargo xtask fuzz --seconds 1800 --runs 10000000 --jobs 2   # the campaign of docs/robustness.md
//! ```
//!
//! Each target runs on its working corpus `fuzz/corpus/<target>/` (grown by libFuzzer, not
//! committed) together with its committed seeds `fuzz/seeds/<target>/` and the inputs of
//! fixed bugs `fuzz/regressions/<target>/` (read, never written). A crash input is written by
//! libFuzzer under `fuzz/artifacts/<target>/`. The logs and a JSON summary go to
//! `target/segslam/fuzz/`. The properties each target checks are in `segslam-fuzz-checks`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use crate::report::{Provenance, provenance, workspace_target, write_json};

/// Arguments of `cargo xtask fuzz`.
#[derive(Debug, Args)]
pub(crate) struct FuzzArgs {
    /// Seconds per target (libFuzzer's `-max_total_time`).
    #[arg(long, default_value_t = 60)]
    pub(crate) seconds: u64,
    /// Stop a target after this many executions if that comes before `--seconds`
    /// (libFuzzer's `-runs`).
    #[arg(long)]
    pub(crate) runs: Option<u64>,
    /// How many targets run at once (each on one core).
    #[arg(long, default_value_t = 1)]
    pub(crate) jobs: usize,
    /// Only these targets (comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    pub(crate) targets: Vec<String>,
    /// The sanitizer the targets are built with (`cargo fuzz --sanitizer`).
    #[arg(long, value_enum, default_value_t = Sanitizer::Address)]
    pub(crate) sanitizer: Sanitizer,
}

/// `cargo fuzz --sanitizer` choices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Sanitizer {
    /// `AddressSanitizer` (cargo-fuzz's default); also makes libFuzzer's `-malloc_limit_mb`
    /// work, so that a single huge allocation is a crash.
    Address,
    /// No sanitizer: faster, but only the resident-memory limit catches huge allocations.
    None,
}

impl Sanitizer {
    fn name(self) -> &'static str {
        match self {
            Self::Address => "address",
            Self::None => "none",
        }
    }
}

/// Largest single allocation a target may make (MiB): an input of a few KiB that asks for
/// more is a bug (a length read from the input and not checked).
const MALLOC_LIMIT_MB: u32 = 256;

/// Longest a single input may take (s) before libFuzzer calls it a hang.
const INPUT_TIMEOUT_S: u32 = 10;

/// What one target's run gave.
#[derive(Debug, Clone, Serialize)]
struct TargetRun {
    target: String,
    seconds_asked: u64,
    /// `--runs`, if given.
    runs_asked: Option<u64>,
    seconds_taken: f64,
    /// `stat::number_of_executed_units` (or the `Done N runs` line).
    executions: Option<u64>,
    crashed: bool,
    /// The input libFuzzer wrote for the crash.
    artifact: Option<PathBuf>,
    /// libFuzzer's `==ERROR` / panic line, for a crash.
    reason: Option<String>,
    log: PathBuf,
}

#[derive(Debug, Serialize)]
struct Summary {
    provenance: Provenance,
    sanitizer: &'static str,
    build_seconds: f64,
    targets: Vec<TargetRun>,
}

/// The targets of `fuzz/Cargo.toml`, in its order.
fn targets_of(manifest: &Path) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(manifest)
        .with_context(|| format!("reading {}", manifest.display()))?;
    Ok(text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("name = \""))
        .filter_map(|l| l.strip_suffix('"'))
        .filter(|n| *n != "segslam-fuzz")
        .map(str::to_string)
        .collect())
}

/// `cargo +nightly fuzz ...`, with the environment of the stable `cargo xtask` removed.
fn cargo_fuzz(root: &Path) -> Command {
    let mut c = Command::new("cargo");
    c.current_dir(root)
        .args(["+nightly", "fuzz"])
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("CARGO")
        .env_remove("RUSTC")
        .env_remove("RUSTDOC")
        .env_remove("CARGO_TARGET_DIR");
    c
}

/// Fails with what to install unless `cargo +nightly fuzz` runs.
fn check_cargo_fuzz(root: &Path) -> Result<String> {
    let out = cargo_fuzz(root).arg("--version").output();
    match out {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout).trim().to_string()),
        Ok(o) => bail!(
            "`cargo +nightly fuzz` is unavailable: {}\ninstall it with `rustup toolchain install \
             nightly` and `cargo install cargo-fuzz --locked`",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => bail!("`cargo +nightly fuzz` is unavailable: cannot run cargo: {e}"),
    }
}

/// The number after `key` in libFuzzer's output (its last occurrence).
fn number_after(log: &str, key: &str) -> Option<u64> {
    log.lines().rev().find_map(|l| {
        let rest = &l[l.find(key)? + key.len()..];
        let digits: String = rest.trim_start().chars().take_while(char::is_ascii_digit).collect();
        digits.parse().ok()
    })
}

/// Executions, crash artifact and crash reason from a libFuzzer log.
fn parse_log(log: &str) -> (Option<u64>, Option<PathBuf>, Option<String>) {
    let executions =
        number_after(log, "stat::number_of_executed_units:").or_else(|| number_after(log, "Done "));
    let artifact = log.lines().find_map(|l| {
        let path = l.split("Test unit written to ").nth(1)?;
        Some(PathBuf::from(path.trim()))
    });
    let reason = log
        .lines()
        .find(|l| {
            l.contains("panicked at") || l.contains("==ERROR:") || l.contains("ERROR: libFuzzer")
        })
        .map(|l| l.trim().to_string());
    (executions, artifact, reason)
}

/// Runs the task.
///
/// # Errors
/// `cargo +nightly fuzz` unavailable, an unknown target, a build failure, or a target that
/// crashed (after every target has run).
pub(crate) fn run(args: &FuzzArgs) -> Result<()> {
    let manifest_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest_dir.parent().unwrap_or(manifest_dir).to_path_buf();
    let fuzz = root.join("fuzz");
    let version = check_cargo_fuzz(&root)?;
    let all = targets_of(&fuzz.join("Cargo.toml"))?;
    let chosen: Vec<String> = if args.targets.is_empty() {
        all.clone()
    } else {
        for t in &args.targets {
            if !all.contains(t) {
                bail!("unknown fuzz target `{t}` (the targets: {})", all.join(", "));
            }
        }
        args.targets.clone()
    };
    let out_dir = workspace_target("fuzz");
    std::fs::create_dir_all(&out_dir)?;
    let sanitizer = args.sanitizer.name();
    let runs = args.runs.map_or(String::new(), |n| format!(" or {n} executions"));
    println!(
        "{version}; sanitizer {sanitizer}; {} s{runs} per target, {} at once",
        args.seconds, args.jobs
    );

    let start = Instant::now();
    // One build of every target, so that the runs below only run.
    let status = cargo_fuzz(&root)
        .args(["build", "--sanitizer", sanitizer])
        .status()
        .context("running cargo +nightly fuzz build")?;
    if !status.success() {
        bail!("cargo +nightly fuzz build failed ({status})");
    }
    let build_seconds = start.elapsed().as_secs_f64();
    println!("built in {build_seconds:.0} s");

    if args.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    // Each worker takes the next target not yet taken; the results keep the targets' order.
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: std::sync::Mutex<Vec<Option<Result<TargetRun>>>> =
        std::sync::Mutex::new((0..chosen.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.min(chosen.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(t) = chosen.get(i) else { break };
                    let run = run_target(&root, &fuzz, &out_dir, t, args, sanitizer);
                    if let Ok(r) = &run {
                        print_run(r);
                    }
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(run);
                    }
                }
            });
        }
    });
    let mut runs = Vec::new();
    for run in results.into_inner().map_err(|_| anyhow::anyhow!("a fuzz worker panicked"))? {
        runs.push(run.context("a fuzz target was not run")??);
    }
    let summary = Summary {
        provenance: provenance("cargo xtask fuzz"),
        sanitizer,
        build_seconds,
        targets: runs,
    };
    let path = out_dir.join("summary.json");
    write_json(&path, &summary)?;
    println!("summary: {}", path.display());
    let crashed: Vec<&str> =
        summary.targets.iter().filter(|r| r.crashed).map(|r| r.target.as_str()).collect();
    if !crashed.is_empty() {
        bail!("fuzz targets crashed: {} (inputs under fuzz/artifacts/)", crashed.join(", "));
    }
    if let Some(r) = summary.targets.iter().find(|r| r.executions.is_none()) {
        bail!("no execution count in the log of {} ({})", r.target, r.log.display());
    }
    Ok(())
}

/// Runs one target for `args.seconds` (or `args.runs` executions) and reads its log.
fn run_target(
    root: &Path,
    fuzz: &Path,
    out_dir: &Path,
    t: &str,
    args: &FuzzArgs,
    sanitizer: &str,
) -> Result<TargetRun> {
    let corpus = fuzz.join("corpus").join(t);
    std::fs::create_dir_all(&corpus)?;
    let log_path = out_dir.join(format!("{t}.log"));
    let log_file = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let mut cmd = cargo_fuzz(root);
    cmd.args(["run", "--sanitizer", sanitizer, t]).arg(&corpus);
    for extra in ["seeds", "regressions"] {
        let dir = fuzz.join(extra).join(t);
        if dir.is_dir() {
            cmd.arg(dir);
        }
    }
    cmd.arg("--")
        .arg(format!("-max_total_time={}", args.seconds))
        .arg("-print_final_stats=1")
        .arg(format!("-malloc_limit_mb={MALLOC_LIMIT_MB}"))
        .arg(format!("-timeout={INPUT_TIMEOUT_S}"));
    if let Some(runs) = args.runs {
        cmd.arg(format!("-runs={runs}"));
    }
    cmd.stdin(Stdio::null()).stdout(log_file.try_clone()?).stderr(log_file);
    let t0 = Instant::now();
    let status = cmd.status().with_context(|| format!("running fuzz target {t}"))?;
    let seconds_taken = t0.elapsed().as_secs_f64();
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    let (executions, artifact, reason) = parse_log(&log);
    let crashed = !status.success();
    Ok(TargetRun {
        target: t.to_string(),
        seconds_asked: args.seconds,
        runs_asked: args.runs,
        seconds_taken,
        executions,
        crashed,
        artifact,
        reason: if crashed { reason } else { None },
        log: log_path,
    })
}

/// One line per target run.
fn print_run(run: &TargetRun) {
    let t = &run.target;
    let seconds_taken = run.seconds_taken;
    let execs = run.executions.map_or("?".to_string(), |n| n.to_string());
    if run.crashed {
        println!(
            "{t:<12} {execs:>12} executions in {seconds_taken:5.0} s: CRASH ({}; input {}; log {})",
            run.reason.as_deref().unwrap_or("see the log"),
            run.artifact.as_ref().map_or("none written".into(), |p| p.display().to_string()),
            run.log.display()
        );
    } else {
        println!("{t:<12} {execs:>12} executions in {seconds_taken:5.0} s: no crash");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn libfuzzer_logs_are_parsed() {
        let done = "#123\tINITED cov: 10\n#5000\tDONE   cov: 10 ft: 20 corp: 3/9b exec/s: 999\n\
                    Done 5000 runs in 6 second(s)\nstat::number_of_executed_units: 5001\n\
                    stat::average_exec_per_sec:     833\n";
        assert_eq!(parse_log(done), (Some(5001), None, None));
        let without_stats = "Done 77 runs in 1 second(s)\n";
        assert_eq!(parse_log(without_stats).0, Some(77));
        let crash = "thread '<unnamed>' panicked at crates/x.rs:1:2:\nboom\n==1== ERROR: libFuzzer: \
                     deadly signal\nMS: 1 ChangeByte-; base unit: 0\n\
                     artifact_prefix='/w/fuzz/artifacts/tum/'; Test unit written to \
                     /w/fuzz/artifacts/tum/crash-abc\nstat::number_of_executed_units: 12\n";
        let (n, artifact, reason) = parse_log(crash);
        assert_eq!(n, Some(12));
        assert_eq!(artifact, Some(PathBuf::from("/w/fuzz/artifacts/tum/crash-abc")));
        assert!(reason.unwrap().contains("panicked at"));
    }

    #[test]
    fn the_targets_are_those_of_the_fuzz_manifest() {
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/Cargo.toml");
        let targets = targets_of(&manifest).unwrap();
        assert_eq!(targets.len(), 11, "{targets:?}");
        assert_eq!((targets[0].as_str(), targets[10].as_str()), ("carmen", "ros2"));
    }
}
