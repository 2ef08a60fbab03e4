//! The paper's additive world-frame EKF (Section 2, Eqs. 5-14; `StateForm::Additive`)
//! against an independent dense implementation with numeric Jacobians, and the paper's
//! Section 2 claims asserted on the additive form.
//!
//! The reference is written from the equations alone: the state is the stacked world
//! locations `[x_R, x_F2, ...]`, `P` a dense nalgebra matrix; prediction
//! `P ← F_x P F_xᵀ + F_u Q F_uᵀ` and augmentation `G_x P G_xᵀ + G_z R G_zᵀ`, with every
//! Jacobian by central differences of `⊕`; the update stacks the scan's pairing constraints
//! `h = ⊖(x_R ⊕ z) ⊕ x_F` (the implicit form, all three rows for an oriented point) with
//! numeric `H_x`, `H_z`, and applies `x̂ ← x̂ − W ĥ`, `P ← (I − W H) P` symmetrised.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{
    EkfConfig, Estimator, GlobalEkf, LocalEkf, MeasurementForm, StateForm, StepInput,
};
use segslam_eval::nees::{MonteCarloNees, pose_nees};
use segslam_geometry::{Gaussian, Observation, Pose2, wrap_angle};
use segslam_sim::consistency::{
    MovingConfig, NormalisedNoise, Sensor, StaticConfig, max_relative_spread, moving_robot,
    static_robot,
};

const STEP: f64 = 1e-6;

/// Central differences of `f` (angle rows `angles` wrapped) at `x0`.
fn jacobian(f: &dyn Fn(&[f64]) -> Vec<f64>, x0: &[f64], angles: &[usize]) -> DMatrix<f64> {
    let m = f(x0).len();
    let mut j = DMatrix::zeros(m, x0.len());
    for k in 0..x0.len() {
        let (mut a, mut b) = (x0.to_vec(), x0.to_vec());
        a[k] += STEP;
        b[k] -= STEP;
        let (fa, fb) = (f(&a), f(&b));
        for i in 0..m {
            let d = fa[i] - fb[i];
            j[(i, k)] = if angles.contains(&i) { wrap_angle(d) } else { d } / (2.0 * STEP);
        }
    }
    j
}

fn pose(v: &[f64]) -> Pose2 {
    Pose2::new(v[0], v[1], v[2])
}

fn vec3(p: &Pose2) -> Vec<f64> {
    vec![p.x, p.y, p.theta]
}

/// The dense reference: robot and oriented points, additive world errors.
struct Dense {
    x: DVector<f64>,
    p: DMatrix<f64>,
    labels: Vec<u64>,
}

impl Dense {
    fn new(initial: &Gaussian<Pose2>) -> Self {
        let x = DVector::from_vec(vec3(&initial.mean));
        let p = DMatrix::from_fn(3, 3, |i, j| initial.cov[(i, j)]);
        Self { x, p, labels: Vec::new() }
    }

    fn robot(&self) -> Pose2 {
        pose(&self.x.as_slice()[0..3])
    }

    fn predict(&mut self, u: &Pose2, q: &Matrix3<f64>) {
        let n = self.x.len();
        let r = self.robot();
        let fx = jacobian(&|v| vec3(&pose(v).compose(u)), &vec3(&r), &[2]);
        let fu = jacobian(&|v| vec3(&r.compose(&pose(v))), &vec3(u), &[2]);
        let mut f = DMatrix::identity(n, n);
        f.view_mut((0, 0), (3, 3)).copy_from(&fx);
        let mut g = DMatrix::zeros(n, 3);
        g.view_mut((0, 0), (3, 3)).copy_from(&fu);
        let q = DMatrix::from_fn(3, 3, |i, j| q[(i, j)]);
        self.p = &f * &self.p * f.transpose() + &g * q * g.transpose();
        let moved = r.compose(u);
        self.x.as_mut_slice()[0..3].copy_from_slice(&vec3(&moved));
    }

    fn forget(&mut self, label: u64) {
        let Some(k) = self.labels.iter().position(|&l| l == label) else { return };
        let o = 3 + 3 * k;
        let keep: Vec<usize> = (0..self.x.len()).filter(|i| *i < o || *i >= o + 3).collect();
        self.x = DVector::from_fn(keep.len(), |i, _| self.x[keep[i]]);
        self.p = DMatrix::from_fn(keep.len(), keep.len(), |i, j| self.p[(keep[i], keep[j])]);
        self.labels.remove(k);
    }

