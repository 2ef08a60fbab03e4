//! Range-bearing point landmarks through the EKF core: against a dense textbook EKF written
//! here, batched against sequential updates, consistency over Monte Carlo runs, and every
//! associator (known ids, NN, JCBB) on a simulated run.

use segslam_association::{
    Associator, Jcbb, JcbbConfig, KnownCorrespondences, NearestNeighbour, NnConfig,
};
use segslam_estimators::{
    EkfConfig, Estimator, GlobalEkf, MeasurementForm, RangeBearing, Robocentric,
};
use segslam_eval::nees::{anees_band, pose_nees};
use segslam_geometry::nalgebra::{DMatrix, DVector, Matrix3};
use segslam_geometry::{Gaussian, Observation, Pose2, angle_diff, wrap_angle};
use segslam_sim::rblog::{RbSimConfig, RbSimRun, simulate_rb};

fn known_start() -> Gaussian<Pose2> {
    Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid")
}

fn q_of(c: &RbSimConfig) -> Matrix3<f64> {
    Matrix3::from_diagonal(&c.odometry_sd.map(|s| s * s).into())
}

fn observations(sensor: &RangeBearing, run: &RbSimRun, k: usize) -> Vec<Observation> {
    run.steps[k]
        .observations
        .iter()
        .map(|o| sensor.observation(o.range, o.bearing, Some(o.id)).expect("valid reading"))
        .collect()
}

/// A short run of a small field with small noise.
fn small_config(seed: u64, noise: f64) -> RbSimConfig {
    RbSimConfig {
        landmarks: 25,
        width: 3.0,
        height: 2.0,
        field_margin: 2.0,
        min_separation: 0.5,
        laps: 1,
        step_length: 0.1,
        turn_step: 0.2,
        odometry_sd: [noise, noise, 0.2 * noise],
        range_sd: noise,
        bearing_sd: 0.5 * noise,
        min_range: 0.1,
        max_range: 3.0,
        field_of_view: std::f64::consts::PI,
        seed,
    }
}

/// The textbook EKF-SLAM with range-bearing landmarks: state `[x, y, θ, l1x, l1y, ...]`
/// (world frame, additive), dense matrices, no SPMap.
struct DenseEkf {
    x: DVector<f64>,
    p: DMatrix<f64>,
    ids: Vec<u64>,
}

impl DenseEkf {
    fn predict(&mut self, u: &Pose2, q: &Matrix3<f64>) {
        let (s, c) = self.x[2].sin_cos();
        let n = self.x.len();
        let mut f = DMatrix::identity(n, n);
        f[(0, 2)] = -s * u.x - c * u.y;
        f[(1, 2)] = c * u.x - s * u.y;
        let mut g = DMatrix::zeros(n, 3);
        g[(0, 0)] = c;
        g[(0, 1)] = -s;
        g[(1, 0)] = s;
        g[(1, 1)] = c;
        g[(2, 2)] = 1.0;
        let qd = DMatrix::from_fn(3, 3, |i, j| q[(i, j)]);
        self.x[0] += c * u.x - s * u.y;
        self.x[1] += s * u.x + c * u.y;
        self.x[2] = wrap_angle(self.x[2] + u.theta);
        self.p = &f * &self.p * f.transpose() + &g * qd * g.transpose();
    }

