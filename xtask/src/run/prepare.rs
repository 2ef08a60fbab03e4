//! Resolving `cargo xtask run`'s arguments into a source and a run configuration: a
//! simulated world (built-in, `floor-<n>`, or from a world file), a dataset under
//! `$SEGSLAM_DATA`, or a log file (CARMEN, MCAP, rb-log).

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::Vector2;
use segslam_association::AssociatorConfig;
use segslam_eval::Relation;
use segslam_geometry::OdometryNoise;
use segslam_io::carmen::{CarmenConfig, CarmenLog};
use segslam_io::datasets::{DATASETS, Dataset, data_root};
use segslam_io::mcap::{McapReadConfig, McapRun};
use segslam_io::rblog::{read_rblog, read_rblog_partial};
use segslam_io::relations::read_relations;
use segslam_io::ros2::{Ros2Bag, Ros2Log};
use segslam_io::simlog::SimulatedLogPaths;
use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig};
use segslam_io::tum::read_tum;
use segslam_pipeline::{
    CarmenOdometry, IncrementSource, ReferenceKind, Registry, RunConfig, Source,
};
use segslam_sim::{LaserConfig, LogConfig, RouteCheck, World, simulate_log, worlds};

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
pub(crate) fn base_config(
    args: &RunArgs,
    preset: RunConfig,
    registry: &Registry,
) -> Result<RunConfig> {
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
    if let Some(name) = &args.increments {
        config.odometry.increments = IncrementSource::from_name(name)
            .with_context(|| format!("unknown increments {name:?}"))?;
    }
    config.validate_with(registry)?;
    Ok(config)
}

/// The log configuration of `--sim` and `--world` runs: the seed, the odometry preset and
/// the laser preset the arguments ask for.
fn sim_log_config(args: &RunArgs) -> Result<(LogConfig, u64)> {
    let seed = args.seed.unwrap_or(1);
    let mut log_config =
        if args.uncalibrated { LogConfig::uncalibrated(seed) } else { LogConfig::standard(seed) };
    log_config.laser = LaserConfig::preset(args.beams).with_context(|| {
        format!("no laser preset with {} beams (choose 180, 361 or 720)", args.beams)
    })?;
    let k = args.noise_scale;
    if !(k.is_finite() && k > 0.0) {
        bail!("--noise-scale {k}: the odometry noise scale must be finite and positive");
    }
    log_config.odometry.noise = scaled_noise(&log_config.odometry.noise, k);
    Ok((log_config, seed))
}

/// `noise` with its standard deviations (the proportional parts) scaled by `k`; the floor
/// is kept. What `--noise-scale` does to the simulated odometry and `cargo xtask soak` to
/// both the simulation and the estimator's model.
pub(crate) fn scaled_noise(noise: &OdometryNoise, k: f64) -> OdometryNoise {
    OdometryNoise {
        distance_fraction: noise.distance_fraction * k,
        lateral_fraction: noise.lateral_fraction * k,
        heading_per_meter: noise.heading_per_meter * k,
        heading_fraction: noise.heading_fraction * k,
        translation_per_radian: noise.translation_per_radian * k,
        floor: noise.floor,
    }
}

/// Simulates `world` along its route and prepares the run on it; `what` names the world in
/// the note (`` `loop` ``, or the file).
fn simulate_world(
    args: &RunArgs,
    world: &World,
    log_config: &LogConfig,
    seed: u64,
    what: &str,
    registry: &Registry,
) -> Result<Prepared> {
    let log = simulate_log(world, log_config)?;
    let note = format!(
        "simulated {what} (seed {seed}{}): {} scans of {} beams, {:.1} m in {:.1} s",
        if args.uncalibrated { ", uncalibrated odometry" } else { "" },
        log.scans.len(),
        args.beams,
        log.path_length(),
        log.duration()
    );
    let config = base_config(args, RunConfig::simulator(), registry)?;
    let mut prepared = Prepared::new(Source::simulated(log), config, registry);
    prepared.walls = walls_of(world);
    prepared.seed = Some(seed);
    prepared.notes.push(note);
    Ok(prepared)
}

