//! The experiments' markdown tables: the loop table (simulated worlds, Belgioioso) and the
//! real logs' table (the paper's Table 1 columns).

use std::fmt::Write as _;

use super::RunRow;
use super::monte_carlo::{monte_carlo, monte_carlo_axes, spread};

/// The loop table: per group and estimator, ATE, ANEES, closures per loop.
pub(super) fn loop_table(rows: &[RunRow], groups: &[String], estimators: &[String]) -> String {
    let mut md = String::from(
        "| world | estimator | runs | ATE RMSE m, median [min–max] | odometry ATE m | ANEES per \
         run, median [min–max] | MC ANEES (steps in 95 % band) | MC x / y / θ | loops closed | \
         wrong pairings | healthy |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for g in groups {
        for e in estimators {
            let sel: Vec<&RunRow> =
                rows.iter().filter(|r| &r.group == g && &r.estimator == e).collect();
            if sel.is_empty() {
                continue;
            }
            let ate: Vec<f64> = sel.iter().filter_map(|r| r.ate_rmse).collect();
            let odo: Vec<f64> = sel.iter().filter_map(|r| r.odometry_ate_rmse).collect();
            let anees: Vec<f64> = sel.iter().filter_map(|r| r.anees).collect();
            let mc = monte_carlo(&sel).map_or("–".into(), |(m, f, (lo, hi))| {
                format!("{m:.1} ({:.0} %, band {lo:.2}–{hi:.2})", 100.0 * f)
            });
            let axes = monte_carlo_axes(&sel)
                .map_or("–".into(), |[x, y, t]| format!("{x:.2} / {y:.2} / {t:.2}"));
            let loops = sel.iter().map(|r| r.closures.len()).max().unwrap_or(0);
            let closed: Vec<String> = (0..loops)
                .map(|k| {
                    let n =
                        sel.iter().filter(|r| r.closures.get(k).is_some_and(|c| c.closed)).count();
                    format!("#{}: {n}/{}", k + 1, sel.len())
                })
                .collect();
            let wrong: usize = sel.iter().filter_map(|r| r.mismatched).sum();
            let healthy = sel.iter().filter(|r| r.healthy == Some(true)).count();
            let _ = writeln!(
                md,
                "| {g} | {e} | {} | {} | {} | {} | {mc} | {axes} | {} | {} | {healthy}/{} |",
                sel.len(),
                spread(&ate),
                spread(&odo),
                spread(&anees),
                if closed.is_empty() { "no revisit".into() } else { closed.join(", ") },
                if sel.iter().any(|r| r.mismatched.is_some()) {
                    wrong.to_string()
                } else {
                    "–".into()
                },
                sel.len()
            );
        }
    }
    md
}

/// The real logs' table: relations error, features, wall and estimator time, the real-time
/// factor of the whole run and of the estimator's own time (the log's duration over it: the
/// paper's Table 1 processing time), step-time percentiles.
pub(super) fn real_table(rows: &[RunRow]) -> String {
    let mut md = String::from(
        "| dataset | estimator | scans | features | relations n | trans error m, mean ± std \
         | rot error °, mean | dead reckoning m, ° | wall s | estimator s | real-time factor \
         | estimator real-time factor | step ms p50 / p95 / max | healthy |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} ± {} | {} | {}, {} | {:.1} | {:.2} | {:.1} | {} | {:.2} / {:.2} / {:.1} | {} |",
            r.group,
            r.estimator,
            r.scans,
            r.features,
            r.relations_n.map_or("–".into(), |n| n.to_string()),
            opt(r.relations_trans_mean, 3),
            opt(r.relations_trans_std, 3),
            opt(r.relations_rot_mean_deg, 2),
            opt(r.odometry_relations_trans_mean, 3),
            opt(r.odometry_relations_rot_mean_deg, 2),
            r.wall_s,
            r.estimator_s,
            r.realtime_factor,
            if r.estimator_s > 0.0 {
                format!("{:.1}", r.log_duration_s / r.estimator_s)
            } else {
                "–".into()
            },
            r.step_ms_p50,
            r.step_ms_p95,
            r.step_ms_max,
            match (&r.stopped, r.healthy) {
                (Some(e), _) => format!("stopped: {e}"),
                (None, Some(h)) => h.to_string(),
                (None, None) => "–".into(),
            }
        );
    }
    md
}

/// `v` with `digits` decimals, or a dash.
pub(super) fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}