    /// One batched update with every observation of a known landmark, then the new ones.
    fn update(&mut self, obs: &[(u64, f64, f64)], r: &DMatrix<f64>) {
        let known: Vec<(usize, f64, f64)> = obs
            .iter()
            .filter_map(|&(id, rg, b)| self.ids.iter().position(|&i| i == id).map(|k| (k, rg, b)))
            .collect();
        let n = self.x.len();
        if !known.is_empty() {
            let m = 2 * known.len();
            let mut h = DMatrix::zeros(m, n);
            let mut nu = DVector::zeros(m);
            let mut rr = DMatrix::zeros(m, m);
            for (q, &(k, rg, b)) in known.iter().enumerate() {
                let (lx, ly) = (self.x[3 + 2 * k], self.x[4 + 2 * k]);
                let (dx, dy) = (lx - self.x[0], ly - self.x[1]);
                let d2 = dx * dx + dy * dy;
                let d = d2.sqrt();
                nu[2 * q] = rg - d;
                nu[2 * q + 1] = angle_diff(b, dy.atan2(dx) - self.x[2]);
                let rows = [
                    [-dx / d, -dy / d, 0.0, dx / d, dy / d],
                    [dy / d2, -dx / d2, -1.0, -dy / d2, dx / d2],
                ];
                for (r, row) in rows.iter().enumerate() {
                    for k2 in 0..3 {
                        h[(2 * q + r, k2)] = row[k2];
                    }
                    h[(2 * q + r, 3 + 2 * k)] = row[3];
                    h[(2 * q + r, 4 + 2 * k)] = row[4];
                }
                rr.view_mut((2 * q, 2 * q), (2, 2)).copy_from(r);
            }
            let s = &h * &self.p * h.transpose() + rr;
            let k = &self.p * h.transpose() * s.try_inverse().expect("S invertible");
            self.x += &k * nu;
            self.x[2] = wrap_angle(self.x[2]);
            self.p = &self.p - &k * &h * &self.p;
            self.p = 0.5 * (&self.p + self.p.transpose());
        }
        let new: Vec<(u64, f64, f64)> =
            obs.iter().copied().filter(|o| !self.ids.contains(&o.0)).collect();
        for (id, rg, b) in new {
            let n = self.x.len();
            let a = self.x[2] + b;
            let (s, c) = a.sin_cos();
            let mut gx = DMatrix::zeros(2, n);
            gx[(0, 0)] = 1.0;
            gx[(1, 1)] = 1.0;
            gx[(0, 2)] = -rg * s;
            gx[(1, 2)] = rg * c;
            let gz = DMatrix::from_row_slice(2, 2, &[c, -rg * s, s, rg * c]);
            let pxl = &self.p * gx.transpose();
            let pll = &gx * &self.p * gx.transpose() + &gz * r * gz.transpose();
            let mut p = DMatrix::zeros(n + 2, n + 2);
            p.view_mut((0, 0), (n, n)).copy_from(&self.p);
            p.view_mut((0, n), (n, 2)).copy_from(&pxl);
            p.view_mut((n, 0), (2, n)).copy_from(&pxl.transpose());
            p.view_mut((n, n), (2, 2)).copy_from(&pll);
            self.p = p;
            let lx = self.x[0] + rg * c;
            let ly = self.x[1] + rg * s;
            self.x = self.x.clone().insert_rows(n, 2, 0.0);
            self.x[n] = lx;
            self.x[n + 1] = ly;
            self.ids.push(id);
        }
    }
}

/// The SPMap state of `ekf` in the reference's additive coordinates: mean, and
/// `T P Tᵀ` with `T` the rotation of each perturbation's frame.
fn additive_state(ekf: &GlobalEkf) -> (DVector<f64>, DMatrix<f64>) {
    let robot = ekf.robot();
    let features = ekf.features();
    let p = ekf.covariance();
    let n = p.nrows();
    let mut t = DMatrix::zeros(n, n);
    let mut rot = |o: usize, theta: f64| {
        let (s, c) = theta.sin_cos();
        t[(o, o)] = c;
        t[(o, o + 1)] = -s;
        t[(o + 1, o)] = s;
        t[(o + 1, o + 1)] = c;
    };
    // The robot perturbation is in the robot frame; each point's in its own frame.
    rot(0, robot.mean.theta);
    let layout = ekf.layout();
    for (f, (_, offset, _)) in features.iter().zip(&layout) {
        rot(*offset, f.world_from_feature.theta);
    }
    t[(2, 2)] = 1.0;
    let pm = DMatrix::from_fn(n, n, |i, j| p[(i, j)]);
    let mut x = DVector::zeros(n);
    x[0] = robot.mean.x;
    x[1] = robot.mean.y;
    x[2] = robot.mean.theta;
    for (f, (_, offset, _)) in features.iter().zip(&layout) {
        x[*offset] = f.world_from_feature.x;
        x[*offset + 1] = f.world_from_feature.y;
    }
    (x, &t * pm * t.transpose())
}

