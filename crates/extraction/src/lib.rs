//! # segslam-extraction
//!
//! Turns a [`LaserScan`](segslam_geometry::LaserScan) into SPMap segment observations in the
//! robot frame, each with its 2x2 perturbation covariance (perpendicular offset and angle).
//!
//! **Not built yet** (issue "Indoor world simulator with a ray-cast laser, and segment
//! extraction"). What will land here: range validity checks, adaptive breakpoint clustering,
//! recursive split and merge, total-least-squares fits with covariances propagated from the
//! per-beam noise, and per-scan diagnostics. Extraction never fails on a malformed scan: it
//! returns segments and diagnostics.
