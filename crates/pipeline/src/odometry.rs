//! Odometry integrated between scans into one increment with its covariance.
//!
//! The [`OdometryIntegrator`] takes the odometry messages and the scans of a source in time
//! order and hands out one [`ScanStep`] per scan: the scan, the odometry pose at the scan's
//! timestamp, and the increment since the previous scan with its covariance, which is what
//! [`Estimator::predict`](segslam_estimators::Estimator::predict) takes.
//!
//! **Composition.** Every message `i` gives an increment `u_i` between the odometry poses of
//! consecutive messages (or carries it: [`OdometryReading::Increment`]), whose components
//! have covariance `Q_i = OdometryNoise::covariance(u_i)`. The increments between two scans are
//! composed, `u = u_1 ⊕ u_2 ⊕ …`, with the first-order propagation
//! `Σ ← J1⊕ Σ J1⊕ᵀ + J2⊕ Q_i J2⊕ᵀ` (additive covariance of the components of `u`, the
//! convention of `Estimator::predict`). Drawn per message, as the simulator draws its noise,
//! this is exactly the simulated error to first order.
//!
//! **Interpolation.** When the odometry messages and the scans are not simultaneous (the
//! Freiburg logs: odometry at 10 Hz, scans at 5 Hz), the odometry pose at a scan's timestamp
//! `t_s` lies between the messages at `t_0 ≤ t_s < t_1`: with `α = (t_s − t_0) / (t_1 − t_0)`
//! the message's increment `u` is split into `α u` (components scaled, in the frame of the
//! message at `t_0`) and the rest `(α u)⁻¹ ⊕ u`, and its covariance into `α Q` and `(1 − α) Q`
//! (so that splitting keeps the message's total variance). A scan waits for the first
//! odometry message at or after its timestamp; scans after the last message keep the last
//! odometry pose.
//!
//! Logs whose only odometry is the pose embedded in each laser line are handed to the
//! integrator as one pose message at each scan's timestamp, just before the scan
//! ([`Source::carmen`](crate::Source::carmen) does it), so every scan gets its increment
//! with no interpolation.

use std::collections::VecDeque;

use nalgebra::Matrix3;
use segslam_geometry::{Odometry, OdometryNoise, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use crate::PipelineError;
use crate::source::SourceScan;

/// An odometry increment between two scans with the covariance of its components.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Increment {
    /// `û`: the motion in the robot frame at the previous scan.
    pub mean: Pose2,
    /// Covariance `Q` of the components of `u` (`u = û + e`, `e ~ N(0, Q)`).
    pub cov: Matrix3<f64>,
    /// Odometry messages integrated (a message split by a scan counts for both sides).
    pub messages: usize,
    /// Path length of the odometry (m): the sum of the message increments' translations.
    pub distance: f64,
    /// Total rotation (rad): the sum of the message increments' absolute rotations.
    pub rotation: f64,
}

impl Increment {
    /// No motion, no uncertainty.
    #[must_use]
    pub fn zero() -> Self {
        Self {
            mean: Pose2::IDENTITY,
            cov: Matrix3::zeros(),
            messages: 0,
            distance: 0.0,
            rotation: 0.0,
        }
    }

    /// `self ⊕ u`, with `u`'s components of covariance `q`, independent of `self`.
    pub fn compose(&mut self, u: &Pose2, q: &Matrix3<f64>) {
        let j1 = self.mean.j_compose_wrt_first(u);
        let j2 = self.mean.j_compose_wrt_second();
        let cov = j1 * self.cov * j1.transpose() + j2 * q * j2.transpose();
        self.cov = 0.5 * (cov + cov.transpose());
        self.mean = self.mean.compose(u);
        self.messages += 1;
        self.distance += u.x.hypot(u.y);
        self.rotation += u.theta.abs();
    }
}

/// One scan ready for the SLAM loop.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanStep {
    /// The scan with what its source knows about it.
    pub scan: SourceScan,
    /// The odometry pose (`odom_from_robot`) at the scan's timestamp; `None` when the source
    /// has no odometry.
    pub odometry_pose: Option<Pose2>,
    /// The odometry increment since the previous scan; `None` for the first scan, or when no
    /// odometry message came between the two scans.
    pub increment: Option<Increment>,
}

