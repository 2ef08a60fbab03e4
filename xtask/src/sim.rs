//! `cargo xtask sim <world> --out FILE` (or `--world FILE.json`): simulates a built-in world,
//! a generated floor `floor-<n>` or the world of a world file (segslam-sim; the file is
//! validated first, its route included) and writes the log as segslam-io writes simulated
//! runs: a CARMEN log (`ODOM` + `ROBOTLASER1` lines), `<log>.truth.tum` (ground truth at the
//! scan timestamps) and `<log>.world.json`.
//!
//! ```text
//! cargo xtask sim loop --out target/segslam/sim/loop.clf [--seed 7] [--beams 361] [--uncalibrated]
//! cargo xtask sim --world fixtures/world-files/lab.json --out target/segslam/sim/lab.clf
//! ```

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{ArgGroup, Args};
use segslam_eval::StampedPose;
use segslam_io::simlog::{SimMessage, SimulatedLogPaths, write_simulated_log};
use segslam_sim::{LaserConfig, LogConfig, RouteCheck, SimulatedLog, simulate_log, worlds};

use crate::run::load_world_file;

/// Arguments of `cargo xtask sim`.
#[derive(Debug, Args)]
#[command(group(ArgGroup::new("which").required(true).args(["world", "world_file"])))]
pub(crate) struct SimArgs {
    /// The built-in world: corridor, loop, two-loops, triangle, office, or a generated floor
    /// of n blocks, floor-<n> (n from 1 to 64).
    #[arg(value_parser = crate::run::world_name)]
    world: Option<String>,
    /// A world file (JSON, `docs/worlds.md`) instead of a built-in world.
    #[arg(long = "world", value_name = "FILE.json")]
    world_file: Option<PathBuf>,
    /// The CARMEN log to write (`.clf`); the truth and world files go beside it.
    #[arg(long, value_name = "FILE.clf")]
    out: PathBuf,
    /// Seed of the simulation (the same seed gives the same bytes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Laser preset: 180, 361 or 720 beams.
    #[arg(long, default_value_t = 361)]
    beams: usize,
    /// Odometry with the paper's uncalibrated systematic error (about 6 %).
    #[arg(long)]
    uncalibrated: bool,
}

/// The log configuration the arguments ask for.
fn config(args: &SimArgs) -> Result<LogConfig> {
    let mut config = if args.uncalibrated {
        LogConfig::uncalibrated(args.seed)
    } else {
        LogConfig::standard(args.seed)
    };
    config.laser = LaserConfig::preset(args.beams).with_context(|| {
        format!("no laser preset with {} beams (choose 180, 361 or 720)", args.beams)
    })?;
    Ok(config)
}

