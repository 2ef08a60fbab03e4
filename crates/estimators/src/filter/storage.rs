//! The covariance's storage: the lower triangle as the covariance, the upper one a mirror
//! while it is valid (see the module docs of [`super`], "The fast core"), and the passes over
//! both triangles, in cache blocks down the columns of the column-major matrix.

use faer::{Mat, MatRef};
use nalgebra::Matrix3;

use super::SpMapFilter;
use crate::EstimatorError;

impl SpMapFilter {
    /// `P[i, j]`, read from the lower triangle.
    #[inline]
    #[must_use]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i >= j { self.p[(i, j)] } else { self.p[(j, i)] }
    }

    /// Sets `P[i, j]` and `P[j, i]`: the lower triangle, and the upper one while it is a
    /// valid mirror.
    #[inline]
    pub(super) fn set(&mut self, i: usize, j: usize, v: f64) {
        let (a, b) = if i >= j { (i, j) } else { (j, i) };
        self.p[(a, b)] = v;
        if !self.upper_stale {
            self.p[(b, a)] = v;
        }
    }

    /// Forgets the cached full covariance: `p` is about to change.
    pub(super) fn touch(&mut self) {
        self.full.take();
    }

    /// Grows the state by `d` zero rows and columns, the capacity by doubling (amortised:
    /// the matrix is copied only when the capacity runs out).
    pub(super) fn grow(&mut self, d: usize) {
        self.touch();
        let n = self.dim();
        if n + d > self.capacity {
            let capacity = (n + d).max(2 * self.capacity).max(32);
            self.p.reserve(capacity, capacity);
            self.capacity = capacity;
        }
        self.p.resize_with(n + d, n + d, |_, _| 0.0);
    }

    /// Makes the upper triangle a valid mirror of the lower one again (`O(N²)`, in cache
    /// blocks), for code that works on the full matrix.
    pub fn sync_upper(&mut self) {
        if !self.upper_stale {
            return;
        }
        self.touch();
        self.for_each_block_pair(|lower, upper| *upper = *lower);
        self.upper_stale = false;
    }

    /// Runs `f(&mut P[i, j], &mut P[j, i])` for every `i > j`, in cache blocks of columns: a
    /// block below the diagonal is read in place, its mirror above it through a copy
    /// (`B x B`), so every access runs down a column of the column-major matrix.
    fn for_each_block_pair(&mut self, mut f: impl FnMut(&mut f64, &mut f64)) {
        const B: usize = 32;
        let n = self.dim();
        let mut mirror = [0.0f64; B * B];
        for jb in (0..n).step_by(B) {
            let je = (jb + B).min(n);
            // The diagonal block.
            for j in jb..je {
                for i in j + 1..je {
                    let (mut lo, mut up) = (self.p[(i, j)], self.p[(j, i)]);
                    f(&mut lo, &mut up);
                    self.p[(i, j)] = lo;
                    self.p[(j, i)] = up;
                }
            }
            for ib in (je..n).step_by(B) {
                let ie = (ib + B).min(n);
                // mirror[(i − ib) B + (j − jb)] = P[j, i]: column i, rows jb..je.
                for i in ib..ie {
                    let col = &self.p.col_as_slice(i)[jb..je];
                    mirror[(i - ib) * B..(i - ib) * B + (je - jb)].copy_from_slice(col);
                }
                for j in jb..je {
                    let col = &mut self.p.col_as_slice_mut(j)[ib..ie];
                    for (k, lo) in col.iter_mut().enumerate() {
                        f(lo, &mut mirror[k * B + (j - jb)]);
                    }
                }
                for i in ib..ie {
                    let col = &mut self.p.col_as_slice_mut(i)[jb..je];
                    col.copy_from_slice(&mirror[(i - ib) * B..(i - ib) * B + (je - jb)]);
                }
            }
        }
    }

    /// Column `j` of the covariance from the diagonal down, `P[j.., j]`: the lower
    /// triangle's part of the column, always valid, contiguous (`[k]` is `P[j + k, j]`).
    #[must_use]
    pub(crate) fn lower_column(&self, j: usize) -> &[f64] {
        &self.p.col_as_slice(j)[j..]
    }

    /// The 3x3 block `P[a.., b..]` (padded with zeros outside `da x db`).
    #[must_use]
    pub fn block(&self, a: usize, da: usize, b: usize, db: usize) -> Matrix3<f64> {
        let mut m = Matrix3::zeros();
        for i in 0..da {
            for j in 0..db {
                m[(i, j)] = self.get(a + i, b + j);
            }
        }
        m
    }

    /// Checks the estimates and the covariance rows `rows` (the ones a step changed; the
    /// others were finite before it) for non-finite values.
    ///
    /// # Errors
    /// [`EstimatorError::Diverged`] naming `step`.
    pub fn check_finite(
        &self,
        step: &'static str,
        rows: std::ops::Range<usize>,
    ) -> Result<(), EstimatorError> {
        let n = self.dim();
        let hi = rows.end.min(n);
        let lo = rows.start.min(hi);
        // Every `P[i, j]` with `i` in `rows`, read from the lower triangle column by column
        // (the matrix is column-major): `j ≤ i` in column `j`, `j > i` in column `i`.
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        let ok = self.robot.is_finite()
            && self.elements.iter().all(|e| e.estimate.is_finite())
            && (0..hi).all(|j| finite(&self.p.col_as_slice(j)[lo.max(j)..hi]))
            && (lo..hi).all(|i| finite(&self.p.col_as_slice(i)[i + 1..n]));
        if ok { Ok(()) } else { Err(EstimatorError::Diverged { step }) }
    }

    /// Exact symmetry of the full matrix: the two triangles averaged (after a full-matrix
    /// operation), or the lower one mirrored if the upper one is stale.
    pub fn symmetrize(&mut self) {
        self.touch();
        if self.upper_stale {
            self.sync_upper();
            return;
        }
        self.for_each_block_pair(|lower, upper| {
            let v = 0.5 * (*lower + *upper);
            *lower = v;
            *upper = v;
        });
    }

    /// The full covariance, mutable, for code that updates the whole matrix (the perfect
    /// update of shape constraints): the upper triangle is made valid first, and the caller
    /// must leave the matrix symmetric ([`symmetrize`](Self::symmetrize)).
    pub(crate) fn full_mut(&mut self) -> faer::MatMut<'_, f64> {
        self.sync_upper();
        self.touch();
        self.p.as_mut()
    }

    /// The full, exactly symmetric covariance (for inspection and tests): `P` itself while
    /// its upper triangle is valid, otherwise a mirrored copy made once and kept until the
    /// state changes.
    #[must_use]
    pub fn covariance(&self) -> MatRef<'_, f64> {
        if !self.upper_stale {
            return self.p.as_ref();
        }
        self.full
            .get_or_init(|| Mat::from_fn(self.dim(), self.dim(), |i, j| self.get(i, j)))
            .as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EkfConfig;
    use crate::filter::BasePolicy;
    use segslam_geometry::{Gaussian, Pose2};

    /// A filter of dimension `3 + 3 k` (`k` frames) whose covariance is `f(i, j)`.
    fn filled(k: usize, f: impl Fn(usize, usize) -> f64) -> SpMapFilter {
        let start = Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::identity() };
        let mut filter =
            SpMapFilter::new(&start, &EkfConfig::paper(), BasePolicy::World).expect("valid");
        for i in 0..k {
            filter.add_frame(Pose2::new(i as f64, 0.0, 0.0));
        }
        let n = filter.dim();
        assert_eq!(n, 3 + 3 * k);
        for j in 0..n {
            for i in 0..n {
                filter.p[(i, j)] = f(i, j);
            }
        }
        filter
    }

    /// The blocked passes over both triangles (blocks of 32, a dimension that is not a
    /// multiple of it) against the plain loops.
    #[test]
    fn the_blocked_mirror_and_average_match_the_plain_loops() {
        let f = |i: usize, j: usize| (i * 131 + j * 7) as f64 * 0.25 - (j * j) as f64;
        let mut filter = filled(33, f); // n = 102
        let n = filter.dim();
        filter.symmetrize();
        for j in 0..n {
            for i in 0..n {
                let want = if i == j { f(i, j) } else { 0.5 * (f(i, j) + f(j, i)) };
                assert_eq!(filter.p[(i, j)].to_bits(), want.to_bits(), "({i}, {j})");
            }
        }
        let mut filter = filled(33, f);
        filter.upper_stale = true;
        filter.sync_upper();
        assert!(!filter.upper_stale);
        for j in 0..n {
            for i in 0..n {
                let want = if i >= j { f(i, j) } else { f(j, i) };
                assert_eq!(filter.p[(i, j)].to_bits(), want.to_bits(), "({i}, {j})");
            }
        }
    }

    /// `check_finite` sees a non-finite entry of the rows it checks wherever it sits in the
    /// lower triangle, and ignores the rows it does not check and the (mirror) upper one.
    #[test]
    fn check_finite_reads_every_entry_of_its_rows_from_the_lower_triangle() {
        let n = 3 + 3 * 20;
        for (i, j) in [(0, 0), (5, 2), (2, 5), (40, 10), (10, 40), (62, 62), (62, 0)] {
            let mut filter = filled(20, |_, _| 1.0);
            let (a, b) = if i >= j { (i, j) } else { (j, i) };
            filter.p[(a, b)] = f64::NAN;
            for rows in [0..3, 0..n, 9..12, 40..41] {
                let hit = rows.contains(&i) || rows.contains(&j);
                assert_eq!(
                    filter.check_finite("test", rows.clone()).is_err(),
                    hit,
                    "{i} {j} {rows:?}"
                );
            }
        }
        let mut filter = filled(20, |_, _| 1.0);
        filter.p[(2, 50)] = f64::NAN; // upper triangle: not read
        assert!(filter.check_finite("test", 0..n).is_ok());
    }
}
