//! The SPMap EKF core shared by the global and the local EKF: a robot and a list of elements
//! (map features, and for the local EKF the old world frame) in one base frame, with the full
//! covariance of their perturbations in faer.
//!
//! Layout of the state: `[p_R (3) | p_E1 (dof_1) | p_E2 (dof_2) | ...]`, each element at its
//! `offset`.
//!
//! ## The fast core
//!
//! - **Lower triangle.** The lower triangle of `P` (diagonal included) is the covariance;
//!   the upper triangle is a mirror that is valid only while `upper_stale` is false. The
//!   EKF correction touches the lower triangle only; `O(N)` steps (prediction, new
//!   features, re-centring) write both triangles while the mirror is valid and the lower
//!   one only once it is stale. Whole-matrix consumers ([`SpMapFilter::covariance`], the
//!   health check) get an exactly symmetric matrix: `P` itself, or a mirrored copy made on
//!   demand and cached until the next change; code that works on the full matrix (the
//!   change of base, shape constraints) calls [`SpMapFilter::sync_upper`] first.
//! - **One batched update.** All pairings of a step are stacked into one correction:
//!   `C = P Hᵀ` from the few columns of `P` each pairing involves (the robot's 3 and its
//!   feature's `dof`: `H` is never formed), `S = H C + N = L Lᵀ` (a small Cholesky),
//!   `K = C L⁻ᵀ` in place, `p̂ = −K L⁻¹ h`, and the only `O(N²)` operation,
//!   `P ← P − K Kᵀ` on the lower triangle, by faer's triangular rank-k kernel with
//!   `Par::Seq`.
//! - **No allocation per step.** `C`/`K`, `S`, `y` and `p̂` live in a workspace reused
//!   from step to step (grown when the state or the number of pairings grows).
//! - **Amortised augmentation.** The covariance's capacity grows by doubling, so that adding
//!   a feature writes its new rows and columns (`O(N)`) without copying the matrix, except
//!   at the `O(log N)` reallocations.

use std::sync::OnceLock;

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nalgebra::{Matrix3, Vector3};
use segslam_association::joint::individual_distance;
use segslam_association::{Associator, CompatibilityModel, Hypothesis, Innovation, Pairing};
use segslam_geometry::{
    FeatureKind, Gaussian, Observation, Pose2, Segment, apply_perturbation, chi2_quantile,
    new_feature_jacobians,
};

use crate::estimator::{
    additive_to_perturbation, check_increment, check_observation, check_psd,
    perturbation_to_additive, symmetrize3,
};
use crate::frames::change_of_base;
use crate::measurement::{MeasurementLinearization, linearize_pairing};
use crate::{CovarianceHealth, EkfConfig, EstimatorError, FeatureId, MapFeature, UpdateReport};

/// One element of the state besides the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Element {
    pub(crate) kind: FeatureKind,
    /// `x̂_BE`: the element's frame in the filter's base frame.
    pub(crate) estimate: Pose2,
    /// First row of its perturbation in the state.
    pub(crate) offset: usize,
    pub(crate) id: FeatureId,
    pub(crate) label: Option<u64>,
    pub(crate) extent: Option<(f64, f64)>,
    /// The old world frame of the local EKF: never paired, never reported as a feature.
    pub(crate) anchor: bool,
}

/// The EKF state and the operations on it.
#[derive(Debug, Clone)]
pub(crate) struct SpMapFilter {
    /// `x̂_BR`: the robot in the base frame.
    pub(crate) robot: Pose2,
    pub(crate) elements: Vec<Element>,
    /// Covariance of the stacked perturbations: its lower triangle; the upper one mirrors it
    /// unless `upper_stale` (see the module docs). Read it with [`SpMapFilter::get`].
    pub(crate) p: Mat<f64>,
    /// Whether the upper triangle of `p` is out of date.
    upper_stale: bool,
    /// The full symmetric covariance while the upper triangle is stale, made on demand.
    full: OnceLock<Mat<f64>>,
    /// Row and column capacity reserved for `p`.
    capacity: usize,
    /// Buffers of the batched update, reused from step to step.
    workspace: Workspace,
    /// The feature indices of the current update, reused from step to step.
    feature_buf: Vec<usize>,
    /// Measurement form, segment gate, re-centring, which observations become features.
    pub(crate) config: EkfConfig,
    /// `χ²(d, new_feature_confidence)` for `d = 1, 2, 3`.
    new_feature_thresholds: Option<[f64; 3]>,
    next_id: u64,
}

/// The buffers of [`SpMapFilter::correct`]: kept between steps so that the hot loop does
/// not allocate once they have grown to the run's sizes.
#[derive(Debug, Clone, Default)]
struct Workspace {
    /// `C = P Hᵀ`, then `K = C L⁻ᵀ` in place (`n x m`, column-major).
    k: Vec<f64>,
    /// `S`, then its Cholesky factor `L` in the lower triangle (`m x m`, column-major).
    s: Vec<f64>,
    /// `h`, then `y = L⁻¹ h`.
    y: Vec<f64>,
    /// The correction `p̂ = −K y`.
    dp: Vec<f64>,
    /// Per stacked row: the columns of `P` it involves and its `H` entries there.
    rows: Vec<RowJacobian>,
    /// The columns of `P` the stacked `H` involves, sorted.
    cols: Vec<usize>,
    /// Those columns of `P` (`n x cols`, column-major).
    g: Vec<f64>,
    /// `H` at those columns, transposed (`cols x m`, column-major).
    hg: Vec<f64>,
}

