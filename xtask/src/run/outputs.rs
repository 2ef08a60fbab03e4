//! Running a prepared source and writing every output of a run: the MCAP recording and the
//! progress bar as step hooks, then the trajectories, the map, the step table, the
//! configuration, the pictures and `summary.json`.

use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, anyhow};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nalgebra::{Matrix2, Vector2};
use segslam_estimators::MapFeature;
use segslam_eval::StampedPose;
use segslam_geometry::{FeatureKind, Odometry, OdometryReading, Pose2};
use segslam_io::map::{MapSnapshot, MapSvg, SvgStyle};
use segslam_io::mcap::{RecorderConfig, RunRecorder};
use segslam_io::ros2::Ros2Recorder;
use segslam_io::tum::write_tum;
use segslam_pipeline::summary::{estimated_trajectory, odometry_trajectory, reference_trajectory};
use segslam_pipeline::{
    RunConfig, RunOptions, RunResult, RunSummary, Slam, StepHook, StepRecord, StepView,
    map_snapshot,
};
use serde::Serialize;

use super::prepare::Prepared;
use crate::mapplot::{Labels, MapPicture};
use crate::report::{Provenance, provenance, write_json};

/// What a recording of a run takes at each step: the MCAP recording (`run.mcap`) and the
/// ROS 2 bag (`--ros2-out`) are both driven by [`RecordingHook`].
trait Recording {
    fn scan(&mut self, scan: &segslam_geometry::LaserScan) -> Result<(), segslam_io::IoError>;
    fn odometry(&mut self, t: f64, pose: &Pose2) -> Result<(), segslam_io::IoError>;
    fn estimate(
        &mut self,
        t: f64,
        pose: &Pose2,
        cov: &nalgebra::Matrix3<f64>,
    ) -> Result<(), segslam_io::IoError>;
    /// The reference pose, if the recording keeps one.
    fn reference(&mut self, t: f64, pose: &Pose2) -> Result<(), segslam_io::IoError>;
    fn map(&mut self, map: &MapSnapshot) -> Result<(), segslam_io::IoError>;
}

impl Recording for RunRecorder<BufWriter<File>> {
    fn scan(&mut self, scan: &segslam_geometry::LaserScan) -> Result<(), segslam_io::IoError> {
        RunRecorder::scan(self, scan)
    }
    fn odometry(&mut self, t: f64, pose: &Pose2) -> Result<(), segslam_io::IoError> {
        RunRecorder::odometry(
            self,
            &Odometry { timestamp: t, reading: OdometryReading::Pose(*pose) },
        )
    }
    fn estimate(
        &mut self,
        t: f64,
        pose: &Pose2,
        cov: &nalgebra::Matrix3<f64>,
    ) -> Result<(), segslam_io::IoError> {
        RunRecorder::estimate(self, t, pose, Some(cov))
    }
    fn reference(&mut self, t: f64, pose: &Pose2) -> Result<(), segslam_io::IoError> {
        RunRecorder::reference(self, t, pose)
    }
    fn map(&mut self, map: &MapSnapshot) -> Result<(), segslam_io::IoError> {
        RunRecorder::map(self, map)
    }
}

impl Recording for Ros2Recorder {
    fn scan(&mut self, scan: &segslam_geometry::LaserScan) -> Result<(), segslam_io::IoError> {
        Ros2Recorder::scan(self, scan)
    }
    fn odometry(&mut self, t: f64, pose: &Pose2) -> Result<(), segslam_io::IoError> {
        Ros2Recorder::odometry(self, t, pose)
    }
    fn estimate(
        &mut self,
        t: f64,
        pose: &Pose2,
        cov: &nalgebra::Matrix3<f64>,
    ) -> Result<(), segslam_io::IoError> {
        Ros2Recorder::estimate(self, t, pose, cov)
    }
    fn reference(&mut self, _t: f64, _pose: &Pose2) -> Result<(), segslam_io::IoError> {
        Ok(())
    }
    fn map(&mut self, map: &MapSnapshot) -> Result<(), segslam_io::IoError> {
        Ros2Recorder::map(self, map)
    }
}

/// Records a run step by step: scans, odometry, estimates, reference, map snapshots every
/// `map_every` steps (the final map and, for the bag, the path are added after the run).
struct RecordingHook<R> {
    recorder: R,
    map_every: usize,
    name: &'static str,
}

