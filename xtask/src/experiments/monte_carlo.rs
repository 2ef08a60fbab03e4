//! The Monte Carlo statistics of an experiment's runs: the NEES per step over the runs
//! (shared with the benchmark matrix), its mean and band, which axis it comes from, and the
//! runs' median and range of a value.

use segslam_eval::nees::MonteCarloNees;

use super::RunRow;

/// The Monte Carlo NEES statistics (3 dof, 95 %) of runs of equal length over the steps
/// where every run has a NEES (the first steps, with a zero covariance, have none); none for
/// runs of different lengths or no common step. The experiments and the matrix share it.
pub(crate) fn monte_carlo_nees(runs: &[&[Option<f64>]]) -> Option<MonteCarloNees> {
    let n = runs.first()?.len();
    if runs.iter().any(|r| r.len() != n) {
        return None;
    }
    let steps: Vec<usize> = (0..n).filter(|&k| runs.iter().all(|r| r[k].is_some())).collect();
    if steps.is_empty() {
        return None;
    }
    let runs: Vec<Vec<f64>> =
        runs.iter().map(|r| steps.iter().filter_map(|&k| r[k]).collect()).collect();
    MonteCarloNees::from_runs(&runs, 3, 0.95).ok()
}

/// Monte Carlo statistics of a group of runs ([`monte_carlo_nees`]): the mean of the ANEES
/// per step, the fraction of those steps inside the 95 % band, and the band.
pub(super) fn monte_carlo(rows: &[&RunRow]) -> Option<(f64, f64, (f64, f64))> {
    let nees: Vec<&[Option<f64>]> = rows.iter().map(|r| r.nees.as_slice()).collect();
    let mc = monte_carlo_nees(&nees)?;
    let inside = mc.anees.iter().filter(|&&a| mc.anees_band.contains(a)).count();
    let mean = mc.anees.iter().sum::<f64>() / mc.anees.len() as f64;
    Some((mean, inside as f64 / mc.anees.len() as f64, (mc.anees_band.lower, mc.anees_band.upper)))
}

/// Each axis's squared error over its variance (x, y, θ), averaged over the runs and then
/// over the steps where every run has one: which axis the Monte Carlo ANEES comes from.
pub(super) fn monte_carlo_axes(rows: &[&RunRow]) -> Option<[f64; 3]> {
    let n = rows.first()?.axes.len();
    if rows.iter().any(|r| r.axes.len() != n) {
        return None;
    }
    let mut sum = [0.0; 3];
    let mut steps = 0usize;
    for k in 0..n {
        let Some(at): Option<Vec<[f64; 3]>> = rows.iter().map(|r| r.axes[k]).collect() else {
            continue;
        };
        for (s, a) in sum.iter_mut().enumerate() {
            *a += at.iter().map(|v| v[s]).sum::<f64>() / at.len() as f64;
        }
        steps += 1;
    }
    (steps > 0).then(|| sum.map(|v| v / steps as f64))
}

/// Median, minimum and maximum.
pub(super) fn spread(values: &[f64]) -> String {
    if values.is_empty() {
        return "–".into();
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let med = segslam_eval::nees::median(&v);
    format!("{med:.3} [{:.3}–{:.3}]", v[0], v[v.len() - 1])
}
