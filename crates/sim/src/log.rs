//! Whole simulated logs: a world, a trajectory through it, odometry and laser scans, with the
//! ground truth kept beside them.
//!
//! [`simulate_log`] drives the world's route; [`simulate_log_along`] takes any trajectory. The
//! odometry and the laser draw from two separate `ChaCha8` streams of the same seed, so changing
//! the laser (beam count, noise) leaves the odometry noise unchanged, and the same
//! configuration and seed give the same log, bit for bit.
//!
//! A [`SimulatedLog`] holds everything a log file needs (io writes it as CARMEN `ODOM` and
//! `ROBOTLASER1` lines, `<log>.truth.tum` and `<log>.world.json`): the odometry messages in
//! the odometry frame, each scan with its odometry pose and true pose at the scan time, the
//! true wall of every beam, and the world.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use crate::laser::{LaserConfig, take_scan};
use crate::odometry::{OdometryConfig, odometry_poses};
use crate::trajectory::{TimedPose, Trajectory, TrajectoryConfig, follow_route};
use crate::{SimError, World};

/// `ChaCha8` stream of the odometry noise.
const ODOMETRY_STREAM: u64 = 1;
/// `ChaCha8` stream of the laser noise.
const LASER_STREAM: u64 = 2;

/// Everything that defines a simulated log besides the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LogConfig {
    /// How the robot drives (and the rate of the odometry messages).
    pub trajectory: TrajectoryConfig,
    /// The odometry model.
    pub odometry: OdometryConfig,
    /// The laser.
    pub laser: LaserConfig,
    /// One scan every this many odometry messages (the first scan at the first message).
    pub scan_every: usize,
    /// Time of the first message (s).
    pub start_time: f64,
    /// The seed of every random draw.
    pub seed: u64,
}

impl LogConfig {
    /// The default log: [`TrajectoryConfig::indoor`] (odometry at 20 Hz), calibrated odometry
    /// noise, a 361-beam laser, a scan every 4 messages (5 Hz, the rate of the paper's SICK
    /// lasers), starting at time 0, with `seed`.
    #[must_use]
    pub fn standard(seed: u64) -> Self {
        Self {
            trajectory: TrajectoryConfig::indoor(),
            odometry: OdometryConfig::calibrated(),
            laser: LaserConfig::beams_361(),
            scan_every: 4,
            start_time: 0.0,
            seed,
        }
    }

    /// [`standard`](Self::standard) with the uncalibrated odometry of the paper's B21r
    /// ([`OdometryConfig::uncalibrated`]).
    #[must_use]
    pub fn uncalibrated(seed: u64) -> Self {
        Self { odometry: OdometryConfig::uncalibrated(), ..Self::standard(seed) }
    }

    /// Checks every part.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        self.trajectory.validate()?;
        self.odometry.validate()?;
        self.laser.validate()?;
        if self.scan_every == 0 {
            return Err(SimError::Config { what: "scan_every", value: 0.0, range: "≥ 1" });
        }
        if !self.start_time.is_finite() {
            return Err(SimError::Config {
                what: "start_time",
                value: self.start_time,
                range: "finite",
            });
        }
        Ok(())
    }
}

/// One scan of a simulated log, with its truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatedScan {
    /// The scan (sensor frame; `robot_from_sensor` set; uniform beam angles).
    pub scan: LaserScan,
    /// The odometry pose at the scan's time (odometry frame): the robot pose of a CARMEN
    /// `ROBOTLASER1` line.
    pub odometry_pose: Pose2,
    /// The true pose `world_from_robot` at the scan's time.
    pub world_from_robot: Pose2,
    /// For each beam, the world segment its reading comes from (`None`: invalid reading).
    pub hits: Vec<Option<usize>>,
}

