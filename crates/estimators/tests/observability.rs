//! The observability of the linearised system each linearisation builds (Huang, Mourikis &
//! Roumeliotis 2008, 2010): the standard EKF's has a nullspace of dimension 2 (the world's
//! translation; the heading has become observable), first-estimates and
//! observability-constrained Jacobians keep the third direction, the world's rotation (and in
//! the SPMap perturbation form, where the standard EKF loses all three, all three). On a
//! small map of two features of each kind and state form, the Jacobians taken from the filter
//! itself (`SpMapFilter::prediction_jacobian`, `SpMapFilter::linearize`) while it runs on
//! noisy data.

use segslam_estimators::filter::observability::nullspace;
use segslam_estimators::{
    BasePolicy, EkfConfig, Linearization, MeasurementBatch, SpMapFilter, StateForm,
};
use segslam_geometry::nalgebra::{DMatrix, Matrix2, Matrix3, Vector2};
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2, Segment};
use segslam_sim::consistency::NormalisedNoise;

/// What one run of the filter linearised: `M = [H_1 Φ_1; H_2 Φ_2 Φ_1; …]` over the state
/// after the features were added, and that state's anchors' nullspace `N_0`.
struct Linearised {
    observability: DMatrix<f64>,
    n0: DMatrix<f64>,
}

/// An observation of `feature` (world) of `kind` from the true robot `truth`, with noise
/// `n` (standard normal draws) of standard deviation `sigma`.
fn observe(
    kind: FeatureKind,
    truth: &Pose2,
    feature: &Pose2,
    n: &[f64; 3],
    sigma: f64,
) -> Observation {
    let rel = truth.between(feature);
    let noisy = rel.compose(&Pose2::new(sigma * n[0], sigma * n[1], sigma * n[2]));
    match kind {
        FeatureKind::Point => Observation::point(
            &Vector2::new(rel.x + sigma * n[0], rel.y + sigma * n[1]),
            &(Matrix2::identity() * sigma * sigma),
        )
        .expect("valid"),
        FeatureKind::OrientedPoint => {
            Observation::oriented_point(&noisy, &(Matrix3::identity() * sigma * sigma))
                .expect("valid")
        }
        _ => {
            // A wall 4 m long centred on the feature's frame, its noise on (y, θ).
            let wall = Pose2::new(0.0, sigma * n[1], sigma * n[2]);
            let seg = Segment::new(rel.compose(&wall), -2.0, 2.0).expect("segment");
            Observation::segment(&seg, &(Matrix2::identity() * sigma * sigma)).expect("valid")
        }
    }
}

