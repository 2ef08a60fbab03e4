//! Configuration of the SPMap EKFs.

use serde::{Deserialize, Serialize};

use crate::{EstimatorError, MeasurementForm};

/// Configuration of [`GlobalEkf`](crate::GlobalEkf) and [`LocalEkf`](crate::LocalEkf).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EkfConfig {
    /// The measurement equation (the paper's implicit pairing constraint by default).
    pub measurement: MeasurementForm,
    /// Margin (m) of the geometric gate that an associator may apply to segments: an
    /// observed segment can pair with a map segment only if their extents overlap within
    /// this margin ([`segslam_association::CompatibilityModel::geometric_gate`]).
    pub segment_overlap_margin: f64,
}

impl EkfConfig {
    /// The paper's EKF (Section 2.1): implicit measurement equation; overlap margin 0.5 m.
    #[must_use]
    pub fn paper() -> Self {
        Self { measurement: MeasurementForm::Implicit, segment_overlap_margin: 0.5 }
    }

    /// The same with the explicit measurement equation `z = ⊖x_R ⊕ x_F`.
    #[must_use]
    pub fn explicit() -> Self {
        Self { measurement: MeasurementForm::Explicit, ..Self::paper() }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let m = self.segment_overlap_margin;
        if !(m.is_finite() && m >= 0.0) {
            return Err(EstimatorError::Config {
                what: "segment_overlap_margin",
                value: m.to_string(),
                why: "must be finite and non-negative (m)",
            });
        }
        Ok(())
    }
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self::paper()
    }
}
