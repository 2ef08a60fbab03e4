//! `cargo xtask`'s tasks with `ekf-sequential` registered beside the built-ins:
//!
//! ```text
//! cargo run -p segslam-example-estimator --release -- run --sim loop --estimator ekf-sequential
//! cargo run -p segslam-example-estimator --release -- estimators
//! ```

fn main() -> anyhow::Result<()> {
    xtask::run_cli(segslam_example_estimator::registry()?, std::env::args_os())
}
