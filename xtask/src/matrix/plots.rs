//! The matrix report's figures: ANEES over time with its band, the relations error per real
//! log, step time against the state dimension (log-log, fitted exponents), the cost growth
//! on the generated floors, and Fig. 17.

use std::path::Path;

use anyhow::Result;

use super::cell::{CellResult, SourceSpec};
use super::report::{FIT_FROM, Tables};
use crate::plot::{Figure, Panel, Series, Style, write};

/// Points kept of a long series (every k-th).
const MAX_POINTS: usize = 600;

fn thin(x: &[f64], y: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let k = x.len().div_ceil(MAX_POINTS).max(1);
    (x.iter().step_by(k).copied().collect(), y.iter().step_by(k).copied().collect())
}

/// The colour of estimator `k` (the palette has fourteen; beyond, lines are dashed).
fn styled(s: Series, k: usize) -> Series {
    let style = if (k / 14) % 2 == 1 && s.style == Style::Line { Style::Dashed } else { s.style };
    s.colour(k).styled(style)
}

fn grid(n: usize) -> (usize, usize) {
    let cols = n.clamp(1, 3);
    (n.div_ceil(cols).max(1), cols)
}

/// Writes every figure the cells allow under `dir`; returns the names written.
pub(crate) fn write_figures(
    t: &Tables,
    cells: &[CellResult],
    dir: &Path,
) -> Result<Vec<&'static str>> {
    let mut written = Vec::new();
    let index = |e: &str| t.estimators.iter().position(|x| x == e).unwrap_or(0);
    // ANEES over time, one panel per source with a band.
    let mut panels = Vec::new();
    for (_, source) in &t.sources {
        let rows: Vec<_> =
            t.consistency.iter().filter(|r| &r.source == source && r.band.is_some()).collect();
        let Some(band) = rows.first().and_then(|r| r.band) else { continue };
        let mut series = Vec::new();
        let mut n = 0;
        for r in &rows {
            let x: Vec<f64> = (0..r.series.len()).map(|k| k as f64).collect();
            let (x, y) = thin(&x, &r.series);
            n = n.max(r.series.len());
            series.push(styled(Series::line(&r.estimator, x, y), index(&r.estimator)));
        }
        let ends = vec![0.0, n as f64];
        series.push(
            Series::line("95 % band", ends.clone(), vec![band.1, band.1])
                .colour(7)
                .styled(Style::Dashed),
        );
        series.push(Series::line("", ends, vec![band.0, band.0]).colour(7).styled(Style::Dashed));
        panels.push(
            Panel::new(&format!("{source} ({} runs)", rows[0].runs), "step", "ANEES", series)
                .log_y(),
        );
    }
    if !panels.is_empty() {
        let (rows, cols) = grid(panels.len());
        write(
            &Figure {
                name: "anees".into(),
                title: "Monte Carlo ANEES of the robot pose per step (3 dof), with the 95 % band"
                    .into(),
                rows,
                cols,
                panels,
                panel_size: Some((760, 520)),
            },
            dir,
        )?;
        written.push("anees");
    }
    // Relations error per real log and estimator, dead reckoning beside.
    let datasets: Vec<String> = t
        .sources
        .iter()
        .filter(|(s, name)| {
            matches!(s, SourceSpec::Dataset { .. })
                && t.accuracy.iter().any(|r| &r.source == name && r.relations.is_some())
        })
        .map(|s| s.1.clone())
        .collect();
    if !datasets.is_empty() {
        let m = t.estimators.len().max(1) as f64;
        let mut series = Vec::new();
        // Dead reckoning is drawn as a line per log: the `odometry` estimator is the same.
        for (k, e) in t.estimators.iter().enumerate().filter(|(_, e)| e.as_str() != "odometry") {
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for (d, name) in datasets.iter().enumerate() {
                if let Some(r) = t.accuracy.iter().find(|r| &r.source == name && &r.estimator == e)
                    && let Some((trans, _, _)) = r.relations
                {
                    x.push(d as f64 + 0.6 * (k as f64 / m - 0.5));
                    y.push(trans);
                }
            }
            series.push(Series::line(e, x, y).styled(Style::Points).colour(k));
        }
        let mut first = true;
        for (d, name) in datasets.iter().enumerate() {
            if let Some((dr, _)) =
                t.accuracy.iter().find(|r| &r.source == name).and_then(|r| r.dead_reckoning)
            {
                let label = if first { "dead reckoning" } else { "" };
                first = false;
                let x = vec![d as f64 - 0.4, d as f64 + 0.4];
                series.push(Series::line(label, x, vec![dr, dr]).colour(6).styled(Style::Dashed));
            }
        }
        // Room above the data for the legend (its fourteen lines take the top 40 %).
        let ys = series.iter().flat_map(|s| s.y.iter().copied()).filter(|v| *v > 0.0);
        let (lo, hi) = ys.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        write(
            &Figure {
                name: "relations".into(),
                title: "Relations error per real log (mean translation, Kümmerle et al. 2009)"
                    .into(),
                rows: 1,
                cols: 1,
                panels: vec![
                    Panel::new("", "", "translation error (m)", series)
                        .log_y()
                        .y_range(lo / 1.5, hi * 3000.0)
                        .categories(datasets.clone()),
                ],
                panel_size: Some((1200, 640)),
            },
            dir,
        )?;
        written.push("relations");
    }
    // Step time against the state dimension, with the fitted laws; seven estimators a panel.
    let chunks: Vec<_> = t.cost.chunks(7).collect();
    if !chunks.is_empty() {
        let panels = chunks
            .iter()
            .map(|chunk| {
                let mut series = Vec::new();
                for r in *chunk {
                    let k = index(&r.estimator);
                    let x: Vec<f64> = r.points.iter().map(|p| p.0).collect();
                    let y: Vec<f64> = r.points.iter().map(|p| p.2).collect();
                    let label = match r.exponent {
                        Some(b) => format!("{} (b = {b:.2})", r.estimator),
                        None => r.estimator.clone(),
                    };
                    series.push(Series::line(label, x, y).colour(k));
                    if let Some(b) = r.exponent {
                        // The fitted law through the geometric mean of the fitted bands.
                        let fit: Vec<&(f64, f64, f64)> =
                            r.points.iter().filter(|p| p.0 >= FIT_FROM && p.2 > 0.0).collect();
                        let n = fit.len() as f64;
                        let mx = fit.iter().map(|p| p.0.ln()).sum::<f64>() / n;
                        let my = fit.iter().map(|p| p.2.ln()).sum::<f64>() / n;
                        let (lo, hi) = (FIT_FROM, r.max_state_dim);
                        let law = |d: f64| (my + b * (d.ln() - mx)).exp();
                        series.push(
                            Series::line("", vec![lo, hi], vec![law(lo), law(hi)])
                                .colour(k)
                                .styled(Style::Dashed),
                        );
                    }
                }
                Panel::new("", "state dimension", "median step time (ms)", series).log_x().log_y()
            })
            .collect::<Vec<_>>();
        write(
            &Figure {
                name: "step_time".into(),
                title: "Step time against the state dimension (dashed: fitted power law)".into(),
                rows: 1,
                cols: panels.len(),
                panels,
                panel_size: Some((760, 560)),
            },
            dir,
        )?;
        written.push("step_time");
    }
    // Cost growth on the generated floors: step time against the features.
    let floors: Vec<&CellResult> = cells
        .iter()
        .filter(|c| matches!(&c.spec, SourceSpec::World { name } if name.starts_with("floor-")))
        .filter(|c| c.summary.is_some())
        .collect();
    if !floors.is_empty() {
        let mut series = Vec::new();
        for (k, e) in t.estimators.iter().enumerate() {
            let mut pts: Vec<(f64, f64)> = floors
                .iter()
                .filter(|c| &c.key.estimator == e)
                .flat_map(|c| c.cost.iter().map(|b| (b.features, b.step_ms)))
                .collect();
            if pts.is_empty() {
                continue;
            }
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            series.push(styled(
                Series::line(
                    e,
                    pts.iter().map(|p| p.0).collect(),
                    pts.iter().map(|p| p.1).collect(),
                ),
                k,
            ));
        }
        write(
            &Figure {
                name: "cost_growth".into(),
                title: "Cost growth on the generated floors: median step time against the features"
                    .into(),
                rows: 1,
                cols: 1,
                panels: vec![
                    Panel::new("", "features", "median step time (ms)", series).log_x().log_y(),
                ],
                panel_size: Some((1000, 640)),
            },
            dir,
        )?;
        written.push("cost_growth");
    }
    // Fig. 17.
    let traces: Vec<&CellResult> = t
        .fig17
        .iter()
        .filter_map(|r| {
            cells.iter().find(|c| {
                c.key.estimator == r.estimator && c.key.seed == r.seed && c.heading.is_some()
            })
        })
        .collect();
    if !traces.is_empty() {
        let series = traces
            .iter()
            .filter_map(|c| {
                let h = c.heading.as_ref()?;
                let (x, y) = thin(&h.path_m, &h.var_theta_deg2);
                Some(styled(Series::line(&c.key.estimator, x, y), index(&c.key.estimator)))
            })
            .collect();
        let seed = traces[0].key.seed.map_or("–".into(), |s| s.to_string());
        write(
            &Figure {
                name: "fig17".into(),
                title: format!(
                    "Fig. 17: robot heading variance along the corridor, there and back (seed {seed})"
                ),
                rows: 1,
                cols: 1,
                panels: vec![Panel::new("", "path (m)", "heading variance (deg²)", series).log_y()],
                panel_size: Some((1100, 620)),
            },
            dir,
        )?;
        written.push("fig17");
    }
    Ok(written)
}
