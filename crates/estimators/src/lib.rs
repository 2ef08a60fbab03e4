//! # segslam-estimators
//!
//! SLAM estimators behind one object-safe `Estimator` trait.
//!
//! **Not built yet** (issue "Reproduce the paper's inconsistency study"). What will land here:
//! dead reckoning, the standard SPMap EKF-SLAM (paper Eqs. 5-14) with the full covariance in
//! faer, the reference local EKF of Section 2.3.2 (Eq. 29); later shape constraints (Section
//! 3.1), local map joining (3.2), robocentric mapping (3.3), the tree of transformations and its
//! optimistic version (3.4), and modern consistency fixes (first-estimates Jacobians,
//! observability constraints).
