//! Every Jacobian of the geometry crate against central finite differences, on randomised
//! inputs (proptest, 256 cases each, relative tolerance 1e-6), and the group laws of SE(2).

use std::f64::consts::PI;

use nalgebra::{DMatrix, Matrix3, Vector3};
use proptest::prelude::*;
use segslam_geometry::{
    FeatureKind, Pose2, new_feature_jacobians, pairing_constraint, pairing_constraint_with_flip,
    wrap_angle,
};

const CASES: u32 = 256;
const STEP: f64 = 1e-6;
const REL_TOL: f64 = 1e-6;

/// Angles, with extra weight near the ±π seam and at the exact special values.
fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -PI..PI,
        1 => (-1e-3..1e-3f64).prop_map(|e| wrap_angle(PI + e)),
        1 => prop::sample::select(vec![0.0, PI / 2.0, -PI / 2.0, PI]),
    ]
}

fn pose() -> impl Strategy<Value = Pose2> {
    (-10.0..10.0f64, -10.0..10.0f64, angle()).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

/// Differences of (x, y, θ)-like outputs: the angle rows (given) are wrapped.
fn diff(a: &[f64], b: &[f64], angle_rows: &[usize]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (x, y))| if angle_rows.contains(&i) { wrap_angle(x - y) } else { x - y })
        .collect()
}

/// Central-difference Jacobian of `f` at `x0` (additive perturbation of the inputs).
fn numeric_jacobian(
    f: impl Fn(&[f64]) -> Vec<f64>,
    x0: &[f64],
    angle_rows: &[usize],
) -> DMatrix<f64> {
    let m = f(x0).len();
    let mut j = DMatrix::zeros(m, x0.len());
    for k in 0..x0.len() {
        let (mut xp, mut xm) = (x0.to_vec(), x0.to_vec());
        xp[k] += STEP;
        xm[k] -= STEP;
        let d = diff(&f(&xp), &f(&xm), angle_rows);
        for i in 0..m {
            j[(i, k)] = d[i] / (2.0 * STEP);
        }
    }
    j
}

fn assert_close(analytic: &DMatrix<f64>, numeric: &DMatrix<f64>, what: &str) {
    assert_eq!(analytic.shape(), numeric.shape(), "{what}: shape");
    let scale = analytic.amax().max(numeric.amax()).max(1.0);
    let err = (analytic - numeric).amax();
    assert!(
        err <= REL_TOL * scale,
        "{what}: max error {err:e} (scale {scale})\nanalytic {analytic}\nnumeric {numeric}"
    );
}

/// The `rows x cols` block of a padded 3x3 matrix.
fn block(m: &Matrix3<f64>, rows: usize, cols: usize) -> DMatrix<f64> {
    m.view((0, 0), (rows, cols)).into_owned()
}

fn dm(m: &Matrix3<f64>) -> DMatrix<f64> {
    block(m, 3, 3)
}

fn vec_of(p: &Pose2) -> Vec<f64> {
    vec![p.x, p.y, p.theta]
}

fn pose_of(v: &[f64]) -> Pose2 {
    Pose2::new(v[0], v[1], v[2])
}

