//! Extraction against the simulator's ground truth, on every built-in world: recovery of the
//! walls the laser sees, no segment across free space, and calibrated covariances.

use nalgebra::{Matrix2, Vector2};
use segslam_extraction::{BeamLabel, ExtractionConfig, Extractor};
use segslam_geometry::{Pose2, chi2_quantile, wrap_angle};
use segslam_sim::{
    LaserConfig, LogConfig, SimulatedScan, TrajectoryConfig, World, follow_route,
    simulate_log_along, worlds,
};

/// Scans per world.
const SCANS: usize = 500;

/// The error `p = (dy, dθ)` of an observed segment frame `robot_from_e` against the true wall
/// `[a, b]` (world frame) seen from `world_from_robot`: the perturbation that puts the frame on
/// the wall (`true = estimate ⊕ (0, dy, dθ)`), with the wall's direction folded to the frame's.
fn error_against(
    robot_from_e: &Pose2,
    world_from_robot: &Pose2,
    wall: [Vector2<f64>; 2],
) -> Vector2<f64> {
    let world_from_e = world_from_robot.compose(robot_from_e);
    let a = world_from_e.inverse_transform_point(&wall[0]);
    let b = world_from_e.inverse_transform_point(&wall[1]);
    let d = b - a;
    let mut theta = d.y.atan2(d.x);
    if theta > std::f64::consts::FRAC_PI_2 {
        theta -= std::f64::consts::PI;
    } else if theta <= -std::f64::consts::FRAC_PI_2 {
        theta += std::f64::consts::PI;
    }
    let theta = wrap_angle(theta);
    // The line through a with angle θ crosses the frame's y axis at y0: n·((0, y0) − a) = 0.
    let n = Vector2::new(-theta.sin(), theta.cos());
    let y0 = n.dot(&a) / theta.cos();
    Vector2::new(y0, theta)
}

fn nees(e: &Vector2<f64>, cov: &Matrix2<f64>) -> f64 {
    let chol = cov.cholesky().expect("positive definite covariance");
    e.dot(&chol.solve(e))
}

/// A run of consecutive beams on one world segment.
#[derive(Debug)]
struct Piece {
    wall: usize,
    beams: Vec<usize>,
    length: f64,
}

/// The wall pieces of a scan: maximal runs of consecutive valid beams hitting the same
/// segment (joined across the seam of a full-circle scan).
fn wall_pieces(s: &SimulatedScan, world_from_sensor: &Pose2, full_circle: bool) -> Vec<Piece> {
    let n = s.hits.len();
    let mut runs: Vec<(usize, Vec<usize>)> = Vec::new();
    for (i, hit) in s.hits.iter().enumerate() {
        let Some(w) = *hit else { continue };
        match runs.last_mut() {
            Some((rw, beams)) if *rw == w && beams.last() == Some(&(i - 1)) => beams.push(i),
            _ => runs.push((w, vec![i])),
        }
    }
    if full_circle && runs.len() > 1 {
        let first_wall = runs[0].0;
        let (last_wall, last_beams) = runs.last().expect("runs").clone();
        if first_wall == last_wall
            && runs[0].1[0] == 0
            && *last_beams.last().expect("beams") == n - 1
        {
            let mut joined = last_beams;
            joined.extend(runs[0].1.iter());
            runs[0].1 = joined;
            runs.pop();
        }
    }
    runs.into_iter()
        .map(|(wall, beams)| {
            let p = |i: usize| world_from_sensor.transform_point(&s.scan.point(i).expect("valid"));
            let length = (p(*beams.last().expect("beams")) - p(beams[0])).norm();
            Piece { wall, beams, length }
        })
        .collect()
}

