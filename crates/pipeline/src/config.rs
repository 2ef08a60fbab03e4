//! The configuration of a run ([`RunConfig`], serde, TOML) and its presets.

use segslam_association::{AssociatorConfig, JcbbConfig};
use segslam_estimators::{EkfConfig, Registry};
use segslam_extraction::ExtractionConfig;
use segslam_geometry::OdometryNoise;
use segslam_scanmatch::{FrontEndConfig, IncrementSource};
use serde::{Deserialize, Serialize};

use crate::source::CarmenOdometry;
use crate::{EstimatorConfig, PipelineError};

/// How segments are extracted: a full configuration, or the preset for the scanner's beam
/// count ([`ExtractionConfig::for_beam_count`], chosen at the first scan) with a few
/// overrides, so that one run configuration serves scanners of 180, 361 and 720 beams.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtractionSettings {
    /// A full configuration (the overrides below are then ignored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<ExtractionConfig>,
    /// The beam preset's `range_sigma` (m) replaced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_sigma: Option<f64>,
    /// The beam preset's `bearing_sigma` (rad) replaced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bearing_sigma: Option<f64>,
    /// The beam preset's `max_range` (m) set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_range: Option<f64>,
    /// The beam preset's `min_length` (m) replaced.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_length: Option<f64>,
}

impl ExtractionSettings {
    /// The configuration for a scanner of `num_beams` beams.
    #[must_use]
    pub fn resolve(&self, num_beams: usize) -> ExtractionConfig {
        if let Some(c) = self.config {
            return c;
        }
        let mut c = ExtractionConfig::for_beam_count(num_beams);
        if let Some(v) = self.range_sigma {
            c.range_sigma = v;
        }
        if let Some(v) = self.bearing_sigma {
            c.bearing_sigma = v;
        }
        if let Some(v) = self.max_range {
            c.max_range = Some(v);
        }
        if let Some(v) = self.min_length {
            c.min_length = v;
        }
        c
    }
}

/// A front-end configuration error as the run configuration's.
pub(crate) fn front_end_error(e: segslam_scanmatch::ScanMatchError) -> PipelineError {
    PipelineError::Config {
        what: "odometry.front_end",
        value: e.to_string(),
        why: "see the scan matcher's ranges",
    }
}

/// How odometry is read and how uncertain it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryModel {
    /// The noise of one odometry message's increment ([`OdometryNoise::covariance`]); the
    /// increments between two scans are composed with first-order propagation (see
    /// [`crate::odometry`]).
    pub noise: OdometryNoise,
    /// Which odometry of a CARMEN log to use.
    #[serde(default)]
    pub carmen: CarmenOdometry,
    /// Where the estimator's increments come from: the wheels (`"wheel"`, the paper's
    /// choice), scan matching (`"scan-matched"`) or both fused (`"fused"`); see
    /// [`segslam_scanmatch::ScanOdometry`]. Sources of ready-made observations (rb-logs)
    /// always use the wheels.
    #[serde(default)]
    pub increments: IncrementSource,
    /// The scan-matching front end (unused with `increments = "wheel"`).
    #[serde(default)]
    pub front_end: FrontEndConfig,
}

/// When a scan updates the map. Every scan predicts (so that every scan has a pose in the
/// trajectory); a scan updates (extraction, association, correction, new features) when the
/// odometry travelled at least `min_distance` **or** turned at least `min_rotation` since
/// the last update, and always at the first scan. Both 0: every scan updates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpdatePolicy {
    /// Distance travelled since the last update (m, odometry path length).
    pub min_distance: f64,
    /// Rotation since the last update (rad, sum of absolute rotations).
    pub min_rotation: f64,
}

impl UpdatePolicy {
    /// Every scan updates.
    #[must_use]
    pub const fn every_scan() -> Self {
        Self { min_distance: 0.0, min_rotation: 0.0 }
    }
}

