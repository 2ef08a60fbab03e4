//! Malformed input: every kind of damage gives its own error (naming the file, the line, the
//! field and what was expected), and nothing panics, whatever the bytes (proptest over random
//! bytes and over mutated real lines).

#![allow(
    clippy::unwrap_used,
    clippy::float_cmp,
    clippy::type_complexity,
    reason = "test helpers: a failing unwrap is a failing test; exact values are what is checked"
)]

use std::io::Write;
use std::path::Path;

use flate2::Compression;
use flate2::write::GzEncoder;
use proptest::prelude::*;
use segslam_io::IoError;
use segslam_io::carmen::{CarmenConfig, CarmenLog, CarmenReader, CarmenRecord, RecordOrder};
use segslam_io::datasets::data_root;

const ODOM: &str = "ODOM 1.5 -2.25 0.3 0.1 0.0 0 976052857.337284 nohost 976052857.337284";
const FLASER: &str =
    "FLASER 4 1.07 2.5 81.83 0.20 0.5 0.25 0.01 0.5 0.25 0.01 976052857.5 nohost 976052857.5";
const ROBOTLASER: &str = "ROBOTLASER1 0 -1.570796 3.141593 0.017453 81.90 0.01 0 3 14.12 7.16 \
     81.91 2 0.5 0.6 0.22 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 1232658478.161285 nohost \
     1232658478.161285";

fn read_bytes(bytes: Vec<u8>, config: CarmenConfig) -> (Vec<CarmenRecord>, Option<IoError>) {
    let reader = CarmenReader::from_reader(std::io::Cursor::new(bytes), "test.clf", config);
    let mut reader = match reader {
        Ok(r) => r,
        Err(e) => return (Vec::new(), Some(e)),
    };
    let mut out = Vec::new();
    loop {
        match reader.next_record() {
            Ok(Some(r)) => out.push(r),
            Ok(None) => return (out, None),
            Err(e) => {
                // After an error the reader ends.
                assert!(matches!(reader.next_record(), Ok(None)));
                return (out, Some(e));
            }
        }
    }
}

fn read(text: &str) -> (Vec<CarmenRecord>, Option<IoError>) {
    read_bytes(text.as_bytes().to_vec(), CarmenConfig::default())
}

fn error_of(text: &str) -> IoError {
    read(text).1.unwrap_or_else(|| panic!("no error for {text:?}"))
}

/// The parse error's (line, record, field, expected).
fn parse_error(e: &IoError) -> (u64, &str, &str, &str) {
    match e {
        IoError::Parse(p) => {
            assert_eq!(p.file, Path::new("test.clf"));
            (p.line, p.record.as_str(), p.field.as_str(), p.expected.as_str())
        }
        other => panic!("expected a parse error, got {other}"),
    }
}

