//! The recursive split of each cluster (at corners, and around points that break its
//! straightness) and the greedy chi-square merge of adjacent colinear pieces.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

use nalgebra::Vector2;
use segslam_geometry::angle_diff;

use super::stats::{mahalanobis2, slide};
use super::work::{Piece, Work};
use super::{Extractor, MIN_LINE_POINTS, PieceRejection, ScanDiagnostics};

impl Extractor {
    /// Split every cluster recursively, then merge adjacent colinear pieces. One list of
    /// pieces per cluster.
    pub(super) fn split_and_merge(
        &self,
        w: &Work,
        clusters: &[(usize, usize)],
        diag: &mut ScanDiagnostics,
    ) -> Vec<Vec<Piece>> {
        clusters
            .iter()
            .map(|&(s, e)| {
                let mut ranges = Vec::new();
                diag.num_splits += self.split(w, s, e, &mut ranges);
                let mut pieces: Vec<Piece> = ranges
                    .iter()
                    .map(|&(s, e, done)| {
                        let piece = self.piece(w, s, e);
                        if done { piece } else { piece.left_out(PieceRejection::SplitBudget) }
                    })
                    .collect();
                diag.num_merges += self.merge(w, &mut pieces);
                pieces
            })
            .collect()
    }

    /// Recursive split at the point farthest from the chord. Appends the pieces of `s..e` to
    /// `out` in order, each with whether it was split to the end (`false`: the cluster ran
    /// out of [`split_budget`] first); every point goes to exactly one piece. Returns the
    /// number of splits.
    fn split(&self, w: &Work, s: usize, e: usize, out: &mut Vec<(usize, usize, bool)>) -> usize {
        let mut splits = 0;
        let budget = split_budget(e - s);
        let mut work = 0;
        let mut stack = vec![(s, e)];
        while let Some((s, e)) = stack.pop() {
            if e - s >= 3 {
                work += e - s;
                if work > budget {
                    // Out of budget: what is left unsplit is not known to be lines.
                    out.push((s, e, false));
                    while let Some((s, e)) = stack.pop() {
                        out.push((s, e, e - s < 3));
                    }
                    // The stack holds its pieces last first.
                    out.sort_unstable_by_key(|&(s, _, _)| s);
                    break;
                }
                let (a, b) = (w.p[s], w.p[e - 1]);
                let chord = b - a;
                let length = chord.norm();
                let (mut far, mut far_d) = (s, -1.0);
                for k in s + 1..e - 1 {
                    let d = if length > 1e-12 {
                        ((w.p[k] - a).perp(&chord) / length).abs()
                    } else {
                        (w.p[k] - a).norm()
                    };
                    if d > far_d {
                        far = k;
                        far_d = d;
                    }
                }
                // A corner: the farthest point is off the chord by more than the split distance
                // and its noise; cut where two lines fit best.
                // The noise of a point's distance from the chord includes the chord's own
                // endpoints' noise, interpolated to the point.
                let far_sigma = if length > 1e-12 {
                    let normal = Vector2::new(-chord.y, chord.x) / length;
                    let var = |k: usize| self.noise.across_variance(&w.b[k], w.r[k], &normal);
                    let l = ((w.p[far] - a).dot(&chord) / (length * length)).clamp(0.0, 1.0);
                    (var(far) + (1.0 - l).powi(2) * var(s) + l * l * var(e - 1)).sqrt()
                } else {
                    0.0
                };
                let threshold =
                    self.config.split_distance.max(self.config.split_sigmas * far_sigma);
                if far_d > threshold {
                    let cut = self.best_cut(w, s, e, far);
                    stack.push((cut, e));
                    stack.push((s, cut));
                    splits += 1;
                    continue;
                }
                // Not a corner; if the residuals are not those of a line, cut out the
                // worst-fitting point on its own (an outlier, or the next wall's point left by
                // a noisy corner): the merge bridges or rejoins it if it fits after all.
                if let Some(k) = self.worst_fitting_point(w, s, e) {
                    if k + 1 < e {
                        stack.push((k + 1, e));
                    }
                    stack.push((k, k + 1));
                    if k > s {
                        stack.push((s, k));
                    }
                    splits += 1;
                    continue;
                }
            }
            out.push((s, e, true));
        }
        splits
    }

    /// Where to cut `s..e` (into `s..cut` and `cut..e`) near its point `far` farthest from the
    /// chord: the cut that minimises the residual of two TLS lines, among cuts within
    /// `max(3, n/8)` points of `far`. The farthest point alone misplaces the corner when the
    /// piece ends a point or two past it (the chord is then tilted); the two-line residual
    /// does not (each candidate costs O(1) with the running sums).
    fn best_cut(&self, w: &Work, s: usize, e: usize, far: usize) -> usize {
        let reach = ((e - s) / 8).max(3);
        let lo = far.saturating_sub(reach).max(s + 2);
        let hi = (far + 1 + reach).min(e - 2);
        let mut best = (far + 1, f64::INFINITY);
        for cut in lo..=hi {
            let cost = w.moments(s, cut).across() + w.moments(cut, e).across();
            if cost < best.1 {
                best = (cut, cost);
            }
        }
        best.0
    }

