//! The SPMap symmetries-and-perturbation model: feature kinds, binding matrices, the pairing
//! constraint and the Jacobians of new features (Castellanos & Tardós; paper Eqs. 8-14).
//!
//! Small matrices are returned *padded* in fixed 3x3 / 3-vector types, with no allocation:
//! only the top-left block given by the dimensions (`dof`, `rows`) is meaningful and the rest
//! is zero. Use `m.view((0, 0), (rows, cols))` to get the block.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{DMatrix, Matrix2, Matrix3, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::{GeometryError, Pose2, Segment};

/// Tolerance for "this frame change respects the symmetry" (m and rad).
const SYMMETRY_TOL: f64 = 1e-9;

/// The kinds of SPMap features: what degrees of freedom their perturbation holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureKind {
    /// The robot: a full location, `B = I₃`, `p = (dx, dy, dθ)`.
    Robot,
    /// An oriented point (a corner): a full location, `B = I₃`.
    OrientedPoint,
    /// A point: its frame's orientation is arbitrary, `B = [[1,0,0],[0,1,0]]`, `p = (dx, dy)`.
    Point,
    /// A segment, frame on the line with x along it: motion along the line is a symmetry,
    /// `B = [[0,1,0],[0,0,1]]`, `p = (dy, dθ)`.
    Segment,
}

impl FeatureKind {
    /// Number of degrees of freedom of the perturbation (rows of `B`).
    #[inline]
    #[must_use]
    pub const fn dof(self) -> usize {
        match self {
            Self::Robot | Self::OrientedPoint => 3,
            Self::Point | Self::Segment => 2,
        }
    }

    /// The binding matrix as the rows of `I₃` it selects: `B = I₃[rows, :]`.
    #[inline]
    #[must_use]
    pub const fn binding_rows(self) -> &'static [usize] {
        match self {
            Self::Robot | Self::OrientedPoint => &[0, 1, 2],
            Self::Point => &[0, 1],
            Self::Segment => &[1, 2],
        }
    }

    /// The binding matrix `B` (`dof x 3`), allocated; for documentation and tests.
    #[must_use]
    pub fn binding_matrix(self) -> DMatrix<f64> {
        let rows = self.binding_rows();
        DMatrix::from_fn(rows.len(), 3, |i, j| if rows[i] == j { 1.0 } else { 0.0 })
    }

    /// `Bᵀ p`: the differential location of a (padded) perturbation `p`.
    #[inline]
    #[must_use]
    pub fn differential(self, p: &Vector3<f64>) -> Vector3<f64> {
        let mut d = Vector3::zeros();
        for (i, &r) in self.binding_rows().iter().enumerate() {
            d[r] = p[i];
        }
        d
    }

    /// `B d`: the (padded) perturbation of a differential location `d`.
    #[inline]
    #[must_use]
    pub fn perturbation(self, d: &Vector3<f64>) -> Vector3<f64> {
        let mut p = Vector3::zeros();
        for (i, &r) in self.binding_rows().iter().enumerate() {
            p[i] = d[r];
        }
        p
    }

    /// `B M`: the rows of `M` that this kind keeps, padded.
    #[inline]
    #[must_use]
    pub fn bind_rows(self, m: &Matrix3<f64>) -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for (i, &r) in self.binding_rows().iter().enumerate() {
            out.set_row(i, &m.row(r));
        }
        out
    }

    /// `M Bᵀ`: the columns of `M` that act on this kind's perturbation, padded.
    #[inline]
    #[must_use]
    pub fn bind_columns(self, m: &Matrix3<f64>) -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for (i, &r) in self.binding_rows().iter().enumerate() {
            out.set_column(i, &m.column(r));
        }
        out
    }

    /// The self-binding: the Jacobian `∂p'/∂p = B J_{x_FF'} Bᵀ` (padded `dof x dof`) that
    /// re-expresses this feature's perturbation `p` (in frame F) as `p'` in another frame F'
    /// attached to the same feature, with `feature_from_new = x_FF'`.
    ///
    /// The new frame must respect the feature's symmetries: a segment's frame may only slide
    /// along the line and turn by 0 or π (`y = 0`, `θ ∈ {0, π}`); a point's frame may only
    /// turn (`x = y = 0`); robots and oriented points accept any frame change. For a segment
    /// slid by `t`, this is `[[1, t], [0, 1]]`.
    ///
    /// # Errors
    /// [`GeometryError::BrokenSymmetry`] if the frame change is not allowed.
    pub fn self_binding(self, feature_from_new: &Pose2) -> Result<Matrix3<f64>, GeometryError> {
        let x = feature_from_new;
        let ok = match self {
            Self::Robot | Self::OrientedPoint => true,
            Self::Point => x.x.abs() <= SYMMETRY_TOL && x.y.abs() <= SYMMETRY_TOL,
            Self::Segment => {
                x.y.abs() <= SYMMETRY_TOL
                    && (x.theta.abs() <= SYMMETRY_TOL || (x.theta.abs() - PI).abs() <= SYMMETRY_TOL)
            }
        };
        if !ok {
            return Err(GeometryError::BrokenSymmetry {
                kind: self,
                x: x.x,
                y: x.y,
                theta: x.theta,
            });
        }
        Ok(self.bind_columns(&self.bind_rows(&x.j_transfer())))
    }
}

