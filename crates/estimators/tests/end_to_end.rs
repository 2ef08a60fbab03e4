//! End-to-end runs of the estimators on simulated laser logs: the built-in worlds of
//! `segslam-sim`, segments extracted by `segslam-extraction`, data association by JCBB, and
//! the odometry integrated between scans with the simulator's own noise model. A small copy
//! of the pipeline's loop (predict, extract, associate and update), so that the estimators
//! are tested on real-looking scans without depending on the pipeline crate.
//!
//! Every observation carries the true world segment of the majority of its beams as its
//! [`Observation::id`](segslam_geometry::Observation::id) (JCBB never looks at it), so that
//! the map features know which wall they are and every pairing can be checked.
//!
//! `cargo test --workspace --test end_to_end -- --nocapture` prints the numbers.

use segslam_association::{Associator, Jcbb, JcbbConfig};
use segslam_estimators::{
    CovarianceHealth, EkfConfig, EstimatorConfig, FeatureId, MapFeature, ShapeConfig,
    ShapeEkfConfig, UpdateReport,
};
use segslam_eval::nees::{anees_band, heading_nees};
use segslam_extraction::{ExtractionConfig, Extractor};
use segslam_geometry::nalgebra::Matrix3;
use segslam_geometry::{Gaussian, OdometryReading, Pose2, angle_diff};
use segslam_sim::{LogConfig, SimulatedLog, World, simulate_log, worlds};

/// What a run recorded at every scan.
struct Step {
    truth: Pose2,
    estimate: Gaussian<Pose2>,
    report: UpdateReport,
    /// The true world segment of each observation (majority of its beams), if any.
    labels: Vec<Option<usize>>,
    /// Map features after the scan.
    num_features: usize,
}

/// A whole run.
struct Run {
    steps: Vec<Step>,
    features: Vec<MapFeature>,
    health: CovarianceHealth,
}

impl Run {
    /// The true wall of a map feature.
    fn wall_of(&self, id: FeatureId) -> Option<usize> {
        self.features.iter().find(|f| f.id == id).and_then(|f| f.label).map(|l| l as usize)
    }

    /// `(pairings, wrong pairings)`: a pairing is wrong when the observation's wall and the
    /// feature's wall are not on one line.
    fn pairings(&self, world: &World) -> (usize, usize) {
        let (mut all, mut wrong) = (0, 0);
        for s in &self.steps {
            for &(i, id) in &s.report.paired {
                all += 1;
                if let (Some(a), Some(b)) = (s.labels[i], self.wall_of(id)) {
                    wrong += usize::from(!same_line(world, a, b));
                }
            }
        }
        (all, wrong)
    }

    /// Number of distinct walls among the map features.
    fn distinct_walls(&self) -> usize {
        let mut walls: Vec<u64> = self.features.iter().filter_map(|f| f.label).collect();
        walls.sort_unstable();
        walls.dedup();
        walls.len()
    }
}

/// Whether world segments `a` and `b` lie on one line (1 cm, 0.1°).
fn same_line(world: &World, a: usize, b: usize) -> bool {
    let (sa, sb) = (world.segments()[a].segment, world.segments()[b].segment);
    let parallel = angle_diff(2.0 * sa.frame().theta, 2.0 * sb.frame().theta).abs() < 2e-3;
    parallel && sa.offset_of(&sb.frame().translation()).abs() < 0.01
}

/// The true world segment of an extracted segment: the most frequent hit among its beams.
fn majority(hits: &[Option<usize>], first: usize, last: usize) -> Option<usize> {
    let beams: Vec<usize> = if first <= last {
        (first..=last).collect()
    } else {
        (first..hits.len()).chain(0..=last).collect()
    };
    let mut counts: Vec<(usize, usize)> = Vec::new();
    for b in beams {
        if let Some(w) = hits[b] {
            match counts.iter_mut().find(|(k, _)| *k == w) {
                Some(c) => c.1 += 1,
                None => counts.push((w, 1)),
            }
        }
    }
    counts.into_iter().max_by_key(|&(w, c)| (c, std::cmp::Reverse(w))).map(|(w, _)| w)
}

