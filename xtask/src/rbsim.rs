//! `cargo xtask rbsim`: simulate a range-bearing point-landmark run and write it as an
//! rb-log (`segslam_io::rblog`); `cargo xtask run --input FILE.rblog` runs one through the
//! same SLAM loop as every other log ([`segslam_pipeline::Source::rblog`]).
//!
//! ```text
//! cargo xtask rbsim --out target/segslam/rb/standard.rblog [--seed 1] [--laps 2] [--landmarks 200]
//! cargo xtask run --input target/segslam/rb/standard.rblog --estimator ekf [--assoc known|nn|jcbb]
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use segslam_io::rblog::{RbLog, RbNoise, RbObservation, RbStep, write_rblog};
use segslam_sim::rblog::{RbSimConfig, RbSimRun, simulate_rb};

/// Arguments of `cargo xtask rbsim`.
#[derive(Debug, Args)]
pub(crate) struct RbSimArgs {
    /// The rb-log to write.
    #[arg(long, value_name = "FILE.rblog")]
    pub(crate) out: PathBuf,
    /// Seed (the same seed gives the same bytes).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Laps of the rectangle (default: the standard preset's 2).
    #[arg(long)]
    pub(crate) laps: Option<usize>,
    /// Number of landmarks (default: the standard preset's 200).
    #[arg(long)]
    pub(crate) landmarks: Option<usize>,
}

/// The rb-log of a simulated run: `NOISE`, the true landmarks, and per step the measured
/// odometry, the observations and the truth.
pub(crate) fn to_rblog(run: &RbSimRun) -> RbLog {
    let c = &run.config;
    RbLog {
        noise: Some(RbNoise { odometry: c.odometry_sd, range: c.range_sd, bearing: c.bearing_sd }),
        landmarks: run.landmarks.iter().enumerate().map(|(i, p)| (i as u64, *p)).collect(),
        steps: run
            .steps
            .iter()
            .map(|s| RbStep {
                odometry: Some(s.odometry),
                observations: s
                    .observations
                    .iter()
                    .map(|o| RbObservation { id: o.id, range: o.range, bearing: o.bearing })
                    .collect(),
                truth: Some(s.truth),
            })
            .collect(),
    }
}

/// The simulation configuration the arguments ask for.
pub(crate) fn sim_config(args: &RbSimArgs) -> RbSimConfig {
    let mut c = RbSimConfig::standard(args.seed);
    if let Some(l) = args.laps {
        c.laps = l;
    }
    if let Some(n) = args.landmarks {
        c.landmarks = n;
    }
    c
}

/// Runs `cargo xtask rbsim`.
pub(crate) fn sim(args: &RbSimArgs) -> Result<()> {
    let run = simulate_rb(&sim_config(args))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_rblog(&args.out, &to_rblog(&run))?;
    println!(
        "wrote {}: {} steps, {} landmarks ({} seen), {:.2} observations a step",
        args.out.display(),
        run.steps.len(),
        run.landmarks.len(),
        run.landmarks_seen(),
        run.mean_observations()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/rb/small-seed1.rblog")
    }

    /// The fixture's configuration: one lap of the standard field with 60 landmarks.
    fn fixture_args(out: PathBuf) -> RbSimArgs {
        RbSimArgs { out, seed: 1, laps: Some(1), landmarks: Some(60) }
    }

    #[test]
    fn the_fixture_is_what_the_simulator_writes() {
        // Regenerate with `cargo xtask rbsim --out fixtures/rb/small-seed1.rblog --laps 1
        // --landmarks 60`.
        let dir = std::env::temp_dir().join(format!("segslam-rbsim-{}", std::process::id()));
        let path = dir.join("small.rblog");
        sim(&fixture_args(path.clone())).expect("writes");
        let written = std::fs::read(&path).expect("read back");
        let fixture = std::fs::read(fixture()).expect("fixture present");
        assert!(written == fixture, "the simulator no longer writes the fixture's bytes");
        std::fs::remove_dir_all(&dir).ok();
    }
}
