//! The matrix report: every cell of a folder read back and turned into tables
//! (`report.md`, `report.json`) and figures (`figures/`). The report depends on the cells
//! alone, so a matrix run in shards and merged gives the report of one run; the numbers that
//! come from timings sit under `timings` keys in `report.json` (skipped by
//! `cargo xtask compare`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use segslam_eval::nees::median;
use segslam_pipeline::Registry;
use serde::{Deserialize, Serialize};

use super::cell::{CellResult, SourceSpec};
use super::plots;
use crate::experiments::monte_carlo_nees;
use crate::report::{Provenance, provenance, write_json};

/// What one invocation of `cargo xtask matrix` did (`runs/matrix-run*.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct RunNote {
    /// The command line.
    pub(crate) command: String,
    /// Cells of the whole matrix.
    pub(crate) cells: usize,
    /// Cells this invocation ran.
    pub(crate) ran: usize,
    /// Cells skipped as done (`--resume`).
    pub(crate) skipped: usize,
    /// Jobs.
    pub(crate) jobs: usize,
    /// The shard, if one.
    pub(crate) shard: Option<(usize, usize)>,
    /// Wall time (s).
    pub(crate) wall_s: f64,
    /// What was left out and why.
    pub(crate) notes: Vec<String>,
}

/// Table 1's timing columns.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Table1Timing {
    /// Median processing time (s): the sum of the step times.
    pub(crate) processing_s: f64,
    /// Every run processed in less time than the log lasts.
    pub(crate) real_time: bool,
}

/// One row of Table 1 (the paper's columns; robot aside).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Table1Row {
    pub(crate) source: String,
    pub(crate) distance_m: f64,
    pub(crate) exploration_s: f64,
    /// Revisits of the reference (none without a reference).
    pub(crate) loops: Option<usize>,
    pub(crate) estimator: String,
    pub(crate) shape_constraints: bool,
    /// Median features at the end.
    pub(crate) features: f64,
    pub(crate) runs: usize,
    pub(crate) timings: Table1Timing,
}

/// One row of the consistency table.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct ConsistencyRow {
    pub(crate) source: String,
    pub(crate) estimator: String,
    pub(crate) runs: usize,
    /// Median of the per-run ANEES.
    pub(crate) anees_run_median: Option<f64>,
    /// Mean over the steps of the Monte Carlo ANEES (runs of one length, two or more).
    pub(crate) mc_anees: Option<f64>,
    /// Its 95 % band.
    pub(crate) band: Option<(f64, f64)>,
    /// Fraction of the steps whose Monte Carlo ANEES is inside the band.
    pub(crate) inside: Option<f64>,
    /// The Monte Carlo ANEES per step (for the figure; not in the markdown).
    #[serde(skip)]
    pub(crate) series: Vec<f64>,
}

/// One row of the accuracy table.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct AccuracyRow {
    pub(crate) source: String,
    pub(crate) estimator: String,
    pub(crate) runs: usize,
    /// ATE RMSE (m): median, minimum, maximum.
    pub(crate) ate: Option<(f64, f64, f64)>,
    pub(crate) odometry_ate: Option<f64>,
    /// Relations error: translation mean and std (m), rotation mean (deg).
    pub(crate) relations: Option<(f64, f64, f64)>,
    /// Dead reckoning on the same relations: translation (m), rotation (deg).
    pub(crate) dead_reckoning: Option<(f64, f64)>,
    /// Pairings with another wall line (simulated).
    pub(crate) wrong_pairings: Option<usize>,
    /// Runs that stopped early or lost covariance health.
    pub(crate) unhealthy: usize,
}

/// One row of the loops table.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LoopsRow {
    pub(crate) source: String,
    pub(crate) estimator: String,
    pub(crate) runs: usize,
    /// Per loop (in the order of the route): runs that closed it.
    pub(crate) closed: Vec<usize>,
}

/// One estimator's Fig. 17 numbers.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Fig17Row {
    pub(crate) estimator: String,
    pub(crate) seed: Option<u64>,
    pub(crate) at_turn_deg2: f64,
    pub(crate) at_end_deg2: f64,
    pub(crate) largest_drop_out: f64,
}

