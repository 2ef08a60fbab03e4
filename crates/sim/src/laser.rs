//! A 2D laser range finder ray-cast against a [`World`].
//!
//! Beam `i` leaves the sensor at `angle_min + i · angle_increment` (sensor frame); the sensor
//! sits at `robot_from_sensor` on the robot. Each beam is cast at its nominal angle plus a
//! bearing error `N(0, bearing_sigma²)` (the reported angle stays nominal), and the first
//! segment it meets within `range_max` gives the true range; the reading adds
//! `N(0, range_sigma²)`. Readings follow the CARMEN / SICK convention: a beam with no return
//! (nothing within range, a dropout, or a noisy reading at or beyond `range_max`) reads
//! exactly `range_max`; a reading below `range_min` reads `0`. Both are invalid for
//! [`LaserScan::is_valid_range`], and their true wall is recorded as `None`.

use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use segslam_geometry::{LaserScan, Pose2};
use serde::{Deserialize, Serialize};

use crate::error::{check_positive, check_range};
use crate::{SimError, World};

/// The laser model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserConfig {
    /// Number of beams.
    pub num_beams: usize,
    /// Angle of beam 0 in the sensor frame (rad).
    pub angle_min: f64,
    /// Angle between consecutive beams (rad, positive: counter-clockwise).
    pub angle_increment: f64,
    /// Smallest valid range (m).
    pub range_min: f64,
    /// Largest range (m): no return reads exactly this.
    pub range_max: f64,
    /// Standard deviation of the range noise (m).
    pub range_sigma: f64,
    /// Standard deviation of the bearing error of each beam (rad).
    pub bearing_sigma: f64,
    /// Probability that a beam returns nothing (reads `range_max`).
    pub dropout_probability: f64,
    /// Location of the sensor on the robot.
    pub robot_from_sensor: Pose2,
}

impl LaserConfig {
    /// A SICK LMS200-class scanner as logged in the Freiburg datasets (intel's `FLASER 180`):
    /// 180 beams, 1° apart from −90°, 30 m range (the reliable range on dark walls), 1 cm
    /// range noise (the LMS200's statistical error is 5 mm in mm mode; 1 cm covers the
    /// cm-resolution logs), no bearing error, mounted 12 cm ahead of the robot's centre.
    #[must_use]
    pub fn beams_180() -> Self {
        Self {
            num_beams: 180,
            angle_min: -std::f64::consts::FRAC_PI_2,
            angle_increment: 1f64.to_radians(),
            range_min: 0.05,
            range_max: 30.0,
            range_sigma: 0.01,
            bearing_sigma: 0.0,
            dropout_probability: 0.0,
            robot_from_sensor: Pose2::new(0.12, 0.0, 0.0),
        }
    }

    /// The same scanner at 0.5° resolution: 361 beams from −90° to +90°.
    #[must_use]
    pub fn beams_361() -> Self {
        Self { num_beams: 361, angle_increment: 0.5f64.to_radians(), ..Self::beams_180() }
    }

    /// A full-circle scanner: 720 beams 0.5° apart from −180°, so the seam of the scan lies
    /// right behind the sensor (mounted at the robot's centre).
    #[must_use]
    pub fn beams_720() -> Self {
        Self {
            num_beams: 720,
            angle_min: -std::f64::consts::PI,
            angle_increment: 0.5f64.to_radians(),
            robot_from_sensor: Pose2::IDENTITY,
            ..Self::beams_180()
        }
    }

