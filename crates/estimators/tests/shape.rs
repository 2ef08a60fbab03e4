//! Shape constraints through the public API of [`ShapeEkf`]: which relation is chosen, what
//! the report says, and what the perfect update does to the covariance.

use std::f64::consts::FRAC_PI_2;

use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    Estimator, RelationChoice, ShapeConfig, ShapeConstraint, ShapeEkf, ShapeEkfConfig,
    ShapeRelation, relation_constraint,
};
use segslam_geometry::nalgebra::{Matrix2, Matrix3};
use segslam_geometry::{Gaussian, Observation, Pose2, Segment};

fn seen(robot_from_wall: Pose2, a: f64, b: f64, id: u64) -> Observation {
    let seg = Segment::new(robot_from_wall, a, b).expect("segment");
    Observation::segment(&seg, &Matrix2::new(1e-4, 0.0, 0.0, 4e-5)).expect("valid").with_id(id)
}

fn start() -> Gaussian<Pose2> {
    Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&[1e-4, 1e-4, 1e-5].into()))
        .expect("valid")
}

/// A map with one long wall (y = 1.5, 6 m), then the robot moves 3 m with some heading
/// uncertainty and sees the new walls `new` (and the long wall again).
fn after_moving(config: ShapeEkfConfig, new: &[Observation]) -> (ShapeEkf, Vec<ShapeConstraint>) {
    let mut ekf = ShapeEkf::new(config, &start()).expect("ekf");
    let report = ekf
        .update(&[seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1)], &KnownCorrespondences)
        .expect("adds");
    assert!(report.constraints.is_empty(), "nothing of 2 m to relate to yet");
    ekf.predict(&Pose2::new(3.0, 0.0, 0.0), &Matrix3::from_diagonal(&[1e-3, 1e-3, 4e-4].into()))
        .expect("predict");
    let report = ekf.update(new, &KnownCorrespondences).expect("update");
    (ekf, report.constraints)
}

#[test]
fn each_new_segment_gets_the_relation_it_has_with_the_long_wall() {
    let long = ShapeEkfConfig::paper();
    // Seen from x = 3: the wall again, a cross wall ahead (orthogonal), the opposite wall
    // (parallel, 3 m across), the long wall's continuation after a door (colinear), and a
    // wall at 40° (nothing).
    let new = [
        seen(Pose2::new(0.0, 1.5, 0.0), -1.0, 1.0, 1),
        seen(Pose2::new(2.5, 0.0, FRAC_PI_2 + 0.01), -1.0, 1.0, 2),
        seen(Pose2::new(0.0, -1.5, 0.01), -1.0, 1.0, 3),
        seen(Pose2::new(5.0, 1.5, -0.01), -1.0, 1.0, 4),
        seen(Pose2::new(1.0, -0.5, 0.7), -0.5, 0.5, 5),
    ];
    let (ekf, constraints) = after_moving(long, &new);
    let label = |id| ekf.feature(id).and_then(|f| f.label).expect("labelled");
    let got: Vec<(u64, ShapeRelation, u64, usize)> = constraints
        .iter()
        .map(|c| (label(c.feature), c.relation, label(c.reference), c.rows_applied))
        .collect();
    assert_eq!(
        got,
        vec![
            (2, ShapeRelation::Orthogonal, 1, 1),
            (3, ShapeRelation::Parallel, 1, 1),
            (4, ShapeRelation::Colinear, 1, 2),
        ],
        "{constraints:?}"
    );
    for c in &constraints {
        assert!(c.distance < 6.0 && c.residual.abs() < 1e-300, "{c:?}");
        // Each relation now holds in the mean: exactly for the angle (linear in the
        // perturbations), to second order for colinearity's offset (1 cm of offset, 1e-9 m).
        let (f, m) = (ekf.feature(c.feature).expect("f"), ekf.feature(c.reference).expect("m"));
        let l = relation_constraint(&m.world_from_feature, &f.world_from_feature, c.relation)
            .expect("relate");
        let angle = if c.relation == ShapeRelation::Colinear { l.h[1] } else { l.h[0] };
        assert!(angle.abs() < 1e-12, "{c:?}: h = {}", l.h);
        assert!(l.h.norm() < 1e-8, "{c:?}: h = {}", l.h);
    }
    assert_eq!(ekf.constraints_applied(), 3);
    let h = ekf.covariance_health();
    assert!(h.is_healthy(), "{h:?}");
    // The perfect constraints made some directions exactly known: the covariance is
    // singular (to rounding), not negative.
    assert!(h.relative_min_eigenvalue().abs() < 1e-12, "{h:?}");
}