#[test]
fn well_formed_lines_read() {
    let (records, err) = read(&format!("# header\n{ODOM}\n\n{FLASER}\n{ROBOTLASER}\nPARAM a b\n"));
    assert!(err.is_none(), "{err:?}");
    assert_eq!(records.len(), 3);
    let CarmenRecord::Scan(f) = &records[1] else { panic!() };
    assert_eq!(f.scan.ranges, vec![1.07, 2.5, 81.83, 0.2]);
    // CARMEN's 1° steps for a 4-beam FLASER would not apply: other counts span 180°.
    assert!((f.scan.angles[0] + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let CarmenRecord::Scan(r) = &records[2] else { panic!() };
    assert_eq!(r.scan.len(), 3);
    assert!((r.scan.robot_from_sensor.x - 0.22).abs() < 1e-12);
    assert!((r.scan.range_max - 0.99 * 81.90).abs() < 1e-12);
}

#[test]
fn truncated_lines() {
    let e = error_of(&format!("{ODOM}\nODOM 1.5 -2.25 0.3 0.1\n"));
    assert_eq!(parse_error(&e), (2, "ODOM", "rv", "a finite number"));
    assert!(e.to_string().contains("found end of line"), "{e}");
    // A FLASER line cut after its ranges.
    let e = error_of("FLASER 2 1.0 2.0 0 0 0 0 0\n");
    assert_eq!(parse_error(&e).2, "num_readings");
    let e = error_of("FLASER 2 1.0 2.0 0 0 0 0 0 0 1.0 host\n");
    assert_eq!(parse_error(&e).2, "num_readings");
    let e = error_of("FLASER 0 0 0 0 0 0 0 1.0 host\n");
    assert_eq!(parse_error(&e).2, "logger_timestamp");
}

#[test]
fn count_larger_than_the_tokens() {
    let e = error_of("FLASER 5 1.0 2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n");
    let (line, record, field, expected) = parse_error(&e);
    assert_eq!((line, record, field), (1, "FLASER", "num_readings"));
    assert!(expected.starts_with("at most 3"), "{expected}");
    // Counts that would be absurd allocations are rejected before allocating.
    for n in ["18446744073709551615", "99999999999999999999999", "-1", "3.5"] {
        let e = error_of(&format!("FLASER {n} 1.0 0 0 0 0 0 0 1.0 host 1.0\n"));
        assert_eq!(parse_error(&e).2, "num_readings", "{n}");
    }
    let e = error_of(
        "ROBOTLASER1 0 -1.5 3.1 0.01 80 0.01 0 1 5.0 1000000 0 0 0 0 0 0 0 0 0 0 0 1.0 h 1.0\n",
    );
    assert_eq!(parse_error(&e).2, "num_remissions");
}

#[test]
fn non_numeric_tokens_and_nan() {
    let e = error_of("ODOM 1.5 -2.25 abc 0.1 0.0 0 1.0 nohost 1.0\n");
    assert_eq!(parse_error(&e), (1, "ODOM", "theta", "a finite number"));
    assert!(e.to_string().contains("\"abc\""), "{e}");
    // A range that is not a number at all is malformed; NaN and infinities are not (below).
    let e = error_of("FLASER 3 1.0 abc 2.0 0 0 0 0 0 0 1.0 host 1.0\n");
    assert_eq!(parse_error(&e).2, "r_2");
    assert!(parse_error(&e).3.contains("NaN and infinities mean no return"), "{e}");
    let e = error_of("FLASER 3 1.0 NaN 2.0 0 0 0 nan 0 0 1.0 host 1.0\n");
    assert_eq!(parse_error(&e).2, "odom_x");
    assert!(parse_error(&e).3.contains("not NaN"));
    let e = error_of("ODOM 1 2 3 4 5 6 nan host 1\n");
    assert_eq!(parse_error(&e).2, "ipc_timestamp");
    let e = error_of(&format!("{ODOM} extra\n"));
    assert_eq!(parse_error(&e).2, "token 11");
}

#[test]
fn nan_and_infinite_ranges_are_invalid_beams_counted_not_errors() {
    // What laser drivers write for "no return" (REP 117), in every spelling Rust reads.
    let text = format!(
        "FLASER 4 1.0 NaN nan 2.0 0 0 0 0 0 0 1.0 host 1.0\n\
         FLASER 4 inf -inf +inf infinity 0 0 0 0 0 0 2.0 host 2.0\n{ROBOTLASER}\n"
    )
    .replace(" 14.12 7.16 81.91 ", " 14.12 -nan 81.91 ");
    let reader = CarmenReader::from_reader(
        std::io::Cursor::new(text.into_bytes()),
        "nan.clf",
        CarmenConfig::default(),
    )
    .unwrap();
    let log = CarmenLog::from_carmen_reader(reader).unwrap();
    assert_eq!(log.num_scans(), 3);
    assert_eq!(log.stats.non_finite_ranges, 2 + 4 + 1);
    let scans: Vec<_> = log.scans().collect();
    assert!(scans[0].scan.ranges[1].is_nan() && scans[0].scan.ranges[2].is_nan());
    assert_eq!(scans[1].scan.ranges[1], f64::NEG_INFINITY);
    for s in &scans {
        for r in &s.scan.ranges {
            assert_eq!(s.scan.is_valid_range(*r), r.is_finite() && *r < s.scan.range_max);
        }
    }
    // A line that fails after its ranges does not count them.
    let bad = "FLASER 2 nan 1.0 0 0 0 0 0 0 1.0 host\n";
    let mut reader =
        CarmenReader::from_reader(bad.as_bytes(), "b.clf", CarmenConfig::default()).unwrap();
    assert!(reader.next_record().is_err());
    assert_eq!(reader.stats().non_finite_ranges, 0);
}

#[test]
fn a_partial_load_keeps_the_records_before_a_cut_or_a_bad_line() {
    let text = odom_flaser_log(400);
    let file_order = CarmenConfig { order: RecordOrder::File, ..CarmenConfig::default() };
    let load = |bytes: Vec<u8>, strict: bool| {
        let r = CarmenReader::from_reader(std::io::Cursor::new(bytes), "p.clf", file_order.clone())
            .unwrap();
        if strict {
            CarmenLog::from_carmen_reader(r)
        } else {
            CarmenLog::from_carmen_reader_partial(r)
        }
    };
    // Whole: nothing truncated.
    let whole = load(text.clone().into_bytes(), false).unwrap();
    assert!(whole.truncated.is_none());
    assert_eq!(whole.records.len(), 800);
    // A gzip cut in half (a robot that lost power): the strict load fails, the partial one
    // keeps every record before the cut and says where.
    let gz = gzip(text.as_bytes());
    let cut = gz[..gz.len() / 2].to_vec();
    assert!(matches!(load(cut.clone(), true), Err(IoError::Read { .. })));
    let part = load(cut, false).unwrap();
    let t = part.truncated.clone().expect("truncated");
    assert!(part.records.len() > 100 && part.records.len() < 800, "{}", part.records.len());
    assert_eq!(t.line, part.records.len() as u64 + 1, "{t}");
    assert!(t.error.contains("p.clf") && t.error.contains("reading failed"), "{t}");
    // In file order (the records of this log share timestamps) they are the first ones.
    assert!(part.records[..] == whole.records[..part.records.len()]);
    // A plain log cut in the middle of a line: the partial last line is the bad record.
    let cut_text = &text[..text.len() - 30];
    let part = load(cut_text.as_bytes().to_vec(), false).unwrap();
    assert_eq!(part.records.len(), 799);
    assert_eq!(part.truncated.as_ref().unwrap().line, 800);
    // A bad line in the middle: the records before it are kept.
    let mut lines: Vec<&str> = text.lines().collect();
    lines[300] = "FLASER 4 1.0 2.0";
    let part = load(lines.join("\n").into_bytes(), false).unwrap();
    assert_eq!(part.records.len(), 300);
    let t = part.truncated.unwrap();
    assert_eq!(t.line, 301);
    assert!(t.error.contains("p.clf:301"), "{t}");
    // An error before the first record leaves nothing to keep: still an error.
    assert!(load(b"FLASER x\n".to_vec(), false).is_err());
}

#[test]
fn crlf_reads_like_lf_and_a_bare_cr_is_an_error() {
    let lf = format!("# c\n{ODOM}\n{FLASER}\n{ROBOTLASER}\n");
    let crlf = lf.replace('\n', "\r\n");
    let (a, ea) = read(&lf);
    let (b, eb) = read(&crlf);
    assert!(ea.is_none() && eb.is_none());
    assert_eq!(a, b);
    let e = error_of(&lf.replace('\n', "\r"));
    let (line, _, field, _) = parse_error(&e);
    assert_eq!((line, field), (1, "text"));
    assert!(e.to_string().contains("carriage return"), "{e}");
}

#[test]
fn empty_file_and_comment_only_file() {
    let (records, err) = read("");
    assert!(records.is_empty() && err.is_none());
    for text in ["", "# only\n# comments\n", "PARAM x 1\nNEFF 2\n"] {
        let reader = CarmenReader::from_reader(text.as_bytes(), "e.clf", CarmenConfig::default())
            .expect("reader");
        let e = CarmenLog::from_carmen_reader(reader).unwrap_err();
        assert!(matches!(&e, IoError::NoData { file, .. } if file == Path::new("e.clf")), "{e}");
    }
}

#[test]
fn binary_file() {
    let mut bytes = b"FLASER 1 ".to_vec();
    bytes.extend([0u8, 0x89, 0xff, 0x10, 0x00, 0x7f, b'\n']);
    let e = read_bytes(bytes, CarmenConfig::default()).1.expect("error");
    assert_eq!(parse_error(&e).2, "text");
    let e = read_bytes(vec![0xff, 0xfe, b'a', b'\n'], CarmenConfig::default()).1.expect("error");
    assert!(e.to_string().contains("invalid UTF-8"), "{e}");
    // A keyword that is not one.
    let e = error_of("\u{e9}t\u{e9} 1 2\n");
    assert_eq!(parse_error(&e).2, "message type");
    // A file without line breaks cannot make the reader allocate without bound.
    let config = CarmenConfig { max_line_bytes: 1000, ..CarmenConfig::default() };
    let e = read_bytes(vec![b'A'; 100_000], config).1.expect("error");
    assert_eq!(parse_error(&e).2, "line");
}

/// `n` pairs of an ODOM and a FLASER line.
fn odom_flaser_log(n: usize) -> String {
    format!("{ODOM}\n{FLASER}\n").repeat(n)
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut enc = GzEncoder::new(Vec::new(), Compression::default());
    enc.write_all(bytes).unwrap();
    enc.finish().unwrap()
}

#[test]
fn gzip_reads_and_a_cut_gzip_is_a_read_error() {
    let text = odom_flaser_log(400);
    let gz = gzip(text.as_bytes());
    let (plain, e1) = read(&text);
    let (unzipped, e2) = read_bytes(gz.clone(), CarmenConfig::default());
    assert!(e1.is_none() && e2.is_none());
    assert_eq!(plain, unzipped);
    let cut = gz[..gz.len() / 2].to_vec();
    let (partial, e) = read_bytes(cut, CarmenConfig::default());
    let e = e.expect("error");
    match &e {
        IoError::Read { file, line, .. } => {
            assert_eq!(file, Path::new("test.clf"));
            assert!(*line > 1 && (*line as usize) <= 800);
        }
        other => panic!("expected a read error, got {other}"),
    }
    assert!(!partial.is_empty() && partial.len() < 800);
    // A corrupt (not cut) stream: flip bytes in the middle.
    let mut bad = gz;
    let mid = bad.len() / 2;
    for b in &mut bad[mid..mid + 16] {
        *b ^= 0x5a;
    }
    assert!(read_bytes(bad, CarmenConfig::default()).1.is_some());
}

#[test]
fn unknown_types_are_counted_and_skippable_malformed_lines_are_counted() {
    let text = format!("PARAM a b\nNEFF 3\nNEFF 4\n{ODOM}\nODOM broken\n{FLASER}\n");
    let config = CarmenConfig { skip_malformed_lines: true, ..CarmenConfig::default() };
    let mut reader =
        CarmenReader::from_reader(std::io::Cursor::new(text.into_bytes()), "s.clf", config)
            .unwrap();
    let records: Vec<_> = (&mut reader).collect::<Result<_, _>>().unwrap();
    assert_eq!(records.len(), 2);
    let st = reader.stats();
    assert_eq!(st.unknown.get("NEFF"), Some(&2));
    assert_eq!(st.unknown.get("PARAM"), Some(&1));
    assert_eq!(st.malformed, 1);
    assert!(st.first_error.as_deref().is_some_and(|e| e.contains("s.clf:5")), "{st:?}");
    // Many distinct unknown keywords: the statistics stay bounded.
    let many: String = (0..1000).map(|i| format!("K{i} 1\n")).collect();
    let reader = CarmenReader::from_reader(
        std::io::Cursor::new(many.into_bytes()),
        "k.clf",
        CarmenConfig::default(),
    )
    .unwrap();
    let mut reader = reader;
    assert!(reader.by_ref().all(|r| r.is_ok()));
    assert!(reader.stats().unknown.len() <= 33);
    assert_eq!(reader.stats().unknown_total(), 1000);
}

/// Sample lines: the first lines of each real log when `SEGSLAM_DATA` is set, otherwise the
/// hand-written ones above. Read once.
fn sample_lines() -> &'static [String] {
    static LINES: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    LINES.get_or_init(|| {
        let mut lines = vec![ODOM.to_string(), FLASER.to_string(), ROBOTLASER.to_string()];
        if let Some(root) = data_root() {
            for (dir, file) in [
                ("intel", "intel.clf.gz"),
                ("fr-clinic", "fr-clinic_robotlaser.clf.gz"),
                ("belgioioso", "belgioioso-corrected.log.gz"),
            ] {
                let path = root.join(dir).join(file);
                let f = std::fs::File::open(&path)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                let text = std::io::BufReader::new(flate2::read::MultiGzDecoder::new(f));
                let real = std::io::BufRead::lines(text)
                    .map(|l| l.expect("gzip text"))
                    .filter(|l| !l.starts_with('#'))
                    .take(40);
                lines.extend(real);
            }
        }
        lines
    })
}

fn check_no_panic(bytes: Vec<u8>) {
    let (records, err) = read_bytes(bytes, CarmenConfig::default());
    for r in &records {
        if let CarmenRecord::Scan(s) = r {
            assert_eq!(s.scan.angles.len(), s.scan.ranges.len());
            assert!(s.scan.validate().is_ok());
        }
    }
    if let Some(e) = err {
        let msg = e.to_string();
        assert!(msg.starts_with("test.clf"), "{msg}");
        assert!(matches!(e, IoError::Parse(_) | IoError::Read { .. }), "{msg}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        check_no_panic(bytes);
    }

    #[test]
    fn random_gzip_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let mut gz = vec![0x1f, 0x8b];
        gz.extend(bytes);
        check_no_panic(gz);
    }

    #[test]
    fn random_text_tokens_never_panic(
        tokens in proptest::collection::vec(
            prop_oneof![
                Just("FLASER".to_string()), Just("ODOM".to_string()), Just("ROBOTLASER1".to_string()),
                Just("RLASER".to_string()), Just("\n".to_string()), Just("nan".to_string()),
                "-?[0-9]{1,6}(\\.[0-9]{1,4})?", "[a-z]{1,5}", Just("1e308".to_string()),
            ],
            0..80,
        )
    ) {
        check_no_panic(tokens.join(" ").into_bytes());
    }

    #[test]
    fn mutated_real_lines_never_panic(
        pick in any::<proptest::sample::Index>(),
        mutation in 0u8..6,
        at in any::<proptest::sample::Index>(),
        junk in "[ -~]{0,12}",
        byte in any::<u8>(),
    ) {
        let lines = sample_lines();
        let line = &lines[pick.index(lines.len())];
        let mut tokens: Vec<String> = line.split_whitespace().map(str::to_string).collect();
        let i = at.index(tokens.len().max(1));
        let mutated: Vec<u8> = match mutation {
            0 => { if i < tokens.len() { tokens.remove(i); } tokens.join(" ").into_bytes() }
            1 => { if i < tokens.len() { let t = tokens[i].clone(); tokens.insert(i, t); } tokens.join(" ").into_bytes() }
            2 => { if i < tokens.len() { tokens[i].clone_from(&junk); } tokens.join(" ").into_bytes() }
            3 => line.as_bytes()[..at.index(line.len() + 1)].to_vec(),
            4 => { tokens.insert(i.min(tokens.len()), junk.clone()); tokens.join(" ").into_bytes() }
            _ => { let mut b = line.as_bytes().to_vec(); b.insert(at.index(b.len() + 1), byte); b }
        };
        // The intact line first (it must read), then the mutated one.
        let mut bytes = format!("{line}\n").into_bytes();
        bytes.extend(mutated);
        bytes.push(b'\n');
        check_no_panic(bytes);
    }
}

// Tiny files claiming huge counts or lengths: refused from the claim, before anything is
// allocated from it (docs/robustness.md, "Malformed inputs").

/// A CARMEN line whose beam count is far beyond the tokens on it.
#[test]
fn tiny_carmen_line_claiming_a_huge_beam_count() {
    let e = error_of("FLASER 18446744073709551615 1.0 0 0 0 0 0 0 1 h 1\n");
    let (line, record, field, expected) = parse_error(&e);
    assert_eq!((line, record, field), (1, "FLASER", "num_readings"));
    assert!(expected.starts_with("at most"), "{expected}");
}

/// An MCAP file of 17 bytes whose first record claims 200 MB: the limit derived from the
/// file's size refuses it (before the fix the reader zero-filled a 200 MB buffer and then
/// reported the end of the file).
#[cfg(feature = "mcap")]
#[test]
fn tiny_mcap_claiming_a_huge_record() {
    use segslam_io::mcap::{McapReadConfig, McapRun, McapSource};
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.push(0x01); // a header record
    bytes.extend_from_slice(&200_000_000u64.to_le_bytes());
    let e = McapRun::from_bytes(bytes.clone(), "tiny.mcap", McapReadConfig::default()).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("tiny.mcap") && msg.contains("exceeds limit"), "{msg}");
    // The same through a file.
    let dir = std::env::temp_dir().join(format!("segslam-malformed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tiny.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let e = McapRun::read(&path, McapReadConfig::default()).unwrap_err();
    assert!(e.to_string().contains("exceeds limit"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    // A reader of unknown size keeps the configured limit (here lowered to 1 MiB).
    let config = McapReadConfig { record_length_limit: 1 << 20, ..McapReadConfig::default() };
    let source = McapSource::from_reader(std::io::Cursor::new(bytes), "tiny.mcap", config);
    let e = McapRun::collect(source.unwrap()).unwrap_err();
    assert!(e.to_string().contains("exceeds limit"), "{e}");
}

/// A chunk inside a tiny MCAP file claiming a huge uncompressed record.
#[cfg(feature = "mcap")]
#[test]
fn tiny_mcap_chunk_claiming_a_huge_record() {
    use segslam_io::mcap::{McapReadConfig, McapRun};
    let records = {
        let mut r = vec![0x05]; // a message record
        r.extend_from_slice(&100_000_000u64.to_le_bytes());
        r
    };
    let file = |uncompressed: u64, crc: u32| {
        let mut chunk = Vec::new();
        chunk.extend_from_slice(&0u64.to_le_bytes()); // start time
        chunk.extend_from_slice(&0u64.to_le_bytes()); // end time
        chunk.extend_from_slice(&uncompressed.to_le_bytes()); // uncompressed size
        chunk.extend_from_slice(&crc.to_le_bytes()); // uncompressed CRC
        chunk.extend_from_slice(&0u32.to_le_bytes()); // compression "" (none)
        chunk.extend_from_slice(&(records.len() as u64).to_le_bytes()); // compressed size
        chunk.extend_from_slice(&records);
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.push(0x06); // a chunk
        bytes.extend_from_slice(&(chunk.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&chunk);
        bytes
    };
    let read = |bytes| McapRun::from_bytes(bytes, "chunk.mcap", McapReadConfig::default());
    // The declared uncompressed size is over the record limit.
    let e = read(file(u64::MAX, 0)).unwrap_err().to_string();
    assert!(e.contains("chunk.mcap") && e.contains("over the record limit"), "{e}");
    // The chunk's size is right, but its record claims 100 MB of the 9 bytes (the mcap
    // crate's own chunk loop overflowed here: fuzz/regressions/mcap/).
    let e = read(file(records.len() as u64, 0)).unwrap_err().to_string();
    assert!(e.contains("claims 100000000 bytes, 0 left in the chunk"), "{e}");
    // A CRC that does not match the records.
    let e = read(file(records.len() as u64, 0xdead_beef)).unwrap_err().to_string();
    assert!(e.contains("CRC") && e.contains("0xdeadbeef saved"), "{e}");
    // A size that does not match the records.
    let e = read(file(records.len() as u64 + 1, 0)).unwrap_err().to_string();
    assert!(e.contains("9 bytes of records, 10 declared"), "{e}");
}

/// The text readers have no counts or lengths to trust: a line is bounded by its reader's
/// line limit, and step numbers must count up from 0.
#[test]
fn tiny_text_files_claiming_huge_sizes() {
    use segslam_io::{rblog, relations, tum};
    let label = Path::new("tiny");
    // A step number far ahead of the steps read.
    let e = rblog::read_rblog_from("STEP 0\nSTEP 99999999999999\n".as_bytes(), label).unwrap_err();
    assert_eq!((e.line(), e.field()), (Some(2), Some("k")));
    // A line without an end (a binary file, or a stream without newlines) stops at the limit.
    let long = vec![b'1'; 64 << 10];
    for e in [
        rblog::read_rblog_from(long.as_slice(), label).unwrap_err(),
        relations::read_relations_from(long.as_slice(), label).unwrap_err(),
        tum::read_tum_from(long.as_slice(), label).unwrap_err(),
    ] {
        assert_eq!(e.field(), Some("line"), "{e}");
        assert!(e.to_string().contains("at most 4096 bytes"), "{e}");
    }
    // A map document claiming a huge version or a huge id is just a number.
    let e = segslam_io::map::MapSnapshot::from_json(
        r#"{"format": "segslam-map", "version": 4294967295, "timestamp": 0,
            "covariance_of": "", "segments": []}"#,
        label,
    )
    .unwrap_err();
    assert!(matches!(e, IoError::NoData { .. }), "{e}");
}

/// An invalid segment in a map document is an error of that document (it named no file and
/// said "cannot write" before).
#[test]
fn a_map_document_with_an_invalid_covariance_names_the_file() {
    let text = r#"{"format": "segslam-map", "version": 1, "timestamp": 0, "covariance_of": "",
        "segments": [{"id": 4, "frame": {"x": 0, "y": 0, "theta": 0}, "extent": [0, 1],
                      "covariance": [[1, 0], [0, -1]]}]}"#;
    let e = segslam_io::map::MapSnapshot::from_json(text, Path::new("m.json")).unwrap_err();
    assert!(matches!(e, IoError::Invalid { .. }), "{e:?}");
    assert!(e.to_string().starts_with("m.json: invalid map segment 4: covariance"), "{e}");
}

/// A 41-byte MCAP file whose schema record's name claims 4 GiB: refused from the record's
/// size (the mcap crate's parser reserved the claimed length in full; found by fuzzing,
/// `fuzz/regressions/mcap/`).
#[cfg(feature = "mcap")]
#[test]
fn tiny_mcap_schema_claiming_a_huge_name() {
    use segslam_io::mcap::{McapReadConfig, McapRun};
    let mut body = 1u16.to_le_bytes().to_vec(); // schema id
    body.extend_from_slice(&u32::MAX.to_le_bytes()); // name length: 4 GiB
    body.extend_from_slice(b"x");
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.push(0x03); // a schema record
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&body);
    let e = McapRun::from_bytes(bytes, "schema.mcap", McapReadConfig::default()).unwrap_err();
    assert!(matches!(e, IoError::Invalid { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.starts_with("schema.mcap: invalid MCAP record: schema name: 4294967295 bytes"),
        "{msg}"
    );
    // A channel whose metadata entry claims more than the map holds.
    let mut body = 1u16.to_le_bytes().to_vec(); // channel id
    body.extend_from_slice(&0u16.to_le_bytes()); // no schema
    for s in ["/t", "json"] {
        body.extend_from_slice(&(s.len() as u32).to_le_bytes());
        body.extend_from_slice(s.as_bytes());
    }
    body.extend_from_slice(&8u32.to_le_bytes()); // metadata: 8 bytes
    body.extend_from_slice(&3_000_000_000u32.to_le_bytes()); // a key claiming 3 GB
    body.extend_from_slice(&0u32.to_le_bytes());
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.push(0x04); // a channel record
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&body);
    let e = McapRun::from_bytes(bytes, "channel.mcap", McapReadConfig::default()).unwrap_err();
    assert!(e.to_string().contains("channel metadata key: 3000000000 bytes claimed"), "{e}");
}

/// An rb-log damaged in the middle reads up to the damage with `read_rblog_partial`: the
/// steps before the one in progress, and where and why; the strict reader refuses it.
#[test]
fn an_rblog_cut_in_the_middle_reads_to_the_cut() {
    use segslam_io::rblog::{read_rblog_from, read_rblog_partial_from};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/rb/small-seed1.rblog");
    let text = std::fs::read_to_string(&path).unwrap();
    let whole = read_rblog_from(text.as_bytes(), &path).unwrap();
    // Damage the line of the 11th STEP's first OBS (or ODOM) line.
    let lines: Vec<&str> = text.lines().collect();
    let step = lines.iter().position(|l| l.starts_with("STEP 10")).unwrap();
    let mut damaged = lines.clone();
    damaged[step + 1] = "OBS 3 not-a-number 0.1";
    let damaged = damaged.join("\n") + "\n";
    let e = read_rblog_from(damaged.as_bytes(), &path).unwrap_err();
    assert_eq!(e.line(), Some(step as u64 + 2), "{e}");
    let (log, cut) = read_rblog_partial_from(damaged.as_bytes(), &path).unwrap();
    let cut = cut.unwrap();
    assert_eq!(cut.line, step as u64 + 2);
    assert!(cut.error.contains("small-seed1.rblog") && cut.error.contains("not-a-number"), "{cut}");
    assert_eq!(log.steps.len(), 10, "steps 0..=9 kept, the step in progress dropped");
    assert_eq!(log.steps, whole.steps[..10].to_vec());
    assert_eq!((log.noise, log.landmarks.len()), (whole.noise, whole.landmarks.len()));
    // A cut in the header stays an error; a whole log reads with no cut.
    let header = text.replacen("LANDMARK 1 ", "LANDMARK x ", 1);
    assert!(read_rblog_partial_from(header.as_bytes(), &path).is_err());
    let (again, none) = read_rblog_partial_from(text.as_bytes(), &path).unwrap();
    assert!(none.is_none() && again.steps.len() == whole.steps.len());
}
