//! Properties of the SPMap EKF core that the conformance suite does not cover: exact
//! symmetry, segments facing either way, singular innovation covariances, and the change of
//! base losing nothing.

use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    EkfConfig, Estimator, EstimatorError, GlobalEkf, LocalEkf, MapFeature, MeasurementForm,
};
use segslam_geometry::nalgebra::{Matrix2, Matrix3};
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2, Segment};

fn start() -> Gaussian<Pose2> {
    Gaussian::new(Pose2::new(0.5, -0.2, 0.3), Matrix3::from_diagonal(&[1e-3, 2e-3, 5e-4].into()))
        .expect("valid")
}

fn wall(robot_from_wall: Pose2, id: u64) -> Observation {
    let seg = Segment::new(robot_from_wall, -1.0, 1.5).expect("segment");
    Observation::segment(&seg, &Matrix2::new(1e-4, 2e-6, 2e-6, 4e-5)).expect("valid").with_id(id)
}

#[test]
fn covariance_is_exactly_symmetric_after_every_step() {
    for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
        let mut ekf =
            GlobalEkf::new(EkfConfig { measurement: form, ..EkfConfig::paper() }, &start())
                .expect("ekf");
        let q = Matrix3::new(1e-4, 1e-5, 0.0, 1e-5, 2e-4, 3e-6, 0.0, 3e-6, 5e-5);
        let check = |ekf: &GlobalEkf, what: &str| {
            let p = ekf.covariance();
            for j in 0..p.ncols() {
                for i in 0..p.nrows() {
                    assert_eq!(p[(i, j)].to_bits(), p[(j, i)].to_bits(), "{what} ({i},{j})");
                }
            }
        };
        for k in 0..30u32 {
            ekf.predict(&Pose2::new(0.2, 0.01, 0.03), &q).expect("predict");
            check(&ekf, "predict");
            let t = f64::from(k);
            let obs = [
                wall(Pose2::new(0.0, 1.5, 0.02 * t.sin()), 1),
                wall(Pose2::new(2.0 - 0.1 * t, 0.0, 1.5), 2 + u64::from(k / 10)),
            ];
            ekf.update(&obs, &KnownCorrespondences).expect("update");
            check(&ekf, "update");
        }
        let id = ekf.features()[1].id;
        ekf.remove_feature(id).expect("remove");
        check(&ekf, "remove");
    }
}

#[test]
fn a_segment_pairs_whichever_way_its_frame_faces() {
    for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
        let cfg = EkfConfig { measurement: form, ..EkfConfig::paper() };
        let mut a = GlobalEkf::new(cfg, &start()).expect("ekf");
        a.update(&[wall(Pose2::new(0.3, 1.2, 0.05), 1)], &KnownCorrespondences).expect("add");
        a.predict(&Pose2::new(0.3, 0.0, 0.02), &(Matrix3::identity() * 1e-4)).expect("predict");
        let mut b = a.clone();
        let seen = wall(Pose2::new(0.1, 1.25, 0.01), 1);
        let ra = a.update(&[seen], &KnownCorrespondences).expect("pairs");
        let rb = b.update(&[seen.flipped()], &KnownCorrespondences).expect("pairs flipped");
        assert_eq!(ra.paired.len(), 1);
        assert_eq!(rb.paired.len(), 1);
        assert!((ra.nis - rb.nis).abs() < 1e-9 * ra.nis.max(1.0), "{form:?}");
        let (ga, gb) = (a.robot(), b.robot());
        assert!((ga.mean.to_vector() - gb.mean.to_vector()).amax() < 1e-12, "{form:?}");
        assert!((ga.cov - gb.cov).amax() < 1e-15, "{form:?}");
        // The extent grew the same way in both.
        let (fa, fb) = (a.features()[0], b.features()[0]);
        let (ea, eb) = (fa.extent.expect("extent"), fb.extent.expect("extent"));
        assert!((ea.0 - eb.0).abs() < 1e-12 && (ea.1 - eb.1).abs() < 1e-12, "{ea:?} {eb:?}");
    }
}

