//! Tests of the soak: the same report whatever the job count, a failing estimator shrunk,
//! written and reproduced by the written command, bad arguments refused.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use clap::Parser;
use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_estimators::{
    Capabilities, CovarianceHealth, DeadReckoning, Estimator, EstimatorError, FeatureId,
    MapFeature, NoParams, Params, Registration, UpdateReport,
};
use segslam_geometry::{Gaussian, Observation, Pose2};
use segslam_pipeline::RunConfig;
use segslam_sim::RouteCheck;

use super::*;
use crate::run::{RunArgs, load_world_file};

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("segslam-soak-{name}-{}", std::process::id()))
}

fn args(out: &Path, runs: usize, jobs: usize, max_steps: usize) -> SoakArgs {
    SoakArgs {
        runs,
        seed: 1,
        jobs: Some(jobs),
        out: Some(out.to_path_buf()),
        max_steps,
        shrink: 10,
    }
}

/// The report without what changes from one soak to the next of the same seed.
fn stripped(report: &SoakReport) -> String {
    let mut r = report.clone();
    r.timing = Timing::default();
    r.provenance = None;
    serde_json::to_string_pretty(&r).expect("serialises")
}

/// `soak.json` without its timings and provenance.
fn soak_json(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("soak.json")).expect("soak.json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let map = v.as_object_mut().expect("an object");
    map.remove("timing").expect("timing");
    map.remove("provenance").expect("provenance");
    v
}

#[test]
fn the_same_seed_gives_the_same_report_with_one_job_or_two() {
    let registry = Registry::builtin();
    let dir = temp("jobs");
    let one = soak(&args(&dir.join("one"), 6, 1, 30), &registry).expect("one job");
    let two = soak(&args(&dir.join("two"), 6, 2, 30), &registry).expect("two jobs");
    assert_eq!(stripped(&one), stripped(&two));
    assert_eq!(soak_json(&dir.join("one")), soak_json(&dir.join("two")));
    assert_eq!(one.outcomes.values().sum::<usize>(), 6);
    assert_eq!(one.by_estimator.values().flat_map(|c| c.values()).sum::<usize>(), 6);
    assert!(one.outcomes["clean"] >= 1, "{:?}", one.outcomes);
    assert_eq!(one.estimators, registry.names());
    assert_eq!(one.scans, 6 * 30);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn cases_depend_on_the_seed_and_index_only_and_cover_the_registry() {
    let names = ["a", "b", "c"];
    let cases: Vec<Case> = (0..600).map(|i| Case::new(7, i, &names, 90)).collect();
    assert_eq!(cases[5], Case::new(7, 5, &names, 90));
    assert_ne!(cases[5].seed, Case::new(8, 5, &names, 90).seed);
    assert_eq!(
        cases[..6].iter().map(|c| (c.estimator.as_str(), c.assoc.as_str())).collect::<Vec<_>>(),
        [("a", "jcbb"), ("b", "jcbb"), ("c", "jcbb"), ("a", "nn"), ("b", "nn"), ("c", "nn")]
    );
    assert!(cases.iter().all(|c| (30..=90).contains(&c.steps)));
    assert!(cases.iter().all(|c| (0.5..=3.0).contains(&c.noise_scale)));
    for beams in case::BEAMS {
        assert!(cases.iter().any(|c| c.beams == beams), "{beams}");
    }
    for layout in ["ring", "corridor", "hall"] {
        assert!(cases.iter().any(|c| c.layout == layout), "{layout}");
    }
    assert_eq!(Case::new(7, 0, &names, 10).steps, 10);
}

/// Predictions `Bomb` survives.
const FUSE: usize = 12;

/// Dead reckoning that panics at its `FUSE + 1`-th prediction: a failure to inject.
struct Bomb {
    inner: DeadReckoning,
    predictions: usize,
}

impl Estimator for Bomb {
    fn name(&self) -> &'static str {
        "bomb"
    }

    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        self.predictions += 1;
        if self.predictions > FUSE {
            panic!("bomb: prediction {}", self.predictions);
        }
        self.inner.predict(increment, q)
    }

    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        self.inner.update(observations, associator)
    }

    fn robot(&self) -> Gaussian<Pose2> {
        self.inner.robot()
    }

    fn features(&self) -> Vec<MapFeature> {
        self.inner.features()
    }

    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }

    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        self.inner.remove_feature(id)
    }

    fn covariance_health(&self) -> CovarianceHealth {
        self.inner.covariance_health()
    }
}