/// `x̂ ⊕ Bᵀ p`: applies a perturbation (a correction) of `p.len() == kind.dof()` values to an
/// estimated location, as after an EKF update (the perturbation is then reset to zero).
///
/// # Errors
/// [`GeometryError::DimensionMismatch`] if `p` has the wrong length.
pub fn apply_perturbation(
    estimate: &Pose2,
    kind: FeatureKind,
    p: &[f64],
) -> Result<Pose2, GeometryError> {
    if p.len() != kind.dof() {
        return Err(GeometryError::DimensionMismatch {
            what: "perturbation length",
            expected: kind.dof(),
            got: p.len(),
        });
    }
    let mut padded = Vector3::zeros();
    padded.as_mut_slice()[..p.len()].copy_from_slice(p);
    Ok(estimate.compose(&Pose2::from_vector(&kind.differential(&padded))))
}

/// The rows of `x_EF` that a pairing between an observed feature of kind `observed` (E) and a
/// map feature of kind `map` (F) constrains: `B_EF = I₃[rows, :]`.
///
/// - segment–segment: `y` and `θ` of F in E (the supports coincide);
/// - point–point, point–oriented point, oriented point–point: `x` and `y`;
/// - oriented point / robot with oriented point / robot: all three.
///
/// # Errors
/// [`GeometryError::UnsupportedPairing`] for other combinations.
pub fn pairing_rows(
    observed: FeatureKind,
    map: FeatureKind,
) -> Result<&'static [usize], GeometryError> {
    use FeatureKind as K;
    match (observed, map) {
        (K::Segment, K::Segment) => Ok(&[1, 2]),
        (K::Point, K::Point | K::OrientedPoint) | (K::OrientedPoint | K::Robot, K::Point) => {
            Ok(&[0, 1])
        }
        (K::OrientedPoint | K::Robot, K::OrientedPoint | K::Robot) => Ok(&[0, 1, 2]),
        _ => Err(GeometryError::UnsupportedPairing { observed, map }),
    }
}

/// The pairing constraint `h = B_EF x_EF` (paper Eqs. 8-10) linearised in the perturbations of
/// the robot (`p_R`, 3), the observation (`p_E`, `dof_E`) and the map feature (`p_F`,
/// `dof_F`): `h(p) ≈ h + H_R p_R + H_E p_E + H_F p_F`.
///
/// All matrices are padded: rows `0..rows`, columns `0..dof` are meaningful.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairingLinearization {
    /// Number of constrained rows (the dimension of `h`).
    pub rows: usize,
    /// `ĥ = B_EF x̂_EF`, angles wrapped (padded).
    pub h: Vector3<f64>,
    /// `H_R = ∂h/∂p_R` (`rows x 3`).
    pub wrt_robot: Matrix3<f64>,
    /// `H_E = ∂h/∂p_E` (`rows x dof_E`), with respect to the observation's perturbation as
    /// given (before any flip).
    pub wrt_observation: Matrix3<f64>,
    /// `H_F = ∂h/∂p_F` (`rows x dof_F`).
    pub wrt_feature: Matrix3<f64>,
    /// `x̂_EF`, the map feature in the (possibly flipped) observation frame.
    pub feature_in_observation: Pose2,
    /// Whether the observed segment's frame was turned by π to face the map segment's way.
    pub flipped: bool,
}

