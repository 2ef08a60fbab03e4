//! # segslam-io
//!
//! Real data in, results out, in the formats the robotics world uses.
//!
//! **In:**
//! - [`carmen`]: CARMEN logs (plain or gzip), `ODOM`, `FLASER`, `RLASER`, `ROBOTLASER1`;
//!   a streaming reader with constant memory ([`CarmenReader`]) and a whole-log loader
//!   sorted by timestamp ([`CarmenLog`]); unknown message types counted and skipped.
//! - [`datasets`]: the datasets under `$SEGSLAM_DATA` with their reading conventions, and
//!   [`Dataset::open`] for a dataset folder (log + relations).
//! - [`relations`]: the relations files of Kümmerle et al. 2009 (the metric is in
//!   `segslam-eval`).
//! - [`synth`]: odometry synthesised, with seeded noise, from SLAM-corrected poses
//!   (Belgioioso), the corrected poses kept as the reference.
//! - [`mod@mcap`] (feature `mcap`): segslam's own channels and `foxglove.LaserScan` JSON
//!   channels.
//! - [`tum`]: TUM trajectories.
//! - [`rblog`]: rb-logs, plain text range-bearing logs of point landmarks (read and write).
//!
//! **Out:**
//! - [`carmen::CarmenWriter`] and [`simlog::write_simulated_log`]: CARMEN logs (`ODOM` +
//!   `ROBOTLASER1`), the agreed format of simulated runs, with their ground truth (TUM) and
//!   world (JSON).
//! - [`tum`]: TUM trajectories (`t x y z qx qy qz qw`), readable by `evo`.
//! - [`map`]: map snapshots (segments with their covariances) as JSON and SVG.
//! - [`mcap::RunRecorder`] (feature `mcap`): an MCAP file of a run that opens in Foxglove
//!   without configuration (`foxglove.LaserScan`, `foxglove.PoseInFrame`,
//!   `foxglove.SceneUpdate`, `foxglove.FrameTransform`, JSON encoding with their JSON
//!   schemas), plus exact `segslam.*` channels for a lossless round trip.
//!
//! Every error ([`IoError`]) names the file, and for text formats the line, the field and
//! what was expected. No input makes a reader panic, and no count read from a file sizes an
//! allocation before it has been checked.
//!
//! ```
//! use segslam_io::carmen::{CarmenConfig, CarmenReader, CarmenRecord};
//! let log = "ODOM 0.0 0.0 0.0 0 0 0 1.0 host 1.0\n\
//!            FLASER 3 1.0 2.0 81.91 0 0 0 0 0 0 1.1 host 1.1\n";
//! let reader = CarmenReader::from_reader(log.as_bytes(), "example.clf", CarmenConfig::default())?;
//! let records: Vec<CarmenRecord> = reader.collect::<Result<_, _>>()?;
//! let CarmenRecord::Scan(s) = &records[1] else { unreachable!() };
//! assert_eq!(s.scan.len(), 3);
//! assert!(!s.scan.is_valid_range(81.91)); // a "no return" reading
//! # Ok::<(), segslam_io::IoError>(())
//! ```
//!
//! **Architecture invariant:** io depends on `segslam-geometry` (sensor and map types) and
//! `segslam-eval` (its plain trajectory and relation types), never on estimators: a run is
//! recorded from neutral geometry types.

pub mod carmen;
pub mod datasets;
mod error;
mod files;
pub mod map;
#[cfg(feature = "mcap")]
pub mod mcap;
pub mod rblog;
pub mod relations;
pub mod ros2;
pub mod simlog;
pub mod synth;
mod text;
pub mod tum;

pub use carmen::{CarmenConfig, CarmenLog, CarmenReader, CarmenRecord};
pub use datasets::Dataset;
pub use error::{IoError, ParseError};
