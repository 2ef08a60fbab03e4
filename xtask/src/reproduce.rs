//! `cargo xtask reproduce <fig1|fig2|fig3|fig4|fig6|fig7|all>`: the paper's Section 2
//! inconsistency study (Rodriguez-Losada et al. 2007, Figs. 1-7), rerun with the workspace's
//! estimators on the scenarios of `segslam_sim::consistency`.
//!
//! For each figure: `<out>/<fig>.json` (every plotted series and the statistics over the
//! Monte Carlo runs), `<out>/<fig>.png` and `<out>/<fig>.svg`. `all` also writes
//! `<out>/summary.json` (the numbers `docs/experiments.md` quotes) and `<out>/run_info.json`
//! (host, git revision, time, wall time: the only output that is not the same bytes for the
//! same seed).
//!
//! The experiments themselves are library code (estimators, scenarios, NEES); this module
//! only loops over parameters and runs, and writes files.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use clap::{Args, ValueEnum};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    DeadReckoning, EkfConfig, Estimator, GlobalEkf, LocalEkf, MeasurementForm, StepInput,
};
use segslam_eval::nees::{MonteCarloNees, median, pose_nees, single_run_bound};
use segslam_geometry::{Gaussian, Pose2};
use segslam_sim::consistency::{
    MovingConfig, NormalisedNoise, ScenarioRun, Sensor, StaticConfig, fit_hyperbolic_law,
    max_relative_spread, moving_robot, static_robot,
};
use serde_json::{Value, json};

use crate::plot::{Figure, Panel, Series, Style};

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
    let default = || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/segslam/reproduce");
    let out = args.out.clone().unwrap_or_else(default);
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let out = &out.canonicalize().unwrap_or(out);
    let want = |w: Which| args.figure == w || args.figure == Which::All;
    let mut summary = serde_json::Map::new();
    summary.insert("seed".into(), json!(args.seed));
    summary.insert("runs".into(), json!(args.runs));

    if want(Which::Fig1) || want(Which::Fig2) || want(Which::Fig3) || want(Which::Fig4) {
        let st = StaticStudy::compute(&sizes)?;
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
        let mv = MovingStudy::compute(&sizes)?;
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
    if args.figure == Which::All {
        write_json(&out.join("summary.json"), &Value::Object(summary))?;
    }
    let wall = start.elapsed().as_secs_f64();
    write_json(&out.join("run_info.json"), &run_info(args, wall))?;
    println!(
        "reproduce {:?}: {} run(s), seed {}, wrote {} in {wall:.2} s",
        args.figure,
        args.runs,
        args.seed,
        out.display()
    );
    Ok(())
}

