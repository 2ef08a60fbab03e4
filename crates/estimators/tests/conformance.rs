//! The estimator conformance suite: every estimator listed in [`estimators`] runs every
//! check of this file. **A contributor adding an estimator adds one line to
//! [`estimators`] and gets all of these tests.**
//!
//! The checks:
//! - deterministic: the same seed gives the same bits, another seed does not;
//! - odometry only (and empty updates) equals [`DeadReckoning`] to rounding;
//! - NEES of the robot within chi-square bounds on benign simulated runs (oriented points
//!   with little angular noise; a corridor of wall segments), over Monte Carlo runs;
//! - map features reported in the world frame, consistent with the truth (NEES of the
//!   features' perturbations);
//! - bad input (NaN, non-PSD covariances, a broken hypothesis) gives the documented error
//!   and, for a rejected prediction, leaves the state unchanged;
//! - feature deletion.

use std::f64::consts::FRAC_PI_2;

use segslam_association::{
    AssociationError, Associator, CompatibilityModel, Hypothesis, KnownCorrespondences,
};
use segslam_estimators::{
    DeadReckoning, EkfConfig, Estimator, EstimatorConfig, EstimatorError, FeatureId, GlobalEkf,
    LocalEkf, MapFeature, Robocentric, ShapeEkf, ShapeEkfConfig, StepInput,
};
use segslam_eval::nees::{anees_band, pose_nees};
use segslam_geometry::nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{
    FeatureKind, Gaussian, Observation, OdometryNoise, Pose2, Segment, angle_diff,
};
use segslam_sim::consistency::{MovingConfig, NormalisedNoise, ScenarioRun, moving_robot};

type Factory = fn(&Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError>;

/// One estimator under test.
struct Entry {
    name: &'static str,
    make: Factory,
    /// Whether it builds a map (dead reckoning does not).
    maps: bool,
}

fn odometry(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(DeadReckoning::new(g)?))
}
fn global(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(GlobalEkf::new(EkfConfig::paper(), g)?))
}
fn global_explicit(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(GlobalEkf::new(EkfConfig::explicit(), g)?))
}
fn local(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(LocalEkf::new(EkfConfig::paper(), g)?))
}
fn local_explicit(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(LocalEkf::new(EkfConfig::explicit(), g)?))
}
fn robocentric(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(Robocentric::new(EkfConfig::paper(), g)?))
}
fn robocentric_range_bearing(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(Robocentric::new(EkfConfig::range_bearing_known(), g)?))
}
fn global_range_bearing(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(GlobalEkf::new(EkfConfig::range_bearing_known(), g)?))
}
fn shape(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    Ok(Box::new(ShapeEkf::new(ShapeEkfConfig::paper(), g)?))
}
fn by_name(name: &str, g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    EstimatorConfig::from_name(name)?.build(g)
}
fn ekf_by_name(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    by_name("ekf", g)
}
fn ekf_shape_by_name(g: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
    by_name("ekf-shape", g)
}

/// Every estimator of the crate. Add a line here for a new one.
fn estimators() -> Vec<Entry> {
    vec![
        Entry { name: "odometry", make: odometry, maps: false },
        Entry { name: "global_ekf", make: global, maps: true },
        Entry { name: "global_ekf (explicit)", make: global_explicit, maps: true },
        Entry { name: "global_ekf (range-bearing)", make: global_range_bearing, maps: true },
        Entry { name: "local_ekf", make: local, maps: true },
        Entry { name: "local_ekf (explicit)", make: local_explicit, maps: true },
        Entry { name: "robocentric", make: robocentric, maps: true },
        Entry { name: "robocentric (range-bearing)", make: robocentric_range_bearing, maps: true },
        Entry { name: "shape_ekf", make: shape, maps: true },
        Entry { name: "`ekf` (EstimatorConfig::from_name)", make: ekf_by_name, maps: true },
        Entry {
            name: "`ekf-shape` (EstimatorConfig::from_name)",
            make: ekf_shape_by_name,
            maps: true,
        },
    ]
}

