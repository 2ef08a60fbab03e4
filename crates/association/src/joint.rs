//! Joint compatibility: the joint innovation covariance of a set of pairings, its Cholesky
//! factor grown one pairing at a time (a bordered update), and the same quantity computed from
//! scratch as a reference.
//!
//! For pairings `a_1 … a_k` with innovations `h_a` (dims `d_a`) the joint innovation is
//! `H = [h_a1; …; h_ak]` (`D = Σ d_a` rows) with covariance `C`, whose diagonal blocks are the
//! individual covariances `S_a` and whose off-diagonal blocks are the model's cross covariances
//! `C_ab = E[h_a h_bᵀ]`. The pairings are jointly compatible at confidence `α` when
//! `D² = Hᵀ C⁻¹ H < χ²(D, α)` (Neira & Tardós 2001).
//!
//! ## The bordered update (what [`JointCompatibility::push`] does)
//!
//! With `C_k = L_k L_kᵀ` and the whitened innovation `y_k = L_k⁻¹ H_k` (so `D²_k = |y_k|²`),
//! adding pairing `p` with cross block `B = [C_a1p; …; C_akp]` (`D x d`) gives
//!
//! ```text
//! C_{k+1} = [[C_k, B], [Bᵀ, S_p]] = L_{k+1} L_{k+1}ᵀ,   L_{k+1} = [[L_k, 0], [Xᵀ, M]]
//!   L_k X = B                     (forward substitution, O(D² d))
//!   M Mᵀ = S_p − Xᵀ X             (d x d Cholesky of the Schur complement)
//!   y_p = M⁻¹ (h_p − Xᵀ y_k),     D²_{k+1} = D²_k + |y_p|²
//! ```
//!
//! so a node of the search costs `O(k²)` instead of the `O(k³)` of a fresh factorisation, and
//! undoing a pairing is a truncation. `D²` never decreases when a pairing is added, which is
//! what lets JCBB prune on distance when it breaks ties.
//!
//! A Schur complement whose pivot is not larger than [`PD_RELATIVE_TOLERANCE`] times the
//! matching diagonal entry of `S_p` (or is NaN) means the joint covariance is not (numerically)
//! positive definite: the pairing is reported as jointly incompatible, never a panic.

use nalgebra::{DMatrix, DVector, Matrix3};

use crate::{AssociationError, CompatibilityModel, Innovation, Pairing};

/// Relative tolerance for positive definiteness: a Cholesky pivot `l_rr²` (the diagonal of a
/// Schur complement) must exceed `PD_RELATIVE_TOLERANCE · c_rr`, with `c_rr` the diagonal
/// entry of the covariance it comes from. Below it, the covariance is treated as singular.
pub const PD_RELATIVE_TOLERANCE: f64 = 1e-12;

/// Whether a Cholesky pivot `v` (a Schur complement's diagonal entry) is acceptable for a
/// covariance whose diagonal entry is `diag`: false for NaN, zero, negative or tiny pivots.
#[inline]
fn pivot_ok(v: f64, diag: f64) -> bool {
    v > PD_RELATIVE_TOLERANCE * diag.abs() && v > 0.0
}

/// Checks that an innovation from the model keeps the contract: dimension 1 to 3, finite `h`
/// and `S` in the meaningful block, `S` symmetric to `1e-9` relative.
///
/// # Errors
/// [`AssociationError::Model`] naming the pair and what is wrong.
pub fn validate_innovation(
    innovation: &Innovation,
    observation: usize,
    feature: usize,
) -> Result<(), AssociationError> {
    let d = innovation.dim;
    let here = || format!("innovation of observation {observation} with feature {feature}");
    if !(1..=3).contains(&d) {
        return Err(AssociationError::Model(format!("{}: dimension {d} is not 1, 2 or 3", here())));
    }
    for r in 0..d {
        if !innovation.h[r].is_finite() {
            return Err(AssociationError::Model(format!(
                "{}: h[{r}] = {} is not finite",
                here(),
                innovation.h[r]
            )));
        }
        for c in 0..d {
            if !innovation.s[(r, c)].is_finite() {
                return Err(AssociationError::Model(format!(
                    "{}: S[{r},{c}] = {} is not finite",
                    here(),
                    innovation.s[(r, c)]
                )));
            }
        }
    }
    let mut scale = f64::MIN_POSITIVE;
    for r in 0..d {
        for c in 0..d {
            scale = scale.max(innovation.s[(r, c)].abs());
        }
    }
    for r in 0..d {
        for c in 0..r {
            let (a, b) = (innovation.s[(r, c)], innovation.s[(c, r)]);
            if (a - b).abs() > 1e-9 * scale {
                return Err(AssociationError::Model(format!(
                    "{}: S is not symmetric (S[{r},{c}] = {a:e}, S[{c},{r}] = {b:e})",
                    here()
                )));
            }
        }
    }
    Ok(())
}