/// One estimator's step time against the state dimension.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct CostRow {
    pub(crate) estimator: String,
    /// `(state dim, features, step ms)` per band, pooled over the estimator's cells.
    pub(crate) points: Vec<(f64, f64, f64)>,
    /// Fitted exponent of `step ms ~ state_dim^b` over the bands above [`FIT_FROM`].
    pub(crate) exponent: Option<f64>,
    /// The largest state dimension reached.
    pub(crate) max_state_dim: f64,
}

/// The smallest state dimension of the bands the exponent is fitted on (below it, the
/// extraction's constant cost hides the filter's).
pub(crate) const FIT_FROM: f64 = 64.0;

/// `report.json`.
#[derive(Debug, Serialize)]
struct Report<'a> {
    command: &'a str,
    cells: usize,
    failed: Vec<(String, String)>,
    sources: Vec<String>,
    estimators: Vec<String>,
    table1: &'a [Table1Row],
    consistency: &'a [ConsistencyRow],
    accuracy: &'a [AccuracyRow],
    loops: &'a [LoopsRow],
    fig17: &'a [Fig17Row],
    timings: Timings<'a>,
    provenance: Provenance,
}

/// The numbers that come from timings.
#[derive(Debug, Serialize)]
struct Timings<'a> {
    cost: &'a [CostRow],
    runs: &'a [RunNote],
}

/// Every cell under `dir/cells`, sorted by source and key.
pub(crate) fn read_cells(dir: &Path) -> Result<Vec<CellResult>> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
        let entries =
            std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
        for e in entries {
            let p = e.with_context(|| format!("reading {}", dir.display()))?.path();
            if p.is_dir() {
                walk(&p, out)?;
            } else if p.extension().is_some_and(|x| x == "json") {
                out.push(p);
            }
        }
        Ok(())
    }
    let root = dir.join("cells");
    if !root.is_dir() {
        bail!("{}: no cells/ folder (is it a matrix folder?)", dir.display());
    }
    let mut files = Vec::new();
    walk(&root, &mut files)?;
    let mut cells = Vec::new();
    for f in files {
        let text =
            std::fs::read_to_string(&f).with_context(|| format!("reading {}", f.display()))?;
        let cell: CellResult = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a matrix cell", f.display()))?;
        cells.push(cell);
    }
    cells.sort_by(|a, b| (&a.spec, &a.key).cmp(&(&b.spec, &b.key)));
    Ok(cells)
}

fn med(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| median(values))
}

fn spread(values: &[f64]) -> Option<(f64, f64, f64)> {
    let m = med(values)?;
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((m, lo, hi))
}

/// The Monte Carlo ANEES per step of two or more runs, and its 95 % band
/// ([`monte_carlo_nees`]).
fn monte_carlo(cells: &[&CellResult]) -> Option<(Vec<f64>, (f64, f64))> {
    if cells.len() < 2 {
        return None;
    }
    let nees: Vec<&[Option<f64>]> = cells.iter().map(|c| c.nees.as_slice()).collect();
    let mc = monte_carlo_nees(&nees)?;
    Some((mc.anees, (mc.anees_band.lower, mc.anees_band.upper)))
}

/// The estimators in the registry's order, then any other names alphabetically.
fn estimator_order(cells: &[CellResult], registry: &Registry) -> Vec<String> {
    let mut names: Vec<String> = registry
        .names()
        .iter()
        .filter(|n| cells.iter().any(|c| c.key.estimator == **n))
        .map(|n| (*n).to_string())
        .collect();
    let mut others: Vec<String> =
        cells.iter().map(|c| c.key.estimator.clone()).filter(|e| !names.contains(e)).collect();
    others.sort();
    others.dedup();
    names.extend(others);
    names
}

