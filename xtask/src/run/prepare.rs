//! Resolving `cargo xtask run`'s arguments into a source and a run configuration: a
//! simulated world, a dataset under `$SEGSLAM_DATA`, or a log file (CARMEN, MCAP, rb-log).

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::Vector2;
use segslam_association::AssociatorConfig;
use segslam_eval::Relation;
use segslam_io::carmen::{CarmenConfig, CarmenLog};
use segslam_io::datasets::{DATASETS, Dataset, data_root};
use segslam_io::mcap::{McapReadConfig, McapRun};
use segslam_io::rblog::read_rblog;
use segslam_io::relations::read_relations;
use segslam_io::simlog::SimulatedLogPaths;
use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig};
use segslam_io::tum::read_tum;
use segslam_pipeline::{CarmenOdometry, ReferenceKind, Registry, RunConfig, Source};
use segslam_sim::{LaserConfig, LogConfig, World, simulate_log, worlds};

use super::args::{OdometryArg, RunArgs};

/// A run ready to go: its source, configuration and what to evaluate against.
pub(crate) struct Prepared {
    /// The source.
    pub(crate) source: Source,
    /// The configuration.
    pub(crate) config: RunConfig,
    /// The estimators the configuration's name is resolved against.
    pub(crate) registry: Registry,
    /// Relations to evaluate against.
    pub(crate) relations: Option<Vec<Relation>>,
    /// The true walls (simulated worlds), for the picture.
    pub(crate) walls: Vec<[Vector2<f64>; 2]>,
    /// The true landmarks `(id, position)` (rb-logs), for the picture and `landmarks.json`.
    pub(crate) landmarks: Vec<(u64, Vector2<f64>)>,
    /// The seed used, if the source is random.
    pub(crate) seed: Option<u64>,
    /// Things worth saying about the setup.
    pub(crate) notes: Vec<String>,
}

impl Prepared {
    fn new(source: Source, config: RunConfig, registry: &Registry) -> Self {
        Self {
            source,
            config,
            registry: registry.clone(),
            relations: None,
            walls: Vec::new(),
            landmarks: Vec::new(),
            seed: None,
            notes: Vec::new(),
        }
    }
}

fn walls_of(world: &World) -> Vec<[Vector2<f64>; 2]> {
    world.segments().iter().map(|s| s.endpoints).collect()
}

/// The configuration file's or `preset`, with the command line's overrides.
fn base_config(args: &RunArgs, preset: RunConfig, registry: &Registry) -> Result<RunConfig> {
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading the run configuration {}", path.display()))?;
            RunConfig::from_toml_with(&text, registry)
                .with_context(|| format!("in {}", path.display()))?
        }
        None => preset,
    };
    if let Some(name) = &args.estimator {
        // Keeps the configuration's EKF parameters (a preset's, or the file's).
        config.estimator = registry.with_kind(&config.estimator, name)?;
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
    config.validate_with(registry)?;
    Ok(config)
}

fn simulated(args: &RunArgs, world_name: &str, registry: &Registry) -> Result<Prepared> {
    let seed = args.seed.unwrap_or(1);
    let world = worlds::builtin(world_name)?;
    let mut log_config =
        if args.uncalibrated { LogConfig::uncalibrated(seed) } else { LogConfig::standard(seed) };
    log_config.laser = LaserConfig::preset(args.beams).with_context(|| {
        format!("no laser preset with {} beams (choose 180, 361 or 720)", args.beams)
    })?;
    let log = simulate_log(&world, &log_config)?;
    let note = format!(
        "simulated `{world_name}` (seed {seed}{}): {} scans of {} beams, {:.1} m in {:.1} s",
        if args.uncalibrated { ", uncalibrated odometry" } else { "" },
        log.scans.len(),
        args.beams,
        log.path_length(),
        log.duration()
    );
    let config = base_config(args, RunConfig::simulator(), registry)?;
    let mut prepared = Prepared::new(Source::simulated(log), config, registry);
    prepared.walls = walls_of(&world);
    prepared.seed = Some(seed);
    prepared.notes.push(note);
    Ok(prepared)
}

