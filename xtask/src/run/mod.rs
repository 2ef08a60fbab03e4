//! `cargo xtask run`: SLAM on a dataset, a log file or a simulated world, with every output
//! a run should leave behind.
//!
//! ```text
//! cargo xtask run (--dataset NAME | --input FILE | --sim WORLD | --world FILE.json)
//!     [--estimator NAME] [--assoc known|nn|jcbb]
//!     [--config FILE.toml] [--out DIR] [--seed S] [--max-scans N]
//! ```
//!
//! `--estimator` takes any registered name (`cargo xtask estimators` lists them; a crate
//! that registers its own estimators runs this command line with its registry,
//! [`crate::run_cli`]). `--input` reads CARMEN logs (plain or gzipped), MCAP runs and rb-logs
//! of range-bearing point landmarks (`.rblog`, with their own preset: the log's odometry
//! noise, known correspondences unless `--assoc` says otherwise). `--sim` takes the built-in
//! worlds and the generated floors `floor-<n>`; `--world` simulates a world file
//! (`docs/worlds.md`), refused with the file, the place and the reason if it is malformed or
//! its route is not drivable with 0.3 m clearance.
//!
//! Writes into `--out` (default `target/segslam/run/<name>-<estimator>`):
//!
//! | file | what |
//! |---|---|
//! | `trajectory.tum` | the estimated pose at every scan (TUM, for `evo` and `cargo xtask eval`) |
//! | `odometry.tum`, `reference.tum` | the odometry and, when known, the reference at the same scans |
//! | `map.json`, `map.svg` | the final map (segments with their covariances; io's map format) |
//! | `landmarks.json` | point landmarks (rb-logs): each with its label, position, covariance and the truth |
//! | `map.png` | map, estimate, odometry, reference or true walls, covariance ellipses |
//! | `run.mcap` | scans, odometry, estimates with covariance, map snapshots, reference (Foxglove) |
//! | `--ros2-out BAG` | the same as a ROS 2 bag folder (`ros2 bag play`, `RViz`, Foxglove's ROS 2 mode): `/scan`, `/odom`, `/tf`, `/tf_static`, `/segslam/pose`, `/segslam/map`, `/segslam/path` |
//! | `steps.csv` | one line per scan: pose, covariance, counts, NEES, timings |
//! | `config.toml` | the run configuration used (`--config` reads it back) |
//! | `summary.json` | counts, timings, accuracy, consistency, covariance health, provenance |
//!
//! The library does the work ([`segslam_pipeline`]): `args` holds the arguments, `prepare`
//! resolves them into a source and a configuration, `outputs` runs them and writes the
//! files (each file uses only the ones before it), and this module is the task itself and
//! its printed summary.

mod args;
mod outputs;
mod prepare;

pub(crate) use args::{RunArgs, world_name};
pub(crate) use outputs::{Finished, Outputs, execute, execute_with, install_interrupt_handler};
pub(crate) use prepare::{base_config, load_world_file, prepare, scaled_noise};

use std::fmt::Write as _;
use std::io::Write;
use std::path::PathBuf;

use anyhow::{Result, bail};
use segslam_pipeline::{Registry, RunConfig};

use crate::report::workspace_target;

impl Outputs {
    fn from_args(args: &RunArgs) -> Self {
        Self {
            mcap: !args.no_mcap,
            ros2_out: args.ros2_out.clone(),
            plots: !args.no_plots,
            progress: !args.quiet,
            map_every: args.map_every,
            max_scans: args.max_scans,
            interruptible: true,
        }
    }
}

