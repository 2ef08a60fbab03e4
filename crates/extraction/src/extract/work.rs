//! The working state of one scan: its valid points in processing order with the running sums
//! of their clusters (`Work`), and the runs of points the stages cut them into (`Piece`).

use nalgebra::{Matrix2, Vector2};

use super::{Extractor, PieceRejection};
use crate::fit::{LineFit, Moments, fit_statistics};

/// The points of a scan in processing order.
#[derive(Default)]
pub(super) struct Work {
    pub(super) beam: Vec<usize>,
    pub(super) p: Vec<Vector2<f64>>,
    /// Unit beam directions (sensor frame).
    pub(super) b: Vec<Vector2<f64>>,
    pub(super) r: Vec<f64>,
    pub(super) phi: Vec<f64>,
    /// `brk[k]`: a cluster starts at point `k`.
    pub(super) brk: Vec<bool>,
    /// `prefix[k]`: sums of points `0..k`, each relative to its cluster's first point.
    pub(super) prefix: Vec<Moments>,
    /// First point of the cluster of each point.
    pub(super) cluster_start: Vec<usize>,
}

impl Work {
    pub(super) fn with_capacity(n: usize) -> Self {
        Self {
            beam: Vec::with_capacity(n),
            p: Vec::with_capacity(n),
            b: Vec::with_capacity(n),
            r: Vec::with_capacity(n),
            phi: Vec::with_capacity(n),
            brk: Vec::with_capacity(n),
            prefix: Vec::with_capacity(n + 1),
            cluster_start: Vec::with_capacity(n),
        }
    }

    pub(super) fn len(&self) -> usize {
        self.p.len()
    }

    pub(super) fn rotate_left(&mut self, k: usize) {
        self.beam.rotate_left(k);
        self.p.rotate_left(k);
        self.b.rotate_left(k);
        self.r.rotate_left(k);
        self.phi.rotate_left(k);
        self.brk.rotate_left(k);
    }

    pub(super) fn build_prefix(&mut self) {
        let n = self.len();
        self.prefix.clear();
        self.prefix.push(Moments::default());
        self.cluster_start.clear();
        let mut start = 0;
        for k in 0..n {
            if self.brk[k] {
                start = k;
            }
            self.cluster_start.push(start);
            let m = self.prefix[k].add(&Moments::of_point(&(self.p[k] - self.p[start])));
            self.prefix.push(m);
        }
    }

    /// The running sums of points `s..e` (one cluster), relative to the cluster's first point.
    #[inline]
    pub(super) fn moments(&self, s: usize, e: usize) -> Moments {
        self.prefix[e].sub(&self.prefix[s])
    }

    /// The TLS fit of points `s..e` (one cluster), directed with the sensor on its left (from
    /// the first to the last point: the points are in counter-clockwise order).
    pub(super) fn fit(&self, s: usize, e: usize) -> Option<LineFit> {
        if e < s + 2 {
            return None;
        }
        let m = self.prefix[e].sub(&self.prefix[s]);
        let origin = self.p[self.cluster_start[s]];
        LineFit::from_moments(&m, &origin).map(|f| f.facing_sensor(&(self.p[e - 1] - self.p[s])))
    }
}

/// A piece with its fit and the fit's covariance at the centroid.
#[derive(Clone, Copy)]
pub(super) struct Piece {
    pub(super) s: usize,
    pub(super) e: usize,
    pub(super) fit: Option<(LineFit, Matrix2<f64>)>,
    /// Set for points left out on purpose: the reason they are not a segment.
    pub(super) left_out: Option<PieceRejection>,
}

impl Piece {
    pub(super) fn left_out(mut self, why: PieceRejection) -> Self {
        self.left_out = Some(why);
        self
    }
}

impl Extractor {
    /// A piece of points `s..e` (one cluster) with its fit and the fit's covariance at the
    /// centroid.
    pub(super) fn piece(&self, w: &Work, s: usize, e: usize) -> Piece {
        let fit = w.fit(s, e).map(|f| {
            let stats = fit_statistics(&f, &w.p[s..e], &w.r[s..e], &w.b[s..e], &self.noise);
            (f, stats.cov_at_centroid)
        });
        Piece { s, e, fit, left_out: None }
    }
}