/// `m′s″` (tenths of a second under ten seconds).
pub(crate) fn minutes(s: f64) -> String {
    if !s.is_finite() {
        return "–".into();
    }
    if s < 10.0 {
        return format!("{s:.1}″");
    }
    let t = s.round() as u64;
    let (h, m, sec) = (t / 3600, (t / 60) % 60, t % 60);
    if h > 0 {
        format!("{h}h{m}′{sec:02}″")
    } else if m > 0 {
        format!("{m}′{sec:02}″")
    } else {
        format!("{sec}″")
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}

/// The tables of one folder's cells.
pub(crate) struct Tables {
    pub(crate) sources: Vec<(SourceSpec, String)>,
    pub(crate) estimators: Vec<String>,
    pub(crate) table1: Vec<Table1Row>,
    pub(crate) consistency: Vec<ConsistencyRow>,
    pub(crate) accuracy: Vec<AccuracyRow>,
    pub(crate) loops: Vec<LoopsRow>,
    pub(crate) fig17: Vec<Fig17Row>,
    pub(crate) cost: Vec<CostRow>,
}

/// Builds every table from the cells that ran (failed ones aside).
pub(crate) fn tables(cells: &[CellResult], registry: &Registry) -> Tables {
    let ok: Vec<&CellResult> = cells.iter().filter(|c| c.summary.is_some()).collect();
    let mut sources: Vec<(SourceSpec, String)> = Vec::new();
    for c in &ok {
        if !sources.iter().any(|(s, _)| *s == c.spec) {
            sources.push((c.spec.clone(), c.key.source.clone()));
        }
    }
    let estimators = estimator_order(cells, registry);
    let mut t = Tables {
        sources: sources.clone(),
        estimators: estimators.clone(),
        table1: Vec::new(),
        consistency: Vec::new(),
        accuracy: Vec::new(),
        loops: Vec::new(),
        fig17: Vec::new(),
        cost: Vec::new(),
    };
    for (spec, source) in &sources {
        for e in &estimators {
            let sel: Vec<&CellResult> =
                ok.iter().copied().filter(|c| c.spec == *spec && c.key.estimator == *e).collect();
            if sel.is_empty() {
                continue;
            }
            let sum = |f: &dyn Fn(&segslam_pipeline::RunSummary) -> Option<f64>| -> Vec<f64> {
                sel.iter().filter_map(|c| c.summary.as_ref().and_then(f)).collect()
            };
            let has_reference = sel.iter().any(|c| c.nees.iter().any(Option::is_some))
                || sum(&|s| s.ate_rmse).len() == sel.len();
            t.table1.push(Table1Row {
                source: source.clone(),
                distance_m: med(&sum(&|s| Some(s.odometry_path_m))).unwrap_or(f64::NAN),
                exploration_s: med(&sum(&|s| Some(s.log_duration_s))).unwrap_or(f64::NAN),
                loops: has_reference
                    .then(|| sel.iter().map(|c| c.closures.len()).max().unwrap_or(0)),
                estimator: e.clone(),
                shape_constraints: sel[0].shape_constraints,
                features: med(&sum(&|s| Some(s.features as f64))).unwrap_or(f64::NAN),
                runs: sel.len(),
                timings: Table1Timing {
                    processing_s: med(&sum(&|s| Some(s.slam_s))).unwrap_or(f64::NAN),
                    real_time: sel
                        .iter()
                        .filter_map(|c| c.summary.as_ref())
                        .all(|s| s.slam_s <= s.log_duration_s),
                },
            });
            let mc = monte_carlo(&sel);
            let anees = sum(&|s| s.anees);
            if !anees.is_empty() {
                let (series, band) = mc.map_or((Vec::new(), None), |(s, b)| (s, Some(b)));
                let inside = band.map(|(lo, hi)| {
                    series.iter().filter(|a| **a >= lo && **a <= hi).count() as f64
                        / series.len() as f64
                });
                t.consistency.push(ConsistencyRow {
                    source: source.clone(),
                    estimator: e.clone(),
                    runs: sel.len(),
                    anees_run_median: med(&anees),
                    mc_anees: (!series.is_empty())
                        .then(|| series.iter().sum::<f64>() / series.len() as f64),
                    band,
                    inside,
                    series,
                });
            }
            let rel: Vec<(f64, f64, f64)> = sel
                .iter()
                .filter_map(|c| c.summary.as_ref()?.relations.as_ref())
                .map(|r| (r.trans_mean, r.trans_std, r.rot_mean_deg))
                .collect();
            let dr: Vec<(f64, f64)> = sel
                .iter()
                .filter_map(|c| c.summary.as_ref()?.relations_odometry.as_ref())
                .map(|r| (r.trans_mean, r.rot_mean_deg))
                .collect();
            let mid = |v: Vec<f64>| med(&v).unwrap_or(f64::NAN);
            t.accuracy.push(AccuracyRow {
                source: source.clone(),
                estimator: e.clone(),
                runs: sel.len(),
                ate: spread(&sum(&|s| s.ate_rmse)),
                odometry_ate: med(&sum(&|s| s.odometry_ate_rmse)),
                relations: (!rel.is_empty()).then(|| {
                    (
                        mid(rel.iter().map(|r| r.0).collect()),
                        mid(rel.iter().map(|r| r.1).collect()),
                        mid(rel.iter().map(|r| r.2).collect()),
                    )
                }),
                dead_reckoning: (!dr.is_empty()).then(|| {
                    (mid(dr.iter().map(|r| r.0).collect()), mid(dr.iter().map(|r| r.1).collect()))
                }),
                wrong_pairings: spec.simulated().then(|| {
                    sel.iter()
                        .filter_map(|c| c.summary.as_ref()?.pairings.as_ref())
                        .map(|p| p.mismatched)
                        .sum()
                }),
                unhealthy: sel
                    .iter()
                    .filter_map(|c| c.summary.as_ref())
                    .filter(|s| {
                        s.stopped.is_some()
                            || s.covariance_health.as_ref().is_some_and(|h| !h.healthy)
                    })
                    .count(),
            });
            let n_loops = sel.iter().map(|c| c.closures.len()).max().unwrap_or(0);
            if n_loops > 0 {
                t.loops.push(LoopsRow {
                    source: source.clone(),
                    estimator: e.clone(),
                    runs: sel.len(),
                    closed: (0..n_loops)
                        .map(|k| {
                            sel.iter()
                                .filter(|c| c.closures.get(k).is_some_and(|l| l.closed))
                                .count()
                        })
                        .collect(),
                });
            }
            if let Some(first) = sel.iter().find(|c| c.heading.is_some())
                && let Some(h) = &first.heading
            {
                t.fig17.push(Fig17Row {
                    estimator: e.clone(),
                    seed: first.key.seed,
                    at_turn_deg2: h.at_turn,
                    at_end_deg2: h.at_end,
                    largest_drop_out: h.largest_drop_out,
                });
            }
        }
    }
    for e in &estimators {
        t.cost.extend(cost_row(e, &ok));
    }
    t
}

/// The estimator's step-time bands pooled over its cells: per band (a quarter octave of the
/// state dimension), the medians of the cells' medians; the exponent fitted by least squares
/// on the logarithms over the bands from [`FIT_FROM`].
fn cost_row(estimator: &str, cells: &[&CellResult]) -> Option<CostRow> {
    let mut bands: BTreeMap<i64, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for c in cells.iter().filter(|c| c.key.estimator == estimator) {
        for b in &c.cost {
            let band = (b.state_dim.log2() * 4.0).floor() as i64;
            bands.entry(band).or_default().push((b.state_dim, b.features, b.step_ms));
        }
    }
    if bands.is_empty() {
        return None;
    }
    let points: Vec<(f64, f64, f64)> = bands
        .values()
        .map(|v| {
            let m = |f: fn(&(f64, f64, f64)) -> f64| median(&v.iter().map(f).collect::<Vec<_>>());
            (m(|p| p.0), m(|p| p.1), m(|p| p.2))
        })
        .collect();
    let fit: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.0 >= FIT_FROM && p.2 > 0.0)
        .map(|p| (p.0.ln(), p.2.ln()))
        .collect();
    let exponent = (fit.len() >= 3).then(|| {
        let n = fit.len() as f64;
        let (mx, my) =
            (fit.iter().map(|p| p.0).sum::<f64>() / n, fit.iter().map(|p| p.1).sum::<f64>() / n);
        let sxy: f64 = fit.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        let sxx: f64 = fit.iter().map(|p| (p.0 - mx).powi(2)).sum();
        sxy / sxx
    });
    let max_state_dim = points.iter().map(|p| p.0).fold(0.0, f64::max);
    Some(CostRow { estimator: estimator.to_string(), points, exponent, max_state_dim })
}

