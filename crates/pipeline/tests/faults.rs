//! Faults that lose nothing: a hook that fails (a recording out of disk), a hook that asks
//! to stop (Ctrl-C), a truncated CARMEN log and NaN ranges each end the run with what it
//! computed and a reason, never an error that throws the run away.

use segslam_io::carmen::{CarmenConfig, CarmenLog, CarmenReader};
use segslam_pipeline::{
    CarmenOdometry, EstimatorConfig, FinishView, RunConfig, RunOptions, RunSummary, Slam, Source,
    StepHook, StepView, StopKind,
};
use segslam_sim::{LogConfig, simulate_log, worlds};

fn loop_source() -> Source {
    let world = worlds::builtin("loop").expect("built-in world");
    Source::simulated(simulate_log(&world, &LogConfig::standard(3)).expect("simulates"))
}

/// Fails at step `fail_at`, or asks to stop before step `stop_at`; counts what it saw.
#[derive(Default)]
struct Faulty {
    fail_at: Option<usize>,
    stop_at: Option<usize>,
    steps: usize,
    finished: usize,
}

impl StepHook for Faulty {
    fn name(&self) -> &str {
        "faulty"
    }

    fn on_step(&mut self, view: &StepView<'_>) -> Result<(), String> {
        if Some(view.record.index) == self.fail_at {
            return Err("No space left on device (os error 28)".into());
        }
        self.steps += 1;
        Ok(())
    }

    fn on_finish(&mut self, _view: &FinishView<'_>) -> Result<(), String> {
        self.finished += 1;
        Ok(())
    }

    fn stop_requested(&self) -> Option<String> {
        (Some(self.steps) == self.stop_at).then(|| "interrupted (test)".to_string())
    }
}

#[test]
fn a_failing_hook_stops_the_run_with_the_steps_done_and_the_reason() {
    for name in ["ekf", "local-maps"] {
        let mut config = RunConfig::simulator();
        config.estimator = EstimatorConfig::from_name(name).expect("known");
        let mut hook = Faulty { fail_at: Some(37), ..Faulty::default() };
        let mut slam = Slam::new(config).expect("valid");
        let result = slam
            .run(loop_source(), &RunOptions { max_scans: Some(80) }, &mut [&mut hook])
            .expect("a hook's failure is a stop, not an error");
        let stop = result.stopped.as_ref().expect("stopped");
        assert_eq!(stop.kind, StopKind::Hook, "{name}: {stop:?}");
        // Step 37 was computed (its record is kept); the hook's output ends before it.
        assert_eq!(result.records.len(), 38, "{name}");
        assert_eq!(stop.step, 37, "{name}");
        assert_eq!(hook.steps, 37, "{name}");
        assert!(stop.error.contains("faulty") && stop.error.contains("No space left"), "{stop:?}");
        // No finish after a failure.
        assert_eq!(hook.finished, 0, "{name}");
        let summary = RunSummary::new(&result, None).expect("summary");
        assert_eq!(summary.scans, 38);
        assert!(summary.stopped.is_some());
    }
}

#[test]
fn a_requested_stop_ends_cleanly_with_the_finish() {
    for name in ["ekf", "local-maps"] {
        let mut config = RunConfig::simulator();
        config.estimator = EstimatorConfig::from_name(name).expect("known");
        let mut hook = Faulty { stop_at: Some(25), ..Faulty::default() };
        let mut slam = Slam::new(config).expect("valid");
        let result =
            slam.run(loop_source(), &RunOptions::default(), &mut [&mut hook]).expect("runs");
        let stop = result.stopped.as_ref().expect("stopped");
        assert_eq!(stop.kind, StopKind::Requested, "{name}: {stop:?}");
        assert_eq!((result.records.len(), stop.step, hook.steps), (25, 25, 25), "{name}");
        assert_eq!(stop.error, "interrupted (test)");
        // The estimator finished (map joining joined its last local map) and the hooks saw it.
        assert_eq!(hook.finished, 1, "{name}");
        assert!(result.health.as_ref().expect("health").healthy, "{name}");
    }
}

/// A CARMEN corridor log of `n` laser lines with embedded odometry, NaN and infinite ranges
/// in every fifth line.
fn carmen_text(n: usize) -> String {
    let mut s = String::new();
    for k in 0..n {
        let t = 0.2 * k as f64;
        let x = 0.1 * k as f64;
        let ranges: Vec<String> = (0..181)
            .map(|i| {
                let a = (-90.0 + f64::from(i)).to_radians();
                let r = if a.sin().abs() < 1e-9 { 30.0 } else { (1.5 / a.sin().abs()).min(30.0) };
                if k % 5 == 0 && i % 60 == 7 {
                    if i < 90 { "nan".into() } else { "inf".into() }
                } else {
                    format!("{r:.3}")
                }
            })
            .collect();
        s += &format!("FLASER 181 {} {x} 0 0 {x} 0 0 {t:.3} host {t:.3}\n", ranges.join(" "));
    }
    s
}

#[test]
fn a_cut_carmen_log_runs_to_the_cut_and_nan_ranges_are_counted() {
    let mut text = carmen_text(60);
    let full_len = text.len();
    text.truncate(full_len - 400); // the last line cut mid-way, as when power is lost
    let reader = CarmenReader::from_reader(
        std::io::Cursor::new(text.into_bytes()),
        "cut.clf",
        CarmenConfig::default(),
    )
    .expect("reader");
    let log = CarmenLog::from_carmen_reader_partial(reader).expect("partial");
    assert_eq!(log.num_scans(), 59);
    let nan = log.stats.non_finite_ranges;
    assert_eq!(nan, 12 * 3, "3 per fifth line, 12 such lines among the 59");
    let source = Source::carmen(log, "cut", CarmenOdometry::Auto).expect("source");
    assert!(source.info().truncated.as_deref().is_some_and(|t| t.contains("line 60")));
    let mut slam = Slam::new(RunConfig::real_wheels()).expect("valid");
    let result = slam.run(source, &RunOptions::default(), &mut []).expect("runs");
    assert!(result.stopped.is_none(), "{:?}", result.stopped);
    assert_eq!(result.records.len(), 59);
    assert_eq!(result.non_finite_ranges, nan);
    assert!(result.records.iter().all(|r| r.robot.is_finite()));
    let summary = RunSummary::new(&result, None).expect("summary");
    assert_eq!(summary.non_finite_ranges, nan);
    assert!(
        summary.input_truncated.as_deref().is_some_and(|t| t.contains("cut.clf:60")),
        "{:?}",
        summary.input_truncated
    );
}
