//! A snapshot of a segment map in neutral geometry types ([`MapSnapshot`]), exported as JSON
//! (read back exactly) and drawn as SVG.
//!
//! Each map segment is a [`Segment`] in the world frame (its own frame S on the supporting
//! line, x along it, extent `[start, end]`) with the 2×2 covariance of its SPMap
//! perturbation `p = (dy, dθ)` of S. A point at coordinate `t` along the segment then moves
//! across the line by `dy + t·dθ`, with variance `σ²(t) = P₀₀ + 2t·P₀₁ + t²·P₁₁`: the
//! uncertainty band drawn around each segment (`± k·σ(t)`) is the envelope of that lateral
//! standard deviation. Motion along the line is a symmetry of the feature and has no
//! variance; the extent is geometric information outside the filter.
//!
//! The JSON document (`"format": "segslam-map"`, `"version": 1`) holds, per segment, its `id`,
//! `frame` (`x`, `y`, `theta`), `extent` (`[start, end]`, m), the derived `endpoints`
//! (`[[x, y], [x, y]]`), `length`, `covariance` (`[[P₀₀, P₀₁], [P₁₀, P₁₁]]` in m², m·rad,
//! rad²) and `lateral_std` at the two endpoints (m). Reading uses `frame`, `extent` and
//! `covariance`; the derived fields are for other tools.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix2, Vector2};
use segslam_geometry::{Pose2, Segment};
use serde::{Deserialize, Serialize};

use crate::IoError;

/// One segment of a map with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapSegment {
    /// The feature's identifier (stable across snapshots of one run).
    pub id: u64,
    /// The segment in the world frame.
    pub segment: Segment,
    /// Covariance of the perturbation `(dy, dθ)` of the segment's frame (m², m·rad, rad²).
    pub covariance: Matrix2<f64>,
}

impl MapSegment {
    /// A map segment; the covariance must be finite, symmetric and positive semi-definite.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] naming what is wrong with the covariance.
    pub fn new(id: u64, segment: Segment, covariance: Matrix2<f64>) -> Result<Self, IoError> {
        let s = Self { id, segment, covariance };
        s.validate()?;
        Ok(s)
    }

    /// Checks the covariance (finite, symmetric, positive semi-definite).
    ///
    /// # Errors
    /// As [`MapSegment::new`].
    pub fn validate(&self) -> Result<(), IoError> {
        let p = &self.covariance;
        let bad =
            |why: String| IoError::Unwritable { what: format!("map segment {}", self.id), why };
        if p.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!("covariance is not finite: {:?}", p.as_slice())));
        }
        let scale = p.amax().max(f64::MIN_POSITIVE);
        if (p[(0, 1)] - p[(1, 0)]).abs() > 1e-9 * scale {
            return Err(bad(format!("covariance is not symmetric: {:?}", p.as_slice())));
        }
        let det = p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)];
        if p[(0, 0)] < -1e-12 * scale || p[(1, 1)] < -1e-12 * scale || det < -1e-12 * scale * scale
        {
            return Err(bad(format!(
                "covariance is not positive semi-definite: {:?}",
                p.as_slice()
            )));
        }
        Ok(())
    }

    /// Lateral standard deviation (m) at coordinate `t` along the segment's frame.
    #[must_use]
    pub fn lateral_std(&self, t: f64) -> f64 {
        let p = &self.covariance;
        (p[(0, 0)] + 2.0 * t * 0.5 * (p[(0, 1)] + p[(1, 0)]) + t * t * p[(1, 1)]).max(0.0).sqrt()
    }

    /// The polygon of the `± k·σ(t)` band around the segment (world frame), `samples ≥ 2`
    /// points along each side.
    #[must_use]
    pub fn band_polygon(&self, k: f64, samples: usize) -> Vec<Vector2<f64>> {
        let n = samples.max(2);
        let (a, b) = (self.segment.start(), self.segment.end());
        let frame = self.segment.frame();
        let at = |i: usize| a + (b - a) * i as f64 / (n - 1) as f64;
        let mut poly = Vec::with_capacity(2 * n);
        for i in 0..n {
            let t = at(i);
            poly.push(frame.transform_point(&Vector2::new(t, k * self.lateral_std(t))));
        }
        for i in (0..n).rev() {
            let t = at(i);
            poly.push(frame.transform_point(&Vector2::new(t, -k * self.lateral_std(t))));
        }
        poly
    }
}

