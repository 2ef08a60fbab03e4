//! The estimators of this crate, registered.

use super::{BuildContext, Capabilities, NoParams, Params, Registration};
use crate::{
    DeadReckoning, EkfConfig, GlobalEkf, Linearization, LocalEkf, LocalMaps, LocalMapsConfig,
    Robocentric, ShapeEkf, ShapeEkfConfig, Tree, TreeConfig,
};

/// Every estimator of this crate, registered: **the one place a new built-in estimator is
/// added** (one entry: name, description, capabilities, parameters, builder).
#[must_use]
pub fn builtin_registrations() -> Vec<Registration> {
    vec![
        Registration::new(
            "odometry",
            "dead reckoning: odometry only, the baseline",
            Capabilities { joint_covariance: true, ..Capabilities::NONE },
            Params::new(NoParams {}),
            |_: &NoParams, ctx: &BuildContext<'_>| {
                Ok(Box::new(DeadReckoning::new(ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf",
            "the standard SPMap EKF-SLAM (Section 2.1, Eqs. 5-14)",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig::robust())
                .variant("paper", EkfConfig::paper())
                .variant("explicit", EkfConfig::explicit())
                .variant("range-bearing", EkfConfig::range_bearing_known())
                .variant("reset", EkfConfig { reset: true, ..EkfConfig::paper() })
                .variant_with("additive", EkfConfig::additive(), Capabilities::ADDITIVE_EKF),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf-fej",
            "the standard EKF with first-estimates Jacobians (FEJ-EKF, Huang et al. 2008): \
             the robot's at its propagated estimate, every feature's at its first estimate",
            Capabilities::SPMAP_EKF,
            fixed_jacobians(Linearization::FirstEstimates),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf-oc",
            "the observability-constrained EKF (OC-EKF, Huang et al. 2010): the Jacobians \
             projected to keep the three unobservable directions",
            Capabilities::SPMAP_EKF,
            fixed_jacobians(Linearization::ObservabilityConstrained),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf-shape",
            "the standard EKF with shape constraints: parallel, orthogonal, colinear walls \
             as perfect measurements (Section 3.1)",
            Capabilities::SPMAP_EKF.with_shape_constraints(),
            Params::new(ShapeEkfConfig::robust()).variant("paper", ShapeEkfConfig::paper()),
            |c: &ShapeEkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(ShapeEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf-shape-fej",
            "the shape-constrained EKF with first-estimates Jacobians: ekf-shape's walls, \
             ekf-fej's linearisation (colinearity projected onto the walls' anchored nullspace)",
            Capabilities::SPMAP_EKF.with_shape_constraints(),
            Params::new(shape_with(Linearization::FirstEstimates)),
            |c: &ShapeEkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(ShapeEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "ekf-shape-oc",
            "the shape-constrained EKF, observability-constrained: ekf-shape's walls, \
             ekf-oc's linearisation",
            Capabilities::SPMAP_EKF.with_shape_constraints(),
            Params::new(shape_with(Linearization::ObservabilityConstrained)),
            |c: &ShapeEkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(ShapeEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "local-ekf",
            "the reference local EKF: the base moved to the robot before new features \
             (Section 2.3.2, Eq. 29)",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig::robust())
                .variant("paper", EkfConfig::paper())
                .variant("explicit", EkfConfig::explicit())
                .variant_with("additive", EkfConfig::additive(), Capabilities::ADDITIVE_EKF),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(LocalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "robocentric",
            "single-map robocentric mapping: the base moved to the robot at every \
             prediction (Section 3.3)",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig::robust())
                .variant("paper", EkfConfig::paper())
                .variant("range-bearing", EkfConfig::range_bearing_known())
                .variant_with("additive", EkfConfig::additive(), Capabilities::ADDITIVE_EKF),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(Robocentric::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "local-maps",
            "local map joining: small local EKF maps joined into the global map through the \
             run's association and a fusion of the pairs (Section 3.2); local parallelism as \
             an option",
            Capabilities::SPMAP_EKF.with_deferred_work(),
            Params::new(LocalMapsConfig::robust())
                .variant_with(
                    "parallel",
                    LocalMapsConfig::parallel(),
                    Capabilities::SPMAP_EKF.with_shape_constraints().with_deferred_work(),
                )
                .variant_with(
                    "paper",
                    LocalMapsConfig { ekf: EkfConfig::paper(), ..LocalMapsConfig::parallel() },
                    Capabilities::SPMAP_EKF.with_shape_constraints().with_deferred_work(),
                ),
            |c: &LocalMapsConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(LocalMaps::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "robocentric-maps",
            "robocentric map joining: local-maps with every local map built robocentrically \
             and changed back to its origin to be joined (the paper's ref. 34)",
            Capabilities::SPMAP_EKF.with_deferred_work(),
            Params::new(LocalMapsConfig::robocentric()).variant_with(
                "parallel",
                LocalMapsConfig { local_shape_constraints: true, ..LocalMapsConfig::robocentric() },
                Capabilities::SPMAP_EKF.with_shape_constraints().with_deferred_work(),
            ),
            |c: &LocalMapsConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(LocalMaps::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "tree",
            "the tree of transformations: a new frame at the robot whenever features are \
             added, features in their frame, measured through the chain of links to the \
             robot (Section 3.4, Eq. 31), full covariance",
            Capabilities::SPMAP_EKF,
            Params::new(TreeConfig::robust()).variant("paper", TreeConfig::paper()),
            |c: &TreeConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(Tree::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
        Registration::new(
            "tree-optimistic",
            "the optimistic tree of transformations: the tree with the covariance between \
             frames dropped after every update, one block per frame with its features \
             (Section 3.4)",
            Capabilities::SPMAP_EKF.with_approximate_covariance(),
            Params::new(TreeConfig { optimistic: true, ..TreeConfig::robust() })
                .variant("paper", TreeConfig { optimistic: true, ..TreeConfig::paper() }),
            |c: &TreeConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(Tree::new(*c, ctx.initial)?.named(ctx.name)))
            },
        ),
    ]
}

/// The parameters of `ekf-fej` and `ekf-oc`: `ekf`'s, with `linearization`, and the same
/// variants.
fn fixed_jacobians(linearization: Linearization) -> Params<EkfConfig> {
    let with = |c: EkfConfig| c.with_linearization(linearization);
    Params::new(with(EkfConfig::robust()))
        .variant("paper", with(EkfConfig::paper()))
        .variant("explicit", with(EkfConfig::explicit()))
        .variant_with("additive", with(EkfConfig::additive()), Capabilities::ADDITIVE_EKF)
}

/// `ekf-shape`'s parameters with `linearization`.
fn shape_with(linearization: Linearization) -> ShapeEkfConfig {
    let robust = ShapeEkfConfig::robust();
    ShapeEkfConfig { ekf: robust.ekf.with_linearization(linearization), ..robust }
}