/// Squared Mahalanobis distance `hᵀ S⁻¹ h` of one innovation, by a Cholesky solve of its
/// `dim x dim` block; `None` when `S` is not numerically positive definite (see
/// [`PD_RELATIVE_TOLERANCE`]). The innovation is assumed valid ([`validate_innovation`]).
#[must_use]
pub fn individual_distance(innovation: &Innovation) -> Option<f64> {
    let d = innovation.dim;
    let s = &innovation.s;
    let mut l = [[0.0f64; 3]; 3];
    let mut y = [0.0f64; 3];
    let mut d2 = 0.0;
    for r in 0..d {
        for c in 0..=r {
            let mut v = 0.5 * (s[(r, c)] + s[(c, r)]);
            v -= l[r][..c].iter().zip(&l[c][..c]).map(|(a, b)| a * b).sum::<f64>();
            if r == c {
                if !pivot_ok(v, s[(r, r)]) {
                    return None;
                }
                l[r][r] = v.sqrt();
            } else {
                l[r][c] = v / l[c][c];
            }
        }
        let mut v = innovation.h[r];
        for k in 0..r {
            v -= l[r][k] * y[k];
        }
        y[r] = v / l[r][r];
        d2 += y[r] * y[r];
    }
    Some(d2)
}

/// One pairing held by a [`JointCompatibility`].
#[derive(Debug, Clone, Copy)]
struct Entry {
    dim: usize,
    /// First row of this pairing in the joint innovation.
    row: usize,
    /// `D²` before this pairing was added.
    distance_before: f64,
}

/// The joint innovation covariance of a growing set of pairings, kept as its lower Cholesky
/// factor (packed by rows) and the whitened joint innovation; see the module docs for the
/// bordered update.
///
/// Push and pop follow a depth-first search: [`push`](Self::push) appends a pairing in
/// `O(k²)`, [`pop`](Self::pop) removes the last one in `O(1)`. Buffers are reused, so a
/// search allocates only while its depth grows.
#[derive(Debug, Clone, Default)]
pub struct JointCompatibility {
    /// Lower factor, row `r` (length `r + 1`) at offset `r (r + 1) / 2`.
    l: Vec<f64>,
    /// Whitened joint innovation `L⁻¹ H`.
    y: Vec<f64>,
    pairings: Vec<Pairing>,
    entries: Vec<Entry>,
    /// Cross block `B` of the pairing being pushed, column-major (`c · D + r`).
    scratch: Vec<f64>,
    distance: f64,
}

impl JointCompatibility {
    /// An empty set of pairings.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty set with room for `rows` rows of joint innovation.
    #[must_use]
    pub fn with_capacity(rows: usize) -> Self {
        Self {
            l: Vec::with_capacity(rows * (rows + 1) / 2),
            y: Vec::with_capacity(rows),
            pairings: Vec::with_capacity(rows),
            entries: Vec::with_capacity(rows),
            scratch: Vec::with_capacity(3 * rows),
            distance: 0.0,
        }
    }

    /// Number of pairings held.
    #[must_use]
    pub fn len(&self) -> usize {
        self.pairings.len()
    }

