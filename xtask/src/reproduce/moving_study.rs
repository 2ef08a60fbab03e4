//! The moving robot of Section 2.3.2 (Figs. 6-7): continuous exploration along a corridor,
//! dead reckoning, the standard (global) EKF and the reference local EKF side by side, their
//! trajectories and covariances (Fig. 6) and the robot pose NEES over the Monte Carlo runs
//! with the implicit and the explicit measurement equation (Fig. 7).
//!
//! The estimators are built through the estimator registry
//! ([`Registry::builtin`](segslam_estimators::Registry::builtin)); the curves keep the
//! paper's names (`odometry`, `global_ekf`, `local_ekf`), mapped to the registered names by
//! `MOVING`.

use anyhow::Result;
use segslam_estimators::{
    Estimator, EstimatorConfig, Linearization, MeasurementForm, Registry, StateForm,
};
use segslam_eval::nees::{MonteCarloNees, median, pose_nees, single_run_bound};
use segslam_geometry::{Gaussian, Pose2};
use segslam_sim::consistency::{MovingConfig, NormalisedNoise, moving_robot};
use serde_json::{Value, json};

use super::{Sizes, config, form_suffix, mean, steps_axis, trace};
use crate::plot::{Figure, Panel, Series, Style};

/// One curve of the moving experiment.
#[derive(Debug, Clone, Copy)]
struct Curve {
    /// The paper's name: the key of the curve in the figures' statistics and in
    /// `summary.json`.
    label: &'static str,
    /// The curve's name in the figures' legends.
    legend: &'static str,
    /// The registered estimator that draws it.
    estimator: &'static str,
    /// Where its Jacobians are evaluated (the EKFs' configuration).
    linearization: Linearization,
}

/// The curves of the moving experiment: the paper's, then the modern consistency fixes
/// (first-estimates Jacobians, the observability-constrained EKF) on the global EKF.
const MOVING: [Curve; 5] = [
    Curve {
        label: "odometry",
        legend: "Odometry",
        estimator: "odometry",
        linearization: Linearization::Standard,
    },
    Curve {
        label: "global_ekf",
        legend: "Global EKF",
        estimator: "ekf",
        linearization: Linearization::Standard,
    },
    Curve {
        label: "local_ekf",
        legend: "Local EKF",
        estimator: "local-ekf",
        linearization: Linearization::Standard,
    },
    Curve {
        label: "fej_ekf",
        legend: "FEJ-EKF",
        estimator: "ekf-fej",
        linearization: Linearization::FirstEstimates,
    },
    Curve {
        label: "oc_ekf",
        legend: "OC-EKF",
        estimator: "ekf-oc",
        linearization: Linearization::ObservabilityConstrained,
    },
];

/// The configuration of the registered estimator `estimator` in the moving experiment: the
/// EKFs with the paper's configuration, the measurement equation `form` and the state form
/// `state_form` ([`config`]), dead reckoning with its (empty) defaults.
fn moving_config(
    curve: &Curve,
    form: MeasurementForm,
    state_form: StateForm,
) -> Result<EstimatorConfig> {
    Ok(match curve.estimator {
        "odometry" => EstimatorConfig::from_name("odometry")?,
        ekf => EstimatorConfig::new(
            ekf,
            &config(form, state_form).with_linearization(curve.linearization),
        )?,
    })
}

/// The registered estimator `estimator`, configured for the moving experiment
/// ([`moving_config`]), with the robot at `initial`.
fn moving_estimator(
    curve: &Curve,
    form: MeasurementForm,
    state_form: StateForm,
    initial: &Gaussian<Pose2>,
) -> Result<Box<dyn Estimator>> {
    Ok(Registry::builtin().build(&moving_config(curve, form, state_form)?, initial)?)
}

/// One estimator's run: the robot after every step (index 0 = after the first observation,
/// before any motion), and the pose NEES of steps 1..
struct MovingTrace {
    robot: Vec<Gaussian<Pose2>>,
    nees: Vec<f64>,
}

pub(super) struct MovingStudy {
    sizes: Sizes,
    /// The state form of the EKFs.
    state_form: StateForm,
    /// Truth of run 0.
    truth: Vec<Pose2>,
    /// `[form][estimator][run]`.
    traces: [Vec<Vec<MovingTrace>>; 2],
}

fn form_index(form: MeasurementForm) -> usize {
    match form {
        // Range-bearing applies to point observations only: the implicit form here.
        MeasurementForm::Implicit | MeasurementForm::RangeBearing => 0,
        MeasurementForm::Explicit => 1,
    }
}

