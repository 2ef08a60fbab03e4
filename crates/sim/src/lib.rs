//! # segslam-sim
//!
//! Seeded simulators (ChaCha): the same seed gives the same bytes out.
//!
//! **Not built yet.** What will land here: the consistency scenarios of the paper's Section 2
//! (static robot with one oriented-point landmark, moving robot along evenly spaced features)
//! with a reusable normalised noise sequence; indoor worlds of wall segments with a ray-cast
//! laser, realistic odometry noise and ground truth; range-bearing point-landmark logs.
