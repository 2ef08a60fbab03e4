//! Association of wall segments through the synthetic SPMap EKF model: the parallel walls
//! where nearest neighbour pairs wrongly and JCBB right, spurious observations, angles at the
//! ±π seam, simulated indoor scans, determinism.

use std::f64::consts::PI;

use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2, Vector3};
use segslam_association::synthetic::{
    LinearFeature, LinearGaussianModel, LinearObservation, SegmentEkfModel, SegmentScenarioConfig,
    segment_scenario,
};
use segslam_association::{
    Associator, CompatibilityModel, Gate, GatingConfig, Jcbb, JcbbConfig, NearestNeighbour,
    NnConfig,
};
use segslam_geometry::{Observation, Pose2, Segment, chi2_quantile};

fn seg(a: (f64, f64), b: (f64, f64)) -> Segment {
    Segment::from_endpoints(Vector2::new(a.0, a.1), Vector2::new(b.0, b.1)).expect("segment")
}

/// A precisely mapped wall: 1 cm offset, 3 mrad angle.
fn mapped(s: Segment) -> (Segment, Matrix2<f64>) {
    (s, Matrix2::new(1e-4, 0.0, 0.0, 1e-5))
}

/// A laser segment: the world segment `s` seen from the true robot pose, recentred, with a
/// 2 cm / 0.01 rad covariance (noise-free mean, so that the test is exact).
fn observe(truth: &Pose2, s: Segment, id: Option<u64>) -> Observation {
    let (local, _) = s.in_frame(&truth.inverse()).recentered();
    let r = Matrix2::new(0.02f64.powi(2), 0.0, 0.0, 0.01f64.powi(2));
    let mut o = Observation::segment(&local, &r).expect("valid");
    o.id = id;
    o
}

fn jcbb() -> Jcbb {
    Jcbb::new(JcbbConfig::paper()).expect("valid")
}

fn nn(config: NnConfig) -> NearestNeighbour {
    NearestNeighbour::new(config).expect("valid")
}

/// A corridor: the right wall y = 0 (feature 0) and the left wall y = 1 (feature 1), two
/// parallel walls 1 m apart. The robot is truly on the centre line facing along it; its
/// estimate is 0.55 m to the right and 0.1 rad clockwise of the truth, with a large heading
/// uncertainty (0.2 rad, 11°) and a lateral uncertainty of 0.6 m, uncorrelated (as after
/// turning into the corridor).
fn corridor(extra: &[(Segment, Option<u64>)]) -> (SegmentEkfModel, Pose2) {
    let truth = Pose2::new(0.0, 0.5, 0.0);
    let estimate = Pose2::new(0.0, 0.5 - 0.55, -0.1);
    let robot_cov =
        Matrix3::from_diagonal(&Vector3::new(0.2f64.powi(2), 0.6f64.powi(2), 0.2f64.powi(2)));
    let map = vec![mapped(seg((-8.0, 0.0), (15.0, 0.0))), mapped(seg((-8.0, 1.0), (15.0, 1.0)))];
    let mut obs = vec![
        observe(&truth, seg((1.0, 1.0), (3.0, 1.0)), Some(1)),
        observe(&truth, seg((1.0, 0.0), (3.0, 0.0)), Some(0)),
    ];
    obs.extend(extra.iter().map(|(s, id)| observe(&truth, *s, *id)));
    let model = SegmentEkfModel::uncorrelated(estimate, &robot_cov, map, obs, 0.5).expect("valid");
    (model, truth)
}

#[test]
fn parallel_walls_nearest_neighbour_pairs_wrongly_jcbb_right() {
    let (model, _) = corridor(&[]);
    let truth = model.truth();
    assert_eq!(truth, vec![Some(1), Some(0)]);
    let gate = Gate::new(GatingConfig::paper()).expect("valid");
    let candidates = gate.candidates(&model).expect("valid");
    // The left-wall observation is individually compatible with both walls, and closer (in
    // Mahalanobis distance) to the wrong one.
    let left: Vec<(usize, f64)> =
        candidates.of(0).iter().map(|c| (c.feature, c.distance)).collect();
    println!("left-wall observation: candidates (feature, D²) {left:?}");
    assert_eq!(left.len(), 2);
    assert_eq!(left[0].0, 0, "the right wall is its nearest neighbour");

    let free = nn(NnConfig::paper()).solve(&model).expect("valid");
    let one = nn(NnConfig::one_to_one()).solve(&model).expect("valid");
    let j = jcbb().solve(&model).expect("valid");
    println!(
        "NN {:?} (jointly compatible: {:?}, D² {:.2}); NN one-to-one {:?}; JCBB {:?} (D² {:.2}, \
         {} nodes); truth {truth:?}",
        free.hypothesis.pairings,
        free.jointly_compatible,
        free.hypothesis.joint_distance,
        one.hypothesis.pairings,
        j.hypothesis.pairings,
        j.hypothesis.joint_distance,
        j.hypothesis.nodes
    );
    assert_eq!(free.hypothesis.pairings, vec![Some(0), Some(0)], "NN puts both on the right wall");
    assert_eq!(free.jointly_compatible, Some(false));
    assert_ne!(one.hypothesis.pairings, truth, "one-to-one NN is wrong too");
    assert_eq!(one.hypothesis.pairings[0], Some(0));
    assert_eq!(j.hypothesis.pairings, truth, "JCBB pairs both walls right");
    assert!(j.hypothesis.joint_distance < chi2_quantile(4.0, 0.95).expect("valid"));
}