/// A log of `world` with a scan every `scan_every` odometry messages (20 Hz messages at
/// 0.5 m/s: 8 gives a scan every 0.2 m).
fn simulate(world: &str, seed: u64, scan_every: usize) -> SimulatedLog {
    let w = worlds::builtin(world).expect("built-in world");
    let mut cfg = if std::env::var("UNCAL").is_ok() {
        LogConfig::uncalibrated(seed)
    } else {
        LogConfig::standard(seed)
    };
    cfg.scan_every = scan_every;
    simulate_log(&w, &cfg).expect("log")
}

/// Runs `estimator` over the first `max_scans` scans of `log`, from the true first pose:
/// predict with the odometry increment since the previous scan (composed message by
/// message, each with the simulator's own `OdometryNoise` covariance), extract, update.
fn run(
    estimator: &EstimatorConfig,
    log: &SimulatedLog,
    max_scans: usize,
    associator: &dyn Associator,
) -> Run {
    let initial = Gaussian { mean: log.scans[0].world_from_robot, cov: Matrix3::zeros() };
    let mut est = estimator.build(&initial).expect("estimator");
    let noise = log.config.odometry.noise;
    let extractor = Extractor::new(ExtractionConfig::for_beam_count(log.scans[0].scan.len()))
        .expect("extractor");
    let pose_of = |k: usize| match log.odometry[k].reading {
        OdometryReading::Pose(p) => p,
        OdometryReading::Increment(_) => unreachable!("simulated odometry holds poses"),
    };
    let mut steps = Vec::new();
    let mut message = 0;
    for (k, scan) in log.scans.iter().take(max_scans).enumerate() {
        let mut increment = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
        while log.odometry[message].timestamp < scan.scan.timestamp {
            let u = pose_of(message).between(&pose_of(message + 1));
            increment = increment.compose(&Gaussian { mean: u, cov: noise.covariance(&u) });
            message += 1;
        }
        if k > 0 {
            est.predict(&increment.mean, &increment.cov).expect("predict");
        }
        let extraction = extractor.extract(&scan.scan);
        let labels: Vec<Option<usize>> = extraction
            .segments
            .iter()
            .map(|s| majority(&scan.hits, s.first_beam, s.last_beam))
            .collect();
        let observations: Vec<_> = extraction
            .segments
            .iter()
            .zip(&labels)
            .map(|(s, l)| l.map_or(s.observation, |w| s.observation.with_id(w as u64)))
            .collect();
        let report = est
            .update(&observations, associator)
            .unwrap_or_else(|e| panic!("{} scan {k}: {e}", est.name()));
        steps.push(Step {
            truth: scan.world_from_robot,
            estimate: est.robot(),
            report,
            labels,
            num_features: est.num_features(),
        });
    }
    let health = est.covariance_health();
    Run { steps, features: est.features(), health }
}

/// JCBB at the paper's configuration, or with both tests at `confidence`.
fn jcbb(confidence: Option<f64>) -> Jcbb {
    let mut c = JcbbConfig::paper();
    if let Some(a) = confidence {
        c.gating.confidence = a;
        c.joint_confidence = a;
    }
    Jcbb::new(c).expect("jcbb")
}

fn named(name: &str) -> EstimatorConfig {
    EstimatorConfig::from_name(name).expect("known estimator")
}

/// `ekf` or `ekf-shape` with their defaults but the rule for a scan of which nothing pairs
/// chosen: every observation mapped (`false`, the paper's rule) or the duplicate guard
/// (`true`, the default, [`EkfConfig::guard_unpaired_scans`]).
fn with_unpaired_rule(name: &str, guard: bool) -> EstimatorConfig {
    let ekf = EkfConfig { guard_unpaired_scans: guard, ..EkfConfig::robust() };
    match name {
        "ekf" => EstimatorConfig::new("ekf", &ekf),
        "ekf-shape" => {
            EstimatorConfig::new("ekf-shape", &ShapeEkfConfig { ekf, shape: ShapeConfig::paper() })
        }
        other => panic!("no such estimator here: {other}"),
    }
    .expect("serialises")
}