impl<R: Recording> StepHook for RecordingHook<R> {
    fn name(&self) -> &str {
        self.name
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        let r = view.record;
        let rec = &mut self.recorder;
        // A source of ready-made observations (rb-logs) has no beams to record.
        if !view.scan.scan.is_empty() {
            rec.scan(&view.scan.scan).map_err(|e| with_sources(&e))?;
        }
        if let Some(p) = r.odometry_pose {
            rec.odometry(r.timestamp, &p).map_err(|e| with_sources(&e))?;
        }
        rec.estimate(r.timestamp, &r.robot, &r.robot_cov).map_err(|e| with_sources(&e))?;
        if let Some(p) = r.reference {
            rec.reference(r.timestamp, &p).map_err(|e| with_sources(&e))?;
        }
        if self.map_every > 0 && r.index.is_multiple_of(self.map_every) {
            let map = map_snapshot(&view.estimator.features(), r.timestamp)
                .map_err(|e| with_sources(&e))?;
            rec.map(&map).map_err(|e| with_sources(&e))?;
        }
        Ok(())
    }
}

/// An error with the errors under it (an MCAP write error says only "I/O error"; the
/// operating system's "No space left on device" is its source).
fn with_sources(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(inner) = source {
        let t = inner.to_string();
        if !s.contains(&t) {
            s = format!("{s}: {t}");
        }
        source = inner.source();
    }
    s
}

/// The progress bar: scans per second, features.
struct Progress {
    bar: ProgressBar,
}

impl StepHook for Progress {
    fn name(&self) -> &str {
        "progress"
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        self.bar.inc(1);
        if view.record.index.is_multiple_of(10) {
            self.bar.set_message(format!(
                "{} features, state {}",
                view.record.features, view.record.state_dim
            ));
        }
        Ok(())
    }
}

/// What to write.
#[derive(Debug, Clone)]
pub(crate) struct Outputs {
    pub(crate) mcap: bool,
    /// A ROS 2 bag of the run (`segslam_io::ros2::record`) into this new folder.
    pub(crate) ros2_out: Option<PathBuf>,
    pub(crate) plots: bool,
    pub(crate) progress: bool,
    pub(crate) map_every: usize,
    pub(crate) max_scans: Option<usize>,
    /// Stop cleanly on Ctrl-C ([`install_interrupt_handler`] must have run).
    pub(crate) interruptible: bool,
}

/// `summary.json`: the run summary, with what it ran and where.
#[derive(Debug, Serialize)]
struct SummaryFile<'a> {
    #[serde(flatten)]
    summary: &'a RunSummary,
    seed: Option<u64>,
    notes: &'a [String],
    outputs: Vec<String>,
    /// Outputs that could not be written, with why.
    output_errors: &'a [OutputError],
    config: &'a RunConfig,
    provenance: Provenance,
}

/// One estimated point landmark in `landmarks.json`.
#[derive(Debug, Clone, Serialize)]
struct LandmarkOut {
    label: Option<u64>,
    x: f64,
    y: f64,
    /// World-frame `(x, y)` covariance.
    cov: [[f64; 2]; 2],
    /// The true position, when the source has it.
    truth: Option<[f64; 2]>,
}

/// A finished run: its summary and where its files are.
pub(crate) struct Finished {
    pub(crate) summary: RunSummary,
    pub(crate) out: PathBuf,
    pub(crate) files: Vec<String>,
    /// Outputs that could not be written.
    pub(crate) output_errors: Vec<OutputError>,
    /// One record per scan.
    pub(crate) records: Vec<StepRecord>,
    /// The robot's estimate after the estimator's `finish()`.
    pub(crate) final_robot: Option<Pose2>,
}

fn poses(t: &[StampedPose]) -> Vec<Pose2> {
    t.iter().map(|p| p.pose).collect()
}

fn steps_csv(records: &[StepRecord]) -> String {
    let mut s = String::from(
        "index,timestamp,updated,observations,paired,added,features,state_dim,x,y,theta,\
         var_x,var_y,var_theta,odom_x,odom_y,odom_theta,ref_x,ref_y,ref_theta,nees,nis,nis_dof,\
         labelled,mismatched,missed,predict_ms,extract_ms,update_ms,step_ms,front_end_ms\n",
    );
    let pose = |p: Option<Pose2>| match p {
        Some(p) => format!("{},{},{}", p.x, p.y, p.theta),
        None => ",,".into(),
    };
    for r in records {
        let fields = [
            r.index.to_string(),
            format!("{:.6}", r.timestamp),
            u8::from(r.updated).to_string(),
            r.observations.to_string(),
            r.paired.to_string(),
            r.added.to_string(),
            r.features.to_string(),
            r.state_dim.to_string(),
            pose(Some(r.robot)),
            format!(
                "{:e},{:e},{:e}",
                r.robot_cov[(0, 0)],
                r.robot_cov[(1, 1)],
                r.robot_cov[(2, 2)]
            ),
            pose(r.odometry_pose),
            pose(r.reference),
            r.nees.map_or(String::new(), |v| format!("{v:.4}")),
            format!("{:.4}", r.nis),
            r.nis_dof.to_string(),
            format!("{},{},{}", r.labelled, r.mismatched, r.missed),
            format!(
                "{:.4},{:.4},{:.4},{:.4},{:.4}",
                r.predict_ms, r.extract_ms, r.update_ms, r.step_ms, r.front_end_ms
            ),
        ];
        s += &fields.join(",");
        s.push('\n');
    }
    s
}