/// Linearises the pairing of an observation `robot_from_obs` (E, kind `observed`) with a map
/// feature `world_from_feature` (F, kind `map`) seen from `world_from_robot`.
///
/// A segment's frame can face either way along the line; segments pair modulo π: when
/// `|θ_EF| > π/2` the observation's frame is turned by π first (see
/// [`pairing_constraint_with_flip`]).
///
/// # Errors
/// [`GeometryError::UnsupportedPairing`] when the kinds cannot pair.
pub fn pairing_constraint(
    world_from_robot: &Pose2,
    robot_from_obs: &Pose2,
    observed: FeatureKind,
    world_from_feature: &Pose2,
    map: FeatureKind,
) -> Result<PairingLinearization, GeometryError> {
    let flip = observed == FeatureKind::Segment
        && map == FeatureKind::Segment
        && world_from_robot.compose(robot_from_obs).between(world_from_feature).theta.abs()
            > FRAC_PI_2;
    pairing_constraint_with_flip(
        world_from_robot,
        robot_from_obs,
        observed,
        world_from_feature,
        map,
        flip,
    )
}

/// [`pairing_constraint`] with the flip of the observation's frame chosen by the caller.
///
/// With `flip`, E' = E ⊕ (0, 0, π); since `x̂_RE ⊕ d_E ⊕ (0,0,π) = x̂_RE' ⊕ J d_E` with
/// `J = diag(−1, −1, 1)`, `H_E` is still with respect to the original `p_E`, so the caller
/// keeps using the observation's covariance as it is.
///
/// With `d_R, d_E, d_F` the differential locations, `x_EF = ⊖(x̂_WR ⊕ d_R ⊕ x̂_RE ⊕ d_E) ⊕
/// x̂_WF ⊕ d_F` and, at zero,
/// `∂x_EF/∂d_F = J2⊕{x̂_EF, 0}`, `∂x_EF/∂d_E = −J1⊕{0, x̂_EF}`,
/// `∂x_EF/∂d_R = −J1⊕{0, x̂_EF} J_{x̂_RE}`; each is then bound: `H = B_EF (∂/∂d) Bᵀ`.
///
/// # Errors
/// [`GeometryError::UnsupportedPairing`] when the kinds cannot pair.
pub fn pairing_constraint_with_flip(
    world_from_robot: &Pose2,
    robot_from_obs: &Pose2,
    observed: FeatureKind,
    world_from_feature: &Pose2,
    map: FeatureKind,
    flip: bool,
) -> Result<PairingLinearization, GeometryError> {
    let rows = pairing_rows(observed, map)?;
    let turn = Pose2::new(0.0, 0.0, PI);
    let robot_from_e = if flip { robot_from_obs.compose(&turn) } else { *robot_from_obs };
    let world_from_e = world_from_robot.compose(&robot_from_e);
    let e_from_f = world_from_e.between(world_from_feature);

    let d_f = e_from_f.j_compose_wrt_second();
    let d_e_flipped = -Pose2::IDENTITY.j_compose_wrt_first(&e_from_f);
    let d_r = d_e_flipped * robot_from_e.j_transfer();
    let d_e = if flip { d_e_flipped * turn.j_transfer() } else { d_e_flipped };

    let select = |m: &Matrix3<f64>| {
        let mut out = Matrix3::zeros();
        for (i, &r) in rows.iter().enumerate() {
            out.set_row(i, &m.row(r));
        }
        out
    };
    let x_ef = e_from_f.to_vector();
    let mut h = Vector3::zeros();
    for (i, &r) in rows.iter().enumerate() {
        h[i] = x_ef[r];
    }
    Ok(PairingLinearization {
        rows: rows.len(),
        h,
        wrt_robot: select(&FeatureKind::Robot.bind_columns(&d_r)),
        wrt_observation: select(&observed.bind_columns(&d_e)),
        wrt_feature: select(&map.bind_columns(&d_f)),
        feature_in_observation: e_from_f,
        flipped: flip,
    })
}

