//! Benchmarks of the geometry crate's hot operations: composition and the pairing-constraint
//! linearisation that every EKF update and every association test calls.

use std::hint::black_box;

use criterion::criterion_main;
use segslam_geometry::{FeatureKind, Pose2, pairing_constraint};

fn benches() {
    let mut c = segslam_benches::criterion();
    let a = Pose2::new(1.0, 2.0, 0.3);
    let b = Pose2::new(-0.5, 0.7, 2.9);
    c.bench_function("geometry/compose", |bench| {
        bench.iter(|| black_box(&a).compose(black_box(&b)))
    });
    let e = Pose2::new(2.0, 0.5, 1.4);
    let f = a.compose(&e).compose(&Pose2::new(0.3, 0.01, 0.02));
    c.bench_function("geometry/pairing/segment", |bench| {
        bench.iter(|| {
            pairing_constraint(
                black_box(&a),
                black_box(&e),
                FeatureKind::Segment,
                black_box(&f),
                FeatureKind::Segment,
            )
        })
    });
    c.final_summary();
}

criterion_main!(benches);
