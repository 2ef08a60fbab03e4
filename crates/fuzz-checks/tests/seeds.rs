//! Every committed fuzz input (the seed corpora `fuzz/seeds/<target>/` and the inputs of
//! fixed bugs, `fuzz/regressions/<target>/`) through its target's check, on stable Rust: a
//! regression fails `cargo test --workspace` without nightly or cargo-fuzz.

#![allow(clippy::unwrap_used, reason = "test: a failing unwrap is a failing test")]

use std::path::{Path, PathBuf};

use segslam_fuzz_checks::{Outcome, TARGETS};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut out: Vec<PathBuf> =
        entries.map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect();
    out.sort();
    out
}

#[test]
fn every_seed_and_regression_input_passes_its_check() {
    let mut accepted_per_target = Vec::new();
    for (name, check) in TARGETS {
        let seeds = files(&fuzz_dir().join("seeds").join(name));
        assert!(!seeds.is_empty(), "no seeds for target {name}");
        let regressions = files(&fuzz_dir().join("regressions").join(name));
        let mut accepted = 0;
        for path in seeds.iter().chain(&regressions) {
            let bytes = std::fs::read(path).unwrap();
            // A failing property panics inside the check, naming what changed.
            if check(&bytes) == Outcome::Accepted {
                accepted += 1;
            }
        }
        accepted_per_target.push((*name, accepted, seeds.len() + regressions.len()));
    }
    // Each corpus holds inputs that read, or the round trips above would check nothing.
    for (name, accepted, total) in &accepted_per_target {
        assert!(*accepted > 0, "target {name}: none of its {total} inputs is accepted");
    }
}

#[test]
fn every_target_has_a_fuzz_binary() {
    let manifest = std::fs::read_to_string(fuzz_dir().join("Cargo.toml")).unwrap();
    for (name, _) in TARGETS {
        assert!(manifest.contains(&format!("name = \"{name}\"")), "fuzz/Cargo.toml lacks {name}");
        let source = fuzz_dir().join("fuzz_targets").join(format!("{name}.rs"));
        let text = std::fs::read_to_string(&source).unwrap();
        assert!(text.contains(&format!("segslam_fuzz_checks::{name}(")), "{}", source.display());
    }
}

/// The scans the extractor target makes cover the cases the issue lists.
#[test]
fn the_extractor_inputs_cover_the_listed_scans() {
    use segslam_fuzz_checks::scan_from_bytes;
    let beams = |count: u8| scan_from_bytes(&[count, 0, 0, 0, 0, 4, 0, 5, 0]).len();
    assert_eq!((beams(0), beams(1), beams(2), beams(3)), (0, 1, 100_000, 361));
    let scan = scan_from_bytes(&[4, 0, 0, 0, 0, 4, 0, 5, 0, 6, 0, 7, 9, 8, 9, 0, 0]);
    let r = &scan.ranges;
    assert!(r[0].is_nan() && r[1] == f64::INFINITY && r[2] == f64::NEG_INFINITY);
    assert!(r[3] < 0.0 && r[4] > 1e300 && r[5].is_finite() && r[5] > 0.0);
}

/// The seeds segslam writes itself (MCAP runs, a map, the configuration presets, a TUM
/// trajectory, extractor scans): the committed files are what this test generates;
/// `UPDATE_EXPECT=1 cargo test -p segslam-fuzz-checks --test seeds` rewrites them.
#[test]
fn the_generated_seeds_are_up_to_date() {
    let update = std::env::var_os("UPDATE_EXPECT").is_some();
    let mut stale = Vec::new();
    for (path, bytes) in generated_seeds() {
        let path = fuzz_dir().join("seeds").join(path);
        if update {
            std::fs::write(&path, &bytes).unwrap();
        } else if std::fs::read(&path).ok().as_deref() != Some(bytes.as_slice()) {
            stale.push(path.display().to_string());
        }
    }
    assert!(
        stale.is_empty(),
        "stale seeds (regenerate with UPDATE_EXPECT=1 cargo test -p segslam-fuzz-checks \
         --test seeds): {stale:?}"
    );
}

