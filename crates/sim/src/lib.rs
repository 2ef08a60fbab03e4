//! # segslam-sim
//!
//! Seeded simulators (`ChaCha8`): the same configuration and seed give the same bytes out.
//!
//! ## The paper's Section 2 scenarios
//!
//! [`consistency`]: the consistency scenarios of the paper's Section 2 (static
//! robot with one oriented-point landmark, moving robot along evenly spaced features) with a
//! reusable normalised noise sequence, and the analyses the paper reports on them.
//!
//! ## Indoor worlds with a ray-cast laser
//!
//! - [`World`]: wall segments and clutter (boxes, round pillars as polygons), loaded from and
//!   saved to a small JSON format ([`World::from_json_str`], [`World::to_json_string`]); ray
//!   casting through a parry2d-f64 BVH. Every straight piece has an index, which is what the
//!   laser reports as the true wall of a hit. [`World::check_route`] checks that a route is
//!   drivable with a clearance ([`RouteCheck`]); [`World::from_world_file`] parses, builds and
//!   checks a world file's text, naming the file in its errors.
//! - [`worlds`]: the built-in worlds `corridor`, `loop`, `two-loops`, `triangle` and `office`,
//!   each with a route ([`worlds::builtin`]), and the generated floors `floor-<n>` for cost
//!   growth ([`worlds::floor`]); [`worlds::by_name`] takes any of these names.
//! - [`random`]: random drivable worlds from a seed (corridor loops of any angles with rooms,
//!   corridors, cluttered halls), for soak tests ([`random::random_world`]).
//! - [`trajectory`]: a route of waypoints turned into ground-truth poses at a fixed rate
//!   (straight legs, rounded corners, turns on the spot).
//! - [`odometry`]: odometry messages with random noise from
//!   [`OdometryNoise`](segslam_geometry::OdometryNoise) plus a configurable systematic scale and
//!   drift error (the paper's uncalibrated 6 %).
//! - [`laser`]: beam count, field of view, range limits, range and bearing noise, dropouts;
//!   presets of 180, 361 and 720 beams.
//! - [`log`]: a whole [`SimulatedLog`] (scans, odometry, ground truth, the true wall of every
//!   beam, the world), which io writes to disk as a CARMEN log with `<log>.truth.tum` and
//!   `<log>.world.json` beside it.
//!
//! ```
//! use segslam_sim::{LogConfig, simulate_log, worlds};
//!
//! let world = worlds::builtin("office")?;
//! let mut config = LogConfig::standard(42);
//! config.scan_every = 40; // one scan every 2 s, to keep the example short
//! let log = simulate_log(&world, &config)?;
//! assert!(log.scans.len() > 50);
//! let first = &log.scans[0];
//! assert_eq!(first.scan.len(), 361);
//! // The true wall of every valid beam is known.
//! for (i, hit) in first.hits.iter().enumerate() {
//!     assert_eq!(hit.is_some(), first.scan.is_valid_range(first.scan.ranges[i]));
//! }
//! # Ok::<(), segslam_sim::SimError>(())
//! ```
//!
//! ## Range-bearing point landmarks
//!
//! [`rblog`]: a random landmark field, a robot driving laps of a rectangle, odometry and
//! range-bearing observations with ground truth: the content of an rb-log, which io writes
//! (`segslam_io::rblog`).
//!
//! **Architecture invariant:** this crate never touches the filesystem; worlds are read from
//! and written to strings, readers and writers that the caller (io, xtask, tests) opens.

pub mod consistency;
mod error;
pub mod laser;
pub mod log;
pub mod odometry;
pub mod random;
pub mod rblog;
pub mod trajectory;
pub mod world;
pub mod worlds;

pub use error::SimError;
pub use laser::{LaserConfig, SimulatedBeams, take_scan};
pub use log::{LogConfig, SimulatedLog, SimulatedScan, simulate_log, simulate_log_along};
pub use odometry::{OdometryConfig, simulate_odometry};
pub use trajectory::{TimedPose, Trajectory, TrajectoryConfig, follow_route};
pub use world::{
    Obstacle, ROUTE_CLEARANCE, RayHit, RouteCheck, RouteClearance, SegmentSource, World,
    WorldSegment, WorldSpec,
};
