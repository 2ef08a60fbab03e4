//! The segment parts of the SPMap EKF (paper Section 2.1 and Fig. 9): the geometric update of
//! extents, the re-centring of a segment's frame, the segment-overlap gate that association
//! sees, and which unpaired observations become features.

use segslam_association::{
    Associator, Jcbb, JcbbConfig, KnownCorrespondences, NearestNeighbour, NnConfig,
};
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, MapFeature};
use segslam_geometry::nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{Gaussian, Observation, Pose2, Segment};

const R: [f64; 3] = [1e-4, 1e-6, 4e-5];

fn r() -> Matrix2<f64> {
    Matrix2::new(R[0], R[1], R[1], R[2])
}

/// A wall seen from the robot: its frame in the robot frame and its extent.
fn seen(robot_from_wall: Pose2, a: f64, b: f64, id: u64) -> Observation {
    let seg = Segment::new(robot_from_wall, a, b).expect("segment");
    Observation::segment(&seg, &r()).expect("valid").with_id(id)
}

fn start(var: [f64; 3]) -> Gaussian<Pose2> {
    Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&var.into())).expect("valid")
}

fn no_recentring() -> EkfConfig {
    EkfConfig { recenter_distance: None, ..EkfConfig::paper() }
}

/// The world endpoints of a map segment.
fn endpoints(f: &MapFeature) -> [Vector2<f64>; 2] {
    let (a, b) = f.extent.expect("a segment has an extent");
    Segment::new(f.world_from_feature, a, b).expect("segment").endpoints()
}

/// The variance of a map segment's offset at world point `p` on it: `[1, t] P [1, t]ᵀ` with
/// `t` the coordinate of `p` along the segment's frame.
fn offset_variance_at(f: &MapFeature, p: &Vector2<f64>) -> f64 {
    let s = Segment::new(f.world_from_feature, 0.0, 0.0).expect("segment");
    let t = s.coordinate_of(p);
    f.cov[(0, 0)] + 2.0 * t * f.cov[(0, 1)] + t * t * f.cov[(1, 1)]
}

