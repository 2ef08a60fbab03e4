//! The conformance suite on `ekf-sequential`, an estimator from outside segslam-estimators.

fn registry() -> segslam_estimators::Registry {
    segslam_example_estimator::registry().expect("ekf-sequential registers")
}

segslam_conformance::suite!(registry(), only = Some("ekf-sequential"));