/// Splits a piece where the laser cannot see it as a wall: where a beam meets the wall at an
/// incidence below `min_incidence`, or two consecutive points are farther apart than
/// `max_spacing`.
fn visible_parts(
    piece: &Piece,
    s: &SimulatedScan,
    world: &World,
    world_from_sensor: &Pose2,
    min_incidence: f64,
    max_spacing: f64,
) -> Vec<Piece> {
    let normal = world.segments()[piece.wall].segment.normal();
    let origin = world_from_sensor.translation();
    let point = |i: usize| world_from_sensor.transform_point(&s.scan.point(i).expect("valid"));
    let mut parts: Vec<Vec<usize>> = Vec::new();
    let mut prev: Option<Vector2<f64>> = None;
    for &b in &piece.beams {
        let q = point(b);
        let beam = (q - origin).normalize();
        let seen = normal.dot(&beam).abs() >= min_incidence.sin();
        let close = prev.is_none_or(|p| (q - p).norm() <= max_spacing);
        if !seen {
            prev = None;
            continue;
        }
        match parts.last_mut() {
            Some(part) if close && prev.is_some() => part.push(b),
            _ => parts.push(vec![b]),
        }
        prev = Some(q);
    }
    parts
        .into_iter()
        .map(|beams| {
            let length = (point(*beams.last().expect("beams")) - point(beams[0])).norm();
            Piece { wall: piece.wall, beams, length }
        })
        .collect()
}

#[derive(Debug, Default)]
struct Tally {
    scans: usize,
    segments: usize,
    /// Wall pieces the laser sees (at least 10 beams, longer than 0.5 m, incidence ≥ 15°).
    eligible: usize,
    /// ... recovered within the 2σ gate.
    recovered: usize,
    /// ... recovered within the loose gate.
    recovered_loose: usize,
    /// Those not recovered within the loose gate, described.
    missed: Vec<String>,
    /// Segments with a point far from every wall, described.
    free_space: Vec<String>,
    /// Largest distance of a segment point from the walls, in units of `0.03 m + 5σ`.
    worst_free_space: f64,
    /// Segments with points of more than one world segment.
    impure: usize,
    /// Every run of ≥ 10 beams longer than 0.5 m on one wall, whatever the incidence.
    all_pieces: usize,
    /// ... held mostly by one segment of that wall.
    all_recovered: usize,
    /// Every segment whose points are mostly on a wall (not clutter).
    walls: Vec<WallObservation>,
    /// NEES of segments on clutter (boxes, pillars).
    clutter_nees: Vec<f64>,
}

/// The NEES of one observed wall segment against its true wall.
#[derive(Debug, Clone, Copy)]
struct WallObservation {
    /// `pᵀ R⁻¹ p` (2 dof).
    nees: f64,
    /// Offset part `dy² / R₀₀` and angle part `dθ² / R₁₁` (1 dof each).
    offset: f64,
    angle: f64,
    /// Every point of the segment is on that wall.
    pure: bool,
}

