//! Local map joining (`LocalMaps`, `SpMapFilter::join`): exact where the model is linear
//! (the joined map is the full EKF's), and the singular joint innovation covariance that
//! local shape constraints cause handled by the rank-revealing fusion, against a dense
//! reference with a pseudo-inverse.

use nalgebra::{DMatrix, DVector};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    BasePolicy, EkfConfig, Estimator, FeatureId, GlobalEkf, JacobianBlock, LocalMaps,
    LocalMapsConfig, MeasurementBatch, Robocentric, ShapeConfig, ShapeGates, SpMapFilter,
};
use segslam_geometry::nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2, Segment, pairing_constraint};

mod common;

use common::Step;

/// The linear case of the joining tests: 10 landmarks 0.8 m apart, 16 steps (see
/// [`common::linear_points_run`]).
fn linear_points_run() -> (Gaussian<Pose2>, Matrix3<f64>, Vec<Step>) {
    common::linear_points_run(10, 16, 0.8)
}

/// The local-map configuration of the linear case: a local map full every 1.2 m.
fn linear_points_config(base: LocalMapsConfig) -> LocalMapsConfig {
    LocalMapsConfig {
        ekf: EkfConfig::paper(),
        max_features: 0,
        max_distance: 1.2,
        max_heading_std: 0.0,
        ..base
    }
}

/// The joined map is the full EKF's to rounding: the robot and every landmark, estimate and
/// covariance.
fn assert_same_as_the_full_ekf(maps: &LocalMaps, ekf: &GlobalEkf) {
    let (a, b) = (maps.robot(), ekf.robot());
    let dm = (a.mean.to_vector() - b.mean.to_vector()).amax();
    let dc = (a.cov - b.cov).amax();
    assert!(dm < 1e-12 && dc < 1e-12, "robot: mean {dm:e}, covariance {dc:e}");
    let (fa, fb) = (maps.features(), ekf.features());
    assert_eq!(fa.len(), fb.len(), "every landmark mapped once");
    for f in &fb {
        let g = fa.iter().find(|g| g.label == f.label).expect("the same landmark");
        let dm = (g.world_from_feature.translation() - f.world_from_feature.translation()).amax();
        let dc = (g.world_covariance() - f.world_covariance()).amax();
        assert!(dm < 1e-12 && dc < 1e-12, "landmark {:?}: {dm:e}, {dc:e}", f.label);
    }
}

/// Points seen from a robot whose heading is known exactly: every model is linear, and
/// joining local maps gives the full EKF's estimate to rounding.
#[test]
fn joining_is_exact_where_the_model_is_linear() {
    let (start, q, steps) = linear_points_run();
    let config = linear_points_config(LocalMapsConfig::robust());
    let mut maps = LocalMaps::new(config, &start).expect("local maps");
    let mut ekf = GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf");
    for (read, seen) in &steps {
        if let Some(read) = read {
            maps.predict(read, &q).expect("predict");
            ekf.predict(read, &q).expect("predict");
        }
        maps.update(seen, &KnownCorrespondences).expect("update");
        ekf.update(seen, &KnownCorrespondences).expect("update");
    }
    let joins_before = maps.joins().len();
    let last = maps.finish(&KnownCorrespondences).expect("joins the last local map");
    assert_eq!(maps.joins().len(), joins_before + 1, "finish() joined the last local map");
    // What finish() reports is that join's fusions, for the run's evaluation.
    assert!(last.base_changed && !last.fused.is_empty(), "{last:?}");
    assert_eq!(last.fused, maps.joins()[joins_before].fused);
    assert!(maps.joins().len() >= 4, "{} joins", maps.joins().len());
    assert!(maps.joins().iter().map(|j| j.fused.len()).sum::<usize>() > 5, "fusions happened");
    assert_same_as_the_full_ekf(&maps, &ekf);
    // A second finish() has nothing left to join.
    let again = maps.finish(&KnownCorrespondences).expect("finish again");
    assert!(!again.base_changed && again.fused.is_empty(), "{again:?}");
    assert_eq!(maps.joins().len(), joins_before + 1);
    assert!(maps.covariance_health().healthy);
}

