//! The odometry front end: every scan matched against a keyframe (or a small local map of the
//! last keyframes), the result fused with the wheel odometry in information form, and the
//! wheels calibrated against the matches.
//!
//! **One step.** The wheel increment `u_w` since the previous scan is corrected for the
//! systematic error measured so far, and its covariance `Q` is the calibrated noise model's
//! ([`OdometryCalibrator`]). The scan is matched from the guess `T_kp ⊕ u_w` (`T_kp`: the
//! previous scan's pose in the keyframe's frame) without any prior, which gives the scan-only
//! increment `u_s = T_kp⁻¹ ⊕ T_kc` with information `I_s = J2ᵀ H J2` (`J2 = J2⊕{T_kp}`, a
//! rotation, so `⊕` in its second argument is linear and nothing is approximated). Then:
//!
//! - **guesses and gate**: the match is accepted when
//!   `(u_s − u)ᵀ (Σ_s + k Q)⁻¹ (u_s − u)` is below the χ²(3) quantile of
//!   [`FrontEndConfig::gate_confidence`] for `u` the wheels' increment or (wheels that jumped:
//!   a scan whose odometry is from another time, as intel has) the previous increment,
//!   `k` = [`FrontEndConfig::gate_inflation`] (the gate catches wrong matches, not errors of
//!   the wheels' noise model); or when it pairs [`FrontEndConfig::trusted_overlap`] of its
//!   points and is not degenerate. Otherwise the match is tried again from the previous
//!   increment, from no motion and from the best rotation of a search
//!   ([`rotation_search`](crate::rotation_search), [`FrontEndConfig::rotation_search`]); if
//!   none is accepted, the wheels' increment is used and the keyframe restarts. A match
//!   accepted against the previous increment but not the wheels is used alone (the wheels
//!   are an outlier: [`FrontEndStats::wheel_outliers`]);
//! - **fusion in information form**: `Λ = I_s + Q⁻¹`, `u = u_w + Λ⁻¹ I_s (u_s − u_w)`,
//!   covariance `Λ⁻¹`. Along a degenerate direction `I_s` is about zero and the wheels decide;
//!   elsewhere the laser, far more precise, does;
//! - the increment handed out is the fused one ([`IncrementSource::Fused`]), or the scan-only one
//!   ([`IncrementSource::ScanMatched`]) unless the match is degenerate (then fused) or failed
//!   (then the wheels).
//!
//! **Keyframes.** The current scan becomes the keyframe when the robot is
//! [`FrontEndConfig::keyframe_distance`] or [`FrontEndConfig::keyframe_rotation`] away from it,
//! when fewer than [`FrontEndConfig::keyframe_overlap`] of its points paired, or after a failed or
//! rejected match. The reference is the last [`FrontEndConfig::local_map_keyframes`] keyframes in
//! the newest one's frame.
//!
//! **Covariance of consecutive increments.** Scans matched against the same keyframe share its
//! noise, so their increments' errors are correlated (and telescope: the error of the sum over a
//! keyframe's span is that of the last match alone). Each increment's own covariance is honest
//! (the NEES tests check it); summing them as independent, as an estimator's prediction does,
//! overstates the uncertainty of the sum, on the safe side.

use std::collections::VecDeque;

use nalgebra::Matrix3;
use segslam_geometry::{GaussianSpace, LaserScan, OdometryNoise, Pose2, chi2_quantile};
use serde::{Deserialize, Serialize};

use crate::ScanMatchError;
use crate::calibrate::{CalibrationConfig, CalibrationState, OdometryCalibrator};
use crate::error::check;
use crate::icp::{
    IcpConfig, MatchFailure, MatchResult, invert_information, match_scan, rotation_search,
};
use crate::points::{PointsConfig, Reference, ScanPoints};

/// Where the increments handed to the estimator come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IncrementSource {
    /// The wheel odometry alone, with the configured noise (the paper's choice).
    #[default]
    Wheel,
    /// Scan matching alone; the wheels only where the match is degenerate or failed.
    ScanMatched,
    /// Scan matching and the (self-calibrated) wheels fused in information form.
    Fused,
}

impl IncrementSource {
    /// Every name, as in configurations and on the command line.
    pub const NAMES: [&'static str; 3] = ["wheel", "scan-matched", "fused"];

    /// The name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Wheel => "wheel",
            Self::ScanMatched => "scan-matched",
            Self::Fused => "fused",
        }
    }

    /// The source of a name.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "wheel" => Some(Self::Wheel),
            "scan-matched" => Some(Self::ScanMatched),
            "fused" => Some(Self::Fused),
            _ => None,
        }
    }
}

