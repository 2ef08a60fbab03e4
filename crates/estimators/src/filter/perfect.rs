//! The perfect (noise-free, `R = 0`) update: constraints applied exactly, for shape
//! constraints (Section 3.1) and for fusing a local map's features with the global map's
//! (map joining, Section 3.2). With no noise, `S = H P Hᵀ` is singular whenever a
//! constraint is already enforced (by an earlier perfect update, or by two stacked
//! constraints that imply each other), so the update never inverts `S`:
//!
//! every row is normalised by its variance *as if the blocks it involves were independent*
//! (`Σ_b (H_b P_bb H_bᵀ)_rr`), a Cholesky factor of the normalised `S̃` is grown row by row,
//! and a row whose conditional variance given the rows kept before it is below the tolerance
//! is dropped as already enforced (rank-revealing, in stacking order); what it left of `h` is
//! reported. With `S̃_K = L Lᵀ` over the kept rows, `G = P H_Kᵀ D_K L⁻ᵀ`,
//! `y = L⁻¹ D_K h_K`, `p̂ = −G y` and `P ← P − G Gᵀ`, mirrored to exact symmetry afterwards.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use nalgebra::{Matrix3, Vector3};

use super::{JacobianBlock, MeasurementBatch, SpMapFilter};
use crate::EstimatorError;

/// What a perfect update did, per stacked row.
#[derive(Debug, Clone, PartialEq)]
pub struct PerfectOutcome {
    /// Whether each row (in stacking order) was applied.
    pub kept: Vec<bool>,
    /// What each dropped row left of `h` (0 for kept rows): rounding and linearisation,
    /// which the filter can no longer correct.
    pub residual: Vec<f64>,
}

/// Grows the lower Cholesky factor `l` (`k x k`, row-major, over `kept` rows) by row `r` of
/// the normalised `s` if its conditional variance exceeds `tol`. Returns `(accepted, row of
/// L⁻¹ s[kept, r])`.
fn try_grow(
    l: &mut Vec<Vec<f64>>,
    kept: &[usize],
    s: &Mat<f64>,
    r: usize,
    tol: f64,
) -> (bool, Vec<f64>) {
    let k = kept.len();
    let mut x = vec![0.0; k];
    for i in 0..k {
        let mut acc = s[(kept[i], r)];
        for j in 0..i {
            acc -= l[i][j] * x[j];
        }
        x[i] = acc / l[i][i];
    }
    let c = s[(r, r)] - x.iter().map(|v| v * v).sum::<f64>();
    if c > tol && c.is_finite() {
        let mut row = x.clone();
        row.push(c.sqrt());
        l.push(row);
        (true, x)
    } else {
        (false, x)
    }
}

impl SpMapFilter {
    /// `S = Σ_a Σ_b H_a P_ab H_bᵀ` of one noise-free measurement (symmetrised), and the
    /// reference scales `Σ_b (H_b P_bb H_bᵀ)_rr` of its rows.
    #[must_use]
    pub fn perfect_covariance(
        &self,
        blocks: &[JacobianBlock],
        dim: usize,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut s = Matrix3::zeros();
        let mut reference = Vector3::zeros();
        for a in blocks {
            for b in blocks {
                let p = self.block(a.offset, a.dof, b.offset, b.dof);
                let c = a.jacobian * p * b.jacobian.transpose();
                s += c;
                if a.offset == b.offset {
                    for r in 0..dim {
                        reference[r] += c[(r, r)];
                    }
                }
            }
        }
        (0.5 * (s + s.transpose()), reference)
    }

    /// `hᵀ S⁻¹ h` of one noise-free measurement over its rows that are not degenerate
    /// (normalised and rank-revealing as the update is), and their number.
    #[must_use]
    pub fn perfect_distance(
        &self,
        blocks: &[JacobianBlock],
        dim: usize,
        h: &Vector3<f64>,
        tol: f64,
    ) -> (f64, usize) {
        let (s, reference) = self.perfect_covariance(blocks, dim);
        let d: Vec<f64> = (0..dim)
            .map(|r| if reference[r] > 0.0 { 1.0 / reference[r].sqrt() } else { 0.0 })
            .collect();
        let sn = Mat::from_fn(dim, dim, |i, j| d[i] * s[(i, j)] * d[j]);
        let mut l = Vec::new();
        let mut kept = Vec::new();
        let mut y: Vec<f64> = Vec::new();
        for (r, &dr) in d.iter().enumerate() {
            if dr == 0.0 {
                continue;
            }
            let (ok, x) = try_grow(&mut l, &kept, &sn, r, tol);
            if ok {
                let k = kept.len();
                let hr = dr * h[r];
                let yr = (hr - x.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>()) / l[k][k];
                y.push(yr);
                kept.push(r);
            }
        }
        (y.iter().map(|v| v * v).sum(), kept.len())
    }