/// The estimate of a new map feature and the Jacobians of its perturbation (paper Eqs. 13-14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewFeatureJacobians {
    /// `x̂_WF = x̂_WR ⊕ x̂_RE` (F's frame is E's frame).
    pub world_from_feature: Pose2,
    /// Perturbation size of the new feature (`dof_F`).
    pub dof: usize,
    /// `G_R = ∂p_F/∂p_R = B_F J_{x̂_RE}` (`dof_F x 3`).
    pub wrt_robot: Matrix3<f64>,
    /// `G_E = ∂p_F/∂p_E = B_F B_Eᵀ` (`dof_F x dof_E`).
    pub wrt_observation: Matrix3<f64>,
}

/// A new feature of kind `map` from an observation `robot_from_obs` of kind `observed`:
/// `p_F = B_F (J_{x̂_RE} B_Rᵀ p_R + B_Eᵀ p_E)` to first order. The new covariance block is
/// `G_R P_RR G_Rᵀ + G_E R G_Eᵀ` and its cross covariance with any state block X is
/// `G_R P_RX`.
///
/// # Errors
/// [`GeometryError::UnsupportedPairing`] if the observation does not determine every degree
/// of freedom of the map feature (e.g. an oriented point from a point).
pub fn new_feature_jacobians(
    world_from_robot: &Pose2,
    robot_from_obs: &Pose2,
    observed: FeatureKind,
    map: FeatureKind,
) -> Result<NewFeatureJacobians, GeometryError> {
    let have = observed.binding_rows();
    if !map.binding_rows().iter().all(|r| have.contains(r)) {
        return Err(GeometryError::UnsupportedPairing { observed, map });
    }
    let g_r = map.bind_rows(&robot_from_obs.j_transfer());
    let g_e = map.bind_rows(&observed.bind_columns(&Matrix3::identity()));
    Ok(NewFeatureJacobians {
        world_from_feature: world_from_robot.compose(robot_from_obs),
        dof: map.dof(),
        wrt_robot: g_r,
        wrt_observation: g_e,
    })
}

/// A feature observed in the robot frame: what extraction (or a simulator) hands to an
/// estimator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The kind of the observed feature.
    pub kind: FeatureKind,
    /// `x̂_RE`: the observed feature's frame in the robot frame.
    pub robot_from_feature: Pose2,
    /// Covariance `R` of the perturbation `p_E` (padded: `dof x dof` block, rest zero).
    pub cov: Matrix3<f64>,
    /// For segments, the extent `(start, end)` along the feature frame's x axis (m).
    pub extent: Option<(f64, f64)>,
    /// The true identity of the feature, when known (simulation): used by known-correspondence
    /// association and by evaluation, never by the estimators themselves.
    pub id: Option<u64>,
}

/// Checks that a padded covariance is finite, symmetric and positive semi-definite.
fn validate_cov(cov: &Matrix3<f64>, dof: usize) -> Result<(), GeometryError> {
    let what = "observation covariance";
    for v in cov.iter() {
        if !v.is_finite() {
            return Err(GeometryError::NonFinite { what, value: *v });
        }
    }
    let block = cov.view((0, 0), (dof, dof)).into_owned();
    let scale = block.amax().max(f64::MIN_POSITIVE);
    if (&block - block.transpose()).amax() > 1e-9 * scale {
        return Err(GeometryError::NotPositiveDefinite { what, why: "not symmetric".into() });
    }
    let min_eig = SymmetricEigen::new(block).eigenvalues.min();
    if min_eig < -1e-12 * scale {
        return Err(GeometryError::NotPositiveDefinite {
            what,
            why: format!("smallest eigenvalue {min_eig:e} < 0"),
        });
    }
    Ok(())
}

