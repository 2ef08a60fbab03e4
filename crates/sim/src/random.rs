//! Random indoor worlds from a seed, for soak tests: every seed gives a drivable world with a
//! route that passes [`World::check_route`] with [`RouteCheck::standard`] (0.3 m clearance
//! along [`TrajectoryConfig::indoor`](crate::TrajectoryConfig::indoor)).
//!
//! Three layouts ([`Layout`]), chosen by the seed ([`random_world`]) or given
//! ([`random_world_of`]):
//!
//! | layout | what | route |
//! |---|---|---|
//! | `ring` | a corridor loop 1.6-3 m wide around a rectangle (10-30 x 8-22 m) or a convex polygon of 3-6 sides (corners of 40° or more, so most walls meet at other than right angles); rooms 2.5-6 m wide and 2.5-5 m deep off its outside, with desks, cabinets and pillars in them; pillars by the inner wall of wide corridors | from a random point once round the loop and on to the next corner, into some of the rooms |
//! | `corridor` | a straight corridor 15-50 m long, 1.6-3 m wide, rooms off both sides | to the far end and back, into some of the rooms |
//! | `hall` | one room (a rectangle of 6-18 m sides or a convex polygon of 4-7 sides) with 3-10 boxes and pillars | a closed tour of 4-8 random points and its first leg again |
//!
//! Every world is then turned by a random angle (half of the rectangles and corridors keep
//! their axes) and moved up to 20 m, and its numbers are rounded to the millimetre (angles to
//! 0.1 mrad), so that its JSON ([`World::to_json_string`]) is short and reads back to the
//! same world. A candidate that fails the route check (a rare corner too tight to drive) is
//! dropped and the next one drawn from the same `ChaCha8` stream, up to [`MAX_ATTEMPTS`]; a
//! test builds and checks the worlds of many seeds.
//!
//! [`shorten_route`] cuts a world's route at a path length, for runs that drive only part of
//! it.
//!
//! ```
//! use segslam_sim::random::{Layout, random_world, random_world_of};
//! use segslam_sim::RouteCheck;
//!
//! let world = random_world(7)?;
//! assert_eq!(world.name(), "random-7");
//! world.check_route(&RouteCheck::standard())?;
//! assert_eq!(world.to_json_string(), random_world(7)?.to_json_string());
//! let hall = random_world_of(Layout::Hall, 7)?;
//! assert!(!hall.spec().obstacles.is_empty());
//! # Ok::<(), segslam_sim::SimError>(())
//! ```

use std::f64::consts::{PI, TAU};

use nalgebra::Vector2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use segslam_geometry::wrap_angle;
use serde::{Deserialize, Serialize};

use crate::world::{Obstacle, RouteCheck, WorldSpec};
use crate::worlds::{Builder, Room, Side, offset_polygon, room};
use crate::{SimError, World};

type P = Vector2<f64>;

/// The layouts of [`random_world_of`] (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// A corridor loop with rooms off its outside.
    Ring,
    /// A straight corridor with rooms off both sides, driven there and back.
    Corridor,
    /// One room with clutter, toured.
    Hall,
}

impl Layout {
    /// Every layout, in the order [`random_world`] draws them from.
    pub const ALL: [Self; 3] = [Self::Ring, Self::Corridor, Self::Hall];

    /// The layout's name: `ring`, `corridor` or `hall`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Ring => "ring",
            Self::Corridor => "corridor",
            Self::Hall => "hall",
        }
    }
}

/// Candidates drawn before [`random_world_of`] gives up (it has not: a test checks 300 seeds
/// of every layout).
pub const MAX_ATTEMPTS: usize = 64;

/// `ChaCha8` stream of the layout choice.
const LAYOUT_STREAM: u64 = 0;
/// `ChaCha8` stream of the world's geometry.
const GEOMETRY_STREAM: u64 = 1;

