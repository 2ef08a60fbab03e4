//! Wheel odometry that calibrates itself against the scan matcher.
//!
//! For every increment that both the wheels (`u_w`) and a non-degenerate scan match (`u_s`,
//! covariance `Σ_s`) measured, the calibrator keeps running least-squares sums of
//!
//! - **systematic error**: the wheels' travel against the scan-matched travel along the
//!   wheels' direction of motion (`d_w = α d_s`: a wheel-radius error), and the wheels'
//!   rotation against the scan-matched rotation and travel (`θ_w = β θ_s + γ d_s`: a
//!   wheel-base error and a drift to one side), fitted this way round because the scan match
//!   is the precise one (the converse fit is diluted by the wheels' noise: on intel it
//!   found a rotation scale of 0.8); the correction is `d = d_w / α`,
//!   `θ = θ_w / β − γ d_w / (α β)`;
//! - **noise**: after the systematic part is taken out, the squared residual `e = u_s − ĉ(u_w)`
//!   along and across the motion and in heading, less the scan match's own variance, regressed
//!   on the model of [`OdometryNoise`]: `E[e_long²] = α d² + ε θ²`, `E[e_lat²] = β d² + ε θ²`,
//!   `E[e_θ²] = γ d² + δ θ²` (non-negative least squares); the noise is then
//!   `distance_fraction = √α`, `lateral_fraction = √β`, `translation_per_radian = √ε`,
//!   `heading_per_meter = √γ`, `heading_fraction = √δ`. The `ε` term is the translation of a
//!   robot turning on the spot (the wheels slip, the centre of rotation is not the wheels'
//!   midpoint): without it the wheels claim millimetres there, and every correct match that
//!   moved a few centimetres in a turn fails the gate.
//!
//! Both start from a prior worth [`CalibrationConfig::prior_steps`] steps of the preset (no
//! systematic error, the preset's noise), so that the first steps use the preset and a long run
//! uses what the run measured. A residual beyond [`CalibrationConfig::clip_sigmas`] standard
//! deviations of the current model is clipped to it (a wrong match does not blow the noise
//! up). Per-dataset hand settings are not needed: intel's poor wheels and fr-clinic's excellent
//! ones end up with their own noise from the same preset.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use segslam_geometry::{GaussianSpace, OdometryNoise, Pose2};
use serde::{Deserialize, Serialize};

use crate::ScanMatchError;
use crate::error::check;

/// How the wheel odometry calibrates itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Calibrate the noise.
    pub noise: bool,
    /// Calibrate the systematic error (scale of travel and rotation, drift).
    pub systematic: bool,
    /// Weight of the prior, in steps.
    pub prior_steps: f64,
    /// Travel (m) of a prior step.
    pub prior_step_distance: f64,
    /// Rotation (rad) of a prior step.
    pub prior_step_rotation: f64,
    /// Residuals beyond this many standard deviations of the current model are clipped.
    pub clip_sigmas: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            noise: true,
            systematic: false,
            prior_steps: 50.0,
            prior_step_distance: 0.2,
            prior_step_rotation: 0.1,
            clip_sigmas: 4.0,
        }
    }
}

impl CalibrationConfig {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ScanMatchError::Config`] naming the first bad one.
    pub fn validate(&self) -> Result<(), ScanMatchError> {
        check("calibration.prior_steps", self.prior_steps, 1e-3, 1e9, "[0.001, 1e9]")?;
        check(
            "calibration.prior_step_distance",
            self.prior_step_distance,
            1e-3,
            100.0,
            "[0.001, 100] m",
        )?;
        check(
            "calibration.prior_step_rotation",
            self.prior_step_rotation,
            1e-4,
            10.0,
            "[0.0001, 10] rad",
        )?;
        check("calibration.clip_sigmas", self.clip_sigmas, 1.0, 1e3, "[1, 1000]")?;
        Ok(())
    }
}

/// The systematic error of the wheels: `d_s = k_d d_w`, `θ_s = k_θ θ_w + b_θ d_w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Systematic {
    /// Scale of the travel.
    pub distance_scale: f64,
    /// Scale of the rotation.
    pub rotation_scale: f64,
    /// Heading drift (rad per metre travelled).
    pub drift: f64,
}

impl Systematic {
    /// No systematic error.
    pub const NONE: Self = Self { distance_scale: 1.0, rotation_scale: 1.0, drift: 0.0 };