    /// The perfect correction with every measurement of `batch` (their noise is ignored),
    /// rows whose normalised conditional variance is below `tol` dropped (see the module
    /// docs). `step` names the operation in a divergence error.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidMeasurement`] for a block outside the state,
    /// [`EstimatorError::Diverged`] for a non-finite gain or result.
    #[allow(non_snake_case, reason = "the paper's symbols")]
    pub fn correct_perfect(
        &mut self,
        batch: &MeasurementBatch,
        tol: f64,
        step: &'static str,
    ) -> Result<PerfectOutcome, EstimatorError> {
        batch.check_within(self.dim())?;
        self.sync_upper(); // reads and updates the full matrix
        let n = self.dim();
        let m = batch.rows();
        // C = P Hᵀ (n x m), block by block.
        let mut C = Mat::<f64>::zeros(n, m);
        let mut h = vec![0.0; m];
        let mut reference = vec![0.0; m];
        let mut q = 0;
        for meas in batch.iter() {
            let (_, ref_c) = self.perfect_covariance(meas.blocks, meas.dim);
            for r in 0..meas.dim {
                h[q + r] = meas.h[r];
                reference[q + r] = ref_c[r];
                for b in meas.blocks {
                    for i in 0..n {
                        let mut acc = self.get(i, b.offset) * b.jacobian[(r, 0)];
                        for k in 1..b.dof {
                            acc += self.get(i, b.offset + k) * b.jacobian[(r, k)];
                        }
                        C[(i, q + r)] += acc;
                    }
                }
            }
            q += meas.dim;
        }
        // S = H C (m x m), symmetrised, normalised by the reference scales.
        let d: Vec<f64> =
            reference.iter().map(|&v| if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }).collect();
        let mut S = Mat::<f64>::zeros(m, m);
        let mut q = 0;
        for meas in batch.iter() {
            for r in 0..meas.dim {
                for col in 0..m {
                    let mut acc = 0.0;
                    for b in meas.blocks {
                        let mut part = b.jacobian[(r, 0)] * C[(b.offset, col)];
                        for k in 1..b.dof {
                            part += b.jacobian[(r, k)] * C[(b.offset + k, col)];
                        }
                        acc += part;
                    }
                    S[(q + r, col)] = acc;
                }
            }
            q += meas.dim;
        }
        let Sn = Mat::from_fn(m, m, |i, j| 0.5 * (S[(i, j)] + S[(j, i)]) * d[i] * d[j]);
        // Rank-revealing Cholesky in stacking order.
        let mut L: Vec<Vec<f64>> = Vec::new();
        let mut kept_rows: Vec<usize> = Vec::new();
        let mut y: Vec<f64> = Vec::new();
        let mut kept = vec![false; m];
        let mut residual = vec![0.0; m];
        for r in 0..m {
            let hr = d[r] * h[r];
            if d[r] == 0.0 {
                residual[r] = h[r];
                continue;
            }
            let (ok, x) = try_grow(&mut L, &kept_rows, &Sn, r, tol);
            let cond = hr - x.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>();
            if ok {
                let k = kept_rows.len();
                y.push(cond / L[k][k]);
                kept_rows.push(r);
                kept[r] = true;
            } else {
                residual[r] = cond / d[r];
            }
        }
        let k = kept_rows.len();
        if k == 0 {
            return Ok(PerfectOutcome { kept, residual });
        }
        // Gᵀ = L⁻¹ D_K C_Kᵀ (k x n), by forward substitution.
        let mut Gt = Mat::<f64>::zeros(k, n);
        for i in 0..k {
            let r = kept_rows[i];
            for col in 0..n {
                let mut acc = d[r] * C[(col, r)];
                for j in 0..i {
                    acc -= L[i][j] * Gt[(j, col)];
                }
                Gt[(i, col)] = acc / L[i][i];
            }
        }
        let finite = (0..n).all(|j| (0..k).all(|i| Gt[(i, j)].is_finite()))
            && y.iter().all(|v| v.is_finite());
        if !finite {
            return Err(EstimatorError::Diverged { step });
        }
        let yv = Mat::from_fn(k, 1, |i, _| y[i]);
        let mut dp = Mat::<f64>::zeros(n, 1);
        matmul(dp.as_mut(), Accum::Replace, Gt.transpose(), yv.as_ref(), -1.0, Par::Seq);
        matmul(self.full_mut(), Accum::Add, Gt.transpose(), Gt.as_ref(), -1.0, Par::Seq);
        self.symmetrize();
        let dpv: Vec<f64> = (0..n).map(|i| dp[(i, 0)]).collect();
        self.apply_correction(&dpv)?;
        self.check_finite(step, 0..0)?;
        Ok(PerfectOutcome { kept, residual })
    }
}
