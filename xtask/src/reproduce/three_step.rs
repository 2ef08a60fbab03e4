//! The three-step analysis of the static robot (Section 2.3.1, Eqs. 22-26): after each of the
//! first three observations, the robot-feature correlations in the paper's additive world
//! coordinates, and the heading row of the gain before each update (Eq. 20). It reads the
//! full covariance and the state layout, which only [`GlobalEkf`] has (not the
//! [`Estimator`] trait): it builds one directly.

use anyhow::{Result, anyhow};
use segslam_association::KnownCorrespondences;
use segslam_estimators::{EkfConfig, Estimator, GlobalEkf, StateForm};
use segslam_sim::consistency::{NormalisedNoise, StaticConfig, static_robot};
use serde_json::{Value, json};

/// The three-step inconsistency of Eqs. 22-26 on one run: the robot-feature correlations in
/// the paper's additive world coordinates after each of the first three observations.
pub(super) fn three_step(
    base: &StaticConfig,
    noise: &NormalisedNoise,
    state_form: StateForm,
) -> Result<Value> {
    let run = static_robot(base, noise)?;
    let mut ekf = GlobalEkf::new(EkfConfig { state_form, ..EkfConfig::paper() }, &run.initial())?;
    let mut rows = Vec::new();
    let mut prev_var = base.p0;
    let mut prev_cross: Option<nalgebra::Matrix3<f64>> = None;
    for (k, s) in run.steps.iter().take(3).enumerate() {
        // Eq. 20: the heading row of the gain this update is about to use.
        let gain = match ekf.features().first() {
            Some(f) => Some(ekf.robot_gain(&s.observations[0], f.id)?.row(2).norm()),
            None => None,
        };
        ekf.update(&s.observations, &KnownCorrespondences)?;
        let c = additive_joint(&ekf, state_form)?;
        let f = ekf.features()[0].world_from_feature;
        let (p_tr, p_tr_xf, p_tr_yf, p_tr_tf) = (c[(2, 2)], c[(2, 3)], c[(2, 4)], c[(2, 5)]);
        let p = ekf.covariance();
        let (_, off, _) = ekf.layout()[0];
        let cross = nalgebra::Matrix3::from_fn(|i, j| p[(i, off + j)]);
        rows.push(json!({
            "observation": k + 1,
            "heading": ekf.robot().mean.theta,
            "P_thetaR": p_tr,
            "P_thetaR_change": p_tr - prev_var,
            "heading_gain_row_norm_before_update": gain,
            "robot_feature_cross_cov_change": prev_cross.map(|pc| (cross - pc).amax()),
            // Eq. 23, in the paper's additive coordinates at the current estimate.
            "eq23_P_thetaR_thetaF_minus_P_thetaR": p_tr_tf - p_tr,
            "eq23_x_residual": p_tr_xf + f.y * p_tr_tf,
            "eq23_y_residual": p_tr_yf - f.x * p_tr_tf,
            "feature_estimate": [f.x, f.y, f.theta],
        }));
        prev_var = p_tr;
        prev_cross = Some(cross);
    }
    Ok(json!({
        "setting": match state_form {
            StateForm::Perturbation => "P0 = 0.01, Sensor1, landmark (1,1,0), run 0, implicit form",
            StateForm::Additive => {
                "P0 = 0.01, Sensor1, landmark (1,1,0), run 0, implicit form, additive state"
            }
        },
        "steps": rows,
    }))
}

/// The joint covariance of robot and (the first) feature in additive world coordinates:
/// `T P Tᵀ` with `T = diag(J2⊕{x̂_R}, J2⊕{x̂_F})` for perturbations (oriented point: full 3
/// dof), `P` itself for the additive state form.
fn additive_joint(ekf: &GlobalEkf, state_form: StateForm) -> Result<nalgebra::Matrix6<f64>> {
    let p = ekf.covariance();
    let layout = ekf.layout();
    let &(_, offset, kind) = layout.first().ok_or_else(|| anyhow!("no feature"))?;
    if kind.dof() != 3 {
        return Err(anyhow!("the three-step analysis needs an oriented point"));
    }
    let idx = |i: usize| if i < 3 { i } else { offset + i - 3 };
    let m = nalgebra::Matrix6::from_fn(|i, j| p[(idx(i), idx(j))]);
    if state_form == StateForm::Additive {
        return Ok(m);
    }
    let mut t = nalgebra::Matrix6::zeros();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&ekf.robot().mean.j_compose_wrt_second());
    t.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&ekf.features()[0].world_from_feature.j_compose_wrt_second());
    Ok(t * m * t.transpose())
}
