//! The batched EKF correction (paper Eq. 12) of a [`MeasurementBatch`]: every measurement of
//! a step stacked into one update over the columns of `P` its Jacobian blocks involve.

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, MatMut, MatRef, Par};

use super::{MeasurementBatch, SpMapFilter};
use crate::EstimatorError;

/// The buffers of [`SpMapFilter::correct`]: kept between steps so that the hot loop does
/// not allocate once they have grown to the run's sizes.
#[derive(Debug, Clone, Default)]
pub(super) struct Workspace {
    /// `C = P Hᵀ`, then `K = C L⁻ᵀ` in place (`n x m`, column-major).
    k: Vec<f64>,
    /// `S`, then its Cholesky factor `L` in the lower triangle (`m x m`, column-major).
    s: Vec<f64>,
    /// `h`, then `y = L⁻¹ h`.
    y: Vec<f64>,
    /// The correction `p̂ = −K y`.
    dp: Vec<f64>,
    /// The columns of `P` the stacked `H` involves, sorted.
    cols: Vec<usize>,
    /// Those columns of `P` (`n x cols`, column-major).
    g: Vec<f64>,
    /// `H` at those columns, transposed (`cols x m`, column-major).
    hg: Vec<f64>,
    /// The rows of `K` that are not zero (a block-diagonal covariance leaves most zero).
    support: Vec<usize>,
    /// `K` at those rows (`support x m`, column-major), and `K Kᵀ` there.
    ks: Vec<f64>,
    kk: Vec<f64>,
}

/// Cholesky factorisation in place of the `m x m` column-major symmetric `a` (lower
/// triangle read and overwritten with `L`); `Err(k)` at the first pivot `k` that is not
/// positive.
fn cholesky_in_place(a: &mut [f64], m: usize) -> Result<(), usize> {
    // Right-looking, column by column: every inner loop runs down a contiguous column.
    for j in 0..m {
        let d = a[j * m + j];
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let d = d.sqrt();
        a[j * m + j] = d;
        for i in j + 1..m {
            a[j * m + i] /= d;
        }
        for k in j + 1..m {
            let (left, right) = a.split_at_mut(k * m);
            let lj = &left[j * m..(j + 1) * m];
            let f = lj[k];
            if f != 0.0 {
                for (x, l) in right[k..m].iter_mut().zip(&lj[k..m]) {
                    *x -= l * f;
                }
            }
        }
    }
    Ok(())
}

impl SpMapFilter {
    /// The EKF correction (paper Eq. 12) with every measurement of `batch` stacked into one
    /// update: `C = P Hᵀ`, `S = H C + N = L Lᵀ`, `K = C L⁻ᵀ`, `p̂ = −K L⁻¹ h`,
    /// `P ← P − K Kᵀ`; then `x̂ ← x̂ ⊕ Bᵀ p̂` for the robot and every element. Returns
    /// `(hᵀ S⁻¹ h, dim h)`; the noises of different measurements are independent (`N` block
    /// diagonal).
    ///
    /// `C` is read from the columns of `P` the Jacobian blocks involve only; the downdate
    /// touches the lower triangle only (see the module docs); the buffers are the filter's
    /// workspace. The state is unchanged if `S` is not positive definite.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidMeasurement`] for a block outside the state,
    /// [`EstimatorError::NotPositiveDefinite`] for an `S` that is not positive definite,
    /// [`EstimatorError::Diverged`] for a non-finite gain.
    pub fn correct(&mut self, batch: &MeasurementBatch) -> Result<(f64, usize), EstimatorError> {
        let m = batch.rows();
        if m == 0 {
            return Ok((0.0, 0));
        }
        batch.check_within(self.dim())?;
        let mut ws = std::mem::take(&mut self.workspace);
        let out = self.correct_with(batch, m, &mut ws);
        self.workspace = ws;
        out
    }

