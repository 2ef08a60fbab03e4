//! Worlds of wall segments and clutter, their JSON format, and ray casting against them.
//!
//! A [`World`] is built from a [`WorldSpec`] (what the JSON file holds): wall polylines,
//! obstacles (boxes and round pillars, both turned into polygons) and an optional route of
//! waypoints for the robot. Every straight piece becomes a [`WorldSegment`] with an index;
//! that index is what the laser reports as the true wall of each beam hit. Walls come first
//! (polyline by polyline, edge by edge), then the obstacles' edges.
//!
//! Ray casting and point distances go through one parry2d-f64 `Polyline` (a BVH over the
//! segments), so a 720-beam scan of a world of hundreds of walls costs microseconds.
//!
//! ## The JSON format
//!
//! ```json
//! {
//!   "name": "my-room",
//!   "description": "a 4 x 3 m room with a pillar",
//!   "walls": [[[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]],
//!   "obstacles": [
//!     { "shape": "box", "center": [1, 2], "size": [0.8, 0.4], "angle": 0.3 },
//!     { "shape": "pillar", "center": [3, 1], "radius": 0.2, "sides": 12 }
//!   ],
//!   "route": [[0.5, 0.5], [3.5, 0.5], [3.5, 2.5]]
//! }
//! ```
//!
//! Coordinates are metres in the world frame, angles radians. `walls` is a list of polylines
//! (at least two points each); `description`, `obstacles` and `route` may be left out.
//! Unknown fields are an error, so that a typo does not silently drop a wall.
//!
//! ## Checking a route
//!
//! [`World::check_route`] says whether the robot can drive the route with a [`RouteCheck`]
//! (default: [`ROUTE_CLEARANCE`], 0.3 m, along [`TrajectoryConfig::indoor`](crate::TrajectoryConfig::indoor)): at least two
//! distinct waypoints, none inside an obstacle, no leg through a wall or an obstacle, and the
//! trajectory actually driven (corners are arcs) never closer than the clearance. Errors name
//! the waypoint or leg, its coordinates and the wall or obstacle ([`SegmentSource`]).
//! [`World::from_world_file`] parses, builds and checks a world file's text in one call, its
//! errors naming the file (and serde's line and column for JSON errors). `docs/worlds.md`
//! describes the format and the rules for people writing world files.

use std::io::{Read, Write};

use nalgebra::Vector2;
use parry2d_f64::math::Vector as PVec;
use parry2d_f64::query::{PointQuery, Ray};
use parry2d_f64::shape::{CompositeShapeRef, Polyline};
use segslam_geometry::Segment;
use serde::{Deserialize, Serialize};

mod route;

pub use route::{ROUTE_CLEARANCE, RouteCheck, RouteClearance};

use crate::SimError;

/// Shortest wall or obstacle edge accepted (m): anything shorter has no usable direction.
pub const MIN_EDGE_LENGTH: f64 = 1e-6;

/// An obstacle standing in the world, turned into a closed polygon of wall segments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Obstacle {
    /// A rectangle (a desk, a cabinet): centre, size `(length along its x axis, width)` and
    /// the angle of its x axis in the world.
    Box {
        /// Centre (m).
        center: [f64; 2],
        /// Size along the box's own x and y axes (m).
        size: [f64; 2],
        /// Angle of the box's x axis (rad).
        #[serde(default)]
        angle: f64,
    },
    /// A round pillar, approximated by a regular polygon with `sides` edges.
    Pillar {
        /// Centre (m).
        center: [f64; 2],
        /// Radius of the circumscribed circle (m).
        radius: f64,
        /// Number of polygon edges (at least 3).
        sides: usize,
    },
}

impl Obstacle {
    /// The polygon's vertices, counter-clockwise.
    #[must_use]
    pub fn vertices(&self) -> Vec<Vector2<f64>> {
        match *self {
            Self::Box { center, size, angle } => {
                let (s, c) = angle.sin_cos();
                let (hx, hy) = (0.5 * size[0], 0.5 * size[1]);
                [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                    .iter()
                    .map(|&(x, y)| {
                        Vector2::new(center[0] + c * x - s * y, center[1] + s * x + c * y)
                    })
                    .collect()
            }
            Self::Pillar { center, radius, sides } => (0..sides)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / sides as f64;
                    Vector2::new(center[0] + radius * a.cos(), center[1] + radius * a.sin())
                })
                .collect(),
        }
    }
}

