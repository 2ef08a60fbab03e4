//! # segslam-benches
//!
//! Criterion micro-benchmarks of the segslam crates live in `benches/benches/*.rs`, one file
//! per crate, named `<crate>/<operation>/<size>`. Run them all with
//! `cargo bench -p segslam-benches`, or one group with e.g.
//! `cargo bench -p segslam-benches --bench geometry`.
//!
//! Whole-run figures (real-time factor, ms per step, accuracy) are not measured here but by
//! `cargo xtask` reports.
//!
//! This library holds the helpers the bench files share.

use criterion::Criterion;

/// A Criterion configured for this workspace: no plots (plotters would need a font, see
/// `../shared/STACK.md`), short but stable measurement by default, then the command line's
/// arguments (`--warm-up-time`, `--measurement-time`, a filter...), which override the defaults.
#[must_use]
pub fn criterion() -> Criterion {
    Criterion::default()
        .without_plots()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2))
        .configure_from_args()
}