    /// The wheel increment corrected.
    #[must_use]
    pub fn correct(&self, u: &Pose2) -> Pose2 {
        let d = u.x.hypot(u.y);
        Pose2::new(
            self.distance_scale * u.x,
            self.distance_scale * u.y,
            self.rotation_scale * u.theta + self.drift * d,
        )
    }
}

/// What the calibrator measured so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationState {
    /// Increments taken.
    pub steps: usize,
    /// Residuals clipped.
    pub clipped: usize,
    /// The systematic error.
    pub systematic: Systematic,
    /// The noise.
    pub noise: OdometryNoise,
}

/// Running sums of the calibration (see the module docs).
#[derive(Debug, Clone)]
pub struct OdometryCalibrator {
    config: CalibrationConfig,
    preset: OdometryNoise,
    // Systematic: travel scale (Σ d_s d_w, Σ d_w²), rotation [k_θ, b_θ] normal equations.
    dist: (f64, f64),
    rot_n: Matrix2<f64>,
    rot_b: Vector2<f64>,
    // Noise: translation 3x3 normal equations on (d² along, d² across, θ² in both) for
    // (α, β, ε), heading 2x2 normal equations on (d², θ²).
    trans_n: Matrix3<f64>,
    trans_b: Vector3<f64>,
    head_n: Matrix2<f64>,
    head_b: Vector2<f64>,
    state: CalibrationState,
}

impl OdometryCalibrator {
    /// A calibrator starting from `preset`.
    ///
    /// # Errors
    /// [`ScanMatchError::Config`] for a bad configuration or preset.
    pub fn new(config: CalibrationConfig, preset: OdometryNoise) -> Result<Self, ScanMatchError> {
        config.validate()?;
        preset.validate().map_err(|e| ScanMatchError::Input {
            what: "odometry noise preset",
            why: e.to_string(),
        })?;
        let (n0, d0, a0) =
            (config.prior_steps, config.prior_step_distance, config.prior_step_rotation);
        let (d2, a2) = (d0 * d0, a0 * a0);
        // Prior: n0 steps of pure travel d0 and n0 of pure rotation a0, exactly on the model.
        let mut head_n = Matrix2::zeros();
        let mut head_b = Vector2::zeros();
        for (x, target) in [
            (Vector2::new(d2, 0.0), preset.heading_per_meter.powi(2) * d2),
            (Vector2::new(0.0, a2), preset.heading_fraction.powi(2) * a2),
        ] {
            head_n += n0 * x * x.transpose();
            head_b += n0 * x * target;
        }
        // Translation prior: n0 steps of pure travel and n0 of pure rotation on the model.
        let mut trans_n = Matrix3::zeros();
        let mut trans_b = Vector3::zeros();
        let e0 = preset.translation_per_radian.powi(2) * a2;
        for (x, target) in [
            (Vector3::new(d2, 0.0, 0.0), preset.distance_fraction.powi(2) * d2),
            (Vector3::new(0.0, d2, 0.0), preset.lateral_fraction.powi(2) * d2),
            (Vector3::new(0.0, 0.0, a2), e0),
            (Vector3::new(0.0, 0.0, a2), e0),
        ] {
            trans_n += n0 * x * x.transpose();
            trans_b += n0 * x * target;
        }
        let mut rot_n = Matrix2::zeros();
        let mut rot_b = Vector2::zeros();
        for x in [Vector2::new(a0, 0.0), Vector2::new(0.0, d0)] {
            rot_n += n0 * x * x.transpose();
            rot_b += n0 * x * x.x; // θ_w = θ_s: β = 1, γ = 0
        }
        Ok(Self {
            config,
            preset,
            dist: (n0 * d2, n0 * d2),
            rot_n,
            rot_b,
            trans_n,
            trans_b,
            head_n,
            head_b,
            state: CalibrationState {
                steps: 0,
                clipped: 0,
                systematic: Systematic::NONE,
                noise: preset,
            },
        })
    }

    /// What the calibrator measured so far.
    #[must_use]
    pub fn state(&self) -> CalibrationState {
        self.state
    }

    /// The wheel increment corrected for the systematic error measured so far.
    #[must_use]
    pub fn correct(&self, wheel: &Pose2) -> Pose2 {
        if self.config.systematic { self.state.systematic.correct(wheel) } else { *wheel }
    }

    /// The covariance of a (corrected) wheel increment under the noise measured so far.
    #[must_use]
    pub fn covariance(&self, wheel: &Pose2) -> Matrix3<f64> {
        if self.config.noise {
            self.state.noise.covariance(wheel)
        } else {
            self.preset.covariance(wheel)
        }
    }

