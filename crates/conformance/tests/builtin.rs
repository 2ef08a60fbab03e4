//! The conformance suite over every built-in estimator, its default configuration and each
//! variant its registration lists.

segslam_conformance::suite!(segslam_estimators::Registry::builtin());

#[test]
fn every_builtin_estimator_and_variant_is_a_subject() {
    let registry = segslam_estimators::Registry::builtin();
    let subjects = segslam_conformance::subjects(&registry, None).expect("subjects");
    for name in registry.names() {
        assert!(subjects.iter().any(|s| s.label == name), "{name} not under test");
    }
    assert!(subjects.iter().any(|s| s.label == "ekf (range-bearing)"));
    assert!(subjects.len() > registry.names().len(), "the variants are under test too");
    let only = segslam_conformance::subjects(&registry, Some("ekf-shape")).expect("known");
    assert!(only.iter().all(|s| s.name() == "ekf-shape") && !only.is_empty());
    assert!(segslam_conformance::subjects(&registry, Some("ukf")).is_err());
}