    /// True when no pairing is held.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.pairings.is_empty()
    }

    /// Degrees of freedom of the joint test: the sum of the pairings' dimensions.
    #[must_use]
    pub fn dof(&self) -> usize {
        self.y.len()
    }

    /// The joint squared Mahalanobis distance `D² = Hᵀ C⁻¹ H` (0 when empty).
    #[must_use]
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// The pairings held, in the order they were pushed.
    #[must_use]
    pub fn pairings(&self) -> &[Pairing] {
        &self.pairings
    }

    /// Removes every pairing (keeps the buffers).
    pub fn clear(&mut self) {
        self.l.clear();
        self.y.clear();
        self.pairings.clear();
        self.entries.clear();
        self.distance = 0.0;
    }

    /// Adds `pairing`, whose innovation (from the model, validated) is `innovation`, by a
    /// bordered update of the factor. Returns the new joint distance `D²`, or `None` when the
    /// joint covariance with this pairing is not positive definite; then the set is unchanged.
    ///
    /// The model's cross covariances `E[h_a h_pᵀ]` with every held pairing `a` are read once.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when a cross covariance is not finite.
    pub fn push(
        &mut self,
        model: &dyn CompatibilityModel,
        pairing: Pairing,
        innovation: &Innovation,
    ) -> Result<Option<f64>, AssociationError> {
        let dim = innovation.dim;
        let n = self.y.len();
        // Gather B (n x dim), column-major.
        self.scratch.clear();
        self.scratch.resize(n * dim, 0.0);
        for (a, e) in self.pairings.iter().zip(&self.entries) {
            let cross = model.cross_covariance(*a, pairing);
            for r in 0..e.dim {
                for c in 0..dim {
                    let v = cross[(r, c)];
                    if !v.is_finite() {
                        return Err(AssociationError::Model(format!(
                            "cross covariance of ({}, {}) and ({}, {}): entry [{r},{c}] = {v} is \
                             not finite",
                            a.observation, a.feature, pairing.observation, pairing.feature
                        )));
                    }
                    self.scratch[c * n + e.row + r] = v;
                }
            }
        }
        // Forward substitution L X = B, in place, column by column.
        for c in 0..dim {
            let col = &mut self.scratch[c * n..(c + 1) * n];
            for r in 0..n {
                let row = &self.l[r * (r + 1) / 2..r * (r + 1) / 2 + r + 1];
                let mut v = col[r];
                for (lk, xk) in row[..r].iter().zip(&col[..r]) {
                    v -= lk * xk;
                }
                col[r] = v / row[r];
            }
        }
        // Schur complement S_p − XᵀX and its Cholesky factor M; new whitened entries.
        let mut m = [[0.0f64; 3]; 3];
        let mut y_new = [0.0f64; 3];
        let mut added = 0.0;
        for r in 0..dim {
            let xr = &self.scratch[r * n..(r + 1) * n];
            for c in 0..=r {
                let xc = &self.scratch[c * n..(c + 1) * n];
                let mut v = 0.5 * (innovation.s[(r, c)] + innovation.s[(c, r)]);
                v -= xr.iter().zip(xc).map(|(a, b)| a * b).sum::<f64>();
                v -= m[r][..c].iter().zip(&m[c][..c]).map(|(a, b)| a * b).sum::<f64>();
                if r == c {
                    if !pivot_ok(v, innovation.s[(r, r)]) {
                        return Ok(None);
                    }
                    m[r][r] = v.sqrt();
                } else {
                    m[r][c] = v / m[c][c];
                }
            }
            let mut v = innovation.h[r] - xr.iter().zip(&self.y).map(|(a, b)| a * b).sum::<f64>();
            for k in 0..r {
                v -= m[r][k] * y_new[k];
            }
            y_new[r] = v / m[r][r];
            added += y_new[r] * y_new[r];
        }
        // Commit: append the new rows [Xᵀ | M] of the factor.
        for r in 0..dim {
            self.l.extend_from_slice(&self.scratch[r * n..(r + 1) * n]);
            self.l.extend_from_slice(&m[r][..=r]);
            self.y.push(y_new[r]);
        }
        self.entries.push(Entry { dim, row: n, distance_before: self.distance });
        self.pairings.push(pairing);
        self.distance += added;
        Ok(Some(self.distance))
    }

    /// Removes the last pairing pushed, restoring the factor and distance before it.
    pub fn pop(&mut self) -> Option<Pairing> {
        let e = self.entries.pop()?;
        self.l.truncate(e.row * (e.row + 1) / 2);
        self.y.truncate(e.row);
        self.distance = e.distance_before;
        self.pairings.pop()
    }
}

/// The joint distance of a set of pairings and its degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointDistance {
    /// `D² = Hᵀ C⁻¹ H`.
    pub distance: f64,
    /// `Σ dim`, the degrees of freedom of the joint chi-square test.
    pub dof: usize,
}

