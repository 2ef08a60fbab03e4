//! The checks of the suite (see the crate docs), each a function of one [`Subject`].

use std::collections::BTreeSet;

use nalgebra::{Matrix2, Matrix3};
use std::cell::RefCell;

use segslam_association::{
    AssociationError, Associator, AssociatorConfig, CompatibilityModel, Hypothesis,
    KnownCorrespondences, Pairing, joint_distance,
};
use segslam_estimators::{
    Capabilities, DeadReckoning, Estimator, EstimatorError, FeatureId, MapFeature, StepInput,
    UpdateReport,
};
use segslam_eval::nees::{Band, anees_band, pose_nees};
use segslam_geometry::{
    FeatureKind, Gaussian, Observation, OdometryNoise, Pose2, angle_diff, chi2_quantile,
};
use segslam_sim::consistency::ScenarioRun;

use crate::scenarios::{benign_points, corridor, segment_error};
use crate::{Check, Subject};

/// Every check, in the order of the crate docs.
pub const CHECKS: &[Check] = &[
    Check {
        name: "registration",
        what: "the registered name, the configuration read back, the counts",
        run: registration,
    },
    Check { name: "deterministic", what: "same seed, same bits", run: deterministic },
    Check {
        name: "odometry_only",
        what: "odometry only equals dead reckoning",
        run: odometry_only,
    },
    Check {
        name: "nees_known",
        what: "robot ANEES in the chi-square band, known correspondences",
        run: nees_known,
    },
    Check {
        name: "nees_nn_jcbb",
        what: "robot ANEES in the band and no wrong pairing with NN and JCBB",
        run: nees_nn_jcbb,
    },
    Check {
        name: "association_view",
        what: "the innovations an associator sees are consistent with their covariances",
        run: association_view,
    },
    Check {
        name: "world_frame_map",
        what: "features in the world frame, consistent with the truth",
        run: world_frame_map,
    },
    Check {
        name: "shape_constraints",
        what: "shape constraints reported exactly by the estimators that have them",
        run: shape_constraints,
    },
    Check { name: "bad_input", what: "bad input gives the documented error", run: bad_input },
    Check { name: "deletion", what: "features can be deleted", run: deletion },
    Check { name: "finish", what: "finish() at the end of a run, idempotent", run: finish },
    Check { name: "health", what: "a healthy covariance at the end of a run", run: health },
];

/// `Err(format!(...))` unless `cond` (a NaN comparison fails it).
macro_rules! ensure {
    ($cond:expr, $($why:tt)+) => {
        let holds: bool = $cond;
        if !holds {
            return Err(format!($($why)+));
        }
    };
}

/// `?` for estimator errors, with where.
fn at<T>(r: Result<T, EstimatorError>, what: &str) -> Result<T, String> {
    r.map_err(|e| format!("{what}: {e}"))
}

fn associator(name: &str) -> Result<Box<dyn Associator>, String> {
    AssociatorConfig::from_name(name)
        .and_then(|c| c.build())
        .map_err(|e| format!("associator {name}: {e}"))
}

/// A scenario the subject can run: the corridor of segments, or the oriented points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Corridor,
    Points,
}

/// The scenarios that fit the estimator's feature kinds (both for one without a map).
fn kinds(c: Capabilities) -> Vec<Kind> {
    let mut out = Vec::new();
    if c.oriented_points || !c.map {
        out.push(Kind::Points);
    }
    if c.segments || !c.map {
        out.push(Kind::Corridor);
    }
    out
}

fn scenario(kind: Kind, seed: u64, run: u64) -> ScenarioRun {
    match kind {
        Kind::Corridor => corridor(seed, run).0,
        Kind::Points => benign_points(seed, run),
    }
}

/// A run: the robot after every step, every report, then `finish()`.
struct Driven {
    robot: Vec<Gaussian<Pose2>>,
    reports: Vec<UpdateReport>,
}

