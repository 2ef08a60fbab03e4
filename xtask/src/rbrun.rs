//! Range-bearing point-landmark runs: `cargo xtask run --input FILE.rblog` (dispatched here
//! from [`crate::run`] by the `.rblog` extension) and `cargo xtask rbsim` (writes rb-logs).
//!
//! ```text
//! cargo xtask rbsim --out target/segslam/rb/standard.rblog [--seed 1] [--laps 2] [--landmarks 200]
//! cargo xtask run --input target/segslam/rb/standard.rblog --estimator ekf [--assoc known|nn|jcbb]
//! ```
//!
//! A run writes into `--out` (default `target/segslam/run/<log>-<estimator>-<assoc>`):
//!
//! | file | what |
//! |---|---|
//! | `trajectory.tum` | the estimated pose after every step (time = step index, s) |
//! | `odometry.tum`, `reference.tum` | dead reckoning and the `TRUTH` poses at the same steps |
//! | `landmarks.json` | the final map: every landmark with its label, position and covariance, and the truth |
//! | `map.png` | landmarks (3σ ellipses), estimate, odometry, truth, true landmarks (grey crosses) |
//! | `run.mcap` | estimate with covariance, odometry and truth per step (Foxglove; `--no-mcap` leaves it out) |
//! | `steps.csv` | one line per step: pose, NEES, counts, step time |
//! | `summary.json` | `steps`, `landmarks`, `state_dim`, `step_ms` (p50, p95, max, mean), `final_pos_err`, `ate_rmse`, `anees`, counts, provenance |
//!
//! `step_ms` times the estimator's work of a step (prediction and update, association
//! included), nothing else.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_association::{Associator, AssociatorConfig};
use segslam_estimators::{
    DeadReckoning, EkfConfig, Estimator, GlobalEkf, LocalEkf, RangeBearing, Robocentric,
};
use segslam_eval::nees::pose_nees;
use segslam_eval::{AteAlignment, AteConfig, StampedPose, absolute_trajectory_error};
use segslam_geometry::{Gaussian, Observation, Odometry, OdometryReading, Pose2};
use segslam_io::mcap::{RecorderConfig, RunRecorder};
use segslam_io::rblog::{RbLog, RbNoise, RbObservation, RbStep, read_rblog, write_rblog};
use segslam_io::tum::write_tum;
use segslam_pipeline::summary::Percentiles;
use segslam_sim::rblog::{RbSimConfig, RbSimRun, simulate_rb};
use serde::Serialize;

use crate::mapplot::{Labels, MapPicture};
use crate::report::{Provenance, provenance, workspace_target, write_json};
use crate::run::RunArgs;

/// Arguments of `cargo xtask rbsim`.
#[derive(Debug, Args)]
pub(crate) struct RbSimArgs {
    /// The rb-log to write.
    #[arg(long, value_name = "FILE.rblog")]
    pub(crate) out: PathBuf,
    /// Seed (the same seed gives the same bytes).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Laps of the rectangle (default: the standard preset's 2).
    #[arg(long)]
    pub(crate) laps: Option<usize>,
    /// Number of landmarks (default: the standard preset's 200).
    #[arg(long)]
    pub(crate) landmarks: Option<usize>,
}

/// The rb-log of a simulated run: `NOISE`, the true landmarks, and per step the measured
/// odometry, the observations and the truth.
pub(crate) fn to_rblog(run: &RbSimRun) -> RbLog {
    let c = &run.config;
    RbLog {
        noise: Some(RbNoise { odometry: c.odometry_sd, range: c.range_sd, bearing: c.bearing_sd }),
        landmarks: run.landmarks.iter().enumerate().map(|(i, p)| (i as u64, *p)).collect(),
        steps: run
            .steps
            .iter()
            .map(|s| RbStep {
                odometry: Some(s.odometry),
                observations: s
                    .observations
                    .iter()
                    .map(|o| RbObservation { id: o.id, range: o.range, bearing: o.bearing })
                    .collect(),
                truth: Some(s.truth),
            })
            .collect(),
    }
}

/// The simulation configuration the arguments ask for.
pub(crate) fn sim_config(args: &RbSimArgs) -> RbSimConfig {
    let mut c = RbSimConfig::standard(args.seed);
    if let Some(l) = args.laps {
        c.laps = l;
    }
    if let Some(n) = args.landmarks {
        c.landmarks = n;
    }
    c
}