/// Prints the summary in a few lines.
pub(crate) fn print_summary(finished: &Finished) {
    let s = &finished.summary;
    println!("{} ({}) with {} + {}", s.dataset, s.source, s.estimator, s.associator);
    println!(
        "  scans {} ({} updates), features {}, state dim {}, observations {}, paired {}, added {}",
        s.scans, s.updates, s.features, s.state_dim, s.observations, s.paired, s.added
    );
    println!(
        "  wall {:.2} s for {:.1} s of log: {:.1}x real time, {:.0} scans/s; step ms p50 {:.2} p95 {:.2} max {:.2}",
        s.wall_s,
        s.log_duration_s,
        s.realtime_factor,
        s.scans_per_s,
        s.step_ms.p50,
        s.step_ms.p95,
        s.step_ms.max
    );
    if let Some(a) = &s.ate {
        println!(
            "  ATE (first-pose alignment) {:.3} m RMSE, {:.2}° RMSE; odometry {:.3} m",
            a.translational_rmse,
            a.rotational_rmse_deg,
            s.odometry_ate_rmse.unwrap_or(f64::NAN)
        );
    }
    if let Some(n) = &s.nees {
        println!(
            "  NEES mean {:.2} (3 if consistent), median {:.2}, {:.1} % of steps above χ²(3, 95 %) = {:.2}",
            n.mean,
            n.median,
            100.0 * n.fraction_above,
            n.bound_95
        );
    }
    if let Some(p) = &s.pairings {
        println!(
            "  pairings vs the truth: {} of {} paired with another wall line or landmark, {} missed re-observations",
            p.mismatched, p.paired, p.missed
        );
    }
    if let Some(r) = &s.relations {
        let o = s.relations_odometry;
        println!(
            "  relations ({} of {}): |t(e)| {:.3} ± {:.3} m, |rot(e)| {:.2} ± {:.2}°; odometry {}",
            r.n,
            r.num_relations,
            r.trans_mean,
            r.trans_std,
            r.rot_mean_deg,
            r.rot_std_deg,
            o.map_or("–".into(), |o| format!("{:.3} m, {:.2}°", o.trans_mean, o.rot_mean_deg))
        );
    }
    match &s.covariance_health {
        Some(h) => println!(
            "  covariance health: {} (smallest eigenvalue {:.3e} at {}, {} blocks{})",
            if h.healthy { "ok" } else { "BROKEN" },
            h.min_eigenvalue,
            h.min_eigenvalue_at,
            h.blocks,
            if h.full_matrix { ", full matrix" } else { ", diagonal blocks only" }
        ),
        None => println!("  covariance health: no estimator (no scan)"),
    }
    if let Some(cut) = &s.input_truncated {
        println!(
            "  INPUT CUT SHORT: {cut} (the run covers the records before it; --strict refuses)"
        );
    }
    if s.non_finite_ranges > 0 {
        println!("  {} NaN or infinite ranges (no return): invalid beams", s.non_finite_ranges);
    }
    if let Some(stop) = &s.stopped {
        println!("  STOPPED at step {}: {}", stop.step, stop.error);
    }
    for f in &finished.output_errors {
        println!("  NOT WRITTEN {}: {}", f.file, f.error);
    }
    println!("  wrote {}: {}", finished.out.display(), finished.files.join(", "));
}

/// The default output folder of a run.
pub(crate) fn default_out(info_name: &str, config: &RunConfig, seed: Option<u64>) -> PathBuf {
    let mut name = format!("{info_name}-{}", config.estimator.name());
    if let Some(s) = seed {
        let _ = write!(name, "-seed{s}");
    }
    workspace_target("run").join(name)
}

/// Fails when the run stopped early or lost its covariance health (after writing
/// everything).
pub(crate) fn check_finished(finished: &Finished) -> Result<()> {
    let s = &finished.summary;
    if let Some(stop) = &s.stopped {
        bail!(
            "the run stopped at step {} (see {}): {}",
            stop.step,
            finished.out.join("summary.json").display(),
            stop.error
        );
    }
    if let Some(f) = finished.output_errors.first() {
        bail!(
            "{} of the run's outputs could not be written, {} first: {}",
            finished.output_errors.len(),
            f.file,
            f.error
        );
    }
    if let Some(h) = &s.covariance_health
        && !h.healthy
    {
        bail!(
            "the covariance lost its health (symmetric {}, smallest eigenvalue {:e} at {}); see {}",
            h.symmetric,
            h.min_eigenvalue,
            h.min_eigenvalue_at,
            finished.out.join("summary.json").display()
        );
    }
    Ok(())
}

