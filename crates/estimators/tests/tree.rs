//! The tree of transformations (`Tree`, Section 3.4): where the model is linear it is the
//! full EKF to rounding (a change of variables of the same Gaussian), and its frames are
//! created as Fig. 12 says.

use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, Tree, TreeConfig};
use segslam_geometry::nalgebra::{Matrix2, Matrix3};
use segslam_geometry::{Gaussian, Observation, Pose2, Segment};

mod common;

/// The linear case: 12 landmarks 0.7 m apart, 20 steps.
fn linear_points_run() -> (Gaussian<Pose2>, Matrix3<f64>, Vec<common::Step>) {
    common::linear_points_run(12, 20, 0.7)
}

#[test]
fn the_tree_is_the_full_ekf_where_the_model_is_linear() {
    let (start, q, steps) = linear_points_run();
    let mut tree = Tree::new(TreeConfig::paper(), &start).expect("tree");
    let mut ekf = GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf");
    let mut frames_expected = 0;
    for (read, seen) in &steps {
        if let Some(read) = read {
            tree.predict(read, &q).expect("predict");
            ekf.predict(read, &q).expect("predict");
        }
        let report = tree.update(seen, &KnownCorrespondences).expect("update");
        ekf.update(seen, &KnownCorrespondences).expect("update");
        if !report.added.is_empty() {
            frames_expected += 1;
            // Fig. 12: a new frame at the robot, the robot re-referenced to it.
            assert!(report.base_changed);
            assert_eq!(tree.filter().robot_estimate(), Pose2::IDENTITY);
            assert!(tree.filter().robot_perturbation_covariance().iter().all(|v| *v == 0.0));
        }
        assert_eq!(tree.num_frames(), frames_expected);
        let (a, b) = (tree.robot(), ekf.robot());
        let dm = (a.mean.to_vector() - b.mean.to_vector()).amax();
        let dc = (a.cov - b.cov).amax();
        assert!(dm < 1e-12 && dc < 1e-12, "robot: mean {dm:e}, covariance {dc:e}");
    }
    assert!(frames_expected >= 5, "{frames_expected} frames");
    let (ft, fe) = (tree.features(), ekf.features());
    assert_eq!(ft.len(), fe.len());
    assert_eq!(ft.len(), 12, "every landmark mapped once");
    for f in &fe {
        let g = ft.iter().find(|g| g.label == f.label).expect("the same landmark");
        let dm = (g.world_from_feature.translation() - f.world_from_feature.translation()).amax();
        let dc = (g.world_covariance() - f.world_covariance()).amax();
        assert!(dm < 1e-12 && dc < 1e-12, "landmark {:?}: {dm:e}, {dc:e}", f.label);
    }
    assert!(tree.covariance_health().healthy);
}

/// A wall seen from the robot at `robot`: its frame in the world and its extent.
fn wall_seen_from(robot: &Pose2, wall: &Pose2, a: f64, b: f64, id: u64) -> Observation {
    let r = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
    let seg = Segment::new(robot.between(wall), a, b).expect("segment");
    Observation::segment(&seg, &r).expect("valid").with_id(id)
}

#[test]
fn walls_mapped_in_old_frames_are_measured_through_the_chain_and_agree_with_the_ekf() {
    // A corridor's two walls and a cross wall far ahead, seen while the heading is
    // uncertain: nonlinear, so the tree and the EKF agree to first order only, and closely.
    let walls = [
        (Pose2::new(4.0, 1.5, 0.0), -4.0, 4.0, 1u64),
        (Pose2::new(4.0, -1.5, 0.0), -4.0, 4.0, 2),
        (Pose2::new(9.0, 0.0, std::f64::consts::FRAC_PI_2), -1.5, 1.5, 3),
    ];
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let q = Matrix3::from_diagonal(&[1e-4, 1e-4, 1e-5].into());
    let mut tree =
        Tree::new(TreeConfig { ekf: EkfConfig::robust(), ..TreeConfig::paper() }, &start)
            .expect("tree");
    let mut ekf = GlobalEkf::new(EkfConfig::robust(), &start).expect("ekf");
    let mut truth = Pose2::IDENTITY;
    for step in 0..30 {
        if step > 0 {
            let u = Pose2::new(0.25, 0.0, 0.0);
            truth = truth.compose(&u);
            tree.predict(&u, &q).expect("predict");
            ekf.predict(&u, &q).expect("predict");
        }
        // The cross wall comes into view after 3 m: a feature of a later frame.
        let seen: Vec<Observation> = walls
            .iter()
            .filter(|(w, ..)| w.x - truth.x < 6.0)
            .map(|&(w, a, b, id)| wall_seen_from(&truth, &w, a, b, id))
            .collect();
        tree.update(&seen, &KnownCorrespondences).expect("update");
        ekf.update(&seen, &KnownCorrespondences).expect("update");
    }
    assert!(tree.num_frames() >= 2, "{} frames", tree.num_frames());
    let (a, b) = (tree.robot(), ekf.robot());
    let dm = (a.mean.to_vector() - b.mean.to_vector()).amax();
    let dc = (a.cov - b.cov).amax() / b.cov.amax();
    assert!(dm < 1e-6 && dc < 1e-3, "robot: mean {dm:e}, covariance (relative) {dc:e}");
    for f in &ekf.features() {
        let g = tree.features().into_iter().find(|g| g.label == f.label).expect("mapped");
        let d = (g.world_from_feature.to_vector() - f.world_from_feature.to_vector()).amax();
        assert!(d < 1e-6, "wall {:?}: {d:e}", f.label);
    }
}

#[test]
fn the_optimistic_tree_keeps_one_covariance_block_per_frame() {
    let (start, q, steps) = linear_points_run();
    let mut tree =
        Tree::new(TreeConfig { optimistic: true, ..TreeConfig::paper() }, &start).expect("tree");
    let mut full = Tree::new(TreeConfig::paper(), &start).expect("tree");
    for (read, seen) in &steps {
        if let Some(read) = read {
            tree.predict(read, &q).expect("predict");
            full.predict(read, &q).expect("predict");
        }
        tree.update(seen, &KnownCorrespondences).expect("update");
        full.update(seen, &KnownCorrespondences).expect("update");
    }
    assert!(tree.is_optimistic() && tree.num_frames() >= 5);
    // Features of different frames are uncorrelated; the full tree's are not.
    let cross = |t: &Tree| {
        let f = t.filter();
        let p = f.covariance();
        let features: Vec<_> = f.elements().iter().filter(|e| e.is_feature()).collect();
        let (a, b) = (features[0], features[features.len() - 1]);
        p[(a.offset, b.offset)].abs().max(p[(a.offset + 1, b.offset + 1)].abs())
    };
    assert!(cross(&tree) == 0.0, "{}", cross(&tree));
    assert!(cross(&full) > 1e-8, "{}", cross(&full));
    // An approximation, not the same Gaussian: here the robot ends 9 mm from the full tree's
    // (landmark noise 3-4 cm), its covariance's trace 1.8 % larger.
    let (a, b) = (tree.robot(), full.robot());
    let dm = (a.mean.to_vector() - b.mean.to_vector()).amax();
    let dc = (a.cov.trace() - b.cov.trace()).abs() / b.cov.trace();
    println!("optimistic against full tree: robot {dm:.2e} m apart, trace {:.1} % off", 100.0 * dc);
    assert!(dm > 0.0 && dm < 0.02 && dc < 0.1, "mean {dm}, trace {dc}");
    assert!(tree.covariance_health().healthy);
}
