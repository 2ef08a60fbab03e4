//! The SLAM loop of the paper's Fig. 9 / Fig. 12 pseudocode.
//!
//! ```text
//! for each scan (with the odometry integrated since the previous one):
//!     predict(increment, Q)                   EKFPredictionStep(d)
//!     if the robot moved enough (UpdatePolicy):
//!         S = extract(scan)                   ExtractSegments(L)
//!         update(S, associator)               JointCompatibilityDataAssociation, EKFUpdateStep,
//!                                             GeometricUpdateStep, add N, constrain
//!     record the pose, timings and counts; call the hooks
//! ```
//!
//! Association, the correction, the geometric update of the extents, new features and (for
//! the estimators that have them) shape constraints all happen inside
//! [`Estimator::update`]; the loop only decides when, times each part and records.

use std::collections::{HashMap, VecDeque};
use std::time::Instant;

use nalgebra::{Matrix3, Vector2};
use segslam_association::Associator;
use segslam_estimators::{
    CovarianceHealth, Estimator, FeatureId, MapFeature, Registry, UpdateReport,
};
use segslam_eval::nees::pose_nees;
use segslam_extraction::{BeamLabel, Extraction, ExtractionConfig, Extractor};
use segslam_geometry::{Gaussian, Observation, Pose2};
use segslam_scanmatch::{FrontEndStats, IncrementSource, ScanOdometry, StepStatus};
use serde::{Deserialize, Serialize};

use crate::odometry::{Increment, OdometryIntegrator, OdometryStats, ScanStep};
use crate::source::{Source, SourceEvent, SourceInfo, SourceScan};
use crate::{PipelineError, RunConfig};

/// What happened at one scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Index of the scan in the run (0-based).
    pub index: usize,
    /// The scan's timestamp (s).
    pub timestamp: f64,
    /// Whether the scan updated the map (see [`crate::UpdatePolicy`]).
    pub updated: bool,
    /// Observations: segments extracted, or the source's ready-made observations (0 without
    /// an update).
    pub observations: usize,
    /// Observations paired with map features.
    pub paired: usize,
    /// Observations added as new features.
    pub added: usize,
    /// Joint normalised innovation squared of the pairings, and its degrees of freedom.
    pub nis: f64,
    /// Degrees of freedom of [`nis`](Self::nis).
    pub nis_dof: usize,
    /// Map features after the step.
    pub features: usize,
    /// Dimension of the estimator's state after the step.
    pub state_dim: usize,
    /// The estimated robot pose `world_from_robot`.
    pub robot: Pose2,
    /// Its additive covariance.
    pub robot_cov: Matrix3<f64>,
    /// The odometry pose at the scan (odometry frame), if the source has odometry.
    pub odometry_pose: Option<Pose2>,
    /// The increment since the previous scan (robot frame) the estimator predicted with:
    /// the wheels', or the scan-matching front end's.
    pub increment: Option<Pose2>,
    /// What the scan-matching front end did at this scan (`None` with `increments = "wheel"`).
    #[serde(default)]
    pub front_end: Option<StepStatus>,
    /// The reference pose (ground truth, corrected poses), if the source has one.
    pub reference: Option<Pose2>,
    /// NEES of the robot pose against the reference (paper Eq. 30; 3 dof), when both the
    /// reference and a positive definite covariance exist.
    pub nees: Option<f64>,
    /// Observations with a true label (a wall line, a landmark id: simulated sources).
    pub labelled: usize,
    /// Pairings of a labelled observation with a feature created from an observation of
    /// another wall line or landmark.
    pub mismatched: usize,
    /// Labelled observations added as new features although a feature of their wall line
    /// already covered at least 0.2 m of the same part of the wall (placed with the
    /// reference pose): a missed pairing, e.g. a loop not closed.
    pub missed: usize,
    /// Features fused into another by this step (map joining, [`UpdateReport::fused`]).
    #[serde(default)]
    pub fused: usize,
    /// Of the features counted in [`missed`](Self::missed) when they were added, those this
    /// step fused into a feature of their own wall line: the pairing was made late, at
    /// joining, not missed.
    #[serde(default)]
    pub recovered: usize,
    /// Time of the prediction (ms), the front end's [`front_end_ms`](Self::front_end_ms)
    /// included.
    pub predict_ms: f64,
    /// Time of the scan-matching front end (ms; 0 without one): part of `predict_ms`, the
    /// same for every estimator on the same log.
    #[serde(default)]
    pub front_end_ms: f64,
    /// Time of the extraction (ms).
    pub extract_ms: f64,
    /// Time of association, correction, geometric update, new features and constraints
    /// (`Estimator::update`, ms).
    pub update_ms: f64,
    /// Time of the whole step, hooks excluded (ms).
    pub step_ms: f64,
}