/// The front end's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrontEndConfig {
    /// Points and normals.
    #[serde(default)]
    pub points: PointsConfig,
    /// The matcher.
    #[serde(default)]
    pub icp: IcpConfig,
    /// Distance (m) from the keyframe at which the scan becomes the keyframe.
    pub keyframe_distance: f64,
    /// Rotation (rad) from the keyframe at which the scan becomes the keyframe.
    pub keyframe_rotation: f64,
    /// Overlap below which the scan becomes the keyframe.
    pub keyframe_overlap: f64,
    /// Keyframes in the reference (1: the last keyframe alone).
    pub local_map_keyframes: usize,
    /// Confidence of the χ² gate between the scan match and the wheels.
    pub gate_confidence: f64,
    /// Factor on the wheels' covariance in the gate: the gate is there to catch wrong
    /// matches, which are off by far more than the wheels' noise, not to judge the wheels'
    /// noise model, which may be too small before the calibration has learnt it (a gate on
    /// the model alone keeps out exactly the residuals the calibration needs).
    pub gate_inflation: f64,
    /// The wheels' self-calibration.
    #[serde(default)]
    pub calibration: CalibrationConfig,
    /// Half-width (rad) of the rotation search tried when every guess fails (0: none).
    pub rotation_search: f64,
    /// Overlap above which a non-degenerate match is taken although it disagrees with both
    /// the wheels and the previous motion (1: never).
    pub trusted_overlap: f64,
    /// Failed or rejected matches in a row through which the reference is kept (the scan's
    /// pose in it taken from the wheels, and the next scan matched against it); one more
    /// and the reference restarts at the scan. 0: it restarts at every failure.
    pub max_skipped_scans: usize,
    /// Time (s) from a scan's first beam to its last (0: the scan taken at once). The
    /// robot's motion meanwhile, at the previous increment's velocity, is taken out of the
    /// scan's points ([`ScanPoints::from_moving_scan`]); a laser that sweeps while the robot
    /// turns otherwise drifts the heading clockwise.
    pub sweep_time: f64,
    /// A match whose residual standard deviation is more than this many times the running
    /// mean of the accepted ones is a poor fit: the other guesses (and the rotation search)
    /// are tried too, and the accepted match with the smallest residual taken (0: the first
    /// accepted match is taken).
    pub retry_residual_ratio: f64,
}

impl Default for FrontEndConfig {
    fn default() -> Self {
        Self {
            points: PointsConfig::default(),
            icp: IcpConfig::default(),
            keyframe_distance: 0.3,
            keyframe_rotation: 0.25,
            keyframe_overlap: 0.7,
            local_map_keyframes: 3,
            gate_confidence: 0.999_99,
            gate_inflation: 25.0,
            calibration: CalibrationConfig::default(),
            rotation_search: 0.5,
            trusted_overlap: 0.9,
            max_skipped_scans: 0,
            sweep_time: 0.0,
            retry_residual_ratio: 2.0,
        }
    }
}

