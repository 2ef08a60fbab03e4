//! Fuzz target `carmen_gzip`: the property is in `segslam_fuzz_checks::carmen_gzip` (see that crate's docs).

#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = segslam_fuzz_checks::carmen_gzip(data);
});
