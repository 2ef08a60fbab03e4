//! # segslam-association
//!
//! Data association between the features observed in one scan and the features of a map.
//!
//! An estimator exposes what association needs through the [`CompatibilityModel`] trait
//! (this crate never depends on estimators); an [`Associator`] reads the model and returns a
//! [`Hypothesis`]: for each observation, the map feature it pairs with, or none (a new
//! feature, or a spurious observation).
//!
//! | associator | what it does |
//! |---|---|
//! | [`KnownCorrespondences`] | ground-truth identities ([`CompatibilityModel::known_feature`]), simulations |
//! | [`NearestNeighbour`] | each observation to its closest individually compatible feature (optionally one-to-one) |
//! | [`Jcbb`] | Joint Compatibility Branch and Bound: the largest jointly compatible hypothesis |
//! | [`Exhaustive`] | JCBB's search space enumerated without bounds: the reference for tests |
//!
//! [`AssociatorConfig`] names one of them with its configuration (serde, `kind` tag) and builds
//! it as a `Box<dyn Associator>`, for run configurations and command lines.
//!
//! The building blocks are public too: the individual [`Gate`] (geometric gate, then
//! `hᵀ S⁻¹ h < χ²(dim, α)`, paper Eq. 11), and [`JointCompatibility`], the joint innovation
//! covariance's Cholesky factor grown by a bordered update per pairing, with
//! [`joint_distance`] computing the same from scratch.
//!
//! ```
//! use segslam_association::{Associator, Jcbb, JcbbConfig};
//! # use segslam_association::{CompatibilityModel, Innovation, Pairing};
//! # use nalgebra::{Matrix3, Vector3};
//! # struct Model;
//! # impl CompatibilityModel for Model {
//! #     fn num_observations(&self) -> usize { 2 }
//! #     fn num_features(&self) -> usize { 2 }
//! #     fn innovation(&self, i: usize, j: usize) -> Option<Innovation> {
//! #         let h = if i == j { 0.1 } else { 1.5 };
//! #         let mut s = Matrix3::zeros();
//! #         s[(0, 0)] = 1.0;
//! #         Some(Innovation { dim: 1, h: Vector3::new(h, 0.0, 0.0), s })
//! #     }
//! #     fn cross_covariance(&self, _: Pairing, _: Pairing) -> Matrix3<f64> {
//! #         let mut c = Matrix3::zeros();
//! #         c[(0, 0)] = 0.9;
//! #         c
//! #     }
//! # }
//! # let model = Model;
//! // `model` is what an estimator exposes (here two 1-d innovations, strongly correlated).
//! let jcbb = Jcbb::new(JcbbConfig::paper())?;
//! let outcome = jcbb.solve(&model)?;
//! assert_eq!(outcome.hypothesis.pairings, vec![Some(0), Some(1)]);
//! assert!(!outcome.budget_exhausted);
//! // Or through the object-safe trait, as a run holds it:
//! let boxed: Box<dyn Associator> = Box::new(jcbb);
//! assert_eq!(boxed.associate(&model)?.num_paired(), 2);
//! # Ok::<(), segslam_association::AssociationError>(())
//! ```
//!
//! ## The contract
//!
//! - Observations are indexed `0..num_observations()`, map features `0..num_features()`, in
//!   the estimator's own order; indices are only valid for one call of an associator.
//! - The innovation of pairing observation `i` with feature `j` is the value of the pairing
//!   constraint `h_ij = B_EF x_EF` (paper Eqs. 8-10) at the current estimate: zero for a
//!   perfect pairing, with covariance `S_ij = H_x P H_xᵀ + H_z R_i H_zᵀ` under the hypothesis
//!   that the pairing is right. Angular rows are wrapped to `(-π, π]` by the model; an
//!   associator never differences angles itself.
//! - Sizes are at most 3 (a full location); [`Innovation`] and cross covariances are padded
//!   3-vectors and 3x3 matrices with only the leading `dim` rows/columns meaningful.
//! - The cross covariance of two pairings `a = (i, j)`, `b = (k, l)` with `i ≠ k` is
//!   `E[h_a h_bᵀ] = H_x,a P H_x,bᵀ` (the observations' noises are independent): what joint
//!   compatibility needs to grow the joint innovation covariance one pairing at a time. `j`
//!   and `l` may be the same feature.
//! - The frame is the model's business (world for a global EKF, the robot or a local frame for
//!   others): innovations are frame-free constraint values.
//! - Associators check what the model returns (dimensions, finiteness, symmetry) and answer
//!   [`AssociationError::Model`] naming the pair when it is broken. A covariance that is not
//!   positive definite (individual or joint) is not an error: the pairing is incompatible.
//!
//! ## Joint compatibility, in short
//!
//! For a hypothesis with pairings `a_1 … a_k`, the joint innovation `H` stacks their `h`, its
//! covariance `C` has the `S_a` on the diagonal and the cross covariances off it, and the
//! hypothesis is jointly compatible when `D² = Hᵀ C⁻¹ H < χ²(Σ dim, α)`. [`Jcbb`] searches
//! depth first for the hypothesis with most pairings (ties: lower `D²`), testing every node
//! with its own degrees of freedom, growing `chol(C)` by one bordered block per pairing and
//! `D²` by `|M⁻¹(h_p − Xᵀ y)|²` (`O(k²)` per node, see [`joint`]), with a node budget and a
//! deterministic fallback (see [`jcbb`]).
//!
//! Weaknesses of public JCBBs that this one avoids: no joint test at the nodes (only
//! individual gates, the joint distance used only to break ties between complete hypotheses);
//! angular innovations not wrapped; a fixed `dim · k` degrees of freedom, wrong for mixed
//! dimensions; an innovation covariance without the observation noise; the joint covariance
//! refactored from scratch (or inverted) at every node; a bound that sums candidate pairs
//! instead of counting observations that can still pair; a panic or `NaN` when the joint
//! covariance is not positive definite. The tests check each correctness point (joint test,
//! wrap, degrees of freedom, the incremental factor against a fresh one at every node, non
//! positive-definite covariances) and that JCBB finds what an exhaustive search finds.
//!
//! JCBB tests the joint hypothesis at every node, so its search space is the hypotheses whose
//! every prefix (in search order) is jointly compatible. The chi-square threshold grows with
//! the degrees of freedom, so a larger jointly compatible hypothesis with an incompatible
//! prefix can exist: in 300 random problems of 6 observations and 10 features it did in 5
//! (`cargo test -p segslam-association --test jcbb_exhaustive -- --nocapture`), as in Neira &
//! Tardós' algorithm.