/// Two parallel walls, each map sees both and constrains them to be exactly parallel; joining
/// pairs both: the two fusion constraints on the angle are then dependent (the joint `S` is
/// singular), one row is dropped, and the result is the pseudo-inverse update's.
#[test]
fn a_singular_fusion_is_handled_and_agrees_with_a_dense_reference() {
    let walls =
        [(Pose2::new(0.0, 1.5, 0.0), -2.0, 2.0, 1u64), (Pose2::new(0.0, -1.5, 0.01), -2.0, 2.0, 2)];
    let r = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
    let gates = ShapeGates::new(ShapeConfig::parallel_only()).expect("gates");
    let seen = |robot: &Pose2| -> Vec<Observation> {
        walls
            .iter()
            .map(|&(w, a, b, id)| {
                let seg = Segment::new(robot.between(&w), a, b).expect("segment");
                Observation::segment(&seg, &r).expect("obs").with_id(id)
            })
            .collect()
    };
    // The global map: the robot uncertain, both walls mapped, then made parallel by one
    // perfect constraint (the first wall added before the second so that one relates to the
    // other).
    let start =
        Gaussian::new(Pose2::new(0.2, 0.1, 0.05), Matrix3::identity() * 2e-3).expect("valid");
    let config = EkfConfig::paper();
    let mut global = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
    let obs = seen(&start.mean);
    global.augment(&obs[0]).expect("adds");
    global.predict(&Pose2::new(0.5, 0.0, 0.0), &(Matrix3::identity() * 1e-4)).expect("predict");
    global.augment(&obs[1]).expect("adds");
    let c = global.constrain(&[1], &gates).expect("constrains");
    assert_eq!(c.len(), 1, "the global walls are made parallel");
    // The local map at the global robot, zero covariance, the same two walls, constrained too.
    let origin = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
    let mut local = SpMapFilter::new(&origin, &config, BasePolicy::World).expect("filter");
    local.set_next_id(global.next_id());
    local.predict(&Pose2::new(0.3, 0.05, 0.02), &(Matrix3::identity() * 1e-4)).expect("predict");
    let from = global.robot_estimate().compose(&local.robot_estimate());
    let lobs = seen(&from);
    local.augment(&lobs[0]).expect("adds");
    local.predict(&Pose2::new(0.4, 0.0, 0.0), &(Matrix3::identity() * 1e-4)).expect("predict");
    let from = global.robot_estimate().compose(&local.robot_estimate());
    let lobs = seen(&from);
    local.augment(&lobs[1]).expect("adds");
    let c = local.constrain(&[1], &gates).expect("constrains");
    assert_eq!(c.len(), 1, "the local walls are made parallel");

    // Our join, steps 1 and 3 by hand so that the reference sees the same absorbed state.
    let mut ours = global.clone();
    let absorbed = ours.absorb(&local).expect("absorbs");
    let n = ours.dim();
    let x0: Vec<Pose2> = ours.elements().iter().map(|e| e.estimate).collect();
    let p0 = DMatrix::from_fn(n, n, |i, j| ours.covariance()[(i, j)]);
    let idx = |id| ours.element_index(id).expect("element");
    let pairs: Vec<(usize, usize)> = absorbed
        .iter()
        .map(|(_, new)| {
            let label = ours.elements()[idx(*new)].label;
            let old = ours.elements().iter().position(|e| e.label == label).expect("old");
            (idx(*new), old)
        })
        .collect();
    // The dense reference: the same constraints stacked, S = H P Hᵀ singular, the
    // pseudo-inverse update.
    let mut h = DVector::zeros(4);
    let mut hx = DMatrix::zeros(4, n);
    for (k, &(e, f)) in pairs.iter().enumerate() {
        let (ee, ff) = (ours.elements()[e], ours.elements()[f]);
        let l = pairing_constraint(&Pose2::IDENTITY, &ee.estimate, ee.kind, &ff.estimate, ff.kind)
            .expect("pairs");
        for r in 0..2 {
            h[2 * k + r] = l.h[r];
            for c in 0..2 {
                hx[(2 * k + r, ff.offset + c)] += l.wrt_feature[(r, c)];
                hx[(2 * k + r, ee.offset + c)] += l.wrt_observation[(r, c)];
            }
        }
    }
    let s = &hx * &p0 * hx.transpose();
    let svd = s.clone().svd(true, true);
    let smallest = svd.singular_values.min() / svd.singular_values.max();
    assert!(smallest < 1e-9, "S is singular: relative smallest singular value {smallest:e}");
    let s_pinv = svd.pseudo_inverse(1e-9 * s.amax()).expect("pinv");
    let k = &p0 * hx.transpose() * s_pinv;
    let dp = -(&k * &h);
    let p_ref = &p0 - &k * &hx * &p0;
    // Ours: the perfect fusion of the same pairs.
    let mut batch = MeasurementBatch::new();
    for &(e, f) in &pairs {
        let (ee, ff) = (ours.elements()[e], ours.elements()[f]);
        let l = pairing_constraint(&Pose2::IDENTITY, &ee.estimate, ee.kind, &ff.estimate, ff.kind)
            .expect("pairs");
        let blocks = [
            JacobianBlock { offset: ff.offset, dof: 2, jacobian: l.wrt_feature },
            JacobianBlock { offset: ee.offset, dof: 2, jacobian: l.wrt_observation },
        ];
        batch.push(2, &l.h, &Matrix3::zeros(), &blocks).expect("valid");
    }
    let outcome = ours.correct_perfect(&batch, 1e-9, "test").expect("no breakdown");
    assert_eq!(outcome.kept.iter().filter(|k| !**k).count(), 1, "one dependent row dropped");
    let p1 = ours.covariance();
    let dc = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| (p1[(i, j)] - p_ref[(i, j)]).abs())
        .fold(0.0, f64::max);
    assert!(dc < 1e-12 * p0.amax().max(1.0), "covariance against the pseudo-inverse: {dc:e}");
    for (e, x) in ours.elements().iter().zip(&x0) {
        let moved = x.between(&e.estimate).to_vector();
        let d = e.kind.perturbation(&moved);
        for r in 0..e.kind.dof() {
            assert!(
                (d[r] - dp[e.offset + r]).abs() < 1e-9,
                "element at {}: {d} vs dense",
                e.offset
            );
        }
    }
    // The whole join through the filter: one row dropped, both walls fused, two walls left.
    let mut joined = global.clone();
    let report = joined.join(&local, &KnownCorrespondences, 1e-9).expect("joins");
    assert_eq!(report.fused.len(), 2);
    assert_eq!(report.rows_dropped, 1, "{report:?}");
    assert_eq!(joined.num_features(), 2);
    assert!(joined.health().is_healthy());
    assert!(joined.elements().iter().all(|e| e.kind == FeatureKind::Segment));
}

