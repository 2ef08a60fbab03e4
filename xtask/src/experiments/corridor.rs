//! `cargo xtask experiment corridor`: the paper's Figs. 16-17. The robot drives the `corridor`
//! world to its far end and back; its heading variance should grow on the way out (nothing
//! it sees was mapped from a better pose) and shrink on the way back (it re-observes walls
//! mapped when it was more certain). A drop on the way out that no re-observation explains is
//! what the paper calls inconsistency; the figure plots the variance of every estimator
//! against the path.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use segslam_eval::loops::path_lengths;
use segslam_geometry::Pose2;
use segslam_pipeline::Registry;
use serde::{Deserialize, Serialize};

use super::quiet;
use crate::plot::{Figure, Panel, Series, write as write_figure};
use crate::report::{provenance, write_json};
use crate::run::{Outputs, RunArgs, execute_with, prepare};

/// One estimator's heading variance along the route.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Trace {
    /// Registered name.
    pub(crate) estimator: String,
    /// Path of the reference at each scan (m).
    pub(crate) path_m: Vec<f64>,
    /// Heading variance of the robot estimate at each scan (deg²).
    pub(crate) var_theta_deg2: Vec<f64>,
    /// Index of the turn (the scan farthest from the start).
    pub(crate) turn: usize,
    /// Heading variance at the turn and at the end (deg²).
    pub(crate) at_turn: f64,
    pub(crate) at_end: f64,
    /// Largest drop of the heading variance on the way out, as a fraction of the variance
    /// before it (0: it only grew), on the variance smoothed by a running median over
    /// [`MEDIAN_WINDOW`] scans (a single scan whose prediction is not yet corrected, at a
    /// door or a turn, is a spike, not a drop).
    pub(crate) largest_drop_out: f64,
    /// ANEES of the run.
    pub(crate) anees: Option<f64>,
}

/// The heading variance along the route of a run with a reference.
pub(crate) fn trace(
    estimator: &str,
    records: &[segslam_pipeline::StepRecord],
    anees: Option<f64>,
) -> Result<Trace> {
    let Some(reference) = records.iter().map(|r| r.reference).collect::<Option<Vec<Pose2>>>()
    else {
        bail!("the corridor run has no reference");
    };
    let path_m = path_lengths(&reference);
    let var: Vec<f64> =
        records.iter().map(|r| r.robot_cov[(2, 2)].to_degrees().to_degrees()).collect();
    let start = reference[0].translation();
    let turn = reference
        .iter()
        .enumerate()
        .max_by(|a, b| {
            (a.1.translation() - start).norm().total_cmp(&(b.1.translation() - start).norm())
        })
        .map_or(0, |(k, _)| k);
    // Largest relative drop on the way out: from the running maximum to a later value.
    let smooth = running_median(&var[..=turn], MEDIAN_WINDOW);
    let (mut peak, mut drop) = (0.0f64, 0.0f64);
    for &v in &smooth {
        peak = peak.max(v);
        if peak > 0.0 {
            drop = drop.max((peak - v) / peak);
        }
    }
    Ok(Trace {
        estimator: estimator.to_string(),
        at_turn: var[turn],
        at_end: var.last().copied().unwrap_or(0.0),
        path_m,
        var_theta_deg2: var,
        turn,
        largest_drop_out: drop,
        anees,
    })
}

/// Scans of the running median that smooths the variance before its drops are measured.
pub(crate) const MEDIAN_WINDOW: usize = 11;

/// The median of each centred window of `w` values (shorter at the ends).
fn running_median(v: &[f64], w: usize) -> Vec<f64> {
    let h = w / 2;
    (0..v.len())
        .map(|k| {
            let mut win: Vec<f64> = v[k.saturating_sub(h)..(k + h + 1).min(v.len())].to_vec();
            win.sort_by(f64::total_cmp);
            win[win.len() / 2]
        })
        .collect()
}

/// Runs the corridor experiment for `estimators` with `seed`; writes `fig17.png/.svg`,
/// `results.md` and `results.json` under `out`.
pub(crate) fn run(
    estimators: &[String],
    config: Option<&std::path::PathBuf>,
    seed: u64,
    out: &Path,
    registry: &Registry,
    command: &str,
) -> Result<()> {
    let mut traces = Vec::new();
    for e in estimators {
        let mut a = quiet(RunArgs::sim("corridor"), e, config);
        a.seed = Some(seed);
        let prepared = prepare(&a, registry)?;
        let outputs = Outputs {
            mcap: false,
            ros2_out: None,
            plots: true,
            progress: false,
            map_every: 0,
            max_scans: None,
            interruptible: false,
        };
        let finished = execute_with(prepared, outputs, &out.join(e), &mut [])?;
        let t = trace(e, &finished.records, finished.summary.anees)?;
        eprintln!(
            "corridor {e} seed {seed}: heading variance {:.2e} deg² at the turn, {:.2e} at the end, largest drop out {:.0} %",
            t.at_turn,
            t.at_end,
            100.0 * t.largest_drop_out
        );
        traces.push(t);
    }
    let series = traces
        .iter()
        .enumerate()
        .map(|(k, t)| {
            Series::line(&t.estimator, t.path_m.clone(), t.var_theta_deg2.clone()).colour(k)
        })
        .collect();
    let turn_m = traces.first().map_or(0.0, |t| t.path_m[t.turn]);
    let fig = Figure {
        name: "fig17".into(),
        title: format!(
            "Robot heading variance, corridor there and back (turn at {turn_m:.0} m), seed {seed}"
        ),
        rows: 1,
        cols: 1,
        panels: vec![Panel::new("", "path (m)", "heading variance (deg²)", series).log_y()],
        panel_size: Some((900, 520)),
    };
    write_figure(&fig, out)?;
    let mut md = String::from(
        "| estimator | heading variance at the turn, deg² | at the end, deg² | largest drop on the way out (median of 11 scans) | ANEES |\n|---|---|---|---|---|\n",
    );
    for t in &traces {
        let _ = writeln!(
            md,
            "| {} | {:.3e} | {:.3e} | {:.0} % | {} |",
            t.estimator,
            t.at_turn,
            t.at_end,
            100.0 * t.largest_drop_out,
            t.anees.map_or("–".into(), |a| format!("{a:.1}"))
        );
    }
    #[derive(Serialize)]
    struct Results<'a> {
        experiment: &'a str,
        command: &'a str,
        traces: &'a [Trace],
        provenance: crate::report::Provenance,
    }
    write_json(
        &out.join("results.json"),
        &Results {
            experiment: "corridor",
            command,
            traces: &traces,
            provenance: provenance("cargo xtask experiment"),
        },
    )?;
    let text = format!("<!-- {command} -->\n{md}");
    std::fs::write(out.join("results.md"), &text)
        .with_context(|| format!("writing {}", out.join("results.md").display()))?;
    println!("{md}");
    println!("wrote {} (fig17.png, fig17.svg, results.json)", out.join("results.md").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_median_removes_single_spikes_and_keeps_steps() {
        let mut v = vec![1.0; 30];
        v[10] = 50.0;
        for x in &mut v[20..] {
            *x = 0.5;
        }
        let m = running_median(&v, 5);
        assert!((m[10] - 1.0).abs() < 1e-12, "the spike is gone");
        assert!((m[25] - 0.5).abs() < 1e-12 && (m[5] - 1.0).abs() < 1e-12, "the step stays");
        assert_eq!(m.len(), v.len());
    }
}
