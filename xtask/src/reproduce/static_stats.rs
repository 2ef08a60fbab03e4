//! The statistics of the static study (Figs. 1-4) and its part of `summary.json`: the final
//! heading variance and its relative drop `1 − P(end)/P0` per parameter, the fits of the
//! hyperbolic law `P(k) = P0 / (1 + c k P0)` to the re-initialised sequences (Fig. 4), how
//! much those sequences depend on the sensor and the landmark, and the drop at the third
//! observation.

use anyhow::Result;
use segslam_sim::consistency::{Sensor, StaticConfig, fit_hyperbolic_law, max_relative_spread};
use serde_json::{Value, json};

use super::mean;
use super::static_study::{FIG_P0, REINIT_EVERY, StaticStudy, StaticTrace, updates_after};

impl StaticStudy {
    /// Final variance and relative drop `1 − P(end)/P0`, mean over runs, per parameter.
    fn drops(
        &self,
        traces: &[Vec<StaticTrace>],
        p0: impl Fn(usize) -> f64,
        n: usize,
    ) -> Vec<Value> {
        (0..n)
            .map(|i| {
                let finals: Vec<f64> =
                    traces.iter().map(|run| *run[i].var.last().unwrap_or(&f64::NAN)).collect();
                let thetas: Vec<f64> = traces
                    .iter()
                    .map(|run| run[i].theta.last().unwrap_or(&f64::NAN).abs())
                    .collect();
                let drop: Vec<f64> = finals
                    .iter()
                    .map(|v| if p0(i) > 0.0 { 1.0 - v / p0(i) } else { 0.0 })
                    .collect();
                json!({
                    "p0": p0(i),
                    "final_var_mean": mean(&finals),
                    "relative_drop_mean": mean(&drop),
                    "relative_drop_min": drop.iter().copied().fold(f64::INFINITY, f64::min),
                    "relative_drop_max": drop.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    "final_abs_angle_mean": mean(&thetas),
                })
            })
            .collect()
    }

    pub(super) fn fig1_stats(&self) -> Value {
        let rows = self.drops(&self.by_p0, |i| StaticConfig::P0S[i], StaticConfig::P0S.len());
        let explicit: Vec<f64> = self
            .explicit_fig1
            .iter()
            .map(|t| 1.0 - t.var.last().unwrap_or(&f64::NAN) / FIG_P0)
            .collect();
        json!({ "by_p0": rows, "explicit_form_p0_0.01_relative_drop_mean": mean(&explicit), "runs": self.sizes.runs })
    }

    pub(super) fn fig2_stats(&self) -> Value {
        let names: Vec<&str> = Sensor::ALL.iter().map(|s| s.name()).collect();
        json!({
            "sensors": names,
            "normalised_noise": self.drops(&self.by_sensor, |_| FIG_P0, 3),
            "same_noise_values_sensor1": self.drops(&self.by_sensor_same_noise, |_| FIG_P0, 3),
            "runs": self.sizes.runs,
        })
    }

    pub(super) fn fig3_stats(&self) -> Value {
        json!({ "landmarks": [[1, 1, 0], [2, 2, 0], [3, 3, 0]], "by_landmark": self.drops(&self.by_landmark, |_| FIG_P0, 3), "runs": self.sizes.runs })
    }

    /// Hyperbolic-law fits `(c, max_rel_error)`: `[run][p0 index > 0]` for the sensor x
    /// landmark combination `combo` (0 is Sensor1 at (1, 1, 0), Fig. 4's setting).
    fn fits(&self, combo: usize) -> Result<Vec<Vec<(f64, f64)>>> {
        let mut out = Vec::new();
        for run in &self.reinit {
            let mut row = Vec::new();
            for (i, &p0) in StaticConfig::P0S.iter().enumerate().skip(1) {
                let t = &run[i][combo];
                let samples: Vec<(f64, f64)> = t
                    .var
                    .iter()
                    .enumerate()
                    .map(|(obs, &v)| (updates_after(obs, REINIT_EVERY) as f64, v))
                    .collect();
                let fit = fit_hyperbolic_law(p0, &samples)?;
                row.push((fit.c, fit.max_rel_error));
            }
            out.push(row);
        }
        Ok(out)
    }

    /// The mean `c` over runs and P0 for a combination.
    pub(super) fn c_mean(&self, combo: usize) -> Result<f64> {
        let all: Vec<f64> = self.fits(combo)?.iter().flatten().map(|f| f.0).collect();
        Ok(mean(&all))
    }

