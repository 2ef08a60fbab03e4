//! `cargo xtask eval`: the relations metric of Kümmerle et al. 2009 on a TUM trajectory (and
//! optionally the absolute trajectory error against a reference trajectory), or the
//! dead-reckoning baseline of every dataset under `$SEGSLAM_DATA`.
//!
//! ```text
//! cargo xtask eval --trajectory run.tum --relations intel.relations [--out report.json]
//! cargo xtask eval --trajectory run.tum --reference truth.tum [--align se2]
//! cargo xtask eval --dead-reckoning [--dataset intel ...] [--out-dir target/eval/dead-reckoning]
//! ```
//!
//! Every report is printed and written as JSON with the host, the git revision and the time.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use segslam_eval::{
    AteAlignment, AteConfig, AteReport, RelationsConfig, RelationsReport, StampedPose,
    absolute_trajectory_error, evaluate_relations, relation_residuals,
};
use segslam_io::datasets::{DATASETS, Dataset, DatasetRole, data_root};
use segslam_io::relations::read_relations;
use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig};
use segslam_io::tum::{read_tum, write_tum};
use serde::Serialize;

use crate::report::{Provenance, provenance, write_json};

/// Alignment of an ATE evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Align {
    /// The two trajectories share a frame.
    None,
    /// Align the first poses.
    First,
    /// Least-squares SE(2) fit.
    Se2,
}

/// Arguments of `cargo xtask eval`.
#[derive(Debug, Args)]
pub(crate) struct EvalArgs {
    /// The estimated trajectory (TUM: `t x y z qx qy qz qw`), poses at the scan timestamps.
    #[arg(long, value_name = "FILE.tum")]
    trajectory: Option<PathBuf>,
    /// A relations file (Kümmerle et al. 2009: `t1 t2 x y z roll pitch yaw`).
    #[arg(long, value_name = "FILE")]
    relations: Option<PathBuf>,
    /// A reference trajectory (TUM) for the absolute trajectory error.
    #[arg(long, value_name = "FILE.tum")]
    reference: Option<PathBuf>,
    /// Alignment for the absolute trajectory error.
    #[arg(long, value_enum, default_value = "se2")]
    align: Align,
    /// Largest time difference (s) between a relation (or reference) timestamp and a pose.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// Where to write the JSON report (default: beside the trajectory, `<name>.eval.json`).
    #[arg(long, value_name = "FILE.json")]
    out: Option<PathBuf>,
    /// Evaluate the raw odometry of every dataset under `$SEGSLAM_DATA` (or of `--dataset`)
    /// against its relations, and print the Markdown table of docs/datasets.md.
    #[arg(long, conflicts_with_all = ["trajectory", "relations", "reference"])]
    dead_reckoning: bool,
    /// With `--dead-reckoning`: only these datasets.
    #[arg(long, value_name = "NAME")]
    dataset: Vec<String>,
    /// With `--dead-reckoning`: where the trajectories and reports go.
    #[arg(long, value_name = "DIR", default_value = "target/eval/dead-reckoning")]
    out_dir: PathBuf,
}

#[derive(Debug, Serialize)]
struct TrajectoryReport {
    provenance: Provenance,
    trajectory: PathBuf,
    num_poses: usize,
    relations_file: Option<PathBuf>,
    relations: Option<RelationsReport>,
    reference_file: Option<PathBuf>,
    ate: Option<AteReport>,
}

fn print_ate(ate: &AteReport) {
    println!(
        "ATE ({:?} alignment): {} of {} poses matched; translational RMSE {:.4} m (mean {:.4} ± {:.4}, max {:.4}); rotational RMSE {:.4} deg (max {:.4})",
        ate.alignment,
        ate.matched,
        ate.num_estimated,
        ate.translational_rmse,
        ate.translational.mean,
        ate.translational.std,
        ate.translational.max,
        ate.rotational_rmse_deg,
        ate.rotational_deg.max
    );
}

/// Runs `cargo xtask eval`.
pub(crate) fn run(args: &EvalArgs) -> Result<()> {
    if args.dead_reckoning {
        return dead_reckoning(args);
    }
    let Some(trajectory_path) = &args.trajectory else {
        bail!(
            "give --trajectory FILE.tum with --relations FILE and/or --reference FILE.tum, \
             or --dead-reckoning (see `cargo xtask eval --help`)"
        );
    };
    if args.relations.is_none() && args.reference.is_none() {
        bail!(
            "give --relations FILE and/or --reference FILE.tum to evaluate the trajectory against"
        );
    }
    let trajectory = read_tum(trajectory_path)?;
    println!("trajectory {}: {} poses", trajectory_path.display(), trajectory.len());
    let relations = match &args.relations {
        Some(path) => {
            let rel = read_relations(path)?;
            let report = evaluate_relations(
                &trajectory,
                &rel,
                &RelationsConfig { tolerance: args.tolerance },
            )
            .with_context(|| format!("evaluating against {}", path.display()))?;
            print!("{report}");
            Some(report)
        }
        None => None,
    };
    let ate = match &args.reference {
        Some(path) => {
            let reference = read_tum(path)?;
            let alignment = match args.align {
                Align::None => AteAlignment::None,
                Align::First => AteAlignment::FirstPose,
                Align::Se2 => AteAlignment::Se2,
            };
            let ate = absolute_trajectory_error(
                &trajectory,
                &reference,
                &AteConfig { tolerance: args.tolerance, alignment },
            )
            .with_context(|| format!("comparing with {}", path.display()))?;
            print_ate(&ate);
            Some(ate)
        }
        None => None,
    };
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = trajectory_path.file_stem().map(|s| s.to_string_lossy().into_owned());
        trajectory_path.with_file_name(format!("{}.eval.json", stem.unwrap_or_default()))
    });
    let report = TrajectoryReport {
        provenance: provenance("cargo xtask eval"),
        trajectory: trajectory_path.clone(),
        num_poses: trajectory.len(),
        relations_file: args.relations.clone(),
        relations,
        reference_file: args.reference.clone(),
        ate,
    };
    write_json(&out, &report)?;
    println!("wrote {}", out.display());
    Ok(())
}