#[test]
fn a_perfect_constraint_takes_the_heading_back_to_the_map_walls() {
    // The robot turned 3 m away and its heading is uncertain; a cross wall, seen alone, is
    // related to the long wall, which ties the robot's heading to that wall's.
    let cross = [seen(Pose2::new(2.5, 0.0, FRAC_PI_2), -1.0, 1.0, 2)];
    let (shaped, constraints) = after_moving(ShapeEkfConfig::paper(), &cross);
    assert_eq!(constraints.len(), 1);
    let off = ShapeEkfConfig {
        shape: ShapeConfig { orthogonal: false, ..ShapeConfig::paper() },
        ..ShapeEkfConfig::paper()
    };
    let (plain, none) = after_moving(off, &cross);
    assert!(none.is_empty());
    let (vs, vp) = (shaped.robot().cov[(2, 2)], plain.robot().cov[(2, 2)]);
    // Without the constraint the new wall tells nothing about the heading; with it the
    // heading is as uncertain as the long wall's angle plus the cross wall's observation.
    assert!(vs < 0.25 * vp, "heading variance {vs:e} with, {vp:e} without");
    let wall = shaped.features()[0].cov[(1, 1)];
    assert!(vs > wall, "the heading is not better known than the wall it is tied to");
}

#[test]
fn two_constraints_that_say_the_same_are_applied_once() {
    // Relating new segments to each other, with 1 m enough: the two new parallel walls
    // choose each other, the same relation twice; the second is already enforced.
    let config = ShapeEkfConfig {
        shape: ShapeConfig { relate_new_to_new: true, min_length: 1.0, ..ShapeConfig::paper() },
        ..ShapeEkfConfig::paper()
    };
    let mut ekf = ShapeEkf::new(config, &start()).expect("ekf");
    let report = ekf
        .update(
            &[
                seen(Pose2::new(0.0, 1.5, 0.0), -1.0, 1.0, 1),
                seen(Pose2::new(0.0, -1.5, 0.01), -1.0, 1.0, 2),
            ],
            &KnownCorrespondences,
        )
        .expect("update");
    let c = &report.constraints;
    assert_eq!(c.len(), 2, "{c:?}");
    assert_eq!((c[0].relation, c[1].relation), (ShapeRelation::Parallel, ShapeRelation::Parallel));
    assert_eq!((c[0].feature, c[0].reference), (c[1].reference, c[1].feature));
    assert_eq!((c[0].rows_applied, c[1].rows_applied), (1, 0), "{c:?}");
    assert!(c[1].residual.abs() < 1e-9, "{c:?}");
    assert_eq!(ekf.constraints_applied(), 1);
    assert!(ekf.covariance_health().is_healthy());
}

#[test]
fn the_literal_minimum_distance_never_prefers_colinearity_to_parallelism() {
    let new = [seen(Pose2::new(5.0, 1.5, -0.01), -1.0, 1.0, 4)];
    let (_, strongest) = after_moving(ShapeEkfConfig::paper(), &new);
    assert_eq!(strongest.len(), 1);
    assert_eq!(strongest[0].relation, ShapeRelation::Colinear);
    let literal = ShapeEkfConfig {
        shape: ShapeConfig { choice: RelationChoice::MinimumDistance, ..ShapeConfig::paper() },
        ..ShapeEkfConfig::paper()
    };
    let (_, minimum) = after_moving(literal, &new);
    assert_eq!(minimum[0].relation, ShapeRelation::Parallel);
    assert!(minimum[0].distance <= strongest[0].distance);
    let (_, parallel_only) = after_moving(
        ShapeEkfConfig { shape: ShapeConfig::parallel_only(), ..ShapeEkfConfig::paper() },
        &[seen(Pose2::new(2.5, 0.0, FRAC_PI_2), -1.0, 1.0, 2)],
    );
    assert!(parallel_only.is_empty(), "orthogonality is off: {parallel_only:?}");
}

#[test]
fn short_map_segments_are_not_related_to() {
    // The long wall is 6 m; with a 7 m minimum nothing qualifies.
    let config = ShapeEkfConfig {
        shape: ShapeConfig { min_length: 7.0, ..ShapeConfig::paper() },
        ..ShapeEkfConfig::paper()
    };
    let (_, constraints) = after_moving(config, &[seen(Pose2::new(0.0, -1.5, 0.0), -1.0, 1.0, 3)]);
    assert!(constraints.is_empty(), "{constraints:?}");
}