/// A simulated log: what a real log holds, plus the truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatedLog {
    /// The world the log was taken in.
    pub world: World,
    /// The configuration it was made with (its seed included).
    pub config: LogConfig,
    /// Odometry messages ([`OdometryReading::Pose`] in the odometry frame), one per
    /// ground-truth sample, in time order.
    pub odometry: Vec<Odometry>,
    /// Ground truth `world_from_robot` at every odometry message.
    pub ground_truth: Vec<TimedPose>,
    /// The scans, in time order; each one's time is that of an odometry message.
    pub scans: Vec<SimulatedScan>,
}

impl SimulatedLog {
    /// The true pose at each scan, `(timestamp, world_from_robot)`: the lines of
    /// `<log>.truth.tum`.
    pub fn scan_truth(&self) -> impl Iterator<Item = TimedPose> + '_ {
        self.scans
            .iter()
            .map(|s| TimedPose { timestamp: s.scan.timestamp, pose: s.world_from_robot })
    }

    /// Length of the true path (m).
    #[must_use]
    pub fn path_length(&self) -> f64 {
        Trajectory { poses: self.ground_truth.clone() }.path_length()
    }

    /// Duration from the first to the last message (s).
    #[must_use]
    pub fn duration(&self) -> f64 {
        match (self.ground_truth.first(), self.ground_truth.last()) {
            (Some(a), Some(b)) => b.timestamp - a.timestamp,
            _ => 0.0,
        }
    }
}

/// Simulates a log along the world's own route ([`World::route`]).
///
/// # Errors
/// [`SimError::InvalidRoute`] if the world has no route of two distinct waypoints; as
/// [`simulate_log_along`] otherwise.
pub fn simulate_log(world: &World, config: &LogConfig) -> Result<SimulatedLog, SimError> {
    config.validate()?;
    let route = world.route();
    if route.len() < 2 {
        return Err(SimError::InvalidRoute(format!(
            "world `{}` has {} route waypoint(s); a log needs at least 2",
            world.name(),
            route.len()
        )));
    }
    let trajectory = follow_route(&route, &config.trajectory, config.start_time)?;
    simulate_log_along(world, &trajectory, config)
}

/// Simulates a log along a given ground-truth trajectory (its samples are the odometry
/// messages; `config.trajectory` is not used).
///
/// # Errors
/// [`SimError::Config`] for a bad configuration or a non-finite pose in the trajectory.
pub fn simulate_log_along(
    world: &World,
    trajectory: &Trajectory,
    config: &LogConfig,
) -> Result<SimulatedLog, SimError> {
    config.validate()?;
    let mut odometry_rng = ChaCha8Rng::seed_from_u64(config.seed);
    odometry_rng.set_stream(ODOMETRY_STREAM);
    let mut laser_rng = ChaCha8Rng::seed_from_u64(config.seed);
    laser_rng.set_stream(LASER_STREAM);

    if let Some(bad) =
        trajectory.poses.iter().find(|p| !(p.pose.is_finite() && p.timestamp.is_finite()))
    {
        return Err(SimError::Config {
            what: "trajectory sample",
            value: bad.timestamp,
            range: "finite pose and timestamp",
        });
    }
    let poses = odometry_poses(&trajectory.poses, &config.odometry, &mut odometry_rng)?;
    let mut scans = Vec::with_capacity(trajectory.len() / config.scan_every + 1);
    for (truth, odometry_pose) in trajectory.poses.iter().zip(&poses).step_by(config.scan_every) {
        let beams = take_scan(&config.laser, world, &truth.pose, truth.timestamp, &mut laser_rng)?;
        scans.push(SimulatedScan {
            scan: beams.scan,
            odometry_pose: *odometry_pose,
            world_from_robot: truth.pose,
            hits: beams.hits,
        });
    }
    Ok(SimulatedLog {
        world: world.clone(),
        config: *config,
        odometry: trajectory
            .poses
            .iter()
            .zip(poses)
            .map(|(t, pose)| Odometry {
                timestamp: t.timestamp,
                reading: OdometryReading::Pose(pose),
            })
            .collect(),
        ground_truth: trajectory.poses.clone(),
        scans,
    })
}
