//! # xtask
//!
//! The task runner of the segslam workspace (`cargo xtask <task>`, always in release mode,
//! see `.cargo/config.toml`). A thin command-line layer over the library crates: flags,
//! progress bars and files; no algorithm lives here.
//!
//! `cargo xtask` with no arguments lists the tasks and says which are built.
//!
//! The command line is also a library function, [`run_cli`], that takes the estimator
//! [`Registry`](segslam_estimators::Registry): a crate that registers estimators of its own
//! runs `run`, `experiment` and the rest of the tasks on them with a three-line binary
//! (`segslam-example-estimator` shows it), without editing segslam:
//!
//! ```no_run
//! fn main() -> anyhow::Result<()> {
//!     let registry = segslam_estimators::Registry::builtin(); // .with(my_registration())?
//!     xtask::run_cli(registry, std::env::args_os())
//! }
//! ```

mod cli;
mod compare;
mod convert;
mod demo;
mod estimators;
mod eval;
mod experiments;
mod fuzz;
mod mapplot;
mod matrix;
mod plot;
mod rbsim;
mod report;
mod reproduce;
mod run;
mod sim;
mod soak;

pub use cli::run_cli;
