//! SE(2) location vectors and the composition operators of Smith, Self and Cheeseman.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::angle::wrap_angle;

/// A location vector `x_AB = (x, y, θ)`: the pose of frame B relative to frame A.
///
/// Metres and radians; `θ` is kept wrapped to `(-π, π]` by every constructor and operation.
/// Name values by their frames (`world_from_robot`, `robot_from_sensor`) so that
/// `world_from_sensor = world_from_robot.compose(&robot_from_sensor)` reads right.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// Translation along A's x axis (m).
    pub x: f64,
    /// Translation along A's y axis (m).
    pub y: f64,
    /// Rotation from A to B (rad), in `(-π, π]`.
    pub theta: f64,
}

impl Pose2 {
    /// The identity (B coincides with A).
    pub const IDENTITY: Self = Self { x: 0.0, y: 0.0, theta: 0.0 };

    /// A pose; `theta` is wrapped to `(-π, π]`.
    #[inline]
    #[must_use]
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta: wrap_angle(theta) }
    }

    /// From a vector `(x, y, θ)`; `θ` is wrapped.
    #[inline]
    #[must_use]
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v[0], v[1], v[2])
    }

    /// As a vector `(x, y, θ)`.
    #[inline]
    #[must_use]
    pub fn to_vector(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.theta)
    }

    /// The translation part.
    #[inline]
    #[must_use]
    pub fn translation(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// True when all three components are finite.
    #[inline]
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// Composition `x_AC = x_AB ⊕ x_BC` (`self` is `x_AB`).
    #[inline]
    #[must_use]
    pub fn compose(&self, other: &Self) -> Self {
        let (s, c) = self.theta.sin_cos();
        Self::new(
            self.x + other.x * c - other.y * s,
            self.y + other.x * s + other.y * c,
            self.theta + other.theta,
        )
    }

    /// The pose a fraction `s` of the way from `self` to `other`: positions linearly, the
    /// heading along the shorter arc (wrapped); `s = 0` gives `self`'s position and heading
    /// (wrapped).
    #[inline]
    #[must_use]
    pub fn interpolate(&self, other: &Self, s: f64) -> Self {
        let dtheta = crate::wrap_angle(other.theta - self.theta);
        Self::new(
            self.x + s * (other.x - self.x),
            self.y + s * (other.y - self.y),
            crate::wrap_angle(self.theta + s * dtheta),
        )
    }

    /// Inversion `x_BA = ⊖x_AB`.
    #[inline]
    #[must_use]
    pub fn inverse(&self) -> Self {
        let (s, c) = self.theta.sin_cos();
        Self::new(-self.x * c - self.y * s, self.x * s - self.y * c, -self.theta)
    }

    /// The relative location `x_BC = ⊖x_AB ⊕ x_AC` (`self` is `x_AB`, `other` is `x_AC`).
    #[inline]
    #[must_use]
    pub fn between(&self, other: &Self) -> Self {
        self.inverse().compose(other)
    }

    /// Maps a point given in frame B to frame A (`self` is `x_AB`).
    #[inline]
    #[must_use]
    pub fn transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        Vector2::new(self.x + p.x * c - p.y * s, self.y + p.x * s + p.y * c)
    }

    /// Maps a point given in frame A to frame B (`self` is `x_AB`).
    #[inline]
    #[must_use]
    pub fn inverse_transform_point(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (p.x - self.x, p.y - self.y);
        Vector2::new(dx * c + dy * s, -dx * s + dy * c)
    }

    /// `J1⊕{x1, x2} = ∂(x1 ⊕ x2)/∂x1` (`self` is `x1`).
    #[inline]
    #[must_use]
    pub fn j_compose_wrt_first(&self, other: &Self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(
            1.0,
            0.0,
            -other.x * s - other.y * c,
            0.0,
            1.0,
            other.x * c - other.y * s,
            0.0,
            0.0,
            1.0,
        )
    }

    /// `J2⊕{x1, x2} = ∂(x1 ⊕ x2)/∂x2` (`self` is `x1`; it does not depend on `x2`).
    #[inline]
    #[must_use]
    pub fn j_compose_wrt_second(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// `J⊖{x} = ∂(⊖x)/∂x`.
    #[inline]
    #[must_use]
    pub fn j_inverse(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(
            -c,
            -s,
            self.x * s - self.y * c,
            s,
            -c,
            self.x * c + self.y * s,
            0.0,
            0.0,
            -1.0,
        )
    }

    /// Both Jacobians of [`between`](Self::between): `(∂(⊖a ⊕ b)/∂a, ∂(⊖a ⊕ b)/∂b)`
    /// with `self = a`. They are `J1⊕{⊖a, b} J⊖{a}` and `J2⊕{⊖a, b}`.
    #[inline]
    #[must_use]
    pub fn j_between(&self, other: &Self) -> (Matrix3<f64>, Matrix3<f64>) {
        let inv = self.inverse();
        (inv.j_compose_wrt_first(other) * self.j_inverse(), inv.j_compose_wrt_second())
    }

    /// The Jacobian `J_x` that carries a differential location across this pose:
    /// `x̂' ⊕ d ⊕ x ≈ x̂' ⊕ x ⊕ (J_x d)`, i.e. `J_x = ∂(⊖x ⊕ d ⊕ x)/∂d` at `d = 0`
    /// (`self` is `x`). It is `J1⊕{⊖x, x} J2⊕{⊖x, 0}`:
    ///
    /// ```text
    /// J_x = [[ cos θ, sin θ, x sin θ − y cos θ],
    ///        [−sin θ, cos θ, x cos θ + y sin θ],
    ///        [   0,     0,          1         ]]
    /// ```
    ///
    /// This is what moves a robot perturbation into an observation's frame (SPMap) and what
    /// expresses a perturbation in another frame attached to the same entity.
    #[inline]
    #[must_use]
    pub fn j_transfer(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, s, self.x * s - self.y * c, -s, c, self.x * c + self.y * s, 0.0, 0.0, 1.0)
    }
}

impl std::fmt::Display for Pose2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({:.6}, {:.6}, {:.6})", self.x, self.y, self.theta)
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "exact values are what these tests check")]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn compose_hand_case() {
        let a = Pose2::new(1.0, 0.0, FRAC_PI_2);
        let b = Pose2::new(1.0, 0.0, 0.0);
        let c = a.compose(&b);
        assert!((c.x - 1.0).abs() < 1e-12 && (c.y - 1.0).abs() < 1e-12);
        assert!((c.theta - FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn compose_wraps_the_angle() {
        let a = Pose2::new(0.0, 0.0, 3.0);
        let c = a.compose(&a);
        assert!((c.theta - (6.0 - 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn points_round_trip() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let p = Vector2::new(0.3, 4.0);
        let q = a.inverse_transform_point(&a.transform_point(&p));
        assert!((p - q).norm() < 1e-12);
        let c = a.compose(&Pose2::new(p.x, p.y, 0.0));
        assert!((c.translation() - a.transform_point(&p)).norm() < 1e-12);
    }
}
