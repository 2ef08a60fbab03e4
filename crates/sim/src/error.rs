//! The crate's error type.

use segslam_geometry::GeometryError;

/// Errors of the simulators. Each says what was wrong, where, and with which value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A world description that cannot be simulated (degenerate wall, bad obstacle, ...).
    #[error("world `{world}`: {why}")]
    InvalidWorld {
        /// The world's name.
        world: String,
        /// What is wrong, naming the element.
        why: String,
    },
    /// A world file that is not valid JSON for the world format.
    #[error("world JSON: {0}")]
    Json(String),
    /// A world whose route the robot cannot drive: too few waypoints, a leg through a wall or
    /// an obstacle, a waypoint inside an obstacle, or a pass closer than the clearance.
    #[error("world `{world}`: route refused: {why}")]
    RouteRefused {
        /// The world's name.
        world: String,
        /// What is wrong, naming the waypoint or leg, the coordinates and the wall or
        /// obstacle.
        why: String,
    },
    /// An error in a world file, with the file named.
    #[error("world file {file}: {error}")]
    WorldFile {
        /// The file, as the caller names it (usually its path).
        file: String,
        /// What is wrong with it.
        error: Box<SimError>,
    },
    /// No built-in world has this name.
    #[error("no built-in world named `{name}`; the built-in worlds are: {choices}")]
    UnknownWorld {
        /// The requested name.
        name: String,
        /// The valid names, comma separated.
        choices: String,
    },
    /// A configuration value outside its valid range.
    #[error("{what} = {value} is outside its valid range {range}")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// The valid range, in words.
        range: &'static str,
    },
    /// A route (list of waypoints) that cannot be followed.
    #[error("route: {0}")]
    InvalidRoute(String),
    /// The normalised noise sequence of a consistency scenario is shorter than the scenario.
    #[error("normalised noise has {have} steps, the scenario needs {need}")]
    NoiseTooShort {
        /// Steps available.
        have: usize,
        /// Steps needed.
        need: usize,
    },
    /// Not enough data for an analysis of a consistency scenario.
    #[error("{0}")]
    NotEnoughData(&'static str),
    /// An error of the geometry crate.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

/// Checks that `value` is finite and within `[lo, hi]`.
pub(crate) fn check_range(
    what: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    range: &'static str,
) -> Result<(), SimError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SimError::Config { what, value, range })
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(what: &'static str, value: f64) -> Result<(), SimError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimError::Config { what, value, range: "(0, ∞)" })
    }
}