#[test]
fn spurious_observations_stay_unpaired() {
    // A person's legs across the corridor (no wall has that angle), a box along the right
    // wall 0.25 m in from it (individually compatible with the right wall under the robot's
    // uncertainty, but not with where the walls put the robot), and clutter far outside.
    let extra = [
        (seg((4.0, 0.35), (4.0, 0.65)), None),
        (seg((5.0, 0.25), (6.0, 0.25)), None),
        (seg((3.0, 6.0), (4.5, 7.0)), None),
    ];
    let (model, _) = corridor(&extra);
    let truth = model.truth();
    let gate = Gate::new(GatingConfig::paper()).expect("valid");
    let candidates = gate.candidates(&model).expect("valid");
    assert!(!candidates.of(3).is_empty(), "the box is individually compatible");
    for one_to_one in [true, false] {
        let config = JcbbConfig { one_to_one, ..JcbbConfig::paper() };
        let j = Jcbb::new(config).expect("valid").solve(&model).expect("valid");
        assert_eq!(j.hypothesis.pairings, truth, "one_to_one = {one_to_one}");
        assert_eq!(j.hypothesis.unpaired().collect::<Vec<_>>(), vec![2, 3, 4]);
    }
    let free = nn(NnConfig::paper()).solve(&model).expect("valid");
    assert!(free.hypothesis.pairings[3].is_some(), "nearest neighbour pairs the box");
}

#[test]
fn angles_near_pi_pair_correctly() {
    // The robot faces -x: its estimate at θ = π - 0.01, truly at -π + 0.01 (0.02 rad across
    // the seam). Walls whose frames sit at θ = π, just below -π + ε, and crossing.
    let truth = Pose2::new(0.0, 0.0, -PI + 0.01);
    let estimate = Pose2::new(0.03, -0.02, PI - 0.01);
    let walls = [
        seg((6.0, 1.5), (-6.0, 1.5)),          // θ = π exactly
        seg((6.0, -1.5), (-6.0, -1.5 - 1e-4)), // θ = -π + 8e-6
        seg((-4.0, -3.0), (-4.0, 3.0)),        // the end wall, θ = π/2
        seg((-3.0, 1.5), (-4.0, 0.5)),         // a diagonal, θ = -3π/4
    ];
    assert!((walls[0].frame().theta - PI).abs() < 1e-15 && walls[1].frame().theta < -PI + 1e-5);
    let robot_cov =
        Matrix3::from_diagonal(&Vector3::new(0.05f64.powi(2), 0.05f64.powi(2), 0.03f64.powi(2)));
    let map: Vec<_> = walls.iter().map(|w| mapped(*w)).collect();
    // Pieces of the walls ahead; the two side walls' observed frames turned by π so that
    // they sit at the seam in the robot frame too.
    let pieces = [(0, 1.0, 4.0), (1, 1.0, 4.0), (2, -1.0, 1.0), (3, -0.5, 0.5)];
    let obs: Vec<Observation> = pieces
        .iter()
        .map(|&(j, a, b)| {
            let piece = Segment::new(walls[j].frame(), a, b).expect("valid");
            let o = observe(&truth, piece, Some(j as u64));
            if j < 2 { o.flipped() } else { o }
        })
        .collect();
    let near_seam = obs.iter().filter(|o| o.robot_from_feature.theta.abs() > PI - 0.05).count();
    assert!(near_seam >= 2, "observed frames at the seam: {near_seam}");
    let model = SegmentEkfModel::uncorrelated(estimate, &robot_cov, map, obs, 0.5).expect("valid");
    let truth_ids = model.truth();
    for (i, t) in truth_ids.iter().enumerate() {
        let j = t.expect("all real");
        let inn = model.innovation(i, j).expect("segments pair");
        assert!(
            inn.h[1].abs() < 0.05,
            "observation {i}: angle innovation {} is not wrapped",
            inn.h[1]
        );
    }
    let j = jcbb().solve(&model).expect("valid");
    assert_eq!(j.hypothesis.pairings, truth_ids);
    let free = nn(NnConfig::paper()).solve(&model).expect("valid");
    assert_eq!(free.hypothesis.pairings, truth_ids);
    assert_eq!(free.jointly_compatible, Some(true));

    // The same at the seam through the generic model: an angular row predicted at π - 0.01
    // and observed at -π + 0.02 is 0.03 apart, not 2π - 0.03.
    let feature = |mean: f64, state: usize| {
        let mut jacobian = DMatrix::zeros(1, 2);
        jacobian[(0, state)] = 1.0;
        LinearFeature {
            dim: 1,
            mean: Vector3::new(mean, 0.0, 0.0),
            jacobian,
            angular: [true, false, false],
        }
    };
    let mut cov = Matrix3::zeros();
    cov[(0, 0)] = 0.01f64.powi(2);
    let observation = |v: f64, t: usize| LinearObservation {
        dim: 1,
        value: Vector3::new(v, 0.0, 0.0),
        cov,
        truth: Some(t),
    };
    let linear = LinearGaussianModel::new(
        DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![0.02f64.powi(2), 1.0])),
        vec![feature(PI - 0.01, 0), feature(0.5, 1)],
        vec![observation(-PI + 0.02, 0), observation(0.49, 1)],
    )
    .expect("valid");
    let inn = linear.innovation(0, 0).expect("same dim");
    assert!((inn.h[0] - 0.03).abs() < 1e-12, "wrapped innovation {}", inn.h[0]);
    assert_eq!(jcbb().associate(&linear).expect("valid").pairings, vec![Some(0), Some(1)]);
}

