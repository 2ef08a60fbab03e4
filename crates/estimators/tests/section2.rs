//! The qualitative claims of the paper's Section 2, asserted on the estimators with fixed
//! seeds and robust margins, so that a regression fails CI. `cargo xtask reproduce all`
//! prints the same numbers at full size (see `docs/experiments.md`).

use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    DeadReckoning, EkfConfig, Estimator, GlobalEkf, LocalEkf, MeasurementForm, Robocentric,
    StepInput,
};
use segslam_eval::nees::{MonteCarloNees, pose_nees};
use segslam_geometry::nalgebra::Matrix6;
use segslam_geometry::{Gaussian, Pose2};
use segslam_sim::consistency::{
    MovingConfig, NormalisedNoise, ScenarioRun, Sensor, StaticConfig, fit_hyperbolic_law,
    moving_robot, static_robot,
};

const SEED: u64 = 2007;

fn drive(est: &mut dyn Estimator, run: &ScenarioRun) -> Vec<Gaussian<Pose2>> {
    let mut out = vec![est.robot()];
    for s in &run.steps {
        let input = StepInput {
            odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
            forget: &s.forget,
            observations: &s.observations,
        };
        est.step(&input, &KnownCorrespondences).expect("step");
        out.push(est.robot());
    }
    out
}

fn config(form: MeasurementForm) -> EkfConfig {
    EkfConfig { measurement: form, ..EkfConfig::paper() }
}

/// Heading variance after every observation of a static run (index 0 = P0).
fn static_var(
    cfg: &StaticConfig,
    noise: &NormalisedNoise,
    form: MeasurementForm,
) -> Vec<(f64, f64)> {
    let run = static_robot(cfg, noise).expect("scenario");
    let mut ekf = GlobalEkf::new(config(form), &run.initial()).expect("ekf");
    drive(&mut ekf, &run).iter().map(|g| (g.mean.theta, g.cov[(2, 2)])).collect()
}

/// The joint robot-feature covariance in the paper's additive world coordinates.
fn additive_joint(ekf: &GlobalEkf) -> Matrix6<f64> {
    let p = ekf.covariance();
    let (_, offset, _) = ekf.layout()[0];
    let idx = |i: usize| if i < 3 { i } else { offset + i - 3 };
    let m = Matrix6::from_fn(|i, j| p[(idx(i), idx(j))]);
    let mut t = Matrix6::zeros();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&ekf.robot().mean.j_compose_wrt_second());
    t.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&ekf.features()[0].world_from_feature.j_compose_wrt_second());
    t * m * t.transpose()
}