#[test]
fn the_geometric_update_grows_extents_along_the_map_segment_and_never_moves_it_along_itself() {
    let mut ekf = GlobalEkf::new(no_recentring(), &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    // The wall y = 1.5, seen over x ∈ [−1, 1].
    ekf.update(&[seen(Pose2::new(0.0, 1.5, 0.0), -1.0, 1.0, 7)], &KnownCorrespondences)
        .expect("adds");
    let before = ekf.features()[0];
    // Drive 2 m along it and see x ∈ [0.5, 3.5] of the world, with the observation's frame
    // facing the other way (a segment's frame may): its own extent is [−1.5, 1.5] about
    // world x = 2.
    ekf.predict(&Pose2::new(2.0, 0.0, 0.0), &(Matrix3::identity() * 1e-4)).expect("predict");
    let back = Pose2::new(0.0, 1.52, std::f64::consts::PI + 0.01);
    let report = ekf.update(&[seen(back, -1.5, 1.5, 7)], &KnownCorrespondences).expect("pairs");
    assert_eq!(report.paired.len(), 1);
    let after = ekf.features()[0];
    // The filter moved the wall across itself (and turned it a little), never along: its
    // frame's origin moved only along its normal.
    let moved = before.world_from_feature.between(&after.world_from_feature);
    assert!(moved.x.abs() < 1e-12, "moved along the wall by {}", moved.x);
    assert!(moved.y.abs() > 1e-4, "the update did move it across ({})", moved.y);
    // The extent grew to the far end of the observation, in the map segment's own frame
    // (origin still at world x ≈ 0), and kept its start: [−1, ≈ 3.5].
    let (a, b) = after.extent.expect("extent");
    assert!((a + 1.0).abs() < 1e-9, "start {a}");
    assert!((b - 3.5).abs() < 0.05, "end {b}");
    let [p, q] = endpoints(&after);
    assert!((p.x + 1.0).abs() < 0.01 && (q.x - 3.5).abs() < 0.05, "{p} {q}");
    // A piece inside the extent does not shrink it.
    let inside = seen(Pose2::new(0.0, 1.5, 0.0), -0.3, 0.3, 7);
    ekf.update(&[inside], &KnownCorrespondences).expect("pairs");
    let (a2, b2) = ekf.features()[0].extent.expect("extent");
    assert!(a2 <= a + 1e-12 && b2 >= b - 1e-12, "[{a}, {b}] became [{a2}, {b2}]");
}

#[test]
fn recentring_changes_the_frame_not_the_estimate() {
    // Two filters, identical but for re-centring; the wall grows to one side until its middle
    // is more than 1 m from its frame's origin.
    let mut plain = GlobalEkf::new(no_recentring(), &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    let mut moved = GlobalEkf::new(EkfConfig::paper(), &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    let q = Matrix3::identity() * 1e-4;
    for e in [&mut plain, &mut moved] {
        e.update(&[seen(Pose2::new(0.0, 1.5, 0.01), -1.0, 1.0, 3)], &KnownCorrespondences)
            .expect("adds");
        e.predict(&Pose2::new(2.0, 0.0, 0.0), &q).expect("predict");
        e.update(&[seen(Pose2::new(0.0, 1.49, -0.01), -1.5, 1.5, 3)], &KnownCorrespondences)
            .expect("pairs");
    }
    let (fp, fm) = (plain.features()[0], moved.features()[0]);
    let (ap, bp) = fp.extent.expect("extent");
    let (am, bm) = fm.extent.expect("extent");
    assert!((0.5 * (ap + bp)).abs() > 1.0, "the plain filter's wall is off-centre");
    assert!((am + bm).abs() < 1e-9, "the re-centred wall's frame is at its middle: [{am}, {bm}]");
    // Same line, same endpoints, same robot, same offset variance at any point of the wall.
    let (ep, em) = (endpoints(&fp), endpoints(&fm));
    assert!((ep[0] - em[0]).norm() < 1e-9 && (ep[1] - em[1]).norm() < 1e-9);
    assert!(fp.world_from_feature.between(&fm.world_from_feature).y.abs() < 1e-12);
    for p in [ep[0], ep[1], (ep[0] + ep[1]) * 0.5] {
        let (vp, vm) = (offset_variance_at(&fp, &p), offset_variance_at(&fm, &p));
        assert!((vp - vm).abs() < 1e-12 * vp, "offset variance at {p}: {vp} vs {vm}");
    }
    assert!((fp.cov[(1, 1)] - fm.cov[(1, 1)]).abs() < 1e-15, "the angle variance is the same");
    let (rp, rm) = (plain.robot(), moved.robot());
    assert_eq!(rp.mean, rm.mean);
    assert!((rp.cov - rm.cov).amax() < 1e-18);
    // The re-centred filter's covariance is still exactly symmetric and healthy.
    let h = moved.covariance_health();
    assert!(h.is_healthy() && h.max_asymmetry.abs() < 1e-300, "{h:?}");
    // And the next observation gives the same correction to first order: the two differ by
    // a small fraction of the correction itself (linearisation at another point).
    let mut predicted = Pose2::IDENTITY;
    for e in [&mut plain, &mut moved] {
        e.predict(&Pose2::new(0.5, 0.0, 0.0), &q).expect("predict");
        predicted = e.robot().mean;
        e.update(&[seen(Pose2::new(0.0, 1.51, 0.005), -1.0, 1.0, 3)], &KnownCorrespondences)
            .expect("pairs");
    }
    let (rp, rm) = (plain.robot(), moved.robot());
    let (dm, dc) = ((rp.mean.to_vector() - rm.mean.to_vector()).amax(), (rp.cov - rm.cov).amax());
    let correction = (rm.mean.to_vector() - predicted.to_vector()).amax();
    println!(
        "after the next update: means differ by {dm:e} (correction {correction:e}), \
         covariances by {dc:e} (of {:e})",
        rp.cov.amax()
    );
    assert!(dm < 1e-3 * correction);
    assert!(dc < 1e-6 * rp.cov.amax());
}

/// A robot that has drifted along a wall: the same short wall, seen 1.5 m from where the map
/// has it.
fn drifted(config: EkfConfig) -> (GlobalEkf, Observation) {
    let mut ekf = GlobalEkf::new(config, &start([1e-6, 1e-6, 1e-8])).expect("ekf");
    ekf.update(&[seen(Pose2::new(2.0, 1.5, 0.0), -0.5, 0.5, 1)], &KnownCorrespondences)
        .expect("adds");
    // 20 m of odometry with 0.25 m of along-track uncertainty and little heading error.
    ekf.predict(&Pose2::IDENTITY, &Matrix3::from_diagonal(&[0.0625, 1e-6, 1e-8].into()))
        .expect("predict");
    // The robot is really 2.5 m further along than it believes: it sees the wall 2.5 m
    // further back, 1.5 m short of the mapped extent.
    (ekf, seen(Pose2::new(-0.5, 1.5, 0.0), -0.5, 0.5, 1))
}

#[test]
fn the_overlap_gate_widens_with_the_robot_uncertainty_along_the_wall() {
    let nn = NearestNeighbour::new(NnConfig::paper()).expect("nn");
    // The fixed margin (0.5 m) misses the 1.5 m drift: the wall is mapped again.
    let fixed = EkfConfig { segment_overlap_sigmas: 0.0, ..EkfConfig::paper() };
    let (mut ekf, obs) = drifted(fixed);
    let report = ekf.update(&[obs], &nn).expect("update");
    assert!(report.paired.is_empty() && report.added.len() == 1, "{report:?}");
    // With 3 σ of the robot's along-track uncertainty (0.25 m): 0.5 + 0.75 m, still short.
    // With 6 σ: 2 m, and the wall pairs.
    let (mut ekf, obs) = drifted(EkfConfig::paper());
    let report = ekf.update(&[obs], &nn).expect("update");
    assert!(report.paired.is_empty(), "{report:?}");
    let wide = EkfConfig { segment_overlap_sigmas: 6.0, ..EkfConfig::paper() };
    let (mut ekf, obs) = drifted(wide);
    let report = ekf.update(&[obs], &nn).expect("update");
    assert_eq!(report.paired.len(), 1, "{report:?}");
    // The correction cannot move the robot along the wall: its along-track uncertainty stays.
    assert!(ekf.robot().cov[(0, 0)] > 0.06, "{}", ekf.robot().cov);
}

/// JCBB at 95 %, one observation per feature (the paper's association).
fn jcbb() -> Jcbb {
    Jcbb::new(JcbbConfig::paper()).expect("jcbb")
}

#[test]
fn a_wall_seen_in_two_pieces_is_not_mapped_twice_with_the_duplicate_guard() {
    let pieces = |ekf: &mut GlobalEkf, assoc: &dyn Associator| {
        ekf.update(&[seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1)], assoc).expect("adds");
        ekf.predict(&Pose2::new(0.2, 0.0, 0.0), &(Matrix3::identity() * 1e-6)).expect("predict");
        // Something stands in front of the wall's middle: two pieces of the same line.
        let left = seen(Pose2::new(-1.7, 1.5, 0.0), -1.0, 1.0, 1);
        let right = seen(Pose2::new(1.8, 1.5, 0.0), -1.0, 1.0, 1);
        ekf.update(&[left, right], assoc).expect("update")
    };
    let small = start([1e-6, 1e-6, 1e-8]);
    // The paper's rule: one-to-one JCBB pairs one piece; the other is a new feature.
    let mut paper = GlobalEkf::new(EkfConfig::paper(), &small).expect("ekf");
    let report = pieces(&mut paper, &jcbb());
    assert_eq!((report.paired.len(), report.added.len()), (1, 1), "{report:?}");
    assert_eq!(paper.num_features(), 2);
    // The guard: the second piece is compatible with the mapped wall, so it is ignored.
    let mut robust = GlobalEkf::new(EkfConfig::robust(), &small).expect("ekf");
    let report = pieces(&mut robust, &jcbb());
    assert_eq!((report.paired.len(), report.added.len()), (1, 0), "{report:?}");
    assert_eq!(report.ignored.len(), 1);
    assert_eq!(robust.num_features(), 1);
}

#[test]
fn a_scan_of_which_nothing_pairs_is_recovered_or_guarded_not_mapped_again() {
    // The robot's heading is off by 3 σ: the wall fails JCBB's 95 % test but is compatible
    // at 99.9 % with one mapped wall, and only with it: the recovery pairs it.
    let var = 1e-5;
    let q = Matrix3::from_diagonal(&[0.0, 0.0, var].into());
    // The angle innovation's variance: the robot's, the observation's and the mapped wall's.
    let off = 3.0 * (var + 2.0 * R[2]).sqrt();
    let wall = seen(Pose2::new(0.0, 1.5, off), -3.0, 3.0, 1);
    let mut ekf = GlobalEkf::new(EkfConfig::robust(), &start([1e-6, 1e-6, 1e-8])).expect("ekf");
    ekf.update(&[seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1)], &jcbb()).expect("adds");
    ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
    let report = ekf.update(&[wall], &jcbb()).expect("update");
    assert_eq!((report.paired.len(), report.added.len()), (1, 0), "{report:?}");
    assert_eq!(ekf.num_features(), 1);
    // With the old rule it is mapped a second time.
    let old = EkfConfig { guard_unpaired_scans: false, ..EkfConfig::robust() };
    let mut ekf = GlobalEkf::new(old, &start([1e-6, 1e-6, 1e-8])).expect("ekf");
    ekf.update(&[seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1)], &jcbb()).expect("adds");
    ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
    let report = ekf.update(&[wall], &jcbb()).expect("update");
    assert_eq!((report.paired.len(), report.added.len()), (0, 1), "{report:?}");
    // Two mapped walls 1.5 cm apart, both compatible at 99.9 %: ambiguous, no recovery;
    // the guard ignores the wall rather than mapping it a third time.
    let mut ekf = GlobalEkf::new(EkfConfig::robust(), &start([1e-6, 1e-6, 1e-8])).expect("ekf");
    let two = [
        seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1),
        seen(Pose2::new(0.0, 1.515, 0.0), -3.0, 3.0, 2),
    ];
    ekf.update(&two, &jcbb()).expect("adds both");
    assert_eq!(ekf.num_features(), 2);
    ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
    let report = ekf.update(&[wall], &jcbb()).expect("update");
    assert_eq!((report.paired.len(), report.added.len()), (0, 0), "{report:?}");
    assert_eq!(report.ignored, vec![0]);
    // A wall off by far more than the guard's 99.9 % is a new wall.
    let mut ekf = GlobalEkf::new(EkfConfig::robust(), &start([1e-6, 1e-6, 1e-8])).expect("ekf");
    ekf.update(&[seen(Pose2::new(0.0, 1.5, 0.0), -3.0, 3.0, 1)], &jcbb()).expect("adds");
    ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
    let far = seen(Pose2::new(0.0, 1.5, 5.0 * (var + 2.0 * R[2]).sqrt()), -3.0, 3.0, 1);
    let report = ekf.update(&[far], &jcbb()).expect("update");
    assert_eq!((report.paired.len(), report.added.len()), (0, 1), "{report:?}");
}

