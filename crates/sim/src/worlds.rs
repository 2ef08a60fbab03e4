//! The built-in worlds, by name: `corridor`, `loop`, `two-loops`, `triangle` and `office`
//! ([`builtin`]), and the generated floors `floor-<n>` ([`floor`]); [`by_name`] takes any of
//! them.
//!
//! Walls are single lines (no thickness), doors are 0.9 m gaps, corridors are 2 m wide, and
//! each world comes with a route that keeps the robot at least 0.3 m
//! ([`ROUTE_CLEARANCE`](crate::world::ROUTE_CLEARANCE)) from every wall and obstacle, on the
//! sampled trajectory ([`World::check_route`]; a test checks every world). The exported JSON
//! files in `fixtures/worlds/` are the five built-in worlds, byte for byte (regenerate with
//! `UPDATE_EXPECT=1 cargo test -p segslam-sim --test worlds`).
//!
//! | name | what | route |
//! |---|---|---|
//! | `corridor` | a 60 m corridor with 7 doors into small rooms | to the far end and back (116 m) |
//! | `loop` | a rectangular building: one 100 m corridor loop (centre line), rooms on both sides | once round and 16 m more (112 m) |
//! | `two-loops` | two 100 m loops sharing a side, as in the paper's Belgioioso experiment | loop A, then loop B through the shared side (232 m) |
//! | `triangle` | a non-orthogonal triangular loop (110 m centre line), as in the paper's Carlos III experiment | once round and 10 m more (120 m) |
//! | `office` | a 20 x 14 m floor: a corridor, 7 rooms, desks, cabinets, pillars and short walls | along the corridor into four rooms and back (61 m) |
//! | `floor-<n>` | generated, `n` from 1 to 64: `n` blocks of 12 m along two parallel corridors joined by cross corridors, 10 rooms per block (28 wall segments, 10 obstacles) | one loop per block, into every room (124 n m) |
//!
//! `floor-<n>` is for measuring how an estimator's cost grows with the size of its map: the
//! map grows linearly with `n` (see `docs/worlds.md` for the features a run maps).

use nalgebra::Vector2;

use crate::world::{Obstacle, WorldSpec};
use crate::{SimError, World};

/// The names of the built-in worlds.
pub const NAMES: [&str; 5] = ["corridor", "loop", "two-loops", "triangle", "office"];

/// Width of every door (m).
pub const DOOR_WIDTH: f64 = 0.9;

/// The built-in world called `name`.
///
/// # Errors
/// [`SimError::UnknownWorld`] listing the valid names.
pub fn builtin(name: &str) -> Result<World, SimError> {
    let spec = match name {
        "corridor" => corridor(),
        "loop" => loop_building(),
        "two-loops" => two_loops(),
        "triangle" => triangle(),
        "office" => office(),
        _ => {
            return Err(SimError::UnknownWorld {
                name: name.to_owned(),
                choices: NAMES.join(", "),
            });
        }
    };
    World::new(spec)
}

/// Largest `n` of [`floor`] (and of the name `floor-<n>`): 64 blocks, a 770 m long floor.
pub const FLOOR_MAX_BLOCKS: usize = 64;

/// Every name [`by_name`] accepts, in words: the built-in names and `floor-<n>`.
#[must_use]
pub fn choices() -> String {
    format!("{}, floor-<n> (n from 1 to {FLOOR_MAX_BLOCKS})", NAMES.join(", "))
}

/// Checks a world name without building the world: one of [`NAMES`] or `floor-<n>` with
/// `1 <= n <= FLOOR_MAX_BLOCKS` (written without a sign or leading zeros).
///
/// # Errors
/// [`SimError::UnknownWorld`] listing the choices ([`choices`]).
pub fn check_name(name: &str) -> Result<(), SimError> {
    floor_blocks(name).map(|_| ())
}

/// `Some(n)` for `floor-<n>`, `None` for a built-in name.
fn floor_blocks(name: &str) -> Result<Option<usize>, SimError> {
    let unknown = || SimError::UnknownWorld { name: name.to_owned(), choices: choices() };
    if NAMES.contains(&name) {
        return Ok(None);
    }
    let digits = name.strip_prefix("floor-").ok_or_else(unknown)?;
    if digits.is_empty() || digits.starts_with('0') || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return Err(unknown());
    }
    match digits.parse::<usize>() {
        Ok(n) if (1..=FLOOR_MAX_BLOCKS).contains(&n) => Ok(Some(n)),
        _ => Err(unknown()),
    }
}