//! ## Features
//!
//! - `synthetic`: the `synthetic` module of compatibility models (a dense linear-Gaussian
//!   model and a dense SPMap segment EKF with segment overlap as the geometric gate) and
//!   seeded scenario generators, for tests, benchmarks and examples. Off by default; brings
//!   `rand`, `rand_chacha` and `rand_distr`.
//!
//! ## Speed
//!
//! `cargo bench -p segslam-benches --bench association` (release, one scan per iteration,
//! round-robin over 16 simulated indoor scans, gating included), two runs on a 2-core AMD
//! EPYC shared with other builds (load average 3 to 4), medians:
//!
//! | benchmark | run 1 | run 2 | nodes per scan |
//! |---|---|---|---|
//! | `association/jcbb/10x50` | 82 µs | 50 µs | 11.6 |
//! | `association/jcbb/20x200` | 0.58 ms | 0.41 ms | 35.8 |
//! | `association/jcbb/30x1000` | 3.1 ms | 2.3 ms | 702 |
//! | `association/nn/20x200` | 0.50 ms | 0.65 ms | — |
//! | `association/gating/20x200` | 0.49 ms | 0.50 ms | — |
//! | `association/jcbb-budget/20x200` | 17.7 ms | 21.1 ms | 20 000 (budget exhausted) |
//!
//! The individual gate (`num_observations · num_features` geometric and chi-square tests)
//! is most of a typical association; the search itself costs about 1 µs per node at 20
//! observations (the budget case), so the paper preset's 20 000-node budget bounds a
//! pathological 20-observation scan to about 20 ms.

mod contract;
mod exhaustive;
mod gating;
pub mod jcbb;
pub mod joint;
mod nn;
mod select;
#[cfg(feature = "synthetic")]
pub mod synthetic;

pub use contract::{
    AssociationError, Associator, CompatibilityModel, Hypothesis, Innovation, KnownCorrespondences,
    Pairing,
};
pub use exhaustive::{Exhaustive, ExhaustiveConfig};
pub use gating::{Candidate, Candidates, Gate, GateOutcome, GatingConfig, GatingStats};
pub use jcbb::{
    Jcbb, JcbbConfig, JcbbOutcome, NodeKind, NodeVisit, ObservationOrder, search_order,
};
pub use joint::{JointCompatibility, JointDistance, PD_RELATIVE_TOLERANCE, joint_distance};
pub use nn::{NearestNeighbour, NnConfig, NnOutcome};
pub use select::AssociatorConfig;
