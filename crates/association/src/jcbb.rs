//! Joint Compatibility Branch and Bound (Neira & Tardós, "Data association in stochastic
//! mapping using the joint compatibility test", IEEE T-RA 17(6), 2001).
//!
//! ## What it finds
//!
//! The observations that have at least one individually compatible feature are searched in
//! the order [`search_order`] gives. A node of the depth-first search is a partial hypothesis;
//! a child either pairs the next observation with one of its candidates, or leaves it unpaired.
//! A pairing child is kept only if the joint hypothesis passes the joint chi-square test
//! `D² < χ²(Σ dim, α_joint)` — at every node, with the degrees of freedom of that node — and,
//! when `one_to_one`, if its feature is not paired yet. Among the complete hypotheses reached,
//! JCBB returns the one with **most pairings**, ties broken by the **lower joint distance**
//! `D²` (exact ties: the first found).
//!
//! Because the test is applied at every node (what makes the search tractable), the search
//! space is the set of hypotheses whose every prefix, in the search order, is jointly
//! compatible. The chi-square threshold grows with the degrees of freedom, so a jointly
//! compatible hypothesis can, rarely, have an incompatible prefix: such a hypothesis is not
//! reachable, as in Neira & Tardós' algorithm. [`Exhaustive`](crate::Exhaustive) enumerates
//! exactly that space without any bound, and the tests check that both agree.
//!
//! ## Bounds
//!
//! - **Pairings:** a node with `k` pairings at depth `t` can reach at most `k + r` pairings,
//!   `r` the number of observations after `t` with a candidate feature still free (all of them
//!   without `one_to_one`). A branch whose bound is below the best count is cut.
//! - **Distance:** `D²` never decreases along a branch (each pairing adds `|y_p|² ≥ 0`). A
//!   branch that can at best *tie* the best count is cut as soon as its `D²` reaches the best
//!   hypothesis' distance.
//!
//! ## Cost per node
//!
//! The joint covariance's Cholesky factor is grown by a bordered update
//! ([`JointCompatibility`]) and shrunk by truncation when the search backtracks: `O(k²)` per
//! node plus `k` calls of the model's `cross_covariance`, no allocation once the deepest
//! level has been reached.
//!
//! ## Order, first descent and the node budget
//!
//! Observations with fewer candidates go first ([`ObservationOrder::FewestCandidates`]) and
//! each observation's candidates are tried closest first, so the first descent is a
//! sequential-compatibility nearest neighbour: a good hypothesis, hence a good bound, early.
//!
//! Nodes (pairing children tested plus unpaired children entered) are counted. Once the first
//! descent has reached a leaf, the search stops when `node_budget` nodes have been explored
//! and returns **the best complete hypothesis found so far** with
//! [`JcbbOutcome::budget_exhausted`] set. The first descent itself is never cut, so the
//! fallback is at least that sequential-compatibility hypothesis; nodes explored are at most
//! `max(node_budget, nodes of the first descent)`. Nodes are counted the same way on every
//! run, so the fallback is deterministic.

use segslam_geometry::chi2_quantile;
use serde::{Deserialize, Serialize};

use crate::gating::check_confidence;
use crate::{
    AssociationError, Associator, Candidates, CompatibilityModel, Gate, GatingConfig, GatingStats,
    Hypothesis, JointCompatibility, Pairing,
};

/// The order in which the search decides observations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationOrder {
    /// Observation index order.
    Given,
    /// Fewest candidates first; ties by the smaller best individual distance, then index.
    /// Observations with a single candidate constrain the joint state first, which makes the
    /// joint test reject wrong candidates of the later, ambiguous ones early.
    #[default]
    FewestCandidates,
}

/// The observations that have at least one candidate, in the order the search decides them.
/// Observations without candidates are not searched: they stay unpaired.
#[must_use]
pub fn search_order(candidates: &Candidates, order: ObservationOrder) -> Vec<usize> {
    let mut active: Vec<usize> =
        (0..candidates.num_observations()).filter(|&i| !candidates.of(i).is_empty()).collect();
    if order == ObservationOrder::FewestCandidates {
        active.sort_by(|&a, &b| {
            let (ca, cb) = (candidates.of(a), candidates.of(b));
            ca.len().cmp(&cb.len()).then(ca[0].distance.total_cmp(&cb[0].distance)).then(a.cmp(&b))
        });
    }
    active
}

