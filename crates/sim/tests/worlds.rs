//! The built-in worlds: their shape, their routes, their fixtures, and the logs taken in them.

use std::path::PathBuf;

use nalgebra::Vector2;
use segslam_geometry::{OdometryReading, Pose2};
use segslam_sim::{
    LaserConfig, LogConfig, OdometryConfig, RouteCheck, SimulatedLog, TrajectoryConfig, World,
    follow_route, simulate_log, worlds,
};

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/worlds")
        .join(format!("{name}.json"))
}

/// `fixtures/worlds/<name>.json` are the built-in worlds, byte for byte. Regenerate with
/// `UPDATE_EXPECT=1 cargo test -p segslam-sim --test worlds`.
#[test]
fn fixtures_are_the_builtin_worlds() {
    let update = std::env::var_os("UPDATE_EXPECT").is_some();
    for world in worlds::all().expect("built-in worlds build") {
        let path = fixture_path(world.name());
        let text = world.to_json_string();
        if update {
            std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            std::fs::write(&path, &text).expect("write fixture");
        }
        let on_disk = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!("{}: {e} (regenerate with UPDATE_EXPECT=1)", path.display())
        });
        assert_eq!(on_disk, text, "{} differs from the built-in world", path.display());
        let back = World::from_json_str(&on_disk).expect("fixture parses");
        assert_eq!(back, world);
    }
}

#[test]
fn names_and_sizes_are_as_documented() {
    let all = worlds::all().expect("built-in worlds build");
    let names: Vec<&str> = all.iter().map(World::name).collect();
    assert_eq!(names, worlds::NAMES);
    let size = |name: &str| {
        let (lo, hi) = worlds::builtin(name).expect("builds").bounds();
        hi - lo
    };
    // The corridor is 60 m long (its rooms add 3 m on each side).
    assert!((size("corridor").x - 60.0).abs() < 1e-9);
    assert!((size("office") - Vector2::new(20.0, 14.0)).norm() < 1e-9);
    // Route lengths: the loop's centre line is 100 m.
    let route_length = |name: &str| {
        let r = worlds::builtin(name).expect("builds").route();
        r.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>()
    };
    assert!((route_length("corridor") - 116.0).abs() < 1e-9);
    assert!((route_length("loop") - 112.0).abs() < 1e-9);
    assert!((route_length("two-loops") - 232.0).abs() < 1e-9);
    let tri = [Vector2::new(0.0, 0.0), Vector2::new(40.0, 0.0), Vector2::new(14.0, 28.0)];
    let perimeter: f64 = (0..3).map(|i| (tri[(i + 1) % 3] - tri[i]).norm()).sum();
    assert!((perimeter - 109.5).abs() < 0.1, "triangle centre line {perimeter}");
    // Every world has clutter, and walls shorter than 1.5 m for the office.
    for w in &all {
        assert!(w.segments().iter().any(|s| !s.is_wall()), "{} has no clutter", w.name());
    }
    let office = worlds::builtin("office").expect("builds");
    assert!(office.segments().iter().filter(|s| s.is_wall() && s.length() < 1.5).count() >= 3);
}

/// Every route is drivable: the sampled trajectory stays at least 0.3 m from every wall and
/// obstacle, and the legs between waypoints cross nothing. Checked by hand here, and by
/// `World::check_route`, which must agree.
#[test]
fn routes_keep_clear_of_walls() {
    let mut all = worlds::all().expect("built-in worlds build");
    for n in [1, 2, 3, 7] {
        all.push(worlds::floor(n).expect("floor builds"));
    }
    for world in all {
        let route = world.route();
        for w in route.windows(2) {
            assert!(
                world.is_free_path(&w[0], &w[1]),
                "{}: leg {:?} -> {:?}",
                world.name(),
                w[0],
                w[1]
            );
        }
        let traj = follow_route(&route, &TrajectoryConfig::indoor(), 0.0).expect("route");
        let (worst, at) = traj
            .poses
            .iter()
            .map(|p| (world.distance_to_nearest(&p.pose.translation()), p.pose))
            .fold((f64::INFINITY, Pose2::IDENTITY), |a, b| if b.0 < a.0 { b } else { a });
        assert!(worst >= 0.3, "{}: the robot comes {worst:.3} m from a wall at {at}", world.name());
        let checked = world.check_route(&RouteCheck::standard()).expect("the check passes");
        assert!((checked.distance - worst).abs() < 1e-12, "{}", world.name());
        assert!((checked.at - at.translation()).norm() < 1e-12);
        assert!((checked.path_length - traj.path_length()).abs() < 1e-9);
        let nearest = world.segments()[checked.segment].segment.distance_to_point(&checked.at);
        assert!((nearest - worst).abs() < 1e-9, "{}: nearest {nearest} vs {worst}", world.name());
        // A clearance just above the closest approach is refused, naming that point.
        let strict = RouteCheck { clearance: worst + 0.01, ..RouteCheck::standard() };
        let e = world.check_route(&strict).expect_err("too strict");
        let text = e.to_string();
        assert!(text.contains(&format!("passes {worst:.3} m from")), "{text}");
        assert!(text.contains(&format!("({:.3}, {:.3})", checked.at.x, checked.at.y)), "{text}");
    }
}

