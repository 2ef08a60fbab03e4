//! The segment constraint linearised on the map line (`EkfConfig::segment_jacobians_on_line`)
//! against the paper's linearisation at the observation, by Monte Carlo: the tree of
//! transformations on the simulated `triangle` world, known ids (the association out of the
//! question), 20 seeds. At the observation the tree is sure of the robot's position along
//! the corridors that no wall observes (`docs/results.md`, "The segment constraint
//! linearised on the map line"); on the line its Monte Carlo ANEES stays in the 95 % band.

use segslam_association::AssociatorConfig;
use segslam_estimators::{EstimatorConfig, TreeConfig};
use segslam_eval::nees::MonteCarloNees;
use segslam_pipeline::{RunConfig, RunOptions, Slam, Source, StepView};
use segslam_sim::{LogConfig, simulate_log, worlds};

const SEEDS: u64 = 20;

/// The robot's NEES at every step of one run (`None` while its covariance is zero).
fn nees(seed: u64, on_line: bool) -> Vec<Option<f64>> {
    let world = worlds::builtin("triangle").expect("built-in world");
    let log = simulate_log(&world, &LogConfig::standard(seed)).expect("simulates");
    let mut config = RunConfig::simulator();
    let mut tree: TreeConfig = EstimatorConfig::from_name("tree")
        .expect("registered")
        .params_as()
        .expect("a tree configuration");
    tree.ekf.segment_jacobians_on_line = on_line;
    config.estimator = EstimatorConfig::new("tree", &tree).expect("valid");
    config.association = AssociatorConfig::from_name("known").expect("known");
    let mut out = Vec::new();
    let mut hook = |v: &StepView<'_>| {
        out.push(v.record.nees);
        Ok(())
    };
    let mut slam = Slam::new(config).expect("valid configuration");
    slam.run(Source::simulated(log), &RunOptions::default(), &mut [&mut hook]).expect("runs");
    out
}

/// The mean Monte Carlo ANEES over the steps and the fraction of steps inside its band.
fn monte_carlo(on_line: bool) -> (f64, f64) {
    let runs: Vec<Vec<Option<f64>>> = (1..=SEEDS).map(|s| nees(s, on_line)).collect();
    let n = runs[0].len();
    assert!(runs.iter().all(|r| r.len() == n), "every run has the same scans");
    let steps: Vec<usize> = (0..n).filter(|&k| runs.iter().all(|r| r[k].is_some())).collect();
    let runs: Vec<Vec<f64>> =
        runs.iter().map(|r| steps.iter().filter_map(|&k| r[k]).collect()).collect();
    let mc = MonteCarloNees::from_runs(&runs, 3, 0.95).expect("statistics");
    let inside = mc.anees.iter().filter(|&&a| mc.anees_band.contains(a)).count();
    let mean = mc.anees.iter().sum::<f64>() / mc.anees.len() as f64;
    (mean, inside as f64 / mc.anees.len() as f64)
}

#[test]
fn the_tree_is_consistent_with_the_segment_jacobians_on_the_line() {
    let (line_mean, line_inside) = monte_carlo(true);
    let (obs_mean, obs_inside) = monte_carlo(false);
    println!(
        "triangle, tree, known ids, {SEEDS} seeds: Monte Carlo ANEES on the line {line_mean:.2} \
         ({:.0} % of the steps in the 95 % band), at the observation {obs_mean:.2} ({:.0} %)",
        100.0 * line_inside,
        100.0 * obs_inside
    );
    assert!(line_inside >= 0.8, "on the line: {:.0} % in the band", 100.0 * line_inside);
    assert!(obs_inside < 0.5, "at the observation: {:.0} % in the band", 100.0 * obs_inside);
    assert!(line_mean < obs_mean, "{line_mean} vs {obs_mean}");
}
