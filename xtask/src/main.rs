//! `cargo xtask`: the task runner with the built-in estimators (see the `xtask` library).

fn main() -> anyhow::Result<()> {
    xtask::run_cli(segslam_estimators::Registry::builtin(), std::env::args_os())
}