fn run(kind: FeatureKind, config: EkfConfig, steps: usize) -> Linearised {
    let features = [Pose2::new(2.0, 1.5, 0.3), Pose2::new(1.0, -2.0, 1.9)];
    let noise = NormalisedNoise::draw(7, 0, steps + 1);
    let start = Gaussian { mean: Pose2::new(0.2, -0.1, 0.05), cov: Matrix3::identity() * 1e-4 };
    let mut truth = start.mean;
    let mut f = SpMapFilter::new(&start, &config, BasePolicy::World).expect("filter");
    let sigma = 0.05;
    for (slot, feature) in features.iter().enumerate() {
        let obs = observe(kind, &truth, feature, &noise.observations[0][slot], sigma);
        f.augment(&obs).expect("add");
    }
    let n = f.dim();
    let n0 = {
        let mut m = DMatrix::zeros(n, 3);
        let nr = nullspace(config.state_form, FeatureKind::Robot, &f.robot_anchor());
        m.view_mut((0, 0), (3, 3)).copy_from(&nr);
        for el in f.elements() {
            let nf = nullspace(config.state_form, el.kind, &el.estimate);
            for r in 0..el.kind.dof() {
                for c in 0..3 {
                    m[(el.offset + r, c)] = nf[(r, c)];
                }
            }
        }
        m
    };
    let q = Matrix3::from_diagonal(&segslam_geometry::nalgebra::Vector3::new(4e-4, 4e-4, 1e-4));
    let u_true = Pose2::new(0.3, 0.0, 0.15);
    let mut transition = DMatrix::<f64>::identity(n, n);
    let mut rows: Vec<DMatrix<f64>> = Vec::new();
    for k in 1..=steps {
        truth = truth.compose(&u_true);
        let e = noise.odometry[k];
        let u =
            Pose2::new(u_true.x + 0.02 * e[0], u_true.y + 0.02 * e[1], u_true.theta + 0.01 * e[2]);
        let mut phi = DMatrix::<f64>::identity(n, n);
        phi.view_mut((0, 0), (3, 3)).copy_from(&f.prediction_jacobian(&u));
        f.predict(&u, &q).expect("predict");
        transition = phi * transition;
        let mut batch = MeasurementBatch::new();
        let mut h = DMatrix::<f64>::zeros(0, n);
        for (slot, feature) in features.iter().enumerate() {
            let obs = observe(kind, &truth, feature, &noise.observations[k][slot], sigma);
            let e = f
                .elements()
                .iter()
                .position(|el| el.offset == 3 + slot * kind.dof())
                .expect("feature");
            let l = f.linearize(&obs, e).expect("pairs");
            let blocks = f.pairing_blocks(&l, e);
            let mut rows_here = DMatrix::<f64>::zeros(l.dim, n);
            for b in &blocks {
                for r in 0..l.dim {
                    for c in 0..b.dof {
                        rows_here[(r, b.offset + c)] += b.jacobian[(r, c)];
                    }
                }
            }
            h = DMatrix::from_rows(&h.row_iter().chain(rows_here.row_iter()).collect::<Vec<_>>());
            batch.push_pairing(&l, &blocks);
        }
        rows.push(&h * &transition);
        f.correct(&batch).expect("correct");
    }
    let all: Vec<_> = rows.iter().flat_map(|m| m.row_iter()).collect();
    Linearised { observability: DMatrix::from_rows(&all), n0 }
}

/// The number of singular values of `m` below `1e-10` of the largest.
fn nullity(m: &DMatrix<f64>) -> usize {
    let sv = m.clone().svd(false, false).singular_values;
    let top = sv.max();
    sv.iter().filter(|s| **s < 1e-10 * top).count() + m.ncols().saturating_sub(sv.len())
}

fn check(kind: FeatureKind, form: StateForm) {
    let base = EkfConfig { state_form: form, ..EkfConfig::paper() };
    let standard = run(kind, base, 12);
    let t = (&standard.observability * standard.n0.columns(0, 2)).amax();
    let r = (&standard.observability * standard.n0.column(2)).amax();
    // The standard EKF: the heading has become observable.
    assert!(r > 1e-4, "{kind:?} {form:?}: rotation {r:e}");
    match form {
        // Additive errors (Huang et al.): the translations stay unobservable.
        StateForm::Additive => {
            assert_eq!(nullity(&standard.observability), 2, "{kind:?} {form:?}");
            assert!(t < 1e-9, "{kind:?} {form:?}: translation {t:e}");
        }
        // SPMap perturbations without a reset: a heading correction turns the robot's (and
        // oriented features') error frame, which makes the translations observable too.
        StateForm::Perturbation => {
            assert_eq!(nullity(&standard.observability), 0, "{kind:?} {form:?}");
            assert!(t > 1e-4, "{kind:?} {form:?}: translation {t:e}");
        }
    }
    for lin in [Linearization::FirstEstimates, Linearization::ObservabilityConstrained] {
        let fixed = run(kind, base.with_linearization(lin), 12);
        assert_eq!(nullity(&fixed.observability), 3, "{kind:?} {form:?} {lin:?}");
        // And the three are the world's motions at the anchors.
        let mn = &fixed.observability * &fixed.n0;
        assert!(mn.amax() < 1e-9, "{kind:?} {form:?} {lin:?}: M N0 {:e}", mn.amax());
    }
}

#[test]
fn oriented_points_additive() {
    check(FeatureKind::OrientedPoint, StateForm::Additive);
}

#[test]
fn points_additive() {
    check(FeatureKind::Point, StateForm::Additive);
}

#[test]
fn oriented_points_perturbation() {
    check(FeatureKind::OrientedPoint, StateForm::Perturbation);
}

#[test]
fn points_perturbation() {
    check(FeatureKind::Point, StateForm::Perturbation);
}

#[test]
fn segments_perturbation() {
    check(FeatureKind::Segment, StateForm::Perturbation);
}