fn drive(
    est: &mut dyn Estimator,
    run: &ScenarioRun,
    associator: &dyn Associator,
) -> Result<Driven, String> {
    let mut robot = Vec::with_capacity(run.steps.len());
    let mut reports = Vec::with_capacity(run.steps.len());
    for (k, s) in run.steps.iter().enumerate() {
        let input = StepInput {
            odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
            forget: &s.forget,
            observations: &s.observations,
        };
        reports.push(at(est.step(&input, associator), &format!("step {k}"))?);
        robot.push(est.robot());
    }
    at(est.finish(associator), "finish")?;
    Ok(Driven { robot, reports })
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

fn state_bits(est: &dyn Estimator) -> Vec<u64> {
    let mut all = bits(&est.robot());
    all.extend(est.features().iter().flat_map(feature_bits));
    all
}

fn registration(s: &Subject) -> Result<(), String> {
    let r = &s.registration;
    let back = at(r.normalize(&s.config), "normalising its own configuration")?;
    ensure!(back == s.config, "its configuration does not normalise to itself");
    let text = serde_json::to_string(&s.config).map_err(|e| format!("serialising: {e}"))?;
    let parsed = serde_json::from_str(&text).map_err(|e| format!("parsing {text}: {e}"))?;
    let again = at(r.normalize(&parsed), "normalising the configuration read back")?;
    ensure!(again == s.config, "the configuration does not read back as itself: {text}");
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("parsing {text}: {e}"))?;
    value["no_such_field_conformance"] = serde_json::Value::from(1);
    let typo = serde_json::from_value(value).map_err(|e| format!("re-reading: {e}"))?;
    ensure!(r.normalize(&typo).is_err(), "an unknown field in its configuration is accepted");
    for kind in kinds(s.capabilities()) {
        let run = scenario(kind, 3, 0);
        let mut est = at(s.build(&run.initial()), "building")?;
        ensure!(est.name() == s.name(), "calls itself `{}`", est.name());
        drive(est.as_mut(), &run, &KnownCorrespondences)?;
        let features = est.features();
        ensure!(
            est.num_features() == features.len(),
            "{kind:?}: num_features {} but {} features",
            est.num_features(),
            features.len()
        );
        let dofs: usize = 3 + features.iter().map(|f| f.kind.dof()).sum::<usize>();
        ensure!(est.state_dim() >= dofs, "{kind:?}: state_dim {} < {dofs}", est.state_dim());
        ensure!(s.capabilities().map || features.is_empty(), "maps features without `map`");
        for f in &features {
            ensure!(est.feature(f.id).map(|g| g.id) == Some(f.id), "feature({:?}) lost", f.id);
            if let Some(label) = f.label {
                ensure!(est.find_labelled(label).is_some(), "find_labelled({label}) lost");
            }
        }
    }
    Ok(())
}

fn deterministic(s: &Subject) -> Result<(), String> {
    for kind in kinds(s.capabilities()) {
        let mut last: Vec<Vec<u64>> = Vec::new();
        for seed in [5, 5, 6] {
            let run = scenario(kind, seed, 0);
            let mut est = at(s.build(&run.initial()), "building")?;
            let driven = drive(est.as_mut(), &run, &KnownCorrespondences)?;
            let mut all: Vec<u64> = driven.robot.iter().flat_map(bits).collect();
            all.extend(state_bits(est.as_ref()));
            last.push(all);
        }
        ensure!(last[0] == last[1], "{kind:?}: same seed, different bits");
        ensure!(last[0] != last[2], "{kind:?}: another seed gives the same bits");
    }
    Ok(())
}

fn odometry_only(s: &Subject) -> Result<(), String> {
    let start = Gaussian::new(
        Pose2::new(1.0, -2.0, 0.7),
        Matrix3::new(1e-2, 2e-3, 1e-4, 2e-3, 2e-2, -3e-4, 1e-4, -3e-4, 5e-3),
    )
    .map_err(|e| e.to_string())?;
    let noise = OdometryNoise {
        distance_fraction: 0.05,
        lateral_fraction: 0.02,
        heading_per_meter: 0.02,
        heading_fraction: 0.05,
        translation_per_radian: 0.0,
        floor: [1e-6, 1e-6, 1e-7],
    };
    let increments: Vec<Pose2> = (0..300)
        .map(|k| {
            let k = f64::from(k);
            Pose2::new(0.2 + 0.05 * (0.1 * k).sin(), 0.02 * (0.3 * k).cos(), 0.1 * (0.05 * k).sin())
        })
        .collect();
    let mut reference = at(DeadReckoning::new(&start), "dead reckoning")?;
    for u in &increments {
        at(reference.predict(u, &noise.covariance(u)), "dead reckoning")?;
    }
    let want = reference.robot();
    let mut est = at(s.build(&start), "building")?;
    for (k, u) in increments.iter().enumerate() {
        at(est.predict(u, &noise.covariance(u)), &format!("predict {k}"))?;
        if k % 7 == 0 {
            let report = at(est.update(&[], &KnownCorrespondences), "an empty update")?;
            ensure!(report.paired.is_empty() && report.added.is_empty(), "an empty update acted");
        }
    }
    at(est.finish(&KnownCorrespondences), "finish")?;
    let got = est.robot();
    let dm = (got.mean.to_vector() - want.mean.to_vector()).amax();
    let dc = (got.cov - want.cov).amax() / want.cov.amax();
    ensure!(dm < 1e-12 && dc < 1e-12, "against dead reckoning: mean {dm:e}, cov {dc:e}");
    ensure!(est.num_features() == 0, "{} features from odometry alone", est.num_features());
    Ok(())
}