    /// Takes one increment measured by the wheels and by a (non-degenerate) scan match.
    pub fn observe(&mut self, wheel: &Pose2, scan: &Pose2, scan_cov: &Matrix3<f64>) {
        if !(wheel.is_finite() && scan.is_finite() && scan_cov.iter().all(|v| v.is_finite())) {
            return;
        }
        let d_w = wheel.x.hypot(wheel.y);
        let a_w = wheel.theta;
        // Direction of motion (forward if the wheels did not move).
        let dir = if d_w > 1e-9 { Vector2::new(wheel.x, wheel.y) / d_w } else { Vector2::x() };
        let perp = Vector2::new(-dir.y, dir.x);
        let s_xy = Vector2::new(scan.x, scan.y);
        // Noise sums, on the residual after the systematic correction.
        let pred = self.correct(wheel);
        let pred_cov = self.covariance(&pred);
        let r = scan.residual(&pred);
        let (e, e_th) = (Vector2::new(r.x, r.y), r.z);
        let (e_long, e_lat) = (dir.dot(&e), perp.dot(&e));
        let s_xy_cov = scan_cov.fixed_view::<2, 2>(0, 0).into_owned();
        let p_xy_cov = pred_cov.fixed_view::<2, 2>(0, 0).into_owned();
        let var = |c: &Matrix2<f64>, v: &Vector2<f64>| (v.transpose() * c * v)[(0, 0)];
        let clip = self.config.clip_sigmas.powi(2);
        let mut clipped = false;
        let mut residual = |e2: f64, model: f64, own: f64| {
            let limit = clip * (model + own);
            if e2 > limit {
                clipped = true;
                limit - own
            } else {
                e2 - own
            }
        };
        let y_long = residual(e_long * e_long, var(&p_xy_cov, &dir), var(&s_xy_cov, &dir));
        let y_lat = residual(e_lat * e_lat, var(&p_xy_cov, &perp), var(&s_xy_cov, &perp));
        let y_th = residual(e_th * e_th, pred_cov[(2, 2)], scan_cov[(2, 2)]);
        let (d2, a2) = (d_w * d_w, a_w * a_w);
        for (x, y) in [(Vector3::new(d2, 0.0, a2), y_long), (Vector3::new(0.0, d2, a2), y_lat)] {
            self.trans_n += x * x.transpose();
            self.trans_b += x * y;
        }
        let h = Vector2::new(d2, a2);
        self.head_n += h * h.transpose();
        self.head_b += h * y_th;
        // A clipped residual (a wheel jump, a wrong match) stays out of the systematic fit.
        if !clipped {
            // Systematic sums: the wheels regressed on the scan match (its noise is far smaller,
            // so the fit is not diluted by the regressor's noise, as the converse fit would be).
            let d_s = dir.dot(&s_xy);
            self.dist.0 += d_w * d_s;
            self.dist.1 += d_s * d_s;
            let x = Vector2::new(scan.theta, d_s);
            self.rot_n += x * x.transpose();
            self.rot_b += x * a_w;
        }
        self.state.steps += 1;
        self.state.clipped += usize::from(clipped);
        self.refresh();
    }

    fn refresh(&mut self) {
        let s = &mut self.state;
        if self.config.systematic {
            // d_w = α d_s, θ_w = β θ_s + γ d_s; corrected: d = d_w / α,
            // θ = θ_w / β − γ / (α β) d_w.
            let alpha = (self.dist.0 / self.dist.1).clamp(0.5, 2.0);
            s.systematic.distance_scale = 1.0 / alpha;
            if let Some(sol) = self.rot_n.try_inverse().map(|inv| inv * self.rot_b) {
                let beta = sol.x.clamp(0.5, 2.0);
                s.systematic.rotation_scale = 1.0 / beta;
                s.systematic.drift = (-sol.y / (alpha * beta)).clamp(-0.5, 0.5);
            }
        }
        if self.config.noise {
            let sol = nonnegative_least_squares(&self.trans_n, &self.trans_b);
            s.noise.distance_fraction = sol.x.sqrt();
            s.noise.lateral_fraction = sol.y.sqrt();
            s.noise.translation_per_radian = sol.z.sqrt();
            if let Some(sol) = nonnegative_2x2(&self.head_n, &self.head_b) {
                s.noise.heading_per_meter = sol.x.sqrt();
                s.noise.heading_fraction = sol.y.sqrt();
            }
        }
    }
}

/// The non-negative least-squares solution of the 2x2 normal equations `n x = b`.
fn nonnegative_2x2(n: &Matrix2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let free = n.try_inverse().map(|inv| inv * b)?;
    if free.x >= 0.0 && free.y >= 0.0 {
        return Some(free);
    }
    // One coefficient at zero: the best of the two one-variable fits.
    let only_x = Vector2::new((b.x / n[(0, 0)]).max(0.0), 0.0);
    let only_y = Vector2::new(0.0, (b.y / n[(1, 1)]).max(0.0));
    let cost = |x: &Vector2<f64>| (x.transpose() * n * x)[(0, 0)] - 2.0 * x.dot(b);
    Some(if cost(&only_x) <= cost(&only_y) { only_x } else { only_y })
}