/// Everything a run needs besides its source: extraction, association, estimator, odometry
/// noise and the update policy. Serialised as TOML by [`to_toml`](Self::to_toml) (every
/// field written out) and read by [`from_toml`](Self::from_toml) (unknown fields refused).
///
/// Presets: [`simulator`](Self::simulator) for `segslam-sim` logs,
/// [`real`](Self::real) for every real dataset (one preset for all: no per-dataset tuning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The preset this configuration started from (informative).
    pub preset: String,
    /// Standard deviations `(x, y, θ)` (m, m, rad) of the robot's initial pose (0: the map
    /// frame is the robot's frame at the first scan).
    pub initial_std: [f64; 3],
    /// Segment extraction.
    #[serde(default)]
    pub extraction: ExtractionSettings,
    /// Odometry.
    pub odometry: OdometryModel,
    /// When scans update the map.
    pub update: UpdatePolicy,
    /// Data association.
    pub association: AssociatorConfig,
    /// The estimator, by registered name with its parameters (resolved against a
    /// [`Registry`]).
    pub estimator: EstimatorConfig,
}

impl RunConfig {
    /// For the simulator's logs (`segslam-sim`, `LogConfig::standard`): the odometry noise
    /// the simulator draws (`OdometryConfig::calibrated`: 10 % of the distance along the
    /// motion, 5 % across, 0.05 rad/m and 5 % of the rotation in heading, floor `1e-8`, per
    /// 20 Hz message), so that the filter's odometry model is the true one; every scan updates;
    /// JCBB with the paper's configuration; the standard EKF; extraction by beam count.
    #[must_use]
    pub fn simulator() -> Self {
        Self {
            preset: "simulator".into(),
            initial_std: [0.0; 3],
            extraction: ExtractionSettings::default(),
            odometry: OdometryModel {
                noise: segslam_sim::OdometryConfig::calibrated().noise,
                carmen: CarmenOdometry::Auto,
                increments: IncrementSource::Wheel,
                front_end: FrontEndConfig::default(),
            },
            update: UpdatePolicy::every_scan(),
            association: AssociatorConfig::Jcbb(JcbbConfig::paper()),
            estimator: EstimatorConfig::default(),
        }
    }

    /// For every real dataset (intel, mit-csail, aces, fr079, fr-clinic; Belgioioso, whose
    /// odometry is synthetic, takes [`real_wheels`](Self::real_wheels)): **one parameter
    /// set, chosen on intel and mit-csail only** (the
    /// sweep and its numbers are in `docs/results.md`). Against the simulator preset:
    /// - odometry noise per message: 5 % of the distance along the motion, 2 % across,
    ///   5°/m and 10 % of the rotation in heading (real odometry drifts in heading much
    ///   more than the paper's calibrated model), a floor of `(1 mm)², (1 mm)², (0.05°)²`;
    /// - an update after 5 cm or 2° of motion (a robot standing still does not re-observe
    ///   the same walls many times over with correlated errors);
    /// - extraction by beam count, segments of at least 0.5 m;
    /// - JCBB with individual gates at 99 % (the paper's 95 % rejects too many true pairings
    ///   of real, not quite straight walls);
    /// - the standard EKF (`ekf`: on intel it beats `ekf-shape`, whose perfect constraints
    ///   lock in the wrong relations of a building that is not all right angles) with real
    ///   walls' model noise `(σ_y, σ_θ) = (0.03 m, 0.012 rad)` on every observed segment, new
    ///   features only from segments of at least 1 m that are not compatible with a map
    ///   feature at 99.99 % (the guard only on scans of which something paired:
    ///   `guard_unpaired_scans = false`), a join's base inflated 2² (see
    ///   [`real_ekf`](Self::real_ekf));
    /// - the scan-matching front end's fused increments, the laser's sweep taken out.
    #[must_use]
    pub fn real() -> Self {
        let mut jcbb = JcbbConfig::paper();
        jcbb.gating.confidence = 0.99;
        Self {
            preset: "real".into(),
            initial_std: [0.0; 3],
            extraction: ExtractionSettings {
                min_length: Some(0.5),
                ..ExtractionSettings::default()
            },
            odometry: OdometryModel {
                noise: OdometryNoise {
                    distance_fraction: 0.05,
                    lateral_fraction: 0.02,
                    heading_per_meter: 5f64.to_radians(),
                    heading_fraction: 0.1,
                    translation_per_radian: 0.0,
                    floor: [1e-6, 1e-6, 0.05f64.to_radians().powi(2)],
                },
                carmen: CarmenOdometry::Auto,
                // Chosen on intel and mit-csail (`docs/scan-matching.md`): dead reckoning
                // on the fused increments is 0.31 and 0.063 m against the wheels' 7.37 and
                // 1.68 m.
                increments: IncrementSource::Fused,
                // Every benchmark log's laser is a SICK LMS: its scan is half a turn of a
                // mirror at 75 Hz, taken out of the scans while the robot turns (chosen on
                // intel and mit-csail with the sweep's other values, `docs/scan-matching.md`).
                front_end: FrontEndConfig {
                    sweep_time: segslam_scanmatch::SICK_LMS_SWEEP_TIME,
                    ..FrontEndConfig::default()
                },
            },
            update: UpdatePolicy { min_distance: 0.05, min_rotation: 2f64.to_radians() },
            association: AssociatorConfig::Jcbb(jcbb),
            // A valid EkfConfig always serialises; the fallback (the defaults) is unreachable.
            estimator: EstimatorConfig::new("ekf", &Self::real_ekf())
                .unwrap_or_else(|_| EstimatorConfig::named("ekf")),
        }
    }