fn write_json(path: &Path, value: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Writes `<fig>.json` (series and statistics), `<fig>.png` and `<fig>.svg`.
fn emit(out: &Path, fig: &Figure, stats: &Value) -> Result<()> {
    let value = json!({ "figure": fig, "stats": stats });
    write_json(&out.join(format!("{}.json", fig.name)), &value)?;
    crate::plot::write(fig, out)?;
    println!("  {}: {}", fig.name, fig.title);
    Ok(())
}

fn run_info(args: &ReproduceArgs, wall: f64) -> Value {
    let git = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    let host = std::fs::read_to_string("/etc/hostname").ok().map(|h| h.trim().to_string());
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    json!({
        "task": "reproduce",
        "figure": format!("{:?}", args.figure),
        "runs": args.runs,
        "seed": args.seed,
        "git_revision": git,
        "host": host,
        "unix_time": now,
        "wall_seconds": wall,
        "release": !cfg!(debug_assertions),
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

fn config(form: MeasurementForm) -> EkfConfig {
    EkfConfig { measurement: form, ..EkfConfig::paper() }
}

fn steps_axis(n: usize) -> Vec<f64> {
    (0..n).map(|k| k as f64).collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn fmt_p0(p0: f64) -> String {
    format!("P0 = {p0:.3}")
}

// ---------------------------------------------------------------------------------------------
// Static robot (Section 2.3.1, Figs. 1-4)

/// Heading estimate and variance of a static run, index 0 = before the first observation.
#[derive(Debug, Clone)]
struct StaticTrace {
    theta: Vec<f64>,
    var: Vec<f64>,
}

fn static_trace(
    cfg: &StaticConfig,
    noise: &NormalisedNoise,
    form: MeasurementForm,
) -> Result<StaticTrace> {
    let run = static_robot(cfg, noise)?;
    let mut ekf = GlobalEkf::new(config(form), &run.initial())?;
    let tr = trace(&mut ekf, &run)?;
    Ok(StaticTrace {
        theta: tr.iter().map(|g| g.mean.theta).collect(),
        var: tr.iter().map(|g| g.cov[(2, 2)]).collect(),
    })
}

/// EKF updates (not initialisations) after `obs` observations with re-initialisation every
/// `n`: observation 1, n + 1, 2n + 1, ... initialise.
fn updates_after(obs: usize, n: usize) -> usize {
    obs - obs.div_ceil(n)
}

const REINIT_EVERY: usize = 3;
const FIG_P0: f64 = 0.01;

/// Every static run of the study, on one noise sequence per run.
struct StaticStudy {
    sizes: Sizes,
    /// `[run][p0]`, Sensor1, landmark (1, 1, 0).
    by_p0: Vec<Vec<StaticTrace>>,
    /// `[run][sensor]`, P0 = 0.01, landmark (1, 1, 0), normalised noise.
    by_sensor: Vec<Vec<StaticTrace>>,
    /// `[run][sensor]`, the same noise values for every sensor (drawn with Sensor1's R).
    by_sensor_same_noise: Vec<Vec<StaticTrace>>,
    /// `[run][landmark]`, P0 = 0.01, Sensor1.
    by_landmark: Vec<Vec<StaticTrace>>,
    /// `[run][p0][sensor * 3 + landmark]` with re-initialisation every 3 observations.
    reinit: Vec<Vec<Vec<StaticTrace>>>,
    /// The implicit and explicit forms on the Fig. 1 setting, P0 = 0.01, `[run]`.
    explicit_fig1: Vec<StaticTrace>,
    /// The three-step analysis (Eqs. 22-26) of run 0.
    three_step: Value,
    /// `[run][sensor]` re-initialised, P0 = 0.01, landmark (1, 1, 0), the same (Sensor1)
    /// noise values for every sensor.
    reinit_same_noise: Vec<Vec<StaticTrace>>,
    /// Per run, the difference of the angular noise of observations 2 and 1 (rad): what moves
    /// the feature at step 2.
    angle_noise_step2: Vec<f64>,
}

impl StaticStudy {
    fn compute(sizes: &Sizes) -> Result<Self> {
        let base = StaticConfig { steps: sizes.static_steps, ..StaticConfig::paper() };
        let form = MeasurementForm::Implicit;
        let mut s = Self {
            sizes: *sizes,
            by_p0: Vec::new(),
            by_sensor: Vec::new(),
            by_sensor_same_noise: Vec::new(),
            by_landmark: Vec::new(),
            reinit: Vec::new(),
            explicit_fig1: Vec::new(),
            three_step: Value::Null,
            reinit_same_noise: Vec::new(),
            angle_noise_step2: Vec::new(),
        };
        for r in 0..sizes.runs {
            let noise = NormalisedNoise::draw(sizes.seed, r as u64, sizes.static_steps);
            s.by_p0.push(
                StaticConfig::P0S
                    .iter()
                    .map(|&p0| static_trace(&StaticConfig { p0, ..base }, &noise, form))
                    .collect::<Result<_>>()?,
            );
            s.by_sensor.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        static_trace(&StaticConfig { r: sen.variance(), ..base }, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            s.by_sensor_same_noise.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        let cfg = StaticConfig {
                            r: sen.variance(),
                            noise_r: Some(Sensor::Sensor1.variance()),
                            ..base
                        };
                        static_trace(&cfg, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            s.by_landmark.push(
                StaticConfig::landmarks()
                    .iter()
                    .map(|&landmark| static_trace(&StaticConfig { landmark, ..base }, &noise, form))
                    .collect::<Result<_>>()?,
            );
            let mut per_p0 = Vec::new();
            for &p0 in &StaticConfig::P0S {
                let mut combos = Vec::new();
                for sen in Sensor::ALL {
                    for landmark in StaticConfig::landmarks() {
                        let cfg = StaticConfig {
                            p0,
                            r: sen.variance(),
                            landmark,
                            reinit_every: Some(REINIT_EVERY),
                            ..base
                        };
                        combos.push(static_trace(&cfg, &noise, form)?);
                    }
                }
                per_p0.push(combos);
            }
            s.reinit.push(per_p0);
            s.explicit_fig1.push(static_trace(&base, &noise, MeasurementForm::Explicit)?);
            s.reinit_same_noise.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        let cfg = StaticConfig {
                            r: sen.variance(),
                            noise_r: Some(Sensor::Sensor1.variance()),
                            reinit_every: Some(REINIT_EVERY),
                            ..base
                        };
                        static_trace(&cfg, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            let sigma = base.r.sqrt();
            s.angle_noise_step2
                .push(sigma * (noise.observations[1][0][2] - noise.observations[0][0][2]));
        }
        s.three_step =
            three_step(&base, &NormalisedNoise::draw(sizes.seed, 0, sizes.static_steps))?;
        Ok(s)
    }

    fn angle_cov_panels(
        &self,
        traces: &[StaticTrace],
        labels: &[String],
        suffix: &str,
    ) -> [Panel; 2] {
        let x = steps_axis(self.sizes.static_steps + 1);
        let angle = traces
            .iter()
            .zip(labels)
            .map(|(t, l)| Series::line(l.clone(), x.clone(), t.theta.clone()))
            .collect();
        let cov = traces
            .iter()
            .zip(labels)
            .map(|(t, l)| Series::line(l.clone(), x.clone(), t.var.clone()))
            .collect();
        [
            Panel::new(&format!("Robot angle{suffix}"), "Time step", "Angle (rad)", angle),
            Panel::new(
                &format!("Robot angular covariance{suffix}"),
                "Time step",
                "Covariance (rad²)",
                cov,
            ),
        ]
    }

    fn fig1(&self) -> Figure {
        let labels: Vec<String> = StaticConfig::P0S.iter().map(|&p| fmt_p0(p)).collect();
        Figure {
            name: "fig1".into(),
            title: "Fig. 1: static robot, initial angle covariance P0 (Sensor1, landmark (1,1,0), run 0)".into(),
            rows: 1,
            cols: 2,
            panels: self.angle_cov_panels(&self.by_p0[0], &labels, "").into(),
            panel_size: None,
        }
    }

    /// Final variance and relative drop `1 − P(end)/P0`, mean over runs, per parameter.
    fn drops(
        &self,
        traces: &[Vec<StaticTrace>],
        p0: impl Fn(usize) -> f64,
        n: usize,
    ) -> Vec<Value> {
        (0..n)
            .map(|i| {
                let finals: Vec<f64> =
                    traces.iter().map(|run| *run[i].var.last().unwrap_or(&f64::NAN)).collect();
                let thetas: Vec<f64> = traces
                    .iter()
                    .map(|run| run[i].theta.last().unwrap_or(&f64::NAN).abs())
                    .collect();
                let drop: Vec<f64> = finals
                    .iter()
                    .map(|v| if p0(i) > 0.0 { 1.0 - v / p0(i) } else { 0.0 })
                    .collect();
                json!({
                    "p0": p0(i),
                    "final_var_mean": mean(&finals),
                    "relative_drop_mean": mean(&drop),
                    "relative_drop_min": drop.iter().copied().fold(f64::INFINITY, f64::min),
                    "relative_drop_max": drop.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    "final_abs_angle_mean": mean(&thetas),
                })
            })
            .collect()
    }

    fn fig1_stats(&self) -> Value {
        let rows = self.drops(&self.by_p0, |i| StaticConfig::P0S[i], StaticConfig::P0S.len());
        let explicit: Vec<f64> = self
            .explicit_fig1
            .iter()
            .map(|t| 1.0 - t.var.last().unwrap_or(&f64::NAN) / FIG_P0)
            .collect();
        json!({ "by_p0": rows, "explicit_form_p0_0.01_relative_drop_mean": mean(&explicit), "runs": self.sizes.runs })
    }

    fn fig2(&self) -> Figure {
        let labels: Vec<String> = Sensor::ALL
            .iter()
            .map(|s| format!("{} (R = {:.1e})", s.name(), s.variance()))
            .collect();
        let mut panels: Vec<Panel> =
            self.angle_cov_panels(&self.by_sensor[0], &labels, ", noise drawn with each R").into();
        panels.extend(self.angle_cov_panels(
            &self.by_sensor_same_noise[0],
            &labels,
            ", the same (Sensor1) noise for all",
        ));
        Figure {
            name: "fig2".into(),
            title: "Fig. 2: static robot, sensor accuracy (P0 = 0.01, landmark (1,1,0), run 0)"
                .into(),
            rows: 2,
            cols: 2,
            panels,
            panel_size: None,
        }
    }

    fn fig2_stats(&self) -> Value {
        let names: Vec<&str> = Sensor::ALL.iter().map(|s| s.name()).collect();
        json!({
            "sensors": names,
            "normalised_noise": self.drops(&self.by_sensor, |_| FIG_P0, 3),
            "same_noise_values_sensor1": self.drops(&self.by_sensor_same_noise, |_| FIG_P0, 3),
            "runs": self.sizes.runs,
        })
    }

    fn fig3(&self) -> Figure {
        let labels: Vec<String> =
            StaticConfig::landmarks().iter().map(|l| format!("z = [{} {} 0]", l.x, l.y)).collect();
        Figure {
            name: "fig3".into(),
            title: "Fig. 3: static robot, landmark position (P0 = 0.01, Sensor1, run 0)".into(),
            rows: 1,
            cols: 2,
            panels: self.angle_cov_panels(&self.by_landmark[0], &labels, "").into(),
            panel_size: None,
        }
    }

    fn fig3_stats(&self) -> Value {
        json!({ "landmarks": [[1, 1, 0], [2, 2, 0], [3, 3, 0]], "by_landmark": self.drops(&self.by_landmark, |_| FIG_P0, 3), "runs": self.sizes.runs })
    }

    /// Hyperbolic-law fits `(c, max_rel_error)`: `[run][p0 index > 0]` for the sensor x
    /// landmark combination `combo` (0 is Sensor1 at (1, 1, 0), Fig. 4's setting).
    fn fits(&self, combo: usize) -> Result<Vec<Vec<(f64, f64)>>> {
        let mut out = Vec::new();
        for run in &self.reinit {
            let mut row = Vec::new();
            for (i, &p0) in StaticConfig::P0S.iter().enumerate().skip(1) {
                let t = &run[i][combo];
                let samples: Vec<(f64, f64)> = t
                    .var
                    .iter()
                    .enumerate()
                    .map(|(obs, &v)| (updates_after(obs, REINIT_EVERY) as f64, v))
                    .collect();
                let fit = fit_hyperbolic_law(p0, &samples)?;
                row.push((fit.c, fit.max_rel_error));
            }
            out.push(row);
        }
        Ok(out)
    }

    /// The mean `c` over runs and P0 for a combination.
    fn c_mean(&self, combo: usize) -> Result<f64> {
        let all: Vec<f64> = self.fits(combo)?.iter().flatten().map(|f| f.0).collect();
        Ok(mean(&all))
    }

    /// The largest relative spread of the re-initialised variance sequences over the
    /// combinations that `group` puts together (sensor x landmark index `3 s + l`), for each
    /// run and P0 > 0.
    fn reinit_spread(&self, group: &dyn Fn(usize) -> usize) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for run in &self.reinit {
            for combos in run.iter().skip(1) {
                for g in 0..9 {
                    let seqs: Vec<&[f64]> = (0..9)
                        .filter(|&c| group(c) == g)
                        .map(|c| combos[c].var.as_slice())
                        .collect();
                    if seqs.len() >= 2 {
                        worst = worst.max(max_relative_spread(&seqs)?);
                    }
                }
            }
        }
        Ok(worst)
    }

    /// Across all 9 sensor x landmark combinations.
    fn spread_all(&self) -> Result<f64> {
        self.reinit_spread(&|_| 0)
    }

    /// Across the 3 sensors, landmark fixed.
    fn spread_sensors(&self) -> Result<f64> {
        self.reinit_spread(&|c| c % 3)
    }

    /// Across the 3 landmarks, sensor fixed.
    fn spread_landmarks(&self) -> Result<f64> {
        self.reinit_spread(&|c| c / 3)
    }

    /// The spread across sensors of the re-initialised sequences fed the same noise values.
    fn spread_sensors_same_noise(&self) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for run in &self.reinit_same_noise {
            let seqs: Vec<&[f64]> = run.iter().map(|t| t.var.as_slice()).collect();
            worst = worst.max(max_relative_spread(&seqs)?);
        }
        Ok(worst)
    }

    /// The drop of the heading variance at the third observation (the first inconsistent
    /// update) per landmark, with the angular noise difference that moved the feature.
    fn step3_by_landmark(&self) -> Value {
        let rows: Vec<Value> = self
            .by_landmark
            .iter()
            .zip(&self.angle_noise_step2)
            .enumerate()
            .map(|(r, (run, dtheta))| {
                let drops: Vec<f64> =
                    run.iter().map(|t| FIG_P0 - t.var[3.min(t.var.len() - 1)]).collect();
                json!({ "run": r, "angle_noise_difference": dtheta, "drop_at_step3": drops })
            })
            .collect();
        let mean_drop: Vec<f64> = (0..3)
            .map(|l| {
                mean(&self.by_landmark.iter().map(|run| FIG_P0 - run[l].var[3]).collect::<Vec<_>>())
            })
            .collect();
        json!({ "landmarks": ["(1,1,0)", "(2,2,0)", "(3,3,0)"], "mean_drop_at_step3": mean_drop, "runs": rows })
    }

    /// The same spread without re-initialisation, across sensors and landmarks, for
    /// comparison (Figs. 2-3 against Fig. 4).
    fn plain_spread(&self) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for (a, b) in self.by_sensor.iter().zip(&self.by_landmark) {
            let seqs: Vec<&[f64]> = a.iter().chain(b).map(|t| t.var.as_slice()).collect();
            worst = worst.max(max_relative_spread(&seqs)?);
        }
        Ok(worst)
    }

    fn fig4(&self) -> Figure {
        let n = self.sizes.static_steps + 1;
        let x = steps_axis(n);
        let p0_index = StaticConfig::P0S.len() - 1;
        let mut series = Vec::new();
        let mut i = 0;
        for s in 0..Sensor::ALL.len() {
            for (l, lm) in StaticConfig::landmarks().iter().enumerate() {
                let t = &self.reinit[0][p0_index][i];
                // One colour and one legend entry per landmark: the three sensors overlap.
                let label = if s == 0 {
                    format!("Actual, z = [{} {} 0], Sensor1-3", lm.x, lm.y)
                } else {
                    String::new()
                };
                series.push(Series::line(label, x.clone(), t.var.clone()).colour(l));
                i += 1;
            }
        }
        let c = self.c_mean(0).unwrap_or(f64::NAN);
        let law: Vec<f64> = (0..n)
            .map(|obs| FIG_P0 / (1.0 + c * updates_after(obs, REINIT_EVERY) as f64 * FIG_P0))
            .collect();
        series.push(
            Series::line(
                format!("P0 / (1 + c k P0), c = {c:.3} per update (fit to z = [1 1 0])"),
                x.clone(),
                law,
            )
            .styled(Style::Dashed)
            .colour(6),
        );
        let paper: Vec<f64> = (0..n).map(|k| 3.0 / (k as f64 + 3.0 / FIG_P0)).collect();
        series.push(
            Series::line("paper's Eq. 27 read as 3 / (k + 3 / P0), k = time step", x, paper)
                .styled(Style::Dashed)
                .colour(7),
        );
        Figure {
            name: "fig4".into(),
            title: "Fig. 4: re-initialisation every 3 observations (P0 = 0.01, run 0)".into(),
            rows: 1,
            cols: 1,
            panel_size: Some((1000, 600)),
            panels: vec![
                Panel::new("Robot angular covariance", "Time step", "Covariance (rad²)", series)
                    .y_range(0.0, 0.0145),
            ],
        }
    }

    fn fig4_stats(&self) -> Result<Value> {
        let fits = self.fits(0)?;
        let cs: Vec<f64> = fits.iter().flatten().map(|f| f.0).collect();
        let c = mean(&cs);
        let sd = (cs.iter().map(|v| (v - c).powi(2)).sum::<f64>()
            / cs.len().max(2).saturating_sub(1) as f64)
            .sqrt();
        let by_p0: Vec<Value> = StaticConfig::P0S
            .iter()
            .enumerate()
            .skip(1)
            .map(|(i, &p0)| {
                let col: Vec<f64> = fits.iter().map(|r| r[i - 1].0).collect();
                let err: Vec<f64> = fits.iter().map(|r| r[i - 1].1).collect();
                json!({ "p0": p0, "c_mean": mean(&col), "max_rel_error_mean": mean(&err) })
            })
            .collect();
        let mut by_combo = Vec::new();
        let mut i = 0;
        for sen in Sensor::ALL {
            for lm in StaticConfig::landmarks() {
                by_combo.push(json!({ "sensor": sen.name(), "landmark": [lm.x, lm.y, lm.theta], "c_per_update_mean": self.c_mean(i)? }));
                i += 1;
            }
        }
        Ok(json!({
            "law": "P(k) = P0 / (1 + c k P0), k = EKF updates (2 per 3 observations)",
            "setting": "Sensor1, landmark (1,1,0) unless said",
            "c_per_update_mean": c,
            "c_per_update_std_over_runs": sd,
            "c_per_update_min": cs.iter().copied().fold(f64::INFINITY, f64::min),
            "c_per_update_max": cs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            "c_per_time_step_mean": c * 2.0 / 3.0,
            "paper_eq27_reading": "P(k) = 3 / (k + 3 / P0), i.e. c = 1/3 per time step = 0.5 per update",
            "by_p0": by_p0,
            "c_by_sensor_and_landmark": by_combo,
            "max_rel_spread_all": self.spread_all()?,
            "max_rel_spread_across_sensors": self.spread_sensors()?,
            "max_rel_spread_across_landmarks": self.spread_landmarks()?,
            "max_rel_spread_without_reinit": self.plain_spread()?,
            "max_rel_spread_across_sensors_same_noise_values": self.spread_sensors_same_noise()?,
            "step3_drop_by_landmark": self.step3_by_landmark(),
            "runs": self.sizes.runs,
        }))
    }

    fn summary(&self) -> Result<Vec<(String, Value)>> {
        let mut zero: f64 = 0.0;
        for run in self.by_p0.iter() {
            let t = &run[0];
            for k in 0..t.theta.len() {
                zero = zero.max((t.theta[k] - t.theta[0]).abs()).max((t.var[k] - t.var[0]).abs());
            }
        }
        let fits = self.fits(0)?;
        let err: Vec<f64> = fits.iter().flatten().map(|f| f.1).collect();
        let drop = |set: &[Vec<StaticTrace>], i: usize, p0: f64| -> f64 {
            mean(
                &set.iter()
                    .map(|r| 1.0 - r[i].var.last().unwrap_or(&f64::NAN) / p0)
                    .collect::<Vec<_>>(),
            )
        };
        let by_p0: Vec<f64> = (1..StaticConfig::P0S.len())
            .map(|i| drop(&self.by_p0, i, StaticConfig::P0S[i]))
            .collect();
        let by_sensor: Vec<f64> = (0..3).map(|i| drop(&self.by_sensor, i, FIG_P0)).collect();
        let by_sensor_same: Vec<f64> =
            (0..3).map(|i| drop(&self.by_sensor_same_noise, i, FIG_P0)).collect();
        let by_landmark: Vec<f64> = (0..3).map(|i| drop(&self.by_landmark, i, FIG_P0)).collect();
        // With all x, y certain, the heading drops only because of the static-robot updates;
        // the zero-P0 runs also include every sensor and landmark.
        Ok(vec![
            (
                "static_plain".into(),
                json!({
                    "zero_p0_max_change": zero,
                    "relative_drop_by_p0": { "p0": &StaticConfig::P0S[1..], "mean": by_p0 },
                    "relative_drop_by_sensor": { "sensors": ["Sensor1", "Sensor2", "Sensor3"], "normalised_noise": by_sensor, "same_noise_values": by_sensor_same },
                    "relative_drop_by_landmark": { "landmarks": ["(1,1,0)", "(2,2,0)", "(3,3,0)"], "mean": by_landmark },
                }),
            ),
            (
                "static_reinit".into(),
                json!({
                    "c_per_update": self.c_mean(0)?,
                    "c_per_time_step": self.c_mean(0)? * 2.0 / 3.0,
                    "c_per_update_landmark_2_2": self.c_mean(1)?,
                    "c_per_update_landmark_3_3": self.c_mean(2)?,
                    "fit_max_rel_error_mean": mean(&err),
                    "max_rel_spread": self.spread_all()?,
                    "max_rel_spread_across_sensors": self.spread_sensors()?,
                    "max_rel_spread_across_landmarks": self.spread_landmarks()?,
                    "max_rel_spread_without_reinit": self.plain_spread()?,
                    "max_rel_spread_across_sensors_same_noise_values": self.spread_sensors_same_noise()?,
                }),
            ),
            ("three_step".into(), self.three_step.clone()),
            ("step3_drop_by_landmark".into(), self.step3_by_landmark()),
        ])
    }
}

/// The three-step inconsistency of Eqs. 22-26 on one run: the robot-feature correlations in
/// the paper's additive world coordinates after each of the first three observations.
fn three_step(base: &StaticConfig, noise: &NormalisedNoise) -> Result<Value> {
    let run = static_robot(base, noise)?;
    let mut ekf = GlobalEkf::new(EkfConfig::paper(), &run.initial())?;
    let mut rows = Vec::new();
    let mut prev_var = base.p0;
    let mut prev_cross: Option<nalgebra::Matrix3<f64>> = None;
    for (k, s) in run.steps.iter().take(3).enumerate() {
        // Eq. 20: the heading row of the gain this update is about to use.
        let gain = match ekf.features().first() {
            Some(f) => Some(ekf.robot_gain(&s.observations[0], f.id)?.row(2).norm()),
            None => None,
        };
        ekf.update(&s.observations, &KnownCorrespondences)?;
        let c = additive_joint(&ekf)?;
        let f = ekf.features()[0].world_from_feature;
        let (p_tr, p_tr_xf, p_tr_yf, p_tr_tf) = (c[(2, 2)], c[(2, 3)], c[(2, 4)], c[(2, 5)]);
        let p = ekf.covariance();
        let (_, off, _) = ekf.layout()[0];
        let cross = nalgebra::Matrix3::from_fn(|i, j| p[(i, off + j)]);
        rows.push(json!({
            "observation": k + 1,
            "heading": ekf.robot().mean.theta,
            "P_thetaR": p_tr,
            "P_thetaR_change": p_tr - prev_var,
            "heading_gain_row_norm_before_update": gain,
            "robot_feature_cross_cov_change": prev_cross.map(|pc| (cross - pc).amax()),
            // Eq. 23, in the paper's additive coordinates at the current estimate.
            "eq23_P_thetaR_thetaF_minus_P_thetaR": p_tr_tf - p_tr,
            "eq23_x_residual": p_tr_xf + f.y * p_tr_tf,
            "eq23_y_residual": p_tr_yf - f.x * p_tr_tf,
            "feature_estimate": [f.x, f.y, f.theta],
        }));
        prev_var = p_tr;
        prev_cross = Some(cross);
    }
    Ok(json!({
        "setting": "P0 = 0.01, Sensor1, landmark (1,1,0), run 0, implicit form",
        "steps": rows,
    }))
}

/// The joint covariance of robot and (the first) feature in additive world coordinates,
/// `T P Tᵀ` with `T = diag(J2⊕{x̂_R}, J2⊕{x̂_F})` (oriented point: full 3 dof).
fn additive_joint(ekf: &GlobalEkf) -> Result<nalgebra::Matrix6<f64>> {
    let p = ekf.covariance();
    let layout = ekf.layout();
    let &(_, offset, kind) = layout.first().ok_or_else(|| anyhow!("no feature"))?;
    if kind.dof() != 3 {
        return Err(anyhow!("the three-step analysis needs an oriented point"));
    }
    let idx = |i: usize| if i < 3 { i } else { offset + i - 3 };
    let m = nalgebra::Matrix6::from_fn(|i, j| p[(idx(i), idx(j))]);
    let mut t = nalgebra::Matrix6::zeros();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&ekf.robot().mean.j_compose_wrt_second());
    t.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&ekf.features()[0].world_from_feature.j_compose_wrt_second());
    Ok(t * m * t.transpose())
}

// ---------------------------------------------------------------------------------------------
// Moving robot (Section 2.3.2, Figs. 6-7)

/// The estimators of the moving experiment, in the paper's order.
const MOVING: [&str; 3] = ["odometry", "global_ekf", "local_ekf"];

fn moving_estimator(
    name: &str,
    form: MeasurementForm,
    initial: &Gaussian<Pose2>,
) -> Result<Box<dyn Estimator>> {
    Ok(match name {
        "odometry" => Box::new(DeadReckoning::new(initial)?),
        "global_ekf" => Box::new(GlobalEkf::new(config(form), initial)?),
        "local_ekf" => Box::new(LocalEkf::new(config(form), initial)?),
        other => return Err(anyhow!("unknown estimator {other}")),
    })
}

/// One estimator's run: the robot after every step (index 0 = after the first observation,
/// before any motion), and the pose NEES of steps 1..
struct MovingTrace {
    robot: Vec<Gaussian<Pose2>>,
    nees: Vec<f64>,
}

struct MovingStudy {
    sizes: Sizes,
    /// Truth of run 0.
    truth: Vec<Pose2>,
    /// `[form][estimator][run]`.
    traces: [Vec<Vec<MovingTrace>>; 2],
}

fn form_index(form: MeasurementForm) -> usize {
    match form {
        // Range-bearing applies to point observations only: the implicit form here.
        MeasurementForm::Implicit | MeasurementForm::RangeBearing => 0,
        MeasurementForm::Explicit => 1,
    }
}

impl MovingStudy {
    fn compute(sizes: &Sizes) -> Result<Self> {
        let cfg = MovingConfig { steps: sizes.moving_steps, ..MovingConfig::paper() };
        let mut traces: [Vec<Vec<MovingTrace>>; 2] =
            [(0..3).map(|_| Vec::new()).collect(), (0..3).map(|_| Vec::new()).collect()];
        let mut truth = Vec::new();
        for r in 0..sizes.runs {
            let noise = NormalisedNoise::draw(sizes.seed, r as u64, sizes.moving_steps + 1);
            let run = moving_robot(&cfg, &noise)?;
            if r == 0 {
                truth = run.steps.iter().map(|s| s.truth).collect();
            }
            for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
                for (e, name) in MOVING.iter().enumerate() {
                    let mut est = moving_estimator(name, form, &run.initial())?;
                    let mut robot = trace(est.as_mut(), &run)?;
                    robot.remove(0);
                    let nees = robot
                        .iter()
                        .zip(&run.steps)
                        .skip(1)
                        .map(|(g, s)| pose_nees(g, &s.truth))
                        .collect::<Result<Vec<f64>, _>>()?;
                    traces[form_index(form)][e].push(MovingTrace { robot, nees });
                }
            }
        }
        Ok(Self { sizes: *sizes, truth, traces })
    }

    fn nees(&self, form: MeasurementForm, e: usize) -> Result<MonteCarloNees> {
        let runs: Vec<Vec<f64>> =
            self.traces[form_index(form)][e].iter().map(|t| t.nees.clone()).collect();
        Ok(MonteCarloNees::from_runs(&runs, 3, 0.95)?)
    }

    /// Mean over runs of a covariance entry per step.
    fn mean_cov(&self, form: MeasurementForm, e: usize, entry: usize) -> Vec<f64> {
        let runs = &self.traces[form_index(form)][e];
        (0..runs[0].robot.len())
            .map(|k| mean(&runs.iter().map(|t| t.robot[k].cov[(entry, entry)]).collect::<Vec<_>>()))
            .collect()
    }

    fn fig6(&self) -> Figure {
        let form = MeasurementForm::Implicit;
        let labels = ["Odometry", "Global EKF", "Local EKF"];
        let n = self.sizes.moving_steps + 1;
        let steps = steps_axis(n);
        let run0 = |e: usize| &self.traces[0][e][0].robot;
        let tx: Vec<f64> = self.truth.iter().map(|p| p.x).collect();
        let ty: Vec<f64> = self.truth.iter().map(|p| p.y).collect();
        let tt: Vec<f64> = self.truth.iter().map(|p| p.theta).collect();
        let mut traj = vec![Series::line("Actual", tx.clone(), ty).colour(6)];
        let mut angle = vec![Series::line("Actual", tx, tt).colour(6)];
        let (mut cx, mut cy, mut ca, mut ca_mean) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (e, label) in labels.iter().enumerate() {
            let r = run0(e);
            let xs: Vec<f64> = r.iter().map(|g| g.mean.x).collect();
            let col =
                |f: &dyn Fn(&Gaussian<Pose2>) -> f64| -> Vec<f64> { r.iter().map(f).collect() };
            traj.push(Series::line(*label, xs.clone(), col(&|g| g.mean.y)).colour(e));
            angle.push(Series::line(*label, xs, col(&|g| g.mean.theta)).colour(e));
            cx.push(Series::line(*label, steps.clone(), col(&|g| g.cov[(0, 0)])).colour(e));
            cy.push(Series::line(*label, steps.clone(), col(&|g| g.cov[(1, 1)])).colour(e));
            ca.push(Series::line(*label, steps.clone(), col(&|g| g.cov[(2, 2)])).colour(e));
            ca_mean.push(Series::line(*label, steps.clone(), self.mean_cov(form, e, 2)).colour(e));
        }
        Figure {
            name: "fig6".into(),
            title: format!(
                "Fig. 6: continuous exploration (run 0; bottom left: mean over {} runs)",
                self.sizes.runs
            ),
            rows: 3,
            cols: 2,
            panels: vec![
                Panel::new("Robot trajectory", "X (m)", "Y (m)", traj),
                Panel::new("Robot covariance X", "Time step", "CovX (m²)", cx),
                Panel::new("Robot angle", "X (m)", "Angle (rad)", angle),
                Panel::new("Robot covariance Y", "Time step", "CovY (m²)", cy),
                Panel::new(
                    "Robot angular covariance, mean over runs",
                    "Time step",
                    "CovAng (rad²)",
                    ca_mean,
                ),
                Panel::new("Robot angular covariance", "Time step", "CovAng (rad²)", ca),
            ],
            panel_size: None,
        }
    }

    fn fig6_stats(&self) -> Value {
        let form = MeasurementForm::Implicit;
        let n = self.sizes.moving_steps;
        let mut out = serde_json::Map::new();
        for (e, name) in MOVING.iter().enumerate() {
            let var = self.mean_cov(form, e, 2);
            let cy = self.mean_cov(form, e, 1);
            let half = var[n / 2];
            out.insert(
                (*name).into(),
                json!({
                    "angular_var_mean_at_step": { "250": var[n / 4], "500": half, "750": var[3 * n / 4], "1000": var[n] },
                    "angular_var_growth_second_half": var[n] / half,
                    "cov_y_mean_final": cy[n],
                    "final_abs_y_error_mean": mean(&self.traces[0][e].iter().map(|t| (t.robot[n].mean.y - self.truth[n].y).abs()).collect::<Vec<_>>()),
                }),
            );
        }
        out.insert("runs".into(), json!(self.sizes.runs));
        Value::Object(out)
    }

    fn fig7(&self, form: MeasurementForm) -> Result<Figure> {
        let labels = ["Odometry", "Global EKF", "Local EKF"];
        let steps: Vec<f64> = (1..=self.sizes.moving_steps).map(|k| k as f64).collect();
        let bound = single_run_bound(3, 0.95)?;
        let flat = |v: f64| vec![v; steps.len()];
        let mut single = Vec::new();
        let mut med = Vec::new();
        let mut band = None;
        for (e, label) in labels.iter().enumerate() {
            let run0 = self.traces[form_index(form)][e][0].nees.clone();
            single.push(Series::line(*label, steps.clone(), run0).colour(e));
            let mc = self.nees(form, e)?;
            band = Some(mc.median_band);
            med.push(Series::line(*label, steps.clone(), mc.median).colour(e));
        }
        single.push(
            Series::line("χ²(3, 0.95) = 7.81 (Eq. 30)", steps.clone(), flat(bound))
                .styled(Style::Dashed)
                .colour(6),
        );
        med.push(
            Series::line("χ²(3, 0.95) = 7.81", steps.clone(), flat(bound))
                .styled(Style::Dashed)
                .colour(6),
        );
        if let Some(b) = band {
            med.push(
                Series::line(
                    format!("95 % band of the median of {} runs", self.sizes.runs),
                    steps.clone(),
                    flat(b.upper),
                )
                .styled(Style::Dashed)
                .colour(7),
            );
            med.push(
                Series::line("", steps.clone(), flat(b.lower)).styled(Style::Dashed).colour(7),
            );
        }
        let (name, which) = match form {
            MeasurementForm::Implicit | MeasurementForm::RangeBearing => {
                ("fig7", "implicit measurement equation")
            }
            MeasurementForm::Explicit => ("fig7_explicit", "explicit measurement equation"),
        };
        Ok(Figure {
            name: name.into(),
            title: format!("Fig. 7: continuous exploration, robot pose NEES ({which})"),
            rows: 1,
            cols: 2,
            panels: vec![
                Panel::new("Robot pose NEES, run 0", "Time step", "NEES", single).log_y(),
                Panel::new(
                    &format!("Median robot pose NEES over {} runs", self.sizes.runs),
                    "Time step",
                    "NEES",
                    med,
                )
                .log_y(),
            ],
            panel_size: None,
        })
    }

    fn fig7_stats(&self, form: MeasurementForm) -> Result<Value> {
        let mut out = serde_json::Map::new();
        for (e, name) in MOVING.iter().enumerate() {
            let mc = self.nees(form, e)?;
            let n = mc.median.len();
            let bound = mc.single_run_bound;
            let first_above = mc.median.iter().position(|&m| m > bound).map(|k| k + 1);
            out.insert(
                (*name).into(),
                json!({
                    "median_nees_at_step": { "100": mc.median[n / 10 - 1], "300": mc.median[3 * n / 10 - 1], "500": mc.median[n / 2 - 1], "1000": mc.median[n - 1] },
                    "anees_final": mc.anees[n - 1],
                    "median_of_median_nees_over_steps": median(&mc.median),
                    "fraction_of_steps_median_within_band": mc.median.iter().filter(|&&m| mc.median_band.contains(m)).count() as f64 / n as f64,
                    "first_step_median_above_bound": first_above,
                    "fraction_of_runs_above_bound_final": mc.fraction_above[n - 1],
                }),
            );
        }
        let mc = self.nees(form, 0)?;
        out.insert("single_run_bound".into(), json!(mc.single_run_bound));
        out.insert("median_band".into(), json!(mc.median_band));
        out.insert("anees_band".into(), json!(mc.anees_band));
        out.insert("runs".into(), json!(self.sizes.runs));
        Ok(Value::Object(out))
    }

    fn summary(&self, form: MeasurementForm) -> Result<Value> {
        let mut out = serde_json::Map::new();
        for (e, name) in MOVING.iter().enumerate() {
            let mc = self.nees(form, e)?;
            let var = self.mean_cov(form, e, 2);
            let n = var.len() - 1;
            out.insert(
                (*name).into(),
                json!({
                    "final_angular_var": var[n],
                    "angular_var_at_half": var[n / 2],
                    "final_median_nees": mc.median[mc.median.len() - 1],
                    "final_anees": mc.anees[mc.anees.len() - 1],
                    "median_nees": mc.median,
                }),
            );
        }
        out.insert("single_run_bound".into(), json!(single_run_bound(3, 0.95)?));
        out.insert("median_band".into(), json!(self.nees(form, 0)?.median_band));
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Sizes {
        Sizes { runs: 4, seed: 1, static_steps: 120, moving_steps: 400 }
    }

    #[test]
    fn static_study_shows_the_papers_claims_at_small_size() {
        let st = StaticStudy::compute(&small()).expect("runs");
        let summary: serde_json::Map<String, Value> =
            st.summary().expect("summary").into_iter().collect();
        // P0 = 0: nothing moves (Eqs. 19-21).
        assert!(summary["static_plain"]["zero_p0_max_change"].as_f64().expect("num") < 1e-15);
        // The drop grows with P0 (Fig. 1) and with the landmark's distance (Fig. 3).
        let by_p0: Vec<f64> =
            serde_json::from_value(summary["static_plain"]["relative_drop_by_p0"]["mean"].clone())
                .expect("vec");
        assert!(by_p0.windows(2).all(|w| w[1] > w[0]), "{by_p0:?}");
        let by_lm: Vec<f64> = serde_json::from_value(
            summary["static_plain"]["relative_drop_by_landmark"]["mean"].clone(),
        )
        .expect("vec");
        assert!(by_lm[2] > by_lm[1] && by_lm[1] > by_lm[0], "{by_lm:?}");
        // The hyperbolic law fits, and with re-initialisation the sequence hardly depends on
        // sensor or landmark.
        let c = summary["static_reinit"]["c_per_update"].as_f64().expect("num");
        assert!(c > 0.2 && c < 2.0, "c = {c}");
        // With re-initialisation the sequence does not depend on the sensor (normalised
        // noise) but, unlike the paper's claim, it does on the landmark's distance.
        let sr = &summary["static_reinit"];
        let across_r = sr["max_rel_spread_across_sensors"].as_f64().expect("num");
        let across_lm = sr["max_rel_spread_across_landmarks"].as_f64().expect("num");
        assert!(across_r < 0.02, "{across_r}");
        assert!(across_lm > 0.1 && sr["max_rel_spread"].as_f64().expect("num") >= across_lm);
        assert!(sr["c_per_update_landmark_3_3"].as_f64().expect("num") > c);
        // Fig. 2: the same noise values with a lower R give a larger drop (Sensor2 < Sensor3 <
        // Sensor1 in R); with noise drawn with each R the drop hardly depends on R.
        let by_r = &summary["static_plain"]["relative_drop_by_sensor"];
        let same: Vec<f64> =
            serde_json::from_value(by_r["same_noise_values"].clone()).expect("vec");
        assert!(same[1] > same[2] && same[2] > same[0], "{same:?}");
        let norm: Vec<f64> = serde_json::from_value(by_r["normalised_noise"].clone()).expect("vec");
        assert!((norm[1] - norm[0]).abs() < 0.05 * norm[0], "{norm:?}");
        // The three-step analysis: unchanged at step 2, decreased at step 3.
        let steps = summary["three_step"]["steps"].as_array().expect("rows");
        assert!(steps[1]["P_thetaR_change"].as_f64().expect("num").abs() < 1e-15);
        assert!(steps[1]["heading_gain_row_norm_before_update"].as_f64().expect("num") < 1e-12);
        assert!(steps[2]["heading_gain_row_norm_before_update"].as_f64().expect("num") > 1e-4);
        assert!(steps[2]["P_thetaR_change"].as_f64().expect("num") < -1e-7);
        // The figures carry every series and render.
        let fig = st.fig4();
        assert_eq!(fig.panels[0].series.len(), 11);
        assert!(st.fig4_stats().is_ok() && st.fig2_stats()["same_noise_values_sensor1"].is_array());
    }

    #[test]
    fn moving_study_shows_the_papers_claims_at_small_size() {
        let mv = MovingStudy::compute(&small()).expect("runs");
        let s = mv.summary(MeasurementForm::Implicit).expect("summary");
        let var = |e: &str| s[e]["final_angular_var"].as_f64().expect("num");
        assert!(var("global_ekf") < var("local_ekf") && var("local_ekf") < var("odometry"));
        let nees = |e: &str| s[e]["final_median_nees"].as_f64().expect("num");
        assert!(nees("global_ekf") > 7.81, "{}", nees("global_ekf"));
        assert!(nees("local_ekf") < 7.81, "{}", nees("local_ekf"));
        assert_eq!(s["global_ekf"]["median_nees"].as_array().expect("series").len(), 400);
        let fig = mv.fig7(MeasurementForm::Explicit).expect("figure");
        assert_eq!(fig.name, "fig7_explicit");
        assert!(
            mv.fig6_stats()["local_ekf"]["angular_var_growth_second_half"].as_f64().expect("num")
                > 1.5
        );
    }

    #[test]
    fn reproduce_writes_every_output_deterministically() {
        let dir =
            std::env::temp_dir().join(format!("segslam-reproduce-test-{}", std::process::id()));
        let args = ReproduceArgs { figure: Which::Fig4, runs: 2, seed: 3, out: Some(dir.clone()) };
        // Full-size static study (500 steps) with 2 runs is quick even in the test profile.
        run(&args).expect("reproduces");
        let first = std::fs::read(dir.join("fig4.json")).expect("json");
        assert!(dir.join("fig4.png").exists() && dir.join("fig4.svg").exists());
        run(&args).expect("reproduces");
        assert_eq!(
            first,
            std::fs::read(dir.join("fig4.json")).expect("json"),
            "same seed, same bytes"
        );
        assert!(run(&ReproduceArgs { runs: 0, ..args }).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
