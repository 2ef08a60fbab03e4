//! Benchmarks of segment extraction: the whole pipeline (validity, breakpoints, split, merge,
//! fits with covariances) on simulated scans of the `office` world, one scan per iteration,
//! cycling through 200 scans taken along the world's route; and, when `SEGSLAM_DATA` is set,
//! on the first 500 scans of three real logs (`extraction/real/<dataset>`).

use std::hint::black_box;

use criterion::{BenchmarkId, Throughput, criterion_main};
use segslam_extraction::{ExtractionConfig, Extractor};
use segslam_geometry::LaserScan;
use segslam_sim::{
    LaserConfig, LogConfig, TrajectoryConfig, follow_route, simulate_log_along, worlds,
};

/// 200 scans of the office world with `laser`, spread along the route.
fn office_scans(laser: LaserConfig) -> Vec<LaserScan> {
    let world = worlds::builtin("office").expect("built-in world");
    let trajectory = follow_route(&world.route(), &TrajectoryConfig::indoor(), 0.0).expect("route");
    let mut config = LogConfig::standard(7);
    config.laser = laser;
    config.scan_every = (trajectory.len() / 200).max(1);
    let log = simulate_log_along(&world, &trajectory, &config).expect("log");
    log.scans.into_iter().take(200).map(|s| s.scan).collect()
}

fn benches() {
    let mut c = segslam_benches::criterion();
    let mut group = c.benchmark_group("extraction/split_merge");
    group.throughput(Throughput::Elements(1));
    for laser in [LaserConfig::beams_180(), LaserConfig::beams_361(), LaserConfig::beams_720()] {
        let scans = office_scans(laser);
        let extractor =
            Extractor::new(ExtractionConfig::for_beam_count(laser.num_beams)).expect("preset");
        let segments: usize = scans.iter().map(|s| extractor.extract(s).segments.len()).sum();
        eprintln!(
            "{} beams: {} scans, {:.1} segments per scan",
            laser.num_beams,
            scans.len(),
            segments as f64 / scans.len() as f64
        );
        group.bench_with_input(BenchmarkId::from_parameter(laser.num_beams), &scans, |b, scans| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % scans.len();
                black_box(extractor.extract(black_box(&scans[i])))
            })
        });
    }
    group.finish();

    // Real logs (when `SEGSLAM_DATA` is set): the first 500 scans of each, cycled.
    if let Some(root) = segslam_io::datasets::data_root() {
        let mut group = c.benchmark_group("extraction/real");
        group.throughput(Throughput::Elements(1));
        for name in ["intel", "mit-csail", "fr079"] {
            let dataset = segslam_io::datasets::Dataset::open(&root, name).expect("dataset reads");
            let scans: Vec<LaserScan> =
                dataset.log.scans().take(500).map(|r| r.scan.clone()).collect();
            let extractor =
                Extractor::new(ExtractionConfig::for_beam_count(scans[0].len())).expect("preset");
            group.bench_with_input(BenchmarkId::from_parameter(name), &scans, |b, scans| {
                let mut i = 0;
                b.iter(|| {
                    i = (i + 1) % scans.len();
                    black_box(extractor.extract(black_box(&scans[i])))
                })
            });
        }
        group.finish();
    } else {
        eprintln!("extraction/real skipped: SEGSLAM_DATA is unset");
    }
    c.final_summary();
}

criterion_main!(benches);
