//! The JSON of the messages the recorder writes: Foxglove times, poses, colours, line
//! primitives and scene entities, the exact channels' poses, and covariance ellipses.

use nalgebra::{Matrix2, SymmetricEigen, Vector2};
use segslam_geometry::Pose2;
use serde_json::{Value, json};

use crate::tum::yaw_to_quaternion;

pub(super) fn foxglove_time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

pub(super) fn fox_pose(p: &Pose2) -> Value {
    let [qx, qy, qz, qw] = yaw_to_quaternion(p.theta);
    json!({
        "position": {"x": p.x, "y": p.y, "z": 0.0},
        "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}
    })
}

pub(super) fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

pub(super) fn line(kind: u8, points: &[Vector2<f64>], thickness: f64, c: Value) -> Value {
    let pts: Vec<Value> = points.iter().map(|p| json!({"x": p.x, "y": p.y, "z": 0.0})).collect();
    json!({
        "type": kind,
        "pose": fox_pose(&Pose2::IDENTITY),
        "thickness": thickness,
        "scale_invariant": false,
        "points": pts,
        "color": c,
        "colors": [],
        "indices": []
    })
}

pub(super) fn entity(ns: u64, frame: &str, id: &str, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": foxglove_time(ns),
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false,
        "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": lines,
        "triangles": [], "texts": [], "models": []
    })
}

pub(super) fn pose2_json(p: &Pose2) -> Value {
    json!({"x": p.x, "y": p.y, "theta": p.theta})
}

/// The points of the `k`-σ ellipse of a 2×2 covariance centred at `c`.
pub(super) fn ellipse(c: Vector2<f64>, cov: &Matrix2<f64>, k: f64, n: usize) -> Vec<Vector2<f64>> {
    let eig = SymmetricEigen::new(*cov);
    let (a, b) = (eig.eigenvalues[0].max(0.0).sqrt(), eig.eigenvalues[1].max(0.0).sqrt());
    let (u, v) = (eig.eigenvectors.column(0).into_owned(), eig.eigenvectors.column(1).into_owned());
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            c + u * (k * a * t.cos()) + v * (k * b * t.sin())
        })
        .collect()
}