/// Checkpoints of the robot's ANEES per scenario.
fn checkpoints(kind: Kind) -> &'static [usize] {
    match kind {
        Kind::Points => &[25, 50, 100, 150, 200],
        Kind::Corridor => &[20, 50, 100],
    }
}

/// The robot's ANEES at the checkpoints over `runs` runs, and the fraction of the
/// labelled observations paired and the wrong pairings.
struct Consistency {
    anees: Vec<f64>,
    paired_fraction: f64,
    wrong: usize,
}

fn consistency(
    s: &Subject,
    kind: Kind,
    seed: u64,
    runs: u64,
    associator: &dyn Associator,
) -> Result<Consistency, String> {
    let checks = checkpoints(kind);
    let mut sums = vec![0.0; checks.len()];
    let (mut observed, mut paired, mut wrong) = (0usize, 0usize, 0usize);
    for r in 0..runs {
        let run = scenario(kind, seed, r);
        let mut est = at(s.build(&run.initial()), "building")?;
        let mut labels: std::collections::HashMap<FeatureId, Option<u64>> = Default::default();
        for (k, step) in run.steps.iter().enumerate() {
            let input = StepInput {
                odometry: step.odometry.as_ref().map(|(u, q)| (u, q)),
                forget: &step.forget,
                observations: &step.observations,
            };
            let report = at(est.step(&input, associator), &format!("run {r} step {k}"))?;
            for &(i, id) in &report.added {
                labels.insert(id, step.observations[i].id);
            }
            observed += step.observations.len();
            paired += report.paired.len();
            for &(i, id) in &report.paired {
                let label = labels
                    .get(&id)
                    .copied()
                    .flatten()
                    .or_else(|| est.feature(id).and_then(|f| f.label));
                if label != step.observations[i].id {
                    wrong += 1;
                }
            }
            if let Some(c) = checks.iter().position(|&c| c == k) {
                let nees = pose_nees(&est.robot(), &step.truth)
                    .map_err(|e| format!("run {r} step {k}: NEES: {e}"))?;
                sums[c] += nees;
            }
        }
        at(est.finish(associator), "finish")?;
    }
    Ok(Consistency {
        anees: sums.iter().map(|v| v / runs as f64).collect(),
        paired_fraction: if observed > 0 { paired as f64 / observed as f64 } else { 1.0 },
        wrong,
    })
}

/// Whether an ANEES `v` passes: inside `band`, or, for an estimator whose covariance is an
/// approximation by design ([`Capabilities::approximate_covariance`]), finite and within ten
/// times the band's upper bound (not diverged).
fn consistent_enough(s: &Subject, v: f64, band: &Band) -> bool {
    if s.capabilities().approximate_covariance {
        v.is_finite() && v < 10.0 * band.upper
    } else {
        band.contains(v)
    }
}

fn nees_known(s: &Subject) -> Result<(), String> {
    let runs = 50;
    // 99.9 % two-sided band of the ANEES of 50 runs of a 3-dof pose.
    let band = anees_band(3, runs as usize, 0.999).map_err(|e| e.to_string())?;
    for kind in kinds(s.capabilities()) {
        let seed = if kind == Kind::Points { 11 } else { 12 };
        let c = consistency(s, kind, seed, runs, &KnownCorrespondences)?;
        for (k, v) in checkpoints(kind).iter().zip(&c.anees) {
            ensure!(
                consistent_enough(s, *v, &band),
                "{kind:?}: ANEES {v:.2} at step {k} outside {band:?}"
            );
        }
        ensure!(c.wrong == 0, "{kind:?}: {} pairings against the known ids", c.wrong);
    }
    Ok(())
}