    /// The [`real`](Self::real) preset with the wheels' increments: for the Belgioioso
    /// log, whose odometry is synthetic (drawn from the corrected poses with a known noise)
    /// because the paper's experiment is about that odometry; scan matching would remove
    /// what the experiment measures. Its EKF parameters are
    /// [`real_wheels_ekf`](Self::real_wheels_ekf), chosen with the wheels' increments.
    #[must_use]
    pub fn real_wheels() -> Self {
        let mut config = Self::real();
        config.preset = "real-wheels".into();
        config.odometry.increments = IncrementSource::Wheel;
        // A valid EkfConfig always serialises; the fallback (the defaults) is unreachable.
        config.estimator = EstimatorConfig::new("ekf", &Self::real_wheels_ekf())
            .unwrap_or_else(|_| EstimatorConfig::named("ekf"));
        config
    }

    /// The EKF parameters of the [`real`](Self::real) preset, chosen on intel and mit-csail
    /// with the front end's increments (`docs/results.md`, "The wall model noise with the front
    /// end"): [`real_wheels_ekf`](Self::real_wheels_ekf) with a wall model noise of
    /// `(0.03 m, 0.012 rad)` and a join's association with the base inflated 2² (map joining
    /// only). The front end's increments are far more precise than the wheels', and with
    /// the wheels' `(0.1 m, 0.04 rad)` a new local map's walls hold its heading so loosely
    /// that `local-maps` drifted 20° over intel (relations error 0.90 m against 0.076 m);
    /// summed over intel and mit-csail and the eleven estimators of the real experiment, the
    /// relations error is 1.97 m against 3.67 m (`ekf-shape` alone is better with the larger
    /// noise on intel: 0.162 against 0.252 m).
    #[must_use]
    pub fn real_ekf() -> EkfConfig {
        EkfConfig {
            segment_model_noise: [0.03, 0.012],
            join_base_inflation: 2.0,
            ..Self::real_wheels_ekf()
        }
    }

    /// The EKF parameters of the [`real_wheels`](Self::real_wheels) preset (and of the
    /// `real` preset before the front end), chosen on intel and mit-csail with the wheels'
    /// increments: real walls' model noise `(σ_y, σ_θ) = (0.1 m, 0.04 rad)` on every observed
    /// segment, new features only from segments of at least 1 m that are not compatible with
    /// a map feature at 99.99 %, the guard only on scans of which something paired, no
    /// inflation of a join's base.
    #[must_use]
    pub fn real_wheels_ekf() -> EkfConfig {
        EkfConfig {
            segment_model_noise: [0.1, 0.04],
            min_new_segment_length: 1.0,
            new_feature_confidence: Some(0.9999),
            // Chosen on intel and mit-csail (`docs/results.md`, local map joining): with the
            // guard on scans of which nothing pairs, mit-csail's relations error grows from
            // 0.41 to 1.44 m (`ekf`) and from 0.21 to 2.21 m (`local-maps`).
            guard_unpaired_scans: false,
            // Chosen on intel and mit-csail (`docs/results.md`, local map joining): a join's
            // association with the base inflated 3² takes mit-csail's `local-maps` from
            // 0.47 to 0.75 m (intel from 2.58 to 1.62 m), and on Belgioioso its Monte Carlo
            // ANEES from 6.4 to 58.9.
            join_base_inflation: 1.0,
            ..EkfConfig::robust()
        }
    }

