//! # segslam-extraction
//!
//! Turns a [`LaserScan`](segslam_geometry::LaserScan) into SPMap segment observations in the
//! robot frame, each with the 2x2 covariance of its perturbation `(dy, dθ)` (perpendicular
//! offset and angle), its endpoints, its number of points, and per-scan diagnostics that say
//! what became of every beam.
//!
//! ```
//! use segslam_extraction::{BeamLabel, ExtractionConfig, Extractor};
//! use segslam_geometry::{LaserScan, Pose2};
//!
//! // A 361-beam scan of the wall y = 2 m, the laser 0.2 m ahead of the robot's centre.
//! let inc = 0.5f64.to_radians();
//! let ranges = (0..361)
//!     .map(|i| {
//!         let a = -std::f64::consts::FRAC_PI_2 + i as f64 * inc;
//!         if a.sin() > 0.3 { 2.0 / a.sin() } else { 30.0 } // 30 m: no return
//!     })
//!     .collect();
//! let robot_from_sensor = Pose2::new(0.2, 0.0, 0.0);
//! let scan = LaserScan::uniform(0.0, -std::f64::consts::FRAC_PI_2, inc, ranges, 0.05, 30.0, robot_from_sensor)?;
//!
//! let extractor = Extractor::new(ExtractionConfig::for_360_beams())?;
//! let extraction = extractor.extract(&scan);
//! assert_eq!(extraction.segments.len(), 1);
//! let wall = &extraction.segments[0];
//! // In the robot frame: the line y = 2, its frame at the middle of the extent (to well
//! // within the noise the configuration assumes, 1 cm).
//! assert!((wall.segment.frame().y - 2.0).abs() < 1e-3);
//! // Its x axis is directed with the sensor on its left (here towards −x): its y axis faces
//! // the sensor, whatever way the laser sweeps.
//! let theta = wall.segment.frame().theta;
//! assert!(segslam_geometry::angle_diff(theta, std::f64::consts::PI).abs() < 1e-3);
//! assert!(wall.segment.offset_of(&robot_from_sensor.translation()) > 0.0);
//! assert!(wall.cov[(0, 0)].sqrt() < 0.002 && wall.cov[(1, 1)].sqrt() < 0.002);
//! // Every beam is accounted for: in the segment, or rejected with a reason.
//! let d = &extraction.diagnostics;
//! assert_eq!(wall.num_points + d.rejected_beams.no_return, 361);
//! assert!(matches!(d.labels[360], BeamLabel::Segment(0)));
//! // What an estimator takes.
//! let observations = extraction.observations();
//! assert_eq!(observations[0].robot_from_feature, wall.segment.frame());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## The pipeline
//!
//! 1. **Range validity** (REP 117 conventions): NaN is an erroneous reading, `+∞` or a
//!    reading at `range_max` is *no return*, `−∞`, zero, negative or below `range_min` is
//!    *too close*; beyond [`ExtractionConfig::max_range`] is untrusted; a point equal to the
//!    previous one is a duplicate. Each rejected beam is labelled with its reason.
//! 2. **Order and seam**: beams are taken by angle (a clockwise or shuffled scan gives the
//!    same result). A scan covering the full circle is treated as circular: the processing
//!    starts at a breakpoint, so a wall across the seam is one cluster; a closed contour (no
//!    breakpoint at all) is restarted at a corner if its first and last pieces continue each
//!    other.
//! 3. **Adaptive breakpoints** (Borges & Aldon 2004): consecutive points are split when
//!    farther apart than `r sin Δφ / sin(λ − Δφ) + k σ`, than
//!    [`max_gap`](ExtractionConfig::max_gap), or when a no-return beam lies between them (it
//!    passed where a wall joining them would be).
//! 4. **Recursive split** at the point farthest from the chord when it is off by more than
//!    [`split_distance`](ExtractionConfig::split_distance) and `5σ` of that distance; the cut
//!    is placed where two TLS lines fit best near it (the farthest point alone misplaces a
//!    corner that is a point or two from the piece's end). A piece whose residuals fail a
//!    χ² test of straightness (`Σ e²/v` against `χ²(n − 2)` at 99.9 %) has its worst point
//!    cut out (an outlier; a pillar's arc is split down to nothing). The split of a cluster
//!    of `n` points may visit at most `16 n (log2 n + 1)` points (no real scan comes near);
//!    what a scan built to make it quadratic leaves unsplit is left out as
//!    [`PieceRejection::SplitBudget`], never reported as lines.
//! 5. **Merge**: adjacent pieces whose lines agree (χ² test, 2 dof, on offset and wrapped angle
//!    where they meet, at 99.9 %) are merged, the most compatible first (candidates in a
//!    heap: O(n log n)); pieces of one or two
//!    points are tested point by point; an outlier piece between two compatible lines is
//!    bridged, so one bad reading does not break a wall.
//! 6. **Boundaries**: points move across a boundary to the line they are closer to (compared
//!    with their own line fitted without them); a boundary point that fits both lines (a
//!    corner) is left out of both, since its assignment would depend on its noise; an end point
//!    that is an outlier of its line is cut off.
//! 7. **Fit**: total least squares; the covariance is propagated to first order from the
//!    per-beam range and bearing noise (below); endpoints are the projections of the extreme
//!    points on the line; pieces with fewer than
//!    [`min_points`](ExtractionConfig::min_points) points or shorter than
//!    [`min_length`](ExtractionConfig::min_length) are rejected (and said so).
//!
//! No point is lost or counted twice: every beam gets exactly one [`BeamLabel`] (a segment, a
//! rejected piece, or a rejection reason), which a property test checks on random and
//! simulated scans.
//!
//! ## The covariance
//!
//! For points `q_i` with range and bearing noise, the TLS line through the centroid `c` with
//! direction `u` and normal `n` is perturbed, to first order, only by the errors across it,
//! `e_i = n·δq_i`, of variance `v_i = σ_r² (n·b_i)² + r_i² σ_φ² (n·b⊥_i)²` (`b_i` the beam
//! direction). In the frame C at the centroid (x along `u`), with `t_i = (q_i − c)·u`:
//!
//! ```text
//! P_C = [[ Σ v_i / n²,             Σ t_i v_i / (n Σ t_i²) ],
//!        [ Σ t_i v_i / (n Σ t_i²),  Σ t_i² v_i / (Σ t_i²)²  ]]
//! ```
//!
//! The reported frame E is C slid to the middle of the extent, `t_m`, so its covariance is
//! `J P_C Jᵀ` with `J = FeatureKind::Segment.self_binding((t_m, 0, 0)) = [[1, t_m], [0, 1]]`:
//! the offset variance is that at E's origin, not at the centroid. Two second-order
//! corrections matter for calibration: range noise moves a point along its beam, so its errors
//! along and across the line are correlated and bias the TLS angle by
//! `(1 − 1/n) Σ uᵀC_i n / Σ t_i²`, which is subtracted; and the measured `Σ t̂²` exceeds the
//! true one by `(1 − 1/n) Σ uᵀ C_i u`, which is removed. `fit` checks `P_C` against finite
//! differences of the whole fit and the bias correction by Monte Carlo.
//!
//! ## Output conventions
//!
//! [`ExtractedSegment::segment`] is in the **robot** frame (`robot_from_sensor` applied); its
//! frame's origin is the middle of the extent and its x axis runs from the first beam's point
//! towards the last's (counter-clockwise scan order), so its y axis points to the sensor's
//! side. [`ExtractedSegment::cov`] is the covariance of `(dy, dθ)` of that frame, and
//! [`ExtractedSegment::observation`] the same as a `segslam_geometry::Observation` (kind
//! `Segment`). Segments are in scan order; across a 360° seam `first_beam > last_beam`.
//!
//! ## Calibration (measured)
//!
//! `cargo test -p segslam-extraction --test simulated -- --nocapture` runs the extraction on
//! 500 noisy scans of each of the five built-in worlds of `segslam-sim` (180, 361 and 720
//! beams, 1 cm range noise). Over **11 246** segments observing a known wall, the mean NEES of
//! `(dy, dθ)` against the true wall is **2.021**, inside the two-sided 95 % chi-square bounds
//! [1.963, 2.037] for 2 dof (offset part 1.009, angle part 1.015, bounds [0.974, 1.026]).
//! Over ten other seeds it ranged from 1.992 to 2.021. With 0.1° bearing noise as well (loop
//! world, 1 878 observations) it is 2.062, bounds [1.911, 2.091]. The crate's `README.md`
//! has the full table and the benchmark results.
//!
//! Known limits: walls seen at an incidence below the breakpoint detector's `λ` (10°) are
//! not extracted (their points cannot be told from separate returns); with bearing noise,
//! walls seen far away at a slant come out with NEES about 10 % high; the noise model in the
//! configuration must match the sensor's.
//!
//! **Architecture invariant:** extraction never fails on a malformed scan: it returns
//! segments and diagnostics. Only a bad [`ExtractionConfig`] is an error.

mod config;
mod error;
mod extract;
mod fit;

pub use config::ExtractionConfig;
pub use error::ExtractionError;
pub use extract::{
    BeamCounts, BeamLabel, BeamRejection, ExtractedSegment, Extraction, Extractor, PieceRejection,
    RejectedPiece, ScanDiagnostics,
};