/// What a world file holds: the serde form of a [`World`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    /// Short name (used in file names and reports).
    pub name: String,
    /// One line saying what the world is.
    #[serde(default)]
    pub description: String,
    /// Wall polylines, each at least two points (m).
    pub walls: Vec<Vec<[f64; 2]>>,
    /// Boxes and pillars.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Waypoints of the default route through the world (m); may be empty.
    #[serde(default)]
    pub route: Vec<[f64; 2]>,
}

/// Where a [`WorldSegment`] comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SegmentSource {
    /// Edge `edge` of wall polyline `polyline`.
    Wall {
        /// Index into [`WorldSpec::walls`].
        polyline: usize,
        /// Edge of that polyline (between its points `edge` and `edge + 1`).
        edge: usize,
    },
    /// Edge `edge` of obstacle `obstacle` (clutter).
    Obstacle {
        /// Index into [`WorldSpec::obstacles`].
        obstacle: usize,
        /// Edge of the obstacle's polygon.
        edge: usize,
    },
}

impl std::fmt::Display for SegmentSource {
    /// `wall polyline 3 edge 0` or `obstacle 2 edge 1`: the indices into the world file.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Wall { polyline, edge } => write!(f, "wall polyline {polyline} edge {edge}"),
            Self::Obstacle { obstacle, edge } => write!(f, "obstacle {obstacle} edge {edge}"),
        }
    }
}

/// One straight piece of a world: a wall edge or an obstacle edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldSegment {
    /// The segment in the world frame (frame at the midpoint, x from the first endpoint to
    /// the second).
    pub segment: Segment,
    /// Its endpoints in the world frame, in the order the spec gives them.
    pub endpoints: [Vector2<f64>; 2],
    /// Where it comes from.
    pub source: SegmentSource,
}

impl WorldSegment {
    /// True for a wall (not clutter).
    #[must_use]
    pub fn is_wall(&self) -> bool {
        matches!(self.source, SegmentSource::Wall { .. })
    }

    /// Length (m).
    #[must_use]
    pub fn length(&self) -> f64 {
        self.segment.length()
    }
}

/// A ray's first hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance from the ray origin to the hit (m).
    pub range: f64,
    /// Index of the world segment hit ([`World::segments`]).
    pub segment: usize,
}

/// A world of wall segments and clutter, with a BVH for ray casting.
///
/// Build one with [`World::new`] from a [`WorldSpec`], from JSON with
/// [`World::from_json_str`], or take a built-in one from [`crate::worlds`]. Serialises as its
/// spec.
#[derive(Clone, Serialize, Deserialize)]
#[serde(try_from = "WorldSpec", into = "WorldSpec")]
pub struct World {
    spec: WorldSpec,
    segments: Vec<WorldSegment>,
    polyline: Polyline,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("name", &self.spec.name)
            .field("num_segments", &self.segments.len())
            .finish_non_exhaustive()
    }
}