    /// For rb-logs of range-bearing point landmarks ([`crate::Source::rblog`]): the odometry
    /// noise of the log (`odometry_sd`, its `NOISE` line: an additive `diag(σ²)` per step),
    /// every step updates, the standard EKF with the range-bearing measurement
    /// ([`EkfConfig::range_bearing_known`] with known correspondences, where every unpaired
    /// observation is a new landmark; [`EkfConfig::range_bearing`], with the duplicate
    /// guard, with any other association), known correspondences or `association`.
    #[must_use]
    pub fn range_bearing(odometry_sd: [f64; 3], association: AssociatorConfig) -> Self {
        let known = association == AssociatorConfig::Known;
        let ekf = if known { EkfConfig::range_bearing_known() } else { EkfConfig::range_bearing() };
        Self {
            preset: "range-bearing".into(),
            initial_std: [0.0; 3],
            extraction: ExtractionSettings::default(),
            odometry: OdometryModel {
                noise: OdometryNoise {
                    distance_fraction: 0.0,
                    lateral_fraction: 0.0,
                    heading_per_meter: 0.0,
                    heading_fraction: 0.0,
                    translation_per_radian: 0.0,
                    floor: odometry_sd.map(|s| s * s),
                },
                carmen: CarmenOdometry::Auto,
                increments: IncrementSource::Wheel,
                front_end: FrontEndConfig::default(),
            },
            update: UpdatePolicy::every_scan(),
            association,
            // A valid EkfConfig always serialises; the fallback (the defaults) is unreachable.
            estimator: EstimatorConfig::new("ekf", &ekf)
                .unwrap_or_else(|_| EstimatorConfig::named("ekf")),
        }
    }

    /// The preset called `name` (`simulator` or `real`).
    ///
    /// # Errors
    /// [`PipelineError::Config`] for another name.
    pub fn preset(name: &str) -> Result<Self, PipelineError> {
        match name {
            "simulator" => Ok(Self::simulator()),
            "real" => Ok(Self::real()),
            other => Err(PipelineError::Config {
                what: "preset",
                value: other.into(),
                why: "choose simulator or real",
            }),
        }
    }

    /// Checks every part (the associator and the extraction are built, then dropped), the
    /// estimator against the built-in ones ([`Registry::builtin`]).
    ///
    /// # Errors
    /// [`PipelineError::Config`] naming the bad field, or the component's own error.
    pub fn validate(&self) -> Result<(), PipelineError> {
        self.validate_with(&Registry::builtin())
    }