/// A local map holding one wall in two pieces (two features, the gap between them wider than
/// the overlap margin) joins a global map that has the wall once: the associator pairs
/// one-to-one, so the first pass fuses one piece, and the second pass fuses the other into
/// the same global wall; no copy is left.
#[test]
fn a_wall_in_two_local_pieces_fuses_into_one_global_wall() {
    use segslam_association::{Jcbb, JcbbConfig};
    let wall = Pose2::new(0.0, 2.0, 0.0);
    let r = Matrix2::new(1e-4, 0.0, 0.0, 1e-5);
    let piece = |robot: &Pose2, a: f64, b: f64| -> Observation {
        let seg = Segment::new(robot.between(&wall), a, b).expect("segment");
        Observation::segment(&seg, &r).expect("obs")
    };
    let start =
        Gaussian::new(Pose2::new(0.1, -0.05, 0.01), Matrix3::identity() * 1e-4).expect("valid");
    let config = EkfConfig::paper();
    let mut global = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
    // The global map saw the whole wall, x in [-6, 6].
    let from = global.robot_estimate();
    global.augment(&piece(&from, -6.0 - from.x, 6.0 - from.x)).expect("adds");
    // The local map at the global robot saw it as two pieces, 4 m apart.
    let origin = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
    let mut local = SpMapFilter::new(&origin, &config, BasePolicy::World).expect("filter");
    local.set_next_id(global.next_id());
    let base = global.robot_estimate();
    let robot = base.compose(&local.robot_estimate());
    let a = local.augment(&piece(&robot, -5.0 - robot.x, -2.0 - robot.x)).expect("adds");
    local.predict(&Pose2::new(0.5, 0.0, 0.0), &(Matrix3::identity() * 1e-6)).expect("predict");
    let robot = base.compose(&local.robot_estimate());
    let b = local.augment(&piece(&robot, 2.0 - robot.x, 5.0 - robot.x)).expect("adds");
    assert_eq!(local.num_features(), 2);
    let jcbb = Jcbb::new(JcbbConfig::paper()).expect("jcbb");
    let mut joined = global.clone();
    let report = joined.join(&local, &jcbb, 1e-9).expect("joins");
    assert_eq!(report.passes, 2, "{report:?}");
    assert_eq!(report.fused.len(), 2, "{report:?}");
    let into: Vec<FeatureId> = report.fused.iter().map(|f| f.1).collect();
    assert_eq!(into, vec![FeatureId(0), FeatureId(0)], "both pieces into the global wall");
    assert!(report.fused.iter().any(|f| f.0 == a) && report.fused.iter().any(|f| f.0 == b));
    assert_eq!(joined.num_features(), 1, "no copy left");
    let (s, e) = joined.elements().last().and_then(|el| el.extent).expect("extent");
    assert!(e - s > 11.9, "the wall keeps its extent: {s}..{e}");
    assert!(joined.health().is_healthy());
}

