//! `cargo xtask run`: SLAM on a dataset, a log file or a simulated world, with every output
//! a run should leave behind.
//!
//! ```text
//! cargo xtask run (--dataset NAME | --input FILE | --sim WORLD)
//!     [--estimator odometry|ekf|local-ekf|robocentric|ekf-shape] [--assoc known|nn|jcbb]
//!     [--config FILE.toml] [--out DIR] [--seed S] [--max-scans N]
//! ```
//!
//! Writes into `--out` (default `target/segslam/run/<name>-<estimator>`):
//!
//! | file | what |
//! |---|---|
//! | `trajectory.tum` | the estimated pose at every scan (TUM, for `evo` and `cargo xtask eval`) |
//! | `odometry.tum`, `reference.tum` | the odometry and, when known, the reference at the same scans |
//! | `map.json`, `map.svg` | the final map (segments with their covariances; io's map format) |
//! | `map.png` | map, estimate, odometry, reference or true walls, covariance ellipses |
//! | `run.mcap` | scans, odometry, estimates with covariance, map snapshots, reference (Foxglove) |
//! | `steps.csv` | one line per scan: pose, covariance, counts, NEES, timings |
//! | `config.toml` | the run configuration used (`--config` reads it back) |
//! | `summary.json` | counts, timings, accuracy, consistency, covariance health, provenance |
//!
//! The library does the work ([`segslam_pipeline`]); this module resolves the arguments
//! into a source and a configuration, and writes files.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::builder::PossibleValuesParser;
use clap::{ArgGroup, Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nalgebra::Vector2;
use segslam_association::AssociatorConfig;
use segslam_eval::{Relation, StampedPose};
use segslam_geometry::{Odometry, OdometryReading, Pose2};
use segslam_io::carmen::{CarmenConfig, CarmenLog};
use segslam_io::datasets::{DATASETS, Dataset, data_root};
use segslam_io::map::{MapSvg, SvgStyle};
use segslam_io::mcap::{McapReadConfig, McapRun, RecorderConfig, RunRecorder};
use segslam_io::relations::read_relations;
use segslam_io::simlog::SimulatedLogPaths;
use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig};
use segslam_io::tum::{read_tum, write_tum};
use segslam_pipeline::summary::{estimated_trajectory, odometry_trajectory, reference_trajectory};
use segslam_pipeline::{
    CarmenOdometry, EstimatorConfig, ReferenceKind, RunConfig, RunOptions, RunResult, RunSummary,
    Slam, Source, StepHook, StepRecord, StepView, map_snapshot,
};
use segslam_sim::{LaserConfig, LogConfig, World, simulate_log, worlds};
use serde::Serialize;

use crate::mapplot::{Labels, MapPicture};
use crate::report::{Provenance, provenance, workspace_target, write_json};

/// Which odometry of a CARMEN log to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum OdometryArg {
    /// `ODOM` lines if the log has them, else the poses in the laser lines.
    Auto,
    /// The `ODOM` lines, interpolated at the scan timestamps.
    OdomLines,
    /// The odometry pose embedded in each laser line.
    Embedded,
}