impl FrontEndConfig {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ScanMatchError::Config`] naming the first bad one.
    pub fn validate(&self) -> Result<(), ScanMatchError> {
        self.points.validate()?;
        self.icp.validate()?;
        self.calibration.validate()?;
        check("keyframe_distance", self.keyframe_distance, 0.0, 100.0, "[0, 100] m")?;
        check("keyframe_rotation", self.keyframe_rotation, 0.0, 10.0, "[0, 10] rad")?;
        check("keyframe_overlap", self.keyframe_overlap, 0.0, 1.0, "[0, 1]")?;
        check("local_map_keyframes", self.local_map_keyframes as f64, 1.0, 100.0, "[1, 100]")?;
        check("gate_confidence", self.gate_confidence, 0.5, 1.0 - 1e-12, "[0.5, 1)")?;
        check("rotation_search", self.rotation_search, 0.0, 3.2, "[0, 3.2] rad")?;
        check("trusted_overlap", self.trusted_overlap, 0.0, 1.0, "[0, 1]")?;
        check("gate_inflation", self.gate_inflation, 1.0, 1e6, "[1, 1e6]")?;
        check("max_skipped_scans", self.max_skipped_scans as f64, 0.0, 1000.0, "[0, 1000]")?;
        check("sweep_time", self.sweep_time, 0.0, 1.0, "[0, 1]")?;
        check("retry_residual_ratio", self.retry_residual_ratio, 0.0, 1e6, "[0, 1e6]")?;
        Ok(())
    }
}

/// What happened to one scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepStatus {
    /// The first scan: it became the keyframe.
    First,
    /// Matched; the increment is the scan-only one.
    Matched,
    /// Matched; the increment is the fusion with the wheels.
    Fused,
    /// Matched, degenerate; the increment is the fusion (the wheels along the weak direction).
    Degenerate,
    /// The match failed; the increment is the wheels'.
    Failed,
    /// The match disagreed with the wheels beyond the gate; the increment is the wheels'.
    Rejected,
}

/// The increment of one scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrontEndStep {
    /// The increment since the previous scan (robot frame at the previous scan) and its
    /// covariance; `None` for the first scan, or without wheels and without a match.
    pub increment: Option<(Pose2, Matrix3<f64>)>,
    /// What happened.
    pub status: StepStatus,
    /// Why the match failed, if it did.
    pub failure: Option<MatchFailure>,
    /// The scan-only increment and its covariance, when matched.
    pub scan_only: Option<(Pose2, Matrix3<f64>)>,
    /// Inlier pairs of the match.
    pub inliers: usize,
    /// Iterations of the match.
    pub iterations: usize,
    /// The match's conditioning ([`MatchResult::conditioning`](crate::MatchResult)).
    pub conditioning: f64,
    /// Whether the scan became the keyframe.
    pub keyframe: bool,
}

/// Counts over a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FrontEndStats {
    /// Scans taken.
    pub scans: usize,
    /// Matched (scan-only or fused, not degenerate).
    pub matched: usize,
    /// Matched but degenerate.
    pub degenerate: usize,
    /// Failed matches.
    pub failed: usize,
    /// Matches rejected by the gate.
    pub rejected: usize,
    /// Matches that disagreed with the wheels but continued the previous motion: the wheels
    /// jumped (their increment was not used).
    pub wheel_outliers: usize,
    /// Keyframes made.
    pub keyframes: usize,
    /// Scans whose wheels reported no motion at all while the match saw the robot move
    /// (odometry that stalled; its next increment, which catches up, was corrected by the
    /// motion matched meanwhile).
    #[serde(default)]
    pub stalled_wheels: usize,
    /// Mean iterations of the matches.
    pub mean_iterations: f64,
    /// The calibration at the end.
    pub calibration: Option<CalibrationState>,
}

#[derive(Debug, Clone)]
struct Keyframe {
    /// `frontend_from_keyframe`.
    pose: Pose2,
    points: ScanPoints,
}

/// The front end (see the module docs).
#[derive(Debug)]
pub struct ScanOdometry {
    source: IncrementSource,
    config: FrontEndConfig,
    calibrator: OdometryCalibrator,
    keyframes: VecDeque<Keyframe>,
    reference: Option<Reference>,
    /// The newest keyframe alone (with a local map of several): the match is refined on it,
    /// and its covariance is that refinement's.
    newest: Option<Reference>,
    /// The previous scan's pose in the newest keyframe's frame.
    keyframe_from_previous: Pose2,
    /// The last increment handed out (the guess without wheels).
    last_increment: Pose2,
    gate: f64,
    stats: FrontEndStats,
    iterations: usize,
    /// Failed or rejected matches since the last accepted one.
    failures_in_a_row: usize,
    /// The additive covariance of the previous scan's pose in the keyframe when it was
    /// placed there by the wheels through skipped scans (`None` after a match).
    skipped_cov: Option<Matrix3<f64>>,
    /// The motion matched since the wheels stalled (reported exactly no motion while the
    /// match saw the robot move; `None` while they report motion): the wheels' next
    /// non-zero increment covers it too.
    stalled: Option<Pose2>,
    /// The running mean of the accepted matches' residual standard deviation (m).
    typical_std: f64,
    /// The previous scan's timestamp and the time the last increment took (the velocity
    /// of the sweep's motion).
    last_time: Option<f64>,
    last_dt: Option<f64>,
}

/// The time (s) of a SICK LMS 2xx scan from its first beam to its last: its mirror turns at
/// 75 Hz, and a 180° scan is half a turn. The laser of every benchmark log
/// ([`FrontEndConfig::sweep_time`]).
pub const SICK_LMS_SWEEP_TIME: f64 = 1.0 / 150.0;

/// The running mean of the residual standard deviation before any match (m): about the
/// laser's range noise.
const INITIAL_TYPICAL_STD: f64 = 0.02;

/// The weight of each accepted match in that running mean.
const TYPICAL_STD_WEIGHT: f64 = 0.05;

/// Whether a wheel increment reports no motion at all (odometry that did not update: a
/// robot that stands still reports this too, and its match then agrees with it).
fn is_no_motion(u: &Pose2) -> bool {
    u.x.abs() < 1e-9 && u.y.abs() < 1e-9 && u.theta.abs() < 1e-9
}

/// A match the gate accepted, as an increment from the previous scan.
struct Accepted {
    m: MatchResult,
    u_s: Pose2,
    info_s: Matrix3<f64>,
    cov_s: Matrix3<f64>,
    with_wheels: bool,
    /// Whether scans were skipped since the last match: the increment then also takes back
    /// the wheels' error on them, and is used alone (fused with this step's wheels it would
    /// mostly keep that error).
    after_skip: bool,
}

impl ScanOdometry {
    /// A front end producing `source` increments; `preset` is the wheels' noise before any
    /// calibration.
    ///
    /// # Errors
    /// [`ScanMatchError::Config`] for a bad configuration.
    pub fn new(
        source: IncrementSource,
        config: FrontEndConfig,
        preset: OdometryNoise,
    ) -> Result<Self, ScanMatchError> {
        config.validate()?;
        let gate =
            chi2_quantile(3.0, config.gate_confidence).map_err(|_| ScanMatchError::Config {
                what: "gate_confidence",
                value: config.gate_confidence,
                range: "[0.5, 1)",
            })?;
        Ok(Self {
            source,
            config,
            calibrator: OdometryCalibrator::new(config.calibration, preset)?,
            keyframes: VecDeque::new(),
            reference: None,
            newest: None,
            keyframe_from_previous: Pose2::IDENTITY,
            last_increment: Pose2::IDENTITY,
            gate,
            stats: FrontEndStats::default(),
            iterations: 0,
            failures_in_a_row: 0,
            skipped_cov: None,
            stalled: None,
            typical_std: INITIAL_TYPICAL_STD,
            last_time: None,
            last_dt: None,
        })
    }

    /// Counts so far, with the calibration.
    #[must_use]
    pub fn stats(&self) -> FrontEndStats {
        let mut s = self.stats;
        let matches = s.matched + s.degenerate + s.rejected;
        s.mean_iterations = if matches > 0 { self.iterations as f64 / matches as f64 } else { 0.0 };
        s.calibration = Some(self.calibrator.state());
        s
    }

    /// The covariance of a match from the newest keyframe alone: the older keyframes of a
    /// local map sit where the chain of matches put them, an error the covariance of a match
    /// against them leaves out. They make the match more precise and robust (its pose is
    /// kept); the match on the newest keyframe alone, less precise, gives the covariance, on
    /// the safe side.
    fn covariance_from_newest(&self, m: MatchResult, points: &ScanPoints) -> MatchResult {
        let Some(newest) = &self.newest else {
            return m;
        };
        match match_scan(newest, points, &m.pose, &self.config.icp) {
            Ok(alone) => MatchResult {
                information: alone.information,
                cov: alone.cov,
                weakest_std: alone.weakest_std,
                conditioning: alone.conditioning,
                degenerate: alone.degenerate,
                ..m
            },
            Err(_) => m,
        }
    }

    /// The gate on a match `u_s` (covariance `cov_s`) as an increment from the previous scan:
    /// `Some(with_wheels)` when it is compatible with the wheels, or (wheels that jumped) with
    /// the previous increment, or good enough to be trusted on its own; `None` to reject it.
    fn gate_accepts(
        &self,
        m: &MatchResult,
        u_s: &Pose2,
        cov_s: &Matrix3<f64>,
        wheel: Option<&(Pose2, Matrix3<f64>)>,
    ) -> Option<bool> {
        let compatible = |u: &Pose2, q: &Matrix3<f64>| {
            let e = u_s.residual(u);
            (cov_s + q * self.config.gate_inflation)
                .try_inverse()
                .is_some_and(|s| (e.transpose() * s * e)[(0, 0)] <= self.gate)
        };
        let with_wheels = wheel.is_none_or(|(u, q)| compatible(u, q));
        let last = self.last_increment;
        let smooth = compatible(&last, &self.calibrator.covariance(&last));
        // A match this good is not a wrong one: the wheels and the previous motion are both
        // off (a wheel jump as a turn begins).
        let trusted = m.overlap > self.config.trusted_overlap && m.degenerate.is_none();
        (with_wheels || smooth || trusted).then_some(with_wheels)
    }

    /// The increment of an accepted match: fused with the wheels in information form when
    /// they agree (the calibration observing the pair), the match alone otherwise.
    fn fuse(
        &mut self,
        accepted: &Accepted,
        wheel: Option<(Pose2, Matrix3<f64>)>,
        raw_wheel: Option<Pose2>,
    ) -> ((Pose2, Matrix3<f64>), StepStatus) {
        let Accepted { m, u_s, info_s, cov_s, with_wheels, after_skip } = accepted;
        let (u_s, info_s, cov_s) = (*u_s, *info_s, *cov_s);
        let with_wheels = *with_wheels && !*after_skip;
        let degenerate = m.degenerate.is_some();
        let (increment, status) = match wheel {
            Some((u_w, q)) if with_wheels => {
                if !degenerate && let Some(raw) = raw_wheel {
                    self.calibrator.observe(&raw, &u_s, &cov_s);
                }
                let e = u_s.residual(&u_w);
                let lambda = info_s + invert_information(&q);
                let cov_f = invert_information(&lambda);
                let du = cov_f * info_s * e;
                let u_f = Pose2::from_vector(&(u_w.to_vector() + du));
                match (self.source, degenerate) {
                    (_, true) => ((u_f, cov_f), StepStatus::Degenerate),
                    (IncrementSource::ScanMatched, false) => ((u_s, cov_s), StepStatus::Matched),
                    _ => ((u_f, cov_f), StepStatus::Fused),
                }
            }
            // No wheels, wheels that disagree with a match that continues the motion, or a
            // match after skipped scans: the match alone.
            _ => {
                if wheel.is_some() && !*after_skip {
                    self.stats.wheel_outliers += 1;
                }
                (
                    (u_s, cov_s),
                    if degenerate { StepStatus::Degenerate } else { StepStatus::Matched },
                )
            }
        };
        if degenerate {
            self.stats.degenerate += 1;
        } else {
            self.stats.matched += 1;
        }
        (increment, status)
    }

    fn new_keyframe(&mut self, points: ScanPoints, pose_in_keyframe: Pose2) {
        let pose =
            self.keyframes.back().map_or(Pose2::IDENTITY, |k| k.pose.compose(&pose_in_keyframe));
        self.keyframes.push_back(Keyframe { pose, points });
        while self.keyframes.len() > self.config.local_map_keyframes {
            self.keyframes.pop_front();
        }
        let newest = pose.inverse();
        self.reference = Some(Reference::new(
            self.keyframes.iter().map(|k| (&k.points, newest.compose(&k.pose))),
        ));
        self.newest = (self.keyframes.len() > 1)
            .then(|| Reference::new(self.keyframes.back().map(|k| (&k.points, Pose2::IDENTITY))));
        self.keyframe_from_previous = Pose2::IDENTITY;
        self.skipped_cov = None;
        self.stats.keyframes += 1;
    }

    /// The sensor's motion over `scan`'s sweep: the last increment's velocity over
    /// `sweep_time`, in the sensor's frame; none without a sweep time or a plausible interval
    /// (scan times that go back or jump).
    fn sweep(&mut self, scan: &LaserScan) -> Pose2 {
        let dt = self.last_dt;
        self.last_dt = self.last_time.map(|t| scan.timestamp - t);
        self.last_time = Some(scan.timestamp);
        match dt {
            Some(dt) if self.config.sweep_time > 0.0 && (0.01..=2.0).contains(&dt) => {
                let f = self.config.sweep_time / dt;
                let u = self.last_increment;
                let robot = Pose2::new(f * u.x, f * u.y, f * u.theta);
                let s = scan.robot_from_sensor;
                s.inverse().compose(&robot).compose(&s)
            }
            _ => Pose2::IDENTITY,
        }
    }

    /// Whether the last increment moved the robot (1 cm or 0.01 rad): wheels that report no
    /// motion then may have stalled; after no motion they report a robot standing still
    /// (and a match that sees motion then sees people walk by).
    fn was_moving(&self) -> bool {
        let u = self.last_increment;
        u.x.hypot(u.y) >= 0.01 || u.theta.abs() >= 0.01
    }

    fn restart(&mut self, points: ScanPoints) {
        self.keyframes.clear();
        self.new_keyframe(points, Pose2::IDENTITY);
    }

    /// Takes one scan with the wheel increment since the previous scan (and its covariance
    /// under the preset noise, which the calibration replaces when it is on).
    ///
    /// # Errors
    /// [`ScanMatchError::Input`] for a non-finite wheel increment or covariance.
    pub fn step(
        &mut self,
        scan: &LaserScan,
        wheel: Option<(Pose2, Matrix3<f64>)>,
    ) -> Result<FrontEndStep, ScanMatchError> {
        if let Some((u, q)) = &wheel
            && !(u.is_finite() && q.iter().all(|v| v.is_finite()))
        {
            return Err(ScanMatchError::Input {
                what: "wheel increment",
                why: format!("not finite: {u}, covariance {q}"),
            });
        }
        self.stats.scans += 1;
        let sweep = self.sweep(scan);
        let points = ScanPoints::from_moving_scan(scan, &self.config.points, &sweep);
        // Wheels that stalled report no motion for some scans, then the whole motion since in
        // one increment (mit-csail: four scans of 0.2 m each, then 0.85 m and 50° at once);
        // the motion matched meanwhile is already handed out, so it is taken off.
        let wheel_stalls =
            wheel.as_ref().is_some_and(|(u, _)| is_no_motion(u)) && self.was_moving();
        let wheel = match (wheel, self.stalled) {
            (Some((u, q)), Some(seen)) if !wheel_stalls => {
                self.stalled = None;
                Some((seen.between(&u), q))
            }
            (w, _) => w,
        };
        let raw_wheel = wheel.map(|(u, _)| u);
        let wheel = wheel.map(|(u, q)| {
            let corrected = self.calibrator.correct(&u);
            let cov = if self.config.calibration.noise {
                self.calibrator.covariance(&corrected)
            } else {
                q
            };
            (corrected, cov)
        });
        let mut out = FrontEndStep {
            increment: None,
            status: StepStatus::First,
            failure: None,
            scan_only: None,
            inliers: 0,
            iterations: 0,
            conditioning: 0.0,
            keyframe: false,
        };
        let Some(reference) = &self.reference else {
            self.restart(points);
            out.keyframe = true;
            out.increment = wheel;
            return Ok(out);
        };
        let t_kp = self.keyframe_from_previous;
        // Guesses: the wheels, then (the wheels may have jumped: a scan whose odometry is
        // from another time) the previous increment and no motion; wheels that report no
        // motion at all may have stalled, and the previous increment goes first.
        let mut guesses: Vec<Pose2> = Vec::with_capacity(3);
        let wheel_guess = wheel.map(|(u, _)| u).filter(|_| !wheel_stalls);
        for g in
            [wheel_guess, Some(self.last_increment), Some(Pose2::IDENTITY)].into_iter().flatten()
        {
            if guesses.iter().all(|h| h.between(&g).to_vector().norm() > 1e-6) {
                guesses.push(g);
            }
        }
        let mut failure = None;
        let mut scan_only = None;
        let mut accepted: Option<Accepted> = None;
        let mut searched = self.config.rotation_search <= 0.0;
        let mut k = 0;
        while k < guesses.len() {
            let guess_u = guesses[k];
            k += 1;
            let matched = match_scan(reference, &points, &t_kp.compose(&guess_u), &self.config.icp);
            let m = match matched {
                Ok(m) => Some(m),
                Err(f) => {
                    failure.get_or_insert(f);
                    None
                }
            };
            if let Some(m) = m {
                // The covariance from the newest keyframe alone: the older keyframes of a local
                // map sit where the chain of matches put them, an error the covariance of a match
                // against them leaves out. They make the match more precise and robust (its pose
                // is kept); the match on the newest keyframe alone, less precise, gives the
                // covariance, on the safe side.
                let m = self.covariance_from_newest(m, &points);
                self.iterations += m.iterations;
                // The match as an increment from the previous scan: u = T_kp⁻¹ ⊕ T_kc, linear
                // in u.
                let j2 = t_kp.j_compose_wrt_second();
                let u_s = t_kp.between(&m.pose);
                let mut info_s = j2.transpose() * m.information * j2;
                let mut cov_s = invert_information(&info_s);
                // After skipped scans the previous pose in the keyframe is the wheels', and
                // the match, absolute in the keyframe, takes their error back: the
                // increment carries that error's covariance too.
                if let Some(skipped) = self.skipped_cov {
                    let (ja, _) = t_kp.j_between(&m.pose);
                    cov_s += ja * skipped * ja.transpose();
                    info_s = invert_information(&cov_s);
                }
                scan_only.get_or_insert((u_s, cov_s));
                let mut verdict = self.gate_accepts(&m, &u_s, &cov_s, wheel.as_ref());
                if wheel_stalls && verdict != Some(true) {
                    // Wheels that report no motion while the match sees some did not update:
                    // the match alone decides.
                    verdict = Some(false);
                }
                if let Some(with_wheels) = verdict {
                    // A fit much worse than the matches so far is often a wrong minimum (a
                    // guess from wheels that caught up after stalling, a fast turn): the
                    // other guesses are tried too, and the best fit taken.
                    let ratio = self.config.retry_residual_ratio;
                    let poor = ratio > 0.0 && m.residual_std > ratio * self.typical_std;
                    if accepted
                        .as_ref()
                        .is_none_or(|a: &Accepted| m.residual_std < a.m.residual_std)
                    {
                        let after_skip = self.skipped_cov.is_some();
                        accepted =
                            Some(Accepted { m, u_s, info_s, cov_s, with_wheels, after_skip });
                    }
                    if !poor || searched {
                        break;
                    }
                }
            }
            if k == guesses.len() && !searched {
                // Every guess failed: search the rotation around the first (fast turns on
                // poor wheels leave the guesses outside ICP's basin).
                searched = true;
                let first = t_kp.compose(&guesses[0]);
                let found =
                    rotation_search(reference, &points, &first, self.config.rotation_search);
                guesses.push(t_kp.between(&found));
            }
        }
        out.scan_only = accepted.as_ref().map(|a| (a.u_s, a.cov_s)).or(scan_only);
        if let Some(a) = &accepted {
            out.inliers = a.m.inliers;
            out.iterations = a.m.iterations;
            out.conditioning = a.m.conditioning;
        }
        let Some(accepted) = accepted else {
            if out.scan_only.is_some() {
                self.stats.rejected += 1;
                out.status = StepStatus::Rejected;
            } else {
                self.stats.failed += 1;
                out.status = StepStatus::Failed;
                out.failure = failure;
            }
            out.increment = wheel;
            self.failures_in_a_row += 1;
            match wheel {
                // The reference is kept: the next scan is matched against it from this scan's
                // pose by the wheels, which that match corrects.
                Some((u, q)) if self.failures_in_a_row <= self.config.max_skipped_scans => {
                    let before = self.skipped_cov.unwrap_or_else(Matrix3::zeros);
                    let (j1, j2) = (t_kp.j_compose_wrt_first(&u), t_kp.j_compose_wrt_second());
                    self.skipped_cov = Some(j1 * before * j1.transpose() + j2 * q * j2.transpose());
                    self.keyframe_from_previous = t_kp.compose(&u);
                }
                _ => {
                    self.restart(points);
                    out.keyframe = true;
                }
            }
            if let Some((u, _)) = wheel {
                self.last_increment = u;
            }
            return Ok(out);
        };
        self.failures_in_a_row = 0;
        self.skipped_cov = None;
        self.typical_std += TYPICAL_STD_WEIGHT * (accepted.m.residual_std - self.typical_std);
        let stalled_motion = wheel_stalls && !accepted.with_wheels;
        let fused_wheel = if stalled_motion { None } else { wheel };
        let (increment, status) = self.fuse(&accepted, fused_wheel, raw_wheel);
        if stalled_motion {
            self.stats.stalled_wheels += 1;
            self.stalled = Some(self.stalled.unwrap_or(Pose2::IDENTITY).compose(&increment.0));
        }
        out.status = status;
        out.increment = Some(increment);
        self.last_increment = increment.0;
        let t_kc = t_kp.compose(&increment.0);
        if t_kc.x.hypot(t_kc.y) >= self.config.keyframe_distance
            || t_kc.theta.abs() >= self.config.keyframe_rotation
            || accepted.m.overlap < self.config.keyframe_overlap
        {
            self.new_keyframe(points, t_kc);
            out.keyframe = true;
        } else {
            self.keyframe_from_previous = t_kc;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