impl MovingStudy {
    pub(super) fn compute(sizes: &Sizes, state_form: StateForm) -> Result<Self> {
        let cfg = MovingConfig { steps: sizes.moving_steps, ..MovingConfig::paper() };
        let mut traces: [Vec<Vec<MovingTrace>>; 2] = [
            MOVING.iter().map(|_| Vec::new()).collect(),
            MOVING.iter().map(|_| Vec::new()).collect(),
        ];
        let mut truth = Vec::new();
        for r in 0..sizes.runs {
            let noise = NormalisedNoise::draw(sizes.seed, r as u64, sizes.moving_steps + 1);
            let run = moving_robot(&cfg, &noise)?;
            if r == 0 {
                truth = run.steps.iter().map(|s| s.truth).collect();
            }
            for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
                for (e, curve) in MOVING.iter().enumerate() {
                    let mut est = moving_estimator(curve, form, state_form, &run.initial())?;
                    let mut robot = trace(est.as_mut(), &run)?;
                    robot.remove(0);
                    let nees = robot
                        .iter()
                        .zip(&run.steps)
                        .skip(1)
                        .map(|(g, s)| pose_nees(g, &s.truth))
                        .collect::<Result<Vec<f64>, _>>()?;
                    traces[form_index(form)][e].push(MovingTrace { robot, nees });
                }
            }
        }
        Ok(Self { sizes: *sizes, state_form, truth, traces })
    }

    fn nees(&self, form: MeasurementForm, e: usize) -> Result<MonteCarloNees> {
        let runs: Vec<Vec<f64>> =
            self.traces[form_index(form)][e].iter().map(|t| t.nees.clone()).collect();
        Ok(MonteCarloNees::from_runs(&runs, 3, 0.95)?)
    }

    /// Mean over runs of a covariance entry per step.
    fn mean_cov(&self, form: MeasurementForm, e: usize, entry: usize) -> Vec<f64> {
        let runs = &self.traces[form_index(form)][e];
        (0..runs[0].robot.len())
            .map(|k| mean(&runs.iter().map(|t| t.robot[k].cov[(entry, entry)]).collect::<Vec<_>>()))
            .collect()
    }

    pub(super) fn fig6(&self) -> Figure {
        let form = MeasurementForm::Implicit;
        let n = self.sizes.moving_steps + 1;
        let steps = steps_axis(n);
        let run0 = |e: usize| &self.traces[0][e][0].robot;
        let tx: Vec<f64> = self.truth.iter().map(|p| p.x).collect();
        let ty: Vec<f64> = self.truth.iter().map(|p| p.y).collect();
        let tt: Vec<f64> = self.truth.iter().map(|p| p.theta).collect();
        let mut traj = vec![Series::line("Actual", tx.clone(), ty).colour(6)];
        let mut angle = vec![Series::line("Actual", tx, tt).colour(6)];
        let (mut cx, mut cy, mut ca, mut ca_mean) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (e, label) in MOVING.iter().map(|c| c.legend).enumerate() {
            let r = run0(e);
            let xs: Vec<f64> = r.iter().map(|g| g.mean.x).collect();
            let col =
                |f: &dyn Fn(&Gaussian<Pose2>) -> f64| -> Vec<f64> { r.iter().map(f).collect() };
            traj.push(Series::line(label, xs.clone(), col(&|g| g.mean.y)).colour(e));
            angle.push(Series::line(label, xs, col(&|g| g.mean.theta)).colour(e));
            cx.push(Series::line(label, steps.clone(), col(&|g| g.cov[(0, 0)])).colour(e));
            cy.push(Series::line(label, steps.clone(), col(&|g| g.cov[(1, 1)])).colour(e));
            ca.push(Series::line(label, steps.clone(), col(&|g| g.cov[(2, 2)])).colour(e));
            ca_mean.push(Series::line(label, steps.clone(), self.mean_cov(form, e, 2)).colour(e));
        }
        let (suffix, words) = form_suffix(self.state_form);
        Figure {
            name: format!("fig6{suffix}"),
            title: format!(
                "Fig. 6: continuous exploration (run 0; bottom left: mean over {} runs){words}",
                self.sizes.runs
            ),
            rows: 3,
            cols: 2,
            panels: vec![
                Panel::new("Robot trajectory", "X (m)", "Y (m)", traj),
                Panel::new("Robot covariance X", "Time step", "CovX (m²)", cx),
                Panel::new("Robot angle", "X (m)", "Angle (rad)", angle),
                Panel::new("Robot covariance Y", "Time step", "CovY (m²)", cy),
                Panel::new(
                    "Robot angular covariance, mean over runs",
                    "Time step",
                    "CovAng (rad²)",
                    ca_mean,
                ),
                Panel::new("Robot angular covariance", "Time step", "CovAng (rad²)", ca),
            ],
            panel_size: None,
        }
    }

    pub(super) fn fig6_stats(&self) -> Value {
        let form = MeasurementForm::Implicit;
        let n = self.sizes.moving_steps;
        let mut out = serde_json::Map::new();
        for (e, curve) in MOVING.iter().enumerate() {
            let var = self.mean_cov(form, e, 2);
            let cy = self.mean_cov(form, e, 1);
            let half = var[n / 2];
            out.insert(
                curve.label.into(),
                json!({
                    "angular_var_mean_at_step": { "250": var[n / 4], "500": half, "750": var[3 * n / 4], "1000": var[n] },
                    "angular_var_growth_second_half": var[n] / half,
                    "cov_y_mean_final": cy[n],
                    "final_abs_y_error_mean": mean(&self.traces[0][e].iter().map(|t| (t.robot[n].mean.y - self.truth[n].y).abs()).collect::<Vec<_>>()),
                }),
            );
        }
        out.insert("runs".into(), json!(self.sizes.runs));
        Value::Object(out)
    }

    pub(super) fn fig7(&self, form: MeasurementForm) -> Result<Figure> {
        let steps: Vec<f64> = (1..=self.sizes.moving_steps).map(|k| k as f64).collect();
        let bound = single_run_bound(3, 0.95)?;
        let flat = |v: f64| vec![v; steps.len()];
        let mut single = Vec::new();
        let mut med = Vec::new();
        let mut band = None;
        for (e, label) in MOVING.iter().map(|c| c.legend).enumerate() {
            let run0 = self.traces[form_index(form)][e][0].nees.clone();
            single.push(Series::line(label, steps.clone(), run0).colour(e));
            let mc = self.nees(form, e)?;
            band = Some(mc.median_band);
            med.push(Series::line(label, steps.clone(), mc.median).colour(e));
        }
        single.push(
            Series::line("χ²(3, 0.95) = 7.81 (Eq. 30)", steps.clone(), flat(bound))
                .styled(Style::Dashed)
                .colour(6),
        );
        med.push(
            Series::line("χ²(3, 0.95) = 7.81", steps.clone(), flat(bound))
                .styled(Style::Dashed)
                .colour(6),
        );
        if let Some(b) = band {
            med.push(
                Series::line(
                    format!("95 % band of the median of {} runs", self.sizes.runs),
                    steps.clone(),
                    flat(b.upper),
                )
                .styled(Style::Dashed)
                .colour(7),
            );
            med.push(
                Series::line("", steps.clone(), flat(b.lower)).styled(Style::Dashed).colour(7),
            );
        }
        let (name, which) = match form {
            MeasurementForm::Implicit | MeasurementForm::RangeBearing => {
                ("fig7", "implicit measurement equation")
            }
            MeasurementForm::Explicit => ("fig7_explicit", "explicit measurement equation"),
        };
        let (suffix, words) = form_suffix(self.state_form);
        Ok(Figure {
            name: format!("{name}{suffix}"),
            title: format!("Fig. 7: continuous exploration, robot pose NEES ({which}){words}"),
            rows: 1,
            cols: 2,
            panels: vec![
                Panel::new("Robot pose NEES, run 0", "Time step", "NEES", single).log_y(),
                Panel::new(
                    &format!("Median robot pose NEES over {} runs", self.sizes.runs),
                    "Time step",
                    "NEES",
                    med,
                )
                .log_y(),
            ],
            panel_size: None,
        })
    }

    pub(super) fn fig7_stats(&self, form: MeasurementForm) -> Result<Value> {
        let mut out = serde_json::Map::new();
        for (e, curve) in MOVING.iter().enumerate() {
            let mc = self.nees(form, e)?;
            let n = mc.median.len();
            let bound = mc.single_run_bound;
            let first_above = mc.median.iter().position(|&m| m > bound).map(|k| k + 1);
            out.insert(
                curve.label.into(),
                json!({
                    "median_nees_at_step": { "100": mc.median[n / 10 - 1], "300": mc.median[3 * n / 10 - 1], "500": mc.median[n / 2 - 1], "1000": mc.median[n - 1] },
                    "anees_final": mc.anees[n - 1],
                    "median_of_median_nees_over_steps": median(&mc.median),
                    "fraction_of_steps_median_within_band": mc.median.iter().filter(|&&m| mc.median_band.contains(m)).count() as f64 / n as f64,
                    "first_step_median_above_bound": first_above,
                    "fraction_of_runs_above_bound_final": mc.fraction_above[n - 1],
                }),
            );
        }
        let mc = self.nees(form, 0)?;
        out.insert("single_run_bound".into(), json!(mc.single_run_bound));
        out.insert("median_band".into(), json!(mc.median_band));
        out.insert("anees_band".into(), json!(mc.anees_band));
        out.insert("runs".into(), json!(self.sizes.runs));
        Ok(Value::Object(out))
    }

    pub(super) fn summary(&self, form: MeasurementForm) -> Result<Value> {
        let mut out = serde_json::Map::new();
        for (e, curve) in MOVING.iter().enumerate() {
            let mc = self.nees(form, e)?;
            let var = self.mean_cov(form, e, 2);
            let n = var.len() - 1;
            out.insert(
                curve.label.into(),
                json!({
                    "final_angular_var": var[n],
                    "angular_var_at_half": var[n / 2],
                    "final_median_nees": mc.median[mc.median.len() - 1],
                    "final_anees": mc.anees[mc.anees.len() - 1],
                    "median_nees": mc.median,
                }),
            );
        }
        out.insert("single_run_bound".into(), json!(single_run_bound(3, 0.95)?));
        out.insert("median_band".into(), json!(self.nees(form, 0)?.median_band));
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_study_shows_the_papers_claims_at_small_size() {
        let mv = MovingStudy::compute(&Sizes::small(), StateForm::Perturbation).expect("runs");
        let s = mv.summary(MeasurementForm::Implicit).expect("summary");
        let var = |e: &str| s[e]["final_angular_var"].as_f64().expect("num");
        assert!(var("global_ekf") < var("local_ekf") && var("local_ekf") < var("odometry"));
        let nees = |e: &str| s[e]["final_median_nees"].as_f64().expect("num");
        assert!(nees("global_ekf") > 7.81, "{}", nees("global_ekf"));
        assert!(nees("local_ekf") < 7.81, "{}", nees("local_ekf"));
        // The modern fixes follow the local reference, not the global EKF: an angular
        // variance that keeps growing, a NEES below the bound.
        for fixed in ["fej_ekf", "oc_ekf"] {
            assert!(nees(fixed) < 7.81, "{fixed}: {}", nees(fixed));
            assert!(var(fixed) > 1.5 * var("global_ekf"), "{fixed}: {}", var(fixed));
        }
        assert_eq!(s["global_ekf"]["median_nees"].as_array().expect("series").len(), 400);
        let fig = mv.fig7(MeasurementForm::Explicit).expect("figure");
        assert_eq!(fig.name, "fig7_explicit");
        assert!(
            mv.fig6_stats()["local_ekf"]["angular_var_growth_second_half"].as_f64().expect("num")
                > 1.5
        );
    }

    #[test]
    fn the_registry_builds_the_papers_estimators_as_before() {
        use segslam_association::KnownCorrespondences;
        use segslam_estimators::{DeadReckoning, EkfConfig, GlobalEkf, LocalEkf, StepInput};

        let cfg = MovingConfig { steps: 60, ..MovingConfig::paper() };
        let run = moving_robot(&cfg, &NormalisedNoise::draw(1, 0, 61)).expect("scenario");
        for form in [MeasurementForm::Implicit, MeasurementForm::Explicit] {
            // The configuration reads back exactly as the one given.
            let sf = StateForm::Perturbation;
            let c = moving_config(&MOVING[1], form, sf).expect("config");
            assert_eq!(c.params_as::<EkfConfig>().expect("typed"), config(form, sf));
            assert_eq!(config(form, sf), EkfConfig { measurement: form, ..EkfConfig::paper() });
            let direct: [Box<dyn Estimator>; 3] = [
                Box::new(DeadReckoning::new(&run.initial()).expect("builds")),
                Box::new(GlobalEkf::new(config(form, sf), &run.initial()).expect("builds")),
                Box::new(LocalEkf::new(config(form, sf), &run.initial()).expect("builds")),
            ];
            for (curve, mut direct) in MOVING.iter().zip(direct) {
                let mut est = moving_estimator(curve, form, sf, &run.initial()).expect("builds");
                assert_eq!(est.name(), curve.estimator);
                for s in &run.steps {
                    let input = StepInput {
                        odometry: s.odometry.as_ref().map(|(u, q)| (u, q)),
                        forget: &s.forget,
                        observations: &s.observations,
                    };
                    est.step(&input, &KnownCorrespondences).expect("steps");
                    direct.step(&input, &KnownCorrespondences).expect("steps");
                    let (a, b) = (est.robot(), direct.robot());
                    assert_eq!((a.mean, a.cov), (b.mean, b.cov), "{}", curve.label);
                }
            }
        }
        let wrong = Curve { estimator: "global_ekf", ..MOVING[1] };
        let bad = moving_estimator(
            &wrong,
            MeasurementForm::Implicit,
            StateForm::Perturbation,
            &run.initial(),
        );
        assert!(bad.is_err());
    }
}
