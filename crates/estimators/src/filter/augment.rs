//! The state growing and shrinking, and moving: new features (paper Eqs. 13-14), frames,
//! removal (marginalisation), and the stochastic change of base to the robot (Eq. 29).

use faer::Mat;
use nalgebra::Vector3;
use segslam_geometry::{FeatureKind, Observation, Pose2, new_feature_jacobians};

use super::{Element, ElementRole, SpMapFilter};
use crate::checks::symmetrize3;
use crate::frames::change_of_base;
use crate::{EstimatorError, FeatureId, StateForm};

impl SpMapFilter {
    /// Adds a frame element at `estimate` (in the base) with zero covariance: at a filter's
    /// start its base *is* the world, so the world frame sits at the origin.
    pub(crate) fn add_frame(&mut self, estimate: Pose2) {
        let n = self.dim();
        self.grow(3);
        self.elements.push(Element {
            kind: FeatureKind::Robot,
            estimate,
            offset: n,
            id: FeatureId(u64::MAX - self.num_frames as u64),
            label: None,
            extent: None,
            role: ElementRole::Frame,
        });
        self.num_frames += 1;
    }

    /// The tree of transformations' new frame (the paper's Fig. 12): a frame element at the
    /// robot's estimate with the robot's rows and columns of the covariance (an exact copy:
    /// `x̂_F = x̂_R`, `P_FX = P_RX`, `P_FF = P_FR = P_RR`), then the robot re-referenced to
    /// it: `x̂_R = 0` with zero covariance and zero cross-covariance. Returns the frame's id.
    ///
    /// # Errors
    /// [`EstimatorError::Unsupported`] for the additive state form (the robot's perturbation
    /// there is not a frame's).
    pub(crate) fn push_robot_as_frame(&mut self) -> Result<FeatureId, EstimatorError> {
        self.standard_linearization_only("a new frame at the robot")?;
        if self.config.state_form != StateForm::Perturbation {
            return Err(EstimatorError::Unsupported {
                estimator: "tree",
                what: "frames of the tree of transformations in the additive state form".into(),
            });
        }
        let n = self.dim();
        self.grow(3);
        for r in 0..3 {
            for c in 0..n {
                let v = self.get(r, c);
                self.set(n + r, c, v);
            }
            for c in 0..3 {
                let v = self.get(r, c);
                self.set(n + r, n + c, v);
            }
        }
        let id = FeatureId(u64::MAX - self.num_frames as u64);
        self.elements.push(Element {
            kind: FeatureKind::Robot,
            estimate: self.robot,
            offset: n,
            id,
            label: None,
            extent: None,
            role: ElementRole::Frame,
        });
        self.num_frames += 1;
        // The robot is now the frame's origin, exactly.
        let n = self.dim();
        for r in 0..3 {
            for c in 0..n {
                self.set(r, c, 0.0);
            }
        }
        self.robot = Pose2::IDENTITY;
        Ok(id)
    }

    /// Adds an observation as a new feature of the same kind (paper Eqs. 13-14):
    /// `x̂_F = x̂_R ⊕ ẑ`, `P_FX = G_R P_RX`, `P_FF = G_R P_RR G_Rᵀ + G_E R G_Eᵀ`.
    ///
    /// # Errors
    /// [`EstimatorError::Geometry`] for a kind that cannot be a feature, `Diverged` for a
    /// non-finite result.
    pub fn augment(&mut self, obs: &Observation) -> Result<FeatureId, EstimatorError> {
        let jac = new_feature_jacobians(&self.robot, &obs.robot_from_feature, obs.kind, obs.kind)?;
        let (g_r, g_e) = match self.config.state_form {
            StateForm::Perturbation => (jac.wrt_robot, jac.wrt_observation),
            StateForm::Additive => super::state_form::additive_new_feature(
                &self.robot,
                &obs.robot_from_feature,
                obs.kind,
                obs.kind,
            ),
        };
        let g_r = g_r * self.robot_anchor_map();
        let (n, d) = (self.dim(), jac.dof);
        self.grow(d);
        for c in 0..n {
            let col = Vector3::new(self.get(0, c), self.get(1, c), self.get(2, c));
            let new = g_r * col;
            for r in 0..d {
                self.set(n + r, c, new[r]);
            }
        }
        let pff = symmetrize3(
            &(g_r * self.block(0, 3, 0, 3) * g_r.transpose() + g_e * obs.cov * g_e.transpose()),
        );
        for r in 0..d {
            for c in 0..=r {
                self.set(n + r, n + c, pff[(r, c)]);
            }
        }
        let id = FeatureId(self.next_id);
        self.next_id += 1;
        if self.config.linearization.keeps_anchors() {
            self.anchors.insert(id, jac.world_from_feature);
        }
        self.elements.push(Element {
            kind: obs.kind,
            estimate: jac.world_from_feature,
            offset: n,
            id,
            label: obs.id,
            extent: obs.extent,
            role: ElementRole::Feature,
        });
        self.check_finite("add", n..n + d)?;
        Ok(id)
    }