fn generated_seeds() -> Vec<(String, Vec<u8>)> {
    use nalgebra::{Matrix2, Matrix3};
    use segslam_eval::StampedPose;
    use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2, Segment};
    use segslam_io::map::{MapSegment, MapSnapshot};
    use segslam_io::mcap::{McapCompression, RecorderConfig, RunRecorder};
    use segslam_pipeline::RunConfig;

    let mut out = Vec::new();
    let segments = (0..3u32)
        .map(|i| {
            let frame = Pose2::new(f64::from(i), 2.0 - f64::from(i), 0.5 * f64::from(i));
            let segment = Segment::new(frame, -0.5, 0.75 + f64::from(i)).unwrap();
            let cov = Matrix2::new(1e-4, 1e-6, 1e-6, 2e-5 * f64::from(i + 1));
            MapSegment::new(u64::from(i) * 7, segment, cov).unwrap()
        })
        .collect();
    let map = MapSnapshot { timestamp: 2.5, segments };
    out.push(("map_json/small.json".into(), map.to_json().unwrap().into_bytes()));
    let empty = MapSnapshot { timestamp: 0.0, segments: vec![] };
    out.push(("map_json/empty.json".into(), empty.to_json().unwrap().into_bytes()));

    for (name, compression) in [
        ("none", McapCompression::None),
        ("zstd", McapCompression::Zstd),
        ("lz4", McapCompression::Lz4),
    ] {
        let config = RecorderConfig { compression, ..RecorderConfig::default() };
        let mut rec = RunRecorder::new(std::io::Cursor::new(Vec::new()), "seed", config).unwrap();
        for k in 0..2u32 {
            let t = 1.0 + f64::from(k) * 0.2;
            let ranges = (0..6).map(|i| 1.0 + 0.1 * f64::from(i + k)).collect();
            let sensor = Pose2::new(0.2, 0.0, 0.0);
            let mut scan = LaserScan::uniform(t, -1.5, 0.5, ranges, 0.05, 30.0, sensor).unwrap();
            scan.ranges[3] = f64::NAN;
            rec.scan(&scan).unwrap();
            let reading = OdometryReading::Increment(Pose2::new(0.1, 0.0, 0.01));
            rec.odometry(&Odometry { timestamp: t, reading }).unwrap();
            let cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.02, 0.001));
            let cov = (k == 0).then_some(&cov);
            rec.estimate(t, &Pose2::new(0.1 * f64::from(k), 0.0, 0.0), cov).unwrap();
            rec.reference(t, &Pose2::new(0.1 * f64::from(k), 0.01, 0.0)).unwrap();
        }
        if compression == McapCompression::None {
            let one = MapSnapshot { timestamp: 1.2, segments: map.segments[..1].to_vec() };
            rec.map(&one).unwrap();
        }
        out.push((format!("mcap/run-{name}.mcap"), rec.finish().unwrap().into_inner()));
    }

    for (name, config) in [("simulator", RunConfig::simulator()), ("real", RunConfig::real())] {
        out.push((format!("config_toml/{name}.toml"), config.to_toml().unwrap().into_bytes()));
    }

    let poses: Vec<StampedPose> = (0..8)
        .map(|i| {
            let i = f64::from(i);
            StampedPose::new(1000.0 + 0.2 * i, Pose2::new(i.sin(), 0.1 * i, -3.0 + 0.8 * i))
        })
        .collect();
    let mut tum = Vec::new();
    segslam_io::tum::write_tum_to(&mut tum, &poses).unwrap();
    out.push(("tum/written.tum".into(), tum));

    // Extractor scans (see `scan_from_bytes`): a count byte, a layout byte, a limits byte,
    // the room's two half-sizes, then two bytes per beam (kind, value).
    let walls =
        |n: usize, kind: u8| (0..n).flat_map(|i| [kind, (i % 256) as u8]).collect::<Vec<_>>();
    let scan = |head: [u8; 5], beams: Vec<u8>| [head.to_vec(), beams].concat();
    out.push(("extractor/361-room.bin".into(), scan([3, 0, 0, 40, 60], walls(361, 0))));
    out.push(("extractor/noisy-room.bin".into(), scan([4, 0, 0, 30, 50], walls(200, 3))));
    out.push(("extractor/full-circle.bin".into(), scan([4, 1, 1, 40, 40], walls(360, 0))));
    out.push(("extractor/reversed.bin".into(), scan([4, 2, 0, 50, 20], walls(181, 1))));
    let specials: Vec<u8> = (0..180u8).flat_map(|i| [i % 10, i.wrapping_mul(37)]).collect();
    out.push(("extractor/special-ranges.bin".into(), scan([4, 0, 0, 40, 60], specials.clone())));
    out.push(("extractor/shuffled-angles.bin".into(), scan([4, 4, 2, 40, 60], specials)));
    out.push(("extractor/100000-beams.bin".into(), scan([2, 0, 0, 40, 60], walls(50, 0))));
    out.push(("extractor/one-beam.bin".into(), scan([1, 0, 0, 40, 60], walls(1, 0))));
    out.push(("extractor/no-beams.bin".into(), vec![0]));
    out.push(("extractor/bad-limits.bin".into(), scan([3, 0, 5, 40, 60], walls(20, 0))));
    out.push(("extractor/same-angle.bin".into(), scan([4, 3, 0, 40, 60], walls(50, 3))));
    out
}