/// The world called `name`: a built-in one ([`builtin`]) or `floor-<n>` ([`floor`]).
///
/// # Errors
/// [`SimError::UnknownWorld`] listing the choices ([`choices`]) for any other name.
pub fn by_name(name: &str) -> Result<World, SimError> {
    match floor_blocks(name)? {
        Some(n) => floor(n),
        None => builtin(name),
    }
}

/// Every built-in world, in [`NAMES`] order.
///
/// # Errors
/// Never for the shipped worlds (a test builds them all); the error is that of
/// [`World::new`].
pub fn all() -> Result<Vec<World>, SimError> {
    NAMES.iter().map(|n| builtin(n)).collect()
}

type P = Vector2<f64>;

fn p(x: f64, y: f64) -> P {
    Vector2::new(x, y)
}

fn arr(v: P) -> [f64; 2] {
    [v.x, v.y]
}

/// Which side of a wall (walking from its first point to its second) a room is on.
#[derive(Clone, Copy)]
pub(crate) enum Side {
    Right,
    Left,
}

/// A room off a wall: centred at `t` metres from the wall's first point, `width` along the
/// wall, `depth` away from it, entered through a door at its centre.
#[derive(Clone, Copy)]
pub(crate) struct Room {
    pub(crate) edge: usize,
    pub(crate) t: f64,
    pub(crate) width: f64,
    pub(crate) depth: f64,
}

pub(crate) fn room(edge: usize, t: f64, width: f64, depth: f64) -> Room {
    Room { edge, t, width, depth }
}

#[derive(Default)]
pub(crate) struct Builder {
    pub(crate) walls: Vec<Vec<[f64; 2]>>,
    pub(crate) obstacles: Vec<Obstacle>,
}

impl Builder {
    fn wall(&mut self, a: P, b: P) {
        self.walls.push(vec![arr(a), arr(b)]);
    }

    /// The wall from `a` to `b` with doors centred at `doors` metres from `a`.
    fn wall_with_doors(&mut self, a: P, b: P, doors: &[f64]) {
        let length = (b - a).norm();
        let dir = (b - a) / length;
        let mut doors = doors.to_vec();
        doors.sort_by(f64::total_cmp);
        let mut t = 0.0;
        for c in doors {
            let end = c - 0.5 * DOOR_WIDTH;
            if end - t > 1e-6 {
                self.wall(a + dir * t, a + dir * end);
            }
            t = c + 0.5 * DOOR_WIDTH;
        }
        if length - t > 1e-6 {
            self.wall(a + dir * t, b);
        }
    }

    /// A closed ring of walls through `vertices` (counter-clockwise), with rooms on `side`.
    pub(crate) fn ring(&mut self, vertices: &[P], rooms: &[Room], side: Side) {
        let n = vertices.len();
        for e in 0..n {
            let (a, b) = (vertices[e], vertices[(e + 1) % n]);
            let here: Vec<&Room> = rooms.iter().filter(|r| r.edge == e).collect();
            let doors: Vec<f64> = here.iter().map(|r| r.t).collect();
            self.wall_with_doors(a, b, &doors);
            let dir = (b - a).normalize();
            let normal = match side {
                Side::Right => p(dir.y, -dir.x),
                Side::Left => p(-dir.y, dir.x),
            };
            for r in here {
                let p0 = a + dir * (r.t - 0.5 * r.width);
                let p1 = a + dir * (r.t + 0.5 * r.width);
                let q0 = p0 + normal * r.depth;
                let q1 = p1 + normal * r.depth;
                self.walls.push(vec![arr(p0), arr(q0), arr(q1), arr(p1)]);
            }
        }
    }

    fn desk(&mut self, c: P, size: (f64, f64), angle: f64) {
        self.obstacles.push(Obstacle::Box { center: arr(c), size: [size.0, size.1], angle });
    }

    fn pillar(&mut self, c: P, radius: f64) {
        self.obstacles.push(Obstacle::Pillar { center: arr(c), radius, sides: 16 });
    }