/// The summary: one row per estimator, one column per source; simulated and seeded sources
/// give the median ATE, the Monte Carlo ANEES and the loops closed, the real logs their
/// relations error (with dead reckoning's as the last row).
fn summary_tables(t: &Tables) -> String {
    let mut md = String::new();
    let seeded: Vec<&String> = t
        .sources
        .iter()
        .filter(|(s, _)| !matches!(s, SourceSpec::Dataset { .. }))
        .map(|s| &s.1)
        .collect();
    if !seeded.is_empty() {
        md.push_str(
            "\n## Summary: simulated worlds and Belgioioso\n\nPer cell: median ATE (m) · \
             Monte Carlo ANEES (the 95 % band is about 2-4 for 10 runs) · loops closed over \
             all runs and loops.\n\n| estimator |",
        );
        for s in &seeded {
            let _ = write!(md, " {s} |");
        }
        md.push_str("\n|---|");
        md.push_str(&"---|".repeat(seeded.len()));
        md.push('\n');
        for e in &t.estimators {
            let _ = write!(md, "| {e} |");
            for s in &seeded {
                let ate = t
                    .accuracy
                    .iter()
                    .find(|r| &r.source == *s && &r.estimator == e)
                    .and_then(|r| r.ate)
                    .map_or("–".into(), |a| format!("{:.3}", a.0));
                let mc = t
                    .consistency
                    .iter()
                    .find(|r| &r.source == *s && &r.estimator == e)
                    .and_then(|r| r.mc_anees)
                    .map_or("–".into(), |a| format!("{a:.1}"));
                let loops = t
                    .loops
                    .iter()
                    .find(|r| &r.source == *s && &r.estimator == e)
                    .map_or("–".into(), |r| {
                        format!("{}/{}", r.closed.iter().sum::<usize>(), r.runs * r.closed.len())
                    });
                let _ = write!(md, " {ate} · {mc} · {loops} |");
            }
            md.push('\n');
        }
    }
    let real: Vec<&String> = t
        .sources
        .iter()
        .filter(|(s, _)| matches!(s, SourceSpec::Dataset { .. }))
        .map(|s| &s.1)
        .collect();
    if !real.is_empty() {
        md.push_str(
            "\n## Summary: real logs\n\nRelations error (Kümmerle et al. 2009): mean \
             translation (m), mean rotation (°).\n\n| estimator |",
        );
        for s in &real {
            let _ = write!(md, " {s} |");
        }
        md.push_str("\n|---|");
        md.push_str(&"---|".repeat(real.len()));
        md.push('\n');
        let cell =
            |r: Option<(f64, f64)>| r.map_or("–".into(), |(m, d)| format!("{m:.3} m, {d:.2}°"));
        for e in &t.estimators {
            let _ = write!(md, "| {e} |");
            for s in &real {
                let r = t
                    .accuracy
                    .iter()
                    .find(|r| &r.source == *s && &r.estimator == e)
                    .and_then(|r| r.relations)
                    .map(|r| (r.0, r.2));
                let _ = write!(md, " {} |", cell(r));
            }
            md.push('\n');
        }
        md.push_str("| dead reckoning |");
        for s in &real {
            let r = t.accuracy.iter().find(|r| &r.source == *s).and_then(|r| r.dead_reckoning);
            let _ = write!(md, " {} |", cell(r));
        }
        md.push('\n');
    }
    md
}

