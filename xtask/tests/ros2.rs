//! `cargo xtask run --input BAG` on the ROS 2 bags written by an independent implementation
//! (`fixtures/ros2/make_bags.py`, the `rosbags` package): a bag folder, a single `.mcap` and a
//! single `.db3` are each detected and run; the MCAP bag (odometry from `/odom`) and the
//! `SQLite` bag (odometry from TF, big-endian and out-of-order scans) give the same trajectory.

#![allow(clippy::unwrap_used, reason = "test code: a failing unwrap is a failing test")]

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/ros2").join(name)
}

fn run(input: &Path, name: &str) -> (String, String) {
    let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ros2").join(name);
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["run", "--estimator", "ekf", "--quiet", "--no-plots", "--input"])
        .arg(input)
        .arg("--out")
        .arg(&out_dir)
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{said}{}", String::from_utf8_lossy(&out.stderr));
    (said, std::fs::read_to_string(out_dir.join("trajectory.tum")).unwrap())
}

#[test]
fn ros2_bags_run_as_input_and_agree() {
    let (said, mcap) = run(&fixture("corridor-mcap"), "mcap-folder");
    assert!(said.contains("ROS 2 bag (Mcap storage), 121 messages on 5 topics"), "{said}");
    assert!(said.contains("odometry from /odom") && said.contains("reference from /ground_truth"));
    assert!(said.contains("laser mounting base_link -> laser from /tf_static"), "{said}");
    assert!(said.contains("scans 20 (20 updates)"), "{said}");
    let (said, sqlite) = run(&fixture("corridor-sqlite"), "sqlite-folder");
    assert!(said.contains("ROS 2 bag (Sqlite storage), 61 messages on 3 topics"), "{said}");
    assert!(said.contains("odometry from /tf (odom -> base_link)"), "{said}");
    assert!(said.contains("1 scans out of time order in the bag, sorted by stamp"), "{said}");
    assert_eq!(mcap, sqlite, "the same drive gives the same trajectory");
    assert_eq!(mcap.lines().count(), 21);
    let (_, file) = run(&fixture("corridor-mcap/corridor-mcap.mcap"), "mcap-file");
    assert_eq!(file, mcap);
    let (_, file) = run(&fixture("corridor-sqlite/corridor-sqlite.db3"), "db3-file");
    assert_eq!(file, sqlite);
}

/// Runs `cargo xtask` with `args`, failing with its output unless it succeeds.
fn xtask(args: &[&str], extra: &[&Path]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .args(extra)
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{said}{}", String::from_utf8_lossy(&out.stderr));
    said
}

/// The aces log converted to a bag runs to the same trajectory and map as the CARMEN log,
/// byte for byte (the first 3000 scans here), and the bag converted back to CARMEN reads
/// again. (Not intel: a bag is in time order, and 631 of intel's scans carry timestamps
/// that go back, so its CARMEN run keeps the file order and the embedded odometry, which a
/// bag of its timestamps cannot give.)
#[test]
fn aces_as_a_bag_gives_the_carmen_trajectory_byte_for_byte() {
    if std::env::var_os("SEGSLAM_DATA").is_none() {
        eprintln!("SKIPPED: SEGSLAM_DATA is unset (the aces log is needed)");
        return;
    }
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ros2-aces");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let bag = tmp.join("aces-bag");
    let said = xtask(&["convert", "--dataset", "aces", "--out"], &[&bag]);
    assert!(said.contains("7374 scans, 7375 odometry messages, 1 static transforms"), "{said}");
    let common = ["run", "--estimator", "ekf", "--quiet", "--no-plots", "--max-scans", "3000"];
    let (carmen, from_bag) = (tmp.join("carmen"), tmp.join("bag"));
    let mut args = common.to_vec();
    args.extend(["--dataset", "aces", "--out"]);
    xtask(&args, &[&carmen]);
    let mut args = common.to_vec();
    args.push("--input");
    let said = xtask(&args, &[&bag, Path::new("--out"), &from_bag]);
    assert!(
        said.contains("3000 of 3000 scans with their exact beam layout")
            || said.contains("7374 of 7374 scans with their exact beam layout"),
        "{said}"
    );
    for file in ["trajectory.tum", "odometry.tum", "map.json"] {
        let a = std::fs::read(carmen.join(file)).unwrap();
        let b = std::fs::read(from_bag.join(file)).unwrap();
        assert!(a == b, "{file} differs between the CARMEN and the bag run");
    }
    let clf = tmp.join("aces-back.clf.gz");
    let said = xtask(&["convert", "--input"], &[&bag, Path::new("--out"), &clf]);
    assert!(said.contains("7374 scans, 7375 odometry messages"), "{said}");
    std::fs::remove_dir_all(&tmp).unwrap();
}