    pub(crate) fn finish(self, name: &str, description: &str, route: &[P]) -> WorldSpec {
        WorldSpec {
            name: name.into(),
            description: description.into(),
            walls: self.walls,
            obstacles: self.obstacles,
            route: route.iter().map(|v| arr(*v)).collect(),
        }
    }
}

/// The polygon `vertices` (counter-clockwise) with every edge moved `d` metres to its left
/// (inwards); negative `d` moves outwards. Vertices are the meeting points of the moved edges.
pub(crate) fn offset_polygon(vertices: &[P], d: f64) -> Vec<P> {
    let n = vertices.len();
    let line = |e: usize| {
        let (a, b) = (vertices[e], vertices[(e + 1) % n]);
        let dir = (b - a).normalize();
        (a + p(-dir.y, dir.x) * d, dir)
    };
    (0..n)
        .map(|i| {
            let (q1, u1) = line((i + n - 1) % n);
            let (q2, u2) = line(i);
            // q1 + s u1 = q2 + t u2; solve for s with the 2D cross product.
            let cross = u1.x * u2.y - u1.y * u2.x;
            let w = q2 - q1;
            let s = (w.x * u2.y - w.y * u2.x) / cross;
            q1 + u1 * s
        })
        .collect()
}

fn corridor() -> WorldSpec {
    let mut b = Builder::default();
    let ring = [p(0.0, -1.0), p(60.0, -1.0), p(60.0, 1.0), p(0.0, 1.0)];
    // South rooms at x = 10, 26, 42; north rooms at x = 50, 34, 18, 6 (t = 60 − x).
    let rooms = [
        room(0, 10.0, 4.0, 3.0),
        room(0, 26.0, 4.0, 3.0),
        room(0, 42.0, 4.0, 3.0),
        room(2, 10.0, 4.0, 3.0),
        room(2, 26.0, 4.0, 3.0),
        room(2, 42.0, 4.0, 3.0),
        room(2, 54.0, 4.0, 3.0),
    ];
    b.ring(&ring, &rooms, Side::Right);
    b.desk(p(26.0, -3.2), (1.2, 0.6), 0.0);
    b.desk(p(35.2, 3.0), (0.6, 1.2), 0.0);
    b.pillar(p(42.0, -2.5), 0.25);
    b.finish(
        "corridor",
        "a 60 m corridor, 2 m wide, with 7 doors into small rooms",
        &[p(1.0, 0.0), p(59.0, 0.0), p(1.0, 0.0)],
    )
}

fn loop_building() -> WorldSpec {
    let mut b = Builder::default();
    let outer = [p(-1.0, -1.0), p(29.0, -1.0), p(29.0, 23.0), p(-1.0, 23.0)];
    let outer_rooms = [
        room(0, 7.5, 6.0, 4.0),
        room(0, 22.5, 6.0, 4.0),
        room(1, 12.0, 5.0, 4.0),
        room(2, 15.0, 6.0, 4.0),
        room(3, 17.0, 5.0, 3.0),
    ];
    b.ring(&outer, &outer_rooms, Side::Right);
    let inner = [p(1.0, 1.0), p(27.0, 1.0), p(27.0, 21.0), p(1.0, 21.0)];
    let inner_rooms = [room(0, 6.0, 6.0, 5.0), room(1, 13.0, 5.0, 4.0), room(2, 13.0, 6.0, 5.0)];
    b.ring(&inner, &inner_rooms, Side::Left);
    b.desk(p(6.5, -4.2), (1.6, 0.8), 0.0);
    b.desk(p(31.5, 11.0), (0.8, 1.6), 0.2);
    b.pillar(p(9.0, 4.5), 0.25);
    b.desk(p(14.0, 19.5), (1.2, 0.6), 0.0);
    b.finish(
        "loop",
        "a rectangular building: one 100 m corridor loop (centre line 28 x 22 m), rooms off it",
        &[p(4.0, 0.0), p(28.0, 0.0), p(28.0, 22.0), p(0.0, 22.0), p(0.0, 0.0), p(16.0, 0.0)],
    )
}

