//! The fast EKF core against the physical limit: `ekf/update/<state_dim>` is one batched
//! update of a realistic step (14 range-bearing observations of mapped landmarks, known
//! ids: association, linearisation and the correction, through [`Estimator::update`]);
//! `ekf-fej/update/<state_dim>` and `ekf-oc/update/<state_dim>` are the same update with
//! first-estimates and observability-constrained Jacobians.
//! `ekf/memory_floor/<state_dim>` is one plain pass over the same covariance triangle
//! (every element of the lower triangle read and written once, column by column), the
//! memory traffic no update of a dense covariance can avoid. `ekf/predict/<state_dim>` is
//! the prediction (`O(N)`). `ekf/join/<state_dim>` is one map joining
//! ([`SpMapFilter::join`], `local-maps`' step at a full local map): a local map of 40
//! point landmarks, 20 of them already in the global map (paired by id and fused), composed
//! into a global map of that state dimension (`O(N²)`), associated and fused.
//! `tree/update/<frames>` is one update of the tree of transformations (`tree`) with that many
//! frames (two landmarks in each): 4 observations, of the landmarks of the first frame (a
//! chain through every link) and of the last; `tree/robot/<frames>` a prediction and then its
//! world robot, the composition of every link with its covariance (`O(m²)`, every step's
//! output).
//!
//! ```text
//! cargo bench -p segslam-benches --bench ekf -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, criterion_main};
use nalgebra::Matrix3;
use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    BasePolicy, EkfConfig, Estimator, GlobalEkf, Linearization, RangeBearing, SpMapFilter, Tree,
    TreeConfig,
};
use segslam_geometry::{Gaussian, Observation, Pose2};

/// Observations per step (the issue's whole run has about 14).
const PER_STEP: usize = 14;

/// A range-bearing observation of landmark `i` of `n`, on rings 2 to 6 m around the robot.
fn reading(sensor: &RangeBearing, i: usize, n: usize) -> Observation {
    let a = i as f64 * std::f64::consts::TAU / n as f64 * 7.0;
    let r = 2.0 + (i % 5) as f64;
    sensor.observation(r, segslam_geometry::wrap_angle(a), Some(i as u64)).expect("valid")
}

/// A filter whose state has dimension `3 + 2 * landmarks`, mapped in batches of 50 with
/// motion in between (a correlated covariance, as in a run).
fn mapped(landmarks: usize, sensor: &RangeBearing) -> GlobalEkf {
    mapped_with(landmarks, sensor, Linearization::Standard)
}

/// [`mapped`] with the Jacobians of `linearization` (the standard EKF, FEJ or OC-EKF).
fn mapped_with(landmarks: usize, sensor: &RangeBearing, linearization: Linearization) -> GlobalEkf {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let config = EkfConfig::range_bearing_known().with_linearization(linearization);
    let mut ekf = GlobalEkf::new(config, &start).expect("ekf");
    let q = Matrix3::from_diagonal(&[1e-4, 2.5e-5, 1e-5].into());
    let all: Vec<Observation> = (0..landmarks).map(|i| reading(sensor, i, landmarks)).collect();
    for chunk in all.chunks(50) {
        ekf.predict(&Pose2::new(0.0, 0.0, 0.0), &q).expect("predict");
        ekf.update(chunk, &KnownCorrespondences).expect("map");
    }
    ekf
}

/// A local map started at the global robot: 20 landmarks of the global map (every
/// `landmarks / 20`-th) and 20 new ones (ids from `landmarks`), seen from its base.
fn local_map(landmarks: usize, sensor: &RangeBearing, global: &SpMapFilter) -> SpMapFilter {
    let origin = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut local = SpMapFilter::new(&origin, &EkfConfig::range_bearing_known(), BasePolicy::World)
        .expect("local");
    local.set_next_id(global.next_id());
    let old = (0..20).map(|k| reading(sensor, k * landmarks / 20, landmarks));
    let new = (0..20).map(|k| {
        let mut o = reading(sensor, k, 20);
        o.id = Some((landmarks + k) as u64);
        o
    });
    let seen: Vec<Observation> = old.chain(new).collect();
    local.update(&seen, &KnownCorrespondences).expect("local map");
    local
}

