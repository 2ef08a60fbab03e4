//! The arguments of `cargo xtask run`.

use std::path::PathBuf;

use clap::builder::PossibleValuesParser;
use clap::{ArgGroup, Args, ValueEnum};
use segslam_association::AssociatorConfig;
use segslam_pipeline::IncrementSource;
use segslam_sim::worlds;

/// Where the odometry of a ROS 2 bag comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum BagOdometryArg {
    /// An `Odometry` topic when the bag has one, else TF.
    Auto,
    /// The `Odometry` topic (`--odom-topic`, default `/odom` or the only one).
    Topic,
    /// TF: `--odom-frame -> --base-frame` on `/tf`.
    Tf,
}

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
#[command(group(
    ArgGroup::new("source").required(true).args(["dataset", "input", "sim", "world"])
))]
pub(crate) struct RunArgs {
    /// A dataset under `$SEGSLAM_DATA` (intel, aces, fr079, mit-csail, fr-clinic,
    /// mit-killian, belgioioso, or any folder with one log).
    #[arg(long, value_name = "NAME")]
    pub(crate) dataset: Option<String>,
    /// A log file: CARMEN (`.clf`, `.log`, plain or `.gz`; a simulated log's
    /// `<log>.truth.tum` and `<log>.world.json` are picked up), MCAP (`.mcap`) or an rb-log
    /// of range-bearing point landmarks (`.rblog`).
    #[arg(long, value_name = "FILE")]
    pub(crate) input: Option<PathBuf>,
    /// Simulate a built-in world and run on it: corridor, loop, two-loops, triangle, office,
    /// or a generated floor of n blocks, floor-<n> (n from 1 to 64).
    #[arg(long, value_name = "WORLD", value_parser = world_name)]
    pub(crate) sim: Option<String>,
    /// Simulate the world of a world file (JSON, `docs/worlds.md`) and run on it; the file
    /// is validated first, its route included (0.3 m clearance).
    #[arg(long, value_name = "FILE.json")]
    pub(crate) world: Option<PathBuf>,
    /// The estimator (overrides the configuration's): a registered name.
    #[arg(long, value_name = "NAME")]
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
    /// Seed of the simulation (`--sim`, `--world`, default 1) or of the synthetic odometry
    /// (belgioioso, default 0).
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Process only the first N scans.
    #[arg(long, value_name = "N")]
    pub(crate) max_scans: Option<usize>,
    /// Which odometry of a CARMEN log to use (overrides the configuration's).
    #[arg(long, value_enum)]
    pub(crate) odometry: Option<OdometryArg>,
    /// `--input BAG`: the `LaserScan` topic (default `/scan`, or the only one).
    #[arg(long, value_name = "TOPIC")]
    pub(crate) scan_topic: Option<String>,
    /// `--input BAG`: where the odometry comes from.
    #[arg(long, value_enum, default_value_t = BagOdometryArg::Auto)]
    pub(crate) odom_from: BagOdometryArg,
    /// `--input BAG`: the `Odometry` topic (default `/odom`, or the only one).
    #[arg(long, value_name = "TOPIC")]
    pub(crate) odom_topic: Option<String>,
    /// `--input BAG`: the odometry frame of TF.
    #[arg(long, value_name = "FRAME", default_value = "odom")]
    pub(crate) odom_frame: String,
    /// `--input BAG`: the robot's frame (TF odometry, the laser's mounting).
    #[arg(long, value_name = "FRAME", default_value = "base_link")]
    pub(crate) base_frame: String,
    /// `--input BAG`: the reference topic (`PoseStamped` or `PoseWithCovarianceStamped`;
    /// default the only one).
    #[arg(long, value_name = "TOPIC")]
    pub(crate) reference_topic: Option<String>,
    /// Where the estimator's increments come from (overrides the configuration's): the
    /// wheels, scan matching, or both fused (`docs/scan-matching.md`).
    #[arg(long, value_parser = PossibleValuesParser::new(IncrementSource::NAMES))]
    pub(crate) increments: Option<String>,
    /// A relations file (Kümmerle et al. 2009) to evaluate against (datasets bring theirs).
    #[arg(long, value_name = "FILE")]
    pub(crate) relations: Option<PathBuf>,
    /// A reference trajectory (TUM) for ATE and NEES (simulated logs bring theirs).
    #[arg(long, value_name = "FILE.tum")]
    pub(crate) reference: Option<PathBuf>,
    /// `--sim`, `--world`: laser preset, 180, 361 or 720 beams.
    #[arg(long, default_value_t = 361)]
    pub(crate) beams: usize,
    /// `--sim`, `--world`: odometry with the paper's uncalibrated systematic error (about 6 %).
    #[arg(long)]
    pub(crate) uncalibrated: bool,
    /// `--sim`, `--world`: the simulated odometry's random noise, its standard deviations
    /// scaled by K (what the estimator assumes stays the configuration's
    /// `odometry.noise`).
    #[arg(long, value_name = "K", default_value_t = 1.0)]
    pub(crate) noise_scale: f64,
    /// Do not write `run.mcap` (faster batch runs).
    #[arg(long)]
    pub(crate) no_mcap: bool,
    /// Also write the run as a ROS 2 bag into this new folder: scans, odometry, TF, the
    /// estimate with its covariance, the map as markers and the path.
    #[arg(long, value_name = "BAG")]
    pub(crate) ros2_out: Option<PathBuf>,
    /// Refuse a log with a bad record or a cut gzip stream in the middle; by default the
    /// run covers the records before it and `summary.json` says where and why it was cut.
    #[arg(long)]
    pub(crate) strict: bool,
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

/// Parses a `--sim` world name: a built-in one or `floor-<n>`, with the choices listed on
/// error.
pub(crate) fn world_name(name: &str) -> Result<String, String> {
    worlds::check_name(name).map(|()| name.to_owned()).map_err(|e| e.to_string())
}

impl RunArgs {
    /// How a ROS 2 bag is read, from the `--input BAG` options.
    pub(crate) fn ros2_log_config(&self) -> segslam_io::ros2::Ros2LogConfig {
        use segslam_io::ros2::OdometrySource;
        segslam_io::ros2::Ros2LogConfig {
            scan_topic: self.scan_topic.clone(),
            odometry: match self.odom_from {
                BagOdometryArg::Auto => OdometrySource::Auto,
                BagOdometryArg::Topic => OdometrySource::Topic,
                BagOdometryArg::Tf => OdometrySource::Tf,
            },
            odometry_topic: self.odom_topic.clone(),
            odom_frame: self.odom_frame.clone(),
            base_frame: self.base_frame.clone(),
            reference_topic: self.reference_topic.clone(),
        }
    }

    /// Arguments for a simulated run of the world called `world` (a name for `--sim`; `world`,
    /// the world file, stays `None`) with every option at its default.
    pub(crate) fn sim(world: &str) -> Self {
        Self {
            dataset: None,
            input: None,
            sim: Some(world.into()),
            world: None,
            estimator: None,
            assoc: None,
            config: None,
            out: None,
            seed: None,
            max_scans: None,
            odometry: None,
            scan_topic: None,
            odom_from: BagOdometryArg::Auto,
            odom_topic: None,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            reference_topic: None,
            increments: None,
            relations: None,
            reference: None,
            beams: 361,
            uncalibrated: false,
            noise_scale: 1.0,
            no_mcap: false,
            ros2_out: None,
            strict: false,
            no_plots: false,
            map_every: 20,
            quiet: false,
            print_config: false,
        }
    }
}