impl PartialEq for World {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl TryFrom<WorldSpec> for World {
    type Error = SimError;
    fn try_from(spec: WorldSpec) -> Result<Self, SimError> {
        World::new(spec)
    }
}

impl From<World> for WorldSpec {
    fn from(world: World) -> Self {
        world.spec
    }
}

fn v(p: [f64; 2]) -> Vector2<f64> {
    Vector2::new(p[0], p[1])
}

fn to_parry(p: &Vector2<f64>) -> PVec {
    PVec::new(p.x, p.y)
}

impl World {
    /// Builds a world and its ray-casting structure.
    ///
    /// # Errors
    /// [`SimError::InvalidWorld`] for an empty name, a non-finite coordinate, a polyline with
    /// fewer than two points, an edge shorter than [`MIN_EDGE_LENGTH`], a box with a
    /// non-positive size, a pillar with a non-positive radius or fewer than 3 sides, or a world
    /// with no segment at all.
    pub fn new(spec: WorldSpec) -> Result<Self, SimError> {
        let name = spec.name.clone();
        let bad = |why: String| SimError::InvalidWorld { world: name.clone(), why };
        if spec.name.trim().is_empty() {
            return Err(bad("the name is empty".into()));
        }
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let mut segments = Vec::new();
        let mut push = |a: Vector2<f64>, b: Vector2<f64>, source: SegmentSource| {
            let length = (b - a).norm();
            if length.is_nan() || length < MIN_EDGE_LENGTH {
                return Err(format!(
                    "{source:?} from ({}, {}) to ({}, {}) is {length:e} m long (shorter than \
                     {MIN_EDGE_LENGTH:e} m)",
                    a.x, a.y, b.x, b.y
                ));
            }
            let segment = Segment::from_endpoints(a, b).map_err(|e| format!("{source:?}: {e}"))?;
            segments.push(WorldSegment { segment, endpoints: [a, b], source });
            Ok(())
        };
        for (k, line) in spec.walls.iter().enumerate() {
            if line.len() < 2 {
                return Err(bad(format!("wall polyline {k} has {} point(s), needs 2", line.len())));
            }
            if let Some(p) = line.iter().find(|p| !finite(p)) {
                return Err(bad(format!("wall polyline {k} has a non-finite point {p:?}")));
            }
            for (edge, w) in line.windows(2).enumerate() {
                push(v(w[0]), v(w[1]), SegmentSource::Wall { polyline: k, edge }).map_err(&bad)?;
            }
        }
        for (k, obstacle) in spec.obstacles.iter().enumerate() {
            match obstacle {
                Obstacle::Box { center, size, angle } => {
                    if !(finite(center)
                        && angle.is_finite()
                        && finite(size)
                        && size[0] > 0.0
                        && size[1] > 0.0)
                    {
                        return Err(bad(format!(
                            "obstacle {k}: a box needs a finite centre and angle and a positive \
                             size, got centre {center:?}, size {size:?}, angle {angle}"
                        )));
                    }
                }
                Obstacle::Pillar { center, radius, sides } => {
                    if !(finite(center) && radius.is_finite() && *radius > 0.0 && *sides >= 3) {
                        return Err(bad(format!(
                            "obstacle {k}: a pillar needs a finite centre, a positive radius and \
                             at least 3 sides, got centre {center:?}, radius {radius}, sides \
                             {sides}"
                        )));
                    }
                }
            }
            let verts = obstacle.vertices();
            for edge in 0..verts.len() {
                let (a, b) = (verts[edge], verts[(edge + 1) % verts.len()]);
                push(a, b, SegmentSource::Obstacle { obstacle: k, edge }).map_err(&bad)?;
            }
        }
        if let Some(p) = spec.route.iter().find(|p| !finite(p)) {
            return Err(bad(format!("the route has a non-finite waypoint {p:?}")));
        }
        if segments.is_empty() {
            return Err(bad("the world has no walls and no obstacles".into()));
        }
        let vertices: Vec<PVec> = segments
            .iter()
            .flat_map(|s| [to_parry(&s.endpoints[0]), to_parry(&s.endpoints[1])])
            .collect();
        let indices = (0..segments.len() as u32).map(|i| [2 * i, 2 * i + 1]).collect();
        let polyline = Polyline::new(vertices, Some(indices));
        Ok(Self { spec, segments, polyline })
    }

    /// Reads a world from its JSON text.
    ///
    /// # Errors
    /// [`SimError::Json`] (with line and column) for malformed JSON or a field of the wrong
    /// type; as [`World::new`] for a world that parses but is invalid.
    pub fn from_json_str(text: &str) -> Result<Self, SimError> {
        let spec: WorldSpec =
            serde_json::from_str(text).map_err(|e| SimError::Json(e.to_string()))?;
        Self::new(spec)
    }

