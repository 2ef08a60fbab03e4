//! The ROS 2 messages segslam reads, decoded from CDR field by field as their definitions
//! give them (`sensor_msgs/msg/LaserScan`, `nav_msgs/msg/Odometry`, `tf2_msgs/msg/TFMessage`,
//! `geometry_msgs/msg/PoseStamped`, `geometry_msgs/msg/PoseWithCovarianceStamped`).

use super::cdr::{CdrError, CdrReader};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0 ≤ nanosec < 10⁹`.
    pub nanosec: u32,
}

impl Time {
    /// The time in nanoseconds.
    #[must_use]
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// The time in seconds: the `f64` nearest `sec.nanosec` (through its decimal digits, so
    /// that a CARMEN time of microseconds written into a bag reads back bit for bit).
    #[must_use]
    pub fn seconds(&self) -> f64 {
        let (sign, nanos) = (if self.nanos() < 0 { "-" } else { "" }, self.nanos().unsigned_abs());
        let text = format!("{sign}{}.{:09}", nanos / 1_000_000_000, nanos % 1_000_000_000);
        text.parse().unwrap_or(f64::NAN)
    }

    /// The stamp nearest `t` seconds (rounded to the nanosecond; through the shortest
    /// decimal digits of `t`, so that [`Time::seconds`] gives `t` back whenever `t` has at
    /// most nine decimals); `None` outside the range of a ROS 2 stamp or for a non-finite `t`.
    #[must_use]
    pub fn from_seconds(t: f64) -> Option<Self> {
        if !t.is_finite() || t < f64::from(i32::MIN) || t >= f64::from(i32::MAX) {
            return None;
        }
        // Decimal arithmetic on the shortest digits that give t back (Display never uses an
        // exponent): nine decimals kept, rounded by the tenth.
        let text = format!("{}", t.abs());
        let (whole, frac) = text.split_once('.').unwrap_or((&text, ""));
        let whole: i64 = whole.parse().ok()?;
        let digits: Vec<i64> = frac
            .bytes()
            .map(|b| i64::from(b.wrapping_sub(b'0')))
            .chain(std::iter::repeat(0))
            .take(10)
            .collect();
        let ns = digits[..9].iter().fold(0, |acc, d| acc * 10 + d) + i64::from(digits[9] >= 5);
        let mut total = whole * 1_000_000_000 + ns;
        if t < 0.0 {
            total = -total;
        }
        let sec = i32::try_from(total.div_euclid(1_000_000_000)).ok()?;
        let nanosec = u32::try_from(total.rem_euclid(1_000_000_000)).ok()?;
        Some(Self { sec, nanosec })
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserScanMsg {
    /// Stamp (the first beam's time) and the laser's frame.
    pub header: Header,
    /// The first beam's angle (rad).
    pub angle_min: f32,
    /// The last beam's angle (rad).
    pub angle_max: f32,
    /// Between beams (rad).
    pub angle_increment: f32,
    /// Between measurements (s).
    pub time_increment: f32,
    /// Between scans (s).
    pub scan_time: f32,
    /// Smallest valid range (m).
    pub range_min: f32,
    /// Largest valid range (m).
    pub range_max: f32,
    /// Ranges (m); NaN and infinities mean no return (REP 117).
    pub ranges: Vec<f32>,
    /// Intensities, empty when the laser gives none.
    pub intensities: Vec<f32>,
}

/// A 3D rigid transform: `geometry_msgs/msg/Transform` or a `Pose`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform3 {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation as a quaternion `[x, y, z, w]`.
    pub rotation: [f64; 4],
}

impl Transform3 {
    /// The yaw of the rotation (rad, the quaternion normalised first), `None` for a zero or
    /// non-finite quaternion.
    #[must_use]
    pub fn yaw(&self) -> Option<f64> {
        crate::tum::quaternion_to_yaw(self.rotation)
    }
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStampedMsg {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// `parent -> child`.
    pub transform: Transform3,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryMsg {
    /// Stamp and the odometry frame (`odom`).
    pub header: Header,
    /// The robot's frame (`base_link`).
    pub child_frame_id: String,
    /// The pose of the child in the header's frame.
    pub pose: Transform3,
    /// Its covariance (row-major 6x6: x, y, z, roll, pitch, yaw).
    pub pose_covariance: [f64; 36],
    /// Linear velocity (m/s) in the child frame.
    pub linear: [f64; 3],
    /// Angular velocity (rad/s) in the child frame.
    pub angular: [f64; 3],
    /// The twist's covariance.
    pub twist_covariance: [f64; 36],
}

/// `geometry_msgs/msg/PoseStamped` or `PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStampedMsg {
    /// Stamp and frame.
    pub header: Header,
    /// The pose.
    pub pose: Transform3,
    /// The covariance of a `PoseWithCovarianceStamped` (row-major 6x6; boxed: large).
    pub covariance: Option<Box<[f64; 36]>>,
}

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, PartialEq)]
pub struct PathMsg {
    /// Stamp and frame.
    pub header: Header,
    /// The poses (`geometry_msgs/msg/PoseStamped`, their `covariance` is `None`).
    pub poses: Vec<PoseStampedMsg>,
}