fn is_point(f: &MapFeature) -> bool {
    matches!(f.kind, FeatureKind::Point | FeatureKind::OrientedPoint)
}

/// The point features of a map, with their world `(x, y)` covariances and, where the
/// source knows them, the true positions.
fn landmarks(features: &[MapFeature], truth: &[(u64, Vector2<f64>)]) -> Vec<LandmarkOut> {
    features
        .iter()
        .filter(|f| is_point(f))
        .map(|f| {
            let c = f.world_covariance();
            let truth = f
                .label
                .and_then(|l| truth.iter().find(|(id, _)| *id == l))
                .map(|(_, p)| [p.x, p.y]);
            LandmarkOut {
                label: f.label,
                x: f.world_from_feature.x,
                y: f.world_from_feature.y,
                cov: [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
                truth,
            }
        })
        .collect()
}

/// Set by the Ctrl-C handler of [`install_interrupt_handler`].
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C (SIGINT) handler, once per process: the first Ctrl-C asks the run to
/// stop after the step under way and to write everything it has; a second one aborts at once
/// (exit status 130).
pub(crate) fn install_interrupt_handler() -> Result<()> {
    static INSTALLED: OnceLock<Result<(), String>> = OnceLock::new();
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| {
                if INTERRUPTED.swap(true, Ordering::SeqCst) {
                    eprintln!("second interrupt: aborting without writing");
                    std::process::exit(130);
                }
                eprintln!(
                    "interrupt: stopping after this step and writing what the run has \
                     (Ctrl-C again to abort)"
                );
            })
            .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(|e| anyhow!("installing the Ctrl-C handler: {e}"))
}

/// Asks the run to stop once Ctrl-C was pressed.
struct Interrupt;

impl StepHook for Interrupt {
    fn name(&self) -> &str {
        "interrupt"
    }

    fn on_step(&mut self, _view: &StepView<'_>) -> Result<(), String> {
        Ok(())
    }

    fn stop_requested(&self) -> Option<String> {
        INTERRUPTED.load(Ordering::SeqCst).then(|| "interrupted (SIGINT, Ctrl-C)".to_string())
    }
}

/// An output that could not be written, in `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct OutputError {
    /// The file.
    pub(crate) file: String,
    /// Why, printed.
    pub(crate) error: String,
}

/// The files written so far and the ones that failed: one failing output (a full disk, a
/// bad path) does not stop the others.
#[derive(Default)]
struct Written {
    files: Vec<String>,
    failed: Vec<OutputError>,
}

impl Written {
    fn attempt(&mut self, file: &str, result: Result<()>) {
        match result {
            Ok(()) => self.files.push(file.to_string()),
            Err(e) => {
                self.failed.push(OutputError { file: file.to_string(), error: format!("{e:#}") })
            }
        }
    }
}

/// Runs a prepared source and writes every output into `out`.
pub(crate) fn execute(prepared: Prepared, outputs: Outputs, out: &Path) -> Result<Finished> {
    execute_with(prepared, outputs, out, &mut [])
}