#[test]
fn a_singular_innovation_covariance_is_an_error_and_changes_nothing() {
    // Nothing uncertain: the robot is known, the observation noise is zero, so the second
    // observation of the corner has S = 0.
    let exact = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
    let mut ekf = GlobalEkf::new(EkfConfig::paper(), &exact).expect("ekf");
    let corner = Observation::oriented_point(&Pose2::new(1.0, 1.0, 0.0), &Matrix3::zeros())
        .expect("valid")
        .with_id(1);
    ekf.update(&[corner], &KnownCorrespondences).expect("initialises");
    let before: Vec<u64> =
        ekf.features().iter().flat_map(|f| f.cov.iter().map(|v| v.to_bits())).collect();
    let again = ekf.update(&[corner], &KnownCorrespondences);
    assert!(
        matches!(
            again,
            Err(EstimatorError::NotPositiveDefinite { what: "innovation covariance S", .. })
        ),
        "{again:?}"
    );
    let after: Vec<u64> =
        ekf.features().iter().flat_map(|f| f.cov.iter().map(|v| v.to_bits())).collect();
    assert_eq!(before, after);
    assert!(matches!(
        ekf.robot_gain(&corner, ekf.features()[0].id),
        Err(EstimatorError::NotPositiveDefinite { .. })
    ));
}

#[test]
fn the_change_of_base_loses_nothing() {
    // Without updates the local EKF's world robot equals the global EKF's, before and after
    // changes of base (only first-order compositions, evaluated at the same points).
    let q = Matrix3::from_diagonal(&[1e-4, 5e-5, 2e-5].into());
    let cfg = EkfConfig::paper();
    let mut global = GlobalEkf::new(cfg, &start()).expect("ekf");
    let mut local = LocalEkf::new(cfg, &start()).expect("ekf");
    for k in 0..5u64 {
        for e in [&mut global as &mut dyn Estimator, &mut local] {
            e.predict(&Pose2::new(0.5, 0.05, 0.2), &q).expect("predict");
            // A new feature each time: the local EKF changes base before adding it.
            let obs = Observation::oriented_point(
                &Pose2::new(1.0, 0.5, 0.1),
                &(Matrix3::identity() * 1e-3),
            )
            .expect("valid")
            .with_id(k);
            let report = e.update(&[obs], &KnownCorrespondences).expect("adds");
            assert_eq!(report.added.len(), 1);
        }
        let (g, l) = (global.robot(), local.robot());
        assert!((g.mean.to_vector() - l.mean.to_vector()).amax() < 1e-12, "step {k}");
        assert!((g.cov - l.cov).amax() < 1e-12 * g.cov.amax(), "step {k}: {} vs {}", g.cov, l.cov);
        // The features too: same world estimates, same marginal covariances.
        for (fg, fl) in global.features().iter().zip(local.features()) {
            assert!(
                (fg.world_from_feature.to_vector() - fl.world_from_feature.to_vector()).amax()
                    < 1e-12
            );
            assert!((fg.cov - fl.cov).amax() < 1e-12 * fg.cov.amax(), "{} vs {}", fg.cov, fl.cov);
        }
    }
    assert_eq!(local.base_changes(), 5);
    assert_eq!(local.state_dim(), global.state_dim() + 3, "the old world frame");
    let (robot_in_base, _) = local.robot_in_base();
    assert!(robot_in_base.to_vector().norm() < 1e-15, "the base is at the robot after adding");
}

#[test]
fn world_covariance_of_a_feature() {
    let f = MapFeature {
        id: segslam_estimators::FeatureId(0),
        kind: FeatureKind::Segment,
        world_from_feature: Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2),
        cov: Matrix3::new(4e-4, 1e-5, 0.0, 1e-5, 1e-4, 0.0, 0.0, 0.0, 0.0),
        extent: Some((-1.0, 1.0)),
        label: None,
    };
    let w = f.world_covariance();
    // A vertical wall: its (dy, dθ) perturbation moves it along world −x; nothing along y.
    assert!((w[(0, 0)] - 4e-4).abs() < 1e-15 && w[(1, 1)].abs() < 1e-15);
    assert!((w[(2, 2)] - 1e-4).abs() < 1e-15 && (w[(0, 2)] + 1e-5).abs() < 1e-15);
    assert_eq!(w, w.transpose());
}