/// Runs the SPMap EKF and the dense reference side by side on `c` with known ids; returns
/// the largest state difference, the largest covariance difference and the covariance scale
/// (its largest entry) over all steps.
fn against_dense(c: &RbSimConfig) -> (f64, f64, f64) {
    let run = simulate_rb(c).expect("sim");
    let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
    let r = DMatrix::from_fn(2, 2, |i, j| sensor.covariance()[(i, j)]);
    let mut ekf = GlobalEkf::new(EkfConfig::range_bearing_known(), &known_start()).expect("ekf");
    let mut dense = DenseEkf { x: DVector::zeros(3), p: DMatrix::zeros(3, 3), ids: Vec::new() };
    let q = q_of(c);
    let (mut dx_max, mut dp_max, mut scale): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..run.steps.len() {
        let u = run.steps[k].odometry;
        ekf.predict(&u, &q).expect("predict");
        dense.predict(&u, &q);
        ekf.update(&observations(&sensor, &run, k), &KnownCorrespondences).expect("update");
        let obs: Vec<(u64, f64, f64)> =
            run.steps[k].observations.iter().map(|o| (o.id, o.range, o.bearing)).collect();
        dense.update(&obs, &r);
        let labels: Vec<u64> = ekf.features().iter().map(|f| f.label.expect("labelled")).collect();
        assert_eq!(labels, dense.ids, "step {k}: the same landmarks in the same order");
        let (x, p) = additive_state(&ekf);
        for i in 0..x.len() {
            let d = if i == 2 { angle_diff(x[i], dense.x[i]) } else { x[i] - dense.x[i] };
            dx_max = dx_max.max(d.abs());
        }
        dp_max = dp_max.max((&p - &dense.p).amax());
        scale = scale.max(dense.p.amax());
    }
    assert!(dense.ids.len() >= 10, "a real map: {} landmarks", dense.ids.len());
    (dx_max, dp_max, scale)
}

#[test]
fn known_ids_match_a_dense_reference_ekf() {
    // Linear-Gaussian in the robot's heading (known exactly: no heading noise), tiny noise
    // otherwise: the two filters linearise at the same points and must agree to rounding.
    let c = RbSimConfig { odometry_sd: [1e-3, 1e-3, 0.0], ..small_config(11, 1e-3) };
    let (dx, dp, scale) = against_dense(&c);
    println!("heading known: state {dx:.2e}, covariance {dp:.2e} (scale {scale:.2e})");
    assert!(dx < 1e-9, "state differs by {dx:e}");
    assert!(dp < 1e-9 * scale, "covariance differs by {dp:e} (scale {scale:e})");
    // Tiny noise everywhere, heading uncertain too: SPMap keeps the covariance in the frame
    // of the estimate it linearised at and resets the perturbation after the correction,
    // where the textbook EKF adds the correction; the two differ at second order (heading
    // correction x covariance), here about 4e-8 m over one lap at σ = 1e-4.
    let c = small_config(11, 1e-4);
    let (dx, dp, scale) = against_dense(&c);
    println!("tiny noise: state {dx:.2e}, covariance {dp:.2e} (scale {scale:.2e})");
    assert!(dx < 1e-6, "state differs by {dx:e}");
    assert!(dp < 1e-4 * scale, "covariance differs by {dp:e} (scale {scale:e})");
}