/// What a hook sees after each step.
#[derive(Clone, Copy)]
pub struct StepView<'a> {
    /// The step's record.
    pub record: &'a StepRecord,
    /// The scan (with its reference and labels).
    pub scan: &'a SourceScan,
    /// The observations extracted (empty without an update).
    pub observations: &'a [Observation],
    /// The estimator's report (without an update: `None`).
    pub report: Option<&'a UpdateReport>,
    /// The estimator after the step.
    pub estimator: &'a dyn Estimator,
    /// What the source holds.
    pub info: &'a SourceInfo,
}

/// Called after every step, for progress bars and recording. Any
/// `FnMut(&StepView) -> Result<(), String>` is a hook.
pub trait StepHook {
    /// A short name, for errors.
    fn name(&self) -> &str {
        "hook"
    }

    /// Called after every step.
    ///
    /// # Errors
    /// Whatever the hook reports, in words; it stops the run.
    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String>;

    /// Called once at the end of a run that did not stop early, after the estimator's
    /// [`finish`](Estimator::finish) (the join of the last local map, for map joining), with
    /// what it did. Defaults to nothing.
    ///
    /// # Errors
    /// Whatever the hook reports, in words.
    fn on_finish(&mut self, view: &FinishView<'_>) -> Result<(), String> {
        let _ = view;
        Ok(())
    }

    /// Asked before every step: `Some(why)` ends the run there, cleanly (the estimator's
    /// `finish` runs, every output is written). For Ctrl-C handlers and time limits; defaults
    /// to never.
    fn stop_requested(&self) -> Option<String> {
        None
    }
}

/// What a hook sees at the end of a run, after [`Estimator::finish`].
#[derive(Clone, Copy)]
pub struct FinishView<'a> {
    /// Index of the last step (the number of records less one; 0 for an empty run).
    pub last_step: usize,
    /// What `finish()` reported (empty for an estimator without deferred work).
    pub report: &'a UpdateReport,
    /// The estimator after `finish()`.
    pub estimator: &'a dyn Estimator,
}

impl<F: FnMut(&StepView<'_>) -> Result<(), String>> StepHook for F {
    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        self(view)
    }
}

/// What ended a run before the end of its source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopKind {
    /// A step failed: bad scan data, an estimator error.
    #[default]
    Step,
    /// The source failed to deliver its next event.
    Source,
    /// The odometry could not be integrated (a bad odometry message).
    Odometry,
    /// A hook failed (a recording that could not be written, e.g. out of disk).
    Hook,
    /// A hook asked to stop ([`StepHook::stop_requested`]: Ctrl-C, a time limit).
    Requested,
    /// The estimator's [`finish`](Estimator::finish) failed.
    Finish,
}

/// Why a run stopped before the end of its source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopReason {
    /// What ended it.
    #[serde(default)]
    pub kind: StopKind,
    /// Index of the failed step (the scan count at the failure).
    pub step: usize,
    /// The failing scan's timestamp (s), if the failure was at a scan.
    pub timestamp: Option<f64>,
    /// The error, printed.
    pub error: String,
    /// The error's kind ([`PipelineError::kind`]: `estimator/diverged`, `source`, ...;
    /// `hook` and `requested` for those stops), for counting runs by why they stopped.
    #[serde(default)]
    pub error_kind: String,
}

/// Limits of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RunOptions {
    /// Stop after this many scans.
    pub max_scans: Option<usize>,
}