/// `visualization_msgs/msg/Marker`: the fields segslam writes and reads; the texture, UV,
/// mesh fields are written empty and, when read, checked but not kept.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerMsg {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// `ARROW = 0`, `CUBE = 1`, …, `LINE_STRIP = 4`, `LINE_LIST = 5`, …
    pub marker_type: i32,
    /// `ADD = 0`, `DELETE = 2`, `DELETEALL = 3`.
    pub action: i32,
    /// The marker's pose.
    pub pose: Transform3,
    /// Scale (for lines, `x` is the width).
    pub scale: [f64; 3],
    /// Colour `[r, g, b, a]` in 0..1.
    pub color: [f32; 4],
    /// How long the marker lasts (`builtin_interfaces/msg/Duration`; zero: forever).
    pub lifetime: Time,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Points (lines, lists).
    pub points: Vec<[f64; 3]>,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<[f32; 4]>,
    /// Text (`TEXT_VIEW_FACING`).
    pub text: String,
}

impl MarkerMsg {
    /// `LINE_LIST`.
    pub const LINE_LIST: i32 = 5;
    /// `ADD`.
    pub const ADD: i32 = 0;
    /// `DELETEALL`.
    pub const DELETEALL: i32 = 3;
}

/// One decoded message.
#[derive(Debug, Clone, PartialEq)]
pub enum Ros2Message {
    /// `sensor_msgs/msg/LaserScan`.
    LaserScan(LaserScanMsg),
    /// `nav_msgs/msg/Odometry` (boxed: its covariances make it large).
    Odometry(Box<OdometryMsg>),
    /// `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`).
    Tf(Vec<TransformStampedMsg>),
    /// `geometry_msgs/msg/PoseStamped` or `PoseWithCovarianceStamped`.
    Pose(PoseStampedMsg),
    /// `nav_msgs/msg/Path`.
    Path(PathMsg),
    /// `visualization_msgs/msg/MarkerArray`.
    Markers(Vec<MarkerMsg>),
}

/// The message types [`decode`] reads.
pub const KNOWN_TYPES: [&str; 7] = [
    "sensor_msgs/msg/LaserScan",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Path",
    "visualization_msgs/msg/MarkerArray",
];

/// Decodes a CDR message of type `msgtype` (`pkg/msg/Name`): `Ok(None)` for a type segslam
/// does not read.
///
/// # Errors
/// A message that does not decode as its type ([`CdrError`] with the byte and the field), or
/// one with bytes left over after its last field beyond CDR's trailing padding.
pub fn decode(msgtype: &str, data: &[u8]) -> Result<Option<Ros2Message>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let msg = match msgtype {
        "sensor_msgs/msg/LaserScan" => Ros2Message::LaserScan(laser_scan(&mut r)?),
        "nav_msgs/msg/Odometry" => Ros2Message::Odometry(Box::new(odometry(&mut r)?)),
        "tf2_msgs/msg/TFMessage" => {
            // A TransformStamped takes at least 4 + 4 + 4 + 4 + 56 bytes.
            Ros2Message::Tf(r.sequence("transforms", 72, transform_stamped)?)
        }
        "geometry_msgs/msg/PoseStamped" => {
            let header = header(&mut r)?;
            Ros2Message::Pose(PoseStampedMsg {
                header,
                pose: pose(&mut r, "pose")?,
                covariance: None,
            })
        }
        "geometry_msgs/msg/PoseWithCovarianceStamped" => {
            let header = header(&mut r)?;
            let pose = pose(&mut r, "pose.pose")?;
            let covariance = Some(Box::new(r.f64_array::<36>("pose.covariance")?));
            Ros2Message::Pose(PoseStampedMsg { header, pose, covariance })
        }
        "nav_msgs/msg/Path" => {
            let path_header = header(&mut r)?;
            // A PoseStamped takes at least 4 + 4 + 4 + 56 bytes.
            let poses = r.sequence("poses", 68, |r| {
                let header = header_of(r, "poses.header")?;
                Ok(PoseStampedMsg { header, pose: pose(r, "poses.pose")?, covariance: None })
            })?;
            Ros2Message::Path(PathMsg { header: path_header, poses })
        }
        "visualization_msgs/msg/MarkerArray" => {
            // A Marker takes well over 100 bytes.
            Ros2Message::Markers(r.sequence("markers", 100, marker)?)
        }
        _ => return Ok(None),
    };
    // Writers pad a message to a multiple of 4 (some to 8): more is not this type.
    if r.remaining() >= 8 {
        return Err(CdrError {
            offset: r.offset(),
            field: "(end)".into(),
            why: format!("{} bytes left after the last field of {msgtype}", r.remaining()),
        });
    }
    Ok(Some(msg))
}