/// Chi-square thresholds `χ²(dof, α)` for `dof = 1..=max_dof` (index `dof`; index 0 unused).
pub(crate) fn joint_thresholds(
    confidence: f64,
    max_dof: usize,
) -> Result<Vec<f64>, AssociationError> {
    let mut t = Vec::with_capacity(max_dof + 1);
    t.push(0.0);
    for dof in 1..=max_dof {
        #[allow(clippy::cast_precision_loss, reason = "dof is small")]
        let q = chi2_quantile(dof as f64, confidence).map_err(|_| AssociationError::Config {
            what: "joint_confidence",
            value: confidence,
            range: "(0, 1)",
        })?;
        t.push(q);
    }
    Ok(t)
}

/// Degrees of freedom whose joint thresholds are computed when the associator is built (64
/// observations of dimension 3); larger problems compute the rest per call.
const PRECOMPUTED_DOF: usize = 192;

/// Configuration of [`Jcbb`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JcbbConfig {
    /// The individual compatibility gate that gives each observation its candidates.
    pub gating: GatingConfig,
    /// Confidence `α` of the joint chi-square test, in `(0, 1)`.
    pub joint_confidence: f64,
    /// Nodes explored before the search stops and returns its best hypothesis so far (at
    /// least 1; see the module docs).
    pub node_budget: u64,
    /// Whether a map feature may pair with at most one observation (Neira & Tardós). With
    /// `false`, several observations may pair with one feature (pieces of one wall seen
    /// apart); the joint test then accounts for their correlation.
    pub one_to_one: bool,
    /// The order in which observations are decided.
    pub order: ObservationOrder,
}

impl JcbbConfig {
    /// The configuration used for the paper's runs: `α = 0.95` for the individual and the joint
    /// tests (the paper does not state its value; 0.95 is the common choice and this crate's
    /// default), segment overlap gate on, one-to-one pairings as in Neira & Tardós, fewest
    /// candidates first, and a budget of 20 000 nodes. The budget bounds a pathological
    /// 20-observation scan to about 20 ms (`association/jcbb-budget/20x200`, crate docs),
    /// while simulated indoor scans of 10 to 20 observations need 12 to 36 nodes on average.
    #[must_use]
    pub const fn paper() -> Self {
        Self {
            gating: GatingConfig::paper(),
            joint_confidence: 0.95,
            node_budget: 20_000,
            one_to_one: true,
            order: ObservationOrder::FewestCandidates,
        }
    }

    /// [`paper`](Self::paper) without a node budget: always the optimum, at any cost (offline
    /// evaluation, tests).
    #[must_use]
    pub const fn unbounded() -> Self {
        Self { node_budget: u64::MAX, ..Self::paper() }
    }
}

impl Default for JcbbConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// What JCBB found, with its diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JcbbOutcome {
    /// The hypothesis: pairings, joint distance `D²`, nodes explored.
    pub hypothesis: Hypothesis,
    /// Degrees of freedom of the returned hypothesis' joint test (`Σ dim`).
    pub dof: usize,
    /// Whether the node budget stopped the search (the hypothesis is then the best found so
    /// far, not necessarily the optimum).
    pub budget_exhausted: bool,
    /// Joint compatibility tests performed (pairing nodes).
    pub joint_tests: u64,
    /// Pairing nodes whose joint covariance was not positive definite (counted incompatible).
    pub not_positive_definite: u64,
    /// The observations searched, in search order.
    pub order: Vec<usize>,
    /// What the individual gate did.
    pub gating: GatingStats,
}

/// What kind of node the search visits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// The next observation paired with a candidate: a joint test.
    Pairing,
    /// The next observation left unpaired.
    Unpaired,
}

/// One node visited by the search, as handed to an observer
/// ([`Jcbb::solve_with_observer`]).
#[derive(Debug, Clone, Copy)]
pub struct NodeVisit<'a> {
    /// Pairing or unpaired node.
    pub kind: NodeKind,
    /// Observations decided at this node (the root is depth 0).
    pub depth: usize,
    /// The pairings of the parent node, in search order.
    pub parent: &'a [Pairing],
    /// The pairing tested ([`NodeKind::Pairing`] only).
    pub tested: Option<Pairing>,
    /// Degrees of freedom of this node's hypothesis.
    pub dof: usize,
    /// The joint distance `D²` of this node's hypothesis, as maintained incrementally; `None`
    /// when its joint covariance is not positive definite.
    pub distance: Option<f64>,
    /// `χ²(dof, α_joint)` (pairing nodes; 0 for unpaired nodes).
    pub threshold: f64,
    /// Whether the node's hypothesis is jointly compatible (unpaired nodes: always).
    pub accepted: bool,
}