    /// Removes a map feature: its rows and columns leave the covariance (marginalisation).
    ///
    /// # Errors
    /// [`EstimatorError::UnknownFeature`] if no feature has this id.
    pub fn remove(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        self.remove_many(&[id])
    }

    /// Removes several map features at once (marginalisation), in one `O(N²)` compaction of
    /// the covariance rather than one per feature (map joining removes every fused copy).
    /// Repeated ids count once.
    ///
    /// # Errors
    /// [`EstimatorError::UnknownFeature`] for the first id that is no feature; nothing is
    /// removed then.
    pub fn remove_many(&mut self, ids: &[FeatureId]) -> Result<(), EstimatorError> {
        let mut gone = vec![false; self.elements.len()];
        for id in ids {
            let Some(k) = self.elements.iter().position(|e| e.id == *id && e.is_feature()) else {
                return Err(EstimatorError::UnknownFeature(*id));
            };
            gone[k] = true;
        }
        if !gone.iter().any(|g| *g) {
            return Ok(());
        }
        // The rows kept, in order, and every kept element's new offset.
        let n = self.dim();
        let mut keep: Vec<usize> = (0..3).collect();
        let mut kept = Vec::with_capacity(self.elements.len());
        for (el, g) in self.elements.iter().zip(&gone) {
            if !*g {
                let mut e = *el;
                e.offset = keep.len();
                keep.extend(el.offset..el.offset + el.kind.dof());
                kept.push(e);
            }
        }
        for id in ids {
            self.anchors.remove(id);
        }
        self.touch();
        let m = keep.len();
        let p = Mat::from_fn(m, m, |i, j| self.get(keep[i], keep[j]));
        self.p = p;
        self.upper_stale = false;
        self.capacity = m;
        self.elements = kept;
        debug_assert!(m < n);
        Ok(())
    }