/// Runs `cargo xtask rbsim`.
pub(crate) fn sim(args: &RbSimArgs) -> Result<()> {
    let run = simulate_rb(&sim_config(args))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_rblog(&args.out, &to_rblog(&run))?;
    println!(
        "wrote {}: {} steps, {} landmarks ({} seen), {:.2} observations a step",
        args.out.display(),
        run.steps.len(),
        run.landmarks.len(),
        run.landmarks_seen(),
        run.mean_observations()
    );
    Ok(())
}

/// One estimated landmark in `landmarks.json`.
#[derive(Debug, Clone, Serialize)]
struct LandmarkOut {
    label: Option<u64>,
    x: f64,
    y: f64,
    /// World-frame `(x, y)` covariance.
    cov: [[f64; 2]; 2],
    /// The true position, when the log has it.
    truth: Option<[f64; 2]>,
}

/// `summary.json` of an rb-log run.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct RbSummary {
    /// The input file.
    pub(crate) input: String,
    /// The estimator's name.
    pub(crate) estimator: String,
    /// The associator.
    pub(crate) associator: String,
    /// Steps run.
    pub(crate) steps: usize,
    /// Landmarks in the final map.
    pub(crate) landmarks: usize,
    /// Distinct landmark ids observed in the log.
    pub(crate) landmarks_seen: usize,
    /// Final state dimension.
    pub(crate) state_dim: usize,
    /// Observations in the log.
    pub(crate) observations: usize,
    /// Observations paired with a map landmark.
    pub(crate) paired: usize,
    /// Pairings whose landmark's label is not the observation's id.
    pub(crate) wrong_pairings: usize,
    /// Observations added as landmarks.
    pub(crate) added: usize,
    /// Time of the estimator's work per step (ms).
    pub(crate) step_ms: Percentiles,
    /// Total time of the steps (s).
    pub(crate) total_s: f64,
    /// Distance between the final estimated and true positions (m).
    pub(crate) final_pos_err: Option<f64>,
    /// Absolute trajectory error, no alignment (both start at the origin), RMSE (m).
    pub(crate) ate_rmse: Option<f64>,
    /// The same for dead reckoning.
    pub(crate) odometry_ate_rmse: Option<f64>,
    /// Mean robot-pose NEES over the steps (3 dof).
    pub(crate) anees: Option<f64>,
    /// Provenance.
    pub(crate) provenance: Provenance,
}

/// A finished rb-log run.
pub(crate) struct RbFinished {
    /// The summary (also in `summary.json`).
    pub(crate) summary: RbSummary,
    /// Where the outputs are.
    pub(crate) out: PathBuf,
}

fn stamped(poses: &[Pose2]) -> Vec<StampedPose> {
    poses.iter().enumerate().map(|(k, p)| StampedPose::new(k as f64, *p)).collect()
}

/// The estimator asked for, with the configuration that suits the associator.
fn estimator(name: &str, assoc: &str) -> Result<Box<dyn Estimator>> {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
    // Known ids: every unpaired observation is a new landmark; otherwise the duplicate guard.
    let config = if assoc == "known" {
        EkfConfig::range_bearing_known()
    } else {
        EkfConfig::range_bearing()
    };
    Ok(match name {
        "ekf" => Box::new(GlobalEkf::new(config, &start)?),
        "local-ekf" => Box::new(LocalEkf::new(config, &start)?),
        "robocentric" => Box::new(Robocentric::new(config, &start)?),
        "odometry" => Box::new(DeadReckoning::new(&start)?),
        other => bail!(
            "--estimator {other} does not run on rb-logs (point landmarks); choose ekf, \
             local-ekf, robocentric or odometry"
        ),
    })
}

/// What an rb-log run writes besides the always-written files, and how much of it to run.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RbOutputs {
    /// `map.png`.
    pub(crate) plots: bool,
    /// `run.mcap`: estimate with covariance, odometry, truth (Foxglove).
    pub(crate) mcap: bool,
    /// Run only the first N steps.
    pub(crate) max_steps: Option<usize>,
}

