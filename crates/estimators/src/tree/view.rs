//! The tree seen by an associator ([`TreeView`]): every feature measured through its chain of
//! links to the robot, with the chain's covariance products made once per frame and pairing.

use std::collections::HashMap;

use nalgebra::Matrix3;
use segslam_association::{CompatibilityModel, Innovation, Pairing};
use segslam_geometry::{FeatureKind, Observation, Segment};

use super::{Chain, Tree};
use crate::checks::{perturbation_to_additive, symmetrize3};
use crate::filter::{JacobianBlock, jacobians_on_line, overlap_gate};
use crate::{MeasurementLinearization, linearize_pairing};

/// The tree seen by an associator: the observations of one scan and every feature, each
/// measured through its chain.
pub(super) struct TreeView<'a> {
    tree: &'a Tree,
    chain: &'a Chain,
    observations: &'a [Observation],
    /// The element index of every feature, in order.
    features: &'a [usize],
    /// `q[a] = Σ_(i≥a) P[:, l_i] T_iᵀ` (`N x 3`, column-major) by frame `a`: the covariance
    /// of the state with the composition `x_FaR`'s perturbation, made on first use.
    q: std::cell::RefCell<Vec<Option<std::rc::Rc<Vec<f64>>>>>,
    /// `P Hᵀ` (`N x dim`, column-major) of each pairing asked for, so that an innovation
    /// covariance or a cross-covariance is `O(k)` in its chain's length, not `O(k²)`.
    ph: std::cell::RefCell<HashMap<(usize, usize), std::rc::Rc<Linearized>>>,
}

impl<'a> TreeView<'a> {
    pub(super) fn new(
        tree: &'a Tree,
        chain: &'a Chain,
        observations: &'a [Observation],
        features: &'a [usize],
    ) -> Self {
        Self {
            tree,
            chain,
            observations,
            features,
            q: std::cell::RefCell::new(Vec::new()),
            ph: std::cell::RefCell::new(HashMap::new()),
        }
    }

    /// `q_a = Σ_(i≥a) P[:, l_i] T_iᵀ` for the frame `a` (`N x 3`, column-major): the suffix
    /// sums from the robot down to `a`, made on first use and kept for the scan (`O(N)` per
    /// link, each link once), so that only as far back as a cross-covariance asks is paid.
    fn q(&self, a: usize) -> std::rc::Rc<Vec<f64>> {
        let links = self.chain.offsets.len();
        let mut cache = self.q.borrow_mut();
        if cache.is_empty() {
            cache.resize(links, None);
        }
        if let Some(q) = &cache[a] {
            return q.clone();
        }
        let f = &self.tree.filter;
        let n = f.dim();
        // The lowest link already summed (or the end), then down to `a`.
        let mut top = (a + 1..links).find(|&b| cache[b].is_some()).unwrap_or(links);
        while top > a {
            let link = top - 1;
            let mut q = cache
                .get(top)
                .and_then(|c| c.as_ref())
                .map_or_else(|| vec![0.0; 3 * n], |c| c.to_vec());
            let (o, t) = (self.chain.offsets[link], self.chain.transfer[link]);
            for r in 0..n {
                let p = [f.get(r, o), f.get(r, o + 1), f.get(r, o + 2)];
                if p.iter().all(|v| *v == 0.0) {
                    continue;
                }
                for c in 0..3 {
                    q[c * n + r] += p[0] * t[(c, 0)] + p[1] * t[(c, 1)] + p[2] * t[(c, 2)];
                }
            }
            cache[link] = Some(std::rc::Rc::new(q));
            top = link;
        }
        cache[a].clone().unwrap_or_default()
    }

    /// The pairing of observation `i` with feature `j`, linearised, with its `P Hᵀ`.
    fn pairing(&self, i: usize, j: usize) -> Option<std::rc::Rc<Linearized>> {
        if let Some(p) = self.ph.borrow().get(&(i, j)) {
            return Some(p.clone());
        }
        let (l, blocks) = self.lin(i, j)?;
        let a = self.frame(j)?;
        let f = &self.tree.filter;
        let n = f.dim();
        let q = self.q(a);
        let feature = blocks.last()?;
        let mut ph = vec![0.0; n * l.dim];
        for d in 0..l.dim {
            let col = &mut ph[d * n..(d + 1) * n];
            for (r, v) in col.iter_mut().enumerate() {
                let mut acc = 0.0;
                for c in 0..3 {
                    acc += q[c * n + r] * l.wrt_robot[(d, c)];
                }
                for k in 0..feature.dof {
                    acc += f.get(r, feature.offset + k) * feature.jacobian[(d, k)];
                }
                *v = acc;
            }
        }
        let p = std::rc::Rc::new(Linearized { l, blocks, ph });
        self.ph.borrow_mut().insert((i, j), p.clone());
        Some(p)
    }

    /// `s` symmetrised, zero outside its `dim x dim` block.
    fn clip(s: &Matrix3<f64>, dim: usize) -> Matrix3<f64> {
        let mut out = symmetrize3(s);
        for i in 0..3 {
            for j in 0..3 {
                if i >= dim || j >= dim {
                    out[(i, j)] = 0.0;
                }
            }
        }
        out
    }

    /// `H_a (P H_bᵀ)`: `dim_a x dim_b`, from `a`'s blocks and `b`'s `P Hᵀ` (`O(k_a)`).
    fn h_ph(a: &Linearized, b: &Linearized, n: usize) -> Matrix3<f64> {
        let mut out = Matrix3::zeros();
        for d2 in 0..b.l.dim {
            let col = &b.ph[d2 * n..(d2 + 1) * n];
            for blk in &a.blocks {
                for d1 in 0..a.l.dim {
                    let mut acc = 0.0;
                    for k in 0..blk.dof {
                        acc += blk.jacobian[(d1, k)] * col[blk.offset + k];
                    }
                    out[(d1, d2)] += acc;
                }
            }
        }
        out
    }
}