fn two_loops() -> WorldSpec {
    let mut b = Builder::default();
    let outer = [p(-1.0, -1.0), p(57.0, -1.0), p(57.0, 23.0), p(-1.0, 23.0)];
    let outer_rooms = [
        room(0, 12.0, 6.0, 4.0),
        room(0, 44.0, 6.0, 4.0),
        room(1, 12.0, 5.0, 4.0),
        room(2, 20.0, 6.0, 4.0),
        room(2, 37.0, 6.0, 4.0),
        room(3, 12.0, 5.0, 3.0),
    ];
    b.ring(&outer, &outer_rooms, Side::Right);
    let a = [p(1.0, 1.0), p(27.0, 1.0), p(27.0, 21.0), p(1.0, 21.0)];
    b.ring(&a, &[room(0, 6.0, 6.0, 5.0), room(2, 13.0, 6.0, 5.0)], Side::Left);
    let c = [p(29.0, 1.0), p(55.0, 1.0), p(55.0, 21.0), p(29.0, 21.0)];
    b.ring(
        &c,
        &[room(0, 18.0, 6.0, 5.0), room(2, 15.0, 6.0, 5.0), room(3, 10.0, 5.0, 4.0)],
        Side::Left,
    );
    b.desk(p(11.0, -4.2), (1.6, 0.8), 0.0);
    b.pillar(p(43.0, -2.5), 0.25);
    b.desk(p(31.5, 11.0), (0.6, 1.4), 0.0);
    b.finish(
        "two-loops",
        "two 100 m corridor loops sharing a side, like the paper's Belgioioso experiment",
        &[
            p(4.0, 0.0),
            p(28.0, 0.0),
            p(28.0, 22.0),
            p(0.0, 22.0),
            p(0.0, 0.0),
            p(56.0, 0.0),
            p(56.0, 22.0),
            p(28.0, 22.0),
            p(28.0, 0.0),
            p(36.0, 0.0),
        ],
    )
}

fn triangle() -> WorldSpec {
    let mut b = Builder::default();
    let centre = [p(0.0, 0.0), p(40.0, 0.0), p(14.0, 28.0)];
    let outer = offset_polygon(&centre, -1.0);
    let outer_rooms = [
        room(0, 13.0, 6.0, 4.0),
        room(0, 31.0, 6.0, 4.0),
        room(1, 17.0, 6.0, 4.0),
        room(2, 14.0, 5.0, 3.0),
    ];
    b.ring(&outer, &outer_rooms, Side::Right);
    let inner = offset_polygon(&centre, 1.0);
    b.ring(&inner, &[room(0, 10.0, 6.0, 4.0), room(1, 12.0, 5.0, 3.0)], Side::Left);
    b.desk(p(12.0, -4.2), (1.6, 0.8), 0.0);
    b.pillar(p(30.0, -3.0), 0.25);
    b.finish(
        "triangle",
        "a non-orthogonal triangular corridor loop (110 m centre line), like the paper's \
         Carlos III experiment",
        &[p(5.0, 0.0), p(40.0, 0.0), p(14.0, 28.0), p(0.0, 0.0), p(15.0, 0.0)],
    )
}