/// Eqs. 22-26: after the first observation the correlations have the exact structure of
/// Eq. 23, so the second update leaves the robot alone (Eq. 24); it moves the feature
/// (Eq. 25), which breaks the structure, and the third update is inconsistent (Eq. 26).
#[test]
fn three_step_inconsistency_eqs_22_to_26() {
    for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
        for r in 0..5 {
            let noise = NormalisedNoise::draw(SEED, r, 3);
            let cfg = StaticConfig { steps: 3, ..StaticConfig::paper() };
            let run = static_robot(&cfg, &noise).expect("scenario");
            let mut ekf = GlobalEkf::new(config(form), &run.initial()).expect("ekf");
            let p0 = cfg.p0;

            ekf.update(&run.steps[0].observations, &KnownCorrespondences).expect("init");
            let f1 = ekf.features()[0].world_from_feature;
            let c = additive_joint(&ekf);
            // Eq. 22/23 (x̂_R = 0): P_θRθF = P_θR, P_θRxF = −ŷ_F P_θRθF, P_θRyF = x̂_F P_θRθF.
            assert!((c[(2, 2)] - p0).abs() < 1e-15 && (c[(2, 5)] - p0).abs() < 1e-15);
            assert!((c[(2, 3)] + f1.y * c[(2, 5)]).abs() < 1e-15);
            assert!((c[(2, 4)] - f1.x * c[(2, 5)]).abs() < 1e-15);

            // Eq. 20: the heading row of the gain of the second update is zero.
            let id = ekf.features()[0].id;
            let w2 = ekf.robot_gain(&run.steps[1].observations[0], id).expect("gain");
            assert!(w2.row(2).norm() < 1e-12, "{form:?}: W_θR = {}", w2.row(2));
            let cross = |ekf: &GlobalEkf| {
                let p = ekf.covariance();
                let (_, off, _) = ekf.layout()[0];
                segslam_geometry::nalgebra::Matrix3::from_fn(|i, j| p[(i, off + j)])
            };
            let c1 = cross(&ekf);
            ekf.update(&run.steps[1].observations, &KnownCorrespondences).expect("update 2");
            let g2 = ekf.robot();
            let f2 = ekf.features()[0].world_from_feature;
            // Eq. 24: the robot is untouched, its correlations with the feature too.
            assert!(g2.mean.theta.abs() < 1e-15, "{form:?}: heading moved {}", g2.mean.theta);
            assert!((g2.cov[(2, 2)] - p0).abs() < 1e-15, "{form:?}");
            assert!((cross(&ekf) - c1).amax() < 1e-15, "{form:?}");
            // Eq. 25: the feature moved, so the structure of Eq. 23 no longer holds at its
            // estimate (Eq. 26) and the next gain has a heading row.
            assert!((f2.to_vector() - f1.to_vector()).norm() > 1e-4, "{form:?}");
            let c2 = additive_joint(&ekf);
            let broken =
                (c2[(2, 3)] + f2.y * c2[(2, 5)]).abs() + (c2[(2, 4)] - f2.x * c2[(2, 5)]).abs();
            assert!(broken > 1e-7, "{form:?}: {broken:e}");
            let w3 = ekf.robot_gain(&run.steps[2].observations[0], id).expect("gain");
            assert!(w3.row(2).norm() > 1e-4, "{form:?}: W_θR = {}", w3.row(2));

            ekf.update(&run.steps[2].observations, &KnownCorrespondences).expect("update 3");
            let g3 = ekf.robot();
            assert!(g3.cov[(2, 2)] < p0 - 1e-8, "{form:?}: no drop at step 3 ({})", g3.cov[(2, 2)]);
            assert!(g3.mean.theta.abs() > 1e-6, "{form:?}: no spurious correction");
        }
    }
}

/// Eqs. 19-21: with P0 = 0 the estimate cannot move, whatever the sensor and landmark.
#[test]
fn zero_initial_heading_variance_is_consistent() {
    let noise = NormalisedNoise::draw(SEED, 0, 500);
    for sensor in Sensor::ALL {
        for landmark in StaticConfig::landmarks() {
            let cfg =
                StaticConfig { p0: 0.0, r: sensor.variance(), landmark, ..StaticConfig::paper() };
            for (theta, var) in static_var(&cfg, &noise, MeasurementForm::Implicit) {
                assert!(
                    theta.abs() < 1e-15 && var.abs() < 1e-15,
                    "{sensor:?} {landmark}: {theta} {var}"
                );
            }
        }
    }
}

fn mean_final_drop(runs: u64, cfg: &StaticConfig) -> f64 {
    let drops: Vec<f64> = (0..runs)
        .map(|r| {
            let noise = NormalisedNoise::draw(SEED, r, cfg.steps);
            let v = static_var(cfg, &noise, MeasurementForm::Implicit);
            1.0 - v[cfg.steps].1 / cfg.p0
        })
        .collect();
    drops.iter().sum::<f64>() / drops.len() as f64
}

