//! The extraction pipeline: range validity, ordering and the 360° seam, adaptive breakpoints,
//! recursive split, chi-square merge, boundary reassignment, TLS fits with covariances.

use std::f64::consts::TAU;

use nalgebra::{Matrix2, Matrix3, Vector2};
use segslam_geometry::{
    FeatureKind, GeometryError, LaserScan, Observation, Pose2, Segment, angle_diff, chi2_quantile,
};
use serde::{Deserialize, Serialize};

use crate::fit::{BeamNoise, LineFit, Moments, fit_statistics};
use crate::{ExtractionConfig, ExtractionError};

/// A scan covers the full circle when the angular gap between its last and first beams is at
/// most this many mean beam increments.
const FULL_CIRCLE_GAPS: f64 = 1.5;
/// Two points closer than this (m, relative to `1 + range`) are the same point.
const DUPLICATE_TOLERANCE: f64 = 1e-9;
/// Most points moved across one boundary between two pieces.
const MAX_BOUNDARY_MOVES: usize = 4;
/// Pieces with fewer points than this have no meaningful direction: they are merged point by
/// point.
const MIN_LINE_POINTS: usize = 3;
/// Most points cut off each end of a piece.
const MAX_TRIMMED_PER_END: usize = 2;
/// Degrees of freedom up to which the straightness quantiles are exact (tabulated); beyond,
/// the Wilson–Hilferty approximation (relative error below 1e-3 there).
const EXACT_QUANTILE_DOF: usize = 64;

/// Why a beam was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamRejection {
    /// The scan itself is malformed (see [`ScanDiagnostics::malformed`]).
    Malformed,
    /// The range is NaN (an erroneous reading, REP 117).
    NotANumber,
    /// No return: the range is `+∞` or at least the scan's `range_max` (max-range reading).
    NoReturn,
    /// The range is `−∞`, not positive, or below the scan's `range_min`.
    TooClose,
    /// The range is beyond [`ExtractionConfig::max_range`].
    BeyondTrustedRange,
    /// The same point as the previous beam's (repeated beam).
    Duplicate,
}

/// Why a piece of a scan (a run of consecutive points) was not reported as a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PieceRejection {
    /// Fewer than [`ExtractionConfig::min_points`] points.
    TooFewPoints,
    /// Shorter than [`ExtractionConfig::min_length`].
    TooShort,
    /// The points do not determine a line (all at one place) or give a non-finite result.
    Degenerate,
    /// A point at the boundary of two pieces that fits both lines (a corner), left out of
    /// both.
    CornerPoint,
    /// An end point of a piece that does not fit the rest of its line (an outlier, a point
    /// of another object).
    Outlier,
}

/// What became of one beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BeamLabel {
    /// Its point belongs to segment `k` of [`Extraction::segments`].
    Segment(usize),
    /// Its point belongs to rejected piece `k` of [`ScanDiagnostics::rejected_pieces`].
    RejectedPiece(usize),
    /// It was not used.
    Rejected(BeamRejection),
}

/// A run of points that did not make a segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RejectedPiece {
    /// Index of its first beam (scan order; may exceed `last_beam` across a 360° seam).
    pub first_beam: usize,
    /// Index of its last beam.
    pub last_beam: usize,
    /// Number of points.
    pub num_points: usize,
    /// Why.
    pub reason: PieceRejection,
}

/// Counts of rejected beams by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BeamCounts {
    /// [`BeamRejection::Malformed`].
    pub malformed: usize,
    /// [`BeamRejection::NotANumber`].
    pub not_a_number: usize,
    /// [`BeamRejection::NoReturn`].
    pub no_return: usize,
    /// [`BeamRejection::TooClose`].
    pub too_close: usize,
    /// [`BeamRejection::BeyondTrustedRange`].
    pub beyond_trusted_range: usize,
    /// [`BeamRejection::Duplicate`].
    pub duplicate: usize,
}

impl BeamCounts {
    fn count(&mut self, r: BeamRejection) {
        match r {
            BeamRejection::Malformed => self.malformed += 1,
            BeamRejection::NotANumber => self.not_a_number += 1,
            BeamRejection::NoReturn => self.no_return += 1,
            BeamRejection::TooClose => self.too_close += 1,
            BeamRejection::BeyondTrustedRange => self.beyond_trusted_range += 1,
            BeamRejection::Duplicate => self.duplicate += 1,
        }
    }

    /// Total rejected beams.
    #[must_use]
    pub fn total(&self) -> usize {
        self.malformed
            + self.not_a_number
            + self.no_return
            + self.too_close
            + self.beyond_trusted_range
            + self.duplicate
    }
}