    /// `h = ⊖(x_R ⊕ z) ⊕ x_F` for feature `k`, as a function of the whole state and of the
    /// observation's perturbation `p_E` (`z = ẑ ⊕ p_E`).
    fn h(state: &[f64], k: usize, z: &Pose2, pe: &[f64]) -> Vec<f64> {
        let r = pose(&state[0..3]);
        let f = pose(&state[3 + 3 * k..6 + 3 * k]);
        let zz = z.compose(&pose(pe));
        vec3(&r.compose(&zz).between(&f))
    }

    fn update(&mut self, obs: &[Observation]) {
        let n = self.x.len();
        let paired: Vec<(usize, &Observation)> = obs
            .iter()
            .filter_map(|o| self.labels.iter().position(|&l| Some(l) == o.id).map(|k| (k, o)))
            .collect();
        if !paired.is_empty() {
            let m = 3 * paired.len();
            let mut h = DVector::zeros(m);
            let mut hx = DMatrix::zeros(m, n);
            let mut noise = DMatrix::zeros(m, m);
            let state = self.x.as_slice().to_vec();
            for (i, (k, o)) in paired.iter().enumerate() {
                let z = o.robot_from_feature;
                let hi = Self::h(&state, *k, &z, &[0.0; 3]);
                let ji = jacobian(&|v| Self::h(v, *k, &z, &[0.0; 3]), &state, &[2]);
                let je = jacobian(&|v| Self::h(&state, *k, &z, v), &[0.0; 3], &[2]);
                let r = DMatrix::from_fn(3, 3, |a, b| o.cov[(a, b)]);
                for a in 0..3 {
                    h[3 * i + a] = if a == 2 { wrap_angle(hi[a]) } else { hi[a] };
                }
                hx.view_mut((3 * i, 0), (3, n)).copy_from(&ji);
                noise.view_mut((3 * i, 3 * i), (3, 3)).copy_from(&(&je * r * je.transpose()));
            }
            let s = &hx * &self.p * hx.transpose() + noise;
            let w = &self.p * hx.transpose() * s.clone().cholesky().expect("S pd").inverse();
            let dx = -(&w * &h);
            for i in 0..n {
                self.x[i] += dx[i];
            }
            for i in (2..n).step_by(3) {
                self.x[i] = wrap_angle(self.x[i]);
            }
            let i_wh = DMatrix::identity(n, n) - &w * &hx;
            let p = i_wh * &self.p;
            self.p = 0.5 * (&p + p.transpose());
        }
        let new: Vec<&Observation> =
            obs.iter().filter(|o| !self.labels.contains(&o.id.expect("labelled"))).collect();
        for o in new {
            let n = self.x.len();
            let r = self.robot();
            let z = o.robot_from_feature;
            let gx = jacobian(&|v| vec3(&pose(v).compose(&z)), &vec3(&r), &[2]);
            let gz = jacobian(&|v| vec3(&r.compose(&z.compose(&pose(v)))), &[0.0; 3], &[2]);
            let rr = DMatrix::from_fn(3, 3, |a, b| o.cov[(a, b)]);
            let prr = self.p.view((0, 0), (3, 3)).into_owned();
            let pfx = &gx * self.p.view((0, 0), (3, n));
            let pff = &gx * prr * gx.transpose() + &gz * rr * gz.transpose();
            let mut p = DMatrix::zeros(n + 3, n + 3);
            p.view_mut((0, 0), (n, n)).copy_from(&self.p);
            p.view_mut((n, 0), (3, n)).copy_from(&pfx);
            p.view_mut((0, n), (n, 3)).copy_from(&pfx.transpose());
            p.view_mut((n, n), (3, 3)).copy_from(&(0.5 * (&pff + pff.transpose())));
            self.p = p;
            let f = r.compose(&z);
            self.x = DVector::from_iterator(n + 3, self.x.iter().copied().chain(vec3(&f)));
            self.labels.push(o.id.expect("labelled"));
        }
    }
}

fn additive(form: MeasurementForm) -> EkfConfig {
    EkfConfig { state_form: StateForm::Additive, measurement: form, ..EkfConfig::paper() }
}

fn input(s: &segslam_sim::consistency::ScenarioStep) -> StepInput<'_> {
    StepInput {
        odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
        forget: &s.forget,
        observations: &s.observations,
    }
}