/// [`execute`] with more hooks, called after the progress bar and the recorder.
///
/// Whatever stops the run (a bad record, an estimator error, a recording that runs out of
/// disk, Ctrl-C) the outputs are written for the steps done: `trajectory.tum` and `steps.csv`
/// up to the last completed step, `run.mcap` finished properly, and `summary.json` saying
/// where and why the run stopped and which outputs, if any, could not be written.
///
/// # Errors
/// A bad configuration, an output folder that cannot be made, or a `summary.json` that
/// cannot be written.
pub(crate) fn execute_with(
    prepared: Prepared,
    outputs: Outputs,
    out: &Path,
    extra: &mut [&mut dyn StepHook],
) -> Result<Finished> {
    let Prepared { source, config, registry, relations, walls, landmarks: truth, seed, notes } =
        prepared;
    let mut slam = Slam::with_registry(config.clone(), registry)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let info = source.info().clone();
    let mut written = Written::default();

    let total =
        outputs.max_scans.map_or(info.num_scans, |m| Some(info.num_scans.map_or(m, |n| n.min(m))));
    let bar = match (outputs.progress, total) {
        (false, _) => ProgressBar::hidden(),
        (true, Some(n)) => {
            ProgressBar::with_draw_target(Some(n as u64), ProgressDrawTarget::stderr())
        }
        (true, None) => ProgressBar::new_spinner(),
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} scans, {per_sec}, eta {eta} | {msg}",
        )
        .map_err(|e| anyhow!("progress template: {e}"))?,
    );
    let mut progress = Progress { bar: bar.clone() };
    let mcap_path = out.join("run.mcap");
    let mut mcap = None;
    if outputs.mcap {
        match RunRecorder::create(&mcap_path, RecorderConfig::default()) {
            Ok(recorder) => {
                mcap = Some(RecordingHook {
                    recorder,
                    map_every: outputs.map_every,
                    name: "run.mcap",
                });
            }
            Err(e) => written.attempt("run.mcap", Err(e.into())),
        }
    }
    let mut ros2 = None;
    let ros2_name = outputs.ros2_out.as_ref().map(|p| p.display().to_string());
    if let (Some(path), Some(name)) = (&outputs.ros2_out, &ros2_name) {
        match Ros2Recorder::create(path) {
            Ok(recorder) => {
                ros2 = Some(RecordingHook {
                    recorder,
                    map_every: outputs.map_every,
                    name: "ROS 2 bag",
                });
            }
            Err(e) => written.attempt(name, Err(e.into())),
        }
    }
    let mut interrupt = Interrupt;
    let options = RunOptions { max_scans: outputs.max_scans };
    let result = {
        let mut hooks: Vec<&mut dyn StepHook> = vec![&mut progress];
        if outputs.interruptible {
            hooks.push(&mut interrupt);
        }
        if let Some(m) = mcap.as_mut() {
            hooks.push(m);
        }
        if let Some(r) = ros2.as_mut() {
            hooks.push(r);
        }
        for h in extra.iter_mut() {
            hooks.push(&mut **h);
        }
        slam.run(source, &options, &mut hooks)?
    };
    bar.finish_and_clear();
    let records = &result.records;
    let t_end = records.last().map_or(0.0, |r| r.timestamp);
    let map = map_snapshot(&result.features, t_end);

    if let Some(mut m) = mcap {
        let finish = || -> Result<()> {
            if let Ok(map) = &map {
                m.recorder.map(map)?;
            }
            m.recorder.finish()?;
            Ok(())
        };
        written.attempt("run.mcap", finish());
    }
    let estimate = estimated_trajectory(records);
    if let (Some(mut r), Some(name)) = (ros2, &ros2_name) {
        let finish = || -> Result<()> {
            if let Ok(map) = &map {
                r.recorder.map(map)?;
            }
            r.recorder.path(&estimate)?;
            r.recorder.finish()?;
            Ok(())
        };
        written.attempt(name, finish());
    }
    let odometry = odometry_trajectory(records);
    let reference = reference_trajectory(records);
    written.attempt(
        "trajectory.tum",
        write_tum(out.join("trajectory.tum"), &estimate).map_err(Into::into),
    );
    if !odometry.is_empty() {
        written.attempt(
            "odometry.tum",
            write_tum(out.join("odometry.tum"), &odometry).map_err(Into::into),
        );
    }
    if !reference.is_empty() {
        written.attempt(
            "reference.tum",
            write_tum(out.join("reference.tum"), &reference).map_err(Into::into),
        );
    }
    let points = landmarks(&result.features, &truth);
    let segments = map.as_ref().is_ok_and(|m| !m.segments.is_empty());
    // Segments go to map.json (io's map format); point landmarks to landmarks.json.
    if segments || points.is_empty() {
        let json = match &map {
            Ok(m) => m.write_json(out.join("map.json")).map_err(Into::into),
            Err(e) => Err(anyhow!("the final map: {e}")),
        };
        written.attempt("map.json", json);
    }
    if !points.is_empty() {
        written.attempt("landmarks.json", write_json(&out.join("landmarks.json"), &points));
    }
    written.attempt(
        "steps.csv",
        std::fs::write(out.join("steps.csv"), steps_csv(records))
            .with_context(|| format!("writing {}", out.join("steps.csv").display())),
    );
    let toml = config.to_toml().map_err(Into::into).and_then(|t| {
        std::fs::write(out.join("config.toml"), t)
            .with_context(|| format!("writing {}", out.join("config.toml").display()))
    });
    written.attempt("config.toml", toml);

    let summary = RunSummary::new(&result, relations.as_deref())?;
    if outputs.plots
        && let Ok(map) = &map
    {
        let est = poses(&estimate);
        let odo = poses(&odometry);
        let refp = poses(&reference);
        if segments || points.is_empty() {
            let svg = MapSvg::new(map, SvgStyle::default())
                .trajectory("odometry", "#e69f00", &odo)
                .trajectory("reference", "#009e73", &refp)
                .trajectory("estimate", "#0072b2", &est)
                .write(out.join("map.svg"));
            written.attempt("map.svg", svg.map_err(Into::into));
        }
        let scene = Scene { map, walls, points: &points, truth: &truth };
        let png = picture(&summary, &result, &scene, est, odo, refp)
            .write_png(&out.join("map.png"), 1400);
        written.attempt("map.png", png);
    }
    let Written { mut files, failed } = written;
    files.push("summary.json".into());
    for f in &failed {
        eprintln!("could not write {}: {}", out.join(&f.file).display(), f.error);
    }
    let file = SummaryFile {
        summary: &summary,
        seed,
        notes: &notes,
        outputs: files.clone(),
        output_errors: &failed,
        config: &config,
        provenance: provenance("cargo xtask run"),
    };
    write_json(&out.join("summary.json"), &file)?;
    Ok(Finished {
        summary,
        out: out.to_path_buf(),
        files,
        output_errors: failed,
        records: result.records,
        final_robot: result.final_robot,
    })
}