/// The generated floors: the documented size, route and counts, growing linearly with `n`.
#[test]
fn floors_grow_with_their_blocks() {
    let count = |n: usize| {
        let w = worlds::floor(n).expect("floor builds");
        let walls = w.segments().iter().filter(|s| s.is_wall()).count();
        let obstacles = w.spec().obstacles.len();
        let r = w.route();
        let route: f64 = r.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        (w, walls, obstacles, route)
    };
    let (one, walls1, obstacles1, route1) = count(1);
    assert_eq!(one.name(), "floor-1");
    let (lo, hi) = one.bounds();
    assert!((hi - lo - Vector2::new(14.0, 22.0)).norm() < 1e-9, "{:?}", hi - lo);
    let (ten, walls10, obstacles10, route10) = count(10);
    assert_eq!(ten.name(), "floor-10");
    let (lo, hi) = ten.bounds();
    assert!((hi.x - lo.x - 122.0).abs() < 1e-9);
    // Each block adds the same walls, obstacles and route.
    let (_, walls2, obstacles2, route2) = count(2);
    assert_eq!(walls10 - walls1, 9 * (walls2 - walls1));
    assert_eq!(obstacles10 - obstacles1, 9 * (obstacles2 - obstacles1));
    assert_eq!(obstacles2 - obstacles1, 10);
    assert!(((route10 - route1) - 9.0 * (route2 - route1)).abs() < 1e-6);
    assert!((route1 - 124.0).abs() < 1e-9, "route of one block {route1}");
    assert!((route10 - 1240.0).abs() < 1e-9, "route of ten blocks {route10}");
    assert_eq!(walls2 - walls1, 28, "walls per block");
    // The route closes one loop per block: it passes each cross corridor's foot again.
    let r = ten.route();
    for k in 0..10 {
        let foot = Vector2::new(12.0 * k as f64, 0.0);
        assert!(r.iter().any(|p| (p - foot).norm() < 1e-12), "no waypoint at {foot:?}");
    }
    let e = worlds::floor(0).expect_err("no blocks");
    assert!(e.to_string().contains("floor blocks = 0"), "{e}");
    let e = worlds::floor(worlds::FLOOR_MAX_BLOCKS + 1).expect_err("too many");
    assert!(e.to_string().contains("floor blocks = 65"), "{e}");
}

/// `by_name` takes the five built-in names and `floor-<n>`; anything else lists the choices.
#[test]
fn worlds_by_name() {
    for name in worlds::NAMES {
        assert_eq!(worlds::by_name(name).expect("built-in"), worlds::builtin(name).expect("ok"));
    }
    assert_eq!(worlds::by_name("floor-3").expect("floor"), worlds::floor(3).expect("ok"));
    let largest = format!("floor-{}", worlds::FLOOR_MAX_BLOCKS);
    assert!(worlds::check_name(&largest).is_ok());
    for bad in
        ["castle", "floor", "floor-", "floor-0", "floor-65", "floor-03", "floor-+3", "floor-x"]
    {
        let e = worlds::by_name(bad).expect_err("unknown");
        assert_eq!(
            e.to_string(),
            format!(
                "no built-in world named `{bad}`; the built-in worlds are: corridor, loop, \
                 two-loops, triangle, office, floor-<n> (n from 1 to 64)"
            )
        );
        assert_eq!(worlds::check_name(bad), Err(e));
    }
}

fn log_bytes(log: &SimulatedLog) -> String {
    serde_json::to_string(log).expect("serialises")
}

#[test]
fn same_seed_same_bytes_and_streams_are_independent() {
    let world = worlds::builtin("office").expect("builds");
    let mut config = LogConfig::uncalibrated(5);
    config.scan_every = 20;
    let a = simulate_log(&world, &config).expect("log");
    let b = simulate_log(&world, &config).expect("log");
    assert_eq!(log_bytes(&a), log_bytes(&b));
    let c = simulate_log(&world, &LogConfig { seed: 6, ..config }).expect("log");
    assert_ne!(log_bytes(&a), log_bytes(&c));
    // Another laser: the same odometry noise (separate stream), other scans.
    let d = simulate_log(&world, &LogConfig { laser: LaserConfig::beams_720(), ..config })
        .expect("log");
    assert_eq!(a.odometry, d.odometry);
    assert_ne!(a.scans[0].scan.ranges.len(), d.scans[0].scan.ranges.len());
}