impl Observation {
    /// An observed segment (in the robot frame) with the 2x2 covariance of `(dy, dθ)`.
    ///
    /// # Errors
    /// [`GeometryError::NonFinite`] or [`GeometryError::NotPositiveDefinite`] for a bad
    /// covariance.
    pub fn segment(
        robot_from_segment: &Segment,
        cov: &Matrix2<f64>,
    ) -> Result<Self, GeometryError> {
        let mut padded = Matrix3::zeros();
        padded.fixed_view_mut::<2, 2>(0, 0).copy_from(cov);
        validate_cov(&padded, 2)?;
        Ok(Self {
            kind: FeatureKind::Segment,
            robot_from_feature: robot_from_segment.frame(),
            cov: padded,
            extent: Some((robot_from_segment.start(), robot_from_segment.end())),
            id: None,
        })
    }

    /// An observed oriented point (corner) with the 3x3 covariance of `(dx, dy, dθ)`.
    ///
    /// # Errors
    /// As for [`Observation::segment`], and `NonFinite` for a non-finite pose.
    pub fn oriented_point(
        robot_from_feature: &Pose2,
        cov: &Matrix3<f64>,
    ) -> Result<Self, GeometryError> {
        if !robot_from_feature.is_finite() {
            return Err(GeometryError::NonFinite { what: "observed pose", value: f64::NAN });
        }
        validate_cov(cov, 3)?;
        Ok(Self {
            kind: FeatureKind::OrientedPoint,
            robot_from_feature: *robot_from_feature,
            cov: *cov,
            extent: None,
            id: None,
        })
    }

    /// An observed point with the 2x2 covariance of `(dx, dy)`.
    ///
    /// # Errors
    /// As for [`Observation::segment`].
    pub fn point(
        robot_from_point: &Vector2<f64>,
        cov: &Matrix2<f64>,
    ) -> Result<Self, GeometryError> {
        if !(robot_from_point.x.is_finite() && robot_from_point.y.is_finite()) {
            return Err(GeometryError::NonFinite { what: "observed point", value: f64::NAN });
        }
        let mut padded = Matrix3::zeros();
        padded.fixed_view_mut::<2, 2>(0, 0).copy_from(cov);
        validate_cov(&padded, 2)?;
        Ok(Self {
            kind: FeatureKind::Point,
            robot_from_feature: Pose2::new(robot_from_point.x, robot_from_point.y, 0.0),
            cov: padded,
            extent: None,
            id: None,
        })
    }

    /// The same observation with a known identity.
    #[must_use]
    pub fn with_id(mut self, id: u64) -> Self {
        self.id = Some(id);
        self
    }

    /// Degrees of freedom of the perturbation.
    #[inline]
    #[must_use]
    pub fn dof(&self) -> usize {
        self.kind.dof()
    }

    /// For a segment observation, the segment in the robot frame.
    #[must_use]
    pub fn segment_geometry(&self) -> Option<Segment> {
        let (a, b) = self.extent?;
        Segment::new(self.robot_from_feature, a, b).ok()
    }

    /// The observation with its frame turned by π (segments face either way): the
    /// perturbation `(dy, dθ)` becomes `(−dy, dθ)`, so the covariance's cross term changes sign.
    #[must_use]
    pub fn flipped(&self) -> Self {
        let turn = Pose2::new(0.0, 0.0, PI);
        let j = self.kind.bind_columns(&self.kind.bind_rows(&turn.j_transfer()));
        Self {
            robot_from_feature: self.robot_from_feature.compose(&turn),
            cov: j * self.cov * j.transpose(),
            extent: self.extent.map(|(a, b)| (-b, -a)),
            ..*self
        }
    }
}