fn dataset(args: &RunArgs, name: &str, registry: &Registry) -> Result<Prepared> {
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
    let config = base_config(args, RunConfig::real(), registry)?;
    if name == "belgioioso" {
        let seed = args.seed.unwrap_or(0);
        let synth_config = SyntheticOdometryConfig { seed, ..SyntheticOdometryConfig::default() };
        let run = SyntheticOdometry::from_log(&d.log, &synth_config)?;
        let mut prepared = Prepared::new(Source::synthetic(run, name), config, registry);
        prepared.seed = Some(seed);
        prepared.notes.push(format!(
            "belgioioso: real scans, odometry synthesised from the corrected poses (seed {seed}; \
             5 % of the distance, 1 % lateral, 2°/m and 2 % of the rotation in heading), the \
             corrected poses as the reference"
        ));
        return Ok(prepared);
    }
    let mut notes = Vec::new();
    let relations = if d.relations_matchable() {
        d.relations.clone()
    } else {
        if d.relations.is_some() {
            notes.push(format!("{name}: its relations cannot be matched to the log (left out)"));
        }
        None
    };
    let source = Source::carmen(d.log, name, config.odometry.carmen)?;
    let mut prepared = Prepared::new(source, config, registry);
    prepared.relations = relations;
    prepared.notes = notes;
    Ok(prepared)
}

/// An rb-log: its own preset ([`RunConfig::range_bearing`]: the log's odometry noise, known
/// correspondences unless `--assoc` says otherwise, the range-bearing EKF).
fn rblog(args: &RunArgs, path: &Path, stem: String, registry: &Registry) -> Result<Prepared> {
    let log = read_rblog(path)?;
    let Some(noise) = log.noise else {
        bail!(
            "{}: no NOISE line: the run needs the odometry and sensor standard deviations",
            path.display()
        );
    };
    let assoc = AssociatorConfig::from_name(args.assoc.as_deref().unwrap_or("known"))?;
    let config = base_config(args, RunConfig::range_bearing(noise.odometry, assoc), registry)?;
    let source = Source::rblog(&log, stem)?;
    let mut prepared = Prepared::new(source, config, registry);
    prepared.landmarks.clone_from(&log.landmarks);
    prepared.notes.push(format!(
        "{}: {} steps, {} landmarks ({} observed), {} observations",
        path.display(),
        log.steps.len(),
        log.landmarks.len(),
        log.num_observed_landmarks(),
        log.num_observations()
    ));
    Ok(prepared)
}

fn input(args: &RunArgs, path: &Path, registry: &Registry) -> Result<Prepared> {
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
        .trim_end_matches(".rblog")
        .to_string();
    if name.ends_with(".rblog") {
        return rblog(args, path, stem, registry);
    }
    if name.ends_with(".mcap") {
        let run = McapRun::read(path, McapReadConfig::default())?;
        let config = base_config(args, RunConfig::real(), registry)?;
        return Ok(Prepared::new(Source::mcap(run, stem)?, config, registry));
    }
    let sim = SimulatedLogPaths::for_log(path);
    let is_sim = sim.truth.is_file();
    let reading = if is_sim { CarmenConfig::exact() } else { CarmenConfig::default() };
    let log = CarmenLog::load(path, reading)?;
    let preset = if is_sim { RunConfig::simulator() } else { RunConfig::real() };
    let config = base_config(args, preset, registry)?;
    let mut walls = Vec::new();
    let mut notes = Vec::new();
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
    let mut prepared = Prepared::new(source, config, registry);
    prepared.walls = walls;
    prepared.notes = notes;
    Ok(prepared)
}

/// Resolves the arguments into a source and a configuration, the estimator from
/// `registry`.
pub(crate) fn prepare(args: &RunArgs, registry: &Registry) -> Result<Prepared> {
    let mut prepared = match (&args.dataset, &args.input, &args.sim) {
        (Some(name), None, None) => dataset(args, name, registry)?,
        (None, Some(path), None) => input(args, path, registry)?,
        (None, None, Some(world)) => simulated(args, world, registry)?,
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
