//! The boundaries between the pieces of a cluster: points moved to the line they fit better,
//! corner points (fitting both lines) left out of both, and outlier end points cut off.

use super::work::{Piece, Work};
use super::{Extractor, PieceRejection};

/// Most points moved across one boundary between two pieces.
const MAX_BOUNDARY_MOVES: usize = 4;
/// Most points cut off each end of a piece.
const MAX_TRIMMED_PER_END: usize = 2;

impl Extractor {
    /// Moves points across the boundaries between adjacent pieces of one cluster to the line
    /// they are closer to (a split point is a corner that fits both; a noisy corner leaves
    /// points of one wall at the end of the other's piece). A point is compared with its own
    /// line fitted without it (leave one out), so that it does not pull its line towards
    /// itself. Returns the number of points moved.
    pub(super) fn reassign(&self, w: &Work, pieces: &mut [Piece]) -> usize {
        let mut moved = 0;
        for i in 0..pieces.len().saturating_sub(1) {
            let (mut a, mut b) = (pieces[i], pieces[i + 1]);
            if a.left_out.is_some() || b.left_out.is_some() {
                continue;
            }
            let mut changed = false;
            for _ in 0..MAX_BOUNDARY_MOVES {
                let (last, first) = (w.p[a.e - 1], w.p[b.s]);
                let to_b = a.e - a.s > 2
                    && match (w.fit(a.s, a.e - 1), w.fit(b.s, b.e)) {
                        (Some(fa), Some(fb)) => {
                            fb.offset_of(&last).abs() < fa.offset_of(&last).abs()
                        }
                        _ => false,
                    };
                let to_a = !to_b
                    && b.e - b.s > 2
                    && match (w.fit(a.s, a.e), w.fit(b.s + 1, b.e)) {
                        (Some(fa), Some(fb)) => {
                            fa.offset_of(&first).abs() < fb.offset_of(&first).abs()
                        }
                        _ => false,
                    };
                if to_b {
                    a.e -= 1;
                    b.s -= 1;
                } else if to_a {
                    a.e += 1;
                    b.s += 1;
                } else {
                    break;
                }
                moved += 1;
                changed = true;
            }
            if changed {
                pieces[i] = self.piece(w, a.s, a.e);
                pieces[i + 1] = self.piece(w, b.s, b.e);
            }
        }
        moved
    }

    /// Leaves out of both pieces a boundary point that fits both lines (within the 1-dof
    /// merge gate of each, its own line fitted without it): a point at a corner. Which piece
    /// such a point joins depends on its noise, and under range noise at a slant that noise
    /// also moves it across the line, so keeping it would bias the fit that gets it. Each
    /// point left out becomes a one-point piece. Returns the number of points left out.
    pub(super) fn detach_corner_points(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
        let gate = self.merge_threshold_point;
        let mut out: Vec<Piece> = Vec::with_capacity(pieces.len() + 4);
        let mut detached = 0;
        let mut pending: Option<Piece> = None;
        for i in 0..pieces.len() {
            let mut cur = pending.take().unwrap_or(pieces[i]);
            if let Some(next) = pieces.get(i + 1).copied()
                && cur.e - cur.s >= 4
                && next.e - next.s >= 4
                && next.s == cur.e
                && cur.left_out.is_none()
                && next.left_out.is_none()
            {
                let ambiguous = |k: usize, own: &Piece, other: &Piece| {
                    self.point_to_rest(w, own, k) < gate && self.point_to_line(w, other, k) < gate
                };
                let (last, first) = (cur.e - 1, next.s);
                if ambiguous(last, &cur, &next) {
                    cur = self.piece(w, cur.s, last);
                    out.push(cur);
                    out.push(self.piece(w, last, last + 1).left_out(PieceRejection::CornerPoint));
                    detached += 1;
                    continue;
                }
                if ambiguous(first, &next, &cur) {
                    out.push(cur);
                    out.push(self.piece(w, first, first + 1).left_out(PieceRejection::CornerPoint));
                    pending = Some(self.piece(w, first + 1, next.e));
                    detached += 1;
                    continue;
                }
            }
            out.push(cur);
        }
        *pieces = out;
        detached
    }

    /// Cuts off the end points of each piece that are outliers of the rest of the piece's
    /// line (a point of another object, a mixed pixel), each into a one-point piece. Returns
    /// the number of points cut.
    pub(super) fn trim_ends(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
        let mut trimmed = 0;
        let mut out = Vec::with_capacity(pieces.len());
        for piece in pieces.iter() {
            let mut cur = *piece;
            if cur.left_out.is_some() {
                out.push(cur);
                continue;
            }
            let (mut head, mut tail) = (Vec::new(), Vec::new());
            for _ in 0..MAX_TRIMMED_PER_END {
                if cur.e - cur.s <= self.config.min_points.max(3)
                    || !self.is_outlier(self.point_to_rest(w, &cur, cur.e - 1))
                {
                    break;
                }
                tail.push(self.piece(w, cur.e - 1, cur.e).left_out(PieceRejection::Outlier));
                cur = self.piece(w, cur.s, cur.e - 1);
            }
            for _ in 0..MAX_TRIMMED_PER_END {
                if cur.e - cur.s <= self.config.min_points.max(3)
                    || !self.is_outlier(self.point_to_rest(w, &cur, cur.s))
                {
                    break;
                }
                head.push(self.piece(w, cur.s, cur.s + 1).left_out(PieceRejection::Outlier));
                cur = self.piece(w, cur.s + 1, cur.e);
            }
            trimmed += head.len() + tail.len();
            out.extend(head);
            out.push(cur);
            out.extend(tail.into_iter().rev());
        }
        *pieces = out;
        trimmed
    }
}