fn nees_nn_jcbb(s: &Subject) -> Result<(), String> {
    let runs = 20;
    let band = anees_band(3, runs as usize, 0.999).map_err(|e| e.to_string())?;
    for name in ["nn", "jcbb"] {
        let assoc = associator(name)?;
        for kind in kinds(s.capabilities()) {
            let seed = if kind == Kind::Points { 31 } else { 32 };
            let c = consistency(s, kind, seed, runs, assoc.as_ref())?;
            ensure!(c.wrong == 0, "{name}, {kind:?}: {} wrong pairings", c.wrong);
            if s.capabilities().map {
                // The first sighting of each feature is not a pairing, and a 95 % gate
                // rejects about one true pairing in twenty.
                let least = if kind == Kind::Points { 0.75 } else { 0.8 };
                ensure!(
                    c.paired_fraction >= least,
                    "{name}, {kind:?}: only {:.1} % of the observations paired",
                    100.0 * c.paired_fraction
                );
            }
            // The robot's consistency under gated association is asked of the default
            // configuration only. Without the duplicate guard (the paper's rule,
            // `new_feature_confidence = None`), a true pairing that a 95 % gate rejects
            // becomes a second copy of its wall, and the next observation pairs with
            // whichever copy agrees better with the drifted robot: on this corridor the
            // paper's variants end above the band (ANEES 5.4 to 6.3 at step 100 against
            // 5.13 with NN and JCBB, measured when this check was written).
            if s.variant.is_none() {
                for (k, v) in checkpoints(kind).iter().zip(&c.anees) {
                    ensure!(
                        consistent_enough(s, *v, &band),
                        "{name}, {kind:?}: ANEES {v:.2} at step {k} outside {band:?}"
                    );
                }
            }
        }
    }
    Ok(())
}

/// What the association view showed a probing associator over a run.
#[derive(Debug, Default)]
struct ViewStats {
    /// Sum of the joint NIS `hᵀ C⁻¹ h` of every scan's true pairings (cross covariances
    /// included), and its degrees of freedom.
    nis: f64,
    dof: usize,
    /// True pairings (by the known ids) and how many of them the geometric gate closed.
    true_pairs: usize,
    gated_out: usize,
    /// True pairings whose innovation was missing or whose joint covariance was not PD.
    broken: usize,
}

/// Known correspondences that, before answering, look at the view: the joint innovation of
/// the scan's true pairings against its covariance, and the geometric gate on them.
struct Probe {
    stats: RefCell<ViewStats>,
}

impl Associator for Probe {
    fn name(&self) -> &'static str {
        "conformance probe"
    }

    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        let hyp = KnownCorrespondences.associate(model)?;
        let pairs: Vec<Pairing> = hyp.pairs().collect();
        let mut st = self.stats.borrow_mut();
        for p in &pairs {
            st.true_pairs += 1;
            if !model.geometric_gate(p.observation, p.feature) {
                st.gated_out += 1;
            }
        }
        if !pairs.is_empty() {
            match joint_distance(model, &pairs)? {
                Some(d) => {
                    st.nis += d.distance;
                    st.dof += d.dof;
                }
                None => st.broken += pairs.len(),
            }
        }
        Ok(hyp)
    }
}

fn association_view(s: &Subject) -> Result<(), String> {
    if !s.capabilities().map {
        return Ok(());
    }
    for kind in kinds(s.capabilities()) {
        let probe = Probe { stats: RefCell::new(ViewStats::default()) };
        for r in 0..20 {
            let run = scenario(kind, 61, r);
            let mut est = at(s.build(&run.initial()), "building")?;
            drive(est.as_mut(), &run, &probe)?;
        }
        let st = probe.stats.into_inner();
        ensure!(st.true_pairs > 0, "{kind:?}: no feature was re-observed");
        ensure!(
            st.broken == 0,
            "{kind:?}: {} true pairings without a PD joint covariance",
            st.broken
        );
        ensure!(
            st.gated_out * 100 <= st.true_pairs,
            "{kind:?}: the geometric gate closed {} of {} true pairings",
            st.gated_out,
            st.true_pairs
        );
        // The innovation sequence of a consistent filter is white, so the NIS of every scan
        // add up to a chi-square of their total degrees of freedom (Bar-Shalom's test).
        let n = st.dof as f64;
        let lo = chi2_quantile(n, 0.0005).map_err(|e| e.to_string())?;
        let hi = chi2_quantile(n, 0.9995).map_err(|e| e.to_string())?;
        ensure!(
            (lo..=hi).contains(&st.nis),
            "{kind:?}: NIS per degree of freedom {:.3} outside [{:.3}, {:.3}] ({} dof)",
            st.nis / n,
            lo / n,
            hi / n,
            st.dof
        );
    }
    Ok(())
}