/// `--sim NAME`: a built-in world or `floor-<n>`.
fn simulated(args: &RunArgs, world_name: &str, registry: &Registry) -> Result<Prepared> {
    let world = worlds::by_name(world_name)?;
    let (log_config, seed) = sim_log_config(args)?;
    simulate_world(args, &world, &log_config, seed, &format!("`{world_name}`"), registry)
}

/// Reads a world file and validates it, its route included ([`World::from_world_file`]).
///
/// # Errors
/// A file that cannot be read (named, with the system's reason), or the world file's error
/// (naming the file; serde's line and column for malformed JSON).
pub(crate) fn load_world_file(path: &Path, check: &RouteCheck) -> Result<World> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the world file {}", path.display()))?;
    Ok(World::from_world_file(&path.display().to_string(), &text, check)?)
}

/// `--world FILE.json`: the world of a world file, its route checked along the trajectory
/// the simulation drives.
fn world_file(args: &RunArgs, path: &Path, registry: &Registry) -> Result<Prepared> {
    let (log_config, seed) = sim_log_config(args)?;
    let world = load_world_file(path, &RouteCheck::along(log_config.trajectory))?;
    let clearance = world.check_route(&RouteCheck::along(log_config.trajectory))?;
    let what = format!("`{}` from {}", world.name(), path.display());
    let mut prepared = simulate_world(args, &world, &log_config, seed, &what, registry)?;
    prepared.notes.push(format!(
        "{}: {} segments; the route keeps {:.2} m clear (closest at ({:.2}, {:.2}), to {})",
        path.display(),
        world.segments().len(),
        clearance.distance,
        clearance.at.x,
        clearance.at.y,
        world.describe_segment(clearance.segment)
    ));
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
    let preset = if name == "belgioioso" { RunConfig::real_wheels() } else { RunConfig::real() };
    let config = base_config(args, preset, registry)?;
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
    let (log, cut) =
        if args.strict { (read_rblog(path)?, None) } else { read_rblog_partial(path)? };
    let Some(noise) = log.noise else {
        bail!(
            "{}: no NOISE line: the run needs the odometry and sensor standard deviations",
            path.display()
        );
    };
    let assoc = AssociatorConfig::from_name(args.assoc.as_deref().unwrap_or("known"))?;
    let config = base_config(args, RunConfig::range_bearing(noise.odometry, assoc), registry)?;
    let mut source = Source::rblog(&log, stem)?;
    if let Some(t) = &cut {
        source = source.with_truncation(t.to_string());
    }
    let mut prepared = Prepared::new(source, config, registry);
    prepared.notes.extend(cut.map(|t| format!("{}: input cut short, {t}", path.display())));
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

/// A ROS 2 bag (a bag folder, a `.db3` or a ROS 2 `.mcap`) with the real preset: the
/// `LaserScan` topic, odometry from `/odom` or TF, the laser's mounting from `/tf_static`.
fn ros2_bag(args: &RunArgs, path: &Path, stem: String, registry: &Registry) -> Result<Prepared> {
    let bag = Ros2Bag::open(path)?;
    let log = Ros2Log::from_bag(&bag, &args.ros2_log_config())?;
    let config = base_config(args, RunConfig::real(), registry)?;
    let mut notes = vec![format!(
        "{}: ROS 2 bag ({:?} storage), {} messages on {} topics",
        path.display(),
        bag.storage,
        bag.messages.len(),
        bag.topics.len()
    )];
    notes.extend(log.notes.iter().cloned());
    let mut prepared = Prepared::new(Source::ros2(log, stem)?, config, registry);
    prepared.notes = notes;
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
    if path.is_dir() || name.ends_with(".db3") {
        return ros2_bag(args, path, stem.trim_end_matches(".db3").to_string(), registry);
    }
    if name.ends_with(".mcap") {
        let run = if args.strict {
            McapRun::read(path, McapReadConfig::default())?
        } else {
            McapRun::read_partial(path, McapReadConfig::default())?
        };
        if run.any_scans().is_empty() && !run.skipped.is_empty() {
            // No segslam or Foxglove scans: a ROS 2 bag in MCAP storage, if anything.
            return ros2_bag(args, path, stem, registry);
        }
        let cut =
            run.truncated.as_ref().map(|t| format!("{}: input cut short, {t}", path.display()));
        let config = base_config(args, RunConfig::real(), registry)?;
        let mut prepared = Prepared::new(Source::mcap(run, stem)?, config, registry);
        prepared.notes.extend(cut);
        return Ok(prepared);
    }
    let sim = SimulatedLogPaths::for_log(path);
    let is_sim = sim.truth.is_file();
    let reading = if is_sim { CarmenConfig::exact() } else { CarmenConfig::default() };
    let log = if args.strict {
        CarmenLog::load(path, reading)?
    } else {
        CarmenLog::load_partial(path, reading)?
    };
    let cut = log.truncated.as_ref().map(|t| format!("{}: input cut short, {t}", path.display()));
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
    notes.extend(cut);
    let mut prepared = Prepared::new(source, config, registry);
    prepared.walls = walls;
    prepared.notes = notes;
    Ok(prepared)
}

/// Resolves the arguments into a source and a configuration, the estimator from
/// `registry`.
pub(crate) fn prepare(args: &RunArgs, registry: &Registry) -> Result<Prepared> {
    let mut prepared = match (&args.dataset, &args.input, &args.sim, &args.world) {
        (Some(name), None, None, None) => dataset(args, name, registry)?,
        (None, Some(path), None, None) => input(args, path, registry)?,
        (None, None, Some(world), None) => simulated(args, world, registry)?,
        (None, None, None, Some(path)) => world_file(args, path, registry)?,
        _ => bail!(
            "give exactly one of --dataset NAME, --input FILE, --sim WORLD, --world FILE.json"
        ),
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

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use clap::Parser;

    use super::*;
    use crate::run::{Outputs, check_finished, execute};

    fn example() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world-files/l-lab.json")
    }

    fn world_args(path: &Path) -> RunArgs {
        let mut args = RunArgs::sim("loop");
        args.sim = None;
        args.world = Some(path.to_path_buf());
        args.quiet = true;
        args.no_mcap = true;
        args.no_plots = true;
        args
    }

    #[test]
    fn the_example_world_file_runs() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-world-{}", std::process::id()));
        let mut args = world_args(&example());
        args.max_scans = Some(60);
        let prepared = prepare(&args, &Registry::builtin()).expect("prepares");
        assert!(prepared.notes[0].starts_with("simulated `l-lab` from "), "{:?}", prepared.notes);
        assert!(prepared.notes[1].contains("the route keeps 0.45 m clear"), "{:?}", prepared.notes);
        let world = load_world_file(&example(), &RouteCheck::standard()).expect("valid");
        assert_eq!(prepared.walls.len(), world.segments().len());
        assert_eq!(prepared.seed, Some(1));
        let finished = execute(prepared, Outputs::from_args(&args), &dir).expect("runs");
        check_finished(&finished).expect("healthy and complete");
        let s = &finished.summary;
        assert_eq!((s.dataset.as_str(), s.scans), ("l-lab", 60));
        assert!(s.features >= 5, "{} features", s.features);
        assert!(s.ate.as_ref().is_some_and(|a| a.translational_rmse < 0.1), "ATE {:?}", s.ate);
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The error `cargo xtask run --world FILE` prints (anyhow's chain on one line).
    fn refused(name: &str, text: &str) -> String {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(name);
        std::fs::write(&path, text).expect("writes");
        let e = prepare(&world_args(&path), &Registry::builtin()).err().expect("refused");
        std::fs::remove_file(&path).ok();
        format!("{e:#}").replace(&dir.display().to_string(), "DIR")
    }

    const ROOM: &str = r#""walls": [[[0, 0], [10, 0], [10, 6], [0, 6], [0, 0]], [[5, 0], [5, 4]]]"#;

    #[test]
    fn malformed_world_files_are_refused_with_the_file_the_place_and_the_reason() {
        let cases = [
            (
                "json.json",
                "{\n  \"name\": \"x\",\n  \"walls\": [[[0, 0], [1, 0]],\n}\n".to_owned(),
                "world file DIR/json.json: world JSON: expected value at line 4 column 1",
            ),
            (
                "field.json",
                format!("{{\"name\": \"x\", {ROOM}, \"obstacle\": []}}"),
                "world file DIR/field.json: world JSON: unknown field `obstacle`, expected one of \
                 `name`, `description`, `walls`, `obstacles`, `route` at line 1 column 97",
            ),
            (
                "wall.json",
                r#"{"name": "x", "walls": [[[0, 0], [4, 0]], [[2, 2]]], "route": [[1, 1], [3, 1]]}"#
                    .to_owned(),
                "world file DIR/wall.json: world `x`: wall polyline 1 has 1 point(s), needs 2",
            ),
            (
                "one.json",
                format!("{{\"name\": \"x\", {ROOM}, \"route\": [[1, 3]]}}"),
                "world file DIR/one.json: world `x`: route refused: it has 1 waypoint(s) [(1, 3)] \
                 (1 distinct); it needs at least two distinct ones",
            ),
            (
                "cross.json",
                format!("{{\"name\": \"x\", {ROOM}, \"route\": [[1, 2], [9, 2]]}}"),
                "world file DIR/cross.json: world `x`: route refused: leg 0 from waypoint 0 \
                 (1, 2) to waypoint 1 (9, 2) crosses wall polyline 1 edge 0 from (5.000, 0.000) \
                 to (5.000, 4.000) at (5.000, 2.000)",
            ),
            (
                "close.json",
                format!("{{\"name\": \"x\", {ROOM}, \"route\": [[1, 4.2], [9, 4.2]]}}"),
                "world file DIR/close.json: world `x`: route refused: the robot passes 0.200 m \
                 from wall polyline 1 edge 0 from (5.000, 0.000) to (5.000, 4.000) at \
                 (5.000, 4.200) (4.0 m along the route, t = 8.00 s, by leg 0 from waypoint 0 \
                 (1, 4.2) to waypoint 1 (9, 4.2)); it must keep 0.3 m clear",
            ),
            (
                "inf.json",
                format!("{{\"name\": \"x\", {ROOM}, \"route\": [[1, 5], [1e400, 5]]}}"),
                "world file DIR/inf.json: world JSON: number out of range at line 1 column 111",
            ),
        ];
        for (name, text, expected) in cases {
            let e = refused(name, &text);
            assert_eq!(e, expected, "{name}");
        }
        let e = prepare(&world_args(Path::new("no/such/world.json")), &Registry::builtin())
            .err()
            .expect("missing");
        assert_eq!(
            format!("{e:#}"),
            "reading the world file no/such/world.json: No such file or directory (os error 2)"
        );
    }

    #[derive(Debug, Parser)]
    struct Run {
        #[command(flatten)]
        args: RunArgs,
    }

    #[test]
    fn the_source_is_exactly_one_of_dataset_input_sim_and_world() {
        let parse = |line: &[&str]| Run::try_parse_from([&["run"], line].concat());
        let run = parse(&["--sim", "floor-12"]).expect("a floor");
        assert_eq!(run.args.sim.as_deref(), Some("floor-12"));
        let run = parse(&["--world", "lab.json"]).expect("a world file");
        assert_eq!(run.args.world, Some(PathBuf::from("lab.json")));
        let e = parse(&["--sim", "floor-0"]).expect_err("no such floor").to_string();
        assert!(
            e.contains(
                "no built-in world named `floor-0`; the built-in worlds are: corridor, loop, \
                 two-loops, triangle, office, floor-<n> (n from 1 to 64)"
            ),
            "{e}"
        );
        let e = parse(&["--sim", "loop", "--world", "lab.json"]).expect_err("two sources");
        assert!(e.to_string().contains("cannot be used with"), "{e}");
        assert!(parse(&[]).is_err());
    }
}
