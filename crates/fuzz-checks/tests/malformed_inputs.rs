//! The malformed inputs of `docs/robustness.md` ("Malformed inputs"), reader by reader, each
//! with the start of the error it must get. `cargo test -p segslam-fuzz-checks --test
//! malformed_inputs -- --nocapture` prints the whole messages (the table in the doc).

#![allow(clippy::unwrap_used, reason = "test: a failing unwrap is a failing test")]

use std::path::Path;

use segslam_io::carmen::{CarmenConfig, CarmenLog, CarmenReader};
use segslam_io::map::MapSnapshot;
use segslam_io::mcap::{McapReadConfig, McapRun};
use segslam_io::{rblog, relations, tum};
use segslam_pipeline::RunConfig;
use segslam_sim::World;

fn label() -> &'static Path {
    Path::new("bad")
}

fn carmen(text: &[u8]) -> String {
    let r = CarmenReader::from_reader(
        std::io::Cursor::new(text.to_vec()),
        label(),
        CarmenConfig::default(),
    )
    .unwrap();
    CarmenLog::from_carmen_reader(r)
        .map(|_| ())
        .map_err(|e| e.to_string())
        .err()
        .unwrap_or_else(|| "ACCEPTED".into())
}

fn mcap(bytes: Vec<u8>) -> String {
    McapRun::from_bytes(bytes, label(), McapReadConfig::default())
        .map(|_| ())
        .map_err(|e| e.to_string())
        .err()
        .unwrap_or_else(|| "ACCEPTED".into())
}

fn mcap_header_claiming(len: u64) -> Vec<u8> {
    let mut b = b"\x89MCAP0\r\n".to_vec();
    b.push(0x01);
    b.extend_from_slice(&len.to_le_bytes());
    b
}