    /// Checks every part, the estimator against `registry`.
    ///
    /// # Errors
    /// As [`validate`](Self::validate).
    pub fn validate_with(&self, registry: &Registry) -> Result<(), PipelineError> {
        for (i, s) in self.initial_std.iter().enumerate() {
            if !(s.is_finite() && *s >= 0.0) {
                return Err(PipelineError::Config {
                    what: ["initial_std x", "initial_std y", "initial_std theta"][i],
                    value: s.to_string(),
                    why: "must be finite and non-negative",
                });
            }
        }
        for beams in [180, 361, 720] {
            self.extraction.resolve(beams).validate()?;
        }
        self.odometry.noise.validate().map_err(|e| PipelineError::Config {
            what: "odometry.noise",
            value: e.to_string(),
            why: "every parameter must be finite and non-negative",
        })?;
        for (what, v) in [
            ("update.min_distance", self.update.min_distance),
            ("update.min_rotation", self.update.min_rotation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PipelineError::Config {
                    what,
                    value: v.to_string(),
                    why: "must be finite and non-negative",
                });
            }
        }
        self.odometry.front_end.validate().map_err(front_end_error)?;
        self.association.build()?;
        Ok(registry.validate(&self.estimator)?)
    }

    /// Reads a configuration from TOML and validates it, the estimator's missing parameters
    /// filled with its defaults (built-in estimators, [`Registry::builtin`]).
    ///
    /// # Errors
    /// [`PipelineError::ConfigParse`] with the parser's message (line, field); the errors of
    /// [`validate`](Self::validate).
    pub fn from_toml(text: &str) -> Result<Self, PipelineError> {
        Self::from_toml_with(text, &Registry::builtin())
    }

    /// [`from_toml`](Self::from_toml) with the estimators of `registry`.
    ///
    /// # Errors
    /// As [`from_toml`](Self::from_toml).
    pub fn from_toml_with(text: &str, registry: &Registry) -> Result<Self, PipelineError> {
        let mut config: Self =
            toml::from_str(text).map_err(|e| PipelineError::ConfigParse(e.to_string()))?;
        config.estimator = registry.normalize(&config.estimator)?;
        config.validate_with(registry)?;
        Ok(config)
    }

    /// The configuration as TOML (every field written out).
    ///
    /// # Errors
    /// [`PipelineError::ConfigParse`] if a value cannot be written (a non-finite number).
    pub fn to_toml(&self) -> Result<String, PipelineError> {
        toml::to_string(self).map_err(|e| PipelineError::ConfigParse(e.to_string()))
    }
}

impl Default for RunConfig {
    /// [`RunConfig::simulator`].
    fn default() -> Self {
        Self::simulator()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_association::NnConfig;

    #[test]
    fn presets_are_valid_and_round_trip_through_toml() {
        for config in [RunConfig::simulator(), RunConfig::real()] {
            config.validate().expect("valid preset");
            let text = config.to_toml().expect("writes");
            let back = RunConfig::from_toml(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, config, "{text}");
            assert_eq!(RunConfig::preset(&config.preset).expect("named"), config);
        }
        let mut with_extraction = RunConfig::real();
        with_extraction.extraction.config = Some(ExtractionConfig::for_180_beams());
        with_extraction.association = AssociatorConfig::Nn(NnConfig::paper());
        with_extraction.estimator = EstimatorConfig::from_name("odometry").expect("built-in");
        let text = with_extraction.to_toml().expect("writes");
        assert_eq!(RunConfig::from_toml(&text).expect("reads"), with_extraction);
        assert!(RunConfig::preset("indoor").is_err());
    }

    #[test]
    fn bad_configurations_say_what_is_wrong() {
        let text = RunConfig::simulator().to_toml().expect("writes");
        let typo = text.replace("min_distance", "min_distanse");
        let e = RunConfig::from_toml(&typo).expect_err("unknown field");
        assert!(e.to_string().contains("min_distanse"), "{e}");
        let negative = text.replace("min_rotation = 0.0", "min_rotation = -1.0");
        assert!(matches!(
            RunConfig::from_toml(&negative),
            Err(PipelineError::Config { what: "update.min_rotation", .. })
        ));
        let mut c = RunConfig::simulator();
        c.extraction.range_sigma = Some(0.0);
        assert!(matches!(c.validate(), Err(PipelineError::Extraction(_))));
        let mut c = RunConfig::simulator();
        c.initial_std[2] = f64::NAN;
        assert!(matches!(
            c.validate(),
            Err(PipelineError::Config { what: "initial_std theta", .. })
        ));
        let mut c = RunConfig::simulator();
        c.odometry.noise.distance_fraction = -0.1;
        assert!(matches!(c.validate(), Err(PipelineError::Config { what: "odometry.noise", .. })));
        let mut c = RunConfig::simulator();
        c.association =
            AssociatorConfig::Jcbb(JcbbConfig { node_budget: 0, ..JcbbConfig::paper() });
        assert!(matches!(c.validate(), Err(PipelineError::Association(_))));
    }
}