/// Robot clearance kept by obstacles from the route's legs, besides their own radius (m):
/// the checked 0.3 m plus what a rounded corner (0.6 m radius) cuts inside its legs.
const OBSTACLE_CLEARANCE: f64 = 0.7;

/// The layout [`random_world`] draws for `seed`: ring 50 %, corridor 25 %, hall 25 %.
#[must_use]
pub fn layout_of(seed: u64) -> Layout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(LAYOUT_STREAM);
    match rng.random_range(0..4u32) {
        0 | 1 => Layout::Ring,
        2 => Layout::Corridor,
        _ => Layout::Hall,
    }
}

/// The random world of `seed`, named `random-<seed>`, its layout drawn from the seed
/// ([`layout_of`]).
///
/// # Errors
/// As [`random_world_of`].
pub fn random_world(seed: u64) -> Result<World, SimError> {
    random_world_of(layout_of(seed), seed)
}

/// A random world of `layout` from `seed`, named `random-<seed>`, whose route passes
/// [`RouteCheck::standard`]. The same layout and seed give the same world, bit for bit.
///
/// # Errors
/// [`SimError::InvalidWorld`] if no candidate of [`MAX_ATTEMPTS`] passed its checks (a test
/// says this does not happen), with the last candidate's error.
pub fn random_world_of(layout: Layout, seed: u64) -> Result<World, SimError> {
    let name = format!("random-{seed}");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(GEOMETRY_STREAM);
    let check = RouteCheck::standard();
    let mut last = String::from("no candidate had a valid shape");
    for _ in 0..MAX_ATTEMPTS {
        let candidate = match layout {
            Layout::Ring => ring(&mut rng),
            Layout::Corridor => corridor(&mut rng),
            Layout::Hall => hall(&mut rng),
        };
        let Some((mut builder, furnish, what)) = candidate else { continue };
        place(&mut rng, &mut builder, &furnish);
        let route = furnish.route;
        let description = format!("a random {} world (seed {seed}): {what}", layout.name());
        let spec = moved_and_rounded(&mut rng, builder.finish(&name, &description, &route));
        match World::new(spec).and_then(|w| w.check_route(&check).map(|_| w)) {
            Ok(world) => return Ok(world),
            Err(e) => last = e.to_string(),
        }
    }
    Err(SimError::InvalidWorld {
        world: name,
        why: format!("no drivable {} world in {MAX_ATTEMPTS} candidates: {last}", layout.name()),
    })
}

/// `spec` with its route cut at `length` metres of path (along the legs between waypoints;
/// the cut point rounded to the millimetre). A route no longer than `length` is kept whole.
///
/// # Errors
/// [`SimError::Config`] for a `length` that is not finite and positive.
pub fn shorten_route(spec: &WorldSpec, length: f64) -> Result<WorldSpec, SimError> {
    if !(length.is_finite() && length > 0.0) {
        return Err(SimError::Config { what: "route length", value: length, range: "(0, ∞)" });
    }
    let mut route: Vec<[f64; 2]> = Vec::new();
    let mut travelled = 0.0;
    for w in &spec.route {
        let here = v(*w);
        if let Some(last) = route.last().map(|q| v(*q)) {
            let leg = (here - last).norm();
            if travelled + leg >= length {
                let cut = last + (here - last) * ((length - travelled) / leg);
                route.push([mm(cut.x), mm(cut.y)]);
                return Ok(WorldSpec { route, ..spec.clone() });
            }
            travelled += leg;
        }
        route.push(*w);
    }
    Ok(spec.clone())
}

fn v(a: [f64; 2]) -> P {
    P::new(a[0], a[1])
}