/// Runs a scenario; the robot after every step.
fn drive(est: &mut dyn Estimator, run: &ScenarioRun) -> Vec<Gaussian<Pose2>> {
    run.steps
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let input = StepInput {
                odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
                forget: &s.forget,
                observations: &s.observations,
            };
            est.step(&input, &KnownCorrespondences)
                .unwrap_or_else(|e| panic!("{} step {k}: {e}", est.name()));
            est.robot()
        })
        .collect()
}

fn bits(g: &Gaussian<Pose2>) -> Vec<u64> {
    let mut v = vec![g.mean.x.to_bits(), g.mean.y.to_bits(), g.mean.theta.to_bits()];
    v.extend(g.cov.iter().map(|c| c.to_bits()));
    v
}

fn feature_bits(f: &MapFeature) -> Vec<u64> {
    let p = f.world_from_feature;
    let mut v = vec![f.id.0, p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()];
    v.extend(f.cov.iter().map(|c| c.to_bits()));
    v
}

// ---- Scenarios --------------------------------------------------------------------------

/// The paper's moving scenario made benign: little heading noise, 20 m.
fn benign_points(seed: u64, run: u64) -> ScenarioRun {
    let cfg = MovingConfig { steps: 200, q: [2.5e-5, 2.5e-5, 1e-6], ..MovingConfig::paper() };
    moving_robot(&cfg, &NormalisedNoise::draw(seed, run, 201)).expect("valid scenario")
}

/// A corridor: two long walls at y = ±1.5 and cross walls every 2 m, all segments; the
/// robot drives 0.1 m per step along x for 100 steps. Observations: the walls within 3 m,
/// with `(dy, dθ)` noise of standard deviations (0.01 m, 0.01 rad).
fn corridor(seed: u64, run: u64) -> (ScenarioRun, Vec<(u64, Pose2)>) {
    let steps = 100;
    let noise = NormalisedNoise::draw(seed, run, steps + 1);
    let mut walls: Vec<(u64, Pose2)> =
        vec![(1, Pose2::new(0.0, 1.5, 0.0)), (2, Pose2::new(0.0, -1.5, 0.0))];
    for j in 1..7u64 {
        walls.push((100 + j, Pose2::new(2.0 * j as f64 + 1.0, 0.0, FRAC_PI_2)));
    }
    // One independent pair of draws per wall and step.
    let wall_noise = NormalisedNoise::draw(seed ^ 0x5eed, run, (steps + 1) * walls.len());
    let r = Matrix2::new(1e-4, 0.0, 0.0, 1e-4);
    let q = Matrix3::from_diagonal(&[1e-5, 1e-5, 1e-6].into());
    let mut truth = Pose2::IDENTITY;
    let mut out = Vec::new();
    for k in 0..=steps {
        let odometry = (k > 0).then(|| {
            truth = truth.compose(&Pose2::new(0.1, 0.0, 0.0));
            let n = noise.odometry[k];
            (Pose2::new(0.1 - 1e-5f64.sqrt() * n[0], -1e-5f64.sqrt() * n[1], -1e-3 * n[2]), q)
        });
        let mut observations = Vec::new();
        for (slot, &(id, wall)) in walls.iter().enumerate() {
            // Slide the wall's frame to the foot of the robot on its line.
            let t = (truth.translation() - wall.translation())
                .dot(&Vector2::new(wall.theta.cos(), wall.theta.sin()));
            let foot = wall.compose(&Pose2::new(t, 0.0, 0.0));
            let rel = truth.between(&foot);
            // Cross walls are seen ahead only, within 3 m.
            if rel.translation().norm() > 3.0 || (slot >= 2 && rel.x < 0.5) {
                continue;
            }
            let n = wall_noise.observations[k * walls.len() + slot][0];
            let d = Pose2::new(0.0, 0.01 * n[0], 0.01 * n[1]);
            let seen = Segment::new(rel.compose(&d.inverse()), -0.5, 0.5).expect("segment");
            observations.push(Observation::segment(&seen, &r).expect("valid").with_id(id));
        }
        out.push(segslam_sim::consistency::ScenarioStep {
            odometry,
            forget: Vec::new(),
            observations,
            truth,
        });
    }
    let run = ScenarioRun {
        initial_mean: Pose2::IDENTITY,
        initial_cov: Matrix3::zeros(),
        initial_truth: Pose2::IDENTITY,
        steps: out,
    };
    (run, walls)
}