/// A join whose base is off by 4.5 σ in heading (the global filter overconfident): at 95 %
/// JCBB pairs neither local wall with its global copy, with the base inflated 2² for the
/// association (`EkfConfig::join_base_inflation`) both pair, and the fusion, with the
/// filter's own covariance, is the one the true correspondences give.
#[test]
fn a_join_with_an_overconfident_base_pairs_through_the_inflated_base() {
    use segslam_association::{Associator, Jcbb, JcbbConfig};
    let r = Matrix2::new(1e-4, 0.0, 0.0, 1e-5);
    let walls = [Pose2::new(0.0, 1.5, 0.0), Pose2::new(2.0, 0.0, std::f64::consts::FRAC_PI_2)];
    let seen = |robot: &Pose2, i: usize| -> Observation {
        let seg = Segment::new(robot.between(&walls[i]), -3.0, 3.0).expect("segment");
        Observation::segment(&seg, &r).expect("obs").with_id(i as u64 + 1)
    };
    let var = 1e-4;
    let delta = 4.5 * (var + 2.0 * r[(1, 1)]).sqrt();
    let truth = Pose2::new(0.0, 0.0, delta);
    let join = |k: f64, associator: &dyn Associator| {
        let config = EkfConfig { join_base_inflation: k, ..EkfConfig::paper() };
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-8).expect("valid");
        let mut global = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
        for i in 0..2 {
            global.augment(&seen(&Pose2::IDENTITY, i)).expect("adds");
        }
        // The robot turns on the spot: its heading is uncertain relative to the walls.
        let q = Matrix3::from_diagonal(&[0.0, 0.0, var].into());
        global.predict(&Pose2::IDENTITY, &q).expect("predict");
        // The local map starts at the global robot, whose true heading is `delta`.
        let origin = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
        let mut local = SpMapFilter::new(&origin, &config, BasePolicy::World).expect("filter");
        local.set_next_id(global.next_id());
        for i in 0..2 {
            local.augment(&seen(&truth, i)).expect("adds");
        }
        let report = global.join(&local, associator, 1e-9).expect("joins");
        (global, report)
    };
    let jcbb = Jcbb::new(JcbbConfig::paper()).expect("jcbb");
    let (off, report) = join(1.0, &jcbb);
    assert!(report.fused.is_empty(), "{report:?}");
    assert_eq!(off.num_features(), 4, "both walls copied");
    let (on, report) = join(2.0, &jcbb);
    assert_eq!(report.fused.len(), 2, "{report:?}");
    assert_eq!(on.num_features(), 2);
    let (known, report) = join(1.0, &KnownCorrespondences);
    assert_eq!(report.fused.len(), 2, "{report:?}");
    let (a, b) = (on.robot_estimate(), known.robot_estimate());
    assert!((a.to_vector() - b.to_vector()).norm() < 1e-12, "{a:?} {b:?}");
    let n = on.dim();
    assert_eq!(n, known.dim());
    for i in 0..n {
        for j in 0..n {
            assert!((on.get(i, j) - known.get(i, j)).abs() < 1e-15, "P[{i}, {j}]");
        }
    }
    // The correction took the robot's heading most of the way to the truth.
    assert!(a.theta > 0.5 * delta, "{} for {delta}", a.theta);
}