/// Writes a simulated log in the agreed on-disk format.
pub(crate) fn write_log(log: &SimulatedLog, out: &Path) -> Result<SimulatedLogPaths> {
    // Odometry and scans in time order; a scan shares its timestamp with an odometry
    // message, which goes first.
    let mut messages: Vec<(f64, u8, SimMessage<'_>)> = log
        .odometry
        .iter()
        .map(|o| match o.reading {
            segslam_geometry::OdometryReading::Pose(p) => Ok((
                o.timestamp,
                0,
                SimMessage::Odometry { timestamp: o.timestamp, odom_from_robot: p },
            )),
            segslam_geometry::OdometryReading::Increment(_) => {
                bail!("the simulator produced an odometry increment; the log format holds poses")
            }
        })
        .collect::<Result<_>>()?;
    messages.extend(log.scans.iter().map(|s| {
        (s.scan.timestamp, 1, SimMessage::Scan { scan: &s.scan, odom_from_robot: s.odometry_pose })
    }));
    messages.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let messages: Vec<SimMessage<'_>> = messages.into_iter().map(|(_, _, m)| m).collect();
    let truth: Vec<StampedPose> =
        log.scan_truth().map(|t| StampedPose::new(t.timestamp, t.pose)).collect();
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_simulated_log(out, &messages, &truth, &log.world)
        .with_context(|| format!("writing the simulated log {}", out.display()))
}

/// Runs `cargo xtask sim`.
pub(crate) fn run(args: &SimArgs) -> Result<()> {
    let config = config(args)?;
    let (world, from) = match (&args.world, &args.world_file) {
        (Some(name), None) => (worlds::by_name(name)?, String::new()),
        (None, Some(path)) => (
            load_world_file(path, &RouteCheck::along(config.trajectory))?,
            format!(" from {}", path.display()),
        ),
        _ => bail!("give exactly one of a world name and --world FILE.json"),
    };
    let log = simulate_log(&world, &config)?;
    let paths = write_log(&log, &args.out)?;
    println!(
        "simulated `{}`{from} (seed {}): {} scans of {} beams, {} odometry messages, {:.1} m in \
         {:.1} s",
        world.name(),
        args.seed,
        log.scans.len(),
        args.beams,
        log.odometry.len(),
        log.path_length(),
        log.duration()
    );
    println!("  log   {}", paths.log.display());
    println!("  truth {}", paths.truth.display());
    println!("  world {}", paths.world.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_io::carmen::{CarmenConfig, CarmenLog};
    use segslam_io::tum::read_tum;

    #[derive(Debug, clap::Parser)]
    struct Sim {
        #[command(flatten)]
        args: SimArgs,
    }

    #[test]
    fn a_world_name_or_a_world_file_exactly() {
        use clap::Parser;
        let parse =
            |line: &[&str]| Sim::try_parse_from([&["sim", "--out", "x.clf"], line].concat());
        let sim = parse(&["floor-2"]).expect("a floor");
        assert_eq!(sim.args.world.as_deref(), Some("floor-2"));
        let sim = parse(&["--world", "lab.json"]).expect("a file");
        assert_eq!(sim.args.world_file, Some(PathBuf::from("lab.json")));
        let e = parse(&["castle"]).expect_err("unknown").to_string();
        assert!(e.contains("the built-in worlds are: corridor, loop"), "{e}");
        let e = parse(&["loop", "--world", "lab.json"]).expect_err("both").to_string();
        assert!(e.contains("cannot be used with"), "{e}");
        assert!(parse(&[]).is_err(), "neither");
    }

    #[test]
    fn a_world_file_is_simulated_and_written_with_its_world() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-simw-{}", std::process::id()));
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/world-files/l-lab.json");
        let args = SimArgs {
            world: None,
            world_file: Some(file.clone()),
            out: dir.join("lab.clf"),
            seed: 2,
            beams: 180,
            uncalibrated: false,
        };
        run(&args).expect("simulates");
        let written = std::fs::read_to_string(dir.join("lab.world.json")).expect("world file");
        let original = std::fs::read_to_string(&file).expect("fixture");
        assert_eq!(
            segslam_sim::World::from_json_str(&written).expect("written world"),
            segslam_sim::World::from_json_str(&original).expect("fixture world")
        );
        let truth = read_tum(dir.join("lab.truth.tum")).expect("truth");
        assert!(truth.len() > 2000, "{} scans", truth.len());
        let bad = SimArgs { world_file: Some(dir.join("none.json")), ..args };
        let e = run(&bad).expect_err("missing");
        assert!(format!("{e:#}").contains("reading the world file"), "{e:#}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_simulated_log_reads_back_with_the_carmen_reader() {
        let dir = std::env::temp_dir().join(format!("segslam-xtask-sim-{}", std::process::id()));
        let out = dir.join("office.clf");
        let mut config = LogConfig::standard(3);
        config.scan_every = 20;
        let world = worlds::builtin("office").expect("built-in");
        let log = simulate_log(&world, &config).expect("simulates");
        let paths = write_log(&log, &out).expect("writes");

        let back = CarmenLog::load(&paths.log, CarmenConfig::exact()).expect("reads back");
        assert_eq!(back.num_scans(), log.scans.len());
        assert_eq!(back.num_odometry(), log.odometry.len());
        for (read, sim) in back.scans().zip(&log.scans) {
            assert!((read.scan.timestamp - sim.scan.timestamp).abs() < 1e-6);
            assert_eq!(read.scan.len(), sim.scan.len());
            for (a, b) in read.scan.angles.iter().zip(&sim.scan.angles) {
                assert!((a - b).abs() < 1e-6, "beam angle {a} vs {b}");
            }
            for (a, b) in read.scan.ranges.iter().zip(&sim.scan.ranges) {
                // Below range_min the writer stores 0; everything else to the written precision.
                if sim.scan.is_valid_range(*b) {
                    assert!((a - b).abs() < 1e-3, "range {a} vs {b}");
                }
            }
            let (p, q) = (read.odometry_pose, sim.odometry_pose);
            assert!((p.x - q.x).abs() < 1e-5 && (p.y - q.y).abs() < 1e-5);
        }
        let truth = read_tum(&paths.truth).expect("truth reads back");
        assert_eq!(truth.len(), log.scans.len());
        let world_json = std::fs::read_to_string(&paths.world).expect("world file");
        let world_back = segslam_sim::World::from_json_str(&world_json).expect("world parses");
        assert_eq!(world_back.segments().len(), world.segments().len());
        std::fs::remove_dir_all(&dir).ok();
    }
}
