//! `cargo xtask convert`: a CARMEN log (a dataset of the project or any log file) to a ROS 2
//! bag, or a ROS 2 bag back to a CARMEN log (`segslam_io::ros2::convert` says what each
//! direction keeps exactly).
//!
//! ```text
//! cargo xtask convert --dataset intel --out /tmp/intel-bag      # CARMEN -> bag folder
//! cargo xtask convert --input log.clf.gz --out /tmp/log-bag
//! cargo xtask convert --input /tmp/intel-bag --out /tmp/intel.clf   # bag -> CARMEN
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use segslam_io::carmen::{CarmenConfig, CarmenLog};
use segslam_io::datasets::{DATASETS, Dataset, data_root};
use segslam_io::ros2::{Ros2Bag, Ros2Log, Ros2LogConfig, bag_to_carmen, carmen_to_bag};

/// Arguments of `cargo xtask convert`.
#[derive(Debug, Args)]
pub(crate) struct ConvertArgs {
    /// A dataset under `SEGSLAM_DATA`, read with its preset (CARMEN -> bag).
    #[arg(long, conflicts_with = "input")]
    pub(crate) dataset: Option<String>,
    /// A CARMEN log (to a bag) or a ROS 2 bag: a folder, a `.db3` or a ROS 2 `.mcap` (to
    /// CARMEN).
    #[arg(long)]
    pub(crate) input: Option<PathBuf>,
    /// The bag folder to write (must not exist), or the CARMEN file (`.gz` to gzip).
    #[arg(long)]
    pub(crate) out: PathBuf,
}

fn is_bag(path: &std::path::Path) -> bool {
    let name = path.to_string_lossy();
    path.is_dir() || name.ends_with(".db3") || name.ends_with(".mcap")
}

/// Runs the task.
///
/// # Errors
/// No input, an input that cannot be read, or an output that cannot be written.
pub(crate) fn run(args: &ConvertArgs) -> Result<()> {
    let (conversion, what) = match (&args.dataset, &args.input) {
        (Some(name), _) => {
            let Some(root) = data_root() else {
                bail!("--dataset {name}: SEGSLAM_DATA is unset");
            };
            let d = Dataset::open(&root, name).with_context(|| {
                let known: Vec<&str> = DATASETS.iter().map(|d| d.name).collect();
                format!("opening dataset `{name}` under {} (known: {known:?})", root.display())
            })?;
            (carmen_to_bag(&d.log, &args.out)?, format!("dataset {name} -> bag"))
        }
        (None, Some(input)) if is_bag(input) => {
            let bag = Ros2Bag::open(input)?;
            let log = Ros2Log::from_bag(&bag, &Ros2LogConfig::default())?;
            (bag_to_carmen(&log, &args.out)?, format!("bag {} -> CARMEN", input.display()))
        }
        (None, Some(input)) => {
            let log = CarmenLog::load(input, CarmenConfig::default())?;
            (carmen_to_bag(&log, &args.out)?, format!("CARMEN {} -> bag", input.display()))
        }
        (None, None) => bail!("give --dataset NAME or --input PATH"),
    };
    println!(
        "{what}: {} scans, {} odometry messages, {} static transforms into {}",
        conversion.scans,
        conversion.odometry,
        conversion.static_transforms,
        args.out.display()
    );
    for n in &conversion.notes {
        println!("  {n}");
    }
    Ok(())
}
