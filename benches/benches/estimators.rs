//! Benchmarks of the estimators' per-step operations at growing map sizes: the baseline the
//! fast-core issue improves on. `estimators/<estimator>/<operation>/<number of features>`.

use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, criterion_main};
use nalgebra::Matrix3;
use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, LocalEkf};
use segslam_geometry::{Gaussian, Observation, Pose2};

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
    }
    c.final_summary();
}

criterion_main!(benches);
