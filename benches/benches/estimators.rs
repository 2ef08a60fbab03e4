//! Benchmarks of the estimators' per-step operations at growing map sizes: the baseline the
//! fast-core issue improves on. `estimators/<estimator>/<operation>/<number of features>`.
//!
//! - `global_ekf/update_one_pairing`, `update_ten_pairings`, `predict`, and
//!   `local_ekf/change_of_base_and_add`: on a map of oriented points;
//! - `robocentric/predict`: one prediction of the single-map robocentric EKF on a map of
//!   oriented points, the change of base of every element to the new robot frame (`O(N²)`),
//!   at sizes whose covariance no longer fits in the caches (1500 points: 161 MB);
//! - `shape_ekf/add_and_constrain`: one new segment added to a map of `n` wall segments
//!   (3 m, at multiples of 90°) and related to them: the nearest-neighbour search over the
//!   `n` walls and three relations, then the perfect update (`O(N²)`); against
//!   `global_ekf/add_segment`, the same update without shape constraints.

use std::f64::consts::{FRAC_PI_2, TAU};
use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, criterion_main};
use nalgebra::{Matrix2, Matrix3};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    EkfConfig, Estimator, GlobalEkf, LocalEkf, Robocentric, ShapeEkf, ShapeEkfConfig,
};
use segslam_geometry::{Gaussian, Observation, Pose2, Segment};

/// Oriented points on a circle around the robot, labelled `0..n`.
fn observations(n: usize) -> Vec<Observation> {
    let r = Matrix3::identity() * 6e-4;
    (0..n)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / n as f64;
            let p = Pose2::new(5.0 * a.cos(), 5.0 * a.sin(), a);
            Observation::oriented_point(&p, &r).expect("valid").with_id(i as u64)
        })
        .collect()
}

/// `n` wall segments of 3 m around the robot, at 0° or 90°, labelled `0..n`.
fn walls(n: usize) -> Vec<Observation> {
    let r = Matrix2::new(1e-4, 0.0, 0.0, 4e-5);
    (0..n)
        .map(|i| {
            let a = i as f64 * TAU / n as f64;
            let radius = 4.0 + (i % 7) as f64;
            let frame = Pose2::new(radius * a.cos(), radius * a.sin(), (i % 2) as f64 * FRAC_PI_2);
            let seg = Segment::new(frame, -1.5, 1.5).expect("segment");
            Observation::segment(&seg, &r).expect("valid").with_id(i as u64)
        })
        .collect()
}

fn mapped<E: Estimator>(mut est: E, obs: &[Observation]) -> E {
    let q = Matrix3::identity() * 2.5e-5;
    est.predict(&Pose2::new(0.1, 0.0, 0.01), &q).expect("predict");
    est.update(obs, &KnownCorrespondences).expect("map");
    est.predict(&Pose2::new(0.1, 0.0, 0.01), &q).expect("predict");
    est
}

fn benches() {
    let mut c = segslam_benches::criterion();
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::identity() * 1e-4).expect("valid");
    let q = Matrix3::identity() * 2.5e-5;
    for n in [500usize, 1500] {
        let obs = observations(n);
        let mut rc = mapped(Robocentric::new(EkfConfig::paper(), &start).expect("ekf"), &obs);
        let mut group = c.benchmark_group("estimators/robocentric");
        group.sample_size(10);
        group.bench_with_input(BenchmarkId::new("predict", n), &n, |b, _| {
            b.iter(|| rc.predict(black_box(&Pose2::new(0.1, 0.0, 0.01)), &q).expect("predict"));
        });
        group.finish();
    }
    for n in [100usize, 300, 500] {
        let obs = observations(n);
        let global = mapped(GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf"), &obs);
        let local = mapped(LocalEkf::new(EkfConfig::paper(), &start).expect("ekf"), &obs);
        let one = [obs[n / 2]];
        let mut group = c.benchmark_group("estimators/global_ekf");
        group.bench_with_input(BenchmarkId::new("update_one_pairing", n), &n, |b, _| {
            b.iter_batched_ref(
                || global.clone(),
                |e| e.update(black_box(&one), &KnownCorrespondences).expect("update"),
                BatchSize::LargeInput,
            )
        });
        group.bench_with_input(BenchmarkId::new("update_ten_pairings", n), &n, |b, _| {
            let ten: Vec<Observation> = obs.iter().step_by(n / 10).copied().collect();
            b.iter_batched_ref(
                || global.clone(),
                |e| e.update(black_box(&ten), &KnownCorrespondences).expect("update"),
                BatchSize::LargeInput,
            )
        });
        group.bench_with_input(BenchmarkId::new("predict", n), &n, |b, _| {
            b.iter_batched_ref(
                || global.clone(),
                |e| e.predict(black_box(&Pose2::new(0.1, 0.0, 0.01)), &q).expect("predict"),
                BatchSize::LargeInput,
            )
        });
        group.finish();
        let mut group = c.benchmark_group("estimators/local_ekf");
        group.bench_with_input(BenchmarkId::new("change_of_base_and_add", n), &n, |b, _| {
            let new = [Observation { id: Some(10_000), ..obs[0] }];
            b.iter_batched_ref(
                || local.clone(),
                |e| e.update(black_box(&new), &KnownCorrespondences).expect("update"),
                BatchSize::LargeInput,
            )
        });
        group.finish();
        // Shape constraints: one new wall, nearly parallel to half the map.
        let map = walls(n);
        let shape = mapped(ShapeEkf::new(ShapeEkfConfig::paper(), &start).expect("ekf"), &map);
        let plain = mapped(GlobalEkf::new(EkfConfig::paper(), &start).expect("ekf"), &map);
        let seg = Segment::new(Pose2::new(2.0, 0.5, 0.003), -0.5, 0.5).expect("segment");
        let new = [Observation::segment(&seg, &Matrix2::new(1e-4, 0.0, 0.0, 4e-5))
            .expect("valid")
            .with_id(1_000_000)];
        let constrained = shape.clone().update(&new, &KnownCorrespondences).expect("update");
        assert_eq!(constrained.constraints.len(), 1, "the new wall is related to one wall");
        let mut group = c.benchmark_group("estimators/shape_ekf");
        group.bench_with_input(BenchmarkId::new("add_and_constrain", n), &n, |b, _| {
            b.iter_batched_ref(
                || shape.clone(),
                |e| e.update(black_box(&new), &KnownCorrespondences).expect("update"),
                BatchSize::LargeInput,
            )
        });
        group.finish();
        let mut group = c.benchmark_group("estimators/global_ekf");
        group.bench_with_input(BenchmarkId::new("add_segment", n), &n, |b, _| {
            b.iter_batched_ref(
                || plain.clone(),
                |e| e.update(black_box(&new), &KnownCorrespondences).expect("update"),
                BatchSize::LargeInput,
            )
        });
        group.finish();
    }
    c.final_summary();
}

criterion_main!(benches);