/// The perturbation error `(dy, dθ)` of an estimated segment against the true line (the
/// true line in the estimate's frame, where it crosses the frame's y axis).
fn segment_error(est: &Pose2, truth: &Pose2) -> Vector2<f64> {
    let mut rel = est.between(truth);
    if rel.theta.abs() > FRAC_PI_2 {
        rel = rel.compose(&Pose2::new(0.0, 0.0, std::f64::consts::PI));
    }
    Vector2::new(rel.y - rel.x * rel.theta.tan(), rel.theta)
}

// ---- The checks -------------------------------------------------------------------------

#[test]
fn deterministic_per_seed() {
    for e in estimators() {
        let mut last: Vec<Vec<u64>> = Vec::new();
        for seed in [5, 5, 6] {
            let (run, _) = corridor(seed, 0);
            let mut est = (e.make)(&run.initial()).expect("constructs");
            let robot = drive(est.as_mut(), &run);
            let mut all: Vec<u64> = robot.iter().flat_map(bits).collect();
            all.extend(est.features().iter().flat_map(feature_bits));
            last.push(all);
        }
        assert_eq!(last[0], last[1], "{}: same seed, different bits", e.name);
        assert_ne!(last[0], last[2], "{}: another seed gives the same bits", e.name);
    }
}

#[test]
fn odometry_only_equals_dead_reckoning() {
    let start = Gaussian::new(
        Pose2::new(1.0, -2.0, 0.7),
        Matrix3::new(1e-2, 2e-3, 1e-4, 2e-3, 2e-2, -3e-4, 1e-4, -3e-4, 5e-3),
    )
    .expect("valid");
    let noise = OdometryNoise {
        distance_fraction: 0.05,
        lateral_fraction: 0.02,
        heading_per_meter: 0.02,
        heading_fraction: 0.05,
        floor: [1e-6, 1e-6, 1e-7],
    };
    let increments: Vec<Pose2> = (0..300)
        .map(|k| {
            let k = f64::from(k);
            Pose2::new(0.2 + 0.05 * (0.1 * k).sin(), 0.02 * (0.3 * k).cos(), 0.1 * (0.05 * k).sin())
        })
        .collect();
    let mut reference = DeadReckoning::new(&start).expect("valid");
    for u in &increments {
        reference.predict(u, &noise.covariance(u)).expect("predicts");
    }
    let want = reference.robot();
    for e in estimators() {
        let mut est = (e.make)(&start).expect("constructs");
        for (k, u) in increments.iter().enumerate() {
            est.predict(u, &noise.covariance(u)).expect("predicts");
            if k % 7 == 0 {
                let report = est.update(&[], &KnownCorrespondences).expect("empty update");
                assert!(report.paired.is_empty() && report.added.is_empty(), "{}", e.name);
            }
        }
        let got = est.robot();
        let dm = (got.mean.to_vector() - want.mean.to_vector()).amax();
        let dc = (got.cov - want.cov).amax() / want.cov.amax();
        assert!(dm < 1e-12 && dc < 1e-12, "{}: mean {dm:e}, cov {dc:e}", e.name);
        assert_eq!(est.num_features(), 0, "{}", e.name);
    }
}