    /// The preset with this many beams (180, 361 or 720), if any.
    #[must_use]
    pub fn preset(num_beams: usize) -> Option<Self> {
        match num_beams {
            180 => Some(Self::beams_180()),
            361 => Some(Self::beams_361()),
            720 => Some(Self::beams_720()),
            _ => None,
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        if self.num_beams == 0 {
            return Err(SimError::Config { what: "laser num_beams", value: 0.0, range: "≥ 1" });
        }
        check_range("laser angle_min", self.angle_min, -10.0, 10.0, "[-10, 10] rad")?;
        check_positive("laser angle_increment", self.angle_increment)?;
        check_positive("laser range_min", self.range_min)?;
        check_range("laser range_max", self.range_max, self.range_min, f64::MAX, "(range_min, ∞)")?;
        if self.range_max <= self.range_min {
            return Err(SimError::Config {
                what: "laser range_max",
                value: self.range_max,
                range: "(range_min, ∞)",
            });
        }
        check_range("laser range_sigma", self.range_sigma, 0.0, 1.0, "[0, 1] m")?;
        check_range("laser bearing_sigma", self.bearing_sigma, 0.0, 0.1, "[0, 0.1] rad")?;
        check_range("laser dropout_probability", self.dropout_probability, 0.0, 1.0, "[0, 1]")?;
        if !self.robot_from_sensor.is_finite() {
            return Err(SimError::Config {
                what: "laser robot_from_sensor",
                value: f64::NAN,
                range: "finite",
            });
        }
        Ok(())
    }

    /// The nominal angle of beam `i` (sensor frame).
    #[inline]
    #[must_use]
    pub fn beam_angle(&self, i: usize) -> f64 {
        self.angle_min + i as f64 * self.angle_increment
    }

    /// Field of view from the first to the last beam (rad).
    #[must_use]
    pub fn field_of_view(&self) -> f64 {
        (self.num_beams.saturating_sub(1)) as f64 * self.angle_increment
    }
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self::beams_361()
    }
}

/// One simulated scan with its truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatedBeams {
    /// The scan as a laser driver would report it.
    pub scan: LaserScan,
    /// For each beam, the world segment ([`World::segments`]) its reading comes from, or
    /// `None` for an invalid reading.
    pub hits: Vec<Option<usize>>,
}

/// Takes one scan of `world` from `world_from_robot` at `timestamp`.
///
/// # Errors
/// As [`LaserConfig::validate`]; [`SimError::Config`] for a non-finite pose or timestamp.
pub fn take_scan(
    config: &LaserConfig,
    world: &World,
    world_from_robot: &Pose2,
    timestamp: f64,
    rng: &mut (impl Rng + ?Sized),
) -> Result<SimulatedBeams, SimError> {
    config.validate()?;
    if !(world_from_robot.is_finite() && timestamp.is_finite()) {
        return Err(SimError::Config {
            what: "scan pose or timestamp",
            value: f64::NAN,
            range: "finite",
        });
    }
    let world_from_sensor = world_from_robot.compose(&config.robot_from_sensor);
    let origin = world_from_sensor.translation();
    let mut ranges = Vec::with_capacity(config.num_beams);
    let mut hits = Vec::with_capacity(config.num_beams);
    for i in 0..config.num_beams {
        // Draw every random number of a beam whether it is used or not, so that the stream
        // stays aligned beam by beam across worlds and poses.
        let bearing_noise: f64 = rng.sample(StandardNormal);
        let range_noise: f64 = rng.sample(StandardNormal);
        let dropout = rng.random::<f64>() < config.dropout_probability;
        let angle =
            world_from_sensor.theta + config.beam_angle(i) + config.bearing_sigma * bearing_noise;
        let hit = if dropout { None } else { world.cast_ray(&origin, angle, config.range_max) };
        let (range, wall) = match hit {
            None => (config.range_max, None),
            Some(h) => {
                let r = h.range + config.range_sigma * range_noise;
                if r >= config.range_max {
                    (config.range_max, None)
                } else if r < config.range_min {
                    (0.0, None)
                } else {
                    (r, Some(h.segment))
                }
            }
        };
        ranges.push(range);
        hits.push(wall);
    }
    let scan = LaserScan::uniform(
        timestamp,
        config.angle_min,
        config.angle_increment,
        ranges,
        config.range_min,
        config.range_max,
        config.robot_from_sensor,
    )?;
    Ok(SimulatedBeams { scan, hits })
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "no-return readings are exactly range_max")]
mod tests {
    use super::*;
    use nalgebra::Vector2;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn room() -> World {
        World::from_json_str(
            r#"{"name": "room", "walls": [[[-5, -4], [5, -4], [5, 4], [-5, 4], [-5, -4]]]}"#,
        )
        .expect("valid")
    }