/// Fig. 1 and Fig. 3: the spurious drop of the heading variance grows with P0 and with the
/// landmark's distance.
#[test]
fn covariance_drop_grows_with_p0_and_landmark_distance() {
    let base = StaticConfig { steps: 300, ..StaticConfig::paper() };
    let by_p0: Vec<f64> = StaticConfig::P0S[1..]
        .iter()
        .map(|&p0| mean_final_drop(8, &StaticConfig { p0, ..base }))
        .collect();
    assert!(by_p0.windows(2).all(|w| w[1] > 1.2 * w[0]), "{by_p0:?}");
    let by_distance: Vec<f64> = StaticConfig::landmarks()
        .iter()
        .map(|&landmark| mean_final_drop(8, &StaticConfig { landmark, ..base }))
        .collect();
    assert!(by_distance.windows(2).all(|w| w[1] > 1.2 * w[0]), "{by_distance:?}");
}

/// Fig. 2: fed the same noise values, a filter told of a more accurate sensor drops more.
/// With noise drawn with each sensor's own R (a right sensor model), the drop hardly depends
/// on R: our finding, see `docs/experiments.md`.
#[test]
fn sensor_accuracy_and_the_covariance_drop() {
    let base = StaticConfig { steps: 300, ..StaticConfig::paper() };
    let same: Vec<f64> = Sensor::ALL
        .iter()
        .map(|s| {
            mean_final_drop(
                8,
                &StaticConfig {
                    r: s.variance(),
                    noise_r: Some(Sensor::Sensor1.variance()),
                    ..base
                },
            )
        })
        .collect();
    // Sensor2 (6e-4) < Sensor3 (14e-4) < Sensor1 (24e-4) in R: drops in the other order.
    assert!(same[1] > 1.5 * same[2] && same[2] > 1.5 * same[0], "{same:?}");
    let own: Vec<f64> = Sensor::ALL
        .iter()
        .map(|s| mean_final_drop(8, &StaticConfig { r: s.variance(), ..base }))
        .collect();
    for d in &own {
        assert!((d - own[0]).abs() < 0.05 * own[0], "{own:?}");
    }
}

/// Fig. 4: deleting and re-initialising the landmark every 3 observations, the variance
/// follows `P(k) = P0 / (1 + c k P0)`, k counting updates; `1/P − 1/P0` does not depend on
/// P0 at all (the same `c` for every P0 of a run).
#[test]
fn reinitialisation_follows_the_hyperbolic_law() {
    for r in 0..4 {
        let noise = NormalisedNoise::draw(SEED, r, 500);
        let mut cs = Vec::new();
        for &p0 in &StaticConfig::P0S[1..] {
            let cfg = StaticConfig { p0, reinit_every: Some(3), ..StaticConfig::paper() };
            let v = static_var(&cfg, &noise, MeasurementForm::Implicit);
            let samples: Vec<(f64, f64)> = v
                .iter()
                .enumerate()
                .map(|(obs, (_, var))| ((obs - obs.div_ceil(3)) as f64, *var))
                .collect();
            let fit = fit_hyperbolic_law(p0, &samples).expect("fit");
            assert!(fit.max_rel_error < 0.25, "run {r} P0 {p0}: {fit:?}");
            cs.push(fit.c);
        }
        assert!(cs.iter().all(|c| (c - cs[0]).abs() < 1e-6 * cs[0]), "{cs:?}");
        assert!((0.3..1.2).contains(&cs[0]), "c = {}", cs[0]);
    }
}

