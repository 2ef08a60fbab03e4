//! The hot loop does not allocate in proportion to the state: the bytes allocated by one
//! step (prediction and batched update of 14 range-bearing observations, known ids) are the
//! same on a map of 100 landmarks and on a map of 600, and an update allocates no buffer the
//! size of the state (the workspace is reused); growing the map reallocates the covariance
//! only when its capacity runs out. Counted per thread by a global allocator that wraps the
//! system's.

#![allow(unsafe_code, reason = "a counting global allocator wraps the system allocator")]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, RangeBearing};
use segslam_geometry::nalgebra::Matrix3;
use segslam_geometry::{Gaussian, Observation, Pose2};

struct Counting;

thread_local! {
    /// Bytes and calls allocated by this thread (the tests' work runs on their own thread:
    /// faer with `Par::Seq`).
    static COUNT: Cell<(usize, usize)> = const { Cell::new((0, 0)) };
}

/// This thread's `(bytes, calls)` so far.
fn count() -> (usize, usize) {
    COUNT.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // A thread being torn down has no counter left: not counted.
        let _ = COUNT.try_with(|c| {
            let (b, n) = c.get();
            c.set((b + layout.size(), n + 1));
        });
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn reading(sensor: &RangeBearing, i: usize, n: usize) -> Observation {
    let a = i as f64 * std::f64::consts::TAU / n as f64 * 7.0;
    sensor
        .observation(2.0 + (i % 5) as f64, segslam_geometry::wrap_angle(a), Some(i as u64))
        .expect("valid")
}

/// Bytes and calls allocated by the 10th to 20th steps on a map of `landmarks`.
fn per_step(landmarks: usize) -> (usize, usize, usize) {
    let sensor = RangeBearing::new(0.05, 0.01).expect("sensor");
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut ekf = GlobalEkf::new(EkfConfig::range_bearing_known(), &start).expect("ekf");
    let q = Matrix3::from_diagonal(&[1e-4, 1e-4, 1e-5].into());
    let all: Vec<Observation> = (0..landmarks).map(|i| reading(&sensor, i, landmarks)).collect();
    for chunk in all.chunks(50) {
        ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
        ekf.update(chunk, &KnownCorrespondences).expect("map");
    }
    let step: Vec<Observation> =
        (0..14).map(|k| reading(&sensor, k * landmarks / 14, landmarks)).collect();
    let u = Pose2::new(0.01, 0.0, 0.001);
    let mut run = |steps: usize| {
        for _ in 0..steps {
            ekf.predict(&u, &q).expect("predict");
            let r = ekf.update(&step, &KnownCorrespondences).expect("update");
            assert_eq!(r.paired.len(), 14);
        }
    };
    run(10);
    let (b0, c0) = count();
    run(10);
    let (b1, c1) = count();
    ((b1 - b0) / 10, (c1 - c0) / 10, ekf.state_dim())
}

#[test]
fn a_step_allocates_nothing_the_size_of_the_state() {
    let (small_bytes, small_calls, small_dim) = per_step(100);
    let (large_bytes, large_calls, large_dim) = per_step(600);
    println!(
        "per step: {small_bytes} bytes in {small_calls} allocations at state {small_dim}, \
         {large_bytes} bytes in {large_calls} at state {large_dim}"
    );
    assert_eq!(small_bytes, large_bytes, "allocation grows with the state");
    assert_eq!(small_calls, large_calls);
    // Far below one column of the covariance at the larger size (8 bytes per entry).
    assert!(large_bytes < 8 * large_dim, "{large_bytes} bytes per step");
}

#[test]
fn growing_the_map_copies_the_covariance_only_a_few_times() {
    // 600 landmarks added one per step: with the capacity doubled when it runs out, the
    // bytes allocated stay within a small multiple of the final matrix; a reallocation per
    // new landmark would allocate about 600³ · 32 / 3 ≈ 2.3 GB.
    let sensor = RangeBearing::new(0.05, 0.01).expect("sensor");
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut ekf = GlobalEkf::new(EkfConfig::range_bearing_known(), &start).expect("ekf");
    let q = Matrix3::from_diagonal(&[1e-4, 1e-4, 1e-5].into());
    let (b0, _) = count();
    for i in 0..600 {
        ekf.predict(&Pose2::IDENTITY, &q).expect("predict");
        ekf.update(&[reading(&sensor, i, 600)], &KnownCorrespondences).expect("add");
    }
    let bytes = count().0 - b0;
    let dim = ekf.state_dim();
    // The capacity is at most twice the dimension: 8 (2 dim)² bytes for the last matrix.
    let bound = 3 * 8 * (2 * dim) * (2 * dim);
    println!("{bytes} bytes allocated growing to state {dim} (bound {bound})");
    assert!(bytes < bound, "{bytes} bytes allocated growing to state {dim}");
}