/// Runs `cargo xtask run` with the estimators of `registry`.
pub(crate) fn run(args: &RunArgs, registry: &Registry) -> Result<()> {
    let prepared = prepare(args, registry)?;
    if args.print_config {
        print!("{}", prepared.config.to_toml()?);
        return Ok(());
    }
    for n in &prepared.notes {
        println!("{n}");
    }
    let out = args.out.clone().unwrap_or_else(|| {
        default_out(&prepared.source.info().name, &prepared.config, prepared.seed)
    });
    let finished = execute(prepared, Outputs::from_args(args), &out)?;
    print_summary(&finished);
    let _ = std::io::stdout().flush();
    check_finished(&finished)
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_association::AssociatorConfig;
    use segslam_io::map::MapSnapshot;
    use segslam_io::mcap::{McapReadConfig, McapRun};
    use segslam_io::rblog::read_rblog;
    use segslam_io::tum::read_tum;

    #[test]
    fn a_short_simulated_run_writes_every_output_and_they_read_back() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-run-{}", std::process::id()));
        let mut args = RunArgs::sim("loop");
        args.seed = Some(4);
        args.quiet = true;
        args.max_scans = Some(80);
        args.map_every = 10;
        let prepared = prepare(&args, &Registry::builtin()).expect("prepares");
        let finished = execute(prepared, Outputs::from_args(&args), &dir).expect("runs");
        check_finished(&finished).expect("healthy and complete");
        let s = &finished.summary;
        assert_eq!(s.scans, 80);
        assert!(s.features >= 5 && s.features <= 60, "{} features", s.features);
        for f in [
            "trajectory.tum",
            "odometry.tum",
            "reference.tum",
            "map.json",
            "map.svg",
            "map.png",
            "run.mcap",
            "steps.csv",
            "config.toml",
            "summary.json",
        ] {
            assert!(finished.files.iter().any(|x| x == f), "{f} listed");
            assert!(dir.join(f).is_file(), "{f} written");
        }
        assert_eq!(read_tum(dir.join("trajectory.tum")).expect("tum").len(), 80);
        let map = MapSnapshot::read_json(dir.join("map.json")).expect("map");
        assert_eq!(map.segments.len(), s.features);
        let png = std::fs::read(dir.join("map.png")).expect("png");
        assert_eq!(&png[1..4], b"PNG");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("json"))
                .expect("parses");
        for key in [
            "dataset",
            "estimator",
            "scans",
            "features",
            "state_dim",
            "wall_s",
            "log_duration_s",
            "realtime_factor",
            "ate_rmse",
            "anees",
            "covariance_health",
            "provenance",
            "config",
        ] {
            assert!(json.get(key).is_some_and(|v| !v.is_null()), "summary.json has {key}");
        }
        for p in ["p50", "p95", "max"] {
            assert!(json["step_ms"][p].as_f64().is_some_and(f64::is_finite), "step_ms.{p}");
        }
        let run = McapRun::read(dir.join("run.mcap"), McapReadConfig::default()).expect("mcap");
        assert_eq!(run.scans.len(), 80);
        assert_eq!(run.estimates.len(), 80);
        assert_eq!(run.reference.len(), 80);
        assert_eq!(run.maps.len(), 9, "every 10 scans and the last");
        let config =
            RunConfig::from_toml(&std::fs::read_to_string(dir.join("config.toml")).expect("toml"))
                .expect("config reads back");
        assert_eq!(config, RunConfig::simulator());
        let csv = std::fs::read_to_string(dir.join("steps.csv")).expect("csv");
        assert_eq!(csv.lines().count(), 81);
        std::fs::remove_dir_all(&dir).ok();
    }

    fn rb_fixture() -> PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/rb/small-seed1.rblog")
    }

    #[test]
    fn an_rblog_runs_through_the_same_loop_with_every_associator() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-rb-{}", std::process::id()));
        let log = read_rblog(rb_fixture()).expect("fixture");
        let registry = Registry::builtin();
        for assoc in ["known", "nn", "jcbb"] {
            let out = dir.join(assoc);
            let mut args = RunArgs::sim("loop");
            args.sim = None;
            args.input = Some(rb_fixture());
            args.assoc = Some(assoc.into());
            args.quiet = true;
            args.no_plots = assoc != "known";
            args.no_mcap = assoc != "known";
            let prepared = prepare(&args, &registry).expect("prepares");
            let f = execute(prepared, Outputs::from_args(&args), &out).expect("runs");
            check_finished(&f).expect("healthy and complete");
            let s = &f.summary;
            assert_eq!(s.scans, log.steps.len() + 1, "the known start, then every step");
            assert_eq!(s.state_dim, 3 + 2 * s.features);
            let seen = log.num_observed_landmarks();
            assert!(s.features >= seen && s.features <= seen + 5, "{assoc}: {}", s.features);
            let p = s.pairings.expect("labelled observations");
            assert!(p.mismatched * 200 <= p.paired, "{assoc}: {p:?}");
            assert!(s.final_position_error.expect("truth") < 0.3, "{assoc}");
            for file in [
                "trajectory.tum",
                "odometry.tum",
                "reference.tum",
                "landmarks.json",
                "steps.csv",
                "config.toml",
                "summary.json",
            ] {
                assert!(out.join(file).is_file(), "{assoc}: {file} missing");
            }
            assert!(!out.join("map.json").exists(), "{assoc}: no segments, no map.json");
            let back = read_tum(out.join("trajectory.tum")).expect("tum");
            assert_eq!(back.len(), s.scans);
            let landmarks: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(out.join("landmarks.json")).expect("json"),
            )
            .expect("parses");
            let landmarks = landmarks.as_array().expect("a list");
            assert_eq!(landmarks.len(), s.features);
            assert!(
                landmarks.iter().all(|l| l["truth"].is_array()),
                "every landmark has its truth"
            );
            // The configuration written reads back as the one used.
            let text = std::fs::read_to_string(out.join("config.toml")).expect("toml");
            let config = RunConfig::from_toml(&text).expect("config reads back");
            assert_eq!(config.association, AssociatorConfig::from_name(assoc).expect("known"));
        }
        assert!(dir.join("known/map.png").is_file());
        let mcap = McapRun::read(dir.join("known/run.mcap"), McapReadConfig::default())
            .expect("run.mcap reads back");
        assert_eq!(mcap.estimates.len(), log.steps.len() + 1);
        assert!(mcap.scans.is_empty(), "an rb-log has no laser scans");
        // Every registered estimator runs on points (ekf-shape finds no segments to relate).
        let mut args = RunArgs::sim("loop");
        args.sim = None;
        args.input = Some(rb_fixture());
        args.quiet = true;
        args.no_plots = true;
        args.no_mcap = true;
        args.max_scans = Some(120);
        let mut poses = Vec::new();
        for name in registry.names() {
            args.estimator = Some(name.into());
            let f = execute(
                prepare(&args, &registry).expect("prepares"),
                Outputs::from_args(&args),
                &dir.join(name),
            )
            .expect("runs");
            assert_eq!(f.summary.scans, 120, "{name}");
            assert_eq!(f.summary.estimator, name);
            poses.push((name, f.records.last().map(|r| r.robot)));
        }
        let at = |n: &str| poses.iter().find(|p| p.0 == n).and_then(|p| p.1);
        assert_eq!(at("ekf"), at("ekf-shape"), "no segments: the shape EKF is the EKF");
        std::fs::remove_dir_all(&dir).ok();
    }
}