/// Width of the point distance gate in bounding standard deviations (see
/// [`View::geometric_gate`]).
const POINT_GATE_SIGMAS: f64 = 10.0;

/// One row of the stacked `H`: nonzero only at the robot's 3 columns and at one element's
/// `dof` columns.
#[derive(Debug, Clone, Copy, Default)]
struct RowJacobian {
    /// `H_R` row.
    robot: [f64; 3],
    /// First column of the element.
    offset: usize,
    /// The element's dof.
    dof: usize,
    /// `H_F` row (first `dof` entries).
    feature: [f64; 3],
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
    /// A filter whose base frame is the world, the robot at `initial` (additive covariance).
    pub(crate) fn new(
        initial: &Gaussian<Pose2>,
        config: &EkfConfig,
    ) -> Result<Self, EstimatorError> {
        config.validate()?;
        if !initial.mean.is_finite() {
            return Err(EstimatorError::NonFinite { what: "initial robot pose", value: f64::NAN });
        }
        check_psd(&initial.cov, "initial robot covariance")?;
        let prr = additive_to_perturbation(&initial.mean, &initial.cov);
        let new_feature_thresholds = match config.new_feature_confidence {
            None => None,
            Some(c) => {
                let q = |d: f64| {
                    chi2_quantile(d, c).map_err(|_| EstimatorError::Config {
                        what: "new_feature_confidence",
                        value: c.to_string(),
                        why: "must be in (0, 1)",
                    })
                };
                Some([q(1.0)?, q(2.0)?, q(3.0)?])
            }
        };
        Ok(Self {
            robot: initial.mean,
            elements: Vec::new(),
            p: Mat::from_fn(3, 3, |i, j| prr[(i, j)]),
            upper_stale: false,
            full: OnceLock::new(),
            capacity: 3,
            workspace: Workspace::default(),
            feature_buf: Vec::new(),
            config: *config,
            new_feature_thresholds,
            next_id: 0,
        })
    }

    pub(crate) fn dim(&self) -> usize {
        self.p.nrows()
    }

    /// A filter whose base frame may leave the world ([`new`](Self::new) then
    /// [`add_anchor`](Self::add_anchor)): the local and robocentric EKFs.
    pub(crate) fn anchored(
        initial: &Gaussian<Pose2>,
        config: &EkfConfig,
    ) -> Result<Self, EstimatorError> {
        let mut filter = Self::new(initial, config)?;
        filter.add_anchor();
        Ok(filter)
    }

    /// Adds the old world frame as an element: at the start the base *is* the world, so it
    /// sits at the origin with zero covariance (the local EKF).
    fn add_anchor(&mut self) {
        let n = self.dim();
        self.grow(3);
        self.elements.push(Element {
            kind: FeatureKind::Robot,
            estimate: Pose2::IDENTITY,
            offset: n,
            id: FeatureId(u64::MAX),
            label: None,
            extent: None,
            anchor: true,
        });
    }

    fn anchor(&self) -> Option<&Element> {
        self.elements.iter().find(|e| e.anchor)
    }

    /// The old world frame's estimate in the current base, if the filter has one.
    pub(crate) fn anchor_estimate(&self) -> Option<Pose2> {
        self.anchor().map(|e| e.estimate)
    }