#[test]
fn a_batched_update_equals_sequential_updates() {
    // Linear-Gaussian: Cartesian point observations (the explicit form, linear in the
    // positions) and the heading known exactly. Sequential updates re-linearise at the
    // updated estimate, which changes nothing when the model is linear.
    let c = RbSimConfig { odometry_sd: [0.01, 0.01, 0.0], ..small_config(12, 0.01) };
    let run = simulate_rb(&c).expect("sim");
    let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
    let config = EkfConfig { measurement: MeasurementForm::Explicit, ..EkfConfig::paper() };
    let mut ekf = GlobalEkf::new(config, &known_start()).expect("ekf");
    let q = q_of(&c);
    let (mut compared, mut worst) = (0, 0.0f64);
    for k in 0..run.steps.len() {
        ekf.predict(&run.steps[k].odometry, &q).expect("predict");
        let obs = observations(&sensor, &run, k);
        let (known, new): (Vec<Observation>, Vec<Observation>) =
            obs.iter().partition(|o| o.id.and_then(|id| ekf.find_labelled(id)).is_some());
        if known.len() >= 4 {
            let mut seq = ekf.clone();
            let batched = ekf.update(&known, &KnownCorrespondences).expect("batched");
            assert_eq!((batched.paired.len(), batched.nis_dof), (known.len(), 2 * known.len()));
            let mut nis = 0.0;
            for o in &known {
                nis += seq.update(std::slice::from_ref(o), &KnownCorrespondences).expect("one").nis;
            }
            let (a, b) = (ekf.covariance(), seq.covariance());
            let scale = (0..a.nrows()).map(|i| a[(i, i)]).fold(0.0, f64::max);
            for j in 0..a.ncols() {
                for i in 0..a.nrows() {
                    let d = (a[(i, j)] - b[(i, j)]).abs();
                    worst = worst.max(d / scale);
                    assert!(
                        d < 1e-9 * scale,
                        "step {k}: P({i},{j}) {} vs {}",
                        a[(i, j)],
                        b[(i, j)]
                    );
                }
            }
            // The NIS of the batch is the sum of the sequential ones (innovations whitened).
            assert!((batched.nis - nis).abs() < 1e-9 * (1.0 + nis), "{} vs {nis}", batched.nis);
            let (ra, rb) = (ekf.robot().mean, seq.robot().mean);
            assert!((ra.translation() - rb.translation()).norm() < 1e-9);
            assert!(angle_diff(ra.theta, rb.theta).abs() < 1e-12);
            for (fa, fb) in ekf.features().iter().zip(seq.features()) {
                let d = (fa.world_from_feature.translation() - fb.world_from_feature.translation())
                    .norm();
                assert!(d < 1e-9, "step {k}: feature {:?} moved differently by {d:e}", fa.id);
            }
            compared += 1;
            ekf.update(&new, &KnownCorrespondences).expect("new ones");
        } else {
            ekf.update(&obs, &KnownCorrespondences).expect("update");
        }
    }
    println!("{compared} steps compared, largest relative covariance difference {worst:.2e}");
    assert!(compared >= 20, "compared {compared} steps");
}