fn world_frame_map(s: &Subject) -> Result<(), String> {
    let caps = s.capabilities();
    if !caps.map {
        return Ok(());
    }
    let runs = 40;
    if caps.segments {
        let (mut sum, mut count) = (0.0, 0usize);
        for r in 0..runs {
            let (run, walls) = corridor(21, r);
            let mut est = at(s.build(&run.initial()), "building")?;
            drive(est.as_mut(), &run, &KnownCorrespondences)?;
            let features = est.features();
            let seen: BTreeSet<u64> =
                run.steps.iter().flat_map(|s| s.observations.iter().filter_map(|o| o.id)).collect();
            ensure!(
                features.len() == seen.len(),
                "run {r}: {} features for {} walls seen",
                features.len(),
                seen.len()
            );
            for f in &features {
                ensure!(f.kind == FeatureKind::Segment, "a {:?} from segments", f.kind);
                let label = f.label.ok_or("a feature without its label")?;
                let (_, truth) =
                    walls.iter().find(|(id, _)| *id == label).ok_or("a feature of no wall")?;
                let err = segment_error(&f.world_from_feature, truth);
                let p = Matrix2::new(f.cov[(0, 0)], f.cov[(0, 1)], f.cov[(1, 0)], f.cov[(1, 1)]);
                let chol = p.cholesky().ok_or(format!("wall {label}: covariance not PD"))?;
                sum += err.dot(&chol.solve(&err));
                count += 1;
                let (a, b) = f.extent.ok_or("a segment without extent")?;
                let long = if label <= 2 { 5.0 } else { 1.0 - 1e-9 };
                ensure!(b - a > long, "wall {label}: extent {}", b - a);
            }
        }
        // Features of one run are correlated: a wide band (the 99.9 % band of independent
        // values would be [1.6, 2.5]).
        let anees = sum / count as f64;
        // An approximate covariance (the optimistic tree: 50 here, its world features'
        // correlations with the frames dropped) is only asked to be finite.
        let ok = if caps.approximate_covariance {
            anees.is_finite()
        } else {
            (1.2..3.0).contains(&anees)
        };
        ensure!(ok, "segments: feature ANEES {anees:.2}");
    }
    if caps.oriented_points {
        let (mut sum, mut count) = (0.0, 0usize);
        for r in 0..runs {
            let run = benign_points(22, r);
            let mut est = at(s.build(&run.initial()), "building")?;
            drive(est.as_mut(), &run, &KnownCorrespondences)?;
            for f in est.features() {
                ensure!(f.kind == FeatureKind::OrientedPoint, "a {:?} from points", f.kind);
                let label = f.label.ok_or("a feature without its label")?;
                // Feature i sits at (i, 1, 0) (MovingConfig::paper).
                let truth = Pose2::new(label as f64, 1.0, 0.0);
                let d = f.world_from_feature.between(&truth).to_vector();
                let chol = f.cov.cholesky().ok_or(format!("point {label}: covariance not PD"))?;
                sum += d.dot(&chol.solve(&d));
                count += 1;
            }
        }
        ensure!(count > 0, "points: no feature left at the end");
        // Three dof per feature; the last two features of a run share the robot's error.
        let anees = sum / count as f64;
        let ok = if caps.approximate_covariance {
            anees.is_finite()
        } else {
            (2.0..4.5).contains(&anees)
        };
        ensure!(ok, "points: feature ANEES {anees:.2}");
    }
    Ok(())
}