#[test]
fn a_log_holds_consistent_odometry_scans_and_truth() {
    let world = worlds::builtin("loop").expect("builds");
    let mut config = LogConfig::standard(9);
    config.laser.range_sigma = 0.0;
    let log = simulate_log(&world, &config).expect("log");
    assert_eq!(log.odometry.len(), log.ground_truth.len());
    assert_eq!(log.scans.len(), log.ground_truth.len().div_ceil(4));
    assert!((log.path_length() - 112.0).abs() < 2.0, "path {}", log.path_length());
    // Odometry at 20 Hz, scans at 5 Hz, at the times of odometry messages.
    for w in log.odometry.windows(2) {
        assert!((w[1].timestamp - w[0].timestamp - 0.05).abs() < 1e-9);
    }
    for (k, s) in log.scans.iter().enumerate() {
        let o = &log.odometry[4 * k];
        assert!((s.scan.timestamp - o.timestamp).abs() < 1e-12);
        assert_eq!(o.reading, OdometryReading::Pose(s.odometry_pose));
        assert_eq!(s.world_from_robot, log.ground_truth[4 * k].pose);
        assert_eq!(s.scan.robot_from_sensor, config.laser.robot_from_sensor);
    }
    let truth: Vec<_> = log.scan_truth().collect();
    assert_eq!(truth.len(), log.scans.len());
    // Noise-free ranges: every valid point lies on the wall that its beam names.
    for s in log.scans.iter().step_by(25) {
        let world_from_sensor = s.world_from_robot.compose(&s.scan.robot_from_sensor);
        for (i, hit) in s.hits.iter().enumerate() {
            match (hit, s.scan.point(i)) {
                (Some(k), Some(p)) => {
                    let q = world_from_sensor.transform_point(&p);
                    let d = world.segments()[*k].segment.distance_to_point(&q);
                    assert!(d < 1e-9, "beam {i} is {d} m from wall {k}");
                }
                (None, None) => {}
                other => panic!("beam {i}: hit and validity disagree: {other:?}"),
            }
        }
    }
    // Calibrated odometry drifts, but only a little over 112 m.
    let end = log.odometry.last().expect("messages");
    let OdometryReading::Pose(end_odometry) = end.reading else { panic!("poses expected") };
    let end_truth = log.ground_truth.last().expect("samples").pose;
    let drift = (end_odometry.translation() - end_truth.translation()).norm();
    assert!(drift > 1e-3 && drift < 10.0, "drift {drift}");
}

#[test]
fn uncalibrated_odometry_is_six_percent_long() {
    let world = worlds::builtin("corridor").expect("builds");
    let mut config = LogConfig::standard(1);
    config.odometry = OdometryConfig { distance_scale_error: 0.06, ..OdometryConfig::exact() };
    config.scan_every = 100;
    let log = simulate_log(&world, &config).expect("log");
    let positions: Vec<Vector2<f64>> = log
        .odometry
        .iter()
        .map(|o| match o.reading {
            OdometryReading::Pose(p) => p.translation(),
            OdometryReading::Increment(_) => panic!("poses expected"),
        })
        .collect();
    let length: f64 = positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    assert!((length / log.path_length() - 1.06).abs() < 1e-9);
}

/// The BVH ray cast agrees with a brute-force intersection of the ray with every segment:
/// same first segment, same range, on 2000 random rays per world.
#[test]
fn ray_casts_agree_with_brute_force() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    for world in worlds::all().expect("built-in worlds build") {
        let (lo, hi) = world.bounds();
        for _ in 0..2000 {
            let o = Vector2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
            let angle: f64 = rng.random_range(-3.2..3.2);
            let d = Vector2::new(angle.cos(), angle.sin());
            // o + t d = a + s (b − a), 0 ≤ s ≤ 1, t ≥ 0.
            let brute = world
                .segments()
                .iter()
                .enumerate()
                .filter_map(|(k, seg)| {
                    let [a, b] = seg.endpoints;
                    let e = b - a;
                    let den = d.perp(&e);
                    if den.abs() < 1e-15 {
                        return None;
                    }
                    let w = a - o;
                    let t = w.perp(&e) / den;
                    let s = w.perp(&d) / den;
                    (t >= 0.0 && (0.0..=1.0).contains(&s) && t < 30.0).then_some((t, k))
                })
                .min_by(|x, y| x.0.total_cmp(&y.0));
            let bvh = world.cast_ray(&o, angle, 30.0);
            match (brute, bvh) {
                (None, None) => {}
                (Some((t, k)), Some(hit)) => {
                    assert!(
                        (t - hit.range).abs() < 1e-9,
                        "{}: range {} vs {t}",
                        world.name(),
                        hit.range
                    );
                    // Rays through a shared endpoint may name either segment.
                    let q = o + d * t;
                    let on_both =
                        world.segments()[hit.segment].segment.distance_to_point(&q) < 1e-9;
                    assert!(
                        hit.segment == k || on_both,
                        "{}: segment {} vs {k}",
                        world.name(),
                        hit.segment
                    );
                }
                other => panic!("{}: brute force and BVH disagree: {other:?}", world.name()),
            }
        }
    }
}
