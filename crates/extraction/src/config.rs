//! The extraction's parameters and their presets.

use serde::{Deserialize, Serialize};

use crate::ExtractionError;

/// Parameters of [`Extractor`](crate::Extractor). Build one from a preset and change fields;
/// [`Extractor::new`](crate::Extractor::new) validates it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtractionConfig {
    /// Standard deviation of a range reading (m): the noise the covariances are propagated
    /// from, and the `σ_r` of the breakpoint detector.
    pub range_sigma: f64,
    /// Standard deviation of a beam's bearing (rad).
    pub bearing_sigma: f64,
    /// Readings beyond this range (m) are not used (`None`: up to the scan's own
    /// `range_max`).
    pub max_range: Option<f64>,
    /// The adaptive breakpoint detector's `λ` (rad, Borges & Aldon 2004): consecutive points
    /// farther apart than a wall seen at an incidence of `λ` would put them are split.
    pub breakpoint_lambda: f64,
    /// The detector's noise margin, in `range_sigma`s (Borges & Aldon use 3).
    pub breakpoint_sigmas: f64,
    /// Largest gap between consecutive points of one segment (m), whatever the range.
    pub max_gap: f64,
    /// Whether a beam with no return between two points splits them (it passed through where
    /// a wall joining them would be).
    pub break_on_no_return: bool,
    /// Split a piece at its point farthest from the chord when that distance exceeds this
    /// (m) ...
    pub split_distance: f64,
    /// ... and `split_sigmas` times the standard deviation of that distance (the point's and
    /// the chord's endpoints' noise across the chord), so that noise peaks, far points with
    /// bearing noise included, are not taken for corners.
    pub split_sigmas: f64,
    /// Confidence of the chi-square test of straightness: a piece whose residuals `Σ e²/v`
    /// exceed the `χ²(n − 2)` quantile at this confidence is not a line under the noise
    /// model (an arc, a pillar, a bend) and is split further.
    pub line_confidence: f64,
    /// Confidence of the chi-square test that merges adjacent colinear pieces (2 dof on the
    /// line parameters; 1 dof for a single point against a line).
    pub merge_confidence: f64,
    /// Fewest points of a reported segment.
    pub min_points: usize,
    /// Shortest reported segment (m).
    pub min_length: f64,
}

impl ExtractionConfig {
    /// For 180-beam scanners (1° resolution, the Freiburg datasets' SICK LMS200): 1 cm range
    /// noise (the LMS200's statistical error is 5 mm in mm mode, its cm-mode logs are rounded
    /// to 1 cm), exact bearings, `λ = 10°` and 3σ (Borges & Aldon's values), gaps up to
    /// 0.6 m (narrower than a door), split at 5 cm and 5σ from the chord or when the residuals fail a 99.9 %
    /// straightness test, merge at 99 %, segments of at least
    /// 5 points and 0.3 m.
    #[must_use]
    pub fn for_180_beams() -> Self {
        Self {
            range_sigma: 0.01,
            bearing_sigma: 0.0,
            max_range: None,
            breakpoint_lambda: 10f64.to_radians(),
            breakpoint_sigmas: 3.0,
            max_gap: 0.6,
            break_on_no_return: true,
            split_distance: 0.05,
            split_sigmas: 5.0,
            line_confidence: 0.999,
            merge_confidence: 0.999,
            min_points: 5,
            min_length: 0.3,
        }
    }

    /// For 360-beam scanners (0.5° over 180°, 361 beams): as [`for_180_beams`](Self::for_180_beams)
    /// with segments of at least 7 points.
    #[must_use]
    pub fn for_360_beams() -> Self {
        Self { min_points: 7, ..Self::for_180_beams() }
    }

    /// For 720-beam scanners (0.5° over 360°, or 0.25° over 180°): as
    /// [`for_360_beams`](Self::for_360_beams) with segments of at least 8 points.
    #[must_use]
    pub fn for_720_beams() -> Self {
        Self { min_points: 8, ..Self::for_360_beams() }
    }

    /// The preset nearest to a scanner of `num_beams` beams.
    #[must_use]
    pub fn for_beam_count(num_beams: usize) -> Self {
        match num_beams {
            0..=270 => Self::for_180_beams(),
            271..=540 => Self::for_360_beams(),
            _ => Self::for_720_beams(),
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ExtractionError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), ExtractionError> {
        let check = |what: &'static str, value: f64, ok: bool, range: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ExtractionError::Config { what, value, range })
            }
        };
        check("range_sigma", self.range_sigma, self.range_sigma > 0.0, "(0, ∞) m")?;
        check("bearing_sigma", self.bearing_sigma, self.bearing_sigma >= 0.0, "[0, ∞) rad")?;
        if let Some(r) = self.max_range {
            check("max_range", r, r > 0.0, "(0, ∞) m")?;
        }
        let lambda = self.breakpoint_lambda;
        check(
            "breakpoint_lambda",
            lambda,
            lambda > 0.0 && lambda < std::f64::consts::FRAC_PI_2,
            "(0, π/2) rad",
        )?;
        check(
            "breakpoint_sigmas",
            self.breakpoint_sigmas,
            self.breakpoint_sigmas >= 0.0,
            "[0, ∞)",
        )?;
        check("max_gap", self.max_gap, self.max_gap > 0.0, "(0, ∞) m")?;
        check("split_distance", self.split_distance, self.split_distance > 0.0, "(0, ∞) m")?;
        check("split_sigmas", self.split_sigmas, self.split_sigmas >= 0.0, "[0, ∞)")?;
        let c = self.line_confidence;
        check("line_confidence", c, c > 0.0 && c < 1.0, "(0, 1)")?;
        let c = self.merge_confidence;
        check("merge_confidence", c, c > 0.0 && c < 1.0, "(0, 1)")?;
        check("min_points", self.min_points as f64, self.min_points >= 2, "≥ 2")?;
        check("min_length", self.min_length, self.min_length >= 0.0, "[0, ∞) m")?;
        Ok(())
    }
}

impl Default for ExtractionConfig {
    fn default() -> Self {
        Self::for_360_beams()
    }
}