/// Runs an rb-log and writes the outputs into `out`.
pub(crate) fn execute(
    path: &Path,
    estimator_name: &str,
    assoc_name: &str,
    out: &Path,
    outputs: RbOutputs,
) -> Result<RbFinished> {
    let mut log = read_rblog(path)?;
    if let Some(n) = outputs.max_steps {
        log.steps.truncate(n);
    }
    let Some(noise) = log.noise else {
        bail!(
            "{}: no NOISE line: the run needs the odometry and sensor standard deviations",
            path.display()
        );
    };
    let sensor = RangeBearing::new(noise.range, noise.bearing)
        .with_context(|| format!("{}: the NOISE line's range and bearing", path.display()))?;
    let q = Matrix3::from_diagonal(&noise.odometry.map(|s| s * s).into());
    let associator: Box<dyn Associator> = AssociatorConfig::from_name(assoc_name)?.build()?;
    let mut ekf = estimator(estimator_name, assoc_name)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut recorder = if outputs.mcap {
        Some(RunRecorder::create(out.join("run.mcap"), RecorderConfig::default())?)
    } else {
        None
    };

    let mut estimate = Vec::with_capacity(log.steps.len());
    let mut odometry = Vec::with_capacity(log.steps.len());
    let mut truth = Vec::with_capacity(log.steps.len());
    let mut step_ms = Vec::with_capacity(log.steps.len());
    let mut nees = Vec::new();
    let (mut paired, mut wrong, mut added) = (0, 0, 0);
    let mut dead = Pose2::IDENTITY;
    let mut csv = String::from("step,x,y,theta,nees,landmarks,observations,paired,added,step_ms\n");
    let mut obs: Vec<Observation> = Vec::new();
    for (k, step) in log.steps.iter().enumerate() {
        obs.clear();
        for o in &step.observations {
            obs.push(sensor.observation(o.range, o.bearing, Some(o.id)).with_context(|| {
                format!("{}: step {k}: observation of landmark {}", path.display(), o.id)
            })?);
        }
        let t0 = Instant::now();
        if let Some(u) = &step.odometry {
            ekf.predict(u, &q).with_context(|| format!("step {k}: prediction"))?;
        }
        let report =
            ekf.update(&obs, associator.as_ref()).with_context(|| format!("step {k}: update"))?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        step_ms.push(ms);
        if let Some(u) = &step.odometry {
            dead = dead.compose(u);
        }
        let robot = ekf.robot();
        for (i, id) in &report.paired {
            paired += 1;
            if ekf.feature(*id).and_then(|f| f.label) != obs[*i].id {
                wrong += 1;
            }
        }
        added += report.added.len();
        let e = match &step.truth {
            Some(x) => pose_nees(&robot, x).ok(),
            None => None,
        };
        if let Some(e) = e {
            nees.push(e);
        }
        let _ = writeln!(
            csv,
            "{k},{},{},{},{},{},{},{},{},{ms:.4}",
            robot.mean.x,
            robot.mean.y,
            robot.mean.theta,
            e.map_or(String::new(), |v| format!("{v}")),
            ekf.num_features(),
            obs.len(),
            report.paired.len(),
            report.added.len()
        );
        if let Some(rec) = recorder.as_mut() {
            let t = k as f64;
            rec.odometry(&Odometry { timestamp: t, reading: OdometryReading::Pose(dead) })?;
            rec.estimate(t, &robot.mean, Some(&robot.cov))?;
            if let Some(x) = &step.truth {
                rec.reference(t, x)?;
            }
        }
        estimate.push(robot.mean);
        odometry.push(dead);
        if let Some(x) = step.truth {
            truth.push(x);
        }
    }
    if let Some(rec) = recorder {
        rec.finish()?;
    }
    let total_s = step_ms.iter().sum::<f64>() / 1e3;
    let has_truth = truth.len() == log.steps.len() && !truth.is_empty();
    let ate = |poses: &[Pose2]| -> Option<f64> {
        has_truth.then(|| {
            let config = AteConfig { alignment: AteAlignment::None, ..AteConfig::default() };
            absolute_trajectory_error(&stamped(poses), &stamped(&truth), &config)
                .ok()
                .map(|r| r.translational_rmse)
        })?
    };
    let features = ekf.features();
    let truth_of = |label: Option<u64>| {
        let l = label?;
        log.landmarks.iter().find(|(id, _)| *id == l).map(|(_, p)| [p.x, p.y])
    };
    let landmarks: Vec<LandmarkOut> = features
        .iter()
        .map(|f| {
            let c = f.world_covariance();
            LandmarkOut {
                label: f.label,
                x: f.world_from_feature.x,
                y: f.world_from_feature.y,
                cov: [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
                truth: truth_of(f.label),
            }
        })
        .collect();
    let summary = RbSummary {
        input: path.display().to_string(),
        estimator: ekf.name().to_string(),
        associator: assoc_name.to_string(),
        steps: log.steps.len(),
        landmarks: features.len(),
        landmarks_seen: log.num_observed_landmarks(),
        state_dim: ekf.state_dim(),
        observations: log.num_observations(),
        paired,
        wrong_pairings: wrong,
        added,
        step_ms: Percentiles::of(step_ms.iter().copied()),
        total_s,
        final_pos_err: match (estimate.last(), log.steps.last().and_then(|s| s.truth)) {
            (Some(e), Some(t)) => Some((e.translation() - t.translation()).norm()),
            _ => None,
        },
        ate_rmse: ate(&estimate),
        odometry_ate_rmse: ate(&odometry),
        anees: (!nees.is_empty()).then(|| nees.iter().sum::<f64>() / nees.len() as f64),
        provenance: provenance("cargo xtask run"),
    };
    write_tum(out.join("trajectory.tum"), &stamped(&estimate))?;
    write_tum(out.join("odometry.tum"), &stamped(&odometry))?;
    if has_truth {
        write_tum(out.join("reference.tum"), &stamped(&truth))?;
    }
    write_json(&out.join("landmarks.json"), &landmarks)?;
    std::fs::write(out.join("steps.csv"), csv)
        .with_context(|| format!("writing {}", out.join("steps.csv").display()))?;
    write_json(&out.join("summary.json"), &summary)?;
    if outputs.plots {
        picture(&summary, &log, &features_xy(&landmarks), estimate, odometry, truth)
            .write_png(&out.join("map.png"), 1400)?;
    }
    Ok(RbFinished { summary, out: out.to_path_buf() })
}

fn features_xy(landmarks: &[LandmarkOut]) -> Vec<(Vector2<f64>, Matrix2<f64>)> {
    landmarks
        .iter()
        .map(|l| {
            (
                Vector2::new(l.x, l.y),
                Matrix2::new(l.cov[0][0], l.cov[0][1], l.cov[1][0], l.cov[1][1]),
            )
        })
        .collect()
}

/// The map picture: landmark ellipses (3σ), trajectories, true landmarks as grey crosses.
fn picture(
    s: &RbSummary,
    log: &RbLog,
    landmarks: &[(Vector2<f64>, Matrix2<f64>)],
    estimate: Vec<Pose2>,
    odometry: Vec<Pose2>,
    reference: Vec<Pose2>,
) -> MapPicture {
    let d = 0.15;
    let walls = log
        .landmarks
        .iter()
        .flat_map(|(_, p)| {
            [
                [p + Vector2::new(-d, 0.0), p + Vector2::new(d, 0.0)],
                [p + Vector2::new(0.0, -d), p + Vector2::new(0.0, d)],
            ]
        })
        .collect();
    let mut sub = format!(
        "{} steps, {} landmarks, state {}, step ms p50 {:.3} p95 {:.3}",
        s.steps, s.landmarks, s.state_dim, s.step_ms.p50, s.step_ms.p95
    );
    if let Some(a) = s.ate_rmse {
        let _ = write!(
            sub,
            "; ATE {a:.3} m (odometry {:.3} m)",
            s.odometry_ate_rmse.unwrap_or(f64::NAN)
        );
    }
    if let Some(n) = s.anees {
        let _ = write!(sub, "; ANEES {n:.2}");
    }
    MapPicture {
        title: format!("{}: {} + {}", s.input, s.estimator, s.associator),
        subtitle: sub,
        segments: Vec::new(),
        walls,
        estimate,
        odometry,
        reference,
        ellipses: landmarks.to_vec(),
        sigma: 3.0,
        labels: Labels::LANDMARKS,
    }
}

/// `cargo xtask run --input FILE.rblog ...`.
pub(crate) fn run(args: &RunArgs, path: &Path) -> Result<()> {
    let estimator = args.estimator.as_deref().unwrap_or("ekf");
    let assoc = args.assoc.as_deref().unwrap_or("known");
    let stem =
        path.file_stem().map_or_else(|| "rblog".into(), |s| s.to_string_lossy().into_owned());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| workspace_target("run").join(format!("{stem}-{estimator}-{assoc}")));
    let outputs =
        RbOutputs { plots: !args.no_plots, mcap: !args.no_mcap, max_steps: args.max_scans };
    let f = execute(path, estimator, assoc, &out, outputs)?;
    let s = &f.summary;
    println!("{} with {} + {}", s.input, s.estimator, s.associator);
    println!(
        "  steps {}, landmarks {} ({} seen), state dim {}, observations {}, paired {} ({} wrong), added {}",
        s.steps,
        s.landmarks,
        s.landmarks_seen,
        s.state_dim,
        s.observations,
        s.paired,
        s.wrong_pairings,
        s.added
    );
    println!(
        "  step ms p50 {:.4} p95 {:.4} max {:.4} mean {:.4}; total {:.3} s",
        s.step_ms.p50, s.step_ms.p95, s.step_ms.max, s.step_ms.mean, s.total_s
    );
    let opt = |v: Option<f64>| v.map_or_else(|| "n/a".into(), |v| format!("{v:.4}"));
    println!(
        "  final position error {} m, ATE {} m (odometry {} m), ANEES {}",
        opt(s.final_pos_err),
        opt(s.ate_rmse),
        opt(s.odometry_ate_rmse),
        opt(s.anees)
    );
    println!("  wrote {}", f.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_io::rblog::read_rblog_from;

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/rb/small-seed1.rblog")
    }

    /// The fixture's configuration: one lap of the standard field with 60 landmarks.
    fn fixture_args(out: PathBuf) -> RbSimArgs {
        RbSimArgs { out, seed: 1, laps: Some(1), landmarks: Some(60) }
    }

    #[test]
    fn the_fixture_is_what_the_simulator_writes() {
        // Regenerate with `cargo xtask rbsim --out fixtures/rb/small-seed1.rblog --laps 1
        // --landmarks 60`.
        let dir = std::env::temp_dir().join(format!("segslam-rbsim-{}", std::process::id()));
        let path = dir.join("small.rblog");
        sim(&fixture_args(path.clone())).expect("writes");
        let written = std::fs::read(&path).expect("read back");
        let fixture = std::fs::read(fixture()).expect("fixture present");
        assert!(written == fixture, "the simulator no longer writes the fixture's bytes");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn every_associator_runs_the_fixture_and_writes_the_outputs() {
        let dir = std::env::temp_dir().join(format!("segslam-rbrun-{}", std::process::id()));
        let log = read_rblog_from(
            std::fs::read(fixture()).expect("fixture").as_slice(),
            Path::new("fixture"),
        )
        .expect("reads");
        for assoc in ["known", "nn", "jcbb"] {
            let out = dir.join(assoc);
            let outputs =
                RbOutputs { plots: assoc == "known", mcap: assoc == "known", max_steps: None };
            let f = execute(&fixture(), "ekf", assoc, &out, outputs).expect("runs");
            let s = &f.summary;
            assert_eq!(s.steps, log.steps.len());
            assert_eq!(s.state_dim, 3 + 2 * s.landmarks);
            assert!(
                s.landmarks >= s.landmarks_seen && s.landmarks <= s.landmarks_seen + 5,
                "{assoc}: {s:?}"
            );
            assert!(s.wrong_pairings * 200 <= s.paired, "{assoc}: {s:?}");
            let err = s.final_pos_err.expect("truth");
            assert!(err < 0.3, "{assoc}: final error {err}");
            let ate = s.ate_rmse.expect("truth");
            assert!(ate < s.odometry_ate_rmse.expect("truth"), "{assoc}: SLAM beats odometry");
            let anees = s.anees.expect("truth");
            assert!(anees > 0.5 && anees < 10.0, "{assoc}: ANEES {anees}");
            for file in [
                "trajectory.tum",
                "odometry.tum",
                "reference.tum",
                "landmarks.json",
                "steps.csv",
                "summary.json",
            ] {
                assert!(out.join(file).is_file(), "{assoc}: {file} missing");
            }
            let back = segslam_io::tum::read_tum(out.join("trajectory.tum")).expect("tum");
            assert_eq!(back.len(), s.steps);
        }
        assert!(dir.join("known/map.png").is_file());
        let mcap = segslam_io::mcap::McapRun::read(
            dir.join("known/run.mcap"),
            segslam_io::mcap::McapReadConfig::default(),
        )
        .expect("run.mcap reads back");
        assert_eq!(mcap.estimates.len(), log.steps.len());
        let short = RbOutputs { plots: false, mcap: false, max_steps: Some(100) };
        let f = execute(&fixture(), "ekf", "known", &dir.join("short"), short).expect("runs");
        assert_eq!(f.summary.steps, 100);
        let e = execute(&fixture(), "ekf-shape", "known", &dir.join("x"), short);
        assert!(e.is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