/// (reader, input as written in the doc, the message, what it must contain).
fn cases() -> Vec<(&'static str, &'static str, String, &'static str)> {
    let gz_cut = {
        use std::io::Write;
        let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(b"ODOM 0 0 0 0 0 0 1 h 1\n".repeat(50).as_slice()).unwrap();
        let mut gz = e.finish().unwrap();
        gz.truncate(gz.len() / 2);
        gz
    };
    vec![
        ("carmen", "empty file", carmen(b""), "no ODOM, FLASER"),
        ("carmen", "`ODOM 1 2`", carmen(b"ODOM 1 2\n"), "field `theta`"),
        ("carmen", "`FLASER 99999999999 1.0 ...` (count beyond the line)", carmen(b"FLASER 99999999999 1.0 0 0 0 0 0 0 1 h 1\n"), "at most"),
        ("carmen", "`ODOM x 0 0 0 0 0 1 h 1`", carmen(b"ODOM x 0 0 0 0 0 1 h 1\n"), "a finite number"),
        ("carmen", "a NUL byte", carmen(b"ODOM 0 0 0\0 0 0 0 1 h 1\n"), "byte 0x00"),
        ("carmen", "a bare carriage return", carmen(b"ODOM 0 0 0 0 0 0 1 h 1\rODOM\n"), "bare carriage return"),
        ("carmen", "invalid UTF-8", carmen(b"ODOM \xff\n"), "invalid UTF-8"),
        ("carmen", "a line of 2 MiB", carmen(&vec![b'1'; 2 << 20]), "at most 1048576 bytes"),
        ("carmen", "a gzip stream cut in half", carmen(&gz_cut), "bad"),
        ("mcap", "empty file", mcap(Vec::new()), "MCAP"),
        ("mcap", "`NOT AN MCAP FILE`", mcap(b"NOT AN MCAP FILE".to_vec()), "magic"),
        ("mcap", "17 bytes: magic and a header record claiming 200 MB", mcap(mcap_header_claiming(200_000_000)), "exceeds limit"),
        ("mcap", "magic and a header record claiming 9 bytes, cut", mcap(mcap_header_claiming(9)), "ended in the middle"),
        ("rblog", "empty file", rblog::read_rblog_from(&b""[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "no STEP"),
        ("rblog", "`OBS 1 2 0` before any STEP", rblog::read_rblog_from(&b"OBS 1 2 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "before any STEP"),
        ("rblog", "`STEP 0` then `STEP 99999999999999`", rblog::read_rblog_from(&b"STEP 0\nSTEP 99999999999999\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "without gaps"),
        ("rblog", "`OBS 1 -2 0` (negative range)", rblog::read_rblog_from(&b"STEP 0\nOBS 1 -2 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "a positive range"),
        ("rblog", "`OBS 1 2 4` (bearing beyond pi)", rblog::read_rblog_from(&b"STEP 0\nOBS 1 2 4\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "a bearing in"),
        ("rblog", "`LANDMARK 1 0 0` twice", rblog::read_rblog_from(&b"LANDMARK 1 0 0\nLANDMARK 1 0 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "not used before"),
        ("rblog", "`NOISE 0.1 0.1 0.1 -1 0`", rblog::read_rblog_from(&b"NOISE 0.1 0.1 0.1 -1 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "non-negative"),
        ("relations", "empty file", relations::read_relations_from(&b""[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "no relations"),
        ("relations", "`1 2 0.1 0.2 0.5 0 0 0` (z not 0)", relations::read_relations_from(&b"1 2 0.1 0.2 0.5 0 0 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "planar"),
        ("relations", "`1 2 inf 0 0 0 0 0`", relations::read_relations_from(&b"1 2 inf 0 0 0 0 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "not NaN or infinity"),
        ("relations", "`1 2 0 0 0 0 0 0 9` (a token too many)", relations::read_relations_from(&b"1 2 0 0 0 0 0 0 9\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "end of line"),
        ("relations", "a line of 64 KiB", relations::read_relations_from(vec![b'1'; 64 << 10].as_slice(), label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "at most 4096 bytes"),
        ("tum", "empty file", tum::read_tum_from(&b""[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "no TUM poses"),
        ("tum", "`1 2 3 0 0 0 0 0` (zero quaternion)", tum::read_tum_from(&b"1 2 3 0 0 0 0 0\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "non-zero norm"),
        ("tum", "`1 2 nan 0 0 0 0 1`", tum::read_tum_from(&b"1 2 nan 0 0 0 0 1\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "not NaN or infinity"),
        ("tum", "`1 2 3 0 0 0 1e308 1e308` (norm overflows)", tum::read_tum_from(&b"1 2 3 0 0 0 1e308 1e308\n"[..], label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "non-zero norm"),
        ("map", "`{}`", MapSnapshot::from_json("{}", label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "missing field"),
        ("map", "another format", MapSnapshot::from_json(r#"{"format":"x","version":1,"timestamp":0,"covariance_of":"","segments":[]}"#, label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "not a segslam map"),
        ("map", "an asymmetric covariance [[1, 2], [3, 1]]", MapSnapshot::from_json(r#"{"format":"segslam-map","version":1,"timestamp":0,"covariance_of":"","segments":[{"id":1,"frame":{"x":0,"y":0,"theta":0},"extent":[0,1],"covariance":[[1,2],[3,1]]}]}"#, label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "bad: invalid map segment 1"),
        ("map", "a covariance [[1, 0], [0, -1]]", MapSnapshot::from_json(r#"{"format":"segslam-map","version":1,"timestamp":0,"covariance_of":"","segments":[{"id":1,"frame":{"x":0,"y":0,"theta":0},"extent":[0,1],"covariance":[[1,0],[0,-1]]}]}"#, label()).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "bad: invalid map segment 1: covariance"),
        ("world", "`{}`", World::from_json_str("{}").map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "missing field"),
        ("world", "`[1, 2]`", World::from_json_str("[1, 2]").map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "invalid type"),
        ("world", "a wall polyline of one point", World::from_json_str(r#"{"name":"w","walls":[[[0,0]]],"route":[[0,0],[1,0]]}"#).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "wall"),
        ("world", "an unknown field", World::from_json_str(r#"{"name":"w","walls":[],"route":[],"colour":1}"#).map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "unknown field"),
        ("config", "`estimator = 3`", RunConfig::from_toml("estimator = 3").map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "invalid type"),
        ("config", "an unknown field", RunConfig::from_toml("colour = 1").map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "unknown field"),
        ("config", "`x = ` (not TOML)", RunConfig::from_toml("x = ").map(|_| ()).map_err(|e| e.to_string()).err().unwrap_or_else(|| "ACCEPTED".into()), "TOML"),
    ]
}

#[test]
fn every_malformed_input_gets_its_error() {
    let mut failures = Vec::new();
    for (reader, input, message, must_contain) in cases() {
        println!("| {reader} | {input} | `{}` |", message.replace('\n', " ").replace('|', "\\|"));
        if !message.contains(must_contain) {
            failures.push(format!("{reader}, {input}: {message:?} lacks {must_contain:?}"));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