#[test]
fn a_scan_of_which_nothing_pairs_after_a_large_heading_error_is_relocalized_with_an_inflated_robot()
{
    // Two walls at right angles, mapped from the origin; then a heading error of 5 σ of the
    // angle innovation: every pairing fails JCBB's 95 % and the guard's 99.9 %.
    let var = 1e-4;
    let q = Matrix3::from_diagonal(&[0.0, 0.0, var].into());
    let walls = [Pose2::new(0.0, 1.5, 0.0), Pose2::new(2.0, 0.0, std::f64::consts::FRAC_PI_2)];
    let seen_from = |robot: &Pose2, ids: &[usize]| -> Vec<Observation> {
        ids.iter()
            .map(|&i| seen(robot.inverse().compose(&walls[i]), -3.0, 3.0, i as u64 + 1))
            .collect()
    };
    let delta = 5.0 * (var + 2.0 * R[2]).sqrt();
    let truth = Pose2::new(0.0, 0.0, delta);
    let run = |k: f64, ids: &[usize], assoc: &dyn Associator| {
        let config = EkfConfig { unpaired_scan_inflation: k, ..EkfConfig::robust() };
        let mut ekf = GlobalEkf::new(config, &start([1e-6, 1e-6, 1e-8])).expect("ekf");
        ekf.update(&seen_from(&Pose2::IDENTITY, &[0, 1]), &jcbb()).expect("adds");
        ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
        let report = ekf.update(&seen_from(&truth, ids), assoc).expect("update");
        (ekf, report)
    };
    // Off: both walls mapped a second time.
    let (ekf, report) = run(1.0, &[0, 1], &jcbb());
    assert_eq!((report.paired.len(), report.added.len()), (0, 2), "{report:?}");
    assert_eq!(ekf.num_features(), 4);
    // With the robot's covariance inflated 3² for the association: both pair, nothing is
    // added, and the correction (with the filter's own covariance) is the one that the true
    // correspondences give.
    let (ekf, report) = run(3.0, &[0, 1], &jcbb());
    assert_eq!((report.paired.len(), report.added.len()), (2, 0), "{report:?}");
    assert_eq!(ekf.num_features(), 2);
    let (known, _) = run(1.0, &[0, 1], &KnownCorrespondences);
    let (a, b) = (ekf.robot(), known.robot());
    assert!((a.mean.to_vector() - b.mean.to_vector()).norm() < 1e-12, "{a:?} {b:?}");
    assert!((a.cov - b.cov).norm() < 1e-15, "{a:?} {b:?}");
    assert!(a.mean.theta > 0.5 * delta, "heading {} for {delta}", a.mean.theta);
    // One wall alone is too easily the wrong one under an inflated covariance: not taken.
    let (ekf, report) = run(3.0, &[0], &jcbb());
    assert_eq!((report.paired.len(), report.added.len()), (0, 1), "{report:?}");
    assert_eq!(ekf.num_features(), 3);
}

