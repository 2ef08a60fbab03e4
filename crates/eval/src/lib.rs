//! # segslam-eval
//!
//! Evaluation of estimates against ground truth.
//!
//! **Not built yet.** What will land here: NEES per step, median NEES and ANEES over Monte
//! Carlo runs with their chi-square bounds; the relations metric of Kummerle et al. 2009;
//! absolute trajectory error.
