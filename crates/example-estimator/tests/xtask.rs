//! `cargo xtask run` on `ekf-sequential`: the xtask's command line, given this crate's
//! registry, runs it like a built-in and writes every output.

#[test]
fn the_xtask_command_line_runs_the_registered_estimator() {
    let dir = std::env::temp_dir().join(format!("segslam-example-xtask-{}", std::process::id()));
    let registry = segslam_example_estimator::registry().expect("registers");
    let args = [
        "segslam-example",
        "run",
        "--sim",
        "corridor",
        "--estimator",
        "ekf-sequential",
        "--max-scans",
        "120",
        "--quiet",
        "--no-mcap",
        "--no-plots",
        "--out",
    ];
    let mut argv: Vec<std::ffi::OsString> = args.iter().map(Into::into).collect();
    argv.push(dir.clone().into_os_string());
    xtask::run_cli(registry, argv).expect("the run succeeds");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written"),
    )
    .expect("parses");
    assert_eq!(summary["estimator"], "ekf-sequential");
    assert_eq!(summary["scans"], 120);
    assert_eq!(summary["config"]["estimator"]["kind"], "ekf-sequential");
    assert_eq!(summary["covariance_health"]["healthy"], true);
    let text = std::fs::read_to_string(dir.join("config.toml")).expect("config.toml");
    assert!(text.contains("kind = \"ekf-sequential\""), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}
