//! # segslam-pipeline
//!
//! The SLAM loop of the paper's Fig. 9 / Fig. 12 pseudocode as a library, so that the xtask
//! stays a thin command-line layer.
//!
//! **Not built yet** (issue "Segment SLAM end to end"). What will land here: sources of timed
//! scans and odometry, odometry integration between scans, and the loop predict, extract,
//! associate, update, add, constrain, with per-step hooks and a serde `RunConfig`.