/// `x̂ ⊕ Bᵀ p` for a kind and a perturbation slice.
fn perturbed(x: &Pose2, kind: FeatureKind, p: &[f64]) -> Pose2 {
    let mut padded = Vector3::zeros();
    padded.as_mut_slice()[..p.len()].copy_from_slice(p);
    x.compose(&Pose2::from_vector(&kind.differential(&padded)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn j_compose_wrt_first(a in pose(), b in pose()) {
        let num = numeric_jacobian(|v| vec_of(&pose_of(v).compose(&b)), &vec_of(&a), &[2]);
        assert_close(&dm(&a.j_compose_wrt_first(&b)), &num, "J1⊕");
    }

    #[test]
    fn j_compose_wrt_second(a in pose(), b in pose()) {
        let num = numeric_jacobian(|v| vec_of(&a.compose(&pose_of(v))), &vec_of(&b), &[2]);
        assert_close(&dm(&a.j_compose_wrt_second()), &num, "J2⊕");
    }

    #[test]
    fn j_inverse(a in pose()) {
        let num = numeric_jacobian(|v| vec_of(&pose_of(v).inverse()), &vec_of(&a), &[2]);
        assert_close(&dm(&a.j_inverse()), &num, "J⊖");
    }

    #[test]
    fn j_between(a in pose(), b in pose()) {
        let (ja, jb) = a.j_between(&b);
        let na = numeric_jacobian(|v| vec_of(&pose_of(v).between(&b)), &vec_of(&a), &[2]);
        let nb = numeric_jacobian(|v| vec_of(&a.between(&pose_of(v))), &vec_of(&b), &[2]);
        assert_close(&dm(&ja), &na, "∂(⊖a⊕b)/∂a");
        assert_close(&dm(&jb), &nb, "∂(⊖a⊕b)/∂b");
    }

    #[test]
    fn j_transfer(x in pose()) {
        let f = |d: &[f64]| vec_of(&x.inverse().compose(&pose_of(d)).compose(&x));
        let num = numeric_jacobian(f, &[0.0, 0.0, 0.0], &[2]);
        assert_close(&dm(&x.j_transfer()), &num, "J_x (transfer)");
    }

    #[test]
    fn pairing_segment_segment(r in pose(), e in pose(), f in pose(), flip in any::<bool>()) {
        check_pairing(&r, &e, FeatureKind::Segment, &f, FeatureKind::Segment, flip);
    }

    #[test]
    fn pairing_oriented_point(r in pose(), e in pose(), f in pose()) {
        check_pairing(&r, &e, FeatureKind::OrientedPoint, &f, FeatureKind::OrientedPoint, false);
    }

    #[test]
    fn pairing_point_point(r in pose(), e in pose(), f in pose()) {
        check_pairing(&r, &e, FeatureKind::Point, &f, FeatureKind::Point, false);
    }

    #[test]
    fn pairing_mixed_points(r in pose(), e in pose(), f in pose()) {
        check_pairing(&r, &e, FeatureKind::Point, &f, FeatureKind::OrientedPoint, false);
        check_pairing(&r, &e, FeatureKind::OrientedPoint, &f, FeatureKind::Point, false);
        check_pairing(&r, &e, FeatureKind::Robot, &f, FeatureKind::OrientedPoint, false);
    }

    #[test]
    fn new_feature(r in pose(), e in pose()) {
        use FeatureKind as K;
        for (obs, map) in [(K::Segment, K::Segment), (K::OrientedPoint, K::OrientedPoint),
                           (K::Point, K::Point), (K::OrientedPoint, K::Point)] {
            let nf = new_feature_jacobians(&r, &e, obs, map).expect("supported");
            let x_wf = nf.world_from_feature;
            prop_assert!((x_wf.to_vector() - r.compose(&e).to_vector()).norm() < 1e-12);
            // p_F = B_F (⊖x̂_WF ⊕ x_WF): longitudinal slip of a segment is its symmetry.
            let angle_row: Vec<usize> =
                map.binding_rows().iter().position(|&i| i == 2).into_iter().collect();
            let p_f = |x_wf_true: Pose2| -> Vec<f64> {
                let d = x_wf.between(&x_wf_true).to_vector();
                map.binding_rows().iter().map(|&i| d[i]).collect()
            };
            let nr = numeric_jacobian(
                |p| p_f(perturbed(&r, K::Robot, p).compose(&e)), &[0.0; 3], &angle_row);
            let ne = numeric_jacobian(
                |p| p_f(r.compose(&perturbed(&e, obs, p))), &vec![0.0; obs.dof()], &angle_row);
            assert_close(&block(&nf.wrt_robot, map.dof(), 3), &nr, "G_R");
            assert_close(&block(&nf.wrt_observation, map.dof(), obs.dof()), &ne, "G_E");
        }
    }

    #[test]
    fn self_binding(x in pose(), t in -5.0..5.0f64, turn in any::<bool>(), phi in angle(),
                    any_frame in pose()) {
        use FeatureKind as K;
        let cases = [
            (K::Segment, Pose2::new(t, 0.0, if turn { PI } else { 0.0 })),
            (K::Point, Pose2::new(0.0, 0.0, phi)),
            (K::OrientedPoint, any_frame),
            (K::Robot, any_frame),
        ];
        for (kind, f_from_new) in cases {
            let jb = kind.self_binding(&f_from_new).expect("symmetry respected");
            let new_hat = x.compose(&f_from_new);
            let angle_row: Vec<usize> =
                kind.binding_rows().iter().position(|&i| i == 2).into_iter().collect();
            let f = |p: &[f64]| -> Vec<f64> {
                let new_true = perturbed(&x, kind, p).compose(&f_from_new);
                let d = new_hat.between(&new_true).to_vector();
                kind.binding_rows().iter().map(|&i| d[i]).collect()
            };
            let num = numeric_jacobian(f, &vec![0.0; kind.dof()], &angle_row);
            assert_close(&block(&jb, kind.dof(), kind.dof()), &num, "self-binding");
        }
    }

    #[test]
    fn associativity(a in pose(), b in pose(), c in pose()) {
        let l = a.compose(&b).compose(&c);
        let r = a.compose(&b.compose(&c));
        prop_assert!((l.x - r.x).abs() < 1e-9 && (l.y - r.y).abs() < 1e-9);
        prop_assert!(wrap_angle(l.theta - r.theta).abs() < 1e-12);
    }

    #[test]
    fn inverse_laws(a in pose(), b in pose()) {
        let z = a.compose(&a.inverse());
        prop_assert!(z.x.abs() < 1e-9 && z.y.abs() < 1e-9 && z.theta.abs() < 1e-12);
        let z = a.inverse().compose(&a);
        prop_assert!(z.x.abs() < 1e-9 && z.y.abs() < 1e-9 && z.theta.abs() < 1e-12);
        let aa = a.inverse().inverse();
        prop_assert!((aa.x - a.x).abs() < 1e-9 && (aa.y - a.y).abs() < 1e-9);
        prop_assert!(wrap_angle(aa.theta - a.theta).abs() < 1e-12);
        // between is the relative location: a ⊕ (⊖a ⊕ b) = b.
        let bb = a.compose(&a.between(&b));
        prop_assert!((bb.x - b.x).abs() < 1e-9 && (bb.y - b.y).abs() < 1e-9);
        prop_assert!(wrap_angle(bb.theta - b.theta).abs() < 1e-12);
        // Every result is wrapped into (-π, π].
        for p in [a.compose(&b), a.inverse(), a.between(&b)] {
            prop_assert!(p.theta > -PI && p.theta <= PI);
        }
    }

    #[test]
    fn pairing_is_zero_for_a_perfect_observation(r in pose(), e in pose(), t in -3.0..3.0f64) {
        // The map segment is the observed one slid along itself, and faces either way.
        let f = r.compose(&e).compose(&Pose2::new(t, 0.0, 0.0));
        for feat in [f, f.compose(&Pose2::new(0.0, 0.0, PI))] {
            let lin = pairing_constraint(&r, &e, FeatureKind::Segment, &feat, FeatureKind::Segment)
                .expect("supported");
            prop_assert!(lin.h.norm() < 1e-9, "h = {}", lin.h);
        }
    }
}

fn check_pairing(r: &Pose2, e: &Pose2, obs: FeatureKind, f: &Pose2, map: FeatureKind, flip: bool) {
    let lin = pairing_constraint_with_flip(r, e, obs, f, map, flip).expect("supported");
    let rows = lin.rows;
    let angle_row: Vec<usize> = (0..rows)
        .filter(|&i| segslam_geometry::pairing_rows(obs, map).expect("ok")[i] == 2)
        .collect();
    let h = |r: &Pose2, e: &Pose2, f: &Pose2| -> Vec<f64> {
        let l = pairing_constraint_with_flip(r, e, obs, f, map, flip).expect("supported");
        l.h.as_slice()[..rows].to_vec()
    };
    let nr =
        numeric_jacobian(|p| h(&perturbed(r, FeatureKind::Robot, p), e, f), &[0.0; 3], &angle_row);
    let ne =
        numeric_jacobian(|p| h(r, &perturbed(e, obs, p), f), &vec![0.0; obs.dof()], &angle_row);
    let nf =
        numeric_jacobian(|p| h(r, e, &perturbed(f, map, p)), &vec![0.0; map.dof()], &angle_row);
    assert_close(&block(&lin.wrt_robot, rows, 3), &nr, "H_R");
    assert_close(&block(&lin.wrt_observation, rows, obs.dof()), &ne, "H_E");
    assert_close(&block(&lin.wrt_feature, rows, map.dof()), &nf, "H_F");
}