    #[allow(non_snake_case, reason = "the paper's symbols")]
    fn correct_with(
        &mut self,
        batch: &MeasurementBatch,
        m: usize,
        ws: &mut Workspace,
    ) -> Result<(f64, usize), EstimatorError> {
        let n = self.dim();
        ws.y.clear();
        for meas in batch.iter() {
            ws.y.extend_from_slice(&meas.h.as_slice()[..meas.dim]);
        }
        // C = P H_xᵀ (n x m) from the few columns of P that H_x involves: gathered once into
        // G (n x g), then C = G H_G (one faer product). A column's part below the diagonal is
        // contiguous; its part above it is a row of the lower triangle, gathered column by
        // column of P (each column's memory visited once, in order).
        ws.cols.clear();
        for meas in batch.iter() {
            for b in meas.blocks {
                ws.cols.extend(b.offset..b.offset + b.dof);
            }
        }
        ws.cols.sort_unstable();
        ws.cols.dedup();
        let g = ws.cols.len();
        ws.g.clear();
        ws.g.resize(n * g, 0.0);
        for (a, &c) in ws.cols.iter().enumerate() {
            let out = &mut ws.g[a * n..(a + 1) * n];
            match self.p.col(c).try_as_col_major() {
                Some(col) => out[c..].copy_from_slice(&col.as_slice()[c..]),
                None => {
                    for (i, o) in out.iter_mut().enumerate().skip(c) {
                        *o = self.p[(i, c)];
                    }
                }
            }
        }
        let last = ws.cols.last().copied().unwrap_or(0);
        for i in 0..last {
            // P[c, i] for the gathered columns c > i: entries of column i of P.
            let first = ws.cols.partition_point(|&c| c <= i);
            for a in first..g {
                let c = ws.cols[a];
                ws.g[a * n + i] = self.p[(c, i)];
            }
        }
        // H_G (g x m): row q of H_x at the gathered columns.
        ws.hg.clear();
        ws.hg.resize(g * m, 0.0);
        let mut q0 = 0;
        for meas in batch.iter() {
            for r in 0..meas.dim {
                let q = q0 + r;
                for b in meas.blocks {
                    let a0 = ws.cols.partition_point(|&c| c < b.offset);
                    for k in 0..b.dof {
                        ws.hg[q * g + a0 + k] += b.jacobian[(r, k)];
                    }
                }
            }
            q0 += meas.dim;
        }
        ws.k.clear();
        ws.k.resize(n * m, 0.0);
        matmul(
            MatMut::from_column_major_slice_mut(&mut ws.k[..], n, m),
            Accum::Replace,
            MatRef::from_column_major_slice(&ws.g[..], n, g),
            MatRef::from_column_major_slice(&ws.hg[..], g, m),
            1.0,
            Par::Seq,
        );
        // S = H_x C + N (m x m), the noises of different measurements independent (block
        // diagonal N). Each row's product is summed block by block.
        ws.s.clear();
        ws.s.resize(m * m, 0.0);
        for col in 0..m {
            let c = &ws.k[col * n..(col + 1) * n];
            let mut q0 = 0;
            for meas in batch.iter() {
                for r in 0..meas.dim {
                    let mut acc: Option<f64> = None;
                    for b in meas.blocks {
                        let part: f64 =
                            (0..b.dof).map(|k| b.jacobian[(r, k)] * c[b.offset + k]).sum();
                        acc = Some(acc.map_or(part, |s| s + part));
                    }
                    ws.s[col * m + q0 + r] = acc.unwrap_or(0.0);
                }
                q0 += meas.dim;
            }
        }
        let mut q0 = 0;
        for meas in batch.iter() {
            for r in 0..meas.dim {
                for c in 0..meas.dim {
                    ws.s[(q0 + c) * m + q0 + r] += meas.noise[(r, c)];
                }
            }
            q0 += meas.dim;
        }
        for j in 0..m {
            for i in j + 1..m {
                let v = 0.5 * (ws.s[j * m + i] + ws.s[i * m + j]);
                ws.s[j * m + i] = v;
                ws.s[i * m + j] = v;
            }
        }
        cholesky_in_place(&mut ws.s, m).map_err(|k| EstimatorError::NotPositiveDefinite {
            what: "innovation covariance S",
            why: format!(
                "Cholesky failed (pivot {k} of {m} not positive) for {} measurement(s)",
                batch.len()
            ),
        })?;
        // K = C L⁻ᵀ (that is Kᵀ = L⁻¹ Cᵀ) and y = L⁻¹ h, by faer's blocked triangular
        // solves in place: never an explicit inverse.
        let L = MatRef::from_column_major_slice(&ws.s[..], m, m);
        solve_lower_triangular_in_place(
            L,
            MatMut::from_column_major_slice_mut(&mut ws.k[..], n, m).transpose_mut(),
            Par::Seq,
        );
        solve_lower_triangular_in_place(
            L,
            MatMut::from_column_major_slice_mut(&mut ws.y[..], m, 1),
            Par::Seq,
        );
        // P − K Kᵀ and the correction are finite if K and y are (P was): an O(N m) check,
        // made before anything changes.
        if !(ws.k.iter().all(|v| v.is_finite()) && ws.y.iter().all(|v| v.is_finite())) {
            return Err(EstimatorError::Diverged { step: "update" });
        }
        let nis: f64 = ws.y.iter().map(|v| v * v).sum();
        // p̂ = −K y.
        ws.dp.clear();
        ws.dp.resize(n, 0.0);
        for j in 0..m {
            let yj = ws.y[j];
            for (d, k) in ws.dp.iter_mut().zip(&ws.k[j * n..(j + 1) * n]) {
                *d -= k * yj;
            }
        }
        // P ← P − K Kᵀ: a symmetric rank-m downdate of the lower triangle only, by faer's
        // triangular product (it was 8 % faster than column panels of rectangular products
        // at state dimension 2000 once everything else was fast).
        self.touch();
        self.upper_stale = true;
        // Rows of K that are zero change nothing: with a covariance that is block diagonal
        // (the optimistic tree) only the blocks the measurements touch are downdated, in
        // `O(s² m)` for `s` rows, not `O(N² m)`.
        ws.support.clear();
        ws.support.extend((0..n).filter(|&i| (0..m).any(|j| ws.k[j * n + i] != 0.0)));
        let sn = ws.support.len();
        if 2 * sn <= n {
            ws.ks.clear();
            ws.ks.resize(sn * m, 0.0);
            for j in 0..m {
                for (a, &i) in ws.support.iter().enumerate() {
                    ws.ks[j * sn + a] = ws.k[j * n + i];
                }
            }
            ws.kk.clear();
            ws.kk.resize(sn * sn, 0.0);
            let Ks = MatRef::from_column_major_slice(&ws.ks[..], sn, m);
            matmul(
                MatMut::from_column_major_slice_mut(&mut ws.kk[..], sn, sn),
                Accum::Replace,
                Ks,
                Ks.transpose(),
                1.0,
                Par::Seq,
            );
            for (b, &c) in ws.support.iter().enumerate() {
                for (a, &r) in ws.support.iter().enumerate().skip(b) {
                    self.p[(r, c)] -= ws.kk[b * sn + a];
                }
            }
        } else {
            let K = MatRef::from_column_major_slice(&ws.k[..], n, m);
            triangular::matmul(
                self.p.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                K,
                BlockStructure::Rectangular,
                K.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                Par::Seq,
            );
        }
        if self.config.reset && self.config.state_form == crate::StateForm::Perturbation {
            self.reset(&ws.dp);
        }
        self.apply_correction(&ws.dp)?;
        self.check_finite("update", 0..0)?;
        Ok((nis, m))
    }
}