/// Joint Compatibility Branch and Bound; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Jcbb {
    config: JcbbConfig,
    gate: Gate,
    thresholds: Vec<f64>,
}

impl Jcbb {
    /// A JCBB associator.
    ///
    /// # Errors
    /// [`AssociationError::Config`] for a confidence outside `(0, 1)` or a zero node budget.
    pub fn new(config: JcbbConfig) -> Result<Self, AssociationError> {
        check_confidence("joint_confidence", config.joint_confidence)?;
        if config.node_budget == 0 {
            return Err(AssociationError::Config {
                what: "node_budget",
                value: 0.0,
                range: "[1, 2^64)",
            });
        }
        let gate = Gate::new(config.gating)?;
        let thresholds = joint_thresholds(config.joint_confidence, PRECOMPUTED_DOF)?;
        Ok(Self { config, gate, thresholds })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> JcbbConfig {
        self.config
    }

    /// `χ²(dof, α_joint)`.
    ///
    /// # Errors
    /// [`AssociationError::Config`] for `dof = 0`.
    pub fn joint_threshold(&self, dof: usize) -> Result<f64, AssociationError> {
        if dof > 0
            && let Some(&t) = self.thresholds.get(dof)
        {
            return Ok(t);
        }
        #[allow(clippy::cast_precision_loss, reason = "dof is small")]
        let value = dof as f64;
        chi2_quantile(value, self.config.joint_confidence).map_err(|_| AssociationError::Config {
            what: "dof",
            value,
            range: "[1, ∞)",
        })
    }

    /// Runs the search.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract.
    pub fn solve(&self, model: &dyn CompatibilityModel) -> Result<JcbbOutcome, AssociationError> {
        self.solve_with_observer(model, &mut |_| {})
    }

    /// Runs the search from candidates already gated (with this associator's gate or another).
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract;
    /// [`AssociationError::Input`] when `candidates` do not fit the model
    /// ([`Candidates::check_against`]).
    pub fn solve_candidates(
        &self,
        model: &dyn CompatibilityModel,
        candidates: &Candidates,
        observer: &mut dyn FnMut(&NodeVisit<'_>),
    ) -> Result<JcbbOutcome, AssociationError> {
        candidates.check_against(model)?;
        let n = model.num_observations();
        let order = search_order(candidates, self.config.order);
        let max_dof: usize = order
            .iter()
            .map(|&i| candidates.of(i).iter().map(|c| c.innovation.dim).max().unwrap_or(0))
            .sum();
        let extra;
        let thresholds = if max_dof < self.thresholds.len() {
            &self.thresholds
        } else {
            extra = joint_thresholds(self.config.joint_confidence, max_dof)?;
            &extra
        };
        let mut search = Search {
            model,
            candidates,
            order: &order,
            thresholds,
            one_to_one: self.config.one_to_one,
            budget: self.config.node_budget,
            joint: JointCompatibility::with_capacity(max_dof),
            used: vec![0; model.num_features()],
            best: Vec::new(),
            best_distance: f64::INFINITY,
            best_dof: 0,
            leaf_reached: false,
            stopped: false,
            nodes: 0,
            joint_tests: 0,
            not_pd: 0,
            observer,
        };
        search.descend(0)?;
        let mut hypothesis = Hypothesis::empty(n);
        for p in &search.best {
            hypothesis.pairings[p.observation] = Some(p.feature);
        }
        hypothesis.joint_distance = if search.best.is_empty() { 0.0 } else { search.best_distance };
        hypothesis.nodes = search.nodes;
        Ok(JcbbOutcome {
            hypothesis,
            dof: search.best_dof,
            budget_exhausted: search.stopped,
            joint_tests: search.joint_tests,
            not_positive_definite: search.not_pd,
            gating: candidates.stats(),
            order,
        })
    }

    /// Runs the search, calling `observer` at every node visited (pairing nodes after their
    /// joint test, unpaired nodes when entered): the hook the tests use to check the
    /// incremental joint distance against one computed from scratch at every node.
    ///
    /// # Errors
    /// [`AssociationError::Model`] when the model breaks the contract.
    pub fn solve_with_observer(
        &self,
        model: &dyn CompatibilityModel,
        observer: &mut dyn FnMut(&NodeVisit<'_>),
    ) -> Result<JcbbOutcome, AssociationError> {
        let candidates = self.gate.candidates(model)?;
        self.solve_candidates(model, &candidates, observer)
    }
}

impl Associator for Jcbb {
    fn name(&self) -> &'static str {
        "jcbb"
    }

    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        self.solve(model).map(|o| o.hypothesis)
    }
}

struct Search<'a> {
    model: &'a dyn CompatibilityModel,
    candidates: &'a Candidates,
    order: &'a [usize],
    thresholds: &'a [f64],
    one_to_one: bool,
    budget: u64,
    joint: JointCompatibility,
    /// How many held pairings use each feature.
    used: Vec<u32>,
    best: Vec<Pairing>,
    best_distance: f64,
    best_dof: usize,
    leaf_reached: bool,
    stopped: bool,
    nodes: u64,
    joint_tests: u64,
    not_pd: u64,
    observer: &'a mut dyn FnMut(&NodeVisit<'_>),
}