/// Simulates `SCANS` scans spread along the world's route and checks every extraction
/// against the truth.
fn run_world(world: &World, laser: LaserConfig, seed: u64) -> Tally {
    let trajectory = follow_route(&world.route(), &TrajectoryConfig::indoor(), 0.0).expect("route");
    let mut config = LogConfig::standard(seed);
    config.laser = laser;
    config.scan_every = (trajectory.len() / SCANS).max(1);
    let log = simulate_log_along(world, &trajectory, &config).expect("log");
    let mut extraction = ExtractionConfig::for_beam_count(laser.num_beams);
    extraction.range_sigma = laser.range_sigma;
    extraction.bearing_sigma = laser.bearing_sigma;
    let extractor = Extractor::new(extraction).expect("config");
    let gate_2sigma = chi2_quantile(2.0, 0.9545).expect("quantile");
    let gate_loose = chi2_quantile(2.0, 1.0 - 1e-6).expect("quantile");
    let mut t = Tally::default();
    for (k, s) in log.scans.iter().take(SCANS).enumerate() {
        t.scans += 1;
        let ex = extractor.extract(&s.scan);
        t.segments += ex.segments.len();
        let labels = &ex.diagnostics.labels;
        let world_from_sensor = s.world_from_robot.compose(&s.scan.robot_from_sensor);
        // Each segment's true wall: the one most of its beams hit.
        let mut majority = Vec::new();
        for (j, seg) in ex.segments.iter().enumerate() {
            let mut counts = std::collections::HashMap::new();
            for (b, l) in labels.iter().enumerate() {
                if *l == BeamLabel::Segment(j) {
                    *counts.entry(s.hits[b]).or_insert(0usize) += 1;
                }
            }
            let (wall, count) = counts
                .into_iter()
                .max_by_key(|(w, c)| (*c, w.map_or(0, |w| usize::MAX - w)))
                .expect("points");
            let wall = wall.expect("valid beams hit walls");
            if count < seg.num_points {
                t.impure += 1;
            }
            majority.push(wall);
            let e = error_against(
                &seg.segment.frame(),
                &s.world_from_robot,
                world.segments()[wall].endpoints,
            );
            let d2 = nees(&e, &seg.cov);
            if world.segments()[wall].is_wall() {
                t.walls.push(WallObservation {
                    nees: d2,
                    offset: e.x * e.x / seg.cov[(0, 0)],
                    angle: e.y * e.y / seg.cov[(1, 1)],
                    pure: count == seg.num_points,
                });
            } else {
                t.clutter_nees.push(d2);
            }
            // No part of the segment lies in free space: every point of it is near a wall.
            let world_seg = seg.segment.in_frame(&s.world_from_robot);
            let steps = (world_seg.length() / 0.02).ceil() as usize;
            for i in 0..=steps {
                let tt = world_seg.start() + world_seg.length() * i as f64 / steps as f64;
                let q = world_seg.point_at(tt);
                let sigma =
                    (seg.cov[(0, 0)] + 2.0 * tt * seg.cov[(0, 1)] + tt * tt * seg.cov[(1, 1)])
                        .sqrt();
                let d = world.distance_to_nearest(&q);
                t.worst_free_space = t.worst_free_space.max(d / (0.03 + 5.0 * sigma));
                if d > 0.03 + 5.0 * sigma {
                    t.free_space.push(format!(
                        "{} scan {k}: segment {j} ({} pts, beams {}..{}) is {d:.3} m from any wall at t = {tt:.2}",
                        world.name(), seg.num_points, seg.first_beam, seg.last_beam
                    ));
                    break;
                }
            }
        }
        let recovered_by = |piece: &Piece| -> Option<usize> {
            let mut counts = std::collections::HashMap::new();
            for &b in &piece.beams {
                if let BeamLabel::Segment(j) = labels[b] {
                    *counts.entry(j).or_insert(0usize) += 1;
                }
            }
            let (j, c) = counts.into_iter().max_by_key(|(j, c)| (*c, usize::MAX - j))?;
            (2 * c >= piece.beams.len() && majority[j] == piece.wall).then_some(j)
        };
        let max_spacing = 0.8 * extractor.config().max_gap;
        let mut eligible = Vec::new();
        for whole in wall_pieces(s, &world_from_sensor, ex.diagnostics.full_circle) {
            if whole.beams.len() >= 10 && whole.length > 0.5 {
                t.all_pieces += 1;
                t.all_recovered += usize::from(recovered_by(&whole).is_some());
            }
            for part in
                visible_parts(&whole, s, world, &world_from_sensor, 15f64.to_radians(), max_spacing)
            {
                if part.beams.len() >= 10 && part.length > 0.5 {
                    eligible.push(part);
                }
            }
        }
        for piece in eligible {
            t.eligible += 1;
            // The segment holding most of the piece's beams.
            let mut counts = std::collections::HashMap::new();
            for &b in &piece.beams {
                if let BeamLabel::Segment(j) = labels[b] {
                    *counts.entry(j).or_insert(0usize) += 1;
                }
            }
            let best = counts.into_iter().max_by_key(|(j, c)| (*c, usize::MAX - j));
            let verdict = best.and_then(|(j, c)| {
                (2 * c >= piece.beams.len() && majority[j] == piece.wall).then(|| {
                    let seg = &ex.segments[j];
                    let e = error_against(
                        &seg.segment.frame(),
                        &s.world_from_robot,
                        world.segments()[piece.wall].endpoints,
                    );
                    nees(&e, &seg.cov)
                })
            });
            match verdict {
                Some(d2) if d2 <= gate_2sigma => {
                    t.recovered += 1;
                    t.recovered_loose += 1;
                }
                Some(d2) if d2 <= gate_loose => t.recovered_loose += 1,
                other => t.missed.push(format!(
                    "{} scan {k}: wall {} seen by {} beams ({}..{}), {:.2} m: {:?}, {:?}",
                    world.name(),
                    piece.wall,
                    piece.beams.len(),
                    piece.beams[0],
                    piece.beams.last().expect("beams"),
                    piece.length,
                    other,
                    best
                )),
            }
        }
    }
    t
}