/// The joint distance of `pairings` computed from scratch: the whole joint covariance is
/// assembled from the model and factorised (nalgebra's dense Cholesky), `O(D³)`. The
/// reference against which the incremental [`JointCompatibility`] is tested, and a tool for
/// callers who want to check a hypothesis once. `Ok(None)` when the joint covariance is not
/// positive definite (same tolerance as the incremental form).
///
/// # Errors
/// [`AssociationError::Input`] when two pairings share an observation or a pairing cannot
/// pair (the model gives no innovation); [`AssociationError::Model`] when the model's output
/// breaks the contract.
pub fn joint_distance(
    model: &dyn CompatibilityModel,
    pairings: &[Pairing],
) -> Result<Option<JointDistance>, AssociationError> {
    let mut innovations = Vec::with_capacity(pairings.len());
    for (k, p) in pairings.iter().enumerate() {
        if pairings[..k].iter().any(|q| q.observation == p.observation) {
            return Err(AssociationError::Input(format!(
                "observation {} appears twice in the pairings",
                p.observation
            )));
        }
        let inn = model.innovation(p.observation, p.feature).ok_or_else(|| {
            AssociationError::Input(format!(
                "observation {} cannot pair with feature {}",
                p.observation, p.feature
            ))
        })?;
        validate_innovation(&inn, p.observation, p.feature)?;
        innovations.push(inn);
    }
    let mut rows = Vec::with_capacity(pairings.len());
    let mut dof = 0;
    for inn in &innovations {
        rows.push(dof);
        dof += inn.dim;
    }
    if dof == 0 {
        return Ok(Some(JointDistance { distance: 0.0, dof: 0 }));
    }
    let mut c = DMatrix::<f64>::zeros(dof, dof);
    let mut h = DVector::<f64>::zeros(dof);
    for (a, inn) in innovations.iter().enumerate() {
        for r in 0..inn.dim {
            h[rows[a] + r] = inn.h[r];
            for q in 0..inn.dim {
                c[(rows[a] + r, rows[a] + q)] = 0.5 * (inn.s[(r, q)] + inn.s[(q, r)]);
            }
        }
        for b in 0..a {
            let cross: Matrix3<f64> = model.cross_covariance(pairings[b], pairings[a]);
            for r in 0..innovations[b].dim {
                for q in 0..inn.dim {
                    let v = cross[(r, q)];
                    if !v.is_finite() {
                        return Err(AssociationError::Model(format!(
                            "cross covariance entry [{r},{q}] = {v} is not finite"
                        )));
                    }
                    c[(rows[b] + r, rows[a] + q)] = v;
                    c[(rows[a] + q, rows[b] + r)] = v;
                }
            }
        }
    }
    let diag: Vec<f64> = (0..dof).map(|r| c[(r, r)]).collect();
    let Some(chol) = c.cholesky() else { return Ok(None) };
    let l = chol.l();
    if (0..dof).any(|r| !pivot_ok(l[(r, r)] * l[(r, r)], diag[r])) {
        return Ok(None);
    }
    let y = l
        .solve_lower_triangular(&h)
        .ok_or_else(|| AssociationError::Model("joint covariance factor is singular".to_owned()))?;
    Ok(Some(JointDistance { distance: y.norm_squared(), dof }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A model where every pairing is given explicitly: innovations and one shared cross block.
    struct Fixed {
        inn: Vec<Innovation>,
        cross: Matrix3<f64>,
    }

    impl CompatibilityModel for Fixed {
        fn num_observations(&self) -> usize {
            self.inn.len()
        }
        fn num_features(&self) -> usize {
            1
        }
        fn innovation(&self, i: usize, _: usize) -> Option<Innovation> {
            Some(self.inn[i])
        }
        fn cross_covariance(&self, _: Pairing, _: Pairing) -> Matrix3<f64> {
            self.cross
        }
    }

    fn inn(dim: usize, h: [f64; 3], s: f64) -> Innovation {
        let mut sm = Matrix3::zeros();
        for r in 0..dim.min(3) {
            sm[(r, r)] = s;
        }
        Innovation { dim, h: Vector3::from(h), s: sm }
    }

    #[test]
    fn individual_distance_of_a_diagonal_covariance() {
        let i = inn(2, [1.0, 2.0, 0.0], 4.0);
        assert!((individual_distance(&i).expect("pd") - 1.25).abs() < 1e-12);
        assert_eq!(individual_distance(&inn(2, [1.0, 0.0, 0.0], 0.0)), None);
        assert_eq!(individual_distance(&inn(1, [1.0, 0.0, 0.0], -1.0)), None);
    }

    #[test]
    fn push_pop_matches_scratch_and_restores_state() {
        let mut cross = Matrix3::zeros();
        cross[(0, 0)] = 0.3;
        cross[(1, 1)] = -0.2;
        cross[(0, 1)] = 0.1;
        let model = Fixed {
            inn: vec![
                inn(2, [0.5, -0.2, 0.0], 1.0),
                inn(1, [0.7, 0.0, 0.0], 2.0),
                inn(2, [0.1, 0.9, 0.0], 1.5),
            ],
            cross,
        };
        let ps: Vec<Pairing> = (0..3).map(|i| Pairing { observation: i, feature: 0 }).collect();
        let mut joint = JointCompatibility::new();
        for (k, p) in ps.iter().enumerate() {
            let d = joint.push(&model, *p, &model.inn[k]).expect("finite").expect("pd");
            let scratch = joint_distance(&model, &ps[..=k]).expect("valid").expect("pd");
            assert!((d - scratch.distance).abs() < 1e-12, "{d} vs {scratch:?}");
            assert_eq!(joint.dof(), scratch.dof);
        }
        let d2 = joint_distance(&model, &ps[..2]).expect("valid").expect("pd").distance;
        assert_eq!(joint.pop(), Some(ps[2]));
        assert!((joint.distance() - d2).abs() < 1e-12);
        assert_eq!(joint.dof(), 3);
        let again = joint.push(&model, ps[2], &model.inn[2]).expect("ok").expect("pd");
        let full = joint_distance(&model, &ps).expect("valid").expect("pd").distance;
        assert!((again - full).abs() < 1e-12);
    }

    #[test]
    fn an_indefinite_joint_covariance_is_incompatible_not_a_panic() {
        // Two 1-d innovations of variance 1 with cross covariance 2: C is indefinite.
        let mut cross = Matrix3::zeros();
        cross[(0, 0)] = 2.0;
        let model =
            Fixed { inn: vec![inn(1, [0.1, 0.0, 0.0], 1.0), inn(1, [0.1, 0.0, 0.0], 1.0)], cross };
        let mut joint = JointCompatibility::new();
        let a = Pairing { observation: 0, feature: 0 };
        let b = Pairing { observation: 1, feature: 0 };
        assert!(joint.push(&model, a, &model.inn[0]).expect("ok").is_some());
        assert_eq!(joint.push(&model, b, &model.inn[1]).expect("ok"), None);
        assert_eq!(joint.len(), 1, "a failed push leaves the set unchanged");
        assert_eq!(joint_distance(&model, &[a, b]).expect("valid"), None);
        // Exactly singular (cross = 1): also incompatible.
        let mut cross1 = Matrix3::zeros();
        cross1[(0, 0)] = 1.0;
        let singular = Fixed { inn: model.inn.clone(), cross: cross1 };
        let mut joint = JointCompatibility::new();
        assert!(joint.push(&singular, a, &singular.inn[0]).expect("ok").is_some());
        assert_eq!(joint.push(&singular, b, &singular.inn[1]).expect("ok"), None);
        // NaN cross covariance: a contract breach.
        let mut nan = Matrix3::zeros();
        nan[(0, 0)] = f64::NAN;
        let broken = Fixed { inn: model.inn.clone(), cross: nan };
        let mut joint = JointCompatibility::new();
        assert!(joint.push(&broken, a, &broken.inn[0]).expect("ok").is_some());
        assert!(matches!(joint.push(&broken, b, &broken.inn[1]), Err(AssociationError::Model(_))));
    }

    #[test]
    fn validation_names_the_problem() {
        let mut bad = inn(2, [f64::NAN, 0.0, 0.0], 1.0);
        assert!(
            matches!(validate_innovation(&bad, 3, 4), Err(AssociationError::Model(m)) if m.contains("observation 3") && m.contains("h[0]"))
        );
        bad = inn(4, [0.0; 3], 1.0);
        assert!(validate_innovation(&bad, 0, 0).is_err());
        bad = inn(0, [0.0; 3], 1.0);
        assert!(validate_innovation(&bad, 0, 0).is_err());
        bad = inn(2, [0.0; 3], 1.0);
        bad.s[(0, 1)] = 0.5;
        assert!(
            matches!(validate_innovation(&bad, 0, 0), Err(AssociationError::Model(m)) if m.contains("symmetric"))
        );
        bad.s[(1, 0)] = 0.5;
        assert!(validate_innovation(&bad, 0, 0).is_ok());
        let dup = [Pairing { observation: 0, feature: 0 }, Pairing { observation: 0, feature: 0 }];
        let model = Fixed { inn: vec![inn(1, [0.0; 3], 1.0)], cross: Matrix3::zeros() };
        assert!(matches!(joint_distance(&model, &dup), Err(AssociationError::Input(_))));
    }
}