/// What the integrator saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct OdometryStats {
    /// Odometry messages taken.
    pub messages: usize,
    /// Scans whose odometry pose was interpolated between two messages.
    pub interpolated: usize,
    /// Scans whose odometry pose is that of a message at (or, out of order, after) the
    /// scan's timestamp.
    pub at_message: usize,
    /// Scans after the last odometry message (or before the first), which keep the nearest
    /// message's pose.
    pub held: usize,
    /// Odometry messages whose timestamp went backwards (taken as simultaneous with the
    /// previous one).
    pub backwards: usize,
}

/// Integrates odometry between scans (see the module docs).
#[derive(Debug, Clone)]
pub struct OdometryIntegrator {
    noise: OdometryNoise,
    expect_odometry: bool,
    /// The last odometry message: its time and pose (odometry frame).
    last: Option<(f64, Pose2)>,
    /// The increment since the last scan handed out.
    acc: Increment,
    /// Scans waiting for an odometry message at or after their timestamp.
    pending: VecDeque<SourceScan>,
    emitted: usize,
    stats: OdometryStats,
    source_name: String,
}

impl OdometryIntegrator {
    /// An integrator with the noise model `noise`. With `expect_odometry` false (a source
    /// without odometry), scans go through at once with no odometry pose and no increment.
    ///
    /// # Errors
    /// [`PipelineError::Config`] for an invalid noise model.
    pub fn new(
        noise: OdometryNoise,
        expect_odometry: bool,
        source_name: impl Into<String>,
    ) -> Result<Self, PipelineError> {
        noise.validate().map_err(|e| PipelineError::Config {
            what: "odometry noise",
            value: e.to_string(),
            why: "every parameter must be finite and non-negative",
        })?;
        Ok(Self {
            noise,
            expect_odometry,
            last: None,
            acc: Increment::zero(),
            pending: VecDeque::new(),
            emitted: 0,
            stats: OdometryStats::default(),
            source_name: source_name.into(),
        })
    }

    /// What the integrator saw so far.
    #[must_use]
    pub fn stats(&self) -> OdometryStats {
        self.stats
    }

    /// Scans waiting for odometry.
    #[must_use]
    pub fn num_pending(&self) -> usize {
        self.pending.len()
    }

    fn bad(&self, why: String) -> PipelineError {
        PipelineError::Source { source_name: self.source_name.clone(), why }
    }

    fn emit(&mut self, scan: SourceScan, pose: Option<Pose2>, out: &mut VecDeque<ScanStep>) {
        let acc = std::mem::replace(&mut self.acc, Increment::zero());
        let increment = (self.emitted > 0 && acc.messages > 0).then_some(acc);
        self.emitted += 1;
        out.push_back(ScanStep { scan, odometry_pose: pose, increment });
    }

    /// Takes an odometry message; scans it completes go to `out`.
    ///
    /// # Errors
    /// [`PipelineError::Source`] for a non-finite timestamp or reading.
    pub fn push_odometry(
        &mut self,
        odometry: &Odometry,
        out: &mut VecDeque<ScanStep>,
    ) -> Result<(), PipelineError> {
        let (reading, kind) = match odometry.reading {
            OdometryReading::Pose(p) => (p, "pose"),
            OdometryReading::Increment(u) => (u, "increment"),
        };
        if !(odometry.timestamp.is_finite() && reading.is_finite()) {
            return Err(self.bad(format!(
                "odometry message #{} at t = {} has a non-finite timestamp or {kind} ({reading})",
                self.stats.messages, odometry.timestamp
            )));
        }
        self.stats.messages += 1;
        let mut t = odometry.timestamp;
        let Some((t0, p0)) = self.last else {
            let p = match odometry.reading {
                OdometryReading::Pose(p) => p,
                OdometryReading::Increment(u) => Pose2::IDENTITY.compose(&u),
            };
            // Scans before the first message keep its pose.
            while let Some(scan) = self.pending.pop_front() {
                self.stats.held += 1;
                self.emit(scan, Some(p), out);
            }
            self.last = Some((t, p));
            return Ok(());
        };
        if t < t0 {
            self.stats.backwards += 1;
            t = t0;
        }
        let u = match odometry.reading {
            OdometryReading::Pose(p) => p0.between(&p),
            OdometryReading::Increment(u) => u,
        };
        let q = self.noise.covariance(&u);
        let scale = |a: f64| Pose2::new(a * u.x, a * u.y, a * u.theta);
        // The pieces of `u` cut by the scans that fall inside (t0, t].
        let mut done = 0.0;
        while self.pending.front().is_some_and(|s| s.scan.timestamp <= t) {
            let Some(scan) = self.pending.pop_front() else { break };
            let alpha =
                if t > t0 { ((scan.scan.timestamp - t0) / (t - t0)).clamp(done, 1.0) } else { 1.0 };
            let piece = scale(done).between(&scale(alpha));
            self.acc.compose(&piece, &((alpha - done) * q));
            done = alpha;
            self.stats.interpolated += 1;
            let pose = p0.compose(&scale(alpha));
            self.emit(scan, Some(pose), out);
        }
        let rest = scale(done).between(&u);
        self.acc.compose(&rest, &((1.0 - done) * q));
        self.last = Some((t, p0.compose(&u)));
        Ok(())
    }