#[test]
fn the_core_is_the_papers_additive_ekf() {
    // The moving robot, 300 steps (30 oriented points, each forgotten when it leaves the
    // range), three noise draws.
    let cfg = MovingConfig { steps: 300, ..MovingConfig::paper() };
    let mut worst = (0.0f64, 0.0f64);
    for r in 0..3 {
        let run = moving_robot(&cfg, &NormalisedNoise::draw(99, r, cfg.steps + 1)).expect("run");
        let mut ekf =
            GlobalEkf::new(additive(MeasurementForm::Implicit), &run.initial()).expect("ekf");
        let mut dense = Dense::new(&run.initial());
        for (k, s) in run.steps.iter().enumerate() {
            ekf.step(&input(s), &KnownCorrespondences).expect("step");
            if let Some((u, q)) = &s.odometry {
                dense.predict(u, q);
            }
            for &l in &s.forget {
                dense.forget(l);
            }
            dense.update(&s.observations);
            let (a, b) = (ekf.robot(), dense.robot());
            let dm = (a.mean.to_vector() - b.to_vector()).amax();
            let pd = DMatrix::from_fn(3, 3, |i, j| dense.p[(i, j)]);
            let dc = (0..3)
                .flat_map(|i| (0..3).map(move |j| (i, j)))
                .map(|(i, j)| (a.cov[(i, j)] - pd[(i, j)]).abs())
                .fold(0.0, f64::max)
                / pd.amax().max(1e-12);
            worst = (worst.0.max(dm), worst.1.max(dc));
            // Numeric Jacobians (central differences, 1e-6) carry ~1e-10 of rounding per
            // entry, which 300 steps of a nonlinear filter amplify.
            assert!(dm < 1e-6 && dc < 1e-5, "run {r} step {k}: mean {dm:e}, covariance {dc:e}");
            // The map too, in the same order: the core reports additive world covariances
            // through MapFeature::world_covariance.
            for (i, f) in ekf.features().iter().enumerate() {
                let o = 3 + 3 * i;
                let xf = Vector3::new(dense.x[o], dense.x[o + 1], dense.x[o + 2]);
                assert!(
                    (f.world_from_feature.to_vector() - xf).amax() < 1e-6,
                    "run {r} step {k} feature {i}: {} vs {xf}",
                    f.world_from_feature
                );
                let c = f.world_covariance();
                let pf = Matrix3::from_fn(|a, b| dense.p[(o + a, o + b)]);
                assert!((c - pf).amax() < 1e-5 * pf.amax(), "feature {i}: {c} vs {pf}");
                worst.0 = worst.0.max((f.world_from_feature.to_vector() - xf).amax());
            }
        }
    }
    println!(
        "additive core against the dense reference: mean {:e}, covariance {:e}",
        worst.0, worst.1
    );
}

/// Heading variances of a static run re-initialised every 3 observations.
fn reinit_var(cfg: &StaticConfig, noise: &NormalisedNoise) -> Vec<f64> {
    let run = static_robot(cfg, noise).expect("scenario");
    let mut ekf = GlobalEkf::new(additive(MeasurementForm::Implicit), &run.initial()).expect("ekf");
    let mut out = vec![ekf.robot().cov[(2, 2)]];
    for s in &run.steps {
        ekf.step(&input(s), &KnownCorrespondences).expect("step");
        out.push(ekf.robot().cov[(2, 2)]);
    }
    out
}

/// Fig. 4 in the additive form: with re-initialisation every 3 observations the angular
/// variance follows one curve whatever the sensor and the landmark's pose, as the paper says.
#[test]
fn the_additive_form_has_one_reinitialisation_law_for_every_sensor_and_landmark() {
    let base = StaticConfig { steps: 150, reinit_every: Some(3), ..StaticConfig::paper() };
    let noise = NormalisedNoise::draw(1, 0, base.steps);
    let mut curves = Vec::new();
    for sensor in Sensor::ALL {
        for landmark in StaticConfig::landmarks() {
            let cfg = StaticConfig { r: sensor.variance(), landmark, ..base };
            curves.push(reinit_var(&cfg, &noise));
        }
    }
    let refs: Vec<&[f64]> = curves.iter().map(Vec::as_slice).collect();
    let spread = max_relative_spread(&refs).expect("spread");
    assert!(spread < 0.01, "max relative spread {spread}");
    // The law P(k) = P0 / (1 + c k P0): c from the last point, about 0.33 per update.
    let (p0, last) = (base.p0, *curves[0].last().expect("values"));
    let updates = base.steps - base.steps.div_ceil(3);
    let c = (p0 / last - 1.0) / (updates as f64 * p0);
    assert!((0.25..0.4).contains(&c), "c = {c}");
}