#[test]
fn simulated_indoor_scans_pair_right_or_with_a_colinear_neighbour() {
    let jcbb = jcbb();
    for (n, m, seeds) in [(10, 50, 10u64), (20, 200, 6)] {
        let config = SegmentScenarioConfig::indoor(n, m);
        let (mut right, mut colinear, mut wrong, mut missed, mut spurious_paired, mut spurious) =
            (0, 0, 0, 0, 0, 0);
        for seed in 0..seeds {
            let s = segment_scenario(seed, &config).expect("valid");
            let out = jcbb.solve(&s.model).expect("valid");
            assert!(!out.budget_exhausted);
            let map = s.model.map();
            for (t, p) in s.truth.iter().zip(&out.hypothesis.pairings) {
                match (*t, *p) {
                    (None, None) => spurious += 1,
                    (None, Some(_)) => {
                        spurious += 1;
                        spurious_paired += 1;
                    }
                    (Some(a), Some(b)) if a == b => right += 1,
                    (Some(a), Some(b)) => {
                        // Same supporting line (the pairing constraint cannot tell them apart;
                        // only the extents can).
                        let rel = map[a].frame().between(&map[b].frame());
                        let parallel =
                            rel.theta.abs() < 1e-6 || (rel.theta.abs() - PI).abs() < 1e-6;
                        if parallel && rel.y.abs() < 1e-6 { colinear += 1 } else { wrong += 1 }
                    }
                    (Some(_), None) => missed += 1,
                }
            }
        }
        let real = right + colinear + wrong + missed;
        println!(
            "{n}x{m}, {seeds} scans: {right}/{real} right, {colinear} with a colinear \
             neighbour, {wrong} wrong, {missed} missed; {spurious_paired}/{spurious} spurious \
             paired"
        );
        assert_eq!(wrong, 0);
        assert!(right * 10 >= real * 9, "at least 90 % right");
        assert!(spurious_paired * 5 <= spurious, "at most 20 % of the spurious paired");
    }
}

#[test]
fn scenarios_and_outcomes_are_deterministic_per_seed() {
    let config = SegmentScenarioConfig::indoor(20, 200);
    let run = |seed| {
        let s = segment_scenario(seed, &config).expect("valid");
        let out = jcbb().solve(&s.model).expect("valid");
        let obs = serde_json::to_string(s.model.observations()).expect("ser");
        (obs, serde_json::to_string(&out).expect("ser"))
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7).0, run(8).0);
}

#[test]
fn fewest_candidates_first_finds_a_good_bound_early() {
    use segslam_association::ObservationOrder;
    use segslam_association::synthetic::{RandomLinearConfig, random_linear_model};
    let nodes = |order| {
        let jcbb = Jcbb::new(JcbbConfig { order, ..JcbbConfig::unbounded() }).expect("valid");
        let linear: u64 = (0..300)
            .map(|seed| {
                let model = random_linear_model(seed, &RandomLinearConfig::small()).expect("ok");
                jcbb.solve(&model).expect("valid").hypothesis.nodes
            })
            .sum();
        let scans: u64 = (0..10)
            .map(|seed| {
                let s =
                    segment_scenario(seed, &SegmentScenarioConfig::indoor(20, 200)).expect("ok");
                jcbb.solve(&s.model).expect("valid").hypothesis.nodes
            })
            .sum();
        (linear, scans)
    };
    let given = nodes(ObservationOrder::Given);
    let fewest = nodes(ObservationOrder::FewestCandidates);
    println!(
        "nodes explored, index order vs fewest candidates first: {} vs {} on 300 random \
         problems, {} vs {} on 10 simulated 20x200 scans",
        given.0, fewest.0, given.1, fewest.1
    );
    assert!(fewest.0 < given.0 && fewest.1 < given.1);
}
