//! # segslam-association
//!
//! Data association between observed features and map features.
//!
//! **Not built yet** (issue "Data association: individual compatibility, nearest neighbour and
//! a true JCBB"). What will land here: the `CompatibilityModel` trait that estimators implement
//! (this crate never depends on estimators), individual compatibility gating, nearest neighbour,
//! and Joint Compatibility Branch and Bound with an incrementally grown Cholesky factor.