/// Figs. 6-7 at full size (1000 steps, 100 m), 8 runs; with the robocentric EKF of
/// Section 3.3 beside the paper's reference local EKF.
#[test]
fn moving_robot_global_saturates_local_and_robocentric_stay_consistent() {
    let runs = 8;
    let cfg = MovingConfig::paper();
    let names = ["odometry", "ekf", "local-ekf", "robocentric"];
    let mut var = [[0.0; 3]; 4]; // [estimator][step 250, 500, 1000] mean over runs
    let mut nees: [Vec<Vec<f64>>; 4] = Default::default();
    for r in 0..runs {
        let run =
            moving_robot(&cfg, &NormalisedNoise::draw(SEED, r, cfg.steps + 1)).expect("scenario");
        let init = run.initial();
        let mut ests: [Box<dyn Estimator>; 4] = [
            Box::new(DeadReckoning::new(&init).expect("dr")),
            Box::new(GlobalEkf::new(EkfConfig::paper(), &init).expect("ekf")),
            Box::new(LocalEkf::new(EkfConfig::paper(), &init).expect("local")),
            Box::new(Robocentric::new(EkfConfig::paper(), &init).expect("robocentric")),
        ];
        for (e, est) in ests.iter_mut().enumerate() {
            assert_eq!(est.name(), names[e]);
            let tr = drive(est.as_mut(), &run);
            // tr[0] is the initial estimate, tr[k + 1] the one after step k.
            for (i, k) in [250, 500, 1000].iter().enumerate() {
                var[e][i] += tr[k + 1].cov[(2, 2)] / runs as f64;
            }
            nees[e].push(
                tr.iter()
                    .skip(2)
                    .zip(run.steps.iter().skip(1))
                    .map(|(g, s)| pose_nees(g, &s.truth).expect("pd"))
                    .collect(),
            );
        }
    }
    let [odo, global, local, robocentric] = var;
    // Odometry and the local EKF grow linearly: doubling the distance doubles the variance
    // (odometry exactly 2.5e-5 per step).
    assert!((odo[2] - 0.025).abs() < 1e-9, "{odo:?}");
    assert!(local[2] / local[1] > 1.8 && local[2] / local[1] < 2.2, "{local:?}");
    assert!(local[2] < 0.8 * odo[2]);
    // The robocentric EKF grows the same way: with the robot at the origin and no robot
    // uncertainty at any update, it does not gain the spurious angular information.
    let rc = robocentric[2] / robocentric[1];
    assert!(rc > 1.8 && rc < 2.2, "{robocentric:?}");
    assert!(robocentric[2] < 0.8 * odo[2] && robocentric[2] > 3.0 * global[2]);
    // The global EKF saturates far below both (the paper: about 0.006 rad²).
    assert!(global[2] / global[1] < 1.3, "{global:?}");
    assert!(global[2] < 0.01 && global[2] < 0.3 * local[2], "{global:?}");
    // Fig. 7: the global EKF's NEES leaves the chi-square bound; the local EKF's stays near
    // the distribution's median (2.37 for 3 dof).
    let mc: Vec<MonteCarloNees> =
        nees.iter().map(|n| MonteCarloNees::from_runs(n, 3, 0.95).expect("stats")).collect();
    let last = cfg.steps - 1;
    assert!(mc[1].median[last] > 3.0 * mc[1].single_run_bound, "global {}", mc[1].median[last]);
    assert!(mc[1].median[499] > mc[1].single_run_bound, "global at 50 m {}", mc[1].median[499]);
    // The local EKF (like the odometry) drifts slowly above 2.37 at 100 m, where a first-order
    // Gaussian of the world pose is a poor model (docs/experiments.md, Fig. 7); it stays two
    // orders of magnitude below the global EKF.
    let local_median_of_medians = segslam_eval::nees::median(&mc[2].median);
    assert!((1.0..4.5).contains(&local_median_of_medians), "local {local_median_of_medians}");
    assert!(mc[2].median[last] < 0.05 * mc[1].median[last], "local {}", mc[2].median[last]);
    assert!(mc[2].median[last] < 2.0 * mc[2].single_run_bound, "local {}", mc[2].median[last]);
    let rc_median_of_medians = segslam_eval::nees::median(&mc[3].median);
    assert!((1.0..4.5).contains(&rc_median_of_medians), "robocentric {rc_median_of_medians}");
    assert!(mc[3].median[last] < 0.05 * mc[1].median[last], "robocentric {}", mc[3].median[last]);
    assert!(
        mc[3].median[last] < 2.0 * mc[3].single_run_bound,
        "robocentric {}",
        mc[3].median[last]
    );
    // Early on (first 10 m) both EKFs agree with each other (the paper: "very similar during
    // the first 30 m").
    assert!(mc[1].median[99] < mc[1].single_run_bound, "global at 10 m {}", mc[1].median[99]);
}