    /// `P[i, j]`, read from the lower triangle.
    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        if i >= j { self.p[(i, j)] } else { self.p[(j, i)] }
    }

    /// Sets `P[i, j]` and `P[j, i]`: the lower triangle, and the upper one while it is a
    /// valid mirror.
    #[inline]
    fn set(&mut self, i: usize, j: usize, v: f64) {
        let (a, b) = if i >= j { (i, j) } else { (j, i) };
        self.p[(a, b)] = v;
        if !self.upper_stale {
            self.p[(b, a)] = v;
        }
    }

    /// Forgets the cached full covariance: `p` is about to change.
    fn touch(&mut self) {
        self.full.take();
    }

    /// Grows the state by `d` zero rows and columns, the capacity by doubling (amortised:
    /// the matrix is copied only when the capacity runs out).
    fn grow(&mut self, d: usize) {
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
    pub(crate) fn sync_upper(&mut self) {
        if !self.upper_stale {
            return;
        }
        self.touch();
        const B: usize = 64;
        let n = self.dim();
        for jb in (0..n).step_by(B) {
            for ib in (jb..n).step_by(B) {
                for j in jb..(jb + B).min(n) {
                    for i in ib.max(j + 1)..(ib + B).min(n) {
                        self.p[(j, i)] = self.p[(i, j)];
                    }
                }
            }
        }
        self.upper_stale = false;
    }

    /// The 3x3 block `P[a.., b..]` (padded with zeros outside `da x db`).
    fn block(&self, a: usize, da: usize, b: usize, db: usize) -> Matrix3<f64> {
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
    pub(crate) fn check_finite(
        &self,
        step: &'static str,
        rows: std::ops::Range<usize>,
    ) -> Result<(), EstimatorError> {
        let n = self.dim();
        let ok = self.robot.is_finite()
            && self.elements.iter().all(|e| e.estimate.is_finite())
            && (0..n).all(|j| rows.clone().all(|i| self.get(i, j).is_finite()));
        if ok { Ok(()) } else { Err(EstimatorError::Diverged { step }) }
    }

    /// Exact symmetry of the full matrix: the two triangles averaged (after a full-matrix
    /// operation), or the lower one mirrored if the upper one is stale.
    pub(crate) fn symmetrize(&mut self) {
        self.touch();
        if self.upper_stale {
            self.sync_upper();
            return;
        }
        let n = self.dim();
        for j in 0..n {
            for i in j + 1..n {
                let v = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                self.p[(i, j)] = v;
                self.p[(j, i)] = v;
            }
        }
    }

    /// Paper Eqs. 5-6 with SPMap perturbations: `x̂_R ← x̂_R ⊕ û`,
    /// `P_RR ← J P_RR Jᵀ + Q_d`, `P_RX ← J P_RX`, with `J = J_û` (the robot perturbation moved
    /// to the end of the increment) and `Q_d = J2⊕{⊖û, 0} Q J2⊕ᵀ` (the increment's additive
    /// noise as a perturbation at its end).
    pub(crate) fn predict(&mut self, u: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        check_increment(u, q)?;
        let j = u.j_transfer();
        let rot = u.inverse().j_compose_wrt_second();
        let qd = rot * q * rot.transpose();
        self.touch();
        let n = self.dim();
        // P_RX ← J P_RX: the robot columns' lower part (contiguous), mirrored while valid.
        for c in 3..n {
            let col = Vector3::new(self.p[(c, 0)], self.p[(c, 1)], self.p[(c, 2)]);
            let new = j * col;
            for r in 0..3 {
                self.set(c, r, new[r]);
            }
        }
        let prr = symmetrize3(&(j * self.block(0, 3, 0, 3) * j.transpose() + qd));
        for r in 0..3 {
            for c in 0..3 {
                self.p[(r, c)] = prr[(r, c)];
            }
        }
        self.robot = self.robot.compose(u);
        // Only the robot rows (and, mirrored, columns) changed.
        self.check_finite("predict", 0..3)
    }

    /// Linearises observation `obs` against element `e`.
    pub(crate) fn linearize(
        &self,
        obs: &Observation,
        e: usize,
    ) -> Result<MeasurementLinearization, EstimatorError> {
        let el = &self.elements[e];
        linearize_pairing(self.config.measurement, &self.robot, obs, &el.estimate, el.kind)
    }

    /// `S = H_x P H_xᵀ + noise` of one linearised pairing with element `e`.
    fn innovation_covariance(&self, l: &MeasurementLinearization, e: usize) -> Matrix3<f64> {
        let el = &self.elements[e];
        let (fo, fd) = (el.offset, el.kind.dof());
        let (hr, hf) = (&l.wrt_robot, &l.wrt_feature);
        let prr = self.block(0, 3, 0, 3);
        let prf = self.block(0, 3, fo, fd);
        let pff = self.block(fo, fd, fo, fd);
        let s = hr * prr * hr.transpose()
            + hr * prf * hf.transpose()
            + hf * prf.transpose() * hr.transpose()
            + hf * pff * hf.transpose()
            + l.noise;
        symmetrize3(&s)
    }

    /// `H_a P H_bᵀ` for two linearised pairings with elements `ea`, `eb`.
    fn cross(
        &self,
        la: &MeasurementLinearization,
        ea: usize,
        lb: &MeasurementLinearization,
        eb: usize,
    ) -> Matrix3<f64> {
        let (a, b) = (&self.elements[ea], &self.elements[eb]);
        let blocks = [(0, 3, &la.wrt_robot), (a.offset, a.kind.dof(), &la.wrt_feature)];
        let others = [(0, 3, &lb.wrt_robot), (b.offset, b.kind.dof(), &lb.wrt_feature)];
        let mut out = Matrix3::zeros();
        for (ra, da, ha) in blocks {
            for (rb, db, hb) in others {
                out += ha * self.block(ra, da, rb, db) * hb.transpose();
            }
        }
        out
    }

    /// The EKF correction (paper Eq. 12) with all `pairings` stacked into one update:
    /// `C = P H_xᵀ`, `S = H_x C + N = L Lᵀ`, `K = C L⁻ᵀ`, `p̂ = −K L⁻¹ h`, `P ← P − K Kᵀ`;
    /// then `x̂ ← x̂ ⊕ Bᵀ p̂` for the robot and every element. Returns `(hᵀ S⁻¹ h, dim h)`.
    ///
    /// `C` is read from the robot's and each paired element's columns of `P` only; the
    /// downdate touches the lower triangle only (see the module docs); the buffers are the
    /// filter's workspace. The state is unchanged if `S` is not positive definite.
    pub(crate) fn correct(
        &mut self,
        pairings: &[(usize, MeasurementLinearization)],
    ) -> Result<(f64, usize), EstimatorError> {
        let m: usize = pairings.iter().map(|(_, l)| l.dim).sum();
        if m == 0 {
            return Ok((0.0, 0));
        }
        let mut ws = std::mem::take(&mut self.workspace);
        let out = self.correct_with(pairings, m, &mut ws);
        self.workspace = ws;
        out
    }

    #[allow(non_snake_case, reason = "the paper's symbols")]
    fn correct_with(
        &mut self,
        pairings: &[(usize, MeasurementLinearization)],
        m: usize,
        ws: &mut Workspace,
    ) -> Result<(f64, usize), EstimatorError> {
        let n = self.dim();
        // The stacked rows of H_x, sparse: the robot's 3 columns and one element's.
        ws.rows.clear();
        ws.y.clear();
        for (e, l) in pairings {
            let el = &self.elements[*e];
            for r in 0..l.dim {
                let mut row =
                    RowJacobian { offset: el.offset, dof: el.kind.dof(), ..RowJacobian::default() };
                for k in 0..3 {
                    row.robot[k] = l.wrt_robot[(r, k)];
                    row.feature[k] = l.wrt_feature[(r, k)];
                }
                ws.rows.push(row);
                ws.y.push(l.h[r]);
            }
        }
        // C = P H_xᵀ (n x m) from the few columns of P that H_x involves: gathered once into
        // G (n x g, the robot's 3 and each paired element's), then C = G H_G (one faer
        // product). A column's part below the diagonal is contiguous; its part above it is a
        // row of the lower triangle, gathered column by column of P (each column's memory
        // visited once, in order).
        ws.cols.clear();
        ws.cols.extend(0..3);
        for row in &ws.rows {
            ws.cols.extend(row.offset..row.offset + row.dof);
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
        for (q, row) in ws.rows.iter().enumerate() {
            for k in 0..3 {
                ws.hg[q * g + k] += row.robot[k];
            }
            let a0 = ws.cols.partition_point(|&c| c < row.offset);
            for k in 0..row.dof {
                ws.hg[q * g + a0 + k] += row.feature[k];
            }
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
        // S = H_x C + N (m x m), the observation noises independent (block diagonal N).
        ws.s.clear();
        ws.s.resize(m * m, 0.0);
        for col in 0..m {
            let c = &ws.k[col * n..(col + 1) * n];
            for (q, row) in ws.rows.iter().enumerate() {
                let robot: f64 = row.robot.iter().zip(&c[..3]).map(|(h, v)| h * v).sum();
                let feature: f64 = row.feature[..row.dof]
                    .iter()
                    .zip(&c[row.offset..row.offset + row.dof])
                    .map(|(h, v)| h * v)
                    .sum();
                ws.s[col * m + q] = robot + feature;
            }
        }
        let mut q0 = 0;
        for (_, l) in pairings {
            for r in 0..l.dim {
                for c in 0..l.dim {
                    ws.s[(q0 + c) * m + q0 + r] += l.noise[(r, c)];
                }
            }
            q0 += l.dim;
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
                "Cholesky failed (pivot {k} of {m} not positive) for {} pairing(s)",
                pairings.len()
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
        let d = &ws.dp;
        self.robot = apply_perturbation(&self.robot, FeatureKind::Robot, &d[0..3])?;
        for el in &mut self.elements {
            let dof = el.kind.dof();
            el.estimate =
                apply_perturbation(&el.estimate, el.kind, &d[el.offset..el.offset + dof])?;
        }
        self.check_finite("update", 0..0)?;
        Ok((nis, m))
    }

    /// The geometric update of a paired segment (paper Fig. 9, `GeometricUpdateStep`): its
    /// extent grows to cover the observed segment's endpoints, projected on the (corrected)
    /// map segment's line and expressed along its own frame's x axis. Extents never shrink;
    /// the filter itself never moves a segment along its line (no perturbation there).
    /// Returns whether the extent grew.
    fn extend(&mut self, e: usize, obs: &Observation) -> bool {
        let robot = self.robot;
        let el = &mut self.elements[e];
        let (Some((a, b)), Some(seen)) = (el.extent, obs.segment_geometry()) else {
            return false;
        };
        let Ok(map) = Segment::new(el.estimate, a, b) else {
            return false;
        };
        let grown = map.extended_with(&seen.in_frame(&robot));
        el.extent = Some((grown.start(), grown.end()));
        grown.start() < a || grown.end() > b
    }

    /// Slides segment element `e`'s frame to the middle of its extent when that is farther
    /// than `threshold` from the origin: `x̂ ← x̂ ⊕ (t, 0, 0)`, extent shifted by `−t`, and its
    /// perturbation `p' = J p` with `J = FeatureKind::Segment.self_binding((t, 0, 0)) =
    /// [[1, t], [0, 1]]` applied to its covariance rows and columns (`O(N)`). Returns whether
    /// it moved.
    pub(crate) fn recenter(&mut self, e: usize, threshold: f64) -> Result<bool, EstimatorError> {
        let el = self.elements[e];
        let Some((a, b)) = el.extent else {
            return Ok(false);
        };
        let t = 0.5 * (a + b);
        if el.kind != FeatureKind::Segment || t.abs() <= threshold {
            return Ok(false);
        }
        let slide = Pose2::new(t, 0.0, 0.0);
        let j = FeatureKind::Segment.self_binding(&slide)?;
        let (o, n) = (el.offset, self.dim());
        self.touch();
        // The feature's rows (and, mirrored, columns) become J P_F·; its diagonal block
        // J P_FF Jᵀ.
        for c in (0..n).filter(|&c| c != o && c != o + 1) {
            let (p0, p1) = (self.get(o, c), self.get(o + 1, c));
            self.set(o, c, j[(0, 0)] * p0 + j[(0, 1)] * p1);
            self.set(o + 1, c, j[(1, 0)] * p0 + j[(1, 1)] * p1);
        }
        let jj = j.fixed_view::<2, 2>(0, 0);
        let pff = nalgebra::Matrix2::new(
            self.get(o, o),
            self.get(o, o + 1),
            self.get(o + 1, o),
            self.get(o + 1, o + 1),
        );
        let block = jj * pff * jj.transpose();
        self.set(o, o, block[(0, 0)]);
        self.set(o + 1, o + 1, block[(1, 1)]);
        self.set(o + 1, o, 0.5 * (block[(0, 1)] + block[(1, 0)]));
        let el = &mut self.elements[e];
        el.estimate = el.estimate.compose(&slide);
        el.extent = Some((a - t, b - t));
        self.check_finite("re-centring", o..o + 2)?;
        Ok(true)
    }

    /// Adds an observation as a new feature of the same kind (paper Eqs. 13-14):
    /// `x̂_F = x̂_R ⊕ ẑ`, `P_FX = G_R P_RX`, `P_FF = G_R P_RR G_Rᵀ + G_E R G_Eᵀ`.
    pub(crate) fn augment(&mut self, obs: &Observation) -> Result<FeatureId, EstimatorError> {
        let jac = new_feature_jacobians(&self.robot, &obs.robot_from_feature, obs.kind, obs.kind)?;
        let (n, d) = (self.dim(), jac.dof);
        let g_r = jac.wrt_robot;
        self.grow(d);
        for c in 0..n {
            let col = Vector3::new(self.get(0, c), self.get(1, c), self.get(2, c));
            let new = g_r * col;
            for r in 0..d {
                self.set(n + r, c, new[r]);
            }
        }
        let pff = symmetrize3(
            &(g_r * self.block(0, 3, 0, 3) * g_r.transpose()
                + jac.wrt_observation * obs.cov * jac.wrt_observation.transpose()),
        );
        for r in 0..d {
            for c in 0..=r {
                self.set(n + r, n + c, pff[(r, c)]);
            }
        }
        let id = FeatureId(self.next_id);
        self.next_id += 1;
        self.elements.push(Element {
            kind: obs.kind,
            estimate: jac.world_from_feature,
            offset: n,
            id,
            label: obs.id,
            extent: obs.extent,
            anchor: false,
        });
        self.check_finite("add", n..n + d)?;
        Ok(id)
    }

    /// Removes a map feature: its rows and columns leave the covariance (marginalisation).
    pub(crate) fn remove(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        let Some(k) = self.elements.iter().position(|e| e.id == id && !e.anchor) else {
            return Err(EstimatorError::UnknownFeature(id));
        };
        let el = self.elements.remove(k);
        let (o, d, n) = (el.offset, el.kind.dof(), self.dim());
        let keep = |i: usize| if i < o { i } else { i + d };
        self.touch();
        let p = Mat::from_fn(n - d, n - d, |i, j| self.get(keep(i), keep(j)));
        self.p = p;
        self.upper_stale = false;
        self.capacity = n - d;
        for e in &mut self.elements {
            if e.offset > o {
                e.offset -= d;
            }
        }
        Ok(())
    }

    /// The stochastic change of base to the robot (paper Eq. 29, generalised to every
    /// element): each element becomes `x̂_B'E = ⊖x̂_BR ⊕ x̂_BE` with
    /// `p'_E = p_E + A_E p_R`, `A_E = −B_E J_{x̂_B'E}`; the robot becomes the origin with zero
    /// covariance. `P' = T P Tᵀ`, done as a row pass and a column pass (`O(N²)`).
    pub(crate) fn change_base_to_robot(&mut self) -> Result<(), EstimatorError> {
        self.sync_upper();
        self.touch();
        let n = self.dim();
        let robot = self.robot;
        let mut a = Vec::with_capacity(self.elements.len());
        for el in &mut self.elements {
            let bc = change_of_base(&robot, &el.estimate, el.kind);
            el.estimate = bc.new_from_element;
            a.push((el.offset, el.kind.dof(), bc.wrt_base));
        }
        // Rows: P_X· += A_X P_R· (reads the robot rows, which this pass leaves alone).
        for &(o, d, ax) in &a {
            for c in 0..n {
                let pr = Vector3::new(self.p[(0, c)], self.p[(1, c)], self.p[(2, c)]);
                let add = ax * pr;
                for r in 0..d {
                    self.p[(o + r, c)] += add[r];
                }
            }
        }
        // Columns: P_·Y += P_·R A_Yᵀ (reads the robot columns, left alone by this pass).
        for &(o, d, ay) in &a {
            for r in 0..n {
                let pr = Vector3::new(self.p[(r, 0)], self.p[(r, 1)], self.p[(r, 2)]);
                let add = ay * pr;
                for c in 0..d {
                    self.p[(r, o + c)] += add[c];
                }
            }
        }
        for i in 0..n {
            for k in 0..3 {
                self.p[(i, k)] = 0.0;
                self.p[(k, i)] = 0.0;
            }
        }
        self.symmetrize();
        self.robot = Pose2::IDENTITY;
        self.check_finite("change of base", 0..n)
    }

    /// The robot in the world frame (through the old world frame if there is one), additive
    /// covariance.
    pub(crate) fn world_robot(&self) -> Gaussian<Pose2> {
        let prr = self.block(0, 3, 0, 3);
        let (mean, cov) = match self.anchor() {
            None => (self.robot, prr),
            Some(w) => {
                // x_WR = ⊖x_BW ⊕ x_BR: p_WR = p_R + A d_W, A = −J_{x̂_WR}.
                let bc = change_of_base(&w.estimate, &self.robot, FeatureKind::Robot);
                let a = bc.wrt_base;
                let prw = self.block(0, 3, w.offset, 3);
                let pww = self.block(w.offset, 3, w.offset, 3);
                let cov = prr + prw * a.transpose() + a * prw.transpose() + a * pww * a.transpose();
                (bc.new_from_element, cov)
            }
        };
        Gaussian { mean, cov: perturbation_to_additive(&mean, &symmetrize3(&cov)) }
    }

    /// The map features in the world frame with marginal perturbation covariances.
    pub(crate) fn world_features(&self) -> Vec<MapFeature> {
        let anchor = self.anchor();
        self.elements
            .iter()
            .filter(|e| !e.anchor)
            .map(|e| {
                let d = e.kind.dof();
                let pff = self.block(e.offset, d, e.offset, d);
                let (world, cov) = match anchor {
                    None => (e.estimate, pff),
                    Some(w) => {
                        let bc = change_of_base(&w.estimate, &e.estimate, e.kind);
                        let a = bc.wrt_base;
                        let pfw = self.block(e.offset, d, w.offset, 3);
                        let pww = self.block(w.offset, 3, w.offset, 3);
                        let cov = pff
                            + pfw * a.transpose()
                            + a * pfw.transpose()
                            + a * pww * a.transpose();
                        (bc.new_from_element, cov)
                    }
                };
                MapFeature {
                    id: e.id,
                    kind: e.kind,
                    world_from_feature: world,
                    cov: symmetrize3(&cov),
                    extent: e.extent,
                    label: e.label,
                }
            })
            .collect()
    }

    /// The whole update of one scan: association through `associator`, one stacked EKF
    /// correction, the geometric update of segment extents (and re-centring), then new
    /// features (after a change of base to the robot when `change_base` is set: the local
    /// EKF).
    pub(crate) fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
        change_base: bool,
    ) -> Result<UpdateReport, EstimatorError> {
        let mut features = std::mem::take(&mut self.feature_buf);
        features.clear();
        features.extend((0..self.elements.len()).filter(|&i| !self.elements[i].anchor));
        let out = self.update_with(observations, associator, change_base, &features);
        self.feature_buf = features;
        out
    }

    /// [`update`](Self::update) with the map features' indices given.
    fn update_with(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
        change_base: bool,
        features: &[usize],
    ) -> Result<UpdateReport, EstimatorError> {
        for obs in observations {
            check_observation(obs)?;
        }
        let [sy, st] = self.config.segment_model_noise;
        let inflated: Vec<Observation>;
        let observations = if sy > 0.0 || st > 0.0 {
            inflated = observations
                .iter()
                .map(|o| {
                    let mut o = *o;
                    if o.kind == FeatureKind::Segment {
                        o.cov[(0, 0)] += sy * sy;
                        o.cov[(1, 1)] += st * st;
                    }
                    o
                })
                .collect();
            &inflated[..]
        } else {
            observations
        };
        let prr = self.block(0, 3, 0, 3);
        let view = View {
            filter: self,
            observations,
            features,
            robot_cov: perturbation_to_additive(&self.robot, &prr),
        };
        let hyp = associator.associate(&view)?;
        check_hypothesis(&hyp, observations.len(), features.len())?;
        let mut lins = Vec::with_capacity(hyp.num_paired());
        for pair in hyp.pairs() {
            let e = features[pair.feature];
            lins.push((e, self.linearize(&observations[pair.observation], e)?));
        }
        let (nis, nis_dof) = self.correct(&lins)?;
        let mut report = UpdateReport { nis, nis_dof, ..UpdateReport::default() };
        let mut grown = Vec::new();
        for pair in hyp.pairs() {
            let e = features[pair.feature];
            if self.extend(e, &observations[pair.observation]) {
                grown.push(e);
            }
            report.paired.push((pair.observation, self.elements[e].id));
        }
        if let Some(threshold) = self.config.recenter_distance {
            grown.sort_unstable();
            grown.dedup();
            for e in grown {
                self.recenter(e, threshold)?;
            }
        }
        let (mut to_add, mut ignored) = (Vec::new(), Vec::new());
        for i in hyp.unpaired() {
            let obs = &observations[i];
            let short = obs.kind == FeatureKind::Segment
                && obs
                    .extent
                    .is_some_and(|(a, b)| (b - a).abs() < self.config.min_new_segment_length);
            if short { ignored.push(i) } else { to_add.push(i) }
        }
        if let (Some(t), false, true) =
            (self.new_feature_thresholds, to_add.is_empty(), hyp.num_paired() > 0)
        {
            // The duplicate guard, against the corrected state; only when something paired:
            // a scan of which nothing pairs (a large odometry error, all innovations off
            // together) adds its observations as the paper does, rather than leaving the
            // robot blind for as long as its error stays between the two confidences.
            let prr = self.block(0, 3, 0, 3);
            let view = View {
                filter: self,
                observations,
                features,
                robot_cov: perturbation_to_additive(&self.robot, &prr),
            };
            let near = |i: usize| {
                (0..features.len()).any(|j| {
                    view.geometric_gate(i, j)
                        && view.innovation(i, j).is_some_and(|inn| {
                            individual_distance(&inn)
                                .is_some_and(|d2| d2 < t[inn.dim.clamp(1, 3) - 1])
                        })
                })
            };
            let (dup, new): (Vec<usize>, Vec<usize>) = to_add.iter().partition(|&&i| near(i));
            ignored.extend(dup);
            ignored.sort_unstable();
            to_add = new;
        }
        if change_base && !to_add.is_empty() {
            self.change_base_to_robot()?;
            report.base_changed = true;
        }
        for i in to_add {
            report.added.push((i, self.augment(&observations[i])?));
        }
        report.ignored = ignored;
        Ok(report)
    }

    /// The health of the full covariance (`O(N³)`).
    pub(crate) fn health(&self) -> CovarianceHealth {
        CovarianceHealth::of(self.covariance())
    }

    /// The robot rows of the Kalman gain for pairing `obs` with element `e`,
    /// `W_R = (P_RR H_Rᵀ + P_RF H_Fᵀ) S⁻¹` (padded `3 x dim`): the quantity whose heading row
    /// must vanish for a static robot to stay consistent (paper Eq. 20).
    pub(crate) fn robot_gain(
        &self,
        obs: &Observation,
        e: usize,
    ) -> Result<Matrix3<f64>, EstimatorError> {
        check_observation(obs)?;
        let l = self.linearize(obs, e)?;
        let s = self.innovation_covariance(&l, e);
        let el = &self.elements[e];
        let c = self.block(0, 3, 0, 3) * l.wrt_robot.transpose()
            + self.block(0, 3, el.offset, el.kind.dof()) * l.wrt_feature.transpose();
        let d = l.dim;
        let sd = nalgebra::DMatrix::from_fn(d, d, |i, j| s[(i, j)]);
        let chol = sd.cholesky().ok_or_else(|| EstimatorError::NotPositiveDefinite {
            what: "innovation covariance S",
            why: "Cholesky failed".into(),
        })?;
        // W_Rᵀ = S⁻¹ C_Rᵀ.
        let ct = nalgebra::DMatrix::from_fn(d, 3, |i, j| c[(j, i)]);
        let wt = chol.solve(&ct);
        let mut w = Matrix3::zeros();
        for i in 0..3 {
            for j in 0..d {
                w[(i, j)] = wt[(j, i)];
            }
        }
        Ok(w)
    }

    /// The robot's perturbation covariance (robot frame), the block `P_RR`.
    pub(crate) fn robot_perturbation_covariance(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.get(i, j))
    }

    /// The full, exactly symmetric covariance (for inspection and tests): `P` itself while
    /// its upper triangle is valid, otherwise a mirrored copy made once and kept until the
    /// state changes.
    pub(crate) fn covariance(&self) -> MatRef<'_, f64> {
        if !self.upper_stale {
            return self.p.as_ref();
        }
        self.full
            .get_or_init(|| Mat::from_fn(self.dim(), self.dim(), |i, j| self.get(i, j)))
            .as_ref()
    }
}

/// Checks that a hypothesis fits `n` observations and `m` features.
fn check_hypothesis(hyp: &Hypothesis, n: usize, m: usize) -> Result<(), EstimatorError> {
    if hyp.pairings.len() != n {
        return Err(EstimatorError::BadHypothesis(format!(
            "{} entries for {n} observations",
            hyp.pairings.len()
        )));
    }
    if let Some(p) = hyp.pairs().find(|p| p.feature >= m) {
        return Err(EstimatorError::BadHypothesis(format!(
            "observation {} paired with feature {} of {m}",
            p.observation, p.feature
        )));
    }
    Ok(())
}

/// The filter seen by an associator: observations `0..n`, features `0..m` (the non-anchor
/// elements, in order).
struct View<'a> {
    filter: &'a SpMapFilter,
    observations: &'a [Observation],
    features: &'a [usize],
    /// The robot's additive `(x, y, θ)` covariance in the base frame, for the gate's margin.
    robot_cov: Matrix3<f64>,
}