    /// The change of base back to the world frame element, for a filter whose base moved
    /// (the local and robocentric EKFs): every element and the robot become
    /// `x̂_WE = ⊖x̂_BW ⊕ x̂_BE` with `p'_E = p_E + A_E p_W`, `A_E = −B_E J_{x̂_WE}`; the world
    /// frame element leaves the state (it is the base now, exact, with zero covariance), and
    /// the filter keeps its base from then on ([`BasePolicy::World`](super::BasePolicy)).
    /// Map joining composes a robocentric local map this way (robocentric map joining,
    /// Castellanos et al. 2007). `P' = T P Tᵀ` without W's rows, as a row and a column pass
    /// (`O(N²)`). Counted in [`base_changes`](Self::base_changes).
    ///
    /// # Errors
    /// [`EstimatorError::Unsupported`] for the additive state form or a filter with no world
    /// frame element; [`EstimatorError::Diverged`] for a non-finite result.
    pub fn rebase_to_world(&mut self) -> Result<(), EstimatorError> {
        self.standard_linearization_only("a change of base")?;
        let unsupported = |what: &str| EstimatorError::Unsupported {
            estimator: "the change of base to the world",
            what: what.into(),
        };
        if self.config.state_form != StateForm::Perturbation {
            return Err(unsupported("the additive state form"));
        }
        let Some(k) = self.elements.iter().position(|e| e.role == ElementRole::Frame) else {
            return Err(unsupported("a filter whose base never left the world"));
        };
        self.sync_upper();
        self.touch();
        let n = self.dim();
        let w = self.elements[k];
        let wo = w.offset;
        // A of the robot (offset 0) and of every other element, with the new estimates.
        let robot = change_of_base(&w.estimate, &self.robot, FeatureKind::Robot);
        let mut a = vec![(0usize, 3usize, robot.wrt_base)];
        for (i, el) in self.elements.iter_mut().enumerate() {
            if i == k {
                continue;
            }
            let bc = change_of_base(&w.estimate, &el.estimate, el.kind);
            el.estimate = bc.new_from_element;
            a.push((el.offset, el.kind.dof(), bc.wrt_base));
        }
        self.robot = robot.new_from_element;
        // Rows: P_X· ← P_X· + A_X P_W· (W's rows are left alone by this pass).
        for &(o, d, ax) in &a {
            for c in 0..n {
                let pw = Vector3::new(self.p[(wo, c)], self.p[(wo + 1, c)], self.p[(wo + 2, c)]);
                let add = ax * pw;
                for r in 0..d {
                    self.p[(o + r, c)] += add[r];
                }
            }
        }
        // Columns: P_·Y ← P_·Y + P_·W A_Yᵀ (W's columns now hold P_XW + A_X P_WW).
        for &(o, d, ay) in &a {
            for r in 0..n {
                let pw = Vector3::new(self.p[(r, wo)], self.p[(r, wo + 1)], self.p[(r, wo + 2)]);
                let add = ay * pw;
                for c in 0..d {
                    self.p[(r, o + c)] += add[c];
                }
            }
        }
        // W leaves the state.
        let keep = |i: usize| if i < wo { i } else { i + 3 };
        let p = Mat::from_fn(n - 3, n - 3, |i, j| self.p[(keep(i), keep(j))]);
        self.p = p;
        self.upper_stale = false;
        self.capacity = n - 3;
        self.elements.remove(k);
        for e in &mut self.elements {
            if e.offset > wo {
                e.offset -= 3;
            }
        }
        self.num_frames -= 1;
        self.policy = super::BasePolicy::World;
        self.symmetrize();
        self.base_changes += 1;
        self.check_finite("change of base to the world", 0..n - 3)
    }