    /// Takes a scan; it goes to `out` at once if the odometry at its timestamp is known,
    /// otherwise when the next odometry message arrives (or at [`finish`](Self::finish)).
    pub fn push_scan(&mut self, scan: SourceScan, out: &mut VecDeque<ScanStep>) {
        if !self.expect_odometry {
            self.emit(scan, None, out);
            return;
        }
        match self.last {
            Some((t0, p0)) if t0 >= scan.scan.timestamp && self.pending.is_empty() => {
                self.stats.at_message += 1;
                self.emit(scan, Some(p0), out);
            }
            _ => self.pending.push_back(scan),
        }
    }

    /// The end of the source: waiting scans keep the last odometry pose.
    pub fn finish(&mut self, out: &mut VecDeque<ScanStep>) {
        let pose = self.last.map(|(_, p)| p);
        while let Some(scan) = self.pending.pop_front() {
            self.stats.held += 1;
            self.emit(scan, pose, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_geometry::LaserScan;

    fn scan(t: f64) -> SourceScan {
        SourceScan::laser(
            LaserScan::uniform(t, 0.0, 0.1, vec![1.0; 3], 0.1, 10.0, Pose2::IDENTITY)
                .expect("valid"),
        )
    }

    fn odom(t: f64, x: f64, y: f64, th: f64) -> Odometry {
        Odometry { timestamp: t, reading: OdometryReading::Pose(Pose2::new(x, y, th)) }
    }

    fn noise() -> OdometryNoise {
        segslam_sim::OdometryConfig::calibrated().noise
    }

    #[test]
    fn simultaneous_messages_compose_with_first_order_covariance() {
        let n = noise();
        let mut it = OdometryIntegrator::new(n, true, "test").expect("valid");
        let mut out = VecDeque::new();
        let poses = [(0.0, 0.0, 0.0), (0.1, 0.0, 0.05), (0.2, 0.01, 0.1), (0.3, 0.03, 0.2)];
        it.push_odometry(&odom(0.0, 0.0, 0.0, 0.0), &mut out).expect("ok");
        it.push_scan(scan(0.0), &mut out);
        for (k, &(x, y, th)) in poses.iter().enumerate().skip(1) {
            it.push_odometry(&odom(k as f64 * 0.05, x, y, th), &mut out).expect("ok");
        }
        it.push_scan(scan(0.15), &mut out);
        assert_eq!(out.len(), 2);
        assert!(out[0].increment.is_none(), "the first scan has no increment");
        let step = &out[1];
        let inc = step.increment.expect("an increment");
        assert_eq!(inc.messages, 3);
        // Mean: the odometry pose at the scan, from the pose at the previous scan.
        let last = Pose2::new(0.3, 0.03, 0.2);
        assert!(inc.mean.between(&last).to_vector().norm() < 1e-12);
        assert_eq!(step.odometry_pose, Some(last));
        // Covariance: the same first-order chain written out.
        let mut cov = Matrix3::zeros();
        let mut mean = Pose2::IDENTITY;
        for w in poses.windows(2) {
            let a = Pose2::new(w[0].0, w[0].1, w[0].2);
            let b = Pose2::new(w[1].0, w[1].1, w[1].2);
            let u = a.between(&b);
            let (j1, j2) = (mean.j_compose_wrt_first(&u), mean.j_compose_wrt_second());
            cov = j1 * cov * j1.transpose() + j2 * n.covariance(&u) * j2.transpose();
            mean = mean.compose(&u);
        }
        assert!((inc.cov - cov).amax() < 1e-15, "{} vs {}", inc.cov, cov);
        assert!((inc.distance - 0.3).abs() < 1e-2 && (inc.rotation - 0.2).abs() < 1e-12);
    }

    #[test]
    fn scans_between_messages_are_interpolated_and_keep_the_total_variance() {
        let n = noise();
        let mut it = OdometryIntegrator::new(n, true, "test").expect("valid");
        let mut out = VecDeque::new();
        it.push_odometry(&odom(0.0, 0.0, 0.0, 0.0), &mut out).expect("ok");
        it.push_scan(scan(0.0), &mut out);
        it.push_scan(scan(0.025), &mut out);
        it.push_scan(scan(0.075), &mut out);
        assert_eq!(out.len(), 1, "scans wait for the next message");
        it.push_odometry(&odom(0.1, 1.0, 0.0, 0.0), &mut out).expect("ok");
        assert_eq!(out.len(), 3);
        let p1 = out[1].odometry_pose.expect("pose");
        let p2 = out[2].odometry_pose.expect("pose");
        assert!((p1.x - 0.25).abs() < 1e-12 && (p2.x - 0.75).abs() < 1e-12, "{p1} {p2}");
        let i1 = out[1].increment.expect("inc");
        let i2 = out[2].increment.expect("inc");
        assert!((i1.mean.x - 0.25).abs() < 1e-12 && (i2.mean.x - 0.5).abs() < 1e-12);
        let q = n.covariance(&Pose2::new(1.0, 0.0, 0.0));
        assert!((i1.cov - 0.25 * q).amax() < 1e-15 && (i2.cov - 0.5 * q).amax() < 1e-15);
        // The rest of the message goes to the next scan.
        it.push_scan(scan(0.1), &mut out);
        let i3 = out[3].increment.expect("inc");
        assert!((i3.mean.x - 0.25).abs() < 1e-12 && (i3.cov - 0.25 * q).amax() < 1e-15);
        assert_eq!(it.stats().interpolated, 2);
        assert_eq!(it.stats().at_message, 2);
    }

    #[test]
    fn increments_and_sources_without_odometry() {
        let mut it = OdometryIntegrator::new(noise(), true, "test").expect("valid");
        let mut out = VecDeque::new();
        it.push_scan(scan(0.0), &mut out);
        assert!(out.is_empty());
        let inc = |t: f64, x: f64| Odometry {
            timestamp: t,
            reading: OdometryReading::Increment(Pose2::new(x, 0.0, 0.0)),
        };
        it.push_odometry(&inc(0.5, 0.0), &mut out).expect("ok");
        assert_eq!(out.len(), 1, "a scan before the first message takes its pose");
        assert_eq!(it.stats().held, 1);
        it.push_odometry(&inc(1.0, 0.5), &mut out).expect("ok");
        it.push_odometry(&inc(1.5, 0.5), &mut out).expect("ok");
        it.push_scan(scan(1.6), &mut out);
        it.finish(&mut out);
        assert_eq!(out.len(), 2);
        assert!((out[1].odometry_pose.expect("pose").x - 1.0).abs() < 1e-12);
        assert!((out[1].increment.expect("inc").mean.x - 1.0).abs() < 1e-12);

        let mut none = OdometryIntegrator::new(noise(), false, "test").expect("valid");
        none.push_scan(scan(0.0), &mut out);
        assert_eq!(out.len(), 3);
        assert!(out[2].odometry_pose.is_none() && out[2].increment.is_none());
    }

    #[test]
    fn bad_odometry_is_an_error_naming_the_message() {
        let mut it = OdometryIntegrator::new(noise(), true, "log.clf").expect("valid");
        let mut out = VecDeque::new();
        it.push_odometry(&odom(0.0, 0.0, 0.0, 0.0), &mut out).expect("ok");
        let e = it.push_odometry(&odom(0.1, f64::NAN, 0.0, 0.0), &mut out).expect_err("NaN");
        assert!(e.to_string().contains("log.clf") && e.to_string().contains("#1"), "{e}");
        let bad = OdometryNoise { distance_fraction: -0.1, ..noise() };
        assert!(matches!(
            OdometryIntegrator::new(bad, true, "x"),
            Err(PipelineError::Config { what: "odometry noise", .. })
        ));
        // A timestamp going backwards is counted, not fatal.
        it.push_odometry(&odom(-1.0, 0.1, 0.0, 0.0), &mut out).expect("ok");
        assert_eq!(it.stats().backwards, 1);
    }
}