/// With a segment model noise the fusion at joining is the EKF update of the pairing with
/// that noise (a dense reference), then the copy's rows and columns deleted.
#[test]
fn a_noisy_fusion_is_the_ekf_update_with_the_model_noise() {
    let wall = Pose2::new(0.5, 1.8, 0.02);
    let r = Matrix2::new(4e-4, 0.0, 0.0, 1e-4);
    let seen = |robot: &Pose2| -> Observation {
        let seg = Segment::new(robot.between(&wall), -2.0, 2.0).expect("segment");
        Observation::segment(&seg, &r).expect("obs")
    };
    let config = EkfConfig { segment_model_noise: [0.05, 0.02], ..EkfConfig::paper() };
    let start =
        Gaussian::new(Pose2::new(0.2, 0.1, 0.05), Matrix3::identity() * 2e-3).expect("valid");
    let mut global = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
    global.augment(&seen(&start.mean)).expect("adds");
    let origin = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() };
    let mut local = SpMapFilter::new(&origin, &config, BasePolicy::World).expect("filter");
    local.set_next_id(global.next_id());
    local.predict(&Pose2::new(0.6, 0.1, 0.03), &(Matrix3::identity() * 1e-3)).expect("predict");
    // Seen from a slightly wrong pose, so that the innovation is not zero.
    let from = global
        .robot_estimate()
        .compose(&local.robot_estimate())
        .compose(&Pose2::new(0.02, -0.01, 0.01));
    local.augment(&seen(&from)).expect("adds");

    let mut ours = global.clone();
    ours.absorb(&local).expect("absorbs");
    let n = ours.dim();
    let p0 = DMatrix::from_fn(n, n, |i, j| ours.covariance()[(i, j)]);
    let (e, f) = (1, 0);
    let (ee, ff) = (ours.elements()[e], ours.elements()[f]);
    let l = pairing_constraint(&Pose2::IDENTITY, &ee.estimate, ee.kind, &ff.estimate, ff.kind)
        .expect("pairs");
    let mut hx = DMatrix::zeros(2, n);
    for r in 0..2 {
        for c in 0..2 {
            hx[(r, ff.offset + c)] += l.wrt_feature[(r, c)];
            hx[(r, ee.offset + c)] += l.wrt_observation[(r, c)];
        }
    }
    let rm = DMatrix::from_diagonal(&DVector::from_vec(vec![0.05f64.powi(2), 0.02f64.powi(2)]));
    let h = DVector::from_vec(vec![l.h[0], l.h[1]]);
    assert!(h.norm() > 1e-3, "a real innovation: {h}");
    let s = &hx * &p0 * hx.transpose() + rm;
    let k = &p0 * hx.transpose() * s.try_inverse().expect("S invertible");
    let dp = -(&k * &h);
    let p_ref = &p0 - &k * &hx * &p0;
    let x0: Vec<Pose2> = ours.elements().iter().map(|e| e.estimate).collect();
    let offsets: Vec<(usize, usize)> =
        ours.elements().iter().map(|e| (e.offset, e.kind.dof())).collect();
    let fusion = ours.fuse(&[(e, f)], 1e-9).expect("fuses");
    assert_eq!((fusion.rows_applied, fusion.rows_dropped), (2, 0));
    assert_eq!(ours.num_features(), 1, "the copy is gone");
    // What is left: the robot (offsets 0-2) and the global wall (3-4), offsets unchanged.
    let keep: Vec<usize> = (0..5).collect();
    let p1 = ours.covariance();
    for (a, &i) in keep.iter().enumerate() {
        for (b, &j) in keep.iter().enumerate() {
            let d = (p1[(a, b)] - p_ref[(i, j)]).abs();
            assert!(d < 1e-12, "P[{i},{j}]: {} vs {}", p1[(a, b)], p_ref[(i, j)]);
        }
    }
    for (k, el) in ours.elements().iter().enumerate() {
        let (o, dof) = offsets[k];
        let moved = el.kind.perturbation(&x0[k].between(&el.estimate).to_vector());
        for r in 0..dof {
            assert!((moved[r] - dp[o + r]).abs() < 1e-9, "element {k}: {moved} vs dense");
        }
    }
}