/// The result of [`Slam::run`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// What the source held.
    pub info: SourceInfo,
    /// The estimator's name (the configuration's, e.g. `ekf`).
    pub estimator: String,
    /// The associator's name.
    pub associator: String,
    /// One record per scan.
    pub records: Vec<StepRecord>,
    /// The robot's estimate at the end, after [`Estimator::finish`] (for map joining,
    /// with the last local map joined; the last record holds the estimate before it).
    #[serde(default)]
    pub final_robot: Option<Pose2>,
    /// The map at the end.
    pub features: Vec<MapFeature>,
    /// The estimator's state dimension at the end.
    pub state_dim: usize,
    /// Covariance health at the end ([`CovarianceHealth::of_estimator`]).
    pub health: Option<CovarianceHealth>,
    /// Why the run stopped early, if it did.
    pub stopped: Option<StopReason>,
    /// Range readings that were NaN or infinite: a driver's "no return" (REP 117), invalid
    /// beams for the extraction and the front end, counted here.
    #[serde(default)]
    pub non_finite_ranges: u64,
    /// What the odometry integrator saw.
    pub odometry: OdometryStats,
    /// What the scan-matching front end did (`None` with `increments = "wheel"`).
    #[serde(default)]
    pub front_end: Option<FrontEndStats>,
    /// The extraction configuration used (chosen at the first scan when the run
    /// configuration leaves it open).
    pub extraction: Option<ExtractionConfig>,
    /// Wall time of the run, hooks and source reading included (s).
    pub wall_s: f64,
}

/// The SLAM loop: one estimator, one associator, one extractor, fed scan by scan.
pub struct Slam {
    config: RunConfig,
    /// The estimators the configuration's name is resolved against.
    registry: Registry,
    associator: Box<dyn Associator>,
    extractor: Option<Extractor>,
    estimator: Option<Box<dyn Estimator>>,
    /// The scan-matching front end, unless the increments come from the wheels.
    front_end: Option<ScanOdometry>,
    travel: (f64, f64),
    records: Vec<StepRecord>,
    /// Range readings that were NaN or infinite (invalid beams), over the run.
    non_finite_ranges: u64,
    /// What the truth says about each map feature (simulated sources), for the pairing
    /// checks.
    truth: TruthTracker,
}

impl std::fmt::Debug for Slam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slam")
            .field("estimator", &self.config.estimator.name())
            .field("associator", &self.associator.name())
            .field("steps", &self.records.len())
            .finish_non_exhaustive()
    }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// Minimum overlap (m) along the true wall of a new feature with an existing feature of the
/// same wall line for the new feature to count as a missed pairing.
const MISSED_OVERLAP: f64 = 0.2;

/// The true wall line of each map feature and the part of it (an interval along the line,
/// from the observations placed with the reference pose) the feature has covered.
#[derive(Debug, Default)]
struct TruthTracker {
    /// Per wall line: an origin and a direction for its coordinate.
    lines: HashMap<u64, (Vector2<f64>, Vector2<f64>)>,
    /// Per feature: its wall line and covered interval (if the reference was known).
    features: HashMap<FeatureId, (u64, Option<(f64, f64)>)>,
    /// Features counted as missed pairings when they were added.
    missed: std::collections::HashSet<FeatureId>,
}

impl TruthTracker {
    /// The interval a labelled observation covers on its true wall line.
    fn interval(
        &mut self,
        obs: &Observation,
        label: u64,
        truth: Option<Pose2>,
    ) -> Option<(f64, f64)> {
        let truth = truth?;
        let seen = obs.segment_geometry()?;
        let [a, b] = seen.endpoints().map(|p| truth.transform_point(&p));
        let (origin, dir) = *self.lines.entry(label).or_insert_with(|| {
            let d = b - a;
            (a, if d.norm() > 0.0 { d / d.norm() } else { Vector2::new(1.0, 0.0) })
        });
        let (ta, tb) = (dir.dot(&(a - origin)), dir.dot(&(b - origin)));
        Some((ta.min(tb), ta.max(tb)))
    }