/// Arguments of `cargo xtask run`.
#[derive(Debug, Clone, Args)]
#[command(group(ArgGroup::new("source").required(true).args(["dataset", "input", "sim"])))]
pub(crate) struct RunArgs {
    /// A dataset under `$SEGSLAM_DATA` (intel, aces, fr079, mit-csail, fr-clinic,
    /// mit-killian, belgioioso, or any folder with one log).
    #[arg(long, value_name = "NAME")]
    pub(crate) dataset: Option<String>,
    /// A log file: CARMEN (`.clf`, `.log`, plain or `.gz`; a simulated log's
    /// `<log>.truth.tum` and `<log>.world.json` are picked up) or MCAP (`.mcap`).
    #[arg(long, value_name = "FILE")]
    pub(crate) input: Option<PathBuf>,
    /// Simulate a built-in world and run on it.
    #[arg(long, value_name = "WORLD", value_parser = PossibleValuesParser::new(worlds::NAMES))]
    pub(crate) sim: Option<String>,
    /// The estimator (overrides the configuration's).
    #[arg(long, value_parser = PossibleValuesParser::new(EstimatorConfig::NAMES))]
    pub(crate) estimator: Option<String>,
    /// The data association (overrides the configuration's; paper configuration).
    #[arg(long, value_parser = PossibleValuesParser::new(AssociatorConfig::NAMES))]
    pub(crate) assoc: Option<String>,
    /// A run configuration (TOML, as written to `config.toml`) instead of the preset
    /// (`simulator` for simulated runs, `real` for everything else).
    #[arg(long, value_name = "FILE.toml")]
    pub(crate) config: Option<PathBuf>,
    /// Output folder (default: `target/segslam/run/<name>-<estimator>` in the workspace).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: Option<PathBuf>,
    /// Seed of the simulation (`--sim`, default 1) or of the synthetic odometry
    /// (belgioioso, default 0).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Process only the first N scans.
    #[arg(long, value_name = "N")]
    pub(crate) max_scans: Option<usize>,
    /// Which odometry of a CARMEN log to use (overrides the configuration's).
    #[arg(long, value_enum)]
    pub(crate) odometry: Option<OdometryArg>,
    /// A relations file (Kümmerle et al. 2009) to evaluate against (datasets bring theirs).
    #[arg(long, value_name = "FILE")]
    pub(crate) relations: Option<PathBuf>,
    /// A reference trajectory (TUM) for ATE and NEES (simulated logs bring theirs).
    #[arg(long, value_name = "FILE.tum")]
    pub(crate) reference: Option<PathBuf>,
    /// `--sim`: laser preset, 180, 361 or 720 beams.
    #[arg(long, default_value_t = 361)]
    pub(crate) beams: usize,
    /// `--sim`: odometry with the paper's uncalibrated systematic error (about 6 %).
    #[arg(long)]
    pub(crate) uncalibrated: bool,
    /// Do not write `run.mcap` (faster batch runs).
    #[arg(long)]
    pub(crate) no_mcap: bool,
    /// Do not draw `map.png` and `map.svg`.
    #[arg(long)]
    pub(crate) no_plots: bool,
    /// A map snapshot in `run.mcap` every N scans (and one at the end).
    #[arg(long, value_name = "N", default_value_t = 20)]
    pub(crate) map_every: usize,
    /// No progress bar.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Print the configuration the run would use (TOML) and stop.
    #[arg(long)]
    pub(crate) print_config: bool,
}

impl RunArgs {
    /// Arguments for a simulated run with every option at its default.
    pub(crate) fn sim(world: &str) -> Self {
        Self {
            dataset: None,
            input: None,
            sim: Some(world.into()),
            estimator: None,
            assoc: None,
            config: None,
            out: None,
            seed: None,
            max_scans: None,
            odometry: None,
            relations: None,
            reference: None,
            beams: 361,
            uncalibrated: false,
            no_mcap: false,
            no_plots: false,
            map_every: 20,
            quiet: false,
            print_config: false,
        }
    }
}

/// A run ready to go: its source, configuration and what to evaluate against.
pub(crate) struct Prepared {
    /// The source.
    pub(crate) source: Source,
    /// The configuration.
    pub(crate) config: RunConfig,
    /// Relations to evaluate against.
    pub(crate) relations: Option<Vec<Relation>>,
    /// The true walls (simulated worlds), for the picture.
    pub(crate) walls: Vec<[Vector2<f64>; 2]>,
    /// The seed used, if the source is random.
    pub(crate) seed: Option<u64>,
    /// Things worth saying about the setup.
    pub(crate) notes: Vec<String>,
}

fn walls_of(world: &World) -> Vec<[Vector2<f64>; 2]> {
    world.segments().iter().map(|s| s.endpoints).collect()
}

fn base_config(args: &RunArgs, preset: &str) -> Result<RunConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the run configuration {}", path.display()))?;
            RunConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?
        }
        None => RunConfig::preset(preset)?,
    };
    if let Some(name) = &args.estimator {
        // Keeps the configuration's EKF parameters (a preset's, or the file's).
        config.estimator = config.estimator.with_kind(name)?;
    }
    if let Some(name) = &args.assoc {
        config.association = AssociatorConfig::from_name(name)?;
    }
    if let Some(o) = args.odometry {
        config.odometry.carmen = match o {
            OdometryArg::Auto => CarmenOdometry::Auto,
            OdometryArg::OdomLines => CarmenOdometry::OdomLines,
            OdometryArg::Embedded => CarmenOdometry::Embedded,
        };
    }
    config.validate()?;
    Ok(config)
}