fn office() -> WorldSpec {
    let mut b = Builder::default();
    b.ring(&[p(0.0, 0.0), p(20.0, 0.0), p(20.0, 14.0), p(0.0, 14.0)], &[], Side::Right);
    // The corridor: y from 6 to 8, doors into 3 rooms to the south and 4 to the north.
    b.wall_with_doors(p(0.0, 6.0), p(20.0, 6.0), &[3.5, 10.0, 16.5]);
    b.wall_with_doors(p(0.0, 8.0), p(20.0, 8.0), &[2.5, 7.5, 12.5, 17.5]);
    for x in [7.0, 13.0] {
        b.wall(p(x, 0.0), p(x, 6.0));
    }
    for x in [5.0, 10.0, 15.0] {
        b.wall(p(x, 8.0), p(x, 14.0));
    }
    // Short walls: partitions and stubs.
    b.wall(p(10.0, 0.0), p(10.0, 2.2));
    b.wall(p(20.0, 4.5), p(19.2, 4.5));
    b.wall(p(0.0, 11.0), p(1.2, 11.0));
    b.wall(p(15.0, 11.0), p(16.0, 11.0));
    // South rooms.
    b.desk(p(1.5, 1.0), (1.6, 0.8), 0.0);
    b.desk(p(5.8, 0.4), (1.2, 0.5), 0.0);
    b.pillar(p(4.5, 3.5), 0.25);
    b.desk(p(8.5, 3.5), (1.6, 0.8), 0.3);
    b.desk(p(12.2, 1.0), (0.8, 0.8), 0.0);
    b.desk(p(14.0, 0.5), (1.2, 0.5), 0.0);
    b.desk(p(18.3, 1.6), (1.6, 0.8), 0.5);
    b.pillar(p(14.5, 4.2), 0.2);
    // North rooms.
    b.desk(p(3.5, 13.0), (1.6, 0.8), 0.0);
    b.desk(p(6.2, 12.8), (1.6, 0.8), 0.0);
    b.pillar(p(9.0, 12.5), 0.25);
    b.desk(p(12.5, 11.5), (1.2, 1.2), std::f64::consts::FRAC_PI_4);
    b.desk(p(19.2, 9.5), (0.6, 1.2), 0.0);
    b.desk(p(16.0, 13.2), (1.6, 0.8), 0.0);
    b.finish(
        "office",
        "a 20 x 14 m office floor: a corridor, 7 rooms, desks, cabinets, pillars, short walls",
        &[
            p(1.0, 7.0),
            p(7.5, 7.0),
            p(7.5, 11.0),
            p(7.5, 7.0),
            p(16.5, 7.0),
            p(16.5, 3.0),
            p(16.5, 7.0),
            p(12.5, 7.0),
            p(12.5, 9.6),
            p(12.5, 7.0),
            p(3.5, 7.0),
            p(3.5, 2.5),
            p(3.5, 7.0),
            p(1.0, 7.0),
        ],
    )
}

/// Length of one block of [`floor`] along the corridors (m).
const FLOOR_BLOCK: f64 = 12.0;
/// Distance between the centre lines of [`floor`]'s two long corridors (m).
const FLOOR_SPAN: f64 = 12.0;

/// A generated office floor of `n` blocks, named `floor-<n>`, for measuring how an estimator's
/// cost grows with the map.
///
/// Two long 2 m corridors (centre lines `y = 0` and `y = 12`, from `x = 0` to `x = 12 n`) are
/// joined by `n + 1` cross corridors (centre lines `x = 12 k`). Each block has three 4 x 4 m
/// rooms off each long corridor on the outside, and a 10 x 10 m core between the corridors
/// split into four 5 x 5 m rooms, two opening on each corridor; every room has a 0.9 m door
/// and a desk, a cabinet or a pillar: 28 wall segments and 10 obstacles per block.
///
/// The route drives one loop per block: east along the south corridor into its five rooms,
/// north up the next cross corridor, west along the north corridor into its five rooms, south
/// down the block's first cross corridor and east again along the south corridor (closing the
/// loop) into the next block: 124 m per block, keeping 0.3 m from every wall.
///
/// # Errors
/// [`SimError::Config`] for `n` outside `1..=FLOOR_MAX_BLOCKS`.
pub fn floor(n: usize) -> Result<World, SimError> {
    if !(1..=FLOOR_MAX_BLOCKS).contains(&n) {
        return Err(SimError::Config {
            what: "floor blocks",
            value: n as f64,
            range: "1 to FLOOR_MAX_BLOCKS (64)",
        });
    }
    World::new(floor_spec(n))
}