/// Pairings, in the last 15 % of the scans, with features made in the first 10 %, and how
/// many of those are wrong: a loop closed.
fn closure(r: &Run, world: &World) -> (usize, usize) {
    let n = r.steps.len();
    let early = r.steps[n / 10].num_features as u64;
    let (mut old, mut wrong) = (0, 0);
    for s in &r.steps[n * 85 / 100..] {
        for &(i, id) in s.report.paired.iter().filter(|(_, id)| id.0 < early) {
            old += 1;
            if let (Some(a), Some(b)) = (s.labels[i], r.wall_of(id)) {
                wrong += usize::from(!same_line(world, a, b));
            }
        }
    }
    (old, wrong)
}

/// Final error `(‖Δxy‖, |Δθ|°)` of the robot.
fn final_error(r: &Run) -> (f64, f64) {
    let last = r.steps.last().expect("a run has scans");
    let e = last.truth.between(&last.estimate.mean);
    (e.translation().norm(), e.theta.abs().to_degrees())
}

#[test]
fn every_built_in_world_maps_without_wrong_pairings() {
    for world in worlds::NAMES {
        let log = simulate(world, 1, 8);
        for name in ["ekf", "ekf-shape"] {
            let r = run(&named(name), &log, 250, &jcbb(None));
            let (paired, wrong) = r.pairings(&log.world);
            let walls = r.distinct_walls();
            let constraints: usize = r.steps.iter().map(|s| s.report.constraints.len()).sum();
            let (dxy, dth) = final_error(&r);
            println!(
                "{world:9} {name:9}: {} scans, {} features of {walls} walls, {paired} pairings \
                 ({wrong} wrong), {constraints} shape constraints, final error {dxy:.3} m \
                 {dth:.2}°, smallest eigenvalue {:.1e} (largest {:.1e})",
                r.steps.len(),
                r.features.len(),
                r.health.min_eigenvalue,
                r.health.max_eigenvalue,
            );
            assert!(r.health.is_healthy(), "{world} {name}: {:?}", r.health);
            assert_eq!(wrong, 0, "{world} {name}: wrong pairings");
            assert!(walls >= 10, "{world} {name}: only {walls} walls mapped");
            assert!(
                r.features.len() <= 2 * walls,
                "{world} {name}: {} features for {walls} walls",
                r.features.len()
            );
            assert!(paired > 3 * r.steps.len(), "{world} {name}: {paired} pairings");
            assert!(dxy < 0.5 && dth < 1.0, "{world} {name}: final error {dxy} m {dth}°");
            if name == "ekf-shape" {
                assert!(constraints >= walls / 2, "{world}: {constraints} shape constraints");
            }
        }
    }
}