#[test]
fn short_unpaired_segments_can_be_left_out_of_the_map() {
    let config = EkfConfig { min_new_segment_length: 0.5, ..EkfConfig::paper() };
    let mut ekf = GlobalEkf::new(config, &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    let report = ekf
        .update(
            &[
                seen(Pose2::new(0.0, 1.5, 0.0), -1.0, 1.0, 1),
                seen(Pose2::new(3.0, 0.0, 1.6), -0.2, 0.2, 2),
            ],
            &KnownCorrespondences,
        )
        .expect("update");
    assert_eq!(report.added.len(), 1);
    assert_eq!(report.ignored, vec![1]);
    assert_eq!(ekf.num_features(), 1);
}

#[test]
fn model_noise_is_added_to_every_observed_segment() {
    let noise = [0.02, 0.5f64.to_radians()];
    let config = EkfConfig { segment_model_noise: noise, ..EkfConfig::paper() };
    let mut with = GlobalEkf::new(config, &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    let mut by_hand = GlobalEkf::new(EkfConfig::paper(), &start([1e-4, 1e-4, 1e-5])).expect("ekf");
    let inflate = |mut o: Observation| {
        o.cov[(0, 0)] += noise[0] * noise[0];
        o.cov[(1, 1)] += noise[1] * noise[1];
        o
    };
    let q = Matrix3::identity() * 1e-4;
    for k in 0..3u32 {
        let t = f64::from(k);
        let obs = [seen(Pose2::new(0.0, 1.5 - 0.01 * t, 0.01 * t), -1.0, 1.0, 1)];
        with.update(&obs, &KnownCorrespondences).expect("update");
        by_hand.update(&[inflate(obs[0])], &KnownCorrespondences).expect("update");
        with.predict(&Pose2::new(0.3, 0.0, 0.0), &q).expect("predict");
        by_hand.predict(&Pose2::new(0.3, 0.0, 0.0), &q).expect("predict");
    }
    assert_eq!(with.robot(), by_hand.robot());
    assert_eq!(with.features(), by_hand.features());
    let bad = EkfConfig { segment_model_noise: [-0.1, 0.0], ..EkfConfig::paper() };
    assert!(GlobalEkf::new(bad, &start([1e-4, 1e-4, 1e-5])).is_err());
}

/// One-sided segments ([`EkfConfig::one_sided_segments`]): the far face of a wall 0.3 m thick,
/// seen through a door from a robot whose position is uncertain by 0.3 m, fits the near
/// face's line statistically and pairs with it when segments pair modulo π; with one-sided
/// segments it faces the other way (the sensor on its left, as the extraction orients every
/// segment) and becomes a feature of its own.
#[test]
fn with_one_sided_segments_the_other_face_of_a_wall_is_a_feature_of_its_own() {
    let jcbb = Jcbb::new(JcbbConfig::paper()).expect("jcbb");
    for one_sided in [false, true] {
        let config = EkfConfig { one_sided_segments: one_sided, ..no_recentring() };
        let mut ekf = GlobalEkf::new(config, &start([1e-4, 1e-4, 1e-5])).expect("ekf");
        // The south face y = 1 seen from the origin, directed +x: the sensor on its left.
        ekf.update(&[seen(Pose2::new(0.0, 1.0, 0.0), -2.0, 2.0, 1)], &jcbb).expect("adds");
        assert_eq!(ekf.features().len(), 1);
        // 2 m north (σ 0.3 m across the wall), the north face y = 1.3: in the robot frame the
        // line y = −0.7, directed −x with the sensor on its left.
        let q = Matrix3::from_diagonal(&[0.09, 0.09, 1e-6].into());
        ekf.predict(&Pose2::new(0.0, 2.0, 0.0), &q).expect("predict");
        let back = seen(Pose2::new(0.0, -0.7, std::f64::consts::PI), -2.0, 2.0, 2);
        let report = ekf.update(&[back], &jcbb).expect("update");
        if one_sided {
            assert!(report.paired.is_empty(), "paired with the other face: {report:?}");
            assert_eq!(report.added.len(), 1);
            assert_eq!(ekf.features().len(), 2);
        } else {
            assert_eq!(report.paired.len(), 1, "{report:?}");
            assert_eq!(ekf.features().len(), 1);
        }
    }
}