/// A map at one instant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapSnapshot {
    /// Time of the snapshot (s).
    pub timestamp: f64,
    /// The segments.
    pub segments: Vec<MapSegment>,
}

#[derive(Serialize, Deserialize)]
struct FramePose {
    x: f64,
    y: f64,
    theta: f64,
}

#[derive(Serialize, Deserialize)]
struct SegmentDoc {
    id: u64,
    frame: FramePose,
    extent: [f64; 2],
    #[serde(default, skip_deserializing)]
    endpoints: [[f64; 2]; 2],
    #[serde(default, skip_deserializing)]
    length: f64,
    covariance: [[f64; 2]; 2],
    #[serde(default, skip_deserializing)]
    lateral_std: [f64; 2],
}

#[derive(Serialize, Deserialize)]
struct MapDoc {
    format: String,
    version: u32,
    timestamp: f64,
    covariance_of: String,
    segments: Vec<SegmentDoc>,
}

const FORMAT: &str = "segslam-map";
const COVARIANCE_OF: &str = "perturbation (dy, dtheta) of the segment frame (m^2, m rad, rad^2)";

impl MapSnapshot {
    /// Checks every segment's covariance.
    ///
    /// # Errors
    /// As [`MapSegment::validate`].
    pub fn validate(&self) -> Result<(), IoError> {
        self.segments.iter().try_for_each(MapSegment::validate)
    }

    /// The JSON document (see the module docs).
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for an invalid covariance or a non-finite timestamp.
    pub fn to_json(&self) -> Result<String, IoError> {
        self.validate()?;
        if !self.timestamp.is_finite() {
            return Err(IoError::Unwritable {
                what: "map snapshot".into(),
                why: format!("timestamp {} is not finite", self.timestamp),
            });
        }
        let doc = MapDoc {
            format: FORMAT.into(),
            version: 1,
            timestamp: self.timestamp,
            covariance_of: COVARIANCE_OF.into(),
            segments: self
                .segments
                .iter()
                .map(|s| {
                    let f = s.segment.frame();
                    let [a, b] = s.segment.endpoints();
                    let p = &s.covariance;
                    SegmentDoc {
                        id: s.id,
                        frame: FramePose { x: f.x, y: f.y, theta: f.theta },
                        extent: [s.segment.start(), s.segment.end()],
                        endpoints: [[a.x, a.y], [b.x, b.y]],
                        length: s.segment.length(),
                        covariance: [[p[(0, 0)], p[(0, 1)]], [p[(1, 0)], p[(1, 1)]]],
                        lateral_std: [
                            s.lateral_std(s.segment.start()),
                            s.lateral_std(s.segment.end()),
                        ],
                    }
                })
                .collect(),
        };
        serde_json::to_string_pretty(&doc)
            .map_err(|e| IoError::Unwritable { what: "map JSON".into(), why: e.to_string() })
    }