fn time(r: &mut CdrReader<'_>, field: &str) -> Result<Time, CdrError> {
    let sec = r.i32(field)?;
    let nanosec = r.u32(field)?;
    if nanosec >= 1_000_000_000 {
        return Err(CdrError {
            offset: r.offset() - 4,
            field: field.into(),
            why: format!("nanosec = {nanosec}: expected below 10^9"),
        });
    }
    Ok(Time { sec, nanosec })
}

fn header(r: &mut CdrReader<'_>) -> Result<Header, CdrError> {
    let stamp = time(r, "header.stamp")?;
    let frame_id = r.string("header.frame_id")?;
    Ok(Header { stamp, frame_id })
}

fn vector3(r: &mut CdrReader<'_>, field: &str) -> Result<[f64; 3], CdrError> {
    r.f64_array::<3>(field)
}

fn pose(r: &mut CdrReader<'_>, field: &str) -> Result<Transform3, CdrError> {
    let translation = vector3(r, &format!("{field}.position"))?;
    let rotation = r.f64_array::<4>(&format!("{field}.orientation"))?;
    Ok(Transform3 { translation, rotation })
}

fn transform_stamped(r: &mut CdrReader<'_>) -> Result<TransformStampedMsg, CdrError> {
    let header = header(r)?;
    let child_frame_id = r.string("child_frame_id")?;
    let translation = vector3(r, "transform.translation")?;
    let rotation = r.f64_array::<4>("transform.rotation")?;
    Ok(TransformStampedMsg {
        header,
        child_frame_id,
        transform: Transform3 { translation, rotation },
    })
}

fn laser_scan(r: &mut CdrReader<'_>) -> Result<LaserScanMsg, CdrError> {
    Ok(LaserScanMsg {
        header: header(r)?,
        angle_min: r.f32("angle_min")?,
        angle_max: r.f32("angle_max")?,
        angle_increment: r.f32("angle_increment")?,
        time_increment: r.f32("time_increment")?,
        scan_time: r.f32("scan_time")?,
        range_min: r.f32("range_min")?,
        range_max: r.f32("range_max")?,
        ranges: r.f32_sequence("ranges")?,
        intensities: r.f32_sequence("intensities")?,
    })
}

fn odometry(r: &mut CdrReader<'_>) -> Result<OdometryMsg, CdrError> {
    let header = header(r)?;
    let child_frame_id = r.string("child_frame_id")?;
    let pose = pose(r, "pose.pose")?;
    let pose_covariance = r.f64_array::<36>("pose.covariance")?;
    let linear = vector3(r, "twist.twist.linear")?;
    let angular = vector3(r, "twist.twist.angular")?;
    let twist_covariance = r.f64_array::<36>("twist.covariance")?;
    Ok(OdometryMsg {
        header,
        child_frame_id,
        pose,
        pose_covariance,
        linear,
        angular,
        twist_covariance,
    })
}

fn rgba(r: &mut CdrReader<'_>, field: &str) -> Result<[f32; 4], CdrError> {
    Ok([r.f32(field)?, r.f32(field)?, r.f32(field)?, r.f32(field)?])
}

fn marker(r: &mut CdrReader<'_>) -> Result<MarkerMsg, CdrError> {
    let header = header(r)?;
    let ns = r.string("ns")?;
    let id = r.i32("id")?;
    let marker_type = r.i32("type")?;
    let action = r.i32("action")?;
    let pose = pose(r, "pose")?;
    let scale = vector3(r, "scale")?;
    let color = rgba(r, "color")?;
    let lifetime = Time { sec: r.i32("lifetime")?, nanosec: r.u32("lifetime")? };
    let frame_locked = r.bool("frame_locked")?;
    let points = r.sequence("points", 24, |r| vector3(r, "points"))?;
    let colors = r.sequence("colors", 16, |r| rgba(r, "colors"))?;
    r.string("texture_resource")?;
    header_of(r, "texture.header")?;
    r.string("texture.format")?;
    r.u8_sequence("texture.data")?;
    r.sequence("uv_coordinates", 8, |r| Ok((r.f32("uv_coordinates")?, r.f32("uv_coordinates")?)))?;
    let text = r.string("text")?;
    r.string("mesh_resource")?;
    r.string("mesh_file.filename")?;
    r.u8_sequence("mesh_file.data")?;
    let _ = r.bool("mesh_use_embedded_materials")?;
    Ok(MarkerMsg {
        header,
        ns,
        id,
        marker_type,
        action,
        pose,
        scale,
        color,
        lifetime,
        frame_locked,
        points,
        colors,
        text,
    })
}

fn header_of(r: &mut CdrReader<'_>, field: &str) -> Result<Header, CdrError> {
    let stamp = time(r, &format!("{field}.stamp"))?;
    let frame_id = r.string(&format!("{field}.frame_id"))?;
    Ok(Header { stamp, frame_id })
}