    #[test]
    fn noiseless_ranges_are_exact_and_hits_name_the_wall() {
        let config = LaserConfig {
            range_sigma: 0.0,
            robot_from_sensor: Pose2::IDENTITY,
            ..LaserConfig::beams_361()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pose = Pose2::new(1.0, 0.0, 0.0);
        let s = take_scan(&config, &room(), &pose, 2.0, &mut rng).expect("scan");
        assert_eq!(s.scan.len(), 361);
        assert!((s.scan.timestamp - 2.0).abs() < 1e-12);
        // Beam 180 looks straight ahead at the east wall (x = 5): range 4.
        assert!((s.scan.ranges[180] - 4.0).abs() < 1e-12);
        assert_eq!(s.hits[180], Some(1));
        // Beam 0 looks right (−90°) at the south wall (y = −4).
        assert!((s.scan.ranges[0] - 4.0).abs() < 1e-9);
        assert_eq!(s.hits[0], Some(0));
        // Every valid point lies on the wall it names.
        let w = room();
        for i in 0..s.scan.len() {
            let p = pose.transform_point(&s.scan.point(i).expect("valid"));
            let seg = &w.segments()[s.hits[i].expect("hit")].segment;
            assert!(seg.distance_to_point(&p) < 1e-9);
        }
    }

    #[test]
    fn the_sensor_offset_is_applied() {
        let config = LaserConfig { range_sigma: 0.0, ..LaserConfig::beams_180() };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pose = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let s = take_scan(&config, &room(), &pose, 0.0, &mut rng).expect("scan");
        // Beam 90 points along the robot's x axis (north): the sensor sits at y = 0.12.
        assert!((s.scan.ranges[90] - 3.88).abs() < 1e-12);
        assert_eq!(s.scan.robot_from_sensor, config.robot_from_sensor);
    }

    #[test]
    fn range_noise_has_the_configured_sigma_and_out_of_range_reads_max() {
        let config = LaserConfig { robot_from_sensor: Pose2::IDENTITY, ..LaserConfig::beams_720() };
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let world = room();
        let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
        for _ in 0..20 {
            let pose = Pose2::IDENTITY;
            let s = take_scan(&config, &world, &pose, 0.0, &mut rng).expect("scan");
            for i in 0..s.scan.len() {
                let truth = world.cast_ray(&Vector2::zeros(), config.beam_angle(i), 100.0);
                let e = s.scan.ranges[i] - truth.expect("closed room").range;
                n += 1;
                sum += e;
                sum2 += e * e;
            }
        }
        let mean = sum / n as f64;
        let sigma = (sum2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 4.0 * 0.01 / (n as f64).sqrt(), "bias {mean}");
        assert!((sigma - 0.01).abs() < 0.0005, "sigma {sigma}");
        // A short-range laser sees nothing: every beam reads range_max with no hit.
        let short = LaserConfig { range_max: 2.0, ..config };
        let s = take_scan(&short, &world, &Pose2::IDENTITY, 0.0, &mut rng).expect("scan");
        assert!(s.scan.ranges.iter().all(|r| *r == 2.0));
        assert!(s.hits.iter().all(Option::is_none));
        // Dropouts read range_max.
        let drop = LaserConfig { dropout_probability: 1.0, ..config };
        let s = take_scan(&drop, &world, &Pose2::IDENTITY, 0.0, &mut rng).expect("scan");
        assert!(s.scan.ranges.iter().all(|r| *r == config.range_max));
    }

    #[test]
    fn bad_configs_are_refused() {
        let base = LaserConfig::beams_180();
        for (bad, what) in [
            (LaserConfig { num_beams: 0, ..base }, "laser num_beams"),
            (LaserConfig { angle_increment: 0.0, ..base }, "laser angle_increment"),
            (LaserConfig { range_max: 0.01, ..base }, "laser range_max"),
            (LaserConfig { range_sigma: f64::NAN, ..base }, "laser range_sigma"),
            (LaserConfig { dropout_probability: 2.0, ..base }, "laser dropout_probability"),
        ] {
            assert!(matches!(bad.validate(), Err(SimError::Config { what: w, .. }) if w == what));
        }
        assert_eq!(LaserConfig::preset(361), Some(LaserConfig::beams_361()));
        assert_eq!(LaserConfig::preset(5), None);
    }
}
