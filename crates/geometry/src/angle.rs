//! Angle wrapping.

use std::f64::consts::{PI, TAU};

/// Wraps an angle (radians) to the half-open interval `(-π, π]`.
///
/// `-π` maps to `π`. Non-finite input is returned unchanged (NaN stays NaN), so that callers
/// that validate their input can report it.
#[inline]
#[must_use]
pub fn wrap_angle(angle: f64) -> f64 {
    if !angle.is_finite() {
        return angle;
    }
    if angle > -PI && angle <= PI {
        return angle;
    }
    // rem_euclid is in [0, 2π] (2π only through rounding of tiny negative inputs).
    let a = angle.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

/// The wrapped difference `a - b`, in `(-π, π]`: what an angular innovation must use.
#[inline]
#[must_use]
pub fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "exact values are what these tests check")]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(PI + 1e-9) - (-PI + 1e-9)).abs() < 1e-12);
        assert!((wrap_angle(-PI - 1e-9) - (PI - 1e-9)).abs() < 1e-12);
        assert_eq!(wrap_angle(0.0), 0.0);
        assert!((wrap_angle(TAU) - 0.0).abs() < 1e-15);
        assert!((wrap_angle(-1e-17) - (-1e-17)).abs() < 1e-30);
        assert!((wrap_angle(1e6) - (1e6 % TAU - TAU)).abs() < 1e-9);
        assert!(wrap_angle(f64::NAN).is_nan());
        for k in -50..50 {
            let a = 0.3 + f64::from(k) * TAU;
            assert!((wrap_angle(a) - 0.3).abs() < 1e-9, "k = {k}");
        }
    }

    #[test]
    fn difference_across_the_seam() {
        // 179° - (-179°) is -2°, not 358°.
        let d = angle_diff(179f64.to_radians(), -179f64.to_radians());
        assert!((d - (-2f64).to_radians()).abs() < 1e-12);
        let d = angle_diff(-PI + 0.01, PI - 0.01);
        assert!((d - 0.02).abs() < 1e-12);
    }
}