/// A full local map is joined at the next scan, before that scan's observations: the new
/// local map starts at the robot's pose of that scan, so its first walls are mapped from its
/// base with no robot uncertainty, and a heading limit below one odometry step's noise does
/// not fill it at once. (Joined at the scan that filled it, every local map after the first
/// would start one noisy step before its first observation, and the heading limit would
/// fill each at its first scan.)
#[test]
fn a_full_local_map_is_joined_at_the_next_scan_from_its_base() {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let config = LocalMapsConfig {
        ekf: EkfConfig::paper(),
        max_features: 0,
        max_distance: 2.0,
        max_heading_std: 3f64.to_radians(),
        ..LocalMapsConfig::robust()
    };
    let mut maps = LocalMaps::new(config, &start).expect("local maps");
    // One step's heading noise (5°) is above the limit.
    let q = Matrix3::from_diagonal(&[1e-3, 1e-3, 5f64.to_radians().powi(2)].into());
    let r = Matrix2::from_diagonal(&[1e-4, 1e-4].into());
    let landmarks: Vec<Vector2<f64>> = (0..40)
        .map(|i| Vector2::new(0.5 * f64::from(i), if i % 2 == 0 { 1.5 } else { -1.5 }))
        .collect();
    let mut truth = Pose2::IDENTITY;
    let mut scans_per_map = vec![0usize];
    for step in 0..30 {
        if step > 0 {
            let u = Pose2::new(0.5, 0.0, 0.0);
            truth = truth.compose(&u);
            maps.predict(&u, &q).expect("predict");
        }
        let joins_before = maps.joins().len();
        let seen: Vec<Observation> = landmarks
            .iter()
            .enumerate()
            .filter(|(_, l)| (*l - truth.translation()).norm() < 2.5)
            .map(|(i, l)| {
                Observation::point(&truth.inverse_transform_point(l), &r)
                    .expect("valid")
                    .with_id(i as u64)
            })
            .collect();
        let report = maps.update(&seen, &KnownCorrespondences).expect("update");
        let joined = maps.joins().len() > joins_before;
        assert_eq!(report.base_changed, joined);
        if joined {
            // The new local map started at this scan's robot, and this scan's walls were
            // added to it with no robot uncertainty.
            assert_eq!(maps.local().robot_estimate(), Pose2::IDENTITY);
            assert!(maps.local().robot_perturbation_covariance().amax() == 0.0);
            assert!(maps.local().num_features() > 0, "this scan's landmarks are in the new map");
            scans_per_map.push(0);
        }
        *scans_per_map.last_mut().expect("one map") += 1;
    }
    maps.finish(&KnownCorrespondences).expect("finish");
    assert!(scans_per_map.len() >= 5, "local maps: {scans_per_map:?}");
    let whole = &scans_per_map[..scans_per_map.len() - 1];
    assert!(whole.iter().all(|&n| n >= 4), "every full local map holds its 2 m: {scans_per_map:?}");
}

