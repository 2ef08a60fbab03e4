//! The static robot of Section 2.3.1 (Figs. 1-4): the heading estimate and variance of a
//! robot that does not move and observes one landmark, over the initial heading variances,
//! the three sensors and three landmark distances, with and without re-initialisation every
//! 3 observations, and the three-step analysis of Eqs. 22-26 ([`three_step`]).
//!
//! The runs and the figures are here; the statistics (relative drops, the hyperbolic-law
//! fits, the spreads, `summary.json`'s part) in [`static_stats`](super::static_stats).

use anyhow::Result;
use segslam_estimators::{GlobalEkf, MeasurementForm, StateForm};
use segslam_sim::consistency::{NormalisedNoise, Sensor, StaticConfig, static_robot};
use serde_json::Value;

use super::three_step::three_step;
use super::{Sizes, config, form_suffix, steps_axis, trace};
use crate::plot::{Figure, Panel, Series, Style};

fn fmt_p0(p0: f64) -> String {
    format!("P0 = {p0:.3}")
}

/// Heading estimate and variance of a static run, index 0 = before the first observation.
#[derive(Debug, Clone)]
pub(super) struct StaticTrace {
    pub(super) theta: Vec<f64>,
    pub(super) var: Vec<f64>,
}

fn static_trace(
    cfg: &StaticConfig,
    noise: &NormalisedNoise,
    form: MeasurementForm,
    state_form: StateForm,
) -> Result<StaticTrace> {
    let run = static_robot(cfg, noise)?;
    let mut ekf = GlobalEkf::new(config(form, state_form), &run.initial())?;
    let tr = trace(&mut ekf, &run)?;
    Ok(StaticTrace {
        theta: tr.iter().map(|g| g.mean.theta).collect(),
        var: tr.iter().map(|g| g.cov[(2, 2)]).collect(),
    })
}

/// EKF updates (not initialisations) after `obs` observations with re-initialisation every
/// `n`: observation 1, n + 1, 2n + 1, ... initialise.
pub(super) fn updates_after(obs: usize, n: usize) -> usize {
    obs - obs.div_ceil(n)
}

pub(super) const REINIT_EVERY: usize = 3;
pub(super) const FIG_P0: f64 = 0.01;

/// Every static run of the study, on one noise sequence per run.
pub(super) struct StaticStudy {
    pub(super) sizes: Sizes,
    /// The state form of every run.
    pub(super) state_form: StateForm,
    /// `[run][p0]`, Sensor1, landmark (1, 1, 0).
    pub(super) by_p0: Vec<Vec<StaticTrace>>,
    /// `[run][sensor]`, P0 = 0.01, landmark (1, 1, 0), normalised noise.
    pub(super) by_sensor: Vec<Vec<StaticTrace>>,
    /// `[run][sensor]`, the same noise values for every sensor (drawn with Sensor1's R).
    pub(super) by_sensor_same_noise: Vec<Vec<StaticTrace>>,
    /// `[run][landmark]`, P0 = 0.01, Sensor1.
    pub(super) by_landmark: Vec<Vec<StaticTrace>>,
    /// `[run][p0][sensor * 3 + landmark]` with re-initialisation every 3 observations.
    pub(super) reinit: Vec<Vec<Vec<StaticTrace>>>,
    /// The implicit and explicit forms on the Fig. 1 setting, P0 = 0.01, `[run]`.
    pub(super) explicit_fig1: Vec<StaticTrace>,
    /// The three-step analysis (Eqs. 22-26) of run 0.
    pub(super) three_step: Value,
    /// `[run][sensor]` re-initialised, P0 = 0.01, landmark (1, 1, 0), the same (Sensor1)
    /// noise values for every sensor.
    pub(super) reinit_same_noise: Vec<Vec<StaticTrace>>,
    /// Per run, the difference of the angular noise of observations 2 and 1 (rad): what moves
    /// the feature at step 2.
    pub(super) angle_noise_step2: Vec<f64>,
}

