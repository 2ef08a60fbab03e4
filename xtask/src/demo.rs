//! `cargo xtask demo`: the README's main job, needing no data. Simulates the `loop` world
//! (seed 1, 361-beam laser, calibrated odometry), runs EKF-SLAM with shape constraints and
//! JCBB on it, prints the summary and writes every output of `cargo xtask run` under
//! `target/segslam/demo/`.

use std::time::Instant;

use anyhow::Result;
use segslam_estimators::Registry;

use crate::report::workspace_target;
use crate::run::{Outputs, RunArgs, check_finished, execute, prepare, print_summary};

/// Runs `cargo xtask demo`.
pub(crate) fn run(registry: &Registry) -> Result<()> {
    let start = Instant::now();
    let mut args = RunArgs::sim("loop");
    args.seed = Some(1);
    let estimator = "ekf-shape";
    args.estimator = Some(estimator.into());
    let prepared = prepare(&args, registry)?;
    println!(
        "segslam demo: EKF-SLAM with wall segments (SPMap) on the simulated `loop` world, \
         {estimator} + JCBB"
    );
    for n in &prepared.notes {
        println!("{n}");
    }
    let out = workspace_target("demo");
    let outputs = Outputs {
        mcap: true,
        ros2_out: None,
        plots: true,
        progress: true,
        map_every: 20,
        max_scans: None,
        interruptible: false,
    };
    let finished = execute(prepared, outputs, &out)?;
    print_summary(&finished);
    println!(
        "\nOpen {} for the map, {} in Foxglove for the run. Demo wall time {:.1} s.",
        out.join("map.png").display(),
        out.join("run.mcap").display(),
        start.elapsed().as_secs_f64()
    );
    check_finished(&finished)
}
