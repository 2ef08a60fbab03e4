//! `cargo xtask run` as a user meets its faults, through the real binary: Ctrl-C (SIGINT) in
//! the middle of a run, a disk that is full, a log cut short, and the same seed giving the
//! same bytes twice. Each checks what every output file holds afterwards.

#![allow(clippy::unwrap_used, reason = "test code: a failing unwrap is a failing test")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use segslam_io::mcap::{McapReadConfig, McapRun};
use serde_json::Value;

fn xtask() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xtask"));
    c.env_remove("RUST_BACKTRACE");
    c
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("faults").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Data lines of a TUM file (its `#` header left out).
fn tum_rows(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().filter(|l| !l.starts_with('#')).count()
}

/// Data rows of `steps.csv` (its header left out).
fn csv_rows(path: &Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count() - 1
}

fn text(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

/// A run of floor-2 (3287 scans, a minute or more in a debug build) into `dir`, returned
/// once it is well under way: its recording has grown past 300 kB.
#[cfg(unix)]
fn floor_2_under_way(dir: &Path, extra: &[&str]) -> std::process::Child {
    let mut child = xtask()
        .args(["run", "--sim", "floor-2", "--estimator", "ekf", "--quiet"])
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mcap = dir.join("run.mcap");
    let start = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 300_000 {
        assert!(start.elapsed() < Duration::from_secs(120), "the run never got under way");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it was interrupted");
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

#[cfg(unix)]
#[test]
fn ctrl_c_stops_the_run_and_every_output_holds_the_steps_done() {
    let dir = scratch("sigint");
    let child = floor_2_under_way(&dir, &["--no-plots"]);
    let mcap = dir.join("run.mcap");
    let killed = Command::new("kill").arg("-INT").arg(child.id().to_string()).status().unwrap();
    assert!(killed.success());
    let out = child.wait_with_output().unwrap();
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(said.contains("interrupt: stopping after this step"), "{said}");
    assert!(said.contains("interrupted (SIGINT, Ctrl-C)"), "{said}");

    let s = summary(&dir);
    let stop = &s["stopped"];
    assert_eq!(stop["kind"], "requested", "{stop}");
    let steps = usize::try_from(stop["step"].as_u64().unwrap()).unwrap();
    assert!(steps > 10 && steps < 3287, "{steps} steps");
    assert_eq!(s["scans"].as_u64().unwrap() as usize, steps);
    assert_eq!(s["output_errors"].as_array().unwrap().len(), 0, "{s}");
    // trajectory.tum and steps.csv up to the last completed step, the same steps.
    assert_eq!(tum_rows(&dir.join("trajectory.tum")), steps);
    assert_eq!(tum_rows(&dir.join("reference.tum")), steps);
    assert_eq!(csv_rows(&dir.join("steps.csv")), steps);
    // run.mcap was finished properly: it reads, with one estimate per step and the final map.
    let run = McapRun::read(&mcap, McapReadConfig::default()).unwrap();
    assert_eq!(run.estimates.len(), steps);
    assert_eq!(run.scans.len(), steps);
    assert!(!run.maps.is_empty());
    for f in ["map.json", "config.toml", "odometry.tum"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
}

/// A second Ctrl-C does not wait for the outputs: the process exits at once with 130.
#[cfg(unix)]
#[test]
fn a_second_ctrl_c_aborts_at_once_with_130() {
    let dir = scratch("sigint-twice");
    let child = floor_2_under_way(&dir, &[]);
    // The second signal 20 ms after the first (two at once merge into one pending signal),
    // while the run is still writing its outputs (the pictures take longest).
    let pid = child.id().to_string();
    let twice = Command::new("sh")
        .args(["-c", &format!("kill -INT {pid}; sleep 0.02; kill -INT {pid}")])
        .status()
        .unwrap();
    assert!(twice.success());
    let out = child.wait_with_output().unwrap();
    let said = text(&out);
    assert_eq!(out.status.code(), Some(130), "{said}");
    assert!(said.contains("second interrupt: aborting without writing"), "{said}");
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_loses_only_the_files_it_could_not_write() {
    let dir = scratch("full");
    // Writing to /dev/full fails with ENOSPC, as a full disk does.
    for f in ["run.mcap", "steps.csv"] {
        std::os::unix::fs::symlink("/dev/full", dir.join(f)).unwrap();
    }
    let out = xtask()
        .args(["run", "--sim", "office", "--estimator", "ekf", "--quiet", "--no-plots"])
        .args(["--max-scans", "60", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let said = text(&out);
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(said.contains("NOT WRITTEN steps.csv"), "{said}");
    let s = summary(&dir);
    let failed: Vec<&str> = s["output_errors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["file"].as_str().unwrap())
        .collect();
    assert_eq!(failed, ["run.mcap", "steps.csv"], "{s}");
    assert!(s["output_errors"][1]["error"].as_str().unwrap().contains("No space left"), "{s}");
    // The recording failing mid-run stopped it there; everything else has the steps done.
    let stop = &s["stopped"];
    assert_eq!(stop["kind"], "hook", "{stop}");
    assert!(stop["error"].as_str().unwrap().contains("run.mcap"), "{stop}");
    let steps = s["scans"].as_u64().unwrap() as usize;
    assert!(steps >= 1);
    assert_eq!(tum_rows(&dir.join("trajectory.tum")), steps);
    let written: Vec<&str> =
        s["outputs"].as_array().unwrap().iter().map(|e| e.as_str().unwrap()).collect();
    for f in ["trajectory.tum", "map.json", "config.toml", "summary.json"] {
        assert!(written.contains(&f), "{f} in {written:?}");
    }
}

/// A CARMEN log of a simulated run, written by `cargo xtask sim`.
fn simulated_log(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let log = dir.join("loop.clf");
    let out = xtask().args(["sim", "loop", "--seed", "4", "--out"]).arg(&log).output().unwrap();
    assert!(out.status.success(), "{}", text(&out));
    log
}

#[test]
fn a_log_cut_short_runs_to_the_cut_unless_strict() {
    use std::io::Write;
    let dir = scratch("cut");
    let log = simulated_log(&dir.join("sim"));
    let bytes = std::fs::read(&log).unwrap();
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(&bytes).unwrap();
    let gz = gz.finish().unwrap();
    let cut = dir.join("cut.clf.gz");
    std::fs::write(&cut, &gz[..gz.len() / 2]).unwrap();

    let out_dir = dir.join("run");
    let out = xtask()
        .args(["run", "--estimator", "ekf", "--quiet", "--no-plots", "--input"])
        .arg(&cut)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let said = text(&out);
    assert!(out.status.success(), "{said}");
    assert!(said.contains("INPUT CUT SHORT"), "{said}");
    let s = summary(&out_dir);
    let why = s["input_truncated"].as_str().unwrap();
    assert!(why.contains("cut.clf.gz") && why.contains("reading failed"), "{why}");
    let steps = s["scans"].as_u64().unwrap() as usize;
    assert!(steps > 10, "{steps}");
    assert_eq!(tum_rows(&out_dir.join("trajectory.tum")), steps);
    assert_eq!(csv_rows(&out_dir.join("steps.csv")), steps);
    assert!(s["stopped"].is_null());
    let run = McapRun::read(out_dir.join("run.mcap"), McapReadConfig::default()).unwrap();
    assert_eq!(run.estimates.len(), steps);

    let out = xtask()
        .args(["run", "--estimator", "ekf", "--quiet", "--no-plots", "--strict", "--input"])
        .arg(&cut)
        .arg("--out")
        .arg(dir.join("strict"))
        .output()
        .unwrap();
    let said = text(&out);
    assert!(!out.status.success());
    assert!(said.contains("reading failed"), "{said}");
}

/// `steps.csv` without its timing columns (the last five).
fn steps_without_timings(path: &Path) -> String {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(6, ',').last().unwrap().to_string() + "\n")
        .collect()
}

/// `summary.json` without what measures time or names the machine.
fn summary_without_timings(dir: &Path) -> Value {
    let mut s = summary(dir);
    let m = s.as_object_mut().unwrap();
    let timings = [
        "wall_s",
        "slam_s",
        "front_end_s",
        "estimator_s",
        "realtime_factor",
        "scans_per_s",
        "provenance",
    ];
    m.retain(|k, _| !timings.contains(&k.as_str()) && !k.ends_with("_ms"));
    s
}

#[test]
fn the_same_seed_gives_the_same_bytes() {
    let dir = scratch("determinism");
    let run = |k: usize| {
        let out_dir = dir.join(format!("run{k}"));
        let out = xtask()
            .args(["run", "--sim", "office", "--estimator", "ekf", "--assoc", "jcbb"])
            .args(["--seed", "3", "--max-scans", "120", "--quiet", "--out"])
            .arg(&out_dir)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out));
        out_dir
    };
    let (a, b) = (run(1), run(2));
    // Byte for byte: everything but the files that carry timings.
    for f in ["trajectory.tum", "odometry.tum", "reference.tum", "map.json", "map.svg"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f}");
    }
    for f in ["config.toml", "run.mcap"] {
        assert_eq!(std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap(), "{f}");
    }
    // steps.csv and summary.json: the same once their timings are left out (map.png prints
    // the wall time in its subtitle).
    assert_eq!(
        steps_without_timings(&a.join("steps.csv")),
        steps_without_timings(&b.join("steps.csv"))
    );
    let (sa, sb) = (summary_without_timings(&a), summary_without_timings(&b));
    let differ: Vec<&String> = sa
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, v)| sb.get(k) != Some(v))
        .map(|(k, _)| k)
        .collect();
    assert!(differ.is_empty() && sa == sb, "summary.json differs in {differ:?}");
    // A different seed is a different run.
    let out_dir = dir.join("seed4");
    let out = xtask()
        .args(["run", "--sim", "office", "--estimator", "ekf", "--seed", "4"])
        .args(["--max-scans", "120", "--quiet", "--no-plots", "--no-mcap", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_ne!(
        std::fs::read(a.join("trajectory.tum")).unwrap(),
        std::fs::read(out_dir.join("trajectory.tum")).unwrap()
    );
}