/// The markdown report.
fn markdown(
    t: &Tables,
    cells: &[CellResult],
    runs: &[RunNote],
    figures: &[&str],
    command: &str,
) -> String {
    let mut md = format!("# Benchmark matrix\n\n<!-- {command} -->\n\n");
    let failed: Vec<&CellResult> = cells.iter().filter(|c| c.error.is_some()).collect();
    let _ = writeln!(
        md,
        "{} cells ({} failed): {} sources x {} estimators. Made by `{command}`.\n",
        cells.len(),
        failed.len(),
        t.sources.len(),
        t.estimators.len()
    );
    for r in runs {
        let _ = writeln!(
            md,
            "- `{}`: {} cells run, {} skipped as done, {} jobs, {:.0} s wall{}",
            r.command,
            r.ran,
            r.skipped,
            r.jobs,
            r.wall_s,
            r.shard.map_or(String::new(), |(k, n)| format!(" (shard {k}/{n})"))
        );
        for n in &r.notes {
            let _ = writeln!(md, "  - {n}");
        }
    }
    md.push_str(&summary_tables(t));
    md.push_str(
        "\n## Table 1: exploration and processing\n\nThe paper's columns (robot aside): distance \
         and exploration time of the log, loops (revisits of the reference), shape constraints, \
         features at the end (median over the runs), processing time (median of the summed step \
         times) and real time (every run processed faster than the log lasts).\n\n| environment \
         | distance m | exploration time | loops | algorithm | shape constraints | features | \
         processing time | real time | runs |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &t.table1 {
        let _ = writeln!(
            md,
            "| {} | {:.1} | {} | {} | {} | {} | {:.0} | {} | {} | {} |",
            r.source,
            r.distance_m,
            minutes(r.exploration_s),
            r.loops.map_or("–".into(), |l| l.to_string()),
            r.estimator,
            if r.shape_constraints { "yes" } else { "no" },
            r.features,
            minutes(r.timings.processing_s),
            if r.timings.real_time { "yes" } else { "no" },
            r.runs
        );
    }
    md.push_str(
        "\n## Consistency\n\nThe robot pose's NEES (3 dof) against the reference: the median of \
         the per-run ANEES, and over the runs of a source the Monte Carlo ANEES per step (its \
         mean over the steps, the 95 % band for that many runs, and the fraction of steps inside \
         it).\n\n| source | estimator | runs | ANEES per run, median | MC ANEES, mean | 95 % band \
         | steps in band |\n|---|---|---|---|---|---|---|\n",
    );
    for r in &t.consistency {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            r.source,
            r.estimator,
            r.runs,
            opt(r.anees_run_median, 2),
            opt(r.mc_anees, 2),
            r.band.map_or("–".into(), |(lo, hi)| format!("{lo:.2}–{hi:.2}")),
            r.inside.map_or("–".into(), |f| format!("{:.0} %", 100.0 * f))
        );
    }
    md.push_str(
        "\n## Accuracy\n\nATE (translational RMSE after first-pose alignment, median [min–max] \
         over the runs) against the reference; on the real logs the relations error (Kümmerle \
         et al. 2009) against dead reckoning on the same relations.\n\n| source | estimator | \
         runs | ATE m | odometry ATE m | relations m, mean ± std | relations ° | dead reckoning \
         m, ° | wrong pairings | stopped or unhealthy |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &t.accuracy {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.source,
            r.estimator,
            r.runs,
            r.ate.map_or("–".into(), |(m, lo, hi)| format!("{m:.3} [{lo:.3}–{hi:.3}]")),
            opt(r.odometry_ate, 3),
            r.relations.map_or("–".into(), |(m, s, _)| format!("{m:.3} ± {s:.3}")),
            r.relations.map_or("–".into(), |(_, _, rot)| format!("{rot:.2}")),
            r.dead_reckoning.map_or("–".into(), |(m, rot)| format!("{m:.3}, {rot:.2}")),
            r.wrong_pairings.map_or("–".into(), |w| w.to_string()),
            r.unhealthy
        );
    }
    md.push_str(
        "\n## Loops closed\n\nPer loop of the route (in order), the runs that closed it: enough \
         pairings with old features, none with another wall, closure error under 0.5 m and 2° \
         (`docs/experiments.md`).\n\n| source | estimator | runs | closed per loop |\n|---|---|---|---|\n",
    );
    for r in &t.loops {
        let closed: Vec<String> = r
            .closed
            .iter()
            .enumerate()
            .map(|(k, n)| format!("#{}: {n}/{}", k + 1, r.runs))
            .collect();
        let _ =
            writeln!(md, "| {} | {} | {} | {} |", r.source, r.estimator, r.runs, closed.join(", "));
    }
    if !t.fig17.is_empty() {
        md.push_str(
            "\n## Fig. 17: heading variance along the corridor, there and back\n\n\
             ![Fig. 17](figures/fig17.png)\n\n| estimator | seed | at the turn, deg² | at the \
             end, deg² | largest drop on the way out |\n|---|---|---|---|---|\n",
        );
        for r in &t.fig17 {
            let _ = writeln!(
                md,
                "| {} | {} | {:.3e} | {:.3e} | {:.0} % |",
                r.estimator,
                r.seed.map_or("–".into(), |s| s.to_string()),
                r.at_turn_deg2,
                r.at_end_deg2,
                100.0 * r.largest_drop_out
            );
        }
    }
    md.push_str(
        "\n## Cost\n\nMedian step time (extraction, prediction, association, update) in bands of \
         a quarter octave of the state dimension, pooled over every cell of the estimator; the \
         exponent `b` of `step ~ dim^b` fitted on the bands from dimension 64.\n\n\
         ![step time](figures/step_time.png)\n\n| estimator | largest state dim | step ms at \
         the largest | fitted exponent |\n|---|---|---|---|\n",
    );
    for r in &t.cost {
        let last = r.points.last().map_or(f64::NAN, |p| p.2);
        let _ = writeln!(
            md,
            "| {} | {:.0} | {:.2} | {} |",
            r.estimator,
            r.max_state_dim,
            last,
            opt(r.exponent, 2)
        );
    }
    md.push_str("\n## Figures\n\n");
    for f in figures {
        let what = match *f {
            "anees" => "the Monte Carlo ANEES per step with its 95 % band, per source",
            "relations" => "the relations error per real log and estimator, dead reckoning beside",
            "step_time" => "step time against the state dimension (log-log, fitted exponents)",
            "cost_growth" => "step time against the features on the generated floors",
            "fig17" => "Fig. 17, the heading variance along the corridor, there and back",
            _ => "",
        };
        let _ = writeln!(md, "- [`figures/{f}.png`](figures/{f}.png): {what}");
    }
    if !failed.is_empty() {
        md.push_str("\n## Failed cells\n\n");
        for c in failed {
            let _ = writeln!(
                md,
                "- {}: {}",
                c.key.rel_path().display(),
                c.error.as_deref().unwrap_or_default()
            );
        }
    }
    md
}