/// Points seen from a robot whose heading is known: the robocentric filter is the global one
/// there, so changing its base back to the world (`rebase_to_world`, what robocentric map
/// joining does to a local map) must give the global filter's whole state and covariance,
/// cross terms included, to rounding.
#[test]
fn rebasing_a_robocentric_filter_to_the_world_gives_the_global_filter_where_linear() {
    let start = Gaussian::new(
        Pose2::new(1.0, -0.5, 0.4),
        Matrix3::from_diagonal(&[1e-2, 2e-2, 0.0].into()),
    )
    .expect("valid");
    let mut global = GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf");
    let mut rc = Robocentric::new(EkfConfig::paper(), &start).expect("robocentric");
    let r = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
    let q = Matrix3::from_diagonal(&[4e-4, 1e-4, 0.0].into());
    let landmarks: Vec<Vector2<f64>> = (0..8)
        .map(|i| Vector2::new(1.0 + 0.7 * f64::from(i), if i % 2 == 0 { 1.5 } else { -1.8 }))
        .collect();
    let mut truth = start.mean;
    for step in 0..12 {
        if step > 0 {
            let u = Pose2::new(0.35, 0.03, 0.0);
            truth = truth.compose(&u);
            let read = Pose2::new(u.x + 0.01, u.y - 0.004, 0.0);
            global.predict(&read, &q).expect("predict");
            rc.predict(&read, &q).expect("predict");
        }
        let seen: Vec<Observation> = landmarks
            .iter()
            .enumerate()
            .filter(|(_, l)| (*l - truth.translation()).norm() < 3.0)
            .map(|(i, l)| {
                let z = truth.inverse_transform_point(l) + Vector2::new(-0.01, 0.02);
                Observation::point(&z, &r).expect("valid").with_id(i as u64)
            })
            .collect();
        global.update(&seen, &KnownCorrespondences).expect("update");
        rc.update(&seen, &KnownCorrespondences).expect("update");
    }
    let mut rebased = rc.filter().clone();
    assert!(rebased.world_frame_estimate().is_some());
    rebased.rebase_to_world().expect("rebase");
    let g = global.filter();
    assert_eq!(rebased.policy(), BasePolicy::World);
    assert!(rebased.world_frame_estimate().is_none(), "the world frame left the state");
    assert_eq!(rebased.dim(), g.dim());
    let dr = (rebased.robot_estimate().to_vector() - g.robot_estimate().to_vector()).amax();
    assert!(dr < 1e-12, "robot {dr:e}");
    for (a, b) in rebased.elements().iter().zip(g.elements()) {
        assert_eq!(a.label, b.label);
        assert_eq!(a.offset, b.offset);
        let d = (a.estimate.translation() - b.estimate.translation()).amax();
        assert!(d < 1e-12, "landmark {:?}: {d:e}", a.label);
    }
    let (pa, pb) = (rebased.covariance(), g.covariance());
    let mut dp: f64 = 0.0;
    for i in 0..g.dim() {
        for j in 0..g.dim() {
            dp = dp.max((pa[(i, j)] - pb[(i, j)]).abs());
        }
    }
    assert!(dp < 1e-12, "covariance {dp:e}");
    assert!(rebased.rebase_to_world().is_err(), "a world-based filter has no frame to go back to");
}

