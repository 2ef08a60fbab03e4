//! Synthetic compatibility models and seeded scenarios (feature `synthetic`): what the tests
//! and benchmarks of this crate associate against, without any estimator.
//!
//! - [`LinearGaussianModel`]: a dense linear-Gaussian state `x ~ N(0, P)`; feature `j`
//!   predicts `m_j + H_j x` (dimension 1 to 3, optional angular rows), observation `i` is a
//!   value `z_i` with noise `R_i`. Innovation `h_ij = z_i − m_j` (angular rows wrapped),
//!   `S_ij = H_j P H_jᵀ + R_i`, cross covariance `H_j P H_lᵀ`. [`random_linear_model`] draws
//!   random correlated problems of mixed dimensions: the property tests' generator.
//! - [`SegmentEkfModel`]: a dense SPMap EKF over the robot pose and map segments
//!   (`p = [p_R (3); p_F1 (2); …]`, full correlated covariance). Innovations and Jacobians come
//!   from [`segslam_geometry::pairing_constraint`] (segments pair modulo π); the geometric
//!   gate is the segment overlap of the paper ([`Segment::overlaps`] of the observation brought
//!   to the world with [`Segment::in_frame`]). [`segment_scenario`] simulates an indoor grid
//!   world, a correlated map covariance, a robot and a scan of partial, noisy wall
//!   observations plus spurious ones: the benchmarks' generator.
//!
//! Everything random takes a seed and uses `ChaCha8Rng`: the same seed gives the same model.
//!
//! The linear-Gaussian model and its generator are in `linear`, the segment EKF model in
//! `segment_model`, the indoor scenario generator in `scenario`; this module holds the input
//! checks and the normal draws they share.

mod linear;
mod scenario;
mod segment_model;

pub use self::linear::{
    LinearFeature, LinearGaussianModel, LinearObservation, RandomLinearConfig, random_linear_model,
};
pub use self::scenario::{SegmentScenario, SegmentScenarioConfig, segment_scenario};
pub use self::segment_model::SegmentEkfModel;

use nalgebra::DMatrix;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
#[cfg(doc)]
use segslam_geometry::Segment;

use crate::AssociationError;

fn input(msg: String) -> AssociationError {
    AssociationError::Input(msg)
}

fn check_symmetric(p: &DMatrix<f64>, what: &str) -> Result<(), AssociationError> {
    if !p.is_square() {
        return Err(input(format!("{what} is {}x{}, not square", p.nrows(), p.ncols())));
    }
    if let Some(v) = p.iter().find(|v| !v.is_finite()) {
        return Err(input(format!("{what} has a non-finite entry {v}")));
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    for r in 0..p.nrows() {
        for c in 0..r {
            if (p[(r, c)] - p[(c, r)]).abs() > 1e-9 * scale {
                return Err(input(format!("{what} is not symmetric at [{r},{c}]")));
            }
        }
    }
    Ok(())
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}