fn shape_constraints(s: &Subject) -> Result<(), String> {
    let caps = s.capabilities();
    if !caps.segments {
        return Ok(());
    }
    // The lower long wall comes into view only after 3 m, when the upper one is long enough
    // to be related to: a parallel (and the cross walls an orthogonal) opportunity.
    let (mut run, _) = corridor(7, 0);
    for step in run.steps.iter_mut().take(30) {
        step.observations.retain(|o| o.id != Some(2));
    }
    let mut est = at(s.build(&run.initial()), "building")?;
    let driven = drive(est.as_mut(), &run, &KnownCorrespondences)?;
    let applied: usize =
        driven.reports.iter().flat_map(|r| &r.constraints).filter(|c| c.rows_applied > 0).count();
    let reported: usize = driven.reports.iter().map(|r| r.constraints.len()).sum();
    if caps.shape_constraints {
        ensure!(applied > 0, "no shape constraint applied in a corridor of right angles");
        for r in &driven.reports {
            for c in &r.constraints {
                ensure!(
                    r.added.iter().any(|(_, id)| *id == c.feature),
                    "a constraint on {:?}, which was not added in that update",
                    c.feature
                );
                ensure!(c.reference != c.feature, "a segment constrained to itself");
            }
        }
    } else {
        ensure!(reported == 0, "{reported} shape constraints from an estimator without them");
    }
    Ok(())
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

/// Three observations of a kind the estimator maps, labelled 0, 1, 2.
fn three_observations(caps: Capabilities) -> Result<Vec<Observation>, String> {
    let r3 = Matrix3::identity() * 1e-3;
    let r2 = Matrix2::identity() * 1e-3;
    (0..3u32)
        .map(|i| {
            let x = 1.0 + f64::from(i);
            let obs = if caps.oriented_points || !caps.map {
                Observation::oriented_point(&Pose2::new(x, 1.0, 0.0), &r3)
            } else if caps.points {
                Observation::point(&nalgebra::Vector2::new(x, 1.0), &r2)
            } else {
                segslam_geometry::Segment::new(Pose2::new(0.0, x, 0.0), -1.0, 1.0)
                    .and_then(|s| Observation::segment(&s, &r2))
            };
            obs.map(|o| o.with_id(u64::from(i))).map_err(|e| e.to_string())
        })
        .collect()
}

fn bad_input(s: &Subject) -> Result<(), String> {
    let caps = s.capabilities();
    let start =
        Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-3).map_err(|e| e.to_string())?;
    let q = Matrix3::identity() * 1e-4;
    let good = three_observations(caps)?[0];
    let mut est = at(s.build(&start), "building")?;
    at(est.predict(&Pose2::new(0.1, 0.0, 0.0), &q), "predict")?;
    let before = state_bits(est.as_ref());
    let nan = Pose2 { x: f64::NAN, y: 0.0, theta: 0.0 };
    ensure!(
        matches!(est.predict(&nan, &q), Err(EstimatorError::NonFinite { .. })),
        "a NaN increment is not NonFinite"
    );
    let asym = Matrix3::new(1e-4, 1e-5, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4);
    ensure!(
        matches!(
            est.predict(&Pose2::IDENTITY, &asym),
            Err(EstimatorError::NotPositiveDefinite { .. })
        ),
        "an asymmetric Q is not NotPositiveDefinite"
    );
    let negative = Matrix3::from_diagonal(&[1e-4, -1e-4, 1e-4].into());
    ensure!(
        matches!(
            est.predict(&Pose2::IDENTITY, &negative),
            Err(EstimatorError::NotPositiveDefinite { .. })
        ),
        "a negative Q is not NotPositiveDefinite"
    );
    ensure!(before == state_bits(est.as_ref()), "a rejected prediction changed the state");
    let mut bad = good;
    bad.robot_from_feature.y = f64::INFINITY;
    ensure!(
        matches!(est.update(&[bad], &KnownCorrespondences), Err(EstimatorError::NonFinite { .. })),
        "an infinite observation is not NonFinite"
    );
    let mut bad_cov = good;
    bad_cov.cov[(0, 0)] = -1.0;
    ensure!(
        matches!(
            est.update(&[bad_cov], &KnownCorrespondences),
            Err(EstimatorError::NotPositiveDefinite { .. })
        ),
        "a negative observation covariance is not NotPositiveDefinite"
    );
    ensure!(before == state_bits(est.as_ref()), "a rejected update changed the state");
    if caps.map {
        ensure!(
            matches!(est.update(&[good], &Broken), Err(EstimatorError::BadHypothesis(_))),
            "a broken hypothesis is not BadHypothesis"
        );
    }
    let bad_start =
        Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::from_diagonal(&[-1.0, 0.0, 0.0].into()) };
    ensure!(s.build(&bad_start).is_err(), "accepted a negative initial covariance");
    let nan_start = Gaussian { mean: nan, cov: Matrix3::zeros() };
    ensure!(s.build(&nan_start).is_err(), "accepted a NaN initial pose");
    Ok(())
}

