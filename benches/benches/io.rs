//! Benchmarks of segslam-io: CARMEN parsing throughput (`io/carmen/parse`, MB/s of
//! uncompressed log text) on the Intel log when `SEGSLAM_DATA` is set, otherwise on a
//! generated log of the same shape (13 631 FLASER lines of 180 beams, 26 915 ODOM lines);
//! `io/carmen/parse_gz` includes the gzip decompression (throughput in uncompressed bytes).

use std::hint::black_box;
use std::io::{Cursor, Read, Write};
use std::sync::Arc;

use criterion::{Throughput, criterion_main};
use segslam_io::carmen::{CarmenConfig, CarmenReader};
use segslam_io::datasets::{data_root, spec};

/// An Intel-shaped log: the same message mix, beam count and number formats.
fn generated_log() -> Vec<u8> {
    let mut out = String::with_capacity(17 << 20);
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut t = 976_052_857.337_284;
    for k in 0..13_631 {
        for _ in 0..2 {
            t += 0.1;
            let (x, y, th) = (next() * 20.0, next() * 20.0, next() * 6.0 - 3.0);
            out.push_str(&format!(
                "ODOM {x:.6} {y:.6} {th:.6} 0.000000 0.000000 0 {t:.6} nohost {t:.6}\n"
            ));
        }
        out.push_str("FLASER 180");
        for _ in 0..180 {
            let r = if next() < 0.03 { 81.83 } else { 0.2 + next() * 10.0 };
            out.push_str(&format!(" {r:.2}"));
        }
        let (x, y, th) = (next() * 20.0, next() * 20.0, next() * 6.0 - 3.0);
        out.push_str(&format!(
            " {x:.6} {y:.6} {th:.6} {x:.6} {y:.6} {th:.6} {t:.6} nohost {t:.6}\n"
        ));
        if k % 1000 == 0 {
            out.push_str("# a comment\n");
        }
    }
    out.into_bytes()
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    enc.write_all(bytes).expect("in memory");
    enc.finish().expect("in memory")
}

fn count(bytes: &Arc<[u8]>, config: &CarmenConfig) -> usize {
    let reader = CarmenReader::from_reader(Cursor::new(Arc::clone(bytes)), "bench", config.clone())
        .expect("reader");
    let mut n = 0;
    for r in reader {
        black_box(r.expect("the benchmark log parses"));
        n += 1;
    }
    n
}

fn benches() {
    let mut c = segslam_benches::criterion();
    let (source, plain, gz, config) = match data_root() {
        Some(root) => {
            let path = root.join("intel/intel.clf.gz");
            let gz = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let mut plain = Vec::new();
            flate2::read::MultiGzDecoder::new(gz.as_slice())
                .read_to_end(&mut plain)
                .expect("intel.clf.gz decompresses");
            (
                "the Intel log ($SEGSLAM_DATA/intel/intel.clf.gz)",
                plain,
                gz,
                spec("intel").expect("preset").config(),
            )
        }
        None => {
            let plain = generated_log();
            let gz = gzip(&plain);
            (
                "a generated Intel-shaped log (SEGSLAM_DATA unset)",
                plain,
                gz,
                CarmenConfig::default(),
            )
        }
    };
    let plain: Arc<[u8]> = plain.into();
    let gz: Arc<[u8]> = gz.into();
    let records = count(&plain, &config);
    println!(
        "io/carmen: {source}: {} bytes, {} compressed, {records} records",
        plain.len(),
        gz.len()
    );
    let mut g = c.benchmark_group("io/carmen");
    g.throughput(Throughput::Bytes(plain.len() as u64));
    g.sample_size(10);
    g.bench_function("parse", |b| b.iter(|| count(&plain, &config)));
    g.bench_function("parse_gz", |b| b.iter(|| count(&gz, &config)));
    g.finish();
    c.final_summary();
}

criterion_main!(benches);