/// The robot's NEES at mid-run and at the end of each of 50 short, benign runs (one lap of
/// a small field, known ids) of the estimator `make` builds, and the 95 % ANEES band.
fn nees_over_50_runs(
    make: fn(&Gaussian<Pose2>) -> Box<dyn Estimator>,
) -> (Vec<f64>, Vec<f64>, segslam_eval::nees::Band) {
    let runs = 50;
    let (mut mids, mut finals) = (Vec::new(), Vec::new());
    for seed in 0..runs {
        let c = RbSimConfig { laps: 1, turn_step: 0.3, ..small_config(1000 + seed, 0.01) };
        let run = simulate_rb(&c).expect("sim");
        let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
        let mut est = make(&known_start());
        let q = q_of(&c);
        let mid = run.steps.len() / 2;
        for k in 0..run.steps.len() {
            est.predict(&run.steps[k].odometry, &q).expect("predict");
            est.update(&observations(&sensor, &run, k), &KnownCorrespondences).expect("update");
            if k == mid {
                mids.push(pose_nees(&est.robot(), &run.steps[k].truth).expect("nees"));
            }
        }
        let last = run.steps.last().expect("steps");
        finals.push(pose_nees(&est.robot(), &last.truth).expect("nees"));
    }
    (mids, finals, anees_band(3, runs as usize, 0.95).expect("band"))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn robot_anees_is_within_the_95_percent_band_over_50_runs() {
    let (mids, finals, band) = nees_over_50_runs(|g| {
        Box::new(GlobalEkf::new(EkfConfig::range_bearing_known(), g).expect("ekf"))
    });
    let (a_mid, a_final) = (mean(&mids), mean(&finals));
    println!(
        "ANEES over 50 runs: mid-run {a_mid:.3}, final {a_final:.3}, 95% band [{:.3}, {:.3}]",
        band.lower, band.upper
    );
    assert!(band.contains(a_mid), "mid-run ANEES {a_mid} outside {band:?}");
    assert!(band.contains(a_final), "final ANEES {a_final} outside {band:?}");
}

/// Runs the standard field's first lap with `associator`; returns (pairings, wrong pairings,
/// landmarks mapped, final position error).
fn run_with(associator: &dyn Associator, config: EkfConfig) -> (usize, usize, usize, f64) {
    let c = RbSimConfig { laps: 1, landmarks: 120, ..RbSimConfig::standard(3) };
    let run = simulate_rb(&c).expect("sim");
    let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
    let mut ekf = GlobalEkf::new(config, &known_start()).expect("ekf");
    let q = q_of(&c);
    let (mut paired, mut wrong) = (0, 0);
    for k in 0..run.steps.len() {
        ekf.predict(&run.steps[k].odometry, &q).expect("predict");
        let obs = observations(&sensor, &run, k);
        let report = ekf.update(&obs, associator).expect("update");
        for (i, id) in &report.paired {
            paired += 1;
            if ekf.feature(*id).and_then(|f| f.label) != obs[*i].id {
                wrong += 1;
            }
        }
    }
    let last = run.steps.last().expect("steps").truth;
    let err = (ekf.robot().mean.translation() - last.translation()).norm();
    (paired, wrong, ekf.num_features(), err)
}

#[test]
fn known_ids_nn_and_jcbb_all_map_the_field() {
    let nn = NearestNeighbour::new(NnConfig::one_to_one()).expect("nn");
    let jcbb = Jcbb::new(JcbbConfig::paper()).expect("jcbb");
    let known = run_with(&KnownCorrespondences, EkfConfig::range_bearing_known());
    let seen = known.2;
    let cases = [
        ("known", &KnownCorrespondences as &dyn Associator, EkfConfig::range_bearing_known()),
        ("nn", &nn, EkfConfig::range_bearing()),
        ("jcbb", &jcbb, EkfConfig::range_bearing()),
    ];
    for (name, a, config) in cases {
        let (paired, wrong, mapped, err) = run_with(a, config);
        println!(
            "{name}: {paired} pairings, {wrong} wrong, {mapped} landmarks mapped ({seen} seen), final error {err:.3} m"
        );
        assert!(paired > 5000, "{name}: {paired} pairings");
        assert!(wrong * 200 <= paired, "{name}: {wrong} wrong of {paired}");
        // A landmark the associator failed to recognise is mapped twice; the duplicate
        // guard at 0.99999 catches them (without a guard NN maps 264 for 103).
        assert!(mapped <= seen + 2, "{name}: {mapped} landmarks for {seen}");
        assert!(err < 0.5, "{name}: final position error {err} m");
    }
    assert_eq!(known.1, 0, "known ids never pair wrongly");
}

#[test]
fn the_point_distance_gate_closes_no_compatible_pairing() {
    // NN at a wide gate, with and without the estimator's geometric gate: the same
    // pairings at every step (the gate only spares the statistical test of far pairs).
    let wide = |geometric| {
        let mut c = NnConfig::one_to_one();
        c.gating.confidence = 0.9999;
        c.gating.geometric = geometric;
        NearestNeighbour::new(c).expect("nn")
    };
    let (with, without) = (wide(true), wide(false));
    let c = RbSimConfig { laps: 1, landmarks: 80, ..RbSimConfig::standard(4) };
    let run = simulate_rb(&c).expect("sim");
    let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
    let mut a = GlobalEkf::new(EkfConfig::range_bearing(), &known_start()).expect("ekf");
    let mut b = a.clone();
    let q = q_of(&c);
    let mut pairings = 0;
    for k in 0..run.steps.len() {
        let obs = observations(&sensor, &run, k);
        a.predict(&run.steps[k].odometry, &q).expect("predict");
        b.predict(&run.steps[k].odometry, &q).expect("predict");
        let ra = a.update(&obs, &with).expect("update");
        let rb = b.update(&obs, &without).expect("update");
        assert_eq!(ra.paired, rb.paired, "step {k}");
        assert_eq!(ra.added, rb.added, "step {k}");
        pairings += ra.paired.len();
    }
    assert!(pairings > 1000, "{pairings} pairings");
}

/// The robocentric EKF keeps the map in the robot's frame, the global one in the world's;
/// where the models are linear (heading known exactly, tiny noise) the world-frame robot and
/// landmarks of the two must agree to rounding at every step.
#[test]
fn robocentric_agrees_with_the_global_ekf_where_the_model_is_linear() {
    let c = RbSimConfig { odometry_sd: [1e-3, 1e-3, 0.0], ..small_config(13, 1e-3) };
    let run = simulate_rb(&c).expect("sim");
    let sensor = RangeBearing::new(c.range_sd, c.bearing_sd).expect("sensor");
    let config = EkfConfig::range_bearing_known();
    let mut global = GlobalEkf::new(config, &known_start()).expect("ekf");
    let mut rc = Robocentric::new(config, &known_start()).expect("robocentric");
    let q = q_of(&c);
    let (mut dx, mut dp, mut df): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..run.steps.len() {
        let obs = observations(&sensor, &run, k);
        for est in [&mut global as &mut dyn Estimator, &mut rc] {
            est.predict(&run.steps[k].odometry, &q).expect("predict");
            est.update(&obs, &KnownCorrespondences).expect("update");
        }
        let (a, b) = (global.robot(), rc.robot());
        dx = dx.max((a.mean.translation() - b.mean.translation()).norm());
        dx = dx.max(angle_diff(a.mean.theta, b.mean.theta).abs());
        dp = dp.max((a.cov - b.cov).amax() / (1e-12 + a.cov.amax()));
        let (fa, fb) = (global.features(), rc.features());
        assert_eq!(fa.len(), fb.len(), "step {k}");
        for (f, g) in fa.iter().zip(&fb) {
            assert_eq!(f.label, g.label);
            df = df.max(
                (f.world_from_feature.translation() - g.world_from_feature.translation()).norm(),
            );
        }
    }
    println!("robot {dx:.2e} m, covariance {dp:.2e} (relative), landmarks {df:.2e} m");
    assert_eq!(rc.base_changes(), run.steps.len());
    assert!(dx < 1e-9 && df < 1e-9, "robot {dx:e}, landmarks {df:e}");
    assert!(dp < 1e-9, "covariance {dp:e}");
}

/// Consistency of the robocentric EKF over 50 short runs, as for the global one.
#[test]
fn robocentric_robot_anees_over_50_runs() {
    let (_, finals, band) = nees_over_50_runs(|g| {
        Box::new(Robocentric::new(EkfConfig::range_bearing_known(), g).expect("robocentric"))
    });
    let a = mean(&finals);
    println!("robocentric final ANEES {a:.3}, band [{:.3}, {:.3}]", band.lower, band.upper);
    assert!(band.contains(a), "final ANEES {a} outside {band:?}");
}