    /// The stochastic change of base to the robot (paper Eq. 29, generalised to every
    /// element): each element becomes `x̂_B'E = ⊖x̂_BR ⊕ x̂_BE` with
    /// `p'_E = p_E + A_E p_R`, `A_E = −B_E J_{x̂_B'E}` (perturbations), or
    /// `e'_E = D_E e_E + A_E e_R` with `(A_E, D_E)` the Jacobians of `⊖x_R ⊕ x_E` (additive);
    /// the robot becomes the origin with zero covariance. `P' = T P Tᵀ` in `O(N²)`: with
    /// perturbations one pass over the lower triangle (below), additive errors a row pass
    /// and a column pass over the whole matrix. Counted in
    /// [`base_changes`](Self::base_changes).
    ///
    /// With perturbations (`D = I`) every entry below the diagonal is
    /// `P'_ij = P_ij + a_i·g_j + r_i·a_j`, `a_i` row `i` of its element's `A` (zero for the
    /// robot), `r_i = P_{i,R}` and `g_j = r_j + P_RR a_j`: one read and one write of each
    /// entry, column by column, the upper triangle left stale (`robocentric` makes this
    /// change at every prediction; the two passes over the full matrix, with the mirror and
    /// the average of both triangles, took 6.4x as long: `docs/performance.md`).
    ///
    /// # Errors
    /// [`EstimatorError::Diverged`] for a non-finite result.
    pub fn change_base_to_robot(&mut self) -> Result<(), EstimatorError> {
        self.standard_linearization_only("a change of base")?;
        if self.config.state_form == StateForm::Perturbation {
            return self.change_perturbation_base_to_robot();
        }
        // Additive errors: `e'_E = D_E e_E + A_E e_R`, a row pass and a column pass.
        self.sync_upper();
        self.touch();
        let n = self.dim();
        let robot = self.robot;
        let mut a = Vec::with_capacity(self.elements.len());
        for el in &mut self.elements {
            let (ax, dx) = super::state_form::additive_base_change(&robot, &el.estimate, el.kind);
            el.estimate = robot.between(&el.estimate);
            a.push((el.offset, el.kind.dof(), ax, dx));
        }
        // Rows: P_X· ← D_X P_X· + A_X P_R· (reads the robot rows, which this pass leaves
        // alone). Column by column: the matrix is column-major, so each column's rows are
        // read and written in order (element by element along a row of the matrix, every
        // access was a cache miss: 293 ms a step at 1404 features).
        for c in 0..n {
            let pr = Vector3::new(self.p[(0, c)], self.p[(1, c)], self.p[(2, c)]);
            for &(o, d, ax, dx) in &a {
                let add = ax * pr;
                let own = Vector3::from_fn(|r, _| if r < d { self.p[(o + r, c)] } else { 0.0 });
                let own = dx * own;
                for r in 0..d {
                    self.p[(o + r, c)] = own[r] + add[r];
                }
            }
        }
        // Columns: P_·Y ← P_·Y D_Yᵀ + P_·R A_Yᵀ (reads the robot columns, left alone by this
        // pass).
        for &(o, d, ay, dy) in &a {
            for r in 0..n {
                let pr = Vector3::new(self.p[(r, 0)], self.p[(r, 1)], self.p[(r, 2)]);
                let add = ay * pr;
                let own = Vector3::from_fn(|c, _| if c < d { self.p[(r, o + c)] } else { 0.0 });
                let own = dy * own;
                for c in 0..d {
                    self.p[(r, o + c)] = own[c] + add[c];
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
        self.base_changes += 1;
        self.check_finite("change of base", 0..n)
    }

    /// [`change_base_to_robot`](Self::change_base_to_robot) with perturbations: the one
    /// pass over the lower triangle.
    fn change_perturbation_base_to_robot(&mut self) -> Result<(), EstimatorError> {
        self.touch();
        let n = self.dim();
        let robot = self.robot;
        let mut a = vec![Vector3::zeros(); n];
        for el in &mut self.elements {
            let bc = change_of_base(&robot, &el.estimate, el.kind);
            el.estimate = bc.new_from_element;
            for (r, row) in a[el.offset..el.offset + el.kind.dof()].iter_mut().enumerate() {
                *row = bc.wrt_base.row(r).transpose();
            }
        }
        // r_i = P[i, 0..3], from the lower triangle (the robot columns).
        let prr = self.block(0, 3, 0, 3);
        let mut r = vec![Vector3::zeros(); n];
        for (i, ri) in r.iter_mut().enumerate().skip(3) {
            *ri = Vector3::new(self.p[(i, 0)], self.p[(i, 1)], self.p[(i, 2)]);
        }
        let mut finite = self.elements.iter().all(|e| e.estimate.is_finite());
        for j in 3..n {
            let (aj, gj) = (a[j], r[j] + prr * a[j]);
            let col = &mut self.p.col_as_slice_mut(j)[j..n];
            for ((v, ai), ri) in col.iter_mut().zip(&a[j..n]).zip(&r[j..n]) {
                *v += ai.dot(&gj) + ri.dot(&aj);
            }
            finite &= col.iter().all(|v| v.is_finite());
        }
        for k in 0..3 {
            self.p.col_as_slice_mut(k)[k..n].fill(0.0);
        }
        self.upper_stale = true;
        self.robot = Pose2::IDENTITY;
        self.base_changes += 1;
        if finite { Ok(()) } else { Err(EstimatorError::Diverged { step: "change of base" }) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::EkfConfig;
    use crate::filter::BasePolicy;
    use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2};
    use segslam_geometry::{Gaussian, Segment};

    /// A filter with correlated segments, points and oriented points (2 and 3 dof), the
    /// robot moved after mapping them, in `form`.
    fn mapped(form: StateForm) -> SpMapFilter {
        let start =
            Gaussian::new(Pose2::new(0.4, -0.3, 0.2), Matrix3::identity() * 1e-3).expect("valid");
        let config = EkfConfig { state_form: form, ..EkfConfig::paper() };
        let mut f = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
        let q = Matrix3::from_diagonal(&Vector3::new(2e-3, 1e-3, 4e-4));
        for k in 0..4 {
            let s = k as f64;
            f.predict(&Pose2::new(0.7, 0.1 * s, 0.3 - 0.1 * s), &q).expect("predict");
            let seg = Segment::new(Pose2::new(2.0 + s, 1.0 - s, 0.4 * s), -1.0, 1.5).expect("seg");
            let cov2 = Matrix2::new(4e-4, 1e-5, 1e-5, 2e-4);
            f.augment(&Observation::segment(&seg, &cov2).expect("obs")).expect("segment");
            let p = Vector2::new(1.0 - s, 2.0 + 0.5 * s);
            f.augment(&Observation::point(&p, &cov2).expect("obs")).expect("point");
            let o = Pose2::new(-1.0, 0.5 * s, 1.0 + s);
            let cov3 = Matrix3::from_diagonal(&Vector3::new(3e-4, 2e-4, 1e-4));
            f.augment(&Observation::oriented_point(&o, &cov3).expect("obs")).expect("corner");
        }
        f.predict(&Pose2::new(0.5, -0.2, 0.6), &q).expect("predict");
        f
    }

    /// The one-pass change of base (perturbations) against the dense `T P Tᵀ`, `T` built
    /// from each element's change-of-base Jacobian; the additive form's two passes against
    /// the same for their `(A, D)`.
    #[test]
    fn the_change_of_base_to_the_robot_is_the_dense_t_p_tt() {
        for form in [StateForm::Perturbation, StateForm::Additive] {
            let mut f = mapped(form);
            let n = f.dim();
            let p = DMatrix::from_fn(n, n, |i, j| f.get(i, j));
            let mut t = DMatrix::<f64>::zeros(n, n);
            let mut want_estimates = Vec::new();
            for el in f.elements() {
                let (o, d) = (el.offset, el.kind.dof());
                let (ax, dx) = if form == StateForm::Additive {
                    let (ax, dx) = super::super::state_form::additive_base_change(
                        &f.robot_estimate(),
                        &el.estimate,
                        el.kind,
                    );
                    (ax, dx)
                } else {
                    let bc = change_of_base(&f.robot_estimate(), &el.estimate, el.kind);
                    (bc.wrt_base, Matrix3::identity())
                };
                want_estimates.push(f.robot_estimate().between(&el.estimate));
                for r in 0..d {
                    for c in 0..3 {
                        t[(o + r, c)] = ax[(r, c)];
                    }
                    for c in 0..d {
                        t[(o + r, o + c)] = dx[(r, c)];
                    }
                }
            }
            let want = &t * &p * t.transpose();
            f.change_base_to_robot().expect("changes");
            assert_eq!(f.robot_estimate(), Pose2::IDENTITY);
            let scale = want.amax();
            for i in 0..n {
                for j in 0..n {
                    let got = f.get(i, j);
                    assert!(
                        (got - want[(i, j)]).abs() <= 1e-13 * scale,
                        "{form:?} ({i}, {j}): {got} vs {}",
                        want[(i, j)]
                    );
                }
            }
            assert_eq!(f.covariance(), f.covariance().transpose(), "{form:?}");
            for (el, want) in f.elements().iter().zip(&want_estimates) {
                let d = (el.estimate.to_vector() - want.to_vector()).amax();
                assert!(d < 1e-12, "{form:?}: {:?} vs {want:?}", el.estimate);
            }
        }
    }
}