fn floor_spec(n: usize) -> WorldSpec {
    let (block, span) = (FLOOR_BLOCK, FLOOR_SPAN);
    let length = block * n as f64;
    let mut b = Builder::default();
    // Outer rooms: 4 m wide, doors at their centres, 2, 6, 10 m into each block.
    let rooms = 3 * n;
    let doors: Vec<f64> = (0..rooms).map(|i| 4.0 * i as f64 + 2.0 + 1.0).collect();
    // The two long corridors' outer walls, the rooms behind them, and the end walls.
    for (wall_y, back_y) in [(-1.0, -5.0), (span + 1.0, span + 5.0)] {
        b.wall_with_doors(p(-1.0, wall_y), p(length + 1.0, wall_y), &doors);
        for i in 0..rooms {
            let x = 4.0 * i as f64;
            b.walls.push(vec![arr(p(x, wall_y)), arr(p(x, back_y)), arr(p(x + 4.0, back_y))]);
        }
        b.wall(p(length, back_y), p(length, wall_y));
    }
    b.wall(p(-1.0, -1.0), p(-1.0, span + 1.0));
    b.wall(p(length + 1.0, -1.0), p(length + 1.0, span + 1.0));
    for k in 0..n {
        let x0 = block * k as f64;
        // The core: four rooms, doors at 3.5 and 8.5 m into the block on both corridors.
        b.wall_with_doors(p(x0 + 1.0, 1.0), p(x0 + 11.0, 1.0), &[2.5, 7.5]);
        b.wall(p(x0 + 11.0, 1.0), p(x0 + 11.0, span - 1.0));
        b.wall_with_doors(p(x0 + 11.0, span - 1.0), p(x0 + 1.0, span - 1.0), &[2.5, 7.5]);
        b.wall(p(x0 + 1.0, span - 1.0), p(x0 + 1.0, 1.0));
        b.wall(p(x0 + 1.0, 0.5 * span), p(x0 + 11.0, 0.5 * span));
        b.wall(p(x0 + 6.0, 1.0), p(x0 + 6.0, span - 1.0));
        // Furniture, away from the route (which goes to each room's centre).
        for j in 0..3 {
            let x = x0 + 4.0 * j as f64;
            if (3 * k + j) % 2 == 0 {
                b.desk(p(x + 0.9, -4.4), (1.2, 0.6), 0.0);
                b.desk(p(x + 3.6, span + 3.0), (0.4, 1.2), 0.0);
            } else {
                b.desk(p(x + 3.6, -3.0), (0.4, 1.2), 0.0);
                b.desk(p(x + 0.9, span + 4.4), (1.2, 0.6), 0.0);
            }
        }
        b.pillar(p(x0 + 5.0, 5.0), 0.25);
        b.desk(p(x0 + 9.5, 4.8), (1.6, 0.8), 0.3);
        b.desk(p(x0 + 2.5, 7.3), (1.6, 0.8), 0.0);
        b.pillar(p(x0 + 7.5, 9.8), 0.2);
    }
    let mut route = vec![p(0.0, 0.0)];
    for k in 0..n {
        let x0 = block * k as f64;
        // South corridor, eastwards: outer rooms (south, centre 2 m in) and core rooms (north).
        for (dx, y) in [(2.0, -3.0), (3.5, 3.5), (6.0, -3.0), (8.5, 3.5), (10.0, -3.0)] {
            route.extend([p(x0 + dx, 0.0), p(x0 + dx, y), p(x0 + dx, 0.0)]);
        }
        route.extend([p(x0 + block, 0.0), p(x0 + block, span)]);
        // North corridor, westwards.
        for (dx, y) in [(10.0, 15.0), (8.5, 8.5), (6.0, 15.0), (3.5, 8.5), (2.0, 15.0)] {
            route.extend([p(x0 + dx, span), p(x0 + dx, y), p(x0 + dx, span)]);
        }
        // Down the block's first cross corridor; the next block's first leg drives east over
        // the south corridor again, closing the loop.
        route.extend([p(x0, span), p(x0, 0.0)]);
    }
    route.push(p(length, 0.0));
    b.finish(
        &format!("floor-{n}"),
        &format!(
            "a generated office floor of {n} block(s), {length} x {span} m between corridor \
             centre lines: two corridors, {} cross corridors, {} rooms",
            n + 1,
            10 * n
        ),
        &route,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_the_choices() {
        let e = builtin("castle").expect_err("unknown");
        assert_eq!(
            e.to_string(),
            "no built-in world named `castle`; the built-in worlds are: corridor, loop, \
             two-loops, triangle, office"
        );
    }

    #[test]
    fn offset_of_a_square() {
        let sq = [p(0.0, 0.0), p(2.0, 0.0), p(2.0, 2.0), p(0.0, 2.0)];
        let inner = offset_polygon(&sq, 0.5);
        assert!((inner[0] - p(0.5, 0.5)).norm() < 1e-12);
        assert!((inner[2] - p(1.5, 1.5)).norm() < 1e-12);
        let outer = offset_polygon(&sq, -1.0);
        assert!((outer[1] - p(3.0, -1.0)).norm() < 1e-12);
    }
}