    /// If the residuals of the TLS fit of `s..e` are not consistent with the beam noise
    /// (`Σ e²/v` above the `χ²(n − 2)` quantile), the point with the largest normalised
    /// residual. Fewer than 4 points always pass.
    fn worst_fitting_point(&self, w: &Work, s: usize, e: usize) -> Option<usize> {
        if e - s < 4 {
            return None;
        }
        let fit = w.fit(s, e)?;
        let (mut chi2, mut worst, mut worst_z) = (0.0, s, -1.0);
        for k in s..e {
            let d = fit.offset_of(&w.p[k]);
            let z = d * d / self.noise.across_variance(&w.b[k], w.r[k], &fit.normal);
            chi2 += z;
            if z > worst_z {
                worst = k;
                worst_z = z;
            }
        }
        (chi2 > self.line_quantile(e - s - 2)).then_some(worst)
    }

    /// The merge statistic of adjacent pieces `a` then `b`, normalised by its chi-square
    /// threshold (below 1: merge), or `None` when they cannot be compared. Two lines are
    /// compared by their parameters where they meet (2 dof); a piece of fewer than
    /// [`MIN_LINE_POINTS`] points, whose direction means nothing, by the distances of its
    /// points from the other's line (1 dof each).
    fn merge_statistic(&self, w: &Work, a: &Piece, b: &Piece) -> Option<f64> {
        if a.left_out.is_some() || b.left_out.is_some() {
            return None;
        }
        let small = |p: &Piece| p.e - p.s < MIN_LINE_POINTS;
        if small(a) || small(b) {
            let (few, line) = if small(a) { (a, b) } else { (b, a) };
            if small(line) {
                return None;
            }
            let n = few.e - few.s;
            let sum: f64 = (few.s..few.e).map(|k| self.point_to_line(w, line, k)).sum();
            let threshold =
                if n == 1 { self.merge_threshold_point } else { self.merge_quantile(n) };
            return sum.is_finite().then(|| sum / threshold);
        }
        let ((fa, pa), (fb, pb)) = (a.fit?, b.fit?);
        if fa.direction.dot(&fb.direction) <= 0.0 {
            return None;
        }
        // Compare both lines where they meet, in a frame on A's line.
        let junction = 0.5 * (w.p[a.e - 1] + w.p[b.s]);
        let ta = fa.coordinate_of(&junction);
        let origin = fa.centroid + fa.direction * ta;
        let tb = fb.coordinate_of(&origin);
        let d = Vector2::new(-fb.offset_of(&origin), angle_diff(fb.angle(), fa.angle()));
        let s = slide(&pa, ta) + slide(&pb, tb);
        mahalanobis2(&d, &s).map(|d2| d2 / self.merge_threshold_lines)
    }

    /// Whether the merge may bridge `middle` to join `a` and `b`: `middle` is too small to be
    /// a segment (an outlier or two, which the straightness split cuts out), its points lie
    /// within `split_distance` of `a`'s line (so it is not a bump on the wall), and `a` and
    /// `b` are lines.
    fn can_bridge(&self, w: &Work, a: &Piece, middle: &Piece, b: &Piece) -> bool {
        let Some((fa, _)) = a.fit else { return false };
        middle.left_out.is_none()
            && middle.e - middle.s < self.config.min_points
            && a.e - a.s >= MIN_LINE_POINTS
            && b.e - b.s >= MIN_LINE_POINTS
            && (middle.s..middle.e)
                .all(|k| fa.offset_of(&w.p[k]).abs() <= self.config.split_distance)
    }

    /// Greedy merge of adjacent pieces, the most compatible first. Also bridges a piece too
    /// small to be a segment when the lines on both sides of it pass the 2-dof test
    /// ([`Extractor::can_bridge`]): a wall is not broken by one bad reading. Returns the
    /// number of merges.
    ///
    /// The candidates wait in a heap ordered by (statistic, position, span), so that each
    /// merge costs O(log n) and recomputes only the candidates that involve the merged piece
    /// (a rescan of every pair after every merge is quadratic: 34 500 merges of a
    /// 94 000-point cluster took 6 s). The order is the rescan's: the smallest statistic
    /// first, ties to the leftmost pair, a pair before a bridge.
    fn merge(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
        let n = pieces.len();
        if n < 2 {
            return 0;
        }
        let mut list = PieceList::new(n);
        let mut heap = BinaryHeap::new();
        for i in 0..n {
            self.push_candidates(w, pieces, &list, i, &[2, 3], &mut heap);
        }
        let mut merges = 0;
        while let Some(Reverse(c)) = heap.pop() {
            if !list.is_current(&c) {
                continue;
            }
            let first = c.ids[0];
            let last = c.ids[c.span - 1];
            pieces[first] = self.piece(w, pieces[first].s, pieces[last].e);
            list.absorb(first, c.span);
            merges += 1;
            // Every candidate that involves the new piece: as the third, second or first.
            if let Some(p) = list.prev[first] {
                if let Some(pp) = list.prev[p] {
                    self.push_candidates(w, pieces, &list, pp, &[3], &mut heap);
                }
                self.push_candidates(w, pieces, &list, p, &[2, 3], &mut heap);
            }
            self.push_candidates(w, pieces, &list, first, &[2, 3], &mut heap);
        }
        let mut kept = Vec::with_capacity(n - merges);
        let mut at = Some(0);
        while let Some(i) = at {
            kept.push(pieces[i]);
            at = list.next[i];
        }
        *pieces = kept;
        merges
    }