/// The worlds and the lasers they are scanned with (every preset is used).
fn scenarios() -> Vec<(World, LaserConfig)> {
    [
        ("corridor", LaserConfig::beams_180()),
        ("loop", LaserConfig::beams_361()),
        ("two-loops", LaserConfig::beams_361()),
        ("triangle", LaserConfig::beams_180()),
        ("office", LaserConfig::beams_720()),
    ]
    .into_iter()
    .map(|(name, laser)| (worlds::builtin(name).expect("built-in world"), laser))
    .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// On 500 noisy scans of every built-in world: every wall piece that the laser sees (at least
/// 10 beams, longer than 0.5 m, at an incidence of at least 15°: below the breakpoint
/// detector's λ = 10° no extractor can tell a wall from separate returns) is recovered by a
/// segment of the same wall that holds most of its beams. Its (offset, angle) error is within
/// the 2σ gate (χ²₂ at 95.45 %) as often as chance allows (the misses are binomial with
/// p = 4.55 %), and always within χ²₂ at 1 − 10⁻⁶. No segment has a point in free space
/// (farther than 3 cm + 5σ from every wall).
#[test]
fn every_visible_wall_is_recovered_and_no_segment_crosses_free_space() {
    let gate = 0.9545;
    for (world, laser) in scenarios() {
        let t = run_world(&world, laser, 1);
        let n = t.eligible as f64;
        let expected_misses = n * (1.0 - gate);
        let sd = (n * gate * (1.0 - gate)).sqrt();
        let misses = (t.eligible - t.recovered) as f64;
        eprintln!(
            "{:<9} {} beams: {} scans, {} segments ({} with points of two walls); {} visible \
             wall pieces: all recovered within the loose gate: {}, within 2σ: {} ({:.2} %, \
             misses {} vs {:.0} ± {:.1} by chance); all runs ≥ 10 beams > 0.5 m: {} held by \
             their wall's segment: {} ({:.1} %); worst free-space distance {:.2} of the \
             tolerance",
            world.name(),
            laser.num_beams,
            t.scans,
            t.segments,
            t.impure,
            t.eligible,
            t.recovered_loose,
            t.recovered,
            100.0 * t.recovered as f64 / n,
            misses,
            expected_misses,
            sd,
            t.all_pieces,
            t.all_recovered,
            100.0 * t.all_recovered as f64 / t.all_pieces as f64,
            t.worst_free_space,
        );
        assert_eq!(t.scans, SCANS);
        assert!(t.eligible >= 1000, "{}: only {} visible pieces", world.name(), t.eligible);
        assert!(
            t.missed.is_empty(),
            "{} pieces not recovered:\n{}",
            t.missed.len(),
            t.missed.join("\n")
        );
        assert!(
            (misses - expected_misses).abs() <= 3.0 * sd,
            "{}: {misses} pieces outside the 2σ gate, {expected_misses:.0} ± {sd:.1} expected",
            world.name()
        );
        assert!(t.free_space.is_empty(), "{}", t.free_space.join("\n"));
        assert!(
            t.all_recovered as f64 >= 0.9 * t.all_pieces as f64,
            "{}: grazing pieces",
            world.name()
        );
    }
}

/// The two-sided 95 % bounds of the mean of `n` NEES values of `dof` each.
fn nees_bounds(n: usize, dof: f64) -> (f64, f64) {
    let total = dof * n as f64;
    (
        chi2_quantile(total, 0.025).expect("quantile") / n as f64,
        chi2_quantile(total, 0.975).expect("quantile") / n as f64,
    )
}

/// Covariance calibration. Over 2500 scans of the five worlds (a different seed per world,
/// so that no two observations share their noise), every segment all of whose points lie on
/// one wall is an observation of a known wall: over 10 000 of them. The NEES of each against
/// its true wall, in the observation's own frame (origin at the middle of the extent, where
/// the offset variance is that of the reported covariance), has a mean within the two-sided
/// 95 % chi-square bounds (2 dof); so have its offset and angle parts (1 dof each). Segments
/// that took in a stray point of a neighbouring wall (about 1 %) are reported, and the mean
/// over all wall segments must stay within 3 % of 2.
#[test]
fn covariances_are_calibrated_against_the_true_walls() {
    let (mut walls, mut clutter) = (Vec::new(), Vec::new());
    for (k, (world, laser)) in scenarios().into_iter().enumerate() {
        let t = run_world(&world, laser, 200 + k as u64);
        let pure: Vec<&WallObservation> = t.walls.iter().filter(|o| o.pure).collect();
        let part =
            |f: fn(&WallObservation) -> f64| mean(&pure.iter().map(|o| f(o)).collect::<Vec<_>>());
        eprintln!(
            "{:<9} {} beams: mean NEES {:.3} over {} wall observations (offset {:.3}, angle \
             {:.3}); {} more with a stray point; clutter {:.2} over {}",
            world.name(),
            laser.num_beams,
            part(|o| o.nees),
            pure.len(),
            part(|o| o.offset),
            part(|o| o.angle),
            t.walls.len() - pure.len(),
            mean(&t.clutter_nees),
            t.clutter_nees.len()
        );
        walls.extend(t.walls);
        clutter.extend(t.clutter_nees);
    }
    let pure: Vec<WallObservation> = walls.iter().copied().filter(|o| o.pure).collect();
    assert!(pure.len() >= 2000, "only {} observations", pure.len());
    let check = |what: &str, values: Vec<f64>, dof: f64| {
        let (lo, hi) = nees_bounds(values.len(), dof);
        let m = mean(&values);
        eprintln!(
            "all worlds, {what}: mean {m:.3} over {}, 95 % bounds [{lo:.3}, {hi:.3}]",
            values.len()
        );
        assert!(lo <= m && m <= hi, "{what}: mean {m} outside [{lo}, {hi}]");
    };
    check("NEES", pure.iter().map(|o| o.nees).collect(), 2.0);
    check("offset part", pure.iter().map(|o| o.offset).collect(), 1.0);
    check("angle part", pure.iter().map(|o| o.angle).collect(), 1.0);
    let all = mean(&walls.iter().map(|o| o.nees).collect::<Vec<_>>());
    eprintln!("all {} wall segments, stray points included: mean NEES {all:.3}", walls.len());
    assert!((all / 2.0 - 1.0).abs() < 0.03, "mean NEES of all wall segments {all}");
}

/// The same with bearing noise (0.1° per beam) in the simulated laser and in the extraction's
/// noise model, on the loop world (361 beams, ranges up to 30 m).
#[test]
fn covariances_with_bearing_noise_are_calibrated() {
    let world = worlds::builtin("loop").expect("built-in world");
    let laser = LaserConfig { bearing_sigma: 0.1f64.to_radians(), ..LaserConfig::beams_361() };
    let t = run_world(&world, laser, 300);
    let pure: Vec<f64> = t.walls.iter().filter(|o| o.pure).map(|o| o.nees).collect();
    let (lo, hi) = nees_bounds(pure.len(), 2.0);
    let m = mean(&pure);
    eprintln!(
        "loop, 0.1° bearing noise: mean NEES {m:.3} over {}, 95 % bounds [{lo:.3}, {hi:.3}]",
        pure.len()
    );
    assert!(pure.len() >= 1500);
    assert!(lo <= m && m <= hi, "mean NEES {m} outside [{lo}, {hi}]");
}