impl View<'_> {
    fn lin(&self, i: usize, j: usize) -> Option<(usize, MeasurementLinearization)> {
        let e = *self.features.get(j)?;
        let obs = self.observations.get(i)?;
        self.filter.linearize(obs, e).ok().map(|l| (e, l))
    }
}

impl CompatibilityModel for View<'_> {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.features.len()
    }

    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let (e, l) = self.lin(observation, feature)?;
        Some(Innovation { dim: l.dim, h: l.h, s: self.filter.innovation_covariance(&l, e) })
    }

    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        match (self.lin(a.observation, a.feature), self.lin(b.observation, b.feature)) {
            (Some((ea, la)), Some((eb, lb))) => self.filter.cross(&la, ea, &lb, eb),
            _ => Matrix3::zeros(),
        }
    }

    /// Segments: the observed segment, placed in the map by the robot's estimate, overlaps
    /// the map segment's extent within `segment_overlap_margin + segment_overlap_sigmas · σ`,
    /// `σ` the standard deviation along the map segment of the observed segment's farther
    /// endpoint due to the robot's uncertainty (`J Σ_R Jᵀ`, `J = [uᵀ, u·(q − t_R)^⊥]`).
    ///
    /// Points: a conservative distance gate, so that a large map costs little to gate: the
    /// observed point placed by the robot's estimate is within `POINT_GATE_SIGMAS` of the map
    /// point, `σ = √tr Σ_R,xy + r √Σ_R,θθ + √tr P_F + √tr R` (`r` the observed range) bounding
    /// the standard deviation of their distance in every direction, whatever the
    /// correlations. A pairing it closes has a squared Mahalanobis distance above
    /// `POINT_GATE_SIGMAS²` (100), beyond any chi-square gate in use.
    /// Other kinds: always open.
    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        let (Some(obs), Some(&e)) =
            (self.observations.get(observation), self.features.get(feature))
        else {
            return false;
        };
        let el = &self.filter.elements[e];
        if obs.kind == FeatureKind::Point
            && matches!(el.kind, FeatureKind::Point | FeatureKind::OrientedPoint)
        {
            let z = obs.robot_from_feature.translation();
            let seen = self.filter.robot.transform_point(&z);
            let d = (seen - el.estimate.translation()).norm();
            let c = &self.robot_cov;
            let o = el.offset;
            let sigma = (c[(0, 0)] + c[(1, 1)]).max(0.0).sqrt()
                + z.norm() * c[(2, 2)].max(0.0).sqrt()
                + (self.filter.get(o, o) + self.filter.get(o + 1, o + 1)).max(0.0).sqrt()
                + (obs.cov[(0, 0)] + obs.cov[(1, 1)]).max(0.0).sqrt();
            // NaN (a broken covariance) leaves the gate open: the statistical test decides.
            let far = d > POINT_GATE_SIGMAS * sigma;
            return !far;
        }
        let (Some(seen), Some((a, b))) = (obs.segment_geometry(), el.extent) else {
            return true;
        };
        let Ok(map) = Segment::new(el.estimate, a, b) else {
            return true;
        };
        let robot = &self.filter.robot;
        let seen = seen.in_frame(robot);
        let config = &self.filter.config;
        let mut margin = config.segment_overlap_margin;
        if config.segment_overlap_sigmas > 0.0 {
            let u = map.direction();
            let t = robot.translation();
            let var = seen
                .endpoints()
                .iter()
                .map(|q| {
                    let lever = q - t;
                    let j = Vector3::new(u.x, u.y, u.x * -lever.y + u.y * lever.x);
                    (j.transpose() * self.robot_cov * j)[(0, 0)]
                })
                .fold(0.0f64, f64::max);
            if var.is_finite() {
                margin += config.segment_overlap_sigmas * var.max(0.0).sqrt();
            }
        }
        map.overlaps(&seen, margin)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let label = self.observations.get(observation)?.id?;
        self.features.iter().position(|&e| self.filter.elements[e].label == Some(label))
    }
}