impl Search<'_> {
    /// Upper bound on the pairings still possible after depth `t`.
    fn potential(&self, t: usize) -> usize {
        if self.one_to_one {
            self.order[t..]
                .iter()
                .filter(|&&o| self.candidates.of(o).iter().any(|c| self.used[c.feature] == 0))
                .count()
        } else {
            self.order.len() - t
        }
    }

    /// Whether a node with `count` pairings, bound `bound` and distance `distance` may still
    /// beat the best hypothesis.
    fn promising(&self, bound: usize, distance: f64) -> bool {
        let best = self.best.len();
        bound > best || (bound == best && distance < self.best_distance)
    }

    /// Counts a node, unless the budget is spent (only after the first leaf).
    fn spend(&mut self) -> bool {
        if self.leaf_reached && self.nodes >= self.budget {
            self.stopped = true;
            return false;
        }
        self.nodes += 1;
        true
    }

    fn descend(&mut self, t: usize) -> Result<(), AssociationError> {
        let k = self.joint.len();
        if t == self.order.len() {
            let d = self.joint.distance();
            if !self.leaf_reached
                || k > self.best.len()
                || (k == self.best.len() && d < self.best_distance)
            {
                self.best.clear();
                self.best.extend_from_slice(self.joint.pairings());
                self.best_distance = d;
                self.best_dof = self.joint.dof();
            }
            self.leaf_reached = true;
            return Ok(());
        }
        let o = self.order[t];
        let remaining = self.order.len() - t - 1;
        let candidates = self.candidates.of(o);
        for c in candidates {
            // Even a pairing here with every later observation paired cannot win.
            if self.leaf_reached && k + 1 + remaining < self.best.len() {
                break;
            }
            if self.one_to_one && self.used[c.feature] > 0 {
                continue;
            }
            if !self.spend() {
                return Ok(());
            }
            self.joint_tests += 1;
            let pairing = Pairing { observation: o, feature: c.feature };
            let pushed = self.joint.push(self.model, pairing, &c.innovation)?;
            let Some(distance) = pushed else {
                self.not_pd += 1;
                let dof = self.joint.dof() + c.innovation.dim;
                (self.observer)(&NodeVisit {
                    kind: NodeKind::Pairing,
                    depth: t + 1,
                    parent: self.joint.pairings(),
                    tested: Some(pairing),
                    dof,
                    distance: None,
                    threshold: self.thresholds[dof],
                    accepted: false,
                });
                continue;
            };
            let dof = self.joint.dof();
            let threshold = self.thresholds[dof];
            let accepted = distance < threshold;
            (self.observer)(&NodeVisit {
                kind: NodeKind::Pairing,
                depth: t + 1,
                parent: &self.joint.pairings()[..k],
                tested: Some(pairing),
                dof,
                distance: Some(distance),
                threshold,
                accepted,
            });
            if accepted {
                self.used[c.feature] += 1;
                let bound = k + 1 + self.potential(t + 1);
                if !self.leaf_reached || self.promising(bound, distance) {
                    self.descend(t + 1)?;
                }
                self.used[c.feature] -= 1;
            }
            self.joint.pop();
            if self.stopped {
                return Ok(());
            }
        }
        let bound = k + self.potential(t + 1);
        if !self.leaf_reached || self.promising(bound, self.joint.distance()) {
            if !self.spend() {
                return Ok(());
            }
            (self.observer)(&NodeVisit {
                kind: NodeKind::Unpaired,
                depth: t + 1,
                parent: self.joint.pairings(),
                tested: None,
                dof: self.joint.dof(),
                distance: Some(self.joint.distance()),
                threshold: 0.0,
                accepted: true,
            });
            self.descend(t + 1)?;
        }
        Ok(())
    }
}