fn deletion(s: &Subject) -> Result<(), String> {
    let caps = s.capabilities();
    let start =
        Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-3).map_err(|e| e.to_string())?;
    let mut est = at(s.build(&start), "building")?;
    ensure!(
        matches!(
            est.remove_feature(FeatureId(99)),
            Err(EstimatorError::UnknownFeature(FeatureId(99)))
        ),
        "removing an unknown feature is not UnknownFeature"
    );
    ensure!(!at(est.remove_labelled(5), "remove_labelled")?, "removed a label never seen");
    if !caps.map {
        return Ok(());
    }
    let obs = three_observations(caps)?;
    let report = at(est.update(&obs, &KnownCorrespondences), "adding")?;
    ensure!(report.added.len() == 3, "added {} of 3", report.added.len());
    let dim = est.state_dim();
    let middle = est.find_labelled(1).ok_or("feature 1 not found by label")?;
    let dof = est.feature(middle).ok_or("feature 1 not found by id")?.kind.dof();
    at(est.remove_feature(middle), "removing")?;
    ensure!(est.state_dim() == dim - dof, "state {} after removing from {dim}", est.state_dim());
    ensure!(est.num_features() == 2, "{} features after removing one of 3", est.num_features());
    ensure!(est.feature(middle).is_none(), "a removed feature is still there");
    ensure!(
        matches!(est.remove_feature(middle), Err(EstimatorError::UnknownFeature(_))),
        "removing twice is not UnknownFeature"
    );
    // The others are still there and still pair.
    let again = at(est.update(&[obs[0], obs[2]], &KnownCorrespondences), "re-observing")?;
    ensure!(again.paired.len() == 2, "{} of 2 pair after a removal", again.paired.len());
    ensure!(at(est.remove_labelled(2), "remove_labelled")?, "label 2 not removed");
    ensure!(est.num_features() == 1, "{} features left", est.num_features());
    let f = &est.features()[0];
    ensure!(f.label == Some(0), "the wrong feature is left: {:?}", f.label);
    ensure!(angle_diff(f.world_from_feature.theta, 0.0).abs() < 0.1, "the feature moved");
    Ok(())
}

fn finish(s: &Subject) -> Result<(), String> {
    for kind in kinds(s.capabilities()) {
        let run = scenario(kind, 41, 0);
        let mut est = at(s.build(&run.initial()), "building")?;
        for (k, step) in run.steps.iter().enumerate() {
            let input = StepInput {
                odometry: step.odometry.as_ref().map(|(u, q)| (u, q)),
                forget: &step.forget,
                observations: &step.observations,
            };
            at(est.step(&input, &KnownCorrespondences), &format!("step {k}"))?;
        }
        let before = state_bits(est.as_ref());
        at(est.finish(&KnownCorrespondences), "finish")?;
        let after = state_bits(est.as_ref());
        if !s.capabilities().deferred_work {
            ensure!(
                before == after,
                "{kind:?}: finish() changed an estimator without deferred work"
            );
        }
        at(est.finish(&KnownCorrespondences), "a second finish")?;
        ensure!(after == state_bits(est.as_ref()), "{kind:?}: a second finish() changed the state");
        let last = run.steps.last().ok_or("an empty scenario")?;
        let nees = pose_nees(&est.robot(), &last.truth).map_err(|e| format!("NEES: {e}"))?;
        ensure!(nees.is_finite() && nees < 30.0, "{kind:?}: NEES {nees:.1} after finish");
    }
    Ok(())
}

fn health(s: &Subject) -> Result<(), String> {
    for kind in kinds(s.capabilities()) {
        let run = scenario(kind, 51, 0);
        let mut est = at(s.build(&run.initial()), "building")?;
        drive(est.as_mut(), &run, &KnownCorrespondences)?;
        let h = est.covariance_health();
        ensure!(h.healthy, "{kind:?}: unhealthy covariance at the end: {h:?}");
        if s.capabilities().joint_covariance {
            ensure!(h.full_matrix, "{kind:?}: joint_covariance but the health of blocks only");
            ensure!(
                h.dim == est.state_dim(),
                "{kind:?}: health of dimension {} for a state of {}",
                h.dim,
                est.state_dim()
            );
        }
    }
    Ok(())
}