/// What the spy saw in one call: the innovations of the pairs, the cross covariances.
type Seen = (Vec<segslam_association::Innovation>, Vec<Matrix3<f64>>);

/// An associator that pairs by known correspondence and records what the model told it.
struct Spy {
    seen: std::cell::RefCell<Vec<Seen>>,
}

impl segslam_association::Associator for Spy {
    fn name(&self) -> &'static str {
        "spy"
    }
    fn associate(
        &self,
        model: &dyn segslam_association::CompatibilityModel,
    ) -> Result<segslam_association::Hypothesis, segslam_association::AssociationError> {
        let hyp = segslam_association::KnownCorrespondences.associate(model)?;
        let pairs: Vec<_> = hyp.pairs().collect();
        let innovations = pairs
            .iter()
            .map(|p| model.innovation(p.observation, p.feature).expect("pairs"))
            .collect();
        let mut crosses = Vec::new();
        for a in &pairs {
            for b in &pairs {
                if a.observation != b.observation {
                    crosses.push(model.cross_covariance(*a, *b));
                }
            }
        }
        self.seen.borrow_mut().push((innovations, crosses));
        Ok(hyp)
    }
}

#[test]
fn the_compatibility_view_agrees_with_the_update() {
    for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
        let cfg = EkfConfig { measurement: form, ..EkfConfig::paper() };
        let mut ekf = GlobalEkf::new(cfg, &start()).expect("ekf");
        let r = Matrix3::identity() * 1e-3;
        let corner = |p: Pose2, id| Observation::oriented_point(&p, &r).expect("valid").with_id(id);
        ekf.update(
            &[corner(Pose2::new(2.0, 1.0, 0.3), 1), wall(Pose2::new(0.0, 1.5, 0.0), 2)],
            &KnownCorrespondences,
        )
        .expect("adds");
        ekf.predict(&Pose2::new(0.4, 0.0, 0.05), &(Matrix3::identity() * 1e-4)).expect("predict");
        let spy = Spy { seen: std::cell::RefCell::new(Vec::new()) };
        let obs = [corner(Pose2::new(1.62, 1.05, 0.24), 1), wall(Pose2::new(0.0, 1.47, -0.04), 2)];
        let report = ekf.update(&obs, &spy).expect("pairs");
        let seen = spy.seen.borrow();
        let (inn, crosses) = &seen[0];
        assert_eq!(inn.len(), 2);
        assert_eq!(crosses.len(), 2);
        // The cross covariance is E[h_a h_bᵀ]: the two orders are transposes.
        let (d0, d1) = (inn[0].dim, inn[1].dim);
        for i in 0..d0 {
            for j in 0..d1 {
                assert!((crosses[0][(i, j)] - crosses[1][(j, i)]).abs() < 1e-15);
            }
        }
        // The joint NIS built from the view equals the stacked update's.
        let n = d0 + d1;
        let mut s = segslam_geometry::nalgebra::DMatrix::zeros(n, n);
        let mut h = segslam_geometry::nalgebra::DVector::zeros(n);
        for i in 0..d0 {
            h[i] = inn[0].h[i];
            for j in 0..d0 {
                s[(i, j)] = inn[0].s[(i, j)];
            }
            for j in 0..d1 {
                s[(i, d0 + j)] = crosses[0][(i, j)];
                s[(d0 + j, i)] = crosses[0][(i, j)];
            }
        }
        for i in 0..d1 {
            h[d0 + i] = inn[1].h[i];
            for j in 0..d1 {
                s[(d0 + i, d0 + j)] = inn[1].s[(i, j)];
            }
        }
        let nis = h.dot(&s.cholesky().expect("pd").solve(&h));
        assert_eq!(report.nis_dof, n);
        assert!((nis - report.nis).abs() < 1e-9 * nis, "{form:?}: {nis} vs {}", report.nis);
    }
}
