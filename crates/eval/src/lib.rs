//! # segslam-eval
//!
//! Evaluation of estimates against ground truth.
//!
//! **Built:** [`nees`]: the NEES of the paper's Eq. 30 per step, and over Monte Carlo runs
//! the ANEES and the median NEES with their chi-square bounds.
//!
//! **Not built yet:** the relations metric of Kümmerle et al. 2009; absolute trajectory
//! error.

pub mod nees;