/// What happened to a scan: every beam's fate and the work done. Serialises (for logs and
/// reports) with the malformation as its message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScanDiagnostics {
    /// Number of beams in the scan.
    pub num_beams: usize,
    /// Points that entered clustering (valid, not duplicate).
    pub num_points: usize,
    /// Rejected beams by reason.
    pub rejected_beams: BeamCounts,
    /// One label per beam, in scan order.
    pub labels: Vec<BeamLabel>,
    /// Clusters found by the breakpoint detector.
    pub num_clusters: usize,
    /// Splits made by the recursive split.
    pub num_splits: usize,
    /// Merges of adjacent colinear pieces.
    pub num_merges: usize,
    /// Points moved across a boundary between two pieces to the line they fit better.
    pub num_reassigned: usize,
    /// Points at a boundary between two pieces that fit both lines (a corner), left out of
    /// both; each becomes a one-point rejected piece.
    pub num_corner_points: usize,
    /// End points cut off their piece because they do not fit its line (outliers, points of
    /// another object); each becomes a one-point rejected piece.
    pub num_trimmed: usize,
    /// Runs of points not reported as segments, and why.
    pub rejected_pieces: Vec<RejectedPiece>,
    /// Whether the scan covers the full circle (its last and first beams are neighbours).
    pub full_circle: bool,
    /// Whether a full-circle scan had no breakpoint at all (one closed contour).
    pub closed_contour: bool,
    /// Why the scan is malformed, if it is (then no beam is used).
    #[serde(serialize_with = "message")]
    pub malformed: Option<GeometryError>,
}

fn message<S: serde::Serializer>(e: &Option<GeometryError>, s: S) -> Result<S::Ok, S::Error> {
    match e {
        Some(e) => s.serialize_some(&e.to_string()),
        None => s.serialize_none(),
    }
}

impl ScanDiagnostics {
    fn new(num_beams: usize) -> Self {
        Self {
            num_beams,
            num_points: 0,
            rejected_beams: BeamCounts::default(),
            labels: Vec::with_capacity(num_beams),
            num_clusters: 0,
            num_splits: 0,
            num_merges: 0,
            num_reassigned: 0,
            num_trimmed: 0,
            num_corner_points: 0,
            rejected_pieces: Vec::new(),
            full_circle: false,
            closed_contour: false,
            malformed: None,
        }
    }
}

/// One extracted segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExtractedSegment {
    /// The segment in the robot frame. Its frame's origin is the middle of the extent, its
    /// x axis runs from the first beam's point towards the last's (counter-clockwise scan
    /// order), so its y axis points to the side the sensor is on. Its endpoints
    /// ([`Segment::endpoints`]) are the projections of the extreme points on the fitted line.
    pub segment: Segment,
    /// Covariance of the perturbation `(dy, dθ)` of [`Segment::frame`] (m², m·rad, rad²).
    pub cov: Matrix2<f64>,
    /// The same as an estimator's observation (kind `Segment`, robot frame).
    pub observation: Observation,
    /// Number of points fitted.
    pub num_points: usize,
    /// Index of the first beam (scan order; exceeds `last_beam` across a 360° seam).
    pub first_beam: usize,
    /// Index of the last beam.
    pub last_beam: usize,
    /// Root mean square distance of the points from the fitted line (m).
    pub rms_residual: f64,
}

/// The result of extracting one scan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Extraction {
    /// The segments, in scan order.
    pub segments: Vec<ExtractedSegment>,
    /// What happened to every beam.
    pub diagnostics: ScanDiagnostics,
}

impl Extraction {
    /// The segments as observations for an estimator.
    #[must_use]
    pub fn observations(&self) -> Vec<Observation> {
        self.segments.iter().map(|s| s.observation).collect()
    }
}

/// The covariance of a segment's `(dy, dθ)` after sliding its frame `t` metres along the
/// line: `J P Jᵀ` with `J = FeatureKind::Segment.self_binding((t, 0, 0)) = [[1, t], [0, 1]]`
/// (written out here because the merge test calls it in its inner loop; a unit test checks it
/// against `self_binding`).
#[inline]
fn slide(p: &Matrix2<f64>, t: f64) -> Matrix2<f64> {
    let a = p[(0, 0)] + 2.0 * t * p[(0, 1)] + t * t * p[(1, 1)];
    let b = p[(0, 1)] + t * p[(1, 1)];
    Matrix2::new(a, b, b, p[(1, 1)])
}