/// `argmin zᵀ N z − 2 bᵀ z` over `z ≥ 0` (`N` symmetric positive semi-definite): the best
/// unconstrained solution of every set of free coefficients (the others at zero), the
/// feasible one of least cost (zero if none is).
fn nonnegative_least_squares(n: &Matrix3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let cost = |z: &Vector3<f64>| (z.transpose() * n * z)[(0, 0)] - 2.0 * z.dot(b);
    let mut best = (0.0, Vector3::zeros());
    for set in 1u8..8 {
        let free: Vec<usize> = (0..3).filter(|i| set & (1 << i) != 0).collect();
        let k = free.len();
        let sub = nalgebra::DMatrix::from_fn(k, k, |i, j| n[(free[i], free[j])]);
        let rhs = nalgebra::DVector::from_fn(k, |i, _| b[free[i]]);
        let Some(x) = sub.try_inverse().map(|inv| inv * rhs) else {
            continue;
        };
        if x.iter().any(|v| *v < 0.0 || !v.is_finite()) {
            continue;
        }
        let mut z = Vector3::zeros();
        for (i, &f) in free.iter().enumerate() {
            z[f] = x[i];
        }
        let c = cost(&z);
        if c < best.0 {
            best = (c, z);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn preset() -> OdometryNoise {
        crate::test_scans::wheel_noise()
    }

    /// Wheels with a 3 % travel error, a 5 % rotation error, a drift of 0.01 rad/m and noise
    /// other than the preset's: the calibrator finds all of them.
    #[test]
    fn the_calibrator_finds_the_wheels_systematic_error_and_noise() {
        let truth = OdometryNoise {
            distance_fraction: 0.02,
            lateral_fraction: 0.01,
            heading_per_meter: 0.01,
            heading_fraction: 0.03,
            translation_per_radian: 0.0,
            floor: [0.0; 3],
        };
        let config = CalibrationConfig { systematic: true, ..CalibrationConfig::default() };
        let mut cal = OdometryCalibrator::new(config, preset()).expect("ok");
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let std = Normal::new(0.0, 1.0).expect("normal");
        let scan_sigma = 0.002;
        let scan_cov = Matrix3::from_diagonal(
            &[scan_sigma * scan_sigma, scan_sigma * scan_sigma, 1e-6].into(),
        );
        for k in 0..20_000 {
            // Real motion: forward 0.1-0.3 m, turning up to 0.3 rad.
            let d = 0.1 + 0.2 * ((k * 7919) % 100) as f64 / 100.0;
            let a = 0.3 * (((k * 104_729) % 200) as f64 / 100.0 - 1.0);
            let real = Pose2::new(d * (a / 2.0).cos(), d * (a / 2.0).sin(), a);
            // The wheels: systematic error inverted, plus noise along/across the motion.
            let (sd, sl) = (truth.distance_fraction * d, truth.lateral_fraction * d);
            let sh = (truth.heading_per_meter.powi(2) * d * d
                + truth.heading_fraction.powi(2) * a * a)
                .sqrt();
            let dir = Vector2::new(real.x, real.y) / d;
            let perp = Vector2::new(-dir.y, dir.x);
            let xy = Vector2::new(real.x, real.y) / 1.03
                + dir * sd * std.sample(&mut rng)
                + perp * sl * std.sample(&mut rng);
            let th = (real.theta - 0.01 * d) / 1.05 + sh * std.sample(&mut rng);
            let wheel = Pose2::new(xy.x, xy.y, th);
            let scan = Pose2::new(
                real.x + scan_sigma * std.sample(&mut rng),
                real.y + scan_sigma * std.sample(&mut rng),
                real.theta + 1e-3 * std.sample(&mut rng),
            );
            cal.observe(&wheel, &scan, &scan_cov);
        }
        let s = cal.state();
        assert_eq!(s.steps, 20_000);
        assert!((s.systematic.distance_scale - 1.03).abs() < 0.003, "{s:?}");
        assert!((s.systematic.rotation_scale - 1.05).abs() < 0.01, "{s:?}");
        assert!((s.systematic.drift - 0.01).abs() < 0.005, "{s:?}");
        let n = s.noise;
        for (got, want) in [
            (n.distance_fraction, truth.distance_fraction * 1.03),
            (n.lateral_fraction, truth.lateral_fraction * 1.03),
            (n.heading_fraction, truth.heading_fraction * 1.05),
        ] {
            assert!((got / want - 1.0).abs() < 0.15, "{got} vs {want}: {n:?}");
        }
        assert!(n.heading_per_meter < 0.03, "{n:?}");
    }

    /// A robot that turns on the spot half the time: its wheels report no translation while
    /// it moves a few centimetres per radian. The calibrator finds that term (and still the
    /// travel's), and without it the fit would be the preset's millimetres.
    #[test]
    fn the_calibrator_finds_the_translation_of_a_robot_turning_on_the_spot() {
        let truth = OdometryNoise {
            distance_fraction: 0.03,
            lateral_fraction: 0.01,
            heading_per_meter: 0.01,
            heading_fraction: 0.05,
            translation_per_radian: 0.05,
            floor: [1e-12; 3],
        };
        let mut cal = OdometryCalibrator::new(CalibrationConfig::default(), preset()).expect("ok");
        assert!(cal.state().noise.translation_per_radian.abs() < 1e-15);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let std = Normal::new(0.0, 1.0).expect("normal");
        let scan_sigma = 0.001;
        let scan_cov = Matrix3::from_diagonal(
            &[scan_sigma * scan_sigma, scan_sigma * scan_sigma, 1e-8].into(),
        );
        for k in 0..20_000 {
            // Every other step turns on the spot (up to 0.4 rad); the others drive 0.1-0.3 m.
            let (d, a) = if k % 2 == 0 {
                (0.0, 0.4 * (((k * 104_729) % 200) as f64 / 100.0 - 1.0))
            } else {
                (0.1 + 0.2 * ((k * 7919) % 100) as f64 / 100.0, 0.1)
            };
            let real = Pose2::new(d * (a / 2.0).cos(), d * (a / 2.0).sin(), a);
            let q = truth.covariance(&real);
            let n = q.cholesky().expect("positive definite").l()
                * nalgebra::Vector3::new(
                    std.sample(&mut rng),
                    std.sample(&mut rng),
                    std.sample(&mut rng),
                );
            let wheel = Pose2::new(real.x + n.x, real.y + n.y, real.theta + n.z);
            let scan = Pose2::new(
                real.x + scan_sigma * std.sample(&mut rng),
                real.y + scan_sigma * std.sample(&mut rng),
                real.theta + 1e-4 * std.sample(&mut rng),
            );
            cal.observe(&wheel, &scan, &scan_cov);
        }
        let n = cal.state().noise;
        for (got, want) in [
            (n.translation_per_radian, truth.translation_per_radian),
            (n.distance_fraction, truth.distance_fraction),
            (n.heading_fraction, truth.heading_fraction),
        ] {
            assert!((got / want - 1.0).abs() < 0.15, "{got} vs {want}: {n:?}");
        }
    }

    #[test]
    fn the_non_negative_fit_puts_a_coefficient_at_zero_when_the_free_fit_is_negative() {
        // y = 2 x0 exactly, with x1 and x2 correlated with x0 so that the free fit of noisy
        // data could go negative: here exact, so the free fit is (2, 0, 0) up to rounding;
        // with b pushed so that the free solution has a negative entry, it is clamped.
        let n = Matrix3::new(2.0, 1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0);
        let b = Vector3::new(1.0, -1.0, 0.5);
        // Free solution: (1, -1, 0.5): negative. The best with x1 = 0: (0.5, 0, 0.5).
        let z = nonnegative_least_squares(&n, &b);
        assert!((z - Vector3::new(0.5, 0.0, 0.5)).norm() < 1e-12, "{z}");
        // A free solution that is already feasible is kept.
        let b = Vector3::new(3.0, 3.0, 2.0);
        let z = nonnegative_least_squares(&n, &b);
        assert!((z - Vector3::new(1.0, 1.0, 2.0)).norm() < 1e-12, "{z}");
    }

    #[test]
    fn without_observations_the_preset_holds_and_bad_input_is_ignored() {
        let mut cal = OdometryCalibrator::new(CalibrationConfig::default(), preset()).expect("ok");
        let u = Pose2::new(0.2, 0.0, 0.1);
        assert_eq!(cal.correct(&u), u);
        assert_eq!(cal.covariance(&u), preset().covariance(&u));
        cal.observe(&Pose2::new(f64::NAN, 0.0, 0.0), &u, &Matrix3::identity());
        assert_eq!(cal.state().steps, 0);
        let bad = CalibrationConfig { prior_steps: 0.0, ..CalibrationConfig::default() };
        assert!(OdometryCalibrator::new(bad, preset()).is_err());
    }
}