/// Every invocation's note under `dir/runs`, in file-name order.
pub(crate) fn read_run_notes(dir: &Path) -> Vec<RunNote> {
    let Ok(entries) = std::fs::read_dir(dir.join("runs")) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("matrix-run"))
                && p.extension().is_some_and(|x| x == "json")
        })
        .collect();
    files.sort();
    files
        .iter()
        .filter_map(|f| std::fs::read_to_string(f).ok())
        .filter_map(|t| serde_json::from_str(&t).ok())
        .collect()
}

/// Writes `report.md`, `report.json` and `figures/` under `dir`, over its cells.
pub(crate) fn write_report(dir: &Path, registry: &Registry, command: &str) -> Result<()> {
    let cells = read_cells(dir)?;
    if cells.is_empty() {
        bail!("{}: no cell", dir.display());
    }
    let t = tables(&cells, registry);
    let runs = read_run_notes(dir);
    let report = Report {
        command,
        cells: cells.len(),
        failed: cells
            .iter()
            .filter_map(|c| {
                c.error.as_ref().map(|e| (c.key.rel_path().display().to_string(), e.clone()))
            })
            .collect(),
        sources: t.sources.iter().map(|s| s.1.clone()).collect(),
        estimators: t.estimators.clone(),
        table1: &t.table1,
        consistency: &t.consistency,
        accuracy: &t.accuracy,
        loops: &t.loops,
        fig17: &t.fig17,
        timings: Timings { cost: &t.cost, runs: &runs },
        provenance: provenance("cargo xtask matrix"),
    };
    write_json(&dir.join("report.json"), &report)?;
    let figures = plots::write_figures(&t, &cells, &dir.join("figures"))?;
    let md = markdown(&t, &cells, &runs, &figures, command);
    std::fs::write(dir.join("report.md"), &md)
        .with_context(|| format!("writing {}", dir.join("report.md").display()))?;
    println!("wrote {} (report.json, figures/)", dir.join("report.md").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_read_as_in_the_paper() {
        assert_eq!(minutes(226.0), "3′46″");
        assert_eq!(minutes(27.0), "27″");
        assert_eq!(minutes(7380.0), "2h3′00″");
        assert_eq!(minutes(0.42), "0.4″");
    }
}
