//! # segslam-sim
//!
//! Seeded simulators (ChaCha): the same seed gives the same bytes out.
//!
//! **Built:** [`consistency`], the consistency scenarios of the paper's Section 2 (static
//! robot with one oriented-point landmark, moving robot along evenly spaced features) with a
//! reusable normalised noise sequence, and the analyses the paper reports on them.
//!
//! **Not built yet:** indoor worlds of wall segments with a ray-cast laser, realistic
//! odometry noise and ground truth; range-bearing point-landmark logs.

pub mod consistency;