impl SpMapFilter {
    /// The reset of the perturbations after the correction `dp` (see
    /// [`EkfConfig::reset`](crate::EkfConfig::reset)): every 3-dof block (the robot, frames,
    /// oriented points) turns by `−Δθ`, `P ← G P Gᵀ` with `G` block diagonal,
    /// `G_E = J2⊕{⊖p̂_E, 0}`. Points and segments keep their frames' headings (`G = I`).
    fn reset(&mut self, dp: &[f64]) {
        self.sync_upper();
        self.touch();
        let n = self.dim();
        let mut blocks = vec![(0usize, dp[2])];
        blocks.extend(
            self.elements
                .iter()
                .filter(|e| e.kind.dof() == 3)
                .map(|e| (e.offset, dp[e.offset + 2])),
        );
        for (o, dtheta) in blocks {
            let (s, c) = dtheta.sin_cos();
            // Rows then columns: [x', y'] = [[c, s], [−s, c]] [x, y].
            for j in 0..n {
                let (x, y) = (self.p[(o, j)], self.p[(o + 1, j)]);
                self.p[(o, j)] = c * x + s * y;
                self.p[(o + 1, j)] = -s * x + c * y;
            }
            for i in 0..n {
                let (x, y) = (self.p[(i, o)], self.p[(i, o + 1)]);
                self.p[(i, o)] = c * x + s * y;
                self.p[(i, o + 1)] = -s * x + c * y;
            }
        }
        self.symmetrize();
    }
}

#[cfg(test)]
mod tests {
    use super::cholesky_in_place;

    #[test]
    fn cholesky_factors_and_reports_the_failing_pivot() {
        // [[4, 2], [2, 3]] = L Lᵀ with L = [[2, 0], [1, √2]].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        cholesky_in_place(&mut a, 2).expect("positive definite");
        assert!((a[0] - 2.0).abs() < 1e-15 && (a[1] - 1.0).abs() < 1e-15);
        assert!((a[3] - 2f64.sqrt()).abs() < 1e-15);
        let mut b = vec![1.0, 2.0, 2.0, 1.0];
        assert_eq!(cholesky_in_place(&mut b, 2), Err(1));
    }
}