    /// Counts the pairings with a feature of another wall line (fusions of features
    /// included), the new features that overlap an existing feature of their own wall line by
    /// [`MISSED_OVERLAP`], and the fusions that recover such a miss; then records the new
    /// features and grows the paired ones.
    fn check(
        &mut self,
        observations: &[Observation],
        report: &UpdateReport,
        truth: Option<Pose2>,
    ) -> (usize, usize, usize) {
        let (mut mismatched, mut missed, mut recovered) = (0, 0, 0);
        for &(i, f) in &report.paired {
            let Some(label) = observations[i].id else { continue };
            let seen = self.interval(&observations[i], label, truth);
            match self.features.get_mut(&f) {
                Some((l, _)) if *l != label => mismatched += 1,
                Some((_, covered)) => {
                    if let Some((a, b)) = seen {
                        *covered = Some(covered.map_or((a, b), |(c, d)| (c.min(a), d.max(b))));
                    }
                }
                None => {}
            }
        }
        let mut added = Vec::new();
        for &(i, f) in &report.added {
            let Some(label) = observations[i].id else { continue };
            let seen = self.interval(&observations[i], label, truth);
            if let Some((a, b)) = seen
                && self.features.values().any(|(l, c)| {
                    *l == label && c.is_some_and(|(c, d)| b.min(d) - a.max(c) >= MISSED_OVERLAP)
                })
            {
                missed += 1;
                self.missed.insert(f);
            }
            added.push((f, (label, seen)));
        }
        self.features.extend(added);
        for (merged, into) in &report.fused {
            let (Some((a, covered)), Some((b, _))) =
                (self.features.get(merged).copied(), self.features.get(into))
            else {
                continue;
            };
            if a == *b {
                if self.missed.remove(merged) {
                    recovered += 1;
                }
                if let (Some((c, d)), Some((_, into_covered))) =
                    (covered, self.features.get_mut(into))
                {
                    *into_covered =
                        Some(into_covered.map_or((c, d), |(e, f)| (e.min(c), f.max(d))));
                }
            } else {
                mismatched += 1;
            }
        }
        (mismatched, missed, recovered)
    }
}

/// The most common wall label among the beams of each extracted segment (at least half of
/// its beams), or `None`.
fn observation_labels(extraction: &Extraction, beam_labels: &[Option<u64>]) -> Vec<Option<u64>> {
    let n = extraction.segments.len();
    let mut counts: Vec<HashMap<u64, usize>> = vec![HashMap::new(); n];
    let mut totals = vec![0usize; n];
    for (beam, label) in extraction.diagnostics.labels.iter().enumerate() {
        if let BeamLabel::Segment(k) = label
            && *k < n
        {
            totals[*k] += 1;
            if let Some(Some(l)) = beam_labels.get(beam) {
                *counts[*k].entry(*l).or_insert(0) += 1;
            }
        }
    }
    counts
        .iter()
        .zip(&totals)
        .map(|(c, &total)| {
            // Deterministic: the largest count, ties to the smaller label.
            let best = c.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))?;
            (2 * best.1 >= total && total > 0).then_some(*best.0)
        })
        .collect()
}

impl Slam {
    /// A loop for `config`, validated, with the built-in estimators
    /// ([`Registry::builtin`]); the estimator is built at the first scan, at the odometry
    /// pose of that scan.
    ///
    /// # Errors
    /// The configuration's errors ([`RunConfig::validate`]), and the estimator's.
    pub fn new(config: RunConfig) -> Result<Self, PipelineError> {
        Self::with_registry(config, Registry::builtin())
    }