fn simulated(args: &RunArgs, world_name: &str, notes: &mut Vec<String>) -> Result<Prepared> {
    let seed = args.seed.unwrap_or(1);
    let world = worlds::builtin(world_name)?;
    let mut log_config =
        if args.uncalibrated { LogConfig::uncalibrated(seed) } else { LogConfig::standard(seed) };
    log_config.laser = LaserConfig::preset(args.beams).with_context(|| {
        format!("no laser preset with {} beams (choose 180, 361 or 720)", args.beams)
    })?;
    let log = simulate_log(&world, &log_config)?;
    notes.push(format!(
        "simulated `{world_name}` (seed {seed}{}): {} scans of {} beams, {:.1} m in {:.1} s",
        if args.uncalibrated { ", uncalibrated odometry" } else { "" },
        log.scans.len(),
        args.beams,
        log.path_length(),
        log.duration()
    ));
    let config = base_config(args, "simulator")?;
    Ok(Prepared {
        walls: walls_of(&world),
        source: Source::simulated(log),
        config,
        relations: None,
        seed: Some(seed),
        notes: std::mem::take(notes),
    })
}

fn dataset(args: &RunArgs, name: &str, notes: &mut Vec<String>) -> Result<Prepared> {
    let Some(root) = data_root() else {
        bail!(
            "--dataset {name}: SEGSLAM_DATA is unset; set it to the folder holding the dataset \
             folders ({})",
            DATASETS.iter().map(|d| d.name).collect::<Vec<_>>().join(", ")
        );
    };
    let d = Dataset::open(&root, name).with_context(|| {
        format!(
            "opening dataset `{name}` under {} (known: {})",
            root.display(),
            DATASETS.iter().map(|d| d.name).collect::<Vec<_>>().join(", ")
        )
    })?;
    let config = base_config(args, "real")?;
    if name == "belgioioso" {
        let seed = args.seed.unwrap_or(0);
        let synth_config = SyntheticOdometryConfig { seed, ..SyntheticOdometryConfig::default() };
        let run = SyntheticOdometry::from_log(&d.log, &synth_config)?;
        notes.push(format!(
            "belgioioso: real scans, odometry synthesised from the corrected poses (seed {seed}; \
             5 % of the distance, 1 % lateral, 2°/m and 2 % of the rotation in heading), the \
             corrected poses as the reference"
        ));
        return Ok(Prepared {
            source: Source::synthetic(run, name),
            config,
            relations: None,
            walls: Vec::new(),
            seed: Some(seed),
            notes: std::mem::take(notes),
        });
    }
    let relations = if d.relations_matchable() {
        d.relations.clone()
    } else {
        if d.relations.is_some() {
            notes.push(format!("{name}: its relations cannot be matched to the log (left out)"));
        }
        None
    };
    let source = Source::carmen(d.log, name, config.odometry.carmen)?;
    Ok(Prepared {
        source,
        config,
        relations,
        walls: Vec::new(),
        seed: None,
        notes: std::mem::take(notes),
    })
}

fn input(args: &RunArgs, path: &Path, notes: &mut Vec<String>) -> Result<Prepared> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "input".into());
    let stem = name
        .strip_suffix(".gz")
        .unwrap_or(&name)
        .trim_end_matches(".clf")
        .trim_end_matches(".log")
        .trim_end_matches(".mcap")
        .to_string();
    if name.ends_with(".mcap") {
        let run = McapRun::read(path, McapReadConfig::default())?;
        let config = base_config(args, "real")?;
        return Ok(Prepared {
            source: Source::mcap(run, stem)?,
            config,
            relations: None,
            walls: Vec::new(),
            seed: None,
            notes: std::mem::take(notes),
        });
    }
    let sim = SimulatedLogPaths::for_log(path);
    let is_sim = sim.truth.is_file();
    let reading = if is_sim { CarmenConfig::exact() } else { CarmenConfig::default() };
    let log = CarmenLog::load(path, reading)?;
    let config = base_config(args, if is_sim { "simulator" } else { "real" })?;
    let mut walls = Vec::new();
    let mut source = Source::carmen(log, stem, config.odometry.carmen)?;
    if is_sim {
        let truth = read_tum(&sim.truth)?;
        source = source.with_reference(&truth, 1e-6, ReferenceKind::GroundTruth)?;
        notes.push(format!("ground truth from {}", sim.truth.display()));
        if sim.world.is_file() {
            let text = std::fs::read_to_string(&sim.world)
                .with_context(|| format!("reading {}", sim.world.display()))?;
            walls = walls_of(&World::from_json_str(&text)?);
        }
    }
    Ok(Prepared {
        source,
        config,
        relations: None,
        walls,
        seed: None,
        notes: std::mem::take(notes),
    })
}