#[derive(Debug, Serialize)]
struct DatasetRow {
    dataset: String,
    role: Option<DatasetRole>,
    scans: usize,
    odometry_lines: usize,
    trajectory: PathBuf,
    relations: usize,
    matched: usize,
    unmatched: usize,
    report: Option<RelationsReport>,
    note: Option<String>,
}

#[derive(Debug, Serialize)]
struct DeadReckoningReport {
    provenance: Provenance,
    data_root: PathBuf,
    tolerance: f64,
    datasets: Vec<DatasetRow>,
    belgioioso_synthetic_odometry: Option<AteReport>,
}

fn dead_reckoning(args: &EvalArgs) -> Result<()> {
    let Some(root) = data_root() else {
        bail!("SEGSLAM_DATA is unset: set it to the folder holding the dataset folders");
    };
    let names: Vec<String> = if args.dataset.is_empty() {
        DATASETS.iter().map(|d| d.name.to_string()).collect()
    } else {
        args.dataset.clone()
    };
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("creating {}", args.out_dir.display()))?;
    let config = RelationsConfig { tolerance: args.tolerance };
    let mut rows = Vec::new();
    let mut belgioioso = None;
    for name in &names {
        let d = Dataset::open(&root, name)?;
        let trajectory: Vec<StampedPose> = d.log.dead_reckoning();
        let tum = args.out_dir.join(format!("{name}.dead-reckoning.tum"));
        write_tum(&tum, &trajectory)?;
        let mut row = DatasetRow {
            dataset: name.clone(),
            role: d.spec.map(|s| s.role),
            scans: d.log.num_scans(),
            odometry_lines: d.log.num_odometry(),
            trajectory: tum,
            relations: 0,
            matched: 0,
            unmatched: 0,
            report: None,
            note: None,
        };
        match &d.relations {
            Some(rel) => {
                let (res, unmatched) = relation_residuals(&trajectory, rel, &config)?;
                row.relations = rel.len();
                row.matched = res.len();
                row.unmatched = unmatched;
                if res.is_empty() {
                    row.note = Some(if d.relations_matchable() {
                        "no relation matched".into()
                    } else {
                        "synthetic timestamps: the relations cannot be matched".into()
                    });
                } else {
                    row.report = Some(segslam_eval::report_from_residuals(
                        &res,
                        rel.len(),
                        unmatched,
                        config.tolerance,
                    ));
                }
            }
            None => row.note = Some("no relations file".into()),
        }
        if name == "belgioioso" {
            let synth = SyntheticOdometry::from_log(&d.log, &SyntheticOdometryConfig::default())?;
            let ate = absolute_trajectory_error(
                &synth.odometry_trajectory(),
                &synth.reference_trajectory(),
                &AteConfig { tolerance: args.tolerance, alignment: AteAlignment::None },
            )?;
            row.note = Some(format!(
                "no relations; synthetic odometry (seed 0; 5 % of distance, 1 % lateral, 2°/m \
                 and 2 % of rotation) against the corrected poses: ATE RMSE {:.3} m, {:.2} deg",
                ate.translational_rmse, ate.rotational_rmse_deg
            ));
            belgioioso = Some(ate);
        }
        rows.push(row);
    }
    println!(
        "Dead reckoning (raw odometry at the scan timestamps) against the relations of \
         Kümmerle et al. 2009; tolerance {} s.\n",
        args.tolerance
    );
    println!(
        "| dataset | relations matched | \\|t(e)\\| (m) | max (m) | t(e)² (m²) | \\|rot(e)\\| (deg) | max (deg) | rot(e)² (deg²) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        match &r.report {
            Some(rep) => println!(
                "| {} | {} / {} | {:.3} ± {:.3} | {:.3} | {:.3} ± {:.3} | {:.2} ± {:.2} | {:.2} | {:.1} ± {:.1} |",
                r.dataset,
                rep.matched,
                rep.num_relations,
                rep.translational.mean,
                rep.translational.std,
                rep.translational.max,
                rep.translational_squared.mean,
                rep.translational_squared.std,
                rep.rotational_deg.mean,
                rep.rotational_deg.std,
                rep.rotational_deg.max,
                rep.rotational_squared_deg2.mean,
                rep.rotational_squared_deg2.std,
            ),
            None => println!(
                "| {} | {} / {} | – | – | – | – | – | – |",
                r.dataset, r.matched, r.relations
            ),
        }
    }
    for r in rows.iter().filter(|r| r.note.is_some()) {
        println!("\n{}: {}", r.dataset, r.note.as_deref().unwrap_or_default());
    }
    if let Some(ate) = &belgioioso {
        print_ate(ate);
    }
    let out = args.out.clone().unwrap_or_else(|| args.out_dir.join("report.json"));
    let report = DeadReckoningReport {
        provenance: provenance("cargo xtask eval"),
        data_root: root,
        tolerance: args.tolerance,
        datasets: rows,
        belgioioso_synthetic_odometry: belgioioso,
    };
    write_json(&out, &report)?;
    println!("\nwrote {} (and the dead-reckoning trajectories beside it)", out.display());
    Ok(())
}
