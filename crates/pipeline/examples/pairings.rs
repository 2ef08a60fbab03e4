//! Which map feature each observation paired with, step by step, on a simulated world: each
//! observation's wall line (the simulator's label), its length, the feature it paired with
//! and the wall line and step of the observation that created that feature. A wall line
//! mapped as two features, and the steps where an observation of it pairs with the other
//! one, show up here (`docs/results.md`, "The presets now").
//!
//! ```sh
//! cargo run --release -p segslam-pipeline --example pairings -- \
//!     loop 8 fixtures/configs/simulator-wide-gates.toml ekf 215 232
//! ```
//!
//! Arguments: world, seed, run configuration (TOML; `-` for the `simulator` preset),
//! estimator (registered name), first and last step to print.

use std::collections::HashMap;

use segslam_estimators::Registry;
use segslam_pipeline::{RunConfig, RunOptions, Slam, Source, StepView};
use segslam_sim::{LogConfig, simulate_log, worlds};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [world, seed, config, estimator, from, to] = args.as_slice() else {
        return Err("usage: pairings WORLD SEED CONFIG.toml|- ESTIMATOR FROM TO".into());
    };
    let (seed, from, to): (u64, usize, usize) = (seed.parse()?, from.parse()?, to.parse()?);
    let world = worlds::by_name(world)?;
    let log = simulate_log(&world, &LogConfig::standard(seed))?;
    let mut config = if config == "-" {
        RunConfig::simulator()
    } else {
        RunConfig::from_toml(&std::fs::read_to_string(config)?)?
    };
    // The configuration's EKF parameters, the estimator asked for.
    config.estimator = Registry::builtin().with_kind(&config.estimator, estimator)?;
    // Feature id -> (wall line of the observation that created it, step).
    let mut created: HashMap<u64, (Option<u64>, usize)> = HashMap::new();
    let mut hook = |v: &StepView<'_>| {
        let k = v.record.index;
        let Some(report) = v.report else { return Ok(()) };
        for (i, id) in &report.added {
            created.insert(id.0, (v.observations.get(*i).and_then(|o| o.id), k));
        }
        if (from..=to).contains(&k) {
            let nees = v.record.nees.map_or("–".into(), |n| format!("{n:.1}"));
            let mut line = format!("step {k} NEES {nees}:");
            for (i, o) in v.observations.iter().enumerate() {
                let length = o.extent.map_or(0.0, |(a, b)| (b - a).abs());
                let paired = report.paired.iter().find(|p| p.0 == i).map(|p| p.1.0);
                let what = match paired {
                    Some(f) => match created.get(&f) {
                        Some((wall, step)) => format!("f{f} (wall {wall:?}, step {step})"),
                        None => format!("f{f}"),
                    },
                    None if report.added.iter().any(|a| a.0 == i) => "added".into(),
                    None => "unpaired".into(),
                };
                line += &format!(" [wall {:?}, {length:.2} m -> {what}]", o.id);
            }
            println!("{line}");
        }
        Ok(())
    };
    let mut slam = Slam::new(config)?;
    slam.run(Source::simulated(log), &RunOptions::default(), &mut [&mut hook])?;
    Ok(())
}
