//! Fuzz target `ros2`: the property is in `segslam_fuzz_checks::ros2` (see that crate's docs).

#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = segslam_fuzz_checks::ros2(data);
});