/// A tree with `frames` frames: at each of `frames` steps the robot moves 0.5 m and maps two
/// new landmarks (a new frame each time, Fig. 12).
fn tree_with(frames: usize, sensor: &RangeBearing) -> Tree {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut tree = Tree::new(
        TreeConfig { ekf: EkfConfig::range_bearing_known(), ..TreeConfig::paper() },
        &start,
    )
    .expect("tree");
    let q = Matrix3::from_diagonal(&[1e-4, 2.5e-5, 1e-5].into());
    for k in 0..frames {
        if k > 0 {
            tree.predict(&Pose2::new(0.5, 0.0, 0.0), &q).expect("predict");
        }
        let seen: Vec<Observation> =
            (0..2).map(|i| reading(sensor, 2 * k + i, 2 * frames)).collect();
        tree.update(&seen, &KnownCorrespondences).expect("map");
    }
    assert_eq!(tree.num_frames(), frames);
    tree
}

fn tree_benches(c: &mut criterion::Criterion, sensor: &RangeBearing) {
    for frames in [25usize, 100, 400] {
        let mut tree = tree_with(frames, sensor);
        let n = 2 * frames;
        // The first frame's landmarks (chains through every link) and the last frame's, seen
        // where the tree has them.
        let robot = tree.robot().mean;
        let features = tree.features();
        let step: Vec<Observation> = [0u64, 1, n as u64 - 2, n as u64 - 1]
            .iter()
            .map(|&id| {
                let f = features.iter().find(|f| f.label == Some(id)).expect("mapped");
                let z = robot.inverse_transform_point(&f.world_from_feature.translation());
                sensor.observation(z.norm(), z.y.atan2(z.x), Some(id)).expect("valid")
            })
            .collect();
        let mut group = c.benchmark_group("tree/update");
        group.bench_with_input(BenchmarkId::from_parameter(frames), &frames, |b, _| {
            b.iter(|| {
                let r = tree.update(black_box(&step), &KnownCorrespondences).expect("update");
                assert!(r.added.is_empty());
            });
        });
        group.finish();
        let mut group = c.benchmark_group("tree/robot");
        let (u, q) = (Pose2::new(1e-3, 0.0, 0.0), Matrix3::identity() * 1e-9);
        group.bench_with_input(BenchmarkId::from_parameter(frames), &frames, |b, _| {
            b.iter(|| {
                // A prediction first: the compositions are cached until the state changes.
                tree.predict(&u, &q).expect("predict");
                black_box(tree.robot())
            });
        });
        group.finish();
    }
}

fn benches() {
    let mut c = segslam_benches::criterion();
    let sensor = RangeBearing::new(0.05, 0.5f64.to_radians()).expect("sensor");
    tree_benches(&mut c, &sensor);
    for n in [300usize, 1000, 2000] {
        let landmarks = (n - 3) / 2;
        let mut ekf = mapped(landmarks, &sensor);
        let dim = ekf.state_dim();
        let step: Vec<Observation> =
            (0..PER_STEP).map(|k| reading(&sensor, k * landmarks / PER_STEP, landmarks)).collect();
        let mut group = c.benchmark_group("ekf/update");
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| ekf.update(black_box(&step), &KnownCorrespondences).expect("update"));
        });
        group.finish();
        // The same update with first-estimates and observability-constrained Jacobians
        // (anchors looked up, Jacobians at the anchors or projected: the EKF's cost).
        for (name, lin) in [
            ("ekf-fej/update", Linearization::FirstEstimates),
            ("ekf-oc/update", Linearization::ObservabilityConstrained),
        ] {
            let mut fixed = mapped_with(landmarks, &sensor, lin);
            let mut group = c.benchmark_group(name);
            group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter(|| fixed.update(black_box(&step), &KnownCorrespondences).expect("update"));
            });
            group.finish();
        }
        let mut group = c.benchmark_group("ekf/predict");
        let q = Matrix3::from_diagonal(&[1e-6, 1e-6, 1e-7].into());
        let u = Pose2::new(0.1, 0.0, 0.0);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| ekf.predict(black_box(&u), &q).expect("predict"));
        });
        group.finish();
        // The same triangle, column-major `dim x dim`.
        let mut p = vec![1.0f64; dim * dim];
        let mut group = c.benchmark_group("ekf/memory_floor");
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                for j in 0..dim {
                    for v in &mut p[j * dim + j..(j + 1) * dim] {
                        *v = *v * 0.999_999_9 + 1e-12;
                    }
                }
                black_box(&mut p);
            });
        });
        group.finish();
        let global = ekf.filter().clone();
        let local = local_map(landmarks, &sensor, &global);
        let mut group = c.benchmark_group("ekf/join");
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || global.clone(),
                |mut g| {
                    let r = g.join(black_box(&local), &KnownCorrespondences, 1e-9).expect("join");
                    assert_eq!(r.fused.len(), 20);
                    g
                },
                BatchSize::LargeInput,
            );
        });
        group.finish();
        assert_eq!(dim, 3 + 2 * landmarks, "state dimension {dim} for {n}");
    }
    c.final_summary();
}

criterion_main!(benches);