/// Resolves the arguments into a source and a configuration.
pub(crate) fn prepare(args: &RunArgs) -> Result<Prepared> {
    let mut notes = Vec::new();
    let mut prepared = match (&args.dataset, &args.input, &args.sim) {
        (Some(name), None, None) => dataset(args, name, &mut notes)?,
        (None, Some(path), None) => input(args, path, &mut notes)?,
        (None, None, Some(world)) => simulated(args, world, &mut notes)?,
        _ => bail!("give exactly one of --dataset NAME, --input FILE, --sim WORLD"),
    };
    if let Some(path) = &args.relations {
        prepared.relations = Some(read_relations(path)?);
    }
    if let Some(path) = &args.reference {
        let reference = read_tum(path)?;
        prepared.source =
            prepared.source.with_reference(&reference, 1e-4, ReferenceKind::GroundTruth)?;
    }
    Ok(prepared)
}

/// Records a run in MCAP: scans, odometry, estimates, reference, map snapshots.
struct McapHook {
    recorder: RunRecorder<BufWriter<File>>,
    map_every: usize,
}

impl StepHook for McapHook {
    fn name(&self) -> &str {
        "run.mcap"
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        let r = view.record;
        let rec = &mut self.recorder;
        rec.scan(&view.scan.scan).map_err(|e| e.to_string())?;
        if let Some(p) = r.odometry_pose {
            rec.odometry(&Odometry { timestamp: r.timestamp, reading: OdometryReading::Pose(p) })
                .map_err(|e| e.to_string())?;
        }
        rec.estimate(r.timestamp, &r.robot, Some(&r.robot_cov)).map_err(|e| e.to_string())?;
        if let Some(p) = r.reference {
            rec.reference(r.timestamp, &p).map_err(|e| e.to_string())?;
        }
        if self.map_every > 0 && r.index.is_multiple_of(self.map_every) {
            let map =
                map_snapshot(&view.estimator.features(), r.timestamp).map_err(|e| e.to_string())?;
            rec.map(&map).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// The progress bar: scans per second, features.
struct Progress {
    bar: ProgressBar,
}

impl StepHook for Progress {
    fn name(&self) -> &str {
        "progress"
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        self.bar.inc(1);
        if view.record.index.is_multiple_of(10) {
            self.bar.set_message(format!(
                "{} features, state {}",
                view.record.features, view.record.state_dim
            ));
        }
        Ok(())
    }
}

/// What to write.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Outputs {
    pub(crate) mcap: bool,
    pub(crate) plots: bool,
    pub(crate) progress: bool,
    pub(crate) map_every: usize,
    pub(crate) max_scans: Option<usize>,
}

impl Outputs {
    fn from_args(args: &RunArgs) -> Self {
        Self {
            mcap: !args.no_mcap,
            plots: !args.no_plots,
            progress: !args.quiet,
            map_every: args.map_every,
            max_scans: args.max_scans,
        }
    }
}

/// `summary.json`: the run summary, with what it ran and where.
#[derive(Debug, Serialize)]
struct SummaryFile<'a> {
    #[serde(flatten)]
    summary: &'a RunSummary,
    seed: Option<u64>,
    notes: &'a [String],
    outputs: Vec<String>,
    config: &'a RunConfig,
    provenance: Provenance,
}

/// A finished run: its summary and where its files are.
pub(crate) struct Finished {
    pub(crate) summary: RunSummary,
    pub(crate) out: PathBuf,
    pub(crate) files: Vec<String>,
    /// One record per scan.
    pub(crate) records: Vec<StepRecord>,
}

fn poses(t: &[StampedPose]) -> Vec<Pose2> {
    t.iter().map(|p| p.pose).collect()
}

fn steps_csv(records: &[StepRecord]) -> String {
    let mut s = String::from(
        "index,timestamp,updated,observations,paired,added,features,state_dim,x,y,theta,\
         var_x,var_y,var_theta,odom_x,odom_y,odom_theta,ref_x,ref_y,ref_theta,nees,nis,nis_dof,\
         labelled,mismatched,missed,predict_ms,extract_ms,update_ms,step_ms\n",
    );
    let pose = |p: Option<Pose2>| match p {
        Some(p) => format!("{},{},{}", p.x, p.y, p.theta),
        None => ",,".into(),
    };
    for r in records {
        let fields = [
            r.index.to_string(),
            format!("{:.6}", r.timestamp),
            u8::from(r.updated).to_string(),
            r.observations.to_string(),
            r.paired.to_string(),
            r.added.to_string(),
            r.features.to_string(),
            r.state_dim.to_string(),
            pose(Some(r.robot)),
            format!(
                "{:e},{:e},{:e}",
                r.robot_cov[(0, 0)],
                r.robot_cov[(1, 1)],
                r.robot_cov[(2, 2)]
            ),
            pose(r.odometry_pose),
            pose(r.reference),
            r.nees.map_or(String::new(), |v| format!("{v:.4}")),
            format!("{:.4}", r.nis),
            r.nis_dof.to_string(),
            format!("{},{},{}", r.labelled, r.mismatched, r.missed),
            format!("{:.4},{:.4},{:.4},{:.4}", r.predict_ms, r.extract_ms, r.update_ms, r.step_ms),
        ];
        s += &fields.join(",");
        s.push('\n');
    }
    s
}

/// Runs a prepared source and writes every output into `out`.
pub(crate) fn execute(prepared: Prepared, outputs: Outputs, out: &Path) -> Result<Finished> {
    execute_with(prepared, outputs, out, &mut [])
}

/// [`execute`] with more hooks, called after the progress bar and the recorder.
pub(crate) fn execute_with(
    prepared: Prepared,
    outputs: Outputs,
    out: &Path,
    extra: &mut [&mut dyn StepHook],
) -> Result<Finished> {
    let Prepared { source, config, relations, walls, seed, notes } = prepared;
    let mut slam = Slam::new(config.clone())?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let info = source.info().clone();
    let mut files = Vec::new();

    let total =
        outputs.max_scans.map_or(info.num_scans, |m| Some(info.num_scans.map_or(m, |n| n.min(m))));
    let bar = match (outputs.progress, total) {
        (false, _) => ProgressBar::hidden(),
        (true, Some(n)) => {
            ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::stderr())
        }
        (true, None) => ProgressBar::new_spinner(),
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} scans, {per_sec}, eta {eta} | {msg}",
        )
        .map_err(|e| anyhow!("progress template: {e}"))?,
    );
    let mut progress = Progress { bar: bar.clone() };
    let mcap_path = out.join("run.mcap");
    let mut mcap = if outputs.mcap {
        let recorder = RunRecorder::create(&mcap_path, RecorderConfig::default())?;
        Some(McapHook { recorder, map_every: outputs.map_every })
    } else {
        None
    };
    let options = RunOptions { max_scans: outputs.max_scans };
    let result = {
        let mut hooks: Vec<&mut dyn StepHook> = vec![&mut progress];
        if let Some(m) = mcap.as_mut() {
            hooks.push(m);
        }
        for h in extra.iter_mut() {
            hooks.push(&mut **h);
        }
        slam.run(source, &options, &mut hooks)?
    };
    bar.finish_and_clear();
    let records = &result.records;
    let t_end = records.last().map_or(0.0, |r| r.timestamp);
    let map = map_snapshot(&result.features, t_end)?;

    if let Some(mut m) = mcap {
        m.recorder.map(&map)?;
        m.recorder.finish()?;
        files.push("run.mcap".to_string());
    }
    let estimate = estimated_trajectory(records);
    let odometry = odometry_trajectory(records);
    let reference = reference_trajectory(records);
    write_tum(out.join("trajectory.tum"), &estimate)?;
    files.push("trajectory.tum".into());
    if !odometry.is_empty() {
        write_tum(out.join("odometry.tum"), &odometry)?;
        files.push("odometry.tum".into());
    }
    if !reference.is_empty() {
        write_tum(out.join("reference.tum"), &reference)?;
        files.push("reference.tum".into());
    }
    map.write_json(out.join("map.json"))?;
    files.push("map.json".into());
    std::fs::write(out.join("steps.csv"), steps_csv(records))
        .with_context(|| format!("writing {}", out.join("steps.csv").display()))?;
    files.push("steps.csv".into());
    std::fs::write(out.join("config.toml"), config.to_toml()?)
        .with_context(|| format!("writing {}", out.join("config.toml").display()))?;
    files.push("config.toml".into());

    let summary = RunSummary::new(&result, relations.as_deref())?;
    if outputs.plots {
        let est = poses(&estimate);
        let odo = poses(&odometry);
        let refp = poses(&reference);
        MapSvg::new(&map, SvgStyle::default())
            .trajectory("odometry", "#e69f00", &odo)
            .trajectory("reference", "#009e73", &refp)
            .trajectory("estimate", "#0072b2", &est)
            .write(out.join("map.svg"))?;
        files.push("map.svg".into());
        picture(&summary, &result, &map, walls, est, odo, refp)
            .write_png(&out.join("map.png"), 1400)?;
        files.push("map.png".into());
    }
    files.push("summary.json".into());
    let file = SummaryFile {
        summary: &summary,
        seed,
        notes: &notes,
        outputs: files.clone(),
        config: &config,
        provenance: provenance("cargo xtask run"),
    };
    write_json(&out.join("summary.json"), &file)?;
    Ok(Finished { summary, out: out.to_path_buf(), files, records: result.records })
}