    /// Push the merge candidates that start at piece `i` with the given spans (2: `i` and
    /// the next; 3: `i` and the one after the next, bridged) whose statistic is below 1.
    fn push_candidates(
        &self,
        w: &Work,
        pieces: &[Piece],
        list: &PieceList,
        i: usize,
        spans: &[usize],
        heap: &mut BinaryHeap<Reverse<Candidate>>,
    ) {
        let Some(j) = list.next[i] else { return };
        let k = list.next[j];
        for &span in spans {
            let (stat, ids) = match (span, k) {
                (2, _) => (self.merge_statistic(w, &pieces[i], &pieces[j]), [i, j, j]),
                (3, Some(k)) if self.can_bridge(w, &pieces[i], &pieces[j], &pieces[k]) => {
                    (self.merge_statistic(w, &pieces[i], &pieces[k]), [i, j, k])
                }
                _ => continue,
            };
            if let Some(stat) = stat
                && stat < 1.0
            {
                let versions = ids.map(|id| list.version[id]);
                heap.push(Reverse(Candidate { stat, start: pieces[i].s, span, ids, versions }));
            }
        }
    }

    /// For a closed contour: if the first and last pieces continue each other across the
    /// seam, the rotation that starts the contour at the first piece's end (a corner).
    pub(super) fn seam_rotation(&self, w: &Work, pieces: &[Vec<Piece>]) -> Option<usize> {
        let cluster = pieces.first()?;
        if cluster.len() < 2 {
            return None;
        }
        let (first, last) = (cluster[0], cluster[cluster.len() - 1]);
        let s = self.merge_statistic(w, &last, &first)?;
        (s < 1.0).then_some(first.e)
    }
}

/// Work allowed to the split of a cluster of `n` points, in points visited:
/// `16 n (log2 n + 1)`. A split that halves its pieces visits about `n (log2 n + 1)`; one
/// that cuts a point at a time off a long piece visits `n²/2`, and a scan built for it (the
/// fuzzer's, 94 000 points) took 3 s. The most the real logs and the simulated worlds use is
/// 2.8 times the halving cost (mit-csail), so the budget is never reached on a real scan.
fn split_budget(n: usize) -> usize {
    let log2 = n.max(1).ilog2() as usize;
    16usize.saturating_mul(n).saturating_mul(log2 + 1)
}

/// A merge candidate: pieces `ids[..span]` (adjacent, in order), as they were when it was
/// computed (`versions`).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    stat: f64,
    /// The first piece's first point: the position, for the order of ties.
    start: usize,
    span: usize,
    ids: [usize; 3],
    versions: [u32; 3],
}

impl Candidate {
    fn key(&self) -> (f64, usize, usize) {
        (self.stat, self.start, self.span)
    }
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        let ((a, sa, na), (b, sb, nb)) = (self.key(), other.key());
        a.total_cmp(&b).then(sa.cmp(&sb)).then(na.cmp(&nb))
    }
}

/// The pieces of a cluster as a doubly linked list, with a version per piece that a merge
/// bumps (of the merged piece and of the pieces it absorbed), so that stale candidates are
/// recognised when they come out of the heap.
struct PieceList {
    next: Vec<Option<usize>>,
    prev: Vec<Option<usize>>,
    version: Vec<u32>,
}

impl PieceList {
    fn new(n: usize) -> Self {
        Self {
            next: (0..n).map(|i| (i + 1 < n).then_some(i + 1)).collect(),
            prev: (0..n).map(|i| i.checked_sub(1)).collect(),
            version: vec![0; n],
        }
    }

    /// Whether every piece of `c` is still there as it was.
    fn is_current(&self, c: &Candidate) -> bool {
        (0..c.span).all(|k| self.version[c.ids[k]] == c.versions[k])
    }

    /// Piece `first` takes the place of itself and the `span - 1` pieces after it.
    fn absorb(&mut self, first: usize, span: usize) {
        let mut after = self.next[first];
        for _ in 1..span {
            let Some(gone) = after else { break };
            self.version[gone] += 1;
            after = self.next[gone];
        }
        self.next[first] = after;
        if let Some(a) = after {
            self.prev[a] = Some(first);
        }
        self.version[first] += 1;
    }
}