    /// Reads a world from a reader holding its JSON text (the caller opens the file).
    ///
    /// # Errors
    /// As [`World::from_json_str`]; a read error is reported as [`SimError::Json`].
    pub fn from_json_reader(reader: impl Read) -> Result<Self, SimError> {
        let spec: WorldSpec =
            serde_json::from_reader(reader).map_err(|e| SimError::Json(e.to_string()))?;
        Self::new(spec)
    }

    /// The world as JSON, one wall polyline, obstacle or route per line (round-trips
    /// exactly through [`World::from_json_str`]).
    #[must_use]
    pub fn to_json_string(&self) -> String {
        // Serialising strings and finite floats cannot fail.
        fn json<T: Serialize + ?Sized>(value: &T) -> String {
            serde_json::to_string(value).unwrap_or_default()
        }
        fn list<T: Serialize>(items: &[T]) -> String {
            if items.is_empty() {
                return "[]".into();
            }
            let lines: Vec<String> = items.iter().map(|i| format!("    {}", json(i))).collect();
            format!("[\n{}\n  ]", lines.join(",\n"))
        }
        let s = &self.spec;
        format!(
            "{{\n  \"name\": {},\n  \"description\": {},\n  \"walls\": {},\n  \"obstacles\": {},\n  \
             \"route\": {}\n}}\n",
            json(&s.name),
            json(&s.description),
            list(&s.walls),
            list(&s.obstacles),
            json(&s.route),
        )
    }

    /// Writes the world as pretty-printed JSON.
    ///
    /// # Errors
    /// [`SimError::Json`] if the writer fails.
    pub fn to_json_writer(&self, mut writer: impl Write) -> Result<(), SimError> {
        writer
            .write_all(self.to_json_string().as_bytes())
            .map_err(|e| SimError::Json(format!("writing world `{}`: {e}", self.spec.name)))
    }

    /// The world's name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The spec the world was built from.
    #[must_use]
    pub fn spec(&self) -> &WorldSpec {
        &self.spec
    }

    /// Every straight piece, indexed as the laser reports hits.
    #[must_use]
    pub fn segments(&self) -> &[WorldSegment] {
        &self.segments
    }

    /// The default route's waypoints (may be empty).
    #[must_use]
    pub fn route(&self) -> Vec<Vector2<f64>> {
        self.spec.route.iter().map(|p| v(*p)).collect()
    }