    /// A loop for `config` whose estimator is resolved against `registry` (the built-ins
    /// and whatever a downstream crate registered).
    ///
    /// # Errors
    /// The configuration's errors ([`RunConfig::validate_with`]), and the estimator's.
    pub fn with_registry(config: RunConfig, registry: Registry) -> Result<Self, PipelineError> {
        config.validate_with(&registry)?;
        let associator = config.association.build()?;
        // Fail now, not at the first scan, for an estimator that cannot be built.
        registry
            .build(&config.estimator, &Gaussian { mean: Pose2::IDENTITY, cov: Matrix3::zeros() })?;
        let extractor = config.extraction.config.map(Extractor::new).transpose()?;
        let odometry = &config.odometry;
        let front_end = match odometry.increments {
            IncrementSource::Wheel => None,
            source => Some(
                ScanOdometry::new(source, odometry.front_end, odometry.noise)
                    .map_err(crate::config::front_end_error)?,
            ),
        };
        Ok(Self {
            config,
            registry,
            associator,
            extractor,
            estimator: None,
            front_end,
            travel: (0.0, 0.0),
            records: Vec::new(),
            non_finite_ranges: 0,
            truth: TruthTracker::default(),
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &RunConfig {
        &self.config
    }

    /// The estimator, once the first scan has created it.
    #[must_use]
    pub fn estimator(&self) -> Option<&dyn Estimator> {
        self.estimator.as_deref()
    }

    /// The records of the steps so far.
    #[must_use]
    pub fn records(&self) -> &[StepRecord] {
        &self.records
    }

    /// One step: predict with the step's increment, then (if the robot moved enough)
    /// extract, associate and update. Calls `hooks` with the result.
    ///
    /// # Errors
    /// [`PipelineError::Step`] wrapping the estimator's error; [`PipelineError::Hook`] when a
    /// hook fails.
    pub fn step(
        &mut self,
        step: &ScanStep,
        info: &SourceInfo,
        hooks: &mut [&mut dyn StepHook],
    ) -> Result<(), PipelineError> {
        let index = self.records.len();
        let timestamp = step.scan.scan.timestamp;
        let wrap = |error: PipelineError| PipelineError::Step {
            step: index,
            timestamp,
            error: Box::new(error),
        };
        let (record, observations, report) = self.process(step).map_err(wrap)?;
        self.records.push(record);
        let (Some(record), Some(estimator)) = (self.records.last(), self.estimator.as_deref())
        else {
            return Ok(());
        };
        let view = StepView {
            record,
            scan: &step.scan,
            observations: &observations,
            report: report.as_ref(),
            estimator,
            info,
        };
        for hook in hooks.iter_mut() {
            hook.on_step(&view)
                .map_err(|why| PipelineError::Hook { hook: hook.name().to_string(), why })?;
        }
        Ok(())
    }

    fn count_non_finite(&mut self, step: &ScanStep) {
        let n = step.scan.scan.ranges.iter().filter(|r| !r.is_finite()).count();
        self.non_finite_ranges += n as u64;
    }

    #[allow(clippy::type_complexity)] // reason: a private triple, named at its one use
    fn process(
        &mut self,
        step: &ScanStep,
    ) -> Result<(StepRecord, Vec<Observation>, Option<UpdateReport>), PipelineError> {
        let start = Instant::now();
        let scan = &step.scan;
        let first = self.estimator.is_none();
        let t_predict = Instant::now();
        if first {
            let [sx, sy, st] = self.config.initial_std;
            let initial = Gaussian::new(
                step.odometry_pose.unwrap_or(Pose2::IDENTITY),
                Matrix3::from_diagonal(&[sx * sx, sy * sy, st * st].into()),
            )
            .map_err(|e| PipelineError::Config {
                what: "initial pose",
                value: e.to_string(),
                why: "the odometry pose at the first scan must be finite",
            })?;
            self.estimator = Some(self.registry.build(&self.config.estimator, &initial)?);
        }
        let Some(estimator) = self.estimator.as_deref_mut() else {
            return Err(PipelineError::Config {
                what: "estimator",
                value: self.config.estimator.name().into(),
                why: "could not be built",
            });
        };
        let t_front_end = Instant::now();
        let (increment, front_end) = match &mut self.front_end {
            // Ready-made observations (rb-logs) have no scan to match.
            Some(fe) if scan.observations.is_none() => {
                let wheel = step.increment.map(|i| (i.mean, i.cov));
                let s = fe.step(&scan.scan, wheel).map_err(|e| PipelineError::Source {
                    source_name: "scan matching".into(),
                    why: e.to_string(),
                })?;
                let increment = s.increment.map(|(mean, cov)| match step.increment {
                    Some(wheel) => Increment { mean, cov, ..wheel },
                    None => Increment {
                        mean,
                        cov,
                        messages: 0,
                        distance: mean.x.hypot(mean.y),
                        rotation: mean.theta.abs(),
                    },
                });
                (increment, Some(s.status))
            }
            _ => (step.increment, None),
        };
        let front_end_ms = if front_end.is_some() { ms(t_front_end) } else { 0.0 };
        if let Some(inc) = &increment {
            estimator.predict(&inc.mean, &inc.cov)?;
            self.travel.0 += inc.distance;
            self.travel.1 += inc.rotation;
        }
        let predict_ms = ms(t_predict);
        let policy = self.config.update;
        let update =
            first || self.travel.0 >= policy.min_distance || self.travel.1 >= policy.min_rotation;
        let (mut extract_ms, mut update_ms) = (0.0, 0.0);
        let mut observations = Vec::new();
        let mut report = None;
        let (mut labelled, mut mismatched, mut missed, mut recovered) = (0, 0, 0, 0);
        if update {
            self.travel = (0.0, 0.0);
            let t_extract = Instant::now();
            if let Some(ready) = &scan.observations {
                // Ready-made observations (rb-logs): nothing to extract.
                observations.clone_from(ready);
            } else {
                if self.extractor.is_none() {
                    let config = self.config.extraction.resolve(scan.scan.len());
                    self.extractor = Some(Extractor::new(config)?);
                }
                let Some(extractor) = &self.extractor else {
                    return Err(PipelineError::Config {
                        what: "extraction",
                        value: scan.scan.len().to_string(),
                        why: "no extractor for this beam count",
                    });
                };
                let extraction = extractor.extract(&scan.scan);
                observations = extraction.observations();
                if let Some(beams) = &scan.beam_labels {
                    for (obs, label) in
                        observations.iter_mut().zip(observation_labels(&extraction, beams))
                    {
                        obs.id = label;
                    }
                }
            }
            extract_ms = ms(t_extract);
            let t_update = Instant::now();
            let r = estimator.update(&observations, self.associator.as_ref())?;
            update_ms = ms(t_update);
            if scan.beam_labels.is_some() || scan.observations.is_some() {
                labelled = observations.iter().filter(|o| o.id.is_some()).count();
                (mismatched, missed, recovered) =
                    self.truth.check(&observations, &r, scan.reference);
            }
            report = Some(r);
        }
        let robot = estimator.robot();
        let nees = scan.reference.and_then(|truth| pose_nees(&robot, &truth).ok());
        let record = StepRecord {
            index: self.records.len(),
            timestamp: scan.scan.timestamp,
            updated: update,
            observations: observations.len(),
            paired: report.as_ref().map_or(0, |r| r.paired.len()),
            added: report.as_ref().map_or(0, |r| r.added.len()),
            nis: report.as_ref().map_or(0.0, |r| r.nis),
            nis_dof: report.as_ref().map_or(0, |r| r.nis_dof),
            features: estimator.num_features(),
            state_dim: estimator.state_dim(),
            robot: robot.mean,
            robot_cov: robot.cov,
            odometry_pose: step.odometry_pose,
            increment: increment.map(|i| i.mean),
            front_end,
            reference: scan.reference,
            nees,
            labelled,
            mismatched,
            missed,
            fused: report.as_ref().map_or(0, |r| r.fused.len()),
            recovered,
            predict_ms,
            front_end_ms,
            extract_ms,
            update_ms,
            step_ms: ms(start),
        };
        Ok((record, observations, report))
    }

    /// Runs the loop over `source` to its end (or `options.max_scans`), calling `hooks` after
    /// every step. Nothing a run meets on the way loses what it computed: a step that fails
    /// (bad source data, an estimator error), a hook that fails (a recording that runs out of
    /// disk) or a hook that asks to stop ([`StepHook::stop_requested`], e.g. on Ctrl-C) ends
    /// the run with [`RunResult::stopped`] saying where and why, and the records up to it.
    /// The estimator's [`finish`](Estimator::finish) runs at the end of the source and after
    /// a requested stop, not after a failure.
    ///
    /// # Errors
    /// [`PipelineError::Config`] for a bad odometry noise model.
    pub fn run(
        &mut self,
        source: Source,
        options: &RunOptions,
        hooks: &mut [&mut dyn StepHook],
    ) -> Result<RunResult, PipelineError> {
        let start = Instant::now();
        let info = source.info().clone();
        let mut integrator = OdometryIntegrator::new(
            self.config.odometry.noise,
            info.odometry != crate::source::OdometryOrigin::None,
            info.name.clone(),
        )?;
        let limit = options.max_scans.unwrap_or(usize::MAX);
        let mut ready: VecDeque<ScanStep> = VecDeque::new();
        let mut stopped = None;
        let mut source = source;
        let mut ended = false;
        let stop = |kind, step, timestamp, error: String, error_kind: String| {
            Some(StopReason { kind, step, timestamp, error, error_kind })
        };
        'run: while self.records.len() < limit {
            while let Some(step) = ready.pop_front() {
                if self.records.len() >= limit {
                    break 'run;
                }
                let t = Some(step.scan.scan.timestamp);
                if let Some(why) = hooks.iter().find_map(|h| h.stop_requested()) {
                    stopped =
                        stop(StopKind::Requested, self.records.len(), t, why, "requested".into());
                    break 'run;
                }
                self.count_non_finite(&step);
                match self.step(&step, &info, hooks) {
                    Ok(()) => {}
                    Err(e @ PipelineError::Hook { .. }) => {
                        // The step itself is recorded; the hook's output ends with the step
                        // before.
                        let (step, error) = (self.records.len() - 1, e.to_string());
                        stopped = stop(StopKind::Hook, step, t, error, e.kind());
                        break 'run;
                    }
                    Err(e) => {
                        stopped =
                            stop(StopKind::Step, self.records.len(), t, e.to_string(), e.kind());
                        break 'run;
                    }
                }
            }
            if ended {
                break;
            }
            match source.next() {
                Some(Ok(SourceEvent::Odometry(o))) => {
                    if let Err(e) = integrator.push_odometry(&o, &mut ready) {
                        stopped = stop(
                            StopKind::Odometry,
                            self.records.len(),
                            Some(o.timestamp),
                            e.to_string(),
                            e.kind(),
                        );
                        break;
                    }
                }
                Some(Ok(SourceEvent::Scan(s))) => integrator.push_scan(s, &mut ready),
                Some(Err(e)) => {
                    stopped =
                        stop(StopKind::Source, self.records.len(), None, e.to_string(), e.kind());
                    break;
                }
                None => {
                    integrator.finish(&mut ready);
                    ended = true;
                }
            }
        }
        let finishes = stopped.as_ref().is_none_or(|s: &StopReason| s.kind == StopKind::Requested);
        if finishes && let Some(e) = self.estimator.as_deref_mut() {
            let last_step = self.records.len().saturating_sub(1);
            match e.finish(self.associator.as_ref()) {
                Ok(report) => {
                    let view = FinishView { last_step, report: &report, estimator: &*e };
                    for hook in hooks.iter_mut() {
                        if let Err(why) = hook.on_finish(&view) {
                            let error = format!("hook `{}` at the finish: {why}", hook.name());
                            stopped = stop(StopKind::Hook, last_step, None, error, "hook".into());
                            break;
                        }
                    }
                }
                Err(err) => {
                    let (error, kind) =
                        (format!("estimator finish: {err}"), format!("estimator/{}", err.kind()));
                    stopped = stop(StopKind::Finish, self.records.len(), None, error, kind);
                }
            }
        }
        let estimator = self.estimator.as_deref();
        Ok(RunResult {
            info,
            estimator: self.config.estimator.name().to_string(),
            associator: self.associator.name().to_string(),
            records: self.records.clone(),
            final_robot: estimator.map(|e| e.robot().mean),
            features: estimator.map(|e| e.features()).unwrap_or_default(),
            state_dim: estimator.map_or(0, |e| e.state_dim()),
            health: estimator.map(CovarianceHealth::of_estimator),
            stopped,
            non_finite_ranges: self.non_finite_ranges,
            odometry: integrator.stats(),
            front_end: self.front_end.as_ref().map(ScanOdometry::stats),
            extraction: self.extractor.as_ref().map(|e| *e.config()),
            wall_s: start.elapsed().as_secs_f64(),
        })
    }
}