/// Robot-pose ANEES over `runs` runs at each of `checks` steps, and the band.
fn anees_at(
    e: &Entry,
    runs: u64,
    scenario: &dyn Fn(u64) -> ScenarioRun,
    checks: &[usize],
) -> Vec<f64> {
    let mut sums = vec![0.0; checks.len()];
    for r in 0..runs {
        let run = scenario(r);
        let mut est = (e.make)(&run.initial()).expect("constructs");
        let robot = drive(est.as_mut(), &run);
        for (i, &k) in checks.iter().enumerate() {
            sums[i] += pose_nees(&robot[k], &run.steps[k].truth).expect("pd");
        }
    }
    sums.iter().map(|s| s / runs as f64).collect()
}

#[test]
fn nees_within_chi_square_bounds_on_benign_runs() {
    let runs = 50;
    // 99.9 % two-sided band of the ANEES of 50 runs of a 3-dof pose.
    let band = anees_band(3, runs as usize, 0.999).expect("band");
    let points_checks = [25, 50, 100, 150, 200];
    let corridor_checks = [20, 50, 100];
    for e in estimators() {
        let a = anees_at(&e, runs, &|r| benign_points(11, r), &points_checks);
        let b = anees_at(&e, runs, &|r| corridor(12, r).0, &corridor_checks);
        for (k, v) in points_checks.iter().zip(&a).chain(corridor_checks.iter().zip(&b)) {
            assert!(band.contains(*v), "{}: ANEES {v:.2} at step {k} outside {band:?}", e.name);
        }
    }
}

#[test]
fn features_are_in_the_world_frame_and_consistent() {
    let runs = 40;
    for e in estimators().into_iter().filter(|e| e.maps) {
        let (mut sum, mut count) = (0.0, 0usize);
        for r in 0..runs {
            let (run, walls) = corridor(21, r);
            let mut est = (e.make)(&run.initial()).expect("constructs");
            drive(est.as_mut(), &run);
            let features = est.features();
            let mut seen: Vec<u64> =
                run.steps.iter().flat_map(|s| s.observations.iter().filter_map(|o| o.id)).collect();
            seen.sort_unstable();
            seen.dedup();
            assert_eq!(features.len(), seen.len(), "{}: every wall seen mapped once", e.name);
            for f in &features {
                assert_eq!(f.kind, FeatureKind::Segment);
                let label = f.label.expect("labelled");
                let (_, truth) = walls.iter().find(|(id, _)| *id == label).expect("known wall");
                let err = segment_error(&f.world_from_feature, truth);
                let p = Matrix2::new(f.cov[(0, 0)], f.cov[(0, 1)], f.cov[(1, 0)], f.cov[(1, 1)]);
                sum += err.dot(&p.cholesky().expect("pd").solve(&err));
                count += 1;
                let (a, b) = f.extent.expect("segments keep extents");
                let long = if label <= 2 { 5.0 } else { 1.0 - 1e-9 };
                assert!(b - a > long, "{}: extent of wall {label} is {}", e.name, b - a);
                assert_eq!(est.feature(f.id).map(|g| g.id), Some(f.id));
            }
        }
        // Features of one run are correlated: a wide band (the 99.9 % band of independent
        // values would be [1.6, 2.5]).
        let anees = sum / count as f64;
        assert!((1.2..3.0).contains(&anees), "{}: feature ANEES {anees:.2}", e.name);
    }
}

/// An associator that breaks the contract.
struct Broken;

impl Associator for Broken {
    fn name(&self) -> &'static str {
        "broken"
    }
    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        Ok(Hypothesis::empty(model.num_observations() + 1))
    }
}