/// `--ros2-out`: the run as a ROS 2 bag, read back message by message (segslam's decoder,
/// and the `rosbags` package when `SEGSLAM_ROSBAGS_PYTHON` or `python3` has it): one scan,
/// odometry, TF and pose per step, the map markers every `--map-every` steps and at the end,
/// and a path equal to `trajectory.tum`.
#[test]
fn a_run_written_as_a_ros2_bag_holds_every_step() {
    use segslam_io::ros2::{Ros2Bag, Ros2Message, decode};
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ros2-out");
    let _ = std::fs::remove_dir_all(&tmp);
    let (out, bag) = (tmp.join("run"), tmp.join("bag"));
    let args = ["run", "--sim", "loop", "--max-scans", "60", "--map-every", "20", "--quiet"];
    let said = xtask(
        &args,
        &[Path::new("--no-plots"), Path::new("--out"), &out, Path::new("--ros2-out"), &bag],
    );
    assert!(said.contains(&bag.display().to_string()), "{said}");
    let read = Ros2Bag::open(&bag).unwrap();
    let count = |topic: &str| read.topics.iter().find(|t| t.name == topic).map_or(0, |t| t.count);
    for (topic, n) in [
        ("/scan", 60),
        ("/odom", 60),
        ("/tf", 60),
        ("/segslam/pose", 60),
        ("/segslam/map", 4),
        ("/segslam/path", 1),
        ("/tf_static", 1),
    ] {
        assert_eq!(count(topic), n, "{topic}");
    }
    let mut path = None;
    for m in &read.messages {
        let msg = decode(&m.msgtype, &m.data).unwrap().unwrap();
        if let Ros2Message::Path(p) = msg {
            path = Some(p);
        }
    }
    let path = path.unwrap();
    let tum = segslam_io::tum::read_tum(out.join("trajectory.tum")).unwrap();
    assert_eq!(path.poses.len(), tum.len());
    for (p, t) in path.poses.iter().zip(&tum) {
        assert_eq!(p.pose.translation[0].to_bits(), t.pose.x.to_bits());
        assert_eq!(p.pose.yaw().unwrap().to_bits(), t.pose.theta.to_bits());
    }
    let python = std::env::var("SEGSLAM_ROSBAGS_PYTHON").unwrap_or_else(|_| "python3".into());
    let has = Command::new(&python).args(["-c", "import rosbags, numpy"]).output();
    if has.is_ok_and(|o| o.status.success()) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/ros2/make_bags.py");
        let o = Command::new(&python).arg(script).arg("check").arg(&bag).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{text}{}", String::from_utf8_lossy(&o.stderr));
        assert!(text.contains("/segslam/map: 4 messages decoded"), "{text}");
        assert!(text.contains("/scan: 60 messages decoded"), "{text}");
    } else {
        eprintln!("SKIPPED the rosbags check: {python} has no rosbags package");
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}

/// The `--input BAG` options choose the topics and the odometry, and say what is wrong.
#[test]
fn bag_topics_and_odometry_are_chosen_on_the_command_line() {
    let run_with = |bag: &str, extra: &[&str]| {
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ros2-options");
        let _ = std::fs::remove_dir_all(&out);
        let o = Command::new(env!("CARGO_BIN_EXE_xtask"))
            .args(["run", "--estimator", "ekf", "--quiet", "--no-plots", "--no-mcap", "--input"])
            .arg(fixture(bag))
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let text =
            format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        (o.status.success(), text)
    };
    let (ok, said) = run_with("corridor-sqlite", &["--odom-from", "topic"]);
    assert!(
        !ok && said.contains("no nav_msgs/msg/Odometry topic (odometry = \"topic\")"),
        "{said}"
    );
    let (ok, said) = run_with("corridor-mcap", &["--odom-from", "tf"]);
    assert!(ok && said.contains("odometry from /tf (odom -> base_link)"), "{said}");
    let (ok, said) = run_with("corridor-mcap", &["--scan-topic", "/nope"]);
    assert!(
        !ok && said.contains("no sensor_msgs/msg/LaserScan topic /nope (the bag's: [\"/scan\"])"),
        "{said}"
    );
    let (ok, said) = run_with("corridor-sqlite", &["--odom-frame", "world"]);
    assert!(
        ok && said.contains("no odometry: no Odometry topic and no world -> base_link on /tf"),
        "{said}"
    );
}