    /// Parses a JSON document written by [`MapSnapshot::to_json`]; `label` names it in
    /// errors.
    ///
    /// # Errors
    /// [`IoError::Json`] for bad JSON, [`IoError::NoData`] for another format,
    /// [`IoError::Invalid`] (naming `label`) for an invalid segment or covariance.
    pub fn from_json(text: &str, label: &Path) -> Result<Self, IoError> {
        let doc: MapDoc = serde_json::from_str(text)
            .map_err(|source| IoError::Json { file: label.to_path_buf(), source })?;
        if doc.format != FORMAT || doc.version != 1 {
            return Err(IoError::NoData {
                file: label.to_path_buf(),
                what: format!(
                    "not a segslam map (format {:?} version {}, expected {FORMAT:?} version 1)",
                    doc.format, doc.version
                ),
            });
        }
        let segments = doc
            .segments
            .into_iter()
            .map(|s| {
                let frame = Pose2::new(s.frame.x, s.frame.y, s.frame.theta);
                let invalid = |why: String| IoError::Invalid {
                    file: label.to_path_buf(),
                    what: format!("map segment {}", s.id),
                    why,
                };
                let segment = Segment::new(frame, s.extent[0], s.extent[1])
                    .map_err(|e| invalid(e.to_string()))?;
                let c = s.covariance;
                let covariance = Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
                MapSegment::new(s.id, segment, covariance).map_err(|e| match e {
                    IoError::Unwritable { why, .. } => invalid(why),
                    other => other,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { timestamp: doc.timestamp, segments })
    }

    /// Writes the JSON document to `path`.
    ///
    /// # Errors
    /// As [`MapSnapshot::to_json`]; [`IoError::File`] if writing fails.
    pub fn write_json(&self, path: impl AsRef<Path>) -> Result<(), IoError> {
        let path = path.as_ref();
        let text = self.to_json()?;
        crate::files::write_all(path, text + "\n")
    }

    /// Reads a JSON document from `path`.
    ///
    /// # Errors
    /// As [`MapSnapshot::from_json`]; [`IoError::File`] if reading fails.
    pub fn read_json(path: impl AsRef<Path>) -> Result<Self, IoError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| IoError::File {
            file: path.to_path_buf(),
            action: "read",
            source,
        })?;
        Self::from_json(&text, path)
    }
}

/// How [`MapSvg`] draws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvgStyle {
    /// Scale (pixels per metre).
    pub pixels_per_meter: f64,
    /// Margin around the drawing (m).
    pub margin: f64,
    /// Half-width of the uncertainty bands in standard deviations (0: no bands).
    pub band_sigma: f64,
    /// Segment stroke width (pixels).
    pub stroke_width: f64,
    /// Write each segment's id next to its midpoint.
    pub labels: bool,
}

impl Default for SvgStyle {
    /// 20 px/m, 1 m margin, 2σ bands, 2 px strokes, no labels.
    fn default() -> Self {
        Self {
            pixels_per_meter: 20.0,
            margin: 1.0,
            band_sigma: 2.0,
            stroke_width: 2.0,
            labels: false,
        }
    }
}

