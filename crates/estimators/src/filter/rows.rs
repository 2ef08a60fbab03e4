//! Measurements over any number of state elements: each a list of `(offset, block)`
//! Jacobian blocks, so that one measurement can involve the robot, a chain of frames and a
//! feature (the tree of transformations measures a segment in frame `F_a` through every link
//! from `F_a` to the robot), and a batch of them stacked for one correction.
//!
//! A measurement `h(p) ≈ h + Σ_b H_b p_b` (zero for the true values) with noise covariance
//! `N` (`H_E R H_Eᵀ`, the observation's noise mapped into `h`) has the innovation covariance
//! `S = Σ_a Σ_b H_a P_ab H_bᵀ + N`; two measurements `a`, `b` of one scan have the cross
//! covariance `Σ H_a P H_bᵀ` (their noises are independent).

use nalgebra::{Matrix3, Vector3};

use super::SpMapFilter;
use crate::EstimatorError;
use crate::checks::symmetrize3;
use crate::measurement::MeasurementLinearization;

/// One block of a measurement's Jacobian: `H_b = ∂h/∂p_b` for the state element whose
/// perturbation starts at `offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JacobianBlock {
    /// First row (and column) of the element's perturbation in the state.
    pub offset: usize,
    /// The element's degrees of freedom (1 to 3): the block's meaningful columns.
    pub dof: usize,
    /// `∂h/∂p_b`, padded: rows `0..dim` of the measurement and columns `0..dof` meaningful.
    pub jacobian: Matrix3<f64>,
}

/// One measurement of a [`MeasurementBatch`], borrowed.
#[derive(Debug, Clone, Copy)]
pub struct MeasurementRef<'a> {
    /// The dimension of `h` (1 to 3).
    pub dim: usize,
    /// `h` at the current estimate (angles wrapped).
    pub h: &'a Vector3<f64>,
    /// Its noise covariance `N` (`dim x dim`, padded).
    pub noise: &'a Matrix3<f64>,
    /// Its Jacobian blocks.
    pub blocks: &'a [JacobianBlock],
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    dim: usize,
    h: Vector3<f64>,
    noise: Matrix3<f64>,
    first_block: usize,
    end_block: usize,
}

/// Measurements stacked for one correction ([`SpMapFilter::correct`]), stored flat so that
/// a batch reused from step to step does not allocate.
#[derive(Debug, Clone, Default)]
pub struct MeasurementBatch {
    entries: Vec<Entry>,
    blocks: Vec<JacobianBlock>,
}

impl MeasurementBatch {
    /// An empty batch.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Empties the batch, keeping its buffers.
    pub fn clear(&mut self) {
        self.entries.clear();
        self.blocks.clear();
    }

    /// Adds a measurement of dimension `dim` with innovation `h`, noise `noise` and the
    /// Jacobian `blocks` (in any order; two blocks on the same columns add up).
    ///
    /// # Errors
    /// [`EstimatorError::InvalidMeasurement`] for a dimension or a block dof outside 1 to 3,
    /// or no block at all.
    pub fn push(
        &mut self,
        dim: usize,
        h: &Vector3<f64>,
        noise: &Matrix3<f64>,
        blocks: &[JacobianBlock],
    ) -> Result<(), EstimatorError> {
        if !(1..=3).contains(&dim) {
            return Err(EstimatorError::InvalidMeasurement(format!(
                "dimension {dim} (must be 1 to 3)"
            )));
        }
        if blocks.is_empty() {
            return Err(EstimatorError::InvalidMeasurement("no Jacobian block".into()));
        }
        if let Some(b) = blocks.iter().find(|b| !(1..=3).contains(&b.dof)) {
            return Err(EstimatorError::InvalidMeasurement(format!(
                "block at offset {} has {} dof (must be 1 to 3)",
                b.offset, b.dof
            )));
        }
        let first_block = self.blocks.len();
        self.blocks.extend_from_slice(blocks);
        self.entries.push(Entry {
            dim,
            h: *h,
            noise: *noise,
            first_block,
            end_block: self.blocks.len(),
        });
        Ok(())
    }

    /// Adds a pairing of an observation with one element: the robot block (offset 0) and
    /// the element's (see [`SpMapFilter::pairing_blocks`]).
    pub fn push_pairing(&mut self, l: &MeasurementLinearization, blocks: &[JacobianBlock; 2]) {
        let first_block = self.blocks.len();
        self.blocks.extend_from_slice(blocks);
        self.entries.push(Entry {
            dim: l.dim,
            h: l.h,
            noise: l.noise,
            first_block,
            end_block: self.blocks.len(),
        });
    }

    /// The number of measurements.
    #[must_use]
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the batch is empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The stacked dimension `Σ dim` (the rows of the stacked `h`).
    #[must_use]
    pub fn rows(&self) -> usize {
        self.entries.iter().map(|e| e.dim).sum()
    }

    /// Measurement `i`.
    ///
    /// # Panics
    /// If `i >= len()`.
    #[must_use]
    pub fn get(&self, i: usize) -> MeasurementRef<'_> {
        let e = &self.entries[i];
        MeasurementRef {
            dim: e.dim,
            h: &e.h,
            noise: &e.noise,
            blocks: &self.blocks[e.first_block..e.end_block],
        }
    }

    /// The measurements in order.
    pub fn iter(&self) -> impl Iterator<Item = MeasurementRef<'_>> {
        (0..self.len()).map(|i| self.get(i))
    }

    /// Checks every block against a state of dimension `n`.
    pub(crate) fn check_within(&self, n: usize) -> Result<(), EstimatorError> {
        match self.blocks.iter().find(|b| b.offset + b.dof > n) {
            Some(b) => Err(EstimatorError::InvalidMeasurement(format!(
                "block at offset {} with {} dof is outside the state of dimension {n}",
                b.offset, b.dof
            ))),
            None => Ok(()),
        }
    }
}

impl SpMapFilter {
    /// The Jacobian blocks of a pairing with element `e`: `H_R` at the robot (offset 0, 3
    /// dof) and `H_F` at the element.
    #[must_use]
    pub fn pairing_blocks(&self, l: &MeasurementLinearization, e: usize) -> [JacobianBlock; 2] {
        let el = &self.elements[e];
        [
            JacobianBlock { offset: 0, dof: 3, jacobian: l.wrt_robot },
            JacobianBlock { offset: el.offset, dof: el.kind.dof(), jacobian: l.wrt_feature },
        ]
    }

    /// `S = Σ_a Σ_b H_a P_ab H_bᵀ + noise` of one measurement, symmetrised.
    #[must_use]
    pub fn innovation_covariance(
        &self,
        blocks: &[JacobianBlock],
        noise: &Matrix3<f64>,
    ) -> Matrix3<f64> {
        let mut s = Matrix3::zeros();
        for a in blocks {
            for b in blocks {
                s += a.jacobian
                    * self.block(a.offset, a.dof, b.offset, b.dof)
                    * b.jacobian.transpose();
            }
        }
        symmetrize3(&(s + noise))
    }

    /// `Σ_a Σ_b H_a P_ab H_bᵀ` of two measurements (their cross covariance; the noises of two
    /// observations are independent).
    #[must_use]
    pub fn cross_covariance(&self, a: &[JacobianBlock], b: &[JacobianBlock]) -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for x in a {
            for y in b {
                out += x.jacobian
                    * self.block(x.offset, x.dof, y.offset, y.dof)
                    * y.jacobian.transpose();
            }
        }
        out
    }
}
