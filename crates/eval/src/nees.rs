//! The normalised estimation error squared (NEES, paper Eq. 30) and its Monte Carlo
//! statistics with chi-square bounds.
//!
//! For one run, `NEES = (x̂ − x)ᵀ P⁻¹ (x̂ − x)` (angle wrapped) is `χ²(d)` distributed if the
//! estimator is consistent (d = 3 for a pose): [`single_run_bound`] is Eq. 30's bound
//! `χ²(d, α)`. Over `N` independent runs, the average NEES (ANEES) times `N` is `χ²(N d)`
//! ([`anees_band`]), and the sample median has the distribution of an order statistic
//! ([`median_band`]); [`MonteCarloNees`] collects both per step.

use segslam_geometry::{Gaussian, Pose2, chi2_quantile};
use serde::{Deserialize, Serialize};
use statrs::distribution::{Binomial, ChiSquared, ContinuousCDF, DiscreteCDF};

use crate::EvalError;

/// The NEES of a pose estimate against the truth, Eq. 30, with the additive covariance of
/// the [`Gaussian`] and the angle residual wrapped.
///
/// # Errors
/// [`EvalError::Singular`] if the covariance is not positive definite (e.g. zero at the
/// start of a run).
pub fn pose_nees(estimate: &Gaussian<Pose2>, truth: &Pose2) -> Result<f64, EvalError> {
    estimate.mahalanobis_squared(truth).map_err(|e| EvalError::Singular(e.to_string()))
}

/// The NEES of the heading alone, `(θ̂ − θ)² / P_θθ` (1 dof).
///
/// # Errors
/// [`EvalError::Singular`] if `P_θθ ≤ 0`.
pub fn heading_nees(estimate: &Gaussian<Pose2>, truth: &Pose2) -> Result<f64, EvalError> {
    let var = estimate.cov[(2, 2)];
    if !(var > 0.0 && var.is_finite()) {
        return Err(EvalError::Singular(format!("heading variance {var}")));
    }
    let e = segslam_geometry::angle_diff(estimate.mean.theta, truth.theta);
    Ok(e * e / var)
}

/// Each axis's squared error over its own variance, `(e_x²/P_xx, e_y²/P_yy, e_θ²/P_θθ)`,
/// the heading error wrapped: which axis a NEES comes from. Each averages 1 for a consistent
/// estimate; they sum to the NEES only when the axes are uncorrelated. The robot's excess
/// along a corridor that no wall observes shows in one of them alone (`docs/results.md`,
/// "Where the tree's inconsistency is").
///
/// # Errors
/// [`EvalError::Singular`] for a variance that is not positive and finite.
pub fn axis_nees(estimate: &Gaussian<Pose2>, truth: &Pose2) -> Result<[f64; 3], EvalError> {
    let e = [
        estimate.mean.x - truth.x,
        estimate.mean.y - truth.y,
        segslam_geometry::angle_diff(estimate.mean.theta, truth.theta),
    ];
    let mut out = [0.0; 3];
    for (k, (o, e)) in out.iter_mut().zip(e).enumerate() {
        let var = estimate.cov[(k, k)];
        if !(var > 0.0 && var.is_finite()) {
            return Err(EvalError::Singular(format!("variance {var} of axis {k}")));
        }
        *o = e * e / var;
    }
    Ok(out)
}

fn check_confidence(confidence: f64) -> Result<(), EvalError> {
    if confidence > 0.0 && confidence < 1.0 {
        Ok(())
    } else {
        Err(EvalError::OutOfRange { what: "confidence", value: confidence, range: "(0, 1)" })
    }
}

fn check_counts(dof: usize, runs: usize) -> Result<(), EvalError> {
    if dof == 0 {
        return Err(EvalError::OutOfRange { what: "dof", value: 0.0, range: "[1, ∞)" });
    }
    if runs == 0 {
        return Err(EvalError::OutOfRange { what: "runs", value: 0.0, range: "[1, ∞)" });
    }
    Ok(())
}

fn quantile(dof: f64, p: f64) -> Result<f64, EvalError> {
    chi2_quantile(dof, p).map_err(|_| EvalError::OutOfRange {
        what: "chi-square probability",
        value: p,
        range: "(0, 1)",
    })
}

/// A two-sided acceptance interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Band {
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// Its probability under consistency.
    pub confidence: f64,
}

impl Band {
    /// Whether `x` lies in the band (bounds included).
    #[must_use]
    pub fn contains(&self, x: f64) -> bool {
        x >= self.lower && x <= self.upper
    }
}

/// Eq. 30's one-sided bound for a single run: `χ²(dof, confidence)` (7.81 for a pose at 95 %).
///
/// # Errors
/// [`EvalError::OutOfRange`] for `dof = 0` or a confidence outside (0, 1).
pub fn single_run_bound(dof: usize, confidence: f64) -> Result<f64, EvalError> {
    check_counts(dof, 1)?;
    check_confidence(confidence)?;
    quantile(dof as f64, confidence)
}