/// The points of a scan in processing order.
#[derive(Default)]
struct Work {
    beam: Vec<usize>,
    p: Vec<Vector2<f64>>,
    /// Unit beam directions (sensor frame).
    b: Vec<Vector2<f64>>,
    r: Vec<f64>,
    phi: Vec<f64>,
    /// `brk[k]`: a cluster starts at point `k`.
    brk: Vec<bool>,
    /// `prefix[k]`: sums of points `0..k`, each relative to its cluster's first point.
    prefix: Vec<Moments>,
    /// First point of the cluster of each point.
    cluster_start: Vec<usize>,
}

impl Work {
    fn with_capacity(n: usize) -> Self {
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

    fn len(&self) -> usize {
        self.p.len()
    }

    fn rotate_left(&mut self, k: usize) {
        self.beam.rotate_left(k);
        self.p.rotate_left(k);
        self.b.rotate_left(k);
        self.r.rotate_left(k);
        self.phi.rotate_left(k);
        self.brk.rotate_left(k);
    }

    fn build_prefix(&mut self) {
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
    fn moments(&self, s: usize, e: usize) -> Moments {
        self.prefix[e].sub(&self.prefix[s])
    }

    /// The TLS fit of points `s..e` (one cluster), directed from the first to the last point.
    fn fit(&self, s: usize, e: usize) -> Option<LineFit> {
        if e < s + 2 {
            return None;
        }
        let m = self.prefix[e].sub(&self.prefix[s]);
        let origin = self.p[self.cluster_start[s]];
        LineFit::from_moments(&m, &origin).map(|f| f.oriented(&(self.p[e - 1] - self.p[s])))
    }
}

/// A piece with its fit and the fit's covariance at the centroid.
#[derive(Clone, Copy)]
struct Piece {
    s: usize,
    e: usize,
    fit: Option<(LineFit, Matrix2<f64>)>,
    /// Set for points left out on purpose: the reason they are not a segment.
    left_out: Option<PieceRejection>,
}

impl Piece {
    fn left_out(mut self, why: PieceRejection) -> Self {
        self.left_out = Some(why);
        self
    }
}

/// Segment extraction. Build it once per configuration with [`Extractor::new`]; it holds no
/// state between scans, so one extractor can serve many threads.
#[derive(Debug, Clone, PartialEq)]
pub struct Extractor {
    config: ExtractionConfig,
    noise: BeamNoise,
    merge_threshold_lines: f64,
    merge_threshold_point: f64,
    /// `χ²(k)` quantiles at `merge_confidence` for `k < MIN_LINE_POINTS`.
    merge_quantiles: [f64; MIN_LINE_POINTS],
    /// `χ²(1)` quantile at `line_confidence`: the end-point outlier test.
    outlier_threshold: f64,
    /// `√2 σ_φ / tan λ`: the bearing part of the breakpoint margin per metre of range.
    spacing_slide: f64,
    /// `χ²(k)` quantiles at `line_confidence` for `k = 0..=EXACT_QUANTILE_DOF`.
    line_quantiles: Vec<f64>,
    /// The standard normal quantile at `line_confidence`.
    line_z: f64,
}

impl Extractor {
    /// An extractor with a validated configuration.
    ///
    /// # Errors
    /// [`ExtractionError::Config`] naming the first bad parameter.
    pub fn new(config: ExtractionConfig) -> Result<Self, ExtractionError> {
        config.validate()?;
        let quantile_at = |dof: f64, confidence: f64, what: &'static str| {
            chi2_quantile(dof, confidence).map_err(|_| ExtractionError::Config {
                what,
                value: confidence,
                range: "(0, 1)",
            })
        };
        let quantile = |dof: f64| quantile_at(dof, config.merge_confidence, "merge_confidence");
        let mut line_quantiles = vec![0.0];
        for k in 1..=EXACT_QUANTILE_DOF {
            line_quantiles.push(quantile_at(k as f64, config.line_confidence, "line_confidence")?);
        }
        // P(Z < z) = c  ⇔  P(|Z| < z) = 2c − 1  ⇔  z² is the χ²(1) quantile at 2c − 1.
        let line_z = if config.line_confidence > 0.5 {
            quantile_at(1.0, 2.0 * config.line_confidence - 1.0, "line_confidence")?.sqrt()
        } else {
            -quantile_at(1.0, 1.0 - 2.0 * config.line_confidence, "line_confidence")?.sqrt()
        };
        Ok(Self {
            noise: BeamNoise {
                range_var: config.range_sigma * config.range_sigma,
                bearing_var: config.bearing_sigma * config.bearing_sigma,
            },
            merge_threshold_lines: quantile(2.0)?,
            merge_quantiles: [0.0, quantile(1.0)?, quantile(2.0)?],
            merge_threshold_point: quantile(1.0)?,
            outlier_threshold: line_quantiles[1],
            spacing_slide: std::f64::consts::SQRT_2 * config.bearing_sigma
                / config.breakpoint_lambda.tan(),
            line_quantiles,
            line_z,
            config,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ExtractionConfig {
        &self.config
    }

    /// Extracts the segments of one scan. Never fails: a malformed scan (angles and ranges of
    /// different lengths, a non-finite angle or sensor pose) gives no segments and says why in
    /// [`ScanDiagnostics::malformed`]; bad beams are labelled with their reason.
    #[must_use]
    pub fn extract(&self, scan: &LaserScan) -> Extraction {
        let n = scan.ranges.len();
        let mut diag = ScanDiagnostics::new(n);
        if let Err(e) = scan.validate() {
            diag.labels = vec![BeamLabel::Rejected(BeamRejection::Malformed); n];
            diag.rejected_beams.malformed = n;
            diag.malformed = Some(e);
            return Extraction { segments: Vec::new(), diagnostics: diag };
        }
        let mut work = self.prepare(scan, &mut diag);
        diag.num_points = work.len();
        let mut segments = Vec::new();
        if work.len() == 0 {
            return Extraction { segments, diagnostics: diag };
        }
        let mut clusters = clusters_of(&work.brk);
        diag.num_clusters = clusters.len();
        let mut pieces = self.split_and_merge(&work, &clusters, &mut diag);
        if diag.closed_contour
            && let Some(rotation) = self.seam_rotation(&work, &pieces)
        {
            // The seam cut a line in two: start the contour at a corner instead and redo.
            work.rotate_left(rotation);
            work.brk.fill(false);
            work.brk[0] = true;
            work.build_prefix();
            diag.num_splits = 0;
            diag.num_merges = 0;
            clusters = clusters_of(&work.brk);
            pieces = self.split_and_merge(&work, &clusters, &mut diag);
        }
        for cluster in &mut pieces {
            diag.num_reassigned += self.reassign(&work, cluster);
            diag.num_corner_points += self.detach_corner_points(&work, cluster);
            diag.num_trimmed += self.trim_ends(&work, cluster);
        }
        self.emit(scan, &work, &pieces, &mut segments, &mut diag);
        Extraction { segments, diagnostics: diag }
    }

    /// Classifies the beams, orders the valid points by angle, drops duplicates, finds the
    /// breakpoints and the 360° seam.
    fn prepare(&self, scan: &LaserScan, diag: &mut ScanDiagnostics) -> Work {
        let n = scan.ranges.len();
        let trusted = self.config.max_range.unwrap_or(f64::INFINITY);
        let mut status: Vec<Option<BeamRejection>> = scan
            .ranges
            .iter()
            .map(|&r| {
                if r.is_nan() {
                    Some(BeamRejection::NotANumber)
                } else if r == f64::INFINITY || r >= scan.range_max {
                    Some(BeamRejection::NoReturn)
                } else if r <= 0.0 || r < scan.range_min {
                    Some(BeamRejection::TooClose)
                } else if r > trusted {
                    Some(BeamRejection::BeyondTrustedRange)
                } else {
                    None
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        let sorted = scan.angles.windows(2).all(|w| w[0] <= w[1]);
        if !sorted {
            order.sort_by(|&a, &b| scan.angles[a].total_cmp(&scan.angles[b]));
        }
        let directions = beam_directions(&scan.angles, sorted);
        let mut work = Work::with_capacity(n);
        let mut no_return_since_last = false;
        let mut no_return_before_first = false;
        let mut gaps = Vec::with_capacity(n);
        for &i in &order {
            if let Some(reason) = status[i] {
                if reason == BeamRejection::NoReturn {
                    if work.p.is_empty() {
                        no_return_before_first = true;
                    }
                    no_return_since_last = true;
                }
                continue;
            }
            let (r, a) = (scan.ranges[i], scan.angles[i]);
            let b = directions[i];
            let p = b * r;
            if let Some(q) = work.p.last()
                && (p - q).norm() <= DUPLICATE_TOLERANCE * (1.0 + r)
            {
                status[i] = Some(BeamRejection::Duplicate);
                continue;
            }
            work.beam.push(i);
            work.p.push(p);
            work.b.push(b);
            work.r.push(r);
            work.phi.push(a);
            gaps.push(no_return_since_last);
            no_return_since_last = false;
        }
        // Valid beams get their piece's label in `emit`; every valid point is in one piece.
        diag.labels = status
            .iter()
            .map(|s| BeamLabel::Rejected(s.unwrap_or(BeamRejection::Malformed)))
            .collect();
        for reason in status.iter().flatten() {
            diag.rejected_beams.count(*reason);
        }
        let m = work.len();
        work.brk = vec![false; m];
        if m == 0 {
            return work;
        }
        let mut geometry = BreakpointGeometry::new(self.config.breakpoint_lambda);
        let breaks: Vec<bool> = (1..m)
            .map(|k| {
                let ratio = geometry.ratio(work.phi[k] - work.phi[k - 1]);
                self.is_breakpoint(&work, k - 1, k, ratio, gaps[k])
            })
            .collect();
        work.brk[1..].copy_from_slice(&breaks);
        // The seam of a full-circle scan: the last and first beams are neighbours.
        let (first, last) = (scan.angles[order[0]], scan.angles[order[n - 1]]);
        let span = last - first;
        let increment = if n > 1 { span / (n - 1) as f64 } else { 0.0 };
        diag.full_circle = n >= 3 && increment > 0.0 && TAU - span <= FULL_CIRCLE_GAPS * increment;
        work.brk[0] = true;
        if diag.full_circle && m >= 2 {
            let wrap_gap = (work.phi[0] + TAU - work.phi[m - 1]).abs();
            let no_return = no_return_since_last || no_return_before_first;
            let ratio = geometry.ratio(wrap_gap);
            let wrap_break = self.is_breakpoint(&work, m - 1, 0, ratio, no_return);
            if !wrap_break {
                match (1..m).find(|&k| work.brk[k]) {
                    Some(k) => {
                        // Start at a breakpoint, so that the cluster across the seam is whole.
                        work.brk[0] = false;
                        work.rotate_left(k);
                    }
                    None => diag.closed_contour = true,
                }
            }
        }
        work.build_prefix();
        work
    }

    /// Whether points `a` and `b` (consecutive) belong to different clusters: the adaptive
    /// breakpoint detector of Borges & Aldon (2004), `D_max = r_a sin Δφ / sin(λ − Δφ) + k σ`
    /// (`ratio` is `sin Δφ / sin(λ − Δφ)`, infinite for `Δφ ≥ λ`), plus the hard gap and
    /// no-return rules.
    fn is_breakpoint(&self, w: &Work, a: usize, b: usize, ratio: f64, no_return: bool) -> bool {
        let c = &self.config;
        if no_return && c.break_on_no_return {
            return true;
        }
        let d = (w.p[b] - w.p[a]).norm();
        if d > c.max_gap || !ratio.is_finite() {
            return true;
        }
        d > w.r[a] * ratio + c.breakpoint_sigmas * self.spacing_sigma(w.r[a])
    }

    /// The noise margin unit of the breakpoint detector at range `r`: `σ_r` (Borges & Aldon),
    /// plus the spread that bearing errors give the spacing of consecutive points on a wall
    /// at the detector's limit incidence `λ` (a point slides along its beam by `r δφ cot β`,
    /// and two points differ by `√2` of that).
    #[inline]
    fn spacing_sigma(&self, r: f64) -> f64 {
        if self.spacing_slide == 0.0 {
            return self.config.range_sigma;
        }
        let slide = r * self.spacing_slide;
        (self.config.range_sigma * self.config.range_sigma + slide * slide).sqrt()
    }

    fn piece(&self, w: &Work, s: usize, e: usize) -> Piece {
        let fit = w.fit(s, e).map(|f| {
            let stats = fit_statistics(&f, &w.p[s..e], &w.r[s..e], &w.b[s..e], &self.noise);
            (f, stats.cov_at_centroid)
        });
        Piece { s, e, fit, left_out: None }
    }

    /// Split every cluster recursively, then merge adjacent colinear pieces. One list of
    /// pieces per cluster.
    fn split_and_merge(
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
                let mut pieces: Vec<Piece> =
                    ranges.iter().map(|&(s, e)| self.piece(w, s, e)).collect();
                diag.num_merges += self.merge(w, &mut pieces);
                pieces
            })
            .collect()
    }

    /// Recursive split at the point farthest from the chord. Appends the pieces of `s..e` to
    /// `out` in order; every point goes to exactly one piece. Returns the number of splits.
    fn split(&self, w: &Work, s: usize, e: usize, out: &mut Vec<(usize, usize)>) -> usize {
        let mut splits = 0;
        let mut stack = vec![(s, e)];
        while let Some((s, e)) = stack.pop() {
            if e - s >= 3 {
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
            out.push((s, e));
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

    /// The `χ²(k)` quantile at the merge confidence, `k < MIN_LINE_POINTS`.
    fn merge_quantile(&self, k: usize) -> f64 {
        self.merge_quantiles[k.min(MIN_LINE_POINTS - 1)]
    }

    /// The `χ²(k)` quantile at the straightness confidence.
    fn line_quantile(&self, k: usize) -> f64 {
        if let Some(q) = self.line_quantiles.get(k) {
            return *q;
        }
        // Wilson–Hilferty: χ²(k) ≈ k (1 − 2/(9k) + z √(2/(9k)))³.
        let h = 2.0 / (9.0 * k as f64);
        k as f64 * (1.0 - h + self.line_z * h.sqrt()).powi(3)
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
        middle.e - middle.s < self.config.min_points
            && a.e - a.s >= MIN_LINE_POINTS
            && b.e - b.s >= MIN_LINE_POINTS
            && (middle.s..middle.e)
                .all(|k| fa.offset_of(&w.p[k]).abs() <= self.config.split_distance)
    }

    /// Greedy merge of adjacent pieces, the most compatible first. Also bridges a piece too
    /// small to be a segment when the lines on both sides of it pass the 2-dof test
    /// ([`Extractor::can_bridge`]): a wall is not broken by one bad reading. Returns the
    /// number of merges.
    fn merge(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
        let mut merges = 0;
        loop {
            // (first piece, pieces merged, normalised statistic)
            let mut best: Option<(usize, usize, f64)> = None;
            let mut consider = |i: usize, span: usize, stat: Option<f64>| {
                if let Some(s) = stat
                    && s < 1.0
                    && best.is_none_or(|b| s < b.2)
                {
                    best = Some((i, span, s));
                }
            };
            for i in 0..pieces.len().saturating_sub(1) {
                consider(i, 2, self.merge_statistic(w, &pieces[i], &pieces[i + 1]));
                if i + 2 < pieces.len()
                    && self.can_bridge(w, &pieces[i], &pieces[i + 1], &pieces[i + 2])
                {
                    consider(i, 3, self.merge_statistic(w, &pieces[i], &pieces[i + 2]));
                }
            }
            let Some((i, span, _)) = best else { break };
            pieces[i] = self.piece(w, pieces[i].s, pieces[i + span - 1].e);
            pieces.drain(i + 1..i + span);
            merges += 1;
        }
        merges
    }

    /// For a closed contour: if the first and last pieces continue each other across the
    /// seam, the rotation that starts the contour at the first piece's end (a corner).
    fn seam_rotation(&self, w: &Work, pieces: &[Vec<Piece>]) -> Option<usize> {
        let cluster = pieces.first()?;
        if cluster.len() < 2 {
            return None;
        }
        let (first, last) = (cluster[0], cluster[cluster.len() - 1]);
        let s = self.merge_statistic(w, &last, &first)?;
        (s < 1.0).then_some(first.e)
    }

    /// Moves points across the boundaries between adjacent pieces of one cluster to the line
    /// they are closer to (a split point is a corner that fits both; a noisy corner leaves
    /// points of one wall at the end of the other's piece). A point is compared with its own
    /// line fitted without it (leave one out), so that it does not pull its line towards
    /// itself. Returns the number of points moved.
    fn reassign(&self, w: &Work, pieces: &mut [Piece]) -> usize {
        let mut moved = 0;
        for i in 0..pieces.len().saturating_sub(1) {
            let (mut a, mut b) = (pieces[i], pieces[i + 1]);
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

    /// Whether a point at squared normalised distance `z` (1 dof) from a line is an outlier
    /// of it, at the straightness confidence.
    #[inline]
    fn is_outlier(&self, z: f64) -> bool {
        z.is_finite() && z > self.outlier_threshold
    }

    /// The squared normalised distance of point `k` from the line of `piece` (which does not
    /// contain it): `e² / (v + σ²_line(t))`, 1 dof.
    fn point_to_line(&self, w: &Work, piece: &Piece, k: usize) -> f64 {
        match piece.fit {
            Some((fit, cov)) => self.point_to(w, &fit, &cov, k),
            None => f64::INFINITY,
        }
    }

    /// `e² / (v + σ²_line(t))` of point `k` against the line `fit` with centroid covariance
    /// `cov`.
    #[inline]
    fn point_to(&self, w: &Work, fit: &LineFit, cov: &Matrix2<f64>, k: usize) -> f64 {
        let q = w.p[k];
        let e = fit.offset_of(&q);
        let var = self.noise.across_variance(&w.b[k], w.r[k], &fit.normal)
            + slide(cov, fit.coordinate_of(&q))[(0, 0)];
        if var > 0.0 { e * e / var } else { f64::INFINITY }
    }

    /// The same against the line of `piece` without point `k` (one of its ends): the fit
    /// without it is O(1) from the running sums; the line covariance is the piece's own (one
    /// point more changes it by a factor near `n / (n − 1)`).
    fn point_to_rest(&self, w: &Work, piece: &Piece, k: usize) -> f64 {
        let (s, e) = if k == piece.s { (piece.s + 1, piece.e) } else { (piece.s, piece.e - 1) };
        match (w.fit(s, e), piece.fit) {
            (Some(fit), Some((_, cov))) => self.point_to(w, &fit, &cov, k),
            _ => f64::INFINITY,
        }
    }

    /// Leaves out of both pieces a boundary point that fits both lines (within the 1-dof
    /// merge gate of each, its own line fitted without it): a point at a corner. Which piece
    /// such a point joins depends on its noise, and under range noise at a slant that noise
    /// also moves it across the line, so keeping it would bias the fit that gets it. Each
    /// point left out becomes a one-point piece. Returns the number of points left out.
    fn detach_corner_points(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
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
    fn trim_ends(&self, w: &Work, pieces: &mut Vec<Piece>) -> usize {
        let mut trimmed = 0;
        let mut out = Vec::with_capacity(pieces.len());
        for piece in pieces.iter() {
            let mut cur = *piece;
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

    /// Turns the final pieces into segments (or rejected pieces) and labels their beams.
    fn emit(
        &self,
        scan: &LaserScan,
        w: &Work,
        pieces: &[Vec<Piece>],
        segments: &mut Vec<ExtractedSegment>,
        diag: &mut ScanDiagnostics,
    ) {
        for piece in pieces.iter().flatten() {
            let (s, e) = (piece.s, piece.e);
            let result = match piece.left_out {
                Some(why) => Err(why),
                None => self.segment_of(scan, w, s, e),
            };
            let label = match result {
                Ok(seg) => {
                    segments.push(seg);
                    BeamLabel::Segment(segments.len() - 1)
                }
                Err(reason) => {
                    diag.rejected_pieces.push(RejectedPiece {
                        first_beam: w.beam[s],
                        last_beam: w.beam[e - 1],
                        num_points: e - s,
                        reason,
                    });
                    BeamLabel::RejectedPiece(diag.rejected_pieces.len() - 1)
                }
            };
            for &beam in &w.beam[s..e] {
                diag.labels[beam] = label;
            }
        }
    }

    fn segment_of(
        &self,
        scan: &LaserScan,
        w: &Work,
        s: usize,
        e: usize,
    ) -> Result<ExtractedSegment, PieceRejection> {
        let n = e - s;
        if n < self.config.min_points {
            return Err(PieceRejection::TooFewPoints);
        }
        let fit = w.fit(s, e).ok_or(PieceRejection::Degenerate)?;
        let stats = fit_statistics(&fit, &w.p[s..e], &w.r[s..e], &w.b[s..e], &self.noise);
        // Remove the second-order angle bias of TLS under range noise (see `fit`); the
        // covariance moves by O(bias), far below its own precision. The endpoints are the
        // projections of the extreme points on the final line.
        let fit = fit.rotated(-stats.angle_bias);
        let (t_min, t_max) = w.p[s..e]
            .iter()
            .map(|q| fit.coordinate_of(q))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| (a.min(t), b.max(t)));
        let length = t_max - t_min;
        if !length.is_finite() {
            return Err(PieceRejection::Degenerate);
        }
        if length < self.config.min_length {
            return Err(PieceRejection::TooShort);
        }
        let t_mid = 0.5 * (t_min + t_max);
        let j = FeatureKind::Segment
            .self_binding(&Pose2::new(t_mid, 0.0, 0.0))
            .map_err(|_| PieceRejection::Degenerate)?;
        let j = j.fixed_view::<2, 2>(0, 0).into_owned();
        let cov = j * stats.cov_at_centroid * j.transpose();
        let cov = 0.5 * (cov + cov.transpose());
        let origin = fit.centroid + fit.direction * t_mid;
        let sensor_from_segment = Pose2::new(origin.x, origin.y, fit.angle());
        let robot_from_segment = scan.robot_from_sensor.compose(&sensor_from_segment);
        let segment = Segment::new(robot_from_segment, t_min - t_mid, t_max - t_mid)
            .map_err(|_| PieceRejection::Degenerate)?;
        // The covariance is symmetric by construction; check it is positive definite here (a
        // 2x2 test) rather than with `Observation::segment`'s general eigen-decomposition.
        let det = cov[(0, 0)] * cov[(1, 1)] - cov[(0, 1)] * cov[(1, 0)];
        if !(cov.iter().all(|v| v.is_finite()) && cov[(0, 0)] > 0.0 && det > 0.0) {
            return Err(PieceRejection::Degenerate);
        }
        let mut padded = Matrix3::zeros();
        padded.fixed_view_mut::<2, 2>(0, 0).copy_from(&cov);
        let observation = Observation {
            kind: FeatureKind::Segment,
            robot_from_feature: segment.frame(),
            cov: padded,
            extent: Some((segment.start(), segment.end())),
            id: None,
        };
        Ok(ExtractedSegment {
            segment,
            cov,
            observation,
            num_points: n,
            first_beam: w.beam[s],
            last_beam: w.beam[e - 1],
            rms_residual: stats.rms,
        })
    }
}

/// Unit direction of every beam. For uniformly spaced sorted angles (every driver's scans)
/// the directions are rotated one increment at a time, re-seeded with an exact `sin_cos`
/// every 32 beams (error below 1e-14), instead of one `sin_cos` per beam.
fn beam_directions(angles: &[f64], sorted: bool) -> Vec<Vector2<f64>> {
    const RESEED: usize = 32;
    let n = angles.len();
    let exact = |a: f64| {
        let (s, c) = a.sin_cos();
        Vector2::new(c, s)
    };
    let uniform = sorted && n >= 3 && {
        let inc = (angles[n - 1] - angles[0]) / (n - 1) as f64;
        let tol = 1e-12 * (1.0 + angles[0].abs().max(angles[n - 1].abs()));
        angles.iter().enumerate().all(|(i, a)| (a - (angles[0] + i as f64 * inc)).abs() <= tol)
    };
    if !uniform {
        return angles.iter().map(|a| exact(*a)).collect();
    }
    let inc = (angles[n - 1] - angles[0]) / (n - 1) as f64;
    let (si, ci) = inc.sin_cos();
    let mut out = Vec::with_capacity(n);
    let mut d = exact(angles[0]);
    for (i, a) in angles.iter().enumerate() {
        if i % RESEED == 0 {
            d = exact(*a);
        }
        out.push(d);
        d = Vector2::new(ci * d.x - si * d.y, si * d.x + ci * d.y);
    }
    out
}

/// `sin Δφ / sin(λ − Δφ)` of the breakpoint detector, cached for the last `Δφ` (uniform
/// scans have one, up to rounding).
struct BreakpointGeometry {
    lambda: f64,
    last: f64,
    ratio: f64,
}

impl BreakpointGeometry {
    fn new(lambda: f64) -> Self {
        Self { lambda, last: f64::NAN, ratio: f64::NAN }
    }

    #[inline]
    fn ratio(&mut self, dphi: f64) -> f64 {
        let dphi = dphi.abs();
        // Increments of a uniform scan differ in their last bits only.
        let hit = (dphi - self.last).abs() <= 1e-12; // false while `last` is NaN
        if !hit {
            self.last = dphi;
            self.ratio = if dphi >= self.lambda {
                f64::INFINITY
            } else {
                dphi.sin() / (self.lambda - dphi).sin()
            };
        }
        self.ratio
    }
}

/// `dᵀ S⁻¹ d` for a 2x2 symmetric positive definite `S`, or `None` if it is not.
fn mahalanobis2(d: &Vector2<f64>, s: &Matrix2<f64>) -> Option<f64> {
    let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
    if !(det > 0.0 && s[(0, 0)] > 0.0) {
        return None;
    }
    let q = (s[(1, 1)] * d.x * d.x - 2.0 * s[(0, 1)] * d.x * d.y + s[(0, 0)] * d.y * d.y) / det;
    q.is_finite().then_some(q)
}

/// The clusters `(start, end)` of a processing order whose breakpoints are `brk`.
fn clusters_of(brk: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (k, _) in brk.iter().enumerate().skip(1).filter(|(_, b)| **b) {
        out.push((start, k));
        start = k;
    }
    if !brk.is_empty() {
        out.push((start, brk.len()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slide_is_the_segment_self_binding() {
        let p = Matrix2::new(2e-4, 3e-5, 3e-5, 1e-5);
        for t in [-2.0, 0.0, 0.7, 5.0] {
            let j = FeatureKind::Segment.self_binding(&Pose2::new(t, 0.0, 0.0)).expect("slide");
            let j = j.fixed_view::<2, 2>(0, 0).into_owned();
            assert!((slide(&p, t) - j * p * j.transpose()).norm() < 1e-18);
        }
    }

    #[test]
    fn clusters_cover_the_order() {
        assert_eq!(clusters_of(&[true, false, false, true, false]), vec![(0, 3), (3, 5)]);
        assert_eq!(clusters_of(&[true]), vec![(0, 1)]);
        assert!(clusters_of(&[]).is_empty());
    }

    #[test]
    fn mahalanobis_of_a_singular_matrix_is_none() {
        let d = Vector2::new(1.0, 1.0);
        assert!(mahalanobis2(&d, &Matrix2::zeros()).is_none());
        let q = mahalanobis2(&d, &Matrix2::new(2.0, 0.0, 0.0, 0.5)).expect("spd");
        assert!((q - 2.5).abs() < 1e-12);
    }
}