    /// Axis-aligned bounds `(min, max)` of every segment.
    #[must_use]
    pub fn bounds(&self) -> (Vector2<f64>, Vector2<f64>) {
        let mut lo = Vector2::repeat(f64::INFINITY);
        let mut hi = Vector2::repeat(f64::NEG_INFINITY);
        for p in self.segments.iter().flat_map(|s| s.endpoints) {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        (lo, hi)
    }

    /// The first segment hit by the ray from `origin` along `angle` (world frame), if any
    /// within `max_range`. A ray starting on a segment hits it at range 0.
    #[must_use]
    pub fn cast_ray(&self, origin: &Vector2<f64>, angle: f64, max_range: f64) -> Option<RayHit> {
        let (s, c) = angle.sin_cos();
        let ray = Ray::new(to_parry(origin), PVec::new(c, s));
        CompositeShapeRef(&self.polyline)
            .cast_local_ray(&ray, max_range, true)
            .map(|(id, toi)| RayHit { range: toi, segment: id as usize })
    }

    /// Whether the straight path from `a` to `b` crosses or touches no segment.
    #[must_use]
    pub fn is_free_path(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
        let d = b - a;
        let length = d.norm();
        if length == 0.0 {
            return self.distance_to_nearest(a) > 0.0;
        }
        self.cast_ray(a, d.y.atan2(d.x), length).is_none()
    }

    /// Distance from `p` to the nearest segment (m).
    #[must_use]
    pub fn distance_to_nearest(&self, p: &Vector2<f64>) -> f64 {
        let proj = self.polyline.project_local_point(to_parry(p), false);
        (p - Vector2::new(proj.point.x, proj.point.y)).norm()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room() -> World {
        World::from_json_str(
            r#"{"name": "room", "walls": [[[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]],
                "obstacles": [{"shape": "pillar", "center": [3, 1], "radius": 0.2, "sides": 8},
                              {"shape": "box", "center": [1, 2], "size": [0.8, 0.4]}],
                "route": [[0.5, 0.5], [3.5, 0.5]]}"#,
        )
        .expect("valid world")
    }

    #[test]
    fn segments_are_indexed_walls_first() {
        let w = room();
        assert_eq!(w.segments().len(), 4 + 8 + 4);
        assert_eq!(w.segments()[0].source, SegmentSource::Wall { polyline: 0, edge: 0 });
        assert_eq!(w.segments()[4].source, SegmentSource::Obstacle { obstacle: 0, edge: 0 });
        assert!(w.segments()[3].is_wall() && !w.segments()[12].is_wall());
        let (lo, hi) = w.bounds();
        assert!((lo - Vector2::new(0.0, 0.0)).norm() < 1e-12);
        assert!((hi - Vector2::new(4.0, 3.0)).norm() < 1e-12);
    }

    #[test]
    fn rays_hit_the_first_segment_with_its_index() {
        let w = room();
        // From (2, 1.5) looking east: the east wall (edge 1) at x = 4.
        let hit = w.cast_ray(&Vector2::new(2.0, 1.5), 0.0, 10.0).expect("hit");
        assert_eq!(hit.segment, 1);
        assert!((hit.range - 2.0).abs() < 1e-12);
        // Looking south-east from (2, 1) at the pillar centred at (3, 1): it occludes the wall.
        let hit = w.cast_ray(&Vector2::new(2.0, 1.0), 0.0, 10.0).expect("hit");
        assert!(matches!(
            w.segments()[hit.segment].source,
            SegmentSource::Obstacle { obstacle: 0, .. }
        ));
        assert!(hit.range > 0.75 && hit.range < 0.81, "range {}", hit.range);
        // The box at (1, 2), 0.8 x 0.4: from (1, 0.5) looking north, its south face at y = 1.8.
        let hit = w.cast_ray(&Vector2::new(1.0, 0.5), std::f64::consts::FRAC_PI_2, 10.0);
        let hit = hit.expect("hit");
        assert_eq!(
            w.segments()[hit.segment].source,
            SegmentSource::Obstacle { obstacle: 1, edge: 0 }
        );
        assert!((hit.range - 1.3).abs() < 1e-12);
        // Out of range: nothing.
        assert!(w.cast_ray(&Vector2::new(2.0, 1.5), 0.0, 1.0).is_none());
        assert!(w.is_free_path(&Vector2::new(0.5, 0.5), &Vector2::new(3.5, 0.5)));
        assert!(!w.is_free_path(&Vector2::new(2.0, 1.0), &Vector2::new(3.5, 1.0)));
        assert!((w.distance_to_nearest(&Vector2::new(2.0, 0.3)) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn json_round_trip_is_exact() {
        let w = room();
        let text = w.to_json_string();
        let back = World::from_json_str(&text).expect("parses");
        assert_eq!(w, back);
        assert_eq!(text, back.to_json_string());
        let mut buf = Vec::new();
        w.to_json_writer(&mut buf).expect("writes");
        assert_eq!(World::from_json_reader(buf.as_slice()).expect("reads"), w);
    }

    #[test]
    fn bad_worlds_say_what_is_wrong() {
        let err = |text: &str| World::from_json_str(text).expect_err("invalid");
        assert!(matches!(err("{"), SimError::Json(_)));
        assert!(
            matches!(err(r#"{"name": "x", "walls": [], "wals": []}"#), SimError::Json(m) if m.contains("wals"))
        );
        let e = err(r#"{"name": "x", "walls": [[[0, 0]]]}"#);
        assert!(
            matches!(&e, SimError::InvalidWorld { why, .. } if why.contains("polyline 0")),
            "{e}"
        );
        let e = err(r#"{"name": "x", "walls": [[[0, 0], [0, 0]]]}"#);
        assert!(matches!(&e, SimError::InvalidWorld { why, .. } if why.contains("long")), "{e}");
        let e = err(r#"{"name": "x", "walls": []}"#);
        assert!(matches!(&e, SimError::InvalidWorld { .. }), "{e}");
        let e = err(r#"{"name": " ", "walls": [[[0, 0], [1, 0]]]}"#);
        assert!(matches!(&e, SimError::InvalidWorld { why, .. } if why.contains("name")), "{e}");
        let e = err(r#"{"name": "x", "walls": [[[0, 0], [1, 0]]],
                "obstacles": [{"shape": "pillar", "center": [0, 0], "radius": 0.1, "sides": 2}]}"#);
        assert!(matches!(&e, SimError::InvalidWorld { why, .. } if why.contains("pillar")), "{e}");
        let e = err(r#"{"name": "x", "walls": [[[0, 0], [1, 0]]],
                "obstacles": [{"shape": "box", "center": [0, 0], "size": [0, 1]}]}"#);
        assert!(matches!(&e, SimError::InvalidWorld { why, .. } if why.contains("box")), "{e}");
        let e =
            err(r#"{"name": "x", "walls": [[[0, 0], [1, 0]]], "obstacles": [{"shape": "cone"}]}"#);
        assert!(matches!(e, SimError::Json(_)));
    }

    /// A 10 x 6 m room split by a wall at x = 5 with a door at y = 3, a box at (8, 1).
    fn file(route: &str) -> String {
        format!(
            r#"{{"name": "two-rooms",
  "walls": [[[0, 0], [10, 0], [10, 6], [0, 6], [0, 0]], [[5, 0], [5, 2.55]], [[5, 3.45], [5, 6]]],
  "obstacles": [{{"shape": "box", "center": [8, 1], "size": [1, 0.6]}}],
  "route": {route}}}"#
        )
    }

    fn refused(route: &str) -> String {
        let e = World::from_world_file("rooms.json", &file(route), &RouteCheck::standard())
            .expect_err("refused");
        assert!(
            matches!(&e, SimError::WorldFile { file, error }
                if file == "rooms.json" && matches!(**error, SimError::RouteRefused { .. })),
            "{e:?}"
        );
        e.to_string()
    }

    #[test]
    fn a_drivable_route_passes_and_reports_its_closest_approach() {
        let text = file("[[1, 3], [8, 3], [8, 5]]");
        let w =
            World::from_world_file("rooms.json", &text, &RouteCheck::standard()).expect("drivable");
        let c = w.check_route(&RouteCheck::standard()).expect("drivable");
        // Closest at the door: its jambs are 0.45 m from the centre line.
        assert!((c.distance - 0.45).abs() < 1e-9, "{c:?}");
        assert!((c.at.x - 5.0).abs() < 0.03 && (c.at.y - 3.0).abs() < 1e-9, "{c:?}");
        assert!(matches!(
            w.segments()[c.segment].source,
            SegmentSource::Wall { polyline: 1 | 2, .. }
        ));
        let zero = RouteCheck { clearance: 0.0, ..RouteCheck::standard() };
        assert!(w.check_route(&zero).is_ok());
        let e = w.check_route(&RouteCheck { clearance: -1.0, ..zero }).expect_err("negative");
        assert_eq!(e.to_string(), "route check clearance = -1 is outside its valid range [0, ∞)");
    }

    #[test]
    fn undrivable_routes_name_the_leg_the_point_and_the_wall() {
        assert_eq!(
            refused("[[1, 3]]"),
            "world file rooms.json: world `two-rooms`: route refused: it has 1 waypoint(s) \
             [(1, 3)] (1 distinct); it needs at least two distinct ones"
        );
        assert_eq!(
            refused("[[1, 3], [1, 3]]"),
            "world file rooms.json: world `two-rooms`: route refused: it has 2 waypoint(s) \
             [(1, 3), (1, 3)] (1 distinct); it needs at least two distinct ones"
        );
        assert!(refused("[]").contains("it has 0 waypoint(s) [] (0 distinct)"));
        assert_eq!(
            refused("[[1, 3], [8, 3], [8, 5], [3, 5]]"),
            "world file rooms.json: world `two-rooms`: route refused: leg 2 from waypoint 2 \
             (8, 5) to waypoint 3 (3, 5) crosses wall polyline 2 edge 0 from (5.000, 3.450) to \
             (5.000, 6.000) at (5.000, 5.000)"
        );
        assert_eq!(
            refused("[[1, 3], [8, 3], [8, 1.2]]"),
            "world file rooms.json: world `two-rooms`: route refused: waypoint 2 (8, 1.2) is \
             inside obstacle 0 (a box)"
        );
        assert_eq!(
            refused("[[1, 3], [8, 3], [8, 0.5]]"),
            "world file rooms.json: world `two-rooms`: route refused: leg 1 from waypoint 1 \
             (8, 3) to waypoint 2 (8, 0.5) crosses obstacle 0 (box centred at (8, 1)) edge 2 \
             from (8.500, 1.300) to (7.500, 1.300) at (8.000, 1.300)"
        );
        // 0.2 m from the north wall: the corner is an arc, the closest point is on the leg.
        assert_eq!(
            refused("[[1, 3], [2, 5.8], [4, 5.8]]"),
            "world file rooms.json: world `two-rooms`: route refused: the robot passes 0.200 m \
             from wall polyline 0 edge 2 from (10.000, 6.000) to (0.000, 6.000) at \
             (2.445, 5.800) (3.3 m along the route, t = 7.60 s, by leg 1 from waypoint 1 \
             (2, 5.8) to waypoint 2 (4, 5.8)); it must keep 0.3 m clear"
        );
        // A corner 0.1 m from the wall: the arc that rounds it passes farther than the
        // waypoint, and that is what is reported.
        let text = refused("[[0.5, 5], [2.5, 5.95], [4.5, 5]]");
        assert!(
            text.contains(
                "the robot passes 0.114 m from wall polyline 0 edge 2 from (10.000, 6.000) to \
                 (0.000, 6.000) at (2.501, 5.886)"
            ),
            "{text}"
        );
    }

    #[test]
    fn malformed_world_files_say_where() {
        let check = RouteCheck::standard();
        let err = |text: &str| {
            World::from_world_file("bad.json", text, &check).expect_err("malformed").to_string()
        };
        assert_eq!(
            err("{\"name\": \"x\",\n \"walls\": [[[0, 0], [1, 0]]\n"),
            "world file bad.json: world JSON: EOF while parsing a list at line 3 column 0"
        );
        assert_eq!(
            err(r#"{"name": "x", "walls": [[[0, 0], [1, 0]]], "rout": []}"#),
            "world file bad.json: world JSON: unknown field `rout`, expected one of `name`, \
             `description`, `walls`, `obstacles`, `route` at line 1 column 49"
        );
        assert_eq!(
            err(r#"{"name": "x", "walls": [[[0, 0], [1, "a"]]]}"#),
            "world file bad.json: world JSON: invalid type: string \"a\", expected f64 at line 1 \
             column 40"
        );
        assert_eq!(
            err(r#"{"name": "x", "walls": [[[0, 0]]], "route": [[0, 1], [1, 1]]}"#),
            "world file bad.json: world `x`: wall polyline 0 has 1 point(s), needs 2"
        );
        assert_eq!(
            err(r#"{"name": "x", "walls": [[[0, 0], [1e999, 0]]]}"#),
            "world file bad.json: world JSON: number out of range at line 1 column 39"
        );
        assert_eq!(
            err(r#"{"name": "x", "walls": [[[0, 0], [NaN, 0]]]}"#),
            "world file bad.json: world JSON: expected value at line 1 column 35"
        );
        assert_eq!(
            err(r#"{"walls": [[[0, 0], [1, 0]]]}"#),
            "world file bad.json: world JSON: missing field `name` at line 1 column 29"
        );
        // Non-finite values built in code (not JSON) are refused by World::new.
        let spec = WorldSpec {
            name: "x".into(),
            description: String::new(),
            walls: vec![vec![[0.0, 0.0], [f64::INFINITY, 0.0]]],
            obstacles: Vec::new(),
            route: Vec::new(),
        };
        let e = World::new(spec).expect_err("infinite");
        assert_eq!(e.to_string(), "world `x`: wall polyline 0 has a non-finite point [inf, 0.0]");
    }
}
