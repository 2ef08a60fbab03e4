//! Helpers shared by the integration tests.

use segslam_geometry::nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{Gaussian, Observation, Pose2};

/// One step of a run: the odometry reading (none at the first step) and the observations.
pub(crate) type Step = (Option<Pose2>, Vec<Observation>);

/// Points seen from a robot whose heading is known exactly (every model linear): `landmarks`
/// landmarks `spacing` m apart along two rows (y = 2 and y = -1.5), `steps` steps of noisy
/// odometry. Returns the start, the odometry noise and, per step, the odometry reading and
/// the observations (ids are the landmarks').
pub(crate) fn linear_points_run(
    landmarks: u32,
    steps: u32,
    spacing: f64,
) -> (Gaussian<Pose2>, Matrix3<f64>, Vec<Step>) {
    let start = Gaussian::new(Pose2::IDENTITY, Matrix3::from_diagonal(&[1e-2, 1e-2, 0.0].into()))
        .expect("valid");
    let r = Matrix2::from_diagonal(&[1e-3, 2e-3].into());
    let q = Matrix3::from_diagonal(&[4e-4, 1e-4, 0.0].into());
    let marks: Vec<Vector2<f64>> = (0..landmarks)
        .map(|i| Vector2::new(spacing * f64::from(i), if i % 2 == 0 { 2.0 } else { -1.5 }))
        .collect();
    let mut truth = Pose2::IDENTITY;
    let mut out = Vec::new();
    for step in 0..steps {
        let read = (step > 0).then(|| {
            let u = Pose2::new(0.4, 0.02 * f64::from(step % 3), 0.0);
            truth = truth.compose(&u);
            Pose2::new(u.x + 0.01, u.y - 0.005, 0.0)
        });
        let seen: Vec<Observation> = marks
            .iter()
            .enumerate()
            .filter(|(_, l)| (*l - truth.translation()).norm() < 3.0)
            .map(|(i, l)| {
                let z = truth.inverse_transform_point(l) + Vector2::new(0.01, -0.02);
                Observation::point(&z, &r).expect("valid").with_id(i as u64)
            })
            .collect();
        out.push((read, seen));
    }
    (start, q, out)
}