    /// The largest relative spread of the re-initialised variance sequences over the
    /// combinations that `group` puts together (sensor x landmark index `3 s + l`), for each
    /// run and P0 > 0.
    fn reinit_spread(&self, group: &dyn Fn(usize) -> usize) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for run in &self.reinit {
            for combos in run.iter().skip(1) {
                for g in 0..9 {
                    let seqs: Vec<&[f64]> = (0..9)
                        .filter(|&c| group(c) == g)
                        .map(|c| combos[c].var.as_slice())
                        .collect();
                    if seqs.len() >= 2 {
                        worst = worst.max(max_relative_spread(&seqs)?);
                    }
                }
            }
        }
        Ok(worst)
    }

    /// Across all 9 sensor x landmark combinations.
    fn spread_all(&self) -> Result<f64> {
        self.reinit_spread(&|_| 0)
    }

    /// Across the 3 sensors, landmark fixed.
    fn spread_sensors(&self) -> Result<f64> {
        self.reinit_spread(&|c| c % 3)
    }

    /// Across the 3 landmarks, sensor fixed.
    fn spread_landmarks(&self) -> Result<f64> {
        self.reinit_spread(&|c| c / 3)
    }

    /// The spread across sensors of the re-initialised sequences fed the same noise values.
    fn spread_sensors_same_noise(&self) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for run in &self.reinit_same_noise {
            let seqs: Vec<&[f64]> = run.iter().map(|t| t.var.as_slice()).collect();
            worst = worst.max(max_relative_spread(&seqs)?);
        }
        Ok(worst)
    }

    /// The drop of the heading variance at the third observation (the first inconsistent
    /// update) per landmark, with the angular noise difference that moved the feature.
    fn step3_by_landmark(&self) -> Value {
        let rows: Vec<Value> = self
            .by_landmark
            .iter()
            .zip(&self.angle_noise_step2)
            .enumerate()
            .map(|(r, (run, dtheta))| {
                let drops: Vec<f64> =
                    run.iter().map(|t| FIG_P0 - t.var[3.min(t.var.len() - 1)]).collect();
                json!({ "run": r, "angle_noise_difference": dtheta, "drop_at_step3": drops })
            })
            .collect();
        let mean_drop: Vec<f64> = (0..3)
            .map(|l| {
                mean(&self.by_landmark.iter().map(|run| FIG_P0 - run[l].var[3]).collect::<Vec<_>>())
            })
            .collect();
        json!({ "landmarks": ["(1,1,0)", "(2,2,0)", "(3,3,0)"], "mean_drop_at_step3": mean_drop, "runs": rows })
    }

    /// The same spread without re-initialisation, across sensors and landmarks, for
    /// comparison (Figs. 2-3 against Fig. 4).
    fn plain_spread(&self) -> Result<f64> {
        let mut worst: f64 = 0.0;
        for (a, b) in self.by_sensor.iter().zip(&self.by_landmark) {
            let seqs: Vec<&[f64]> = a.iter().chain(b).map(|t| t.var.as_slice()).collect();
            worst = worst.max(max_relative_spread(&seqs)?);
        }
        Ok(worst)
    }

    pub(super) fn fig4_stats(&self) -> Result<Value> {
        let fits = self.fits(0)?;
        let cs: Vec<f64> = fits.iter().flatten().map(|f| f.0).collect();
        let c = mean(&cs);
        let sd = (cs.iter().map(|v| (v - c).powi(2)).sum::<f64>()
            / cs.len().max(2).saturating_sub(1) as f64)
            .sqrt();
        let by_p0: Vec<Value> = StaticConfig::P0S
            .iter()
            .enumerate()
            .skip(1)
            .map(|(i, &p0)| {
                let col: Vec<f64> = fits.iter().map(|r| r[i - 1].0).collect();
                let err: Vec<f64> = fits.iter().map(|r| r[i - 1].1).collect();
                json!({ "p0": p0, "c_mean": mean(&col), "max_rel_error_mean": mean(&err) })
            })
            .collect();
        let mut by_combo = Vec::new();
        let mut i = 0;
        for sen in Sensor::ALL {
            for lm in StaticConfig::landmarks() {
                by_combo.push(json!({ "sensor": sen.name(), "landmark": [lm.x, lm.y, lm.theta], "c_per_update_mean": self.c_mean(i)? }));
                i += 1;
            }
        }
        Ok(json!({
            "law": "P(k) = P0 / (1 + c k P0), k = EKF updates (2 per 3 observations)",
            "setting": "Sensor1, landmark (1,1,0) unless said",
            "c_per_update_mean": c,
            "c_per_update_std_over_runs": sd,
            "c_per_update_min": cs.iter().copied().fold(f64::INFINITY, f64::min),
            "c_per_update_max": cs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            "c_per_time_step_mean": c * 2.0 / 3.0,
            "paper_eq27_reading": "P(k) = 3 / (k + 3 / P0), i.e. c = 1/3 per time step = 0.5 per update",
            "by_p0": by_p0,
            "c_by_sensor_and_landmark": by_combo,
            "max_rel_spread_all": self.spread_all()?,
            "max_rel_spread_across_sensors": self.spread_sensors()?,
            "max_rel_spread_across_landmarks": self.spread_landmarks()?,
            "max_rel_spread_without_reinit": self.plain_spread()?,
            "max_rel_spread_across_sensors_same_noise_values": self.spread_sensors_same_noise()?,
            "step3_drop_by_landmark": self.step3_by_landmark(),
            "runs": self.sizes.runs,
        }))
    }

    pub(super) fn summary(&self) -> Result<Vec<(String, Value)>> {
        let mut zero: f64 = 0.0;
        for run in self.by_p0.iter() {
            let t = &run[0];
            for k in 0..t.theta.len() {
                zero = zero.max((t.theta[k] - t.theta[0]).abs()).max((t.var[k] - t.var[0]).abs());
            }
        }
        let fits = self.fits(0)?;
        let err: Vec<f64> = fits.iter().flatten().map(|f| f.1).collect();
        let drop = |set: &[Vec<StaticTrace>], i: usize, p0: f64| -> f64 {
            mean(
                &set.iter()
                    .map(|r| 1.0 - r[i].var.last().unwrap_or(&f64::NAN) / p0)
                    .collect::<Vec<_>>(),
            )
        };
        let by_p0: Vec<f64> = (1..StaticConfig::P0S.len())
            .map(|i| drop(&self.by_p0, i, StaticConfig::P0S[i]))
            .collect();
        let by_sensor: Vec<f64> = (0..3).map(|i| drop(&self.by_sensor, i, FIG_P0)).collect();
        let by_sensor_same: Vec<f64> =
            (0..3).map(|i| drop(&self.by_sensor_same_noise, i, FIG_P0)).collect();
        let by_landmark: Vec<f64> = (0..3).map(|i| drop(&self.by_landmark, i, FIG_P0)).collect();
        // With all x, y certain, the heading drops only because of the static-robot updates;
        // the zero-P0 runs also include every sensor and landmark.
        Ok(vec![
            (
                "static_plain".into(),
                json!({
                    "zero_p0_max_change": zero,
                    "relative_drop_by_p0": { "p0": &StaticConfig::P0S[1..], "mean": by_p0 },
                    "relative_drop_by_sensor": { "sensors": ["Sensor1", "Sensor2", "Sensor3"], "normalised_noise": by_sensor, "same_noise_values": by_sensor_same },
                    "relative_drop_by_landmark": { "landmarks": ["(1,1,0)", "(2,2,0)", "(3,3,0)"], "mean": by_landmark },
                }),
            ),
            (
                "static_reinit".into(),
                json!({
                    "c_per_update": self.c_mean(0)?,
                    "c_per_time_step": self.c_mean(0)? * 2.0 / 3.0,
                    "c_per_update_landmark_2_2": self.c_mean(1)?,
                    "c_per_update_landmark_3_3": self.c_mean(2)?,
                    "fit_max_rel_error_mean": mean(&err),
                    "max_rel_spread": self.spread_all()?,
                    "max_rel_spread_across_sensors": self.spread_sensors()?,
                    "max_rel_spread_across_landmarks": self.spread_landmarks()?,
                    "max_rel_spread_without_reinit": self.plain_spread()?,
                    "max_rel_spread_across_sensors_same_noise_values": self.spread_sensors_same_noise()?,
                }),
            ),
            ("three_step".into(), self.three_step.clone()),
            ("step3_drop_by_landmark".into(), self.step3_by_landmark()),
        ])
    }
}