/// Figs. 6-7 in the additive form, 1000 steps, the 20 runs of `cargo xtask reproduce` (seed
/// 1): the global EKF's angular variance saturates near the paper's 0.006 rad², below the
/// local EKF's linear growth to 0.014; its ANEES at 100 m is well beyond the chi-square
/// band (the paper's Fig. 7 reaches 25-30), and the median of its NEES leaves the band where
/// the local EKF's stays in it.
#[test]
fn the_additive_global_ekf_saturates_near_the_papers_variance() {
    let cfg = MovingConfig::paper();
    let runs = 20;
    let (mut global_var, mut local_var) = (0.0, 0.0);
    let (mut global_nees, mut local_nees) = (Vec::new(), Vec::new());
    for r in 0..runs {
        let run = moving_robot(&cfg, &NormalisedNoise::draw(1, r, cfg.steps + 1)).expect("run");
        let mut g = GlobalEkf::new(additive(MeasurementForm::Implicit), &run.initial()).expect("g");
        let mut l = LocalEkf::new(additive(MeasurementForm::Implicit), &run.initial()).expect("l");
        let (mut gn, mut ln) = (Vec::new(), Vec::new());
        for s in &run.steps {
            g.step(&input(s), &KnownCorrespondences).expect("step");
            l.step(&input(s), &KnownCorrespondences).expect("step");
            if s.odometry.is_some() {
                gn.push(pose_nees(&g.robot(), &s.truth).expect("pd"));
                ln.push(pose_nees(&l.robot(), &s.truth).expect("pd"));
            }
        }
        global_var += g.robot().cov[(2, 2)] / runs as f64;
        local_var += l.robot().cov[(2, 2)] / runs as f64;
        global_nees.push(gn);
        local_nees.push(ln);
    }
    let g = MonteCarloNees::from_runs(&global_nees, 3, 0.95).expect("nees");
    let l = MonteCarloNees::from_runs(&local_nees, 3, 0.95).expect("nees");
    let (ga, la) = (g.anees[g.anees.len() - 1], l.anees[l.anees.len() - 1]);
    let within = |m: &MonteCarloNees| {
        m.median.iter().filter(|v| m.median_band.contains(**v)).count() as f64
            / m.median.len() as f64
    };
    println!(
        "additive, {runs} runs, 100 m: angular variance global {global_var:.5}, local \
         {local_var:.5}; ANEES global {ga:.1}, local {la:.1}; median NEES in its band at \
         {:.1} % and {:.1} % of the steps",
        100.0 * within(&g),
        100.0 * within(&l)
    );
    assert!((global_var - 0.006).abs() < 0.2 * 0.006, "global {global_var}");
    assert!((0.012..0.016).contains(&local_var), "local {local_var}");
    assert!((10.0..60.0).contains(&ga), "global ANEES {ga}");
    assert!(within(&l) > 0.95 && within(&g) < 0.9, "{} {}", within(&l), within(&g));
}

/// Why the two state forms differ: the perturbation form with the reset of an error-state
/// filter (`EkfConfig::reset`, the covariance turned by each heading correction) is the
/// additive form, to rounding, on the moving and on the static robot.
#[test]
fn the_perturbation_form_with_the_reset_is_the_additive_form() {
    let additive_cfg = additive(MeasurementForm::Implicit);
    let reset_cfg = EkfConfig { reset: true, ..EkfConfig::paper() };
    let moving = MovingConfig { steps: 300, ..MovingConfig::paper() };
    let run = moving_robot(&moving, &NormalisedNoise::draw(1, 3, moving.steps + 1)).expect("run");
    let static_cfg = StaticConfig { reinit_every: Some(3), ..StaticConfig::paper() };
    let still =
        static_robot(&static_cfg, &NormalisedNoise::draw(1, 0, static_cfg.steps)).expect("run");
    for (what, run) in [("moving", &run), ("static", &still)] {
        let mut a = GlobalEkf::new(additive_cfg, &run.initial()).expect("ekf");
        let mut b = GlobalEkf::new(reset_cfg, &run.initial()).expect("ekf");
        let mut plain = GlobalEkf::new(EkfConfig::paper(), &run.initial()).expect("ekf");
        let (mut gap, mut plain_gap) = (0.0f64, 0.0f64);
        for s in &run.steps {
            a.step(&input(s), &KnownCorrespondences).expect("step");
            b.step(&input(s), &KnownCorrespondences).expect("step");
            plain.step(&input(s), &KnownCorrespondences).expect("step");
            let (ra, rb, rp) = (a.robot(), b.robot(), plain.robot());
            gap = gap.max((ra.mean.to_vector() - rb.mean.to_vector()).amax());
            gap = gap.max((ra.cov - rb.cov).amax() / ra.cov.amax().max(1e-300));
            plain_gap = plain_gap.max((ra.cov - rp.cov).amax() / ra.cov.amax().max(1e-300));
        }
        println!("{what}: additive vs perturbation with reset {gap:e}, without {plain_gap:e}");
        assert!(gap < 1e-12, "{what}: {gap:e}");
        assert!(plain_gap > 1e-3, "{what}: without the reset the forms differ ({plain_gap:e})");
    }
}