/// The two-sided band of the ANEES of `runs` runs: `[χ²(N d, (1−c)/2), χ²(N d, (1+c)/2)] / N`.
///
/// # Errors
/// [`EvalError::OutOfRange`] for zero `dof` or `runs`, or a confidence outside (0, 1).
pub fn anees_band(dof: usize, runs: usize, confidence: f64) -> Result<Band, EvalError> {
    check_counts(dof, runs)?;
    check_confidence(confidence)?;
    let k = (dof * runs) as f64;
    let n = runs as f64;
    Ok(Band {
        lower: quantile(k, 0.5 * (1.0 - confidence))? / n,
        upper: quantile(k, 0.5 * (1.0 + confidence))? / n,
        confidence,
    })
}

/// `P(X_(m) ≤ x)` for the m-th order statistic of `n` draws as a function of `p = F(x)`:
/// `P(Binomial(n, p) ≥ m)`.
fn order_statistic_cdf(n: u64, m: u64, p: f64) -> f64 {
    match Binomial::new(p, n) {
        Ok(b) => 1.0 - b.cdf(m - 1),
        Err(_) => {
            if p >= 1.0 {
                1.0
            } else {
                0.0
            }
        }
    }
}

/// The `p` at which the m-th order statistic's CDF reaches `target` (bisection).
fn order_statistic_quantile(n: u64, m: u64, target: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if order_statistic_cdf(n, m, mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The two-sided band of the sample median of `runs` NEES values of a consistent
/// estimator (`χ²(dof)` draws), from the distribution of order statistics. For an even
/// number of runs the median is the mean of the two middle values; the band then spans
/// the lower quantile of the lower one and the upper quantile of the upper one
/// (conservative).
///
/// # Errors
/// As [`anees_band`].
pub fn median_band(dof: usize, runs: usize, confidence: f64) -> Result<Band, EvalError> {
    check_counts(dof, runs)?;
    check_confidence(confidence)?;
    let n = runs as u64;
    let (m_lo, m_hi) = if n % 2 == 1 { (n.div_ceil(2), n.div_ceil(2)) } else { (n / 2, n / 2 + 1) };
    let p_lo = order_statistic_quantile(n, m_lo, 0.5 * (1.0 - confidence));
    let p_hi = order_statistic_quantile(n, m_hi, 0.5 * (1.0 + confidence));
    let chi = ChiSquared::new(dof as f64).map_err(|_| EvalError::OutOfRange {
        what: "dof",
        value: dof as f64,
        range: "(0, ∞)",
    })?;
    Ok(Band { lower: chi.inverse_cdf(p_lo), upper: chi.inverse_cdf(p_hi), confidence })
}

/// The median of a slice (mean of the two middle values for an even length); NaN-free
/// input expected (NaNs sort last).
#[must_use]
pub fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Monte Carlo NEES statistics per step over several runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonteCarloNees {
    /// Degrees of freedom of each NEES value.
    pub dof: usize,
    /// Number of runs.
    pub runs: usize,
    /// The average NEES per step.
    pub anees: Vec<f64>,
    /// The median NEES per step.
    pub median: Vec<f64>,
    /// The fraction of runs above the single-run bound at `confidence`, per step.
    pub fraction_above: Vec<f64>,
    /// The ANEES band for this number of runs.
    pub anees_band: Band,
    /// The band of the median for this number of runs.
    pub median_band: Band,
    /// Eq. 30's single-run bound.
    pub single_run_bound: f64,
}

impl MonteCarloNees {
    /// Statistics of `runs[r][k]` (NEES of run r at step k), all runs of one length.
    ///
    /// # Errors
    /// [`EvalError::Shape`] for no runs or different lengths; [`EvalError::OutOfRange`] for
    /// a bad `dof` or `confidence`.
    pub fn from_runs(runs: &[Vec<f64>], dof: usize, confidence: f64) -> Result<Self, EvalError> {
        let Some(first) = runs.first() else {
            return Err(EvalError::Shape("no runs".into()));
        };
        if let Some((r, bad)) = runs.iter().enumerate().find(|(_, r)| r.len() != first.len()) {
            return Err(EvalError::Shape(format!(
                "run {r} has {} steps, run 0 has {}",
                bad.len(),
                first.len()
            )));
        }
        let n = runs.len();
        let bound = single_run_bound(dof, confidence)?;
        let mut anees = Vec::with_capacity(first.len());
        let mut med = Vec::with_capacity(first.len());
        let mut above = Vec::with_capacity(first.len());
        let mut column = vec![0.0; n];
        for k in 0..first.len() {
            for (r, run) in runs.iter().enumerate() {
                column[r] = run[k];
            }
            anees.push(column.iter().sum::<f64>() / n as f64);
            med.push(median(&column));
            above.push(column.iter().filter(|&&v| v > bound).count() as f64 / n as f64);
        }
        Ok(Self {
            dof,
            runs: n,
            anees,
            median: med,
            fraction_above: above,
            anees_band: anees_band(dof, n, confidence)?,
            median_band: median_band(dof, n, confidence)?,
            single_run_bound: bound,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn axis_nees_is_each_squared_error_over_its_variance_with_the_angle_wrapped() {
        let cov = Matrix3::new(4e-2, 1e-2, 0.0, 1e-2, 1e-2, 0.0, 0.0, 0.0, 1e-4);
        let estimate = Gaussian { mean: Pose2::new(1.2, -0.1, 3.13), cov };
        let truth = Pose2::new(1.0, 0.0, -3.13);
        let a = axis_nees(&estimate, &truth).expect("positive variances");
        let dt = 2.0 * std::f64::consts::PI - 6.26; // 3.13 − (−3.13), wrapped
        let want = [0.04 / 4e-2, 0.01 / 1e-2, dt * dt / 1e-4];
        for (got, want) in a.iter().zip(want) {
            assert!((got - want).abs() < 1e-9 * want.max(1.0), "{a:?} vs {want}");
        }
        let zero = Gaussian { mean: truth, cov: Matrix3::zeros() };
        assert!(matches!(axis_nees(&zero, &truth), Err(EvalError::Singular(_))));
    }

    #[test]
    fn nees_of_a_pose_wraps_the_angle() {
        let g = Gaussian::new(Pose2::new(0.0, 0.0, 3.1), Matrix3::identity() * 0.01).expect("ok");
        let nees = pose_nees(&g, &Pose2::new(0.1, 0.0, -3.1)).expect("pd");
        let dth = 2.0 * std::f64::consts::PI - 6.2;
        assert!((nees - (0.01 + dth * dth) / 0.01).abs() < 1e-9);
        let h = heading_nees(&g, &Pose2::new(0.1, 0.0, -3.1)).expect("pd");
        assert!((h - dth * dth / 0.01).abs() < 1e-9);
        let zero = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("psd");
        assert!(matches!(pose_nees(&zero, &Pose2::IDENTITY), Err(EvalError::Singular(_))));
        assert!(heading_nees(&zero, &Pose2::IDENTITY).is_err());
    }

    #[test]
    fn bounds_match_tables() {
        assert!((single_run_bound(3, 0.95).expect("ok") - 7.814_727_903).abs() < 1e-6);
        // ANEES of 50 runs of a 3-dof state, 95 %: chi2(150) quantiles / 50.
        let b = anees_band(3, 50, 0.95).expect("ok");
        // chi2(150) 2.5 % quantile 117.985 (Wilson-Hilferty gives 117.98).
        assert!((b.lower * 50.0 - 117.985).abs() < 0.01, "{b:?}");
        assert!((b.upper - 185.800_4 / 50.0).abs() < 1e-3, "{b:?}");
        assert!(b.contains(3.0) && !b.contains(4.0));
        assert!(anees_band(0, 5, 0.95).is_err() && anees_band(3, 5, 1.0).is_err());
    }

    #[test]
    fn median_band_of_one_run_is_the_distribution() {
        // One run: the median is the value itself, so the band is the chi-square interval.
        let b = median_band(3, 1, 0.95).expect("ok");
        assert!((b.lower - chi2_quantile(3.0, 0.025).expect("ok")).abs() < 1e-6, "{b:?}");
        assert!((b.upper - chi2_quantile(3.0, 0.975).expect("ok")).abs() < 1e-6, "{b:?}");
        // Many runs: the band narrows around the distribution's median (2.366 for 3 dof).
        let b = median_band(3, 101, 0.95).expect("ok");
        let m = chi2_quantile(3.0, 0.5).expect("ok");
        assert!(b.lower < m && m < b.upper && b.upper - b.lower < 1.5, "{b:?}");
        let even = median_band(3, 20, 0.95).expect("ok");
        assert!(even.lower < m && m < even.upper, "{even:?}");
    }

    #[test]
    fn monte_carlo_statistics_per_step() {
        let runs = vec![vec![1.0, 10.0], vec![3.0, 20.0], vec![2.0, 0.0]];
        let mc = MonteCarloNees::from_runs(&runs, 3, 0.95).expect("ok");
        assert_eq!(mc.anees, vec![2.0, 10.0]);
        assert_eq!(mc.median, vec![2.0, 10.0]);
        assert!((mc.fraction_above[1] - 2.0 / 3.0).abs() < 1e-12);
        assert!(MonteCarloNees::from_runs(&[vec![1.0], vec![]], 3, 0.95).is_err());
        assert!(MonteCarloNees::from_runs(&[], 3, 0.95).is_err());
        assert!((median(&[4.0, 1.0, 3.0, 2.0]) - 2.5).abs() < 1e-15);
    }
}