impl StaticStudy {
    pub(super) fn compute(sizes: &Sizes, state_form: StateForm) -> Result<Self> {
        let base = StaticConfig { steps: sizes.static_steps, ..StaticConfig::paper() };
        let form = MeasurementForm::Implicit;
        let static_trace = |cfg: &StaticConfig, noise: &NormalisedNoise, form: MeasurementForm| {
            static_trace(cfg, noise, form, state_form)
        };
        let mut s = Self {
            sizes: *sizes,
            state_form,
            by_p0: Vec::new(),
            by_sensor: Vec::new(),
            by_sensor_same_noise: Vec::new(),
            by_landmark: Vec::new(),
            reinit: Vec::new(),
            explicit_fig1: Vec::new(),
            three_step: Value::Null,
            reinit_same_noise: Vec::new(),
            angle_noise_step2: Vec::new(),
        };
        for r in 0..sizes.runs {
            let noise = NormalisedNoise::draw(sizes.seed, r as u64, sizes.static_steps);
            s.by_p0.push(
                StaticConfig::P0S
                    .iter()
                    .map(|&p0| static_trace(&StaticConfig { p0, ..base }, &noise, form))
                    .collect::<Result<_>>()?,
            );
            s.by_sensor.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        static_trace(&StaticConfig { r: sen.variance(), ..base }, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            s.by_sensor_same_noise.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        let cfg = StaticConfig {
                            r: sen.variance(),
                            noise_r: Some(Sensor::Sensor1.variance()),
                            ..base
                        };
                        static_trace(&cfg, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            s.by_landmark.push(
                StaticConfig::landmarks()
                    .iter()
                    .map(|&landmark| static_trace(&StaticConfig { landmark, ..base }, &noise, form))
                    .collect::<Result<_>>()?,
            );
            let mut per_p0 = Vec::new();
            for &p0 in &StaticConfig::P0S {
                let mut combos = Vec::new();
                for sen in Sensor::ALL {
                    for landmark in StaticConfig::landmarks() {
                        let cfg = StaticConfig {
                            p0,
                            r: sen.variance(),
                            landmark,
                            reinit_every: Some(REINIT_EVERY),
                            ..base
                        };
                        combos.push(static_trace(&cfg, &noise, form)?);
                    }
                }
                per_p0.push(combos);
            }
            s.reinit.push(per_p0);
            s.explicit_fig1.push(static_trace(&base, &noise, MeasurementForm::Explicit)?);
            s.reinit_same_noise.push(
                Sensor::ALL
                    .iter()
                    .map(|sen| {
                        let cfg = StaticConfig {
                            r: sen.variance(),
                            noise_r: Some(Sensor::Sensor1.variance()),
                            reinit_every: Some(REINIT_EVERY),
                            ..base
                        };
                        static_trace(&cfg, &noise, form)
                    })
                    .collect::<Result<_>>()?,
            );
            let sigma = base.r.sqrt();
            s.angle_noise_step2
                .push(sigma * (noise.observations[1][0][2] - noise.observations[0][0][2]));
        }
        s.three_step = three_step(
            &base,
            &NormalisedNoise::draw(sizes.seed, 0, sizes.static_steps),
            state_form,
        )?;
        Ok(s)
    }

    /// A figure's file name in this study's state form.
    fn name(&self, figure: &str) -> String {
        format!("{figure}{}", form_suffix(self.state_form).0)
    }

    /// A figure's title in this study's state form.
    fn title(&self, title: &str) -> String {
        format!("{title}{}", form_suffix(self.state_form).1)
    }

    fn angle_cov_panels(
        &self,
        traces: &[StaticTrace],
        labels: &[String],
        suffix: &str,
    ) -> [Panel; 2] {
        let x = steps_axis(self.sizes.static_steps + 1);
        let angle = traces
            .iter()
            .zip(labels)
            .map(|(t, l)| Series::line(l.clone(), x.clone(), t.theta.clone()))
            .collect();
        let cov = traces
            .iter()
            .zip(labels)
            .map(|(t, l)| Series::line(l.clone(), x.clone(), t.var.clone()))
            .collect();
        [
            Panel::new(&format!("Robot angle{suffix}"), "Time step", "Angle (rad)", angle),
            Panel::new(
                &format!("Robot angular covariance{suffix}"),
                "Time step",
                "Covariance (rad²)",
                cov,
            ),
        ]
    }

    pub(super) fn fig1(&self) -> Figure {
        let labels: Vec<String> = StaticConfig::P0S.iter().map(|&p| fmt_p0(p)).collect();
        Figure {
            name: self.name("fig1"),
            title: self.title("Fig. 1: static robot, initial angle covariance P0 (Sensor1, landmark (1,1,0), run 0)"),
            rows: 1,
            cols: 2,
            panels: self.angle_cov_panels(&self.by_p0[0], &labels, "").into(),
            panel_size: None,
        }
    }

    pub(super) fn fig2(&self) -> Figure {
        let labels: Vec<String> = Sensor::ALL
            .iter()
            .map(|s| format!("{} (R = {:.1e})", s.name(), s.variance()))
            .collect();
        let mut panels: Vec<Panel> =
            self.angle_cov_panels(&self.by_sensor[0], &labels, ", noise drawn with each R").into();
        panels.extend(self.angle_cov_panels(
            &self.by_sensor_same_noise[0],
            &labels,
            ", the same (Sensor1) noise for all",
        ));
        Figure {
            name: self.name("fig2"),
            title: self.title(
                "Fig. 2: static robot, sensor accuracy (P0 = 0.01, landmark (1,1,0), run 0)",
            ),
            rows: 2,
            cols: 2,
            panels,
            panel_size: None,
        }
    }

    pub(super) fn fig3(&self) -> Figure {
        let labels: Vec<String> =
            StaticConfig::landmarks().iter().map(|l| format!("z = [{} {} 0]", l.x, l.y)).collect();
        Figure {
            name: self.name("fig3"),
            title: self
                .title("Fig. 3: static robot, landmark position (P0 = 0.01, Sensor1, run 0)"),
            rows: 1,
            cols: 2,
            panels: self.angle_cov_panels(&self.by_landmark[0], &labels, "").into(),
            panel_size: None,
        }
    }

    pub(super) fn fig4(&self) -> Figure {
        let n = self.sizes.static_steps + 1;
        let x = steps_axis(n);
        let p0_index = StaticConfig::P0S.len() - 1;
        let mut series = Vec::new();
        let mut i = 0;
        for s in 0..Sensor::ALL.len() {
            for (l, lm) in StaticConfig::landmarks().iter().enumerate() {
                let t = &self.reinit[0][p0_index][i];
                // One colour and one legend entry per landmark: the three sensors overlap.
                let label = if s == 0 {
                    format!("Actual, z = [{} {} 0], Sensor1-3", lm.x, lm.y)
                } else {
                    String::new()
                };
                series.push(Series::line(label, x.clone(), t.var.clone()).colour(l));
                i += 1;
            }
        }
        let c = self.c_mean(0).unwrap_or(f64::NAN);
        let law: Vec<f64> = (0..n)
            .map(|obs| FIG_P0 / (1.0 + c * updates_after(obs, REINIT_EVERY) as f64 * FIG_P0))
            .collect();
        series.push(
            Series::line(
                format!("P0 / (1 + c k P0), c = {c:.3} per update (fit to z = [1 1 0])"),
                x.clone(),
                law,
            )
            .styled(Style::Dashed)
            .colour(6),
        );
        let paper: Vec<f64> = (0..n).map(|k| 3.0 / (k as f64 + 3.0 / FIG_P0)).collect();
        series.push(
            Series::line(
                "paper's Eq. 27 read as 3 / (k + 3 / P0), k = time step",
                x.clone(),
                paper,
            )
            .styled(Style::Dashed)
            .colour(7),
        );
        if self.state_form == StateForm::Additive {
            // The other reading of the garbled Eq. 27: k counting EKF updates.
            let by_update: Vec<f64> = (0..n)
                .map(|obs| 3.0 / (updates_after(obs, REINIT_EVERY) as f64 + 3.0 / FIG_P0))
                .collect();
            series.push(
                Series::line(
                    "paper's Eq. 27 read as 3 / (k + 3 / P0), k = EKF updates",
                    x,
                    by_update,
                )
                .styled(Style::Dashed)
                .colour(5),
            );
        }
        Figure {
            name: self.name("fig4"),
            title: self.title("Fig. 4: re-initialisation every 3 observations (P0 = 0.01, run 0)"),
            rows: 1,
            cols: 1,
            panel_size: Some((1000, 600)),
            panels: vec![
                Panel::new("Robot angular covariance", "Time step", "Covariance (rad²)", series)
                    .y_range(0.0, 0.0145),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_study_shows_the_papers_claims_at_small_size() {
        let st = StaticStudy::compute(&Sizes::small(), StateForm::Perturbation).expect("runs");
        let summary: serde_json::Map<String, Value> =
            st.summary().expect("summary").into_iter().collect();
        // P0 = 0: nothing moves (Eqs. 19-21).
        assert!(summary["static_plain"]["zero_p0_max_change"].as_f64().expect("num") < 1e-15);
        // The drop grows with P0 (Fig. 1) and with the landmark's distance (Fig. 3).
        let by_p0: Vec<f64> =
            serde_json::from_value(summary["static_plain"]["relative_drop_by_p0"]["mean"].clone())
                .expect("vec");
        assert!(by_p0.windows(2).all(|w| w[1] > w[0]), "{by_p0:?}");
        let by_lm: Vec<f64> = serde_json::from_value(
            summary["static_plain"]["relative_drop_by_landmark"]["mean"].clone(),
        )
        .expect("vec");
        assert!(by_lm[2] > by_lm[1] && by_lm[1] > by_lm[0], "{by_lm:?}");
        // The hyperbolic law fits, and with re-initialisation the sequence hardly depends on
        // sensor or landmark.
        let c = summary["static_reinit"]["c_per_update"].as_f64().expect("num");
        assert!(c > 0.2 && c < 2.0, "c = {c}");
        // With re-initialisation the sequence does not depend on the sensor (normalised
        // noise) but, unlike the paper's claim, it does on the landmark's distance.
        let sr = &summary["static_reinit"];
        let across_r = sr["max_rel_spread_across_sensors"].as_f64().expect("num");
        let across_lm = sr["max_rel_spread_across_landmarks"].as_f64().expect("num");
        assert!(across_r < 0.02, "{across_r}");
        assert!(across_lm > 0.1 && sr["max_rel_spread"].as_f64().expect("num") >= across_lm);
        assert!(sr["c_per_update_landmark_3_3"].as_f64().expect("num") > c);
        // Fig. 2: the same noise values with a lower R give a larger drop (Sensor2 < Sensor3 <
        // Sensor1 in R); with noise drawn with each R the drop hardly depends on R.
        let by_r = &summary["static_plain"]["relative_drop_by_sensor"];
        let same: Vec<f64> =
            serde_json::from_value(by_r["same_noise_values"].clone()).expect("vec");
        assert!(same[1] > same[2] && same[2] > same[0], "{same:?}");
        let norm: Vec<f64> = serde_json::from_value(by_r["normalised_noise"].clone()).expect("vec");
        assert!((norm[1] - norm[0]).abs() < 0.05 * norm[0], "{norm:?}");
        // The three-step analysis: unchanged at step 2, decreased at step 3.
        let steps = summary["three_step"]["steps"].as_array().expect("rows");
        assert!(steps[1]["P_thetaR_change"].as_f64().expect("num").abs() < 1e-15);
        assert!(steps[1]["heading_gain_row_norm_before_update"].as_f64().expect("num") < 1e-12);
        assert!(steps[2]["heading_gain_row_norm_before_update"].as_f64().expect("num") > 1e-4);
        assert!(steps[2]["P_thetaR_change"].as_f64().expect("num") < -1e-7);
        // The figures carry every series and render.
        let fig = st.fig4();
        assert_eq!(fig.panels[0].series.len(), 11);
        assert!(st.fig4_stats().is_ok() && st.fig2_stats()["same_noise_values_sensor1"].is_array());
    }
}
