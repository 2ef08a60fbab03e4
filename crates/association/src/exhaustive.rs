//! The reference search: every hypothesis of JCBB's search space, without any bound, each joint
//! distance computed from scratch ([`joint_distance`]).
//!
//! It visits every hypothesis whose prefixes (in [`search_order`]) are all jointly compatible —
//! the space JCBB searches, see [`jcbb`](crate::jcbb) — and returns the one with most pairings,
//! ties by the lower joint distance. It shares with JCBB only the definition (gate, order,
//! thresholds); the search, the bounds and the incremental factor are JCBB's own, and are what
//! the property tests compare. Exponential: meant for small problems (tests, checking a hard
//! case offline); it refuses to go past `max_nodes`.

use serde::{Deserialize, Serialize};

use crate::gating::check_confidence;
use crate::jcbb::joint_thresholds;
use crate::{
    AssociationError, Associator, Candidates, CompatibilityModel, Gate, Hypothesis, JcbbConfig,
    Pairing, joint_distance, search_order,
};

/// Configuration of [`Exhaustive`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExhaustiveConfig {
    /// The definition of the search space, shared with JCBB (its `node_budget` is ignored).
    pub jcbb: JcbbConfig,
    /// Nodes after which the search gives up with [`AssociationError::TooLarge`] (at least 1).
    pub max_nodes: u64,
}

impl ExhaustiveConfig {
    /// JCBB's [`paper`](JcbbConfig::paper) search space, at most 10 million nodes.
    #[must_use]
    pub const fn paper() -> Self {
        Self { jcbb: JcbbConfig::paper(), max_nodes: 10_000_000 }
    }
}

impl Default for ExhaustiveConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// The exhaustive reference search; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Exhaustive {
    config: ExhaustiveConfig,
    gate: Gate,
}

impl Exhaustive {
    /// An exhaustive search.
    ///
    /// # Errors
    /// [`AssociationError::Config`] for a confidence outside `(0, 1)` or `max_nodes = 0`.
    pub fn new(config: ExhaustiveConfig) -> Result<Self, AssociationError> {
        check_confidence("joint_confidence", config.jcbb.joint_confidence)?;
        if config.max_nodes == 0 {
            return Err(AssociationError::Config {
                what: "max_nodes",
                value: 0.0,
                range: "[1, 2^64)",
            });
        }
        Ok(Self { gate: Gate::new(config.jcbb.gating)?, config })
    }

    /// Searches `candidates` (gated from `model`); returns the hypothesis and the nodes
    /// visited.
    ///
    /// # Errors
    /// [`AssociationError::TooLarge`] past `max_nodes`; [`AssociationError::Model`] when the
    /// model breaks the contract; [`AssociationError::Input`] when `candidates` do not fit the
    /// model.
    pub fn solve_candidates(
        &self,
        model: &dyn CompatibilityModel,
        candidates: &Candidates,
    ) -> Result<Hypothesis, AssociationError> {
        candidates.check_against(model)?;
        let order = search_order(candidates, self.config.jcbb.order);
        let max_dof: usize = order
            .iter()
            .map(|&i| candidates.of(i).iter().map(|c| c.innovation.dim).max().unwrap_or(0))
            .sum();
        let thresholds = joint_thresholds(self.config.jcbb.joint_confidence, max_dof)?;
        let mut state = State {
            model,
            candidates,
            order: &order,
            thresholds: &thresholds,
            one_to_one: self.config.jcbb.one_to_one,
            max_nodes: self.config.max_nodes,
            current: Vec::new(),
            best: Vec::new(),
            best_distance: f64::INFINITY,
            nodes: 0,
        };
        state.visit(0, 0.0)?;
        let mut h = Hypothesis::empty(model.num_observations());
        for p in &state.best {
            h.pairings[p.observation] = Some(p.feature);
        }
        h.joint_distance = if state.best.is_empty() { 0.0 } else { state.best_distance };
        h.nodes = state.nodes;
        Ok(h)
    }
}

impl Associator for Exhaustive {
    fn name(&self) -> &'static str {
        "exhaustive"
    }

    fn associate(&self, model: &dyn CompatibilityModel) -> Result<Hypothesis, AssociationError> {
        let candidates = self.gate.candidates(model)?;
        self.solve_candidates(model, &candidates)
    }
}

struct State<'a> {
    model: &'a dyn CompatibilityModel,
    candidates: &'a Candidates,
    order: &'a [usize],
    thresholds: &'a [f64],
    one_to_one: bool,
    max_nodes: u64,
    current: Vec<Pairing>,
    best: Vec<Pairing>,
    best_distance: f64,
    nodes: u64,
}

impl State<'_> {
    fn count(&mut self) -> Result<(), AssociationError> {
        self.nodes += 1;
        if self.nodes > self.max_nodes {
            return Err(AssociationError::TooLarge {
                what: "exhaustive association search",
                limit: self.max_nodes,
            });
        }
        Ok(())
    }

    fn visit(&mut self, t: usize, distance: f64) -> Result<(), AssociationError> {
        if t == self.order.len() {
            let (k, best) = (self.current.len(), self.best.len());
            if k > best || (k == best && distance < self.best_distance) {
                self.best.clone_from(&self.current);
                self.best_distance = distance;
            }
            return Ok(());
        }
        let o = self.order[t];
        for c in self.candidates.of(o) {
            if self.one_to_one && self.current.iter().any(|p| p.feature == c.feature) {
                continue;
            }
            self.count()?;
            self.current.push(Pairing { observation: o, feature: c.feature });
            if let Some(j) = joint_distance(self.model, &self.current)?
                && j.distance < self.thresholds[j.dof]
            {
                self.visit(t + 1, j.distance)?;
            }
            self.current.pop();
        }
        self.count()?;
        self.visit(t + 1, distance)
    }
}