/// One pairing of a [`TreeView`], linearised: the pairing, its Jacobian blocks over the
/// chain, and `P Hᵀ` (`N x dim`, column-major).
struct Linearized {
    l: MeasurementLinearization,
    blocks: Vec<JacobianBlock>,
    ph: Vec<f64>,
}

impl TreeView<'_> {
    /// The chain index `a` of feature `j`'s frame (its links are `a..=m`).
    fn frame(&self, j: usize) -> Option<usize> {
        let el = self.tree.filter.elements().get(*self.features.get(j)?)?;
        self.tree.chain_index(el.id)
    }

    pub(super) fn lin(
        &self,
        i: usize,
        j: usize,
    ) -> Option<(MeasurementLinearization, Vec<JacobianBlock>)> {
        let obs = self.observations.get(i)?;
        let e = *self.features.get(j)?;
        let el = &self.tree.filter.elements()[e];
        let a = self.frame(j)?;
        let robot = self.chain.poses.get(a)?;
        let config = self.tree.filter.config();
        let mut l =
            linearize_pairing(config.measurement, robot, obs, &el.estimate, el.kind).ok()?;
        if config.segment_jacobians_on_line {
            // The Jacobians on the map line (`EkfConfig::segment_jacobians_on_line`), the
            // innovation from the observation.
            let now = (robot, &el.estimate);
            jacobians_on_line(config.measurement, obs, el.kind, now, now, &mut l).ok()?;
        }
        let mut blocks: Vec<JacobianBlock> = (a..self.chain.poses.len())
            .map(|link| JacobianBlock {
                offset: self.chain.offsets[link],
                dof: 3,
                jacobian: l.wrt_robot * self.chain.transfer[link],
            })
            .collect();
        blocks.push(JacobianBlock {
            offset: el.offset,
            dof: el.kind.dof(),
            jacobian: l.wrt_feature,
        });
        Some((l, blocks))
    }
}

impl CompatibilityModel for TreeView<'_> {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.features.len()
    }

    /// `S` from the chain in `O(m − a)`: with `c = Σ_(i≥a) T_i d_i` the composition's
    /// perturbation, `cov(c) = Σ_a` and `cov(c, d_S) = Y = Σ_(i≥a) T_i P[l_i, S]`, so
    /// `S = H_R Σ_a H_Rᵀ + H_R Y H_Fᵀ + (H_R Y H_Fᵀ)ᵀ + H_F P_SS H_Fᵀ + noise` (a pairing's
    /// `P Hᵀ`, `O(N)`, is made only if a cross-covariance asks for it).
    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        if let Some(p) = self.ph.borrow().get(&(observation, feature)) {
            let n = self.tree.filter.dim();
            let s = Self::h_ph(p, p, n) + p.l.noise;
            return Some(Innovation { dim: p.l.dim, h: p.l.h, s: Self::clip(&s, p.l.dim) });
        }
        let (l, blocks) = self.lin(observation, feature)?;
        let a = self.frame(feature)?;
        let f = &self.tree.filter;
        let fb = blocks.last()?;
        // Y = Σ_(i≥a) T_i P[l_i, S]: O(m − a) blocks.
        let mut y = Matrix3::zeros();
        for link in a..self.chain.offsets.len() {
            let o = self.chain.offsets[link];
            y += self.chain.transfer[link] * f.block(o, 3, fb.offset, fb.dof);
        }
        let pss = f.block(fb.offset, fb.dof, fb.offset, fb.dof);
        let cross = l.wrt_robot * y * fb.jacobian.transpose();
        let s = l.wrt_robot * self.chain.sigma[a] * l.wrt_robot.transpose()
            + cross
            + cross.transpose()
            + fb.jacobian * pss * fb.jacobian.transpose()
            + l.noise;
        Some(Innovation { dim: l.dim, h: l.h, s: Self::clip(&s, l.dim) })
    }

    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        match (self.pairing(a.observation, a.feature), self.pairing(b.observation, b.feature)) {
            (Some(pa), Some(pb)) => Self::h_ph(&pa, &pb, self.tree.filter.dim()),
            _ => Matrix3::zeros(),
        }
    }

    /// Segments: the observed segment, placed in the feature's frame by the composition of
    /// the chain, overlaps the map segment within the EKF's margin widened by that
    /// composition's uncertainty (the EKF's gate with the robot in the feature's frame).
    /// Other kinds: open.
    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        let (Some(obs), Some(&e), Some(a)) =
            (self.observations.get(observation), self.features.get(feature), self.frame(feature))
        else {
            return false;
        };
        let el = &self.tree.filter.elements()[e];
        if obs.kind != FeatureKind::Segment || el.kind != FeatureKind::Segment {
            return true;
        }
        let (Some((s, t)), Some(seen)) = (el.extent, obs.segment_geometry()) else {
            return true;
        };
        let Ok(map) = Segment::new(el.estimate, s, t) else {
            return true;
        };
        let robot = self.chain.poses[a];
        let cov = perturbation_to_additive(&robot, &self.chain.sigma[a]);
        overlap_gate(self.tree.filter.config(), &map, &seen.in_frame(&robot), &robot, &cov)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let label = self.observations.get(observation)?.id?;
        self.features.iter().position(|&e| self.tree.filter.elements()[e].label == Some(label))
    }
}
