//! `cargo xtask compare`: two folders of JSON outputs compared number by number, for
//! refactors that must not change results (`reproduce all` and `demo` before and after).
//!
//! ```text
//! cargo xtask compare BEFORE_DIR AFTER_DIR [--ignore KEY,...] [--allow-new-keys]
//! ```
//!
//! Every `*.json` file of `BEFORE_DIR` (recursively) must exist in `AFTER_DIR` with the same
//! structure and every number exactly equal (as `f64`), every string and boolean equal.
//! Keys named in `--ignore` are skipped wherever they are (by default the timings and the
//! provenance: wall times, `*_ms` statistics, real-time factors, hosts, revisions and
//! clocks). Keys only in `AFTER_DIR` are differences unless `--allow-new-keys`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::Value;

/// Keys skipped by default: timings and provenance, which change from run to run.
const TIMING_KEYS: &[&str] = &[
    "wall_s",
    "wall_seconds",
    "slam_s",
    "front_end_s",
    "estimator_s",
    "realtime_factor",
    "scans_per_s",
    "step_ms",
    "extract_ms",
    "update_ms",
    "predict_ms",
    "front_end_ms",
    "provenance",
    "host",
    "unix_time",
    "git_revision",
    "timings",
];

/// Arguments of `cargo xtask compare`.
#[derive(Debug, Args)]
pub(crate) struct CompareArgs {
    /// The reference folder.
    before: PathBuf,
    /// The folder to check against it.
    after: PathBuf,
    /// Keys to skip wherever they appear (replaces the default list of timing keys).
    #[arg(long, value_delimiter = ',')]
    ignore: Option<Vec<String>>,
    /// Keys present only in AFTER are not differences.
    #[arg(long)]
    allow_new_keys: bool,
}

/// What a comparison found.
#[derive(Debug, Default)]
struct Tally {
    files: usize,
    numbers: usize,
    others: usize,
    new_keys: Vec<String>,
    differences: Vec<String>,
}

fn json_files(dir: &Path, under: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        if p.is_dir() {
            json_files(&p, under, out)?;
        } else if p.extension().is_some_and(|e| e == "json") {
            out.push(p.strip_prefix(under).unwrap_or(&p).to_path_buf());
        }
    }
    Ok(())
}

fn walk(a: &Value, b: &Value, path: &str, ignore: &BTreeSet<String>, t: &mut Tally) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                if ignore.contains(k) {
                    continue;
                }
                match y.get(k) {
                    Some(vb) => walk(va, vb, &format!("{path}/{k}"), ignore, t),
                    None => t.differences.push(format!("{path}/{k}: missing after")),
                }
            }
            for k in y.keys().filter(|k| !x.contains_key(*k) && !ignore.contains(*k)) {
                t.new_keys.push(format!("{path}/{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                t.differences.push(format!("{path}: {} items before, {} after", x.len(), y.len()));
            }
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                walk(va, vb, &format!("{path}[{i}]"), ignore, t);
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            t.numbers += 1;
            let (p, q) = (x.as_f64(), y.as_f64());
            if p != q {
                t.differences.push(format!("{path}: {x} before, {y} after"));
            }
        }
        _ => {
            t.others += 1;
            if a != b {
                t.differences.push(format!("{path}: {a} before, {b} after"));
            }
        }
    }
}

/// Runs `cargo xtask compare`.
/// The differences between two JSON values, the timing and provenance keys skipped (as
/// `cargo xtask compare` reports them).
#[cfg(test)]
pub(crate) fn differences(a: &Value, b: &Value) -> Vec<String> {
    let ignore: BTreeSet<String> = TIMING_KEYS.iter().map(|k| (*k).to_string()).collect();
    let mut t = Tally::default();
    walk(a, b, "", &ignore, &mut t);
    t.differences.extend(t.new_keys.iter().map(|k| format!("{k}: new after")));
    t.differences
}

pub(crate) fn run(args: &CompareArgs) -> Result<()> {
    let ignore: BTreeSet<String> = match &args.ignore {
        Some(keys) => keys.iter().cloned().collect(),
        None => TIMING_KEYS.iter().map(|k| (*k).to_string()).collect(),
    };
    let mut files = Vec::new();
    json_files(&args.before, &args.before, &mut files)?;
    if files.is_empty() {
        bail!("no JSON file under {}", args.before.display());
    }
    let mut t = Tally::default();
    for f in &files {
        let read = |dir: &Path| -> Result<Value> {
            let p = dir.join(f);
            let text =
                std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
        };
        let (a, b) = (read(&args.before)?, read(&args.after)?);
        t.files += 1;
        walk(&a, &b, &f.display().to_string(), &ignore, &mut t);
    }
    println!(
        "compared {} JSON files: {} numbers and {} other values, {} keys ignored ({})",
        t.files,
        t.numbers,
        t.others,
        ignore.len(),
        ignore.iter().cloned().collect::<Vec<_>>().join(", ")
    );
    if !t.new_keys.is_empty() {
        println!("{} keys only after:", t.new_keys.len());
        for k in &t.new_keys {
            println!("  {k}");
        }
    }
    let mut bad = t.differences.clone();
    if !args.allow_new_keys {
        bad.extend(t.new_keys.iter().map(|k| format!("{k}: new after")));
    }
    if bad.is_empty() {
        println!("identical: every number equal");
        return Ok(());
    }
    for d in bad.iter().take(50) {
        println!("  {d}");
    }
    bail!("{} differences ({} shown)", bad.len(), bad.len().min(50))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tally(a: &str, b: &str) -> Tally {
        let (a, b): (Value, Value) =
            (serde_json::from_str(a).expect("json"), serde_json::from_str(b).expect("json"));
        let ignore = TIMING_KEYS.iter().map(|k| (*k).to_string()).collect();
        let mut t = Tally::default();
        walk(&a, &b, "f", &ignore, &mut t);
        t
    }

    #[test]
    fn numbers_are_compared_exactly_and_timings_skipped() {
        let t = tally(
            r#"{"a": 1.5, "b": [1, 2], "wall_s": 3}"#,
            r#"{"b": [1, 2], "a": 1.5, "wall_s": 4}"#,
        );
        assert!(t.differences.is_empty() && t.numbers == 3, "{t:?}");
        let t = tally(r#"{"a": 1.5}"#, r#"{"a": 1.5000000000000002}"#);
        assert_eq!(t.differences.len(), 1);
        let t = tally(r#"{"a": 2}"#, r#"{"a": 2.0, "new": true}"#);
        assert!(t.differences.is_empty(), "an integer and its float are the same number");
        assert_eq!(t.new_keys, ["f/new"]);
        let t = tally(r#"{"a": [1, 2]}"#, r#"{"a": [1], "b": "x"}"#);
        assert_eq!(t.differences.len(), 1);
        let t = tally(r#"{"a": "x", "c": {"d": 1}}"#, r#"{"a": "y"}"#);
        assert_eq!(t.differences.len(), 2, "{t:?}");
    }
}