fn mm(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Left normal of a unit direction.
fn left(d: P) -> P {
    P::new(-d.y, d.x)
}

/// A room to furnish: its door in the world, the wall's direction, the normal into the
/// room, its width along the wall and its depth.
struct RoomFrame {
    door: P,
    along: P,
    into: P,
    width: f64,
    depth: f64,
}

/// What a candidate leaves to [`place`]: the rooms to furnish, corridor spots for pillars
/// (centre, radius), the hall to clutter (its polygon), and the route.
#[derive(Default)]
struct Furnish {
    rooms: Vec<RoomFrame>,
    pillars: Vec<(P, f64)>,
    hall: Vec<P>,
    route: Vec<P>,
}

type Candidate = Option<(Builder, Furnish, String)>;

/// A convex counter-clockwise polygon of `n` vertices around the origin, radius about `r`,
/// every interior angle at least `min_angle` and every edge at least `min_edge` long.
fn convex_polygon(
    rng: &mut ChaCha8Rng,
    n: usize,
    r: f64,
    min_angle: f64,
    min_edge: f64,
) -> Option<Vec<P>> {
    let start = uniform(rng, 0.0, TAU);
    let step = TAU / n as f64;
    let vertices: Vec<P> = (0..n)
        .map(|k| {
            let a = start + step * (k as f64 + uniform(rng, -0.35, 0.35));
            let rk = r * uniform(rng, 0.8, 1.2);
            P::new(rk * a.cos(), rk * a.sin())
        })
        .collect();
    for k in 0..n {
        let (a, b, c) = (vertices[k], vertices[(k + 1) % n], vertices[(k + 2) % n]);
        let (u, w) = (b - a, c - b);
        if u.norm() < min_edge {
            return None;
        }
        let turn = (u.x * w.y - u.y * w.x).atan2(u.dot(&w));
        if turn <= 0.0 || PI - turn < min_angle {
            return None;
        }
    }
    Some(vertices)
}

fn rectangle(w: f64, h: f64) -> Vec<P> {
    vec![P::new(0.0, 0.0), P::new(w, 0.0), P::new(w, h), P::new(0.0, h)]
}

/// Rooms of random sizes (some stretches left plain) along wall `edge` of `length` metres,
/// rooms on its right, leaving `margin` at both ends.
fn rooms_along(rng: &mut ChaCha8Rng, length: f64, margin: f64, edge: usize) -> Vec<Room> {
    let mut rooms = Vec::new();
    let mut cursor = margin;
    loop {
        let width = uniform(rng, 2.5, 6.0);
        let gap = uniform(rng, 0.3, 4.0);
        let depth = uniform(rng, 2.5, 5.0);
        let plain = rng.random_bool(0.25);
        let t = cursor + gap + 0.5 * width;
        if t + 0.5 * width > length - margin {
            break;
        }
        cursor = t + 0.5 * width;
        if !plain {
            rooms.push(room(edge, t, width, depth));
        }
    }
    rooms
}

/// A room's frame on the wall from `a` to `b` (rooms on the right).
fn frame(a: P, b: P, r: &Room) -> RoomFrame {
    let along = (b - a).normalize();
    RoomFrame { door: a + along * r.t, along, into: -left(along), width: r.width, depth: r.depth }
}

fn ring(rng: &mut ChaCha8Rng) -> Candidate {
    let w = uniform(rng, 1.6, 3.0);
    let centre = if rng.random_bool(0.4) {
        rectangle(uniform(rng, 10.0, 30.0), uniform(rng, 8.0, 22.0))
    } else {
        let n = rng.random_range(3..=6usize);
        let r = uniform(rng, 8.0, 16.0);
        convex_polygon(rng, n, r, 40f64.to_radians(), 8.0)?
    };
    let n = centre.len();
    let outer = offset_polygon(&centre, -0.5 * w);
    let inner = offset_polygon(&centre, 0.5 * w);
    for e in 0..n {
        let d = centre[(e + 1) % n] - centre[e];
        if (inner[(e + 1) % n] - inner[e]).dot(&d) < 2.0 * d.norm() {
            return None;
        }
    }
    let mut furnish = Furnish::default();
    let mut rooms = Vec::new();
    // Per edge of the centre line: room visits (distance along it, corridor point, inside).
    let mut visits: Vec<Vec<(f64, P, P)>> = vec![Vec::new(); n];
    for e in 0..n {
        let (a, b) = (outer[e], outer[(e + 1) % n]);
        let (ca, cb) = (centre[e], centre[(e + 1) % n]);
        let dir = (cb - ca).normalize();
        for r in rooms_along(rng, (b - a).norm(), w + 0.6, e) {
            let f = frame(a, b, &r);
            let c = f.door - f.into * (0.5 * w);
            let s = (c - ca).dot(&dir);
            let visit = rng.random_bool(0.6);
            if visit && s > 1.5 && s < (cb - ca).norm() - 1.5 {
                visits[e].push((s, c, f.door + f.into * (0.5 * f.depth)));
            }
            furnish.rooms.push(f);
            rooms.push(r);
        }
        // A pillar by the inner wall of a wide corridor.
        let radius = uniform(rng, 0.1, 0.15);
        let s = uniform(rng, 0.2, 0.8) * (cb - ca).norm();
        if w >= 2.2 && rng.random_bool(0.4) {
            furnish.pillars.push((ca + dir * s + left(dir) * (0.5 * w - radius - 0.05), radius));
        }
    }
    let mut b = Builder::default();
    b.ring(&outer, &rooms, Side::Right);
    b.ring(&inner, &[], Side::Left);
    let e0 = rng.random_range(0..n);
    let s0 = uniform(rng, 0.25, 0.75) * (centre[(e0 + 1) % n] - centre[e0]).norm();
    let dir0 = (centre[(e0 + 1) % n] - centre[e0]).normalize();
    let mut route = vec![centre[e0] + dir0 * s0];
    let visit = |route: &mut Vec<P>, list: &[(f64, P, P)], keep: &dyn Fn(f64) -> bool| {
        let mut list: Vec<&(f64, P, P)> = list.iter().filter(|x| keep(x.0)).collect();
        list.sort_by(|x, y| x.0.total_cmp(&y.0));
        for (_, c, inside) in list {
            route.extend([*c, *inside, *c]);
        }
    };
    visit(&mut route, &visits[e0], &|s| s > s0 + 1.0);
    for k in 1..=n {
        let e = (e0 + k) % n;
        route.push(centre[e]);
        if e == e0 {
            visit(&mut route, &visits[e], &|s| s < s0 - 1.0);
        } else {
            visit(&mut route, &visits[e], &|_| true);
        }
    }
    route.push(centre[(e0 + 1) % n]);
    let what = format!(
        "a corridor loop of {n} sides, {w:.1} m wide, {} rooms, {} visited",
        rooms.len(),
        visits.iter().map(Vec::len).sum::<usize>()
    );
    furnish.route = route;
    Some((b, furnish, what))
}

fn corridor(rng: &mut ChaCha8Rng) -> Candidate {
    let length = uniform(rng, 15.0, 50.0);
    let w = uniform(rng, 1.6, 3.0);
    let h = 0.5 * w;
    let outline = [P::new(0.0, -h), P::new(length, -h), P::new(length, h), P::new(0.0, h)];
    let mut furnish = Furnish::default();
    let mut rooms = Vec::new();
    let (mut east, mut west) = (Vec::new(), Vec::new());
    for e in [0, 2] {
        let (a, b) = (outline[e], outline[(e + 1) % 4]);
        for r in rooms_along(rng, length, 0.3, e) {
            let f = frame(a, b, &r);
            let c = P::new(f.door.x, 0.0);
            let inside = f.door + f.into * (0.5 * f.depth);
            let there = rng.random_bool(0.6);
            let back = rng.random_bool(0.5);
            if c.x > 1.5 && c.x < length - 1.5 {
                if there {
                    east.push((c.x, c, inside));
                } else if back {
                    west.push((-c.x, c, inside));
                }
            }
            furnish.rooms.push(f);
            rooms.push(r);
        }
    }
    east.sort_by(|x, y| x.0.total_cmp(&y.0));
    west.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut route = vec![P::new(0.8, 0.0)];
    for (_, c, inside) in &east {
        route.extend([*c, *inside, *c]);
    }
    route.push(P::new(length - 0.8, 0.0));
    for (_, c, inside) in &west {
        route.extend([*c, *inside, *c]);
    }
    route.push(P::new(0.8, 0.0));
    let mut b = Builder::default();
    b.ring(&outline, &rooms, Side::Right);
    let what = format!(
        "a corridor {length:.1} m long, {w:.1} m wide, {} rooms, {} visited",
        rooms.len(),
        east.len() + west.len()
    );
    furnish.route = route;
    Some((b, furnish, what))
}

/// Whether `p` is inside the convex counter-clockwise `polygon` by at least `margin`.
fn inside_by(polygon: &[P], p: P, margin: f64) -> bool {
    let n = polygon.len();
    (0..n).all(|k| {
        let (a, b) = (polygon[k], polygon[(k + 1) % n]);
        let d = (b - a).normalize();
        left(d).dot(&(p - a)) >= margin
    })
}

/// A random point of the convex `polygon` at least `margin` inside it.
fn point_in(rng: &mut ChaCha8Rng, polygon: &[P], margin: f64) -> Option<P> {
    let (lo, hi) = polygon.iter().fold((polygon[0], polygon[0]), |(lo, hi), q| {
        (P::new(lo.x.min(q.x), lo.y.min(q.y)), P::new(hi.x.max(q.x), hi.y.max(q.y)))
    });
    (0..100)
        .map(|_| P::new(uniform(rng, lo.x, hi.x), uniform(rng, lo.y, hi.y)))
        .find(|p| inside_by(polygon, *p, margin))
}

fn hall(rng: &mut ChaCha8Rng) -> Candidate {
    let polygon = if rng.random_bool(0.4) {
        rectangle(uniform(rng, 6.0, 18.0), uniform(rng, 6.0, 18.0))
    } else {
        let n = rng.random_range(4..=7usize);
        let r = uniform(rng, 5.0, 10.0);
        convex_polygon(rng, n, r, 60f64.to_radians(), 3.0)?
    };
    let stops = rng.random_range(4..=8usize);
    let mut route: Vec<P> = Vec::new();
    while route.len() < stops {
        let p = point_in(rng, &polygon, 1.0)?;
        if route.last().is_none_or(|q| (p - q).norm() >= 2.0) {
            route.push(p);
        }
    }
    route.extend([route[0], route[1]]);
    let mut b = Builder::default();
    let mut outline: Vec<[f64; 2]> = polygon.iter().map(|p| [p.x, p.y]).collect();
    outline.push(outline[0]);
    b.walls.push(outline);
    let what = format!("a hall of {} walls, a tour of {stops} points", polygon.len());
    Some((b, Furnish { hall: polygon, route, ..Furnish::default() }, what))
}

/// Distance from `p` to the route's legs.
fn route_distance(route: &[P], p: P) -> f64 {
    route
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let len2 = d.norm_squared();
            let s = if len2 > 0.0 { ((p - w[0]).dot(&d) / len2).clamp(0.0, 1.0) } else { 0.0 };
            (p - (w[0] + d * s)).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// A box or a pillar of random size: the obstacle at `c` and its circumscribed radius.
fn random_obstacle(rng: &mut ChaCha8Rng, c: P, axis: f64) -> (Obstacle, f64) {
    if rng.random_bool(0.6) {
        let size = [uniform(rng, 0.3, 1.2), uniform(rng, 0.3, 0.8)];
        let angle = if rng.random_bool(0.5) { axis } else { uniform(rng, -PI, PI) };
        let radius = 0.5 * size[0].hypot(size[1]);
        (Obstacle::Box { center: [c.x, c.y], size, angle }, radius)
    } else {
        let radius = uniform(rng, 0.1, 0.3);
        let sides = [8, 12, 16][rng.random_range(0..3usize)];
        (Obstacle::Pillar { center: [c.x, c.y], radius, sides }, radius)
    }
}

/// Furnishes a candidate: obstacles in rooms and the hall and
/// pillars in corridors, each kept [`OBSTACLE_CLEARANCE`] plus its radius from the route and
/// clear of the others.
fn place(rng: &mut ChaCha8Rng, b: &mut Builder, furnish: &Furnish) {
    let route = &furnish.route;
    let mut placed: Vec<(P, f64)> = Vec::new();
    let mut try_place = |b: &mut Builder, obstacle: Obstacle, c: P, r: f64| {
        if route_distance(route, c) >= r + OBSTACLE_CLEARANCE
            && placed.iter().all(|(q, rq)| (c - q).norm() >= r + rq + 0.2)
        {
            b.obstacles.push(obstacle);
            placed.push((c, r));
        }
    };
    for f in &furnish.rooms {
        let count = [0, 1, 1, 2][rng.random_range(0..4usize)];
        for _ in 0..count {
            let u = uniform(rng, -0.5, 0.5);
            let v = uniform(rng, 0.0, 1.0);
            let axis = f.along.y.atan2(f.along.x);
            let (obstacle, r) = random_obstacle(rng, P::zeros(), axis);
            let (half, deep) = (0.5 * f.width - r - 0.1, f.depth - r - 0.1);
            if half <= 0.0 || deep <= r + 0.3 {
                continue;
            }
            let c = f.door + f.along * (2.0 * half * u) + f.into * (r + 0.3 + (deep - r - 0.3) * v);
            try_place(b, moved_obstacle(obstacle, c), c, r);
        }
    }
    for &(c, r) in &furnish.pillars {
        try_place(b, Obstacle::Pillar { center: [c.x, c.y], radius: r, sides: 12 }, c, r);
    }
    if !furnish.hall.is_empty() {
        let count = rng.random_range(3..=10usize);
        for _ in 0..count {
            let (obstacle, r) = random_obstacle(rng, P::zeros(), 0.0);
            if let Some(c) = point_in(rng, &furnish.hall, r + 0.05) {
                try_place(b, moved_obstacle(obstacle, c), c, r);
            }
        }
    }
}

fn moved_obstacle(obstacle: Obstacle, c: P) -> Obstacle {
    match obstacle {
        Obstacle::Box { size, angle, .. } => Obstacle::Box { center: [c.x, c.y], size, angle },
        Obstacle::Pillar { radius, sides, .. } => {
            Obstacle::Pillar { center: [c.x, c.y], radius, sides }
        }
    }
}

/// The spec turned by a random angle (none for half of the axis-aligned layouts), moved up
/// to 20 m, and rounded (millimetres, 0.1 mrad).
fn moved_and_rounded(rng: &mut ChaCha8Rng, spec: WorldSpec) -> WorldSpec {
    let angle = if rng.random_bool(0.5) { 0.0 } else { uniform(rng, -PI, PI) };
    let shift = P::new(uniform(rng, -20.0, 20.0), uniform(rng, -20.0, 20.0));
    let (s, c) = angle.sin_cos();
    let pt = |q: [f64; 2]| {
        let (x, y) = (c * q[0] - s * q[1] + shift.x, s * q[0] + c * q[1] + shift.y);
        [mm(x), mm(y)]
    };
    let rad = |a: f64| (a * 1e4).round() / 1e4;
    let obstacles = spec
        .obstacles
        .into_iter()
        .map(|o| match o {
            Obstacle::Box { center, size, angle: a } => Obstacle::Box {
                center: pt(center),
                size: [mm(size[0]), mm(size[1])],
                angle: rad(wrap_angle(a + angle)),
            },
            Obstacle::Pillar { center, radius, sides } => {
                Obstacle::Pillar { center: pt(center), radius: mm(radius), sides }
            }
        })
        .collect();
    WorldSpec {
        walls: spec.walls.into_iter().map(|l| l.into_iter().map(pt).collect()).collect(),
        obstacles,
        route: spec.route.into_iter().map(pt).collect(),
        ..spec
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Smallest angle (degrees, 0-45) of a direction from the nearest multiple of 90°.
    fn off_axis(d: P) -> f64 {
        let a = d.y.atan2(d.x).to_degrees().rem_euclid(90.0);
        a.min(90.0 - a)
    }

    #[test]
    fn every_seed_gives_a_valid_drivable_world_of_every_layout() {
        let check = RouteCheck::standard();
        let mut seen = std::collections::HashMap::new();
        let (mut with_obstacles, mut non_right) = (0, 0);
        for seed in 0..300 {
            let world = random_world(seed).expect("a world");
            assert_eq!(world.name(), format!("random-{seed}"));
            let clearance = world.check_route(&check).expect("drivable");
            assert!(clearance.distance >= 0.3 && clearance.path_length > 10.0, "{seed}");
            // The JSON reads back to the same world, and passes as a world file.
            let text = world.to_json_string();
            let back = World::from_world_file("x.json", &text, &check).expect("a world file");
            assert_eq!(back.spec(), world.spec(), "{seed}");
            *seen.entry(layout_of(seed)).or_insert(0) += 1;
            with_obstacles += usize::from(!world.spec().obstacles.is_empty());
            // Walls meeting at other than right angles: two walls whose directions differ by
            // more than 5° from a multiple of 90°.
            let walls: Vec<P> = world
                .segments()
                .iter()
                .filter(|s| s.is_wall())
                .map(|s| s.endpoints[1] - s.endpoints[0])
                .collect();
            let w0 = walls[0];
            non_right += usize::from(walls.iter().any(|d| {
                let rel = P::new(w0.dot(d), w0.x * d.y - w0.y * d.x);
                off_axis(rel) > 5.0
            }));
        }
        assert!(seen.values().all(|&n| n >= 50), "{seen:?}");
        assert_eq!(seen.len(), 3);
        assert!(with_obstacles >= 250, "{with_obstacles} of 300 with obstacles");
        assert!((60..=240).contains(&non_right), "{non_right} of 300 with non-right angles");
    }

    #[test]
    fn every_layout_builds_for_many_seeds() {
        for layout in Layout::ALL {
            for seed in 1000..1100 {
                let world = random_world_of(layout, seed).expect("a world");
                assert!(world.spec().description.contains(layout.name()), "{layout:?} {seed}");
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_world_and_another_seed_another() {
        for seed in [0, 1, 42, u64::MAX] {
            let a = random_world(seed).expect("a world").to_json_string();
            assert_eq!(a, random_world(seed).expect("again").to_json_string());
            let b = random_world(seed ^ 1).expect("another").to_json_string();
            assert_ne!(a, b.replace(&format!("random-{}", seed ^ 1), &format!("random-{seed}")));
        }
    }

    #[test]
    fn a_shortened_route_is_as_long_as_asked_and_still_drivable() {
        let world = random_world(3).expect("a world");
        let full = world.check_route(&RouteCheck::standard()).expect("drivable").path_length;
        let spec = shorten_route(world.spec(), 12.5).expect("shortened");
        let legs: f64 = spec.route.windows(2).map(|w| (v(w[1]) - v(w[0])).norm()).sum();
        assert!((legs - 12.5).abs() < 2e-3, "{legs}");
        let short = World::new(spec).expect("valid");
        let driven = short.check_route(&RouteCheck::standard()).expect("drivable").path_length;
        assert!(driven < 12.6 && driven < full, "{driven} of {full}");
        let whole = shorten_route(world.spec(), 1e6).expect("kept");
        assert_eq!(&whole, world.spec());
        let e = shorten_route(world.spec(), f64::NAN).expect_err("refused");
        assert_eq!(e.to_string(), "route length = NaN is outside its valid range (0, ∞)");
    }
}
