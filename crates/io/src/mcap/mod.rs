//! MCAP output of a run that opens in Foxglove without configuration, and MCAP input.
//!
//! # Output: [`RunRecorder`]
//!
//! Every message is JSON (`message_encoding = "json"`) on a channel whose schema has the
//! `jsonschema` encoding and the Foxglove schema name, so that Foxglove's 3D panel shows it
//! as is. Frames: `map` (world) → `base_link` (robot) → `laser` (sensor), and
//! `map` → `truth` for a reference trajectory (names in [`FrameNames`]).
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/scan` | `foxglove.LaserScan` | each scan in frame `laser` (invalid readings as 0 unless [`RecorderConfig::hide_invalid_ranges`] is off) |
//! | `/tf` | `foxglove.FrameTransform` | `map → base_link` at each estimate, `base_link → laser` when it changes, `map → truth` at each reference pose |
//! | `/pose` | `foxglove.PoseInFrame` | the estimated robot pose in `map` |
//! | `/pose/covariance` | `foxglove.SceneUpdate` | the ±k σ ellipse of the estimate's x-y covariance |
//! | `/truth/pose` | `foxglove.PoseInFrame` | the reference pose in `map` |
//! | `/map` | `foxglove.SceneUpdate` | map segments (a `LINE_LIST`) and their ±k σ uncertainty bands (`LINE_LOOP`s) |
//! | `/segslam/scan` | `segslam.LaserScan` | the scan, exactly |
//! | `/segslam/odometry` | `segslam.Odometry` | odometry, exactly |
//! | `/segslam/estimate` | `segslam.PoseEstimate` | estimate (and covariance), exactly |
//! | `/segslam/reference` | `segslam.PoseEstimate` | reference pose, exactly |
//! | `/segslam/map` | `segslam.MapSnapshot` | the map (the [`crate::map`] JSON document), exactly |
//!
//! Log times are the data's timestamps in nanoseconds (timestamps must be ≥ 0). The
//! `segslam/*` channels make the file a lossless record of the run (read back by
//! [`McapRun::read`]); the `foxglove.*` channels are for viewing.
//!
//! # Input: [`McapSource`], [`McapRun`]
//!
//! segslam's own channels, and `foxglove.LaserScan` and `foxglove.PoseInFrame` channels in
//! JSON from any producer (ranges taken as evenly spaced from `start_angle` to `end_angle`;
//! the scan's `pose` in its frame becomes `robot_from_sensor`, and `range_min`/`range_max`
//! come from [`McapReadConfig`]). Other channels are counted and skipped.
//!
//! # Layout
//!
//! The writer is `recorder` ([`RunRecorder`] and its configuration), with the JSON it writes
//! built by `foxglove`; the reader is `reader` ([`McapSource`] and the [`McapItem`]s it
//! decodes, from the messages `linear` reads) and `run` ([`McapRun`], a whole file in memory); [`schema`] holds the JSON
//! schemas.

pub mod schema;

mod foxglove;
mod linear;
mod reader;
mod recorder;
mod run;

pub use self::reader::{
    MAX_EXPANSION, McapItem, McapReadConfig, McapSource, PoseRecord, ScanOrigin,
};
pub use self::recorder::{FrameNames, McapCompression, RecorderConfig, RunRecorder};
pub use self::run::McapRun;