/// An SVG drawing of a map, with optional trajectories (hand-written SVG, no dependencies).
///
/// ```
/// use segslam_geometry::{Pose2, Segment};
/// use segslam_io::map::{MapSegment, MapSnapshot, MapSvg, SvgStyle};
/// let seg = Segment::new(Pose2::new(0.0, 1.0, 0.0), -2.0, 2.0)?;
/// let map = MapSnapshot {
///     timestamp: 0.0,
///     segments: vec![MapSegment::new(7, seg, nalgebra::Matrix2::new(1e-4, 0.0, 0.0, 1e-5))?],
/// };
/// let poses = [Pose2::IDENTITY, Pose2::new(1.0, 0.0, 0.0)];
/// let svg = MapSvg::new(&map, SvgStyle::default()).trajectory("estimate", "#d62728", &poses).render();
/// assert!(svg.starts_with("<svg") && svg.contains("<polyline"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct MapSvg<'a> {
    map: &'a MapSnapshot,
    style: SvgStyle,
    trajectories: Vec<(String, String, &'a [Pose2])>,
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

impl<'a> MapSvg<'a> {
    /// A drawing of `map`.
    #[must_use]
    pub fn new(map: &'a MapSnapshot, style: SvgStyle) -> Self {
        Self { map, style, trajectories: Vec::new() }
    }

    /// Adds a trajectory drawn as a polyline in `color` (any SVG colour).
    #[must_use]
    pub fn trajectory(mut self, label: &str, color: &str, poses: &'a [Pose2]) -> Self {
        self.trajectories.push((label.to_string(), color.to_string(), poses));
        self
    }

    /// The SVG document. Non-finite points are left out.
    #[must_use]
    pub fn render(&self) -> String {
        let k = self.style.band_sigma.max(0.0);
        let bands: Vec<Vec<Vector2<f64>>> = if k > 0.0 {
            self.map.segments.iter().map(|s| s.band_polygon(k, 12)).collect()
        } else {
            Vec::new()
        };
        let finite = |p: &Vector2<f64>| p.x.is_finite() && p.y.is_finite();
        let mut pts: Vec<Vector2<f64>> = Vec::new();
        for s in &self.map.segments {
            pts.extend(s.segment.endpoints());
        }
        pts.extend(bands.iter().flatten().copied());
        for (_, _, poses) in &self.trajectories {
            pts.extend(poses.iter().map(Pose2::translation));
        }
        pts.retain(finite);
        let (mut lo, mut hi) = (Vector2::new(0.0, 0.0), Vector2::new(1.0, 1.0));
        if let Some(first) = pts.first() {
            lo = *first;
            hi = *first;
            for p in &pts {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
        }
        let m = self.style.margin.max(0.0);
        let s = if self.style.pixels_per_meter > 0.0 { self.style.pixels_per_meter } else { 20.0 };
        let (w, h) = ((hi.x - lo.x + 2.0 * m) * s, (hi.y - lo.y + 2.0 * m) * s);
        let px = |p: &Vector2<f64>| ((p.x - lo.x + m) * s, (hi.y - p.y + m) * s);
        let mut out = String::new();
        let _ = writeln!(
            out,
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.1}\" height=\"{h:.1}\" \
             viewBox=\"0 0 {w:.1} {h:.1}\">"
        );
        let _ = writeln!(
            out,
            "<!-- segslam map at t = {} s: {} segments; bands ±{k}σ of the lateral deviation; \
             scale {s} px/m -->",
            self.map.timestamp,
            self.map.segments.len()
        );
        let _ = writeln!(out, "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>");
        let _ =
            writeln!(out, "<g id=\"bands\" fill=\"#1f77b4\" fill-opacity=\"0.2\" stroke=\"none\">");
        for poly in &bands {
            if !poly.iter().all(finite) {
                continue;
            }
            let points: Vec<String> =
                poly.iter().map(&px).map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
            let _ = writeln!(out, "<polygon points=\"{}\"/>", points.join(" "));
        }
        let _ = writeln!(out, "</g>");
        let _ = writeln!(
            out,
            "<g id=\"segments\" stroke=\"black\" stroke-width=\"{}\" stroke-linecap=\"round\">",
            self.style.stroke_width
        );
        for seg in &self.map.segments {
            let [a, b] = seg.segment.endpoints();
            if !(finite(&a) && finite(&b)) {
                continue;
            }
            let ((x1, y1), (x2, y2)) = (px(&a), px(&b));
            let _ = writeln!(
                out,
                "<line x1=\"{x1:.2}\" y1=\"{y1:.2}\" x2=\"{x2:.2}\" y2=\"{y2:.2}\"><title>segment {}</title></line>",
                seg.id
            );
        }
        let _ = writeln!(out, "</g>");
        if self.style.labels {
            let _ = writeln!(out, "<g id=\"labels\" font-family=\"sans-serif\" font-size=\"10\">");
            for seg in &self.map.segments {
                let mid = seg.segment.midpoint();
                if finite(&mid) {
                    let (x, y) = px(&mid);
                    let _ = writeln!(out, "<text x=\"{x:.2}\" y=\"{y:.2}\">{}</text>", seg.id);
                }
            }
            let _ = writeln!(out, "</g>");
        }
        for (label, color, poses) in &self.trajectories {
            let points: Vec<String> = poses
                .iter()
                .map(Pose2::translation)
                .filter(finite)
                .map(|p| px(&p))
                .map(|(x, y)| format!("{x:.2},{y:.2}"))
                .collect();
            let _ = writeln!(
                out,
                "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1\" points=\"{}\"><title>{}</title></polyline>",
                escape(color),
                points.join(" "),
                escape(label)
            );
        }
        out.push_str("</svg>\n");
        out
    }

    /// Writes the SVG document to `path`.
    ///
    /// # Errors
    /// [`IoError::File`] if writing fails.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), IoError> {
        let path = path.as_ref();
        crate::files::write_all(path, self.render())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> MapSnapshot {
        let s1 = Segment::from_endpoints(Vector2::new(0.0, 0.0), Vector2::new(4.0, 0.0)).unwrap();
        let s2 = Segment::new(Pose2::new(4.0, 2.0, 1.2), -1.5, 0.5).unwrap();
        MapSnapshot {
            timestamp: 12.5,
            segments: vec![
                MapSegment::new(1, s1, Matrix2::new(4e-4, 1e-5, 1e-5, 1e-5)).unwrap(),
                MapSegment::new(9, s2, Matrix2::new(1e-3, -2e-4, -2e-4, 3e-4)).unwrap(),
            ],
        }
    }

    #[test]
    fn json_round_trip_is_exact() {
        let m = map();
        let text = m.to_json().unwrap();
        assert!(text.contains("\"endpoints\"") && text.contains("\"lateral_std\""));
        let back = MapSnapshot::from_json(&text, Path::new("m.json")).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn band_is_the_lateral_standard_deviation() {
        let s = map().segments[0];
        // The band at the frame origin is sqrt(P00); at t it grows with t·dθ.
        assert!((s.lateral_std(0.0) - 0.02).abs() < 1e-15);
        let t: f64 = 2.0;
        let expected = (4e-4 + 2.0 * t * 1e-5 + t * t * 1e-5f64).sqrt();
        assert!((s.lateral_std(t) - expected).abs() < 1e-15);
        let poly = s.band_polygon(1.0, 3);
        assert_eq!(poly.len(), 6);
        // First point: the segment's start, offset by +σ(start) across the line (frame at
        // the midpoint (2, 0), x along +x).
        assert!((poly[0] - Vector2::new(0.0, s.lateral_std(-2.0))).norm() < 1e-12);
    }

    #[test]
    fn bad_covariances_and_documents_are_rejected() {
        let seg = map().segments[0].segment;
        assert!(MapSegment::new(0, seg, Matrix2::new(1.0, 0.5, 0.0, 1.0)).is_err());
        assert!(MapSegment::new(0, seg, Matrix2::new(1.0, 2.0, 2.0, 1.0)).is_err());
        assert!(MapSegment::new(0, seg, Matrix2::new(f64::NAN, 0.0, 0.0, 1.0)).is_err());
        let e = MapSnapshot::from_json("{", Path::new("x.json")).unwrap_err();
        assert!(matches!(e, IoError::Json { .. }));
        let other = r#"{"format":"x","version":1,"timestamp":0,"covariance_of":"","segments":[]}"#;
        assert!(matches!(
            MapSnapshot::from_json(other, Path::new("x")),
            Err(IoError::NoData { .. })
        ));
    }

    #[test]
    fn svg_has_every_segment_band_and_trajectory() {
        let m = map();
        let poses = [Pose2::IDENTITY, Pose2::new(1.0, 1.0, 0.0), Pose2::new(f64::NAN, 0.0, 0.0)];
        let svg = MapSvg::new(&m, SvgStyle { labels: true, ..SvgStyle::default() })
            .trajectory("a<b", "red", &poses)
            .render();
        assert_eq!(svg.matches("<line ").count(), 2);
        assert_eq!(svg.matches("<polygon ").count(), 2);
        assert_eq!(svg.matches("<polyline ").count(), 1);
        assert!(svg.contains("a&lt;b") && !svg.contains("NaN"));
        assert!(svg.trim_end().ends_with("</svg>"));
    }
}