#[test]
fn bad_input_gives_the_documented_error() {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-3).expect("valid");
    let q = Matrix3::identity() * 1e-4;
    let good =
        Observation::oriented_point(&Pose2::new(1.0, 1.0, 0.0), &(Matrix3::identity() * 1e-3))
            .expect("valid")
            .with_id(3);
    for e in estimators() {
        let mut est = (e.make)(&start).expect("constructs");
        est.predict(&Pose2::new(0.1, 0.0, 0.0), &q).expect("predicts");
        let before = bits(&est.robot());
        let nan = Pose2 { x: f64::NAN, y: 0.0, theta: 0.0 };
        assert!(
            matches!(est.predict(&nan, &q), Err(EstimatorError::NonFinite { .. })),
            "{}",
            e.name
        );
        let asym = Matrix3::new(1e-4, 1e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4);
        assert!(
            matches!(
                est.predict(&Pose2::IDENTITY, &asym),
                Err(EstimatorError::NotPositiveDefinite { .. })
            ),
            "{}",
            e.name
        );
        let negative = Matrix3::from_diagonal(&[1e-4, -1e-4, 1e-4].into());
        assert!(
            matches!(
                est.predict(&Pose2::IDENTITY, &negative),
                Err(EstimatorError::NotPositiveDefinite { .. })
            ),
            "{}",
            e.name
        );
        assert_eq!(before, bits(&est.robot()), "{}: a rejected predict changed the state", e.name);
        let mut bad = good;
        bad.robot_from_feature.y = f64::INFINITY;
        assert!(
            matches!(
                est.update(&[bad], &KnownCorrespondences),
                Err(EstimatorError::NonFinite { .. })
            ),
            "{}",
            e.name
        );
        let mut bad_cov = good;
        bad_cov.cov[(0, 0)] = -1.0;
        assert!(
            matches!(
                est.update(&[bad_cov], &KnownCorrespondences),
                Err(EstimatorError::NotPositiveDefinite { .. })
            ),
            "{}",
            e.name
        );
        if e.maps {
            assert!(
                matches!(est.update(&[good], &Broken), Err(EstimatorError::BadHypothesis(_))),
                "{}",
                e.name
            );
        }
        let bad_start = Gaussian {
            mean: Pose2::IDENTITY,
            cov: Matrix3::from_diagonal(&[-1.0, 0.0, 0.0].into()),
        };
        assert!((e.make)(&bad_start).is_err(), "{}: accepted a negative covariance", e.name);
    }
}

#[test]
fn features_can_be_deleted() {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-3).expect("valid");
    let r = Matrix3::identity() * 1e-3;
    for e in estimators() {
        let mut est = (e.make)(&start).expect("constructs");
        assert!(matches!(
            est.remove_feature(FeatureId(99)),
            Err(EstimatorError::UnknownFeature(FeatureId(99)))
        ));
        assert!(!est.remove_labelled(5).expect("nothing to remove"));
        if !e.maps {
            continue;
        }
        let obs: Vec<Observation> = (0..3u32)
            .map(|i| {
                Observation::oriented_point(&Pose2::new(1.0 + f64::from(i), 1.0, 0.0), &r)
                    .expect("valid")
                    .with_id(u64::from(i))
            })
            .collect();
        let report = est.update(&obs, &KnownCorrespondences).expect("adds");
        assert_eq!(report.added.len(), 3, "{}", e.name);
        let dim = est.state_dim();
        let middle = est.find_labelled(1).expect("mapped");
        est.remove_feature(middle).expect("removes");
        assert_eq!(est.state_dim(), dim - 3, "{}", e.name);
        assert_eq!(est.num_features(), 2);
        assert!(est.feature(middle).is_none());
        assert!(matches!(est.remove_feature(middle), Err(EstimatorError::UnknownFeature(_))));
        // The others are still there and still pair.
        let again = est.update(&[obs[0], obs[2]], &KnownCorrespondences).expect("pairs");
        assert_eq!(again.paired.len(), 2, "{}", e.name);
        assert!(est.remove_labelled(2).expect("removes"));
        assert_eq!(est.num_features(), 1);
        let f = &est.features()[0];
        assert_eq!(f.label, Some(0));
        assert!(angle_diff(f.world_from_feature.theta, 0.0).abs() < 0.1);
    }
}