fn bomb_registry() -> Registry {
    let bomb = Registration::new(
        "bomb",
        "dead reckoning that panics after a few predictions (a test of the soak)",
        Capabilities::NONE,
        Params::new(NoParams {}),
        |_: &NoParams, ctx: &segslam_estimators::BuildContext<'_>| {
            let inner = DeadReckoning::new(ctx.initial)?.named(ctx.name);
            Ok(Box::new(Bomb { inner, predictions: 0 }))
        },
    );
    let odometry = Registry::builtin().get("odometry").expect("built in").clone();
    Registry::new().with(odometry).and_then(|r| r.with(bomb)).expect("registered")
}

#[derive(Debug, Parser)]
struct Run {
    #[command(flatten)]
    args: RunArgs,
}

#[test]
fn a_panicking_estimator_is_caught_shrunk_written_and_reproduced_by_the_command() {
    let registry = bomb_registry();
    let dir = temp("bomb");
    let report = soak(&args(&dir, 4, 2, 40), &registry).expect("the soak runs");
    assert_eq!((report.outcomes["clean"], report.outcomes["panic"]), (2, 2), "{report:#?}");
    assert_eq!(report.failures, 2);
    let kinds = &report.kinds["panic"];
    assert_eq!(kinds.len(), 1, "{kinds:?}");
    let (at, n) = kinds.iter().next().expect("one kind");
    assert!(at.contains("soak/tests.rs") && *n == 2, "{at}: {n}");
    assert_eq!(report.by_estimator["bomb"]["panic"], 2);
    assert_eq!(report.by_estimator["odometry"]["clean"], 2);
    assert_eq!(report.not_clean.len(), 2);
    for failure in &report.not_clean {
        assert_eq!(failure.case.estimator, "bomb");
        let shrunk = failure.shrunk.as_ref().expect("shrunk");
        // The fewest scans that panic: the first scan does not predict, or it does.
        assert!((FUSE + 1..=FUSE + 2).contains(&shrunk.max_scans), "{}", shrunk.max_scans);
        assert!(
            matches!(&shrunk.outcome, Outcome::Panic { message, .. } if message.starts_with("bomb"))
        );
        assert_eq!(execute(&shrunk.case, &registry, shrunk.max_scans - 1), Outcome::Clean);
        assert_eq!((shrunk.case.beams, shrunk.case.noise_scale), (180, 1.0));
        assert_eq!(shrunk.case.seed, failure.case.seed);
        // The files: a valid world file, a configuration of `bomb`, the command.
        let folder = dir.join(failure.dir.as_deref().expect("written"));
        assert!(folder.ends_with(format!("failures/{}", failure.case.seed)));
        load_world_file(&folder.join("world.json"), &RouteCheck::standard()).expect("world");
        let toml = std::fs::read_to_string(folder.join("config.toml")).expect("config");
        let config = RunConfig::from_toml_with(&toml, &registry).expect("parses");
        assert_eq!(config.estimator.kind(), "bomb");
        let json = std::fs::read_to_string(folder.join("failure.json")).expect("failure.json");
        let written: serde_json::Value = serde_json::from_str(&json).expect("JSON");
        assert_eq!(written["seed"], failure.case.seed);
        assert_eq!(written["shrunk"]["max_scans"], shrunk.max_scans);
        let command = std::fs::read_to_string(folder.join("command.txt")).expect("command");
        assert!(command.contains(&format!("--max-scans {} ", shrunk.max_scans)), "{command}");
        // The command reproduces the panic.
        let words: Vec<&str> = command.split_whitespace().collect();
        assert_eq!(words[..3], ["cargo", "xtask", "run"]);
        let run = Run::try_parse_from(std::iter::once("run").chain(words[3..].iter().copied()))
            .expect("the command parses");
        let mut args = run.args;
        args.quiet = true;
        let replay = catch_unwind(AssertUnwindSafe(|| crate::run::run(&args, &registry)));
        let payload = replay.expect_err("the command panics");
        let message = payload.downcast_ref::<String>().cloned().unwrap_or_default();
        assert_eq!(message, format!("bomb: prediction {}", FUSE + 1));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_refused_with_a_clear_error() {
    let registry = Registry::builtin();
    let dir = temp("bad");
    let cases = [
        (args(&dir, 0, 1, 30), "--runs 0: a soak needs at least one run"),
        (args(&dir, 1, 1, 0), "--max-steps 0: a run needs at least one scan"),
        (args(&dir, 1, 0, 30), "--jobs 0: at least one job"),
    ];
    for (a, expected) in cases {
        assert_eq!(soak(&a, &registry).expect_err("refused").to_string(), expected);
    }
    let e = soak(&args(&dir, 1, 1, 30), &Registry::new()).expect_err("no estimators");
    assert_eq!(e.to_string(), "the registry has no estimator to soak");
    assert!(!dir.exists());
}