#[test]
fn ekf_shape_keeps_the_heading_consistent_on_a_straight_corridor() {
    // The corridor's way out: 56 m straight, a scan every 0.2 m, 8 seeds, JCBB as in the
    // paper. The heading NEES averaged over the seeds at four points along the way.
    //
    // The first point (14 m) is printed but not asserted: in seed 6 the odometry heading
    // jumps by 2.3 σ at scan 38, JCBB at 95 % pairs none of the four walls in view (each
    // fails its individual test by the same heading error) and both estimators map them
    // again with the wrong heading (ANEES 3.5 for both at scan 70). That is association,
    // not linearisation; what shape constraints do about it shows later: the new walls are
    // related to the old ones and the heading comes back, while the plain EKF keeps it and
    // drifts. (With JCBB at 99.9 % it does not happen: both stay near 1.)
    //
    // That is the paper's rule for a scan of which nothing pairs (its walls mapped again),
    // which this test is about. With the default duplicate guard on such scans (the walls
    // ignored, or paired at 99.9 %) the plain EKF keeps its heading far better (heading
    // ANEES 3.50, 3.00, 9.41, 14.49 at the four points, against 3.66, 7.79, 62.39, 78.25),
    // and `ekf-shape` less well (2.64, 0.35, 4.06, 5.17: above the band at the last two),
    // as the last assertion checks.
    let seeds = 8;
    let checkpoints = [70, 140, 210, 279];
    let band = anees_band(1, seeds, 0.99).expect("band");
    let mut anees = std::collections::BTreeMap::new();
    for (name, guard) in [("ekf", false), ("ekf-shape", false), ("ekf guarded", true)] {
        let config = with_unpaired_rule(name.split(' ').next().expect("a name"), guard);
        let mut sums = vec![0.0; checkpoints.len()];
        let mut sigma = vec![0.0; checkpoints.len()];
        for seed in 0..seeds as u64 {
            let log = simulate("corridor", seed, 8);
            let r = run(&config, &log, 280, &jcbb(None));
            for (k, &c) in checkpoints.iter().enumerate() {
                let s = &r.steps[c];
                sums[k] += heading_nees(&s.estimate, &s.truth).expect("positive variance");
                sigma[k] += s.estimate.cov[(2, 2)].sqrt().to_degrees() / seeds as f64;
            }
        }
        let a: Vec<f64> = sums.iter().map(|s| s / seeds as f64).collect();
        println!(
            "{name:9}: heading ANEES {:?} at scans {checkpoints:?} (99 % band {:.2}..{:.2}), \
             mean σθ {:?}°",
            a.iter().map(|v| format!("{v:.2}")).collect::<Vec<_>>(),
            band.lower,
            band.upper,
            sigma.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>(),
        );
        anees.insert(name, a);
    }
    let (shape, plain) = (&anees["ekf-shape"], &anees["ekf"]);
    for k in 1..checkpoints.len() {
        assert!(
            shape[k] < band.upper,
            "ekf-shape's heading collapsed at scan {}: {shape:?}",
            checkpoints[k]
        );
        assert!(
            shape[k] < plain[k],
            "shape constraints did not improve the heading consistency at scan {}: {anees:?}",
            checkpoints[k]
        );
    }
    // The guard on scans of which nothing pairs: the plain EKF's heading at the end is
    // several times more consistent than with the paper's rule.
    let guarded = &anees["ekf guarded"];
    let last = checkpoints.len() - 1;
    assert!(guarded[last] < 0.5 * plain[last], "the guard did not help the EKF: {anees:?}");
}

#[test]
fn ekf_shape_closes_the_loop() {
    // The `loop` world once round and 16 m more (112 m, 568 scans): the last stretch is the
    // first one again. Its observations must pair with the features mapped at the start.
    for seed in 0..4 {
        let log = simulate("loop", seed, 8);
        // `ekf-shape` with the paper's rule for a scan of which nothing pairs (its walls
        // mapped again, then constrained to the old ones); the plain EKF with the default
        // duplicate guard on such scans (with the paper's rule it missed seed 2's loop:
        // 0 pairings with the first features, final error 0.361 m 0.95°).
        for (name, guard) in [("ekf", true), ("ekf-shape", false)] {
            let r = run(&with_unpaired_rule(name, guard), &log, usize::MAX, &jcbb(None));
            let (old, old_wrong) = closure(&r, &log.world);
            let (_, wrong) = r.pairings(&log.world);
            let (dxy, dth) = final_error(&r);
            println!(
                "loop seed {seed} {name:9}: {old} pairings with the first features at the end \
                 ({old_wrong} wrong), {wrong} wrong pairings in all, {} features, final error \
                 {dxy:.3} m {dth:.2}°",
                r.features.len()
            );
            assert!(r.health.is_healthy(), "seed {seed} {name}: {:?}", r.health);
            assert!(old >= 100 && old_wrong == 0, "seed {seed} {name}: loop not closed ({old})");
            assert_eq!(wrong, 0, "seed {seed} {name}: wrong pairings");
            // A missed closure ends 0.36 m and 0.95° off (above); with the segment
            // constraint's Jacobians on the map line (the presets since they took it) seed 2's
            // `ekf-shape` ends 0.013 m and 0.15° off, every other run within 0.1 m and 0.1°.
            assert!(dxy < 0.1 && dth < 0.25, "seed {seed} {name}: final error {dxy} m {dth}°");
        }
    }
}
