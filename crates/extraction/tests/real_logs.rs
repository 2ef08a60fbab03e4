//! Extraction over every real log in `$SEGSLAM_DATA` (read with segslam-io): no panic, every
//! beam accounted for, every segment well formed, and a plausible number of segments per scan.
//! Prints segments per scan for the crate README. Skips, saying why, when `SEGSLAM_DATA` is
//! unset; fails when it is set but a dataset is missing or broken.
//!
//! `SEGSLAM_DATA=/path/to/datasets cargo test -p segslam-extraction --test real_logs -- --nocapture`

use segslam_extraction::{ExtractionConfig, Extractor};
use segslam_io::datasets::{DATASETS, Dataset, data_root};

#[test]
fn extraction_over_every_real_log() {
    let Some(root) = data_root() else {
        println!("skipped: SEGSLAM_DATA is unset (set it to the folder holding the datasets)");
        return;
    };
    println!(
        "| dataset | scans | segments / scan (mean) | p10-p90 | max | scans with none | valid beams in segments |"
    );
    println!("|---|---|---|---|---|---|---|");
    for spec in DATASETS {
        let dataset = Dataset::open(&root, spec.name).unwrap_or_else(|e| {
            panic!("SEGSLAM_DATA is set but {} cannot be read: {e}", spec.name)
        });
        let mut counts = Vec::new();
        let (mut valid_beams, mut in_segments) = (0usize, 0usize);
        for record in dataset.log.scans() {
            let scan = &record.scan;
            let config = ExtractionConfig::for_beam_count(scan.len());
            let extractor = Extractor::new(config).expect("preset is valid");
            let extraction = extractor.extract(scan);
            let d = &extraction.diagnostics;
            assert_eq!(d.labels.len(), scan.len(), "{}: a label per beam", spec.name);
            assert_eq!(d.num_beams, scan.len());
            for s in &extraction.segments {
                let det = s.cov.determinant();
                assert!(
                    s.cov[(0, 0)] > 0.0 && s.cov[(1, 1)] > 0.0 && det > 0.0 && det.is_finite(),
                    "{} line {}: covariance {} not positive definite",
                    spec.name,
                    record.line,
                    s.cov
                );
                assert!(s.segment.length() >= config.min_length - 1e-9);
                assert!(s.num_points >= config.min_points);
                assert!(s.rms_residual.is_finite());
                // Every endpoint lies within the sensor's range of the sensor.
                for p in s.segment.endpoints() {
                    let from_sensor = (p - scan.robot_from_sensor.translation()).norm();
                    assert!(
                        from_sensor <= scan.range_max + 1e-6,
                        "{}: endpoint {p} beyond range",
                        spec.name
                    );
                }
                in_segments += s.num_points;
            }
            valid_beams += scan.ranges.iter().filter(|&&r| scan.is_valid_range(r)).count();
            counts.push(extraction.segments.len());
        }
        assert!(!counts.is_empty(), "{} has no scans", spec.name);
        let n = counts.len();
        let mean = counts.iter().sum::<usize>() as f64 / n as f64;
        let mut sorted = counts.clone();
        sorted.sort_unstable();
        let none = counts.iter().filter(|&&c| c == 0).count();
        let share = in_segments as f64 / valid_beams.max(1) as f64;
        println!(
            "| {} | {n} | {mean:.1} | {}-{} | {} | {:.1} % | {:.1} % |",
            spec.name,
            sorted[n / 10],
            sorted[9 * n / 10],
            sorted[n - 1],
            100.0 * none as f64 / n as f64,
            100.0 * share
        );
        // Gross-failure bounds, not quality claims. Indoor logs have walls everywhere: a broken
        // beam-angle convention, frame or validity rule shows up as (almost) no segments, or as
        // a torrent of tiny ones. fr-clinic (a hospital with large open halls, 12.5 % of its
        // readings without return) is the sparsest: about 3 segments a scan.
        assert!((2.0..=40.0).contains(&mean), "{}: {mean:.1} segments per scan", spec.name);
        assert!(none * 5 < n, "{}: {none} of {n} scans without a segment", spec.name);
        assert!(
            share > 0.15,
            "{}: only {:.0} % of valid beams in segments",
            spec.name,
            100.0 * share
        );
    }
}