fn picture(
    summary: &RunSummary,
    result: &RunResult,
    map: &segslam_io::map::MapSnapshot,
    walls: Vec<[Vector2<f64>; 2]>,
    estimate: Vec<Pose2>,
    odometry: Vec<Pose2>,
    reference: Vec<Pose2>,
) -> MapPicture {
    let records = &result.records;
    // Ellipses at 12 poses spread over the run (the last one included).
    let n = records.len();
    let ellipses = (1..=12)
        .filter_map(|k| records.get((k * n / 12).saturating_sub(1)))
        .map(|r| (r.robot.translation(), r.robot_cov.fixed_view::<2, 2>(0, 0).into_owned()))
        .collect();
    let mut sub = format!(
        "{} scans, {} features, state {}, {:.1} s wall ({:.1}x real time)",
        summary.scans, summary.features, summary.state_dim, summary.wall_s, summary.realtime_factor
    );
    if let Some(a) = summary.ate_rmse {
        let _ = write!(
            sub,
            "; ATE {a:.3} m (odometry {:.3} m)",
            summary.odometry_ate_rmse.unwrap_or(f64::NAN)
        );
    }
    if let Some(n) = summary.anees {
        let _ = write!(sub, "; ANEES {n:.2}");
    }
    if let Some(r) = &summary.relations {
        let _ = write!(sub, "; relations {:.3} m, {:.2}°", r.trans_mean, r.rot_mean_deg);
    }
    MapPicture {
        title: format!("{}: {} + {}", summary.dataset, summary.estimator, summary.associator),
        subtitle: sub,
        segments: map.segments.iter().map(|s| s.segment.endpoints()).collect(),
        walls,
        estimate,
        odometry,
        reference,
        ellipses,
        sigma: 3.0,
        labels: Labels::LASER,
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
            "  pairings vs true walls: {} of {} paired with another wall line, {} missed re-observations",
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
    if let Some(stop) = &s.stopped {
        println!("  STOPPED at step {}: {}", stop.step, stop.error);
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

/// Runs `cargo xtask run`.
pub(crate) fn run(args: &RunArgs) -> Result<()> {
    if let Some(path) =
        args.input.as_deref().filter(|p| p.extension().is_some_and(|e| e == "rblog"))
    {
        return crate::rbrun::run(args, path);
    }
    let prepared = prepare(args)?;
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
    use segslam_io::map::MapSnapshot;
    use segslam_io::tum::read_tum;

    #[test]
    fn a_short_simulated_run_writes_every_output_and_they_read_back() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-run-{}", std::process::id()));
        let mut args = RunArgs::sim("loop");
        args.seed = Some(4);
        args.quiet = true;
        args.max_scans = Some(80);
        args.map_every = 10;
        let prepared = prepare(&args).expect("prepares");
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
}
