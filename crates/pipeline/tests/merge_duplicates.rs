//! Merging a wall mapped twice (`EkfConfig::merge_duplicates`): on the simulated `loop`
//! world with JCBB at 99.9 % (`fixtures/configs/simulator-wide-gates.toml`), seed 8, the
//! standard EKF maps a second copy of wall 6 at a scan that failed the gates (step 57) and
//! pairs with it instead of the original at step 224, and stays overconfident until the loop
//! closes (`docs/results.md`, "The presets now", the run looked at). Merged once the two
//! overlap, the run's mean NEES stays near the 3 of a consistent filter. The same for the
//! tree of transformations, whose copy is in another frame than the original (the merge goes
//! through the chain).

use segslam_estimators::{EkfConfig, EstimatorConfig, TreeConfig};
use segslam_pipeline::{RunConfig, RunOptions, Slam, Source, StepView};
use segslam_sim::{LogConfig, simulate_log, worlds};

/// `(mean NEES, features at the end, fusions)` of `estimator` on `loop`, seed 8, the wide
/// gates.
fn run(estimator: &str, merge: bool) -> (f64, usize, usize) {
    let world = worlds::builtin("loop").expect("built-in world");
    let log = simulate_log(&world, &LogConfig::standard(8)).expect("simulates");
    let path =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/configs/simulator-wide-gates.toml");
    let mut config =
        RunConfig::from_toml(&std::fs::read_to_string(path).expect("the fixture")).expect("valid");
    let ekf = EkfConfig { merge_duplicates: merge, ..EkfConfig::robust() };
    config.estimator = if estimator == "tree" {
        EstimatorConfig::new(estimator, &TreeConfig { ekf, ..TreeConfig::robust() })
    } else {
        EstimatorConfig::new(estimator, &ekf)
    }
    .expect("valid");
    let (mut nees, mut fused) = (Vec::new(), 0);
    let mut hook = |v: &StepView<'_>| {
        nees.extend(v.record.nees);
        fused += v.report.map_or(0, |r| r.fused.len());
        Ok(())
    };
    let mut slam = Slam::new(config).expect("valid configuration");
    let r =
        slam.run(Source::simulated(log), &RunOptions::default(), &mut [&mut hook]).expect("runs");
    (nees.iter().sum::<f64>() / nees.len() as f64, r.features.len(), fused)
}

fn check(estimator: &str) {
    let (off, off_features, off_fused) = run(estimator, false);
    let (on, on_features, on_fused) = run(estimator, true);
    println!(
        "loop, seed 8, wide gates, {estimator}: mean NEES {off:.2} ({off_features} features) \
         without merging, {on:.2} ({on_features} features, {on_fused} fusions) with it"
    );
    assert_eq!(off_fused, 0, "nothing merges when it is off");
    assert!(on_fused > 0, "no duplicate merged");
    assert!(on_features < off_features, "{on_features} >= {off_features}");
    assert!(off > 8.0, "the run without merging is no longer the overconfident one: {off}");
    assert!(on < 4.0, "merging did not keep the run consistent: {on}");
}

#[test]
fn a_wall_mapped_twice_is_merged_and_the_run_stays_consistent() {
    check("ekf");
}

#[test]
fn the_tree_merges_a_wall_mapped_twice_through_the_chain() {
    check("tree");
}