/// Robocentric map joining (`LocalMapsConfig::robocentric`) where every model is linear:
/// the same joined map as the full EKF, as the local maps with a fixed base.
#[test]
fn robocentric_map_joining_is_exact_where_the_model_is_linear() {
    let (start, q, steps) = linear_points_run();
    let config = linear_points_config(LocalMapsConfig::robocentric());
    let mut maps = LocalMaps::new(config, &start).expect("local maps");
    let mut plain =
        LocalMaps::new(LocalMapsConfig { robocentric: false, ..config }, &start).expect("plain");
    let mut ekf = GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf");
    for (step, (read, seen)) in steps.iter().enumerate() {
        if let Some(read) = read {
            maps.predict(read, &q).expect("predict");
            plain.predict(read, &q).expect("predict");
            ekf.predict(read, &q).expect("predict");
        }
        maps.update(seen, &KnownCorrespondences).expect("update");
        plain.update(seen, &KnownCorrespondences).expect("update");
        ekf.update(seen, &KnownCorrespondences).expect("update");
        // Between joins the robot, composed through the robocentric local map, is the one
        // of the local maps with a fixed base.
        let (a, b) = (maps.robot(), plain.robot());
        let dm = (a.mean.to_vector() - b.mean.to_vector()).amax();
        let dc = (a.cov - b.cov).amax();
        assert!(dm < 1e-12 && dc < 1e-12, "step {step}: robot {dm:e}, {dc:e}");
        assert_eq!(maps.joins().len(), plain.joins().len(), "step {step}");
    }
    assert_eq!(maps.local().policy(), BasePolicy::RobotAfterEveryPrediction);
    maps.finish(&KnownCorrespondences).expect("joins the last local map");
    assert!(maps.joins().len() >= 4, "{} joins", maps.joins().len());
    assert_same_as_the_full_ekf(&maps, &ekf);
}

/// Removing several features at once (what a join does with its fused copies) is removing
/// them one by one: the same elements, offsets and covariance; an unknown id removes nothing.
#[test]
fn removing_many_features_at_once_is_removing_them_one_by_one() {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&[1e-2, 1e-2, 1e-3].into()))
        .expect("valid");
    let mut f = SpMapFilter::new(&start, &EkfConfig::paper(), BasePolicy::World).expect("filter");
    let r = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
    let q = Matrix3::from_diagonal(&[4e-4, 1e-4, 1e-4].into());
    let mut ids = Vec::new();
    for k in 0..8 {
        f.predict(&Pose2::new(0.3, 0.0, 0.05), &q).expect("predict");
        let z = Vector2::new(1.0 + 0.3 * f64::from(k), if k % 2 == 0 { 1.0 } else { -1.0 });
        ids.push(f.augment(&Observation::point(&z, &r).expect("valid")).expect("add"));
    }
    let gone = [ids[6], ids[1], ids[3], ids[1]];
    let mut one = f.clone();
    for id in [ids[1], ids[3], ids[6]] {
        one.remove(id).expect("remove");
    }
    let mut many = f.clone();
    many.remove_many(&gone).expect("remove many");
    assert_eq!(many.dim(), f.dim() - 6);
    assert_eq!(many.elements(), one.elements());
    let (a, b) = (many.covariance(), one.covariance());
    for i in 0..many.dim() {
        for j in 0..many.dim() {
            assert_eq!(a[(i, j)].to_bits(), b[(i, j)].to_bits(), "({i}, {j})");
        }
    }
    let before = many.clone();
    assert!(many.remove_many(&[ids[0], FeatureId(999)]).is_err());
    assert_eq!(many.elements(), before.elements(), "nothing removed on an unknown id");
}