/// What the picture draws besides the trajectories.
struct Scene<'a> {
    map: &'a MapSnapshot,
    walls: Vec<[Vector2<f64>; 2]>,
    points: &'a [LandmarkOut],
    truth: &'a [(u64, Vector2<f64>)],
}

fn picture(
    summary: &RunSummary,
    result: &RunResult,
    scene: &Scene<'_>,
    estimate: Vec<Pose2>,
    odometry: Vec<Pose2>,
    reference: Vec<Pose2>,
) -> MapPicture {
    let records = &result.records;
    let mut sub = format!(
        "{} scans, {} features, state {}, {:.1} s wall ({:.1}x real time)",
        summary.scans, summary.features, summary.state_dim, summary.wall_s, summary.realtime_factor
    );
    if let Some(a) = summary.ate_rmse {
        let _ = write!(
            sub,
            "; ATE {a:.3} m (odometry {:.3} m)",
            summary.odometry_ate_rmse.unwrap_or(f64::NAN)
        );
    }
    if let Some(n) = summary.anees {
        let _ = write!(sub, "; ANEES {n:.2}");
    }
    if let Some(r) = &summary.relations {
        let _ = write!(sub, "; relations {:.3} m, {:.2}°", r.trans_mean, r.rot_mean_deg);
    }
    let title = format!("{}: {} + {}", summary.dataset, summary.estimator, summary.associator);
    if !scene.points.is_empty() {
        // Point landmarks: their 3σ ellipses, the true landmarks as grey crosses.
        let d = 0.15;
        let walls = scene
            .truth
            .iter()
            .flat_map(|(_, p)| {
                [
                    [p + Vector2::new(-d, 0.0), p + Vector2::new(d, 0.0)],
                    [p + Vector2::new(0.0, -d), p + Vector2::new(0.0, d)],
                ]
            })
            .collect();
        let ellipses = scene
            .points
            .iter()
            .map(|l| {
                let c = Matrix2::new(l.cov[0][0], l.cov[0][1], l.cov[1][0], l.cov[1][1]);
                (Vector2::new(l.x, l.y), c)
            })
            .collect();
        return MapPicture {
            title,
            subtitle: sub,
            segments: Vec::new(),
            walls,
            estimate,
            odometry,
            reference,
            ellipses,
            sigma: 3.0,
            labels: Labels::LANDMARKS,
        };
    }
    // Ellipses at 12 poses spread over the run (the last one included).
    let n = records.len();
    let ellipses = (1..=12)
        .filter_map(|k| records.get((k * n / 12).saturating_sub(1)))
        .map(|r| (r.robot.translation(), r.robot_cov.fixed_view::<2, 2>(0, 0).into_owned()))
        .collect();
    MapPicture {
        title,
        subtitle: sub,
        segments: scene.map.segments.iter().map(|s| s.segment.endpoints()).collect(),
        walls: scene.walls.clone(),
        estimate,
        odometry,
        reference,
        ellipses,
        sigma: 3.0,
        labels: Labels::LASER,
    }
}
