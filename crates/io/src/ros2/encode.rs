//! The ROS 2 messages segslam writes, encoded to CDR field by field in the order of their
//! definitions, and those definitions as `ros2msg` text (what an MCAP schema of a ROS 2 bag
//! holds: the message's fields, then each type it uses after a line of 80 `=` and
//! `MSG: pkg/Type`, as `rosbag2_storage_mcap` writes them). [`super::msgs::decode`] reads
//! every message written here.

use super::cdr::{CdrWriter, Endianness};
use super::msgs::{
    Header, LaserScanMsg, MarkerMsg, OdometryMsg, PathMsg, PoseStampedMsg, Ros2Message, Time,
    Transform3, TransformStampedMsg,
};

const SEP: &str =
    "================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const DURATION: &str = "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const POSE: &str =
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const POSE_STAMPED: &str =
    "MSG: geometry_msgs/PoseStamped\nstd_msgs/Header header\ngeometry_msgs/Pose pose\n";
const POSE_WITH_COVARIANCE: &str =
    "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n";
const TWIST: &str =
    "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n";
const TWIST_WITH_COVARIANCE: &str =
    "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance\n";
const TRANSFORM: &str = "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n\
                         geometry_msgs/Quaternion rotation\n";
const TRANSFORM_STAMPED: &str = "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\n\
                                 string child_frame_id\ngeometry_msgs/Transform transform\n";
const COLOR: &str = "MSG: std_msgs/ColorRGBA\nfloat32 r\nfloat32 g\nfloat32 b\nfloat32 a\n";
const COMPRESSED_IMAGE: &str =
    "MSG: sensor_msgs/CompressedImage\nstd_msgs/Header header\nstring format\nuint8[] data\n";
const UV: &str = "MSG: visualization_msgs/UVCoordinate\nfloat32 u\nfloat32 v\n";
const MESH_FILE: &str = "MSG: visualization_msgs/MeshFile\nstring filename\nuint8[] data\n";
const MARKER: &str = "MSG: visualization_msgs/Marker\n\
int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n\
int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\n\
int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n\
std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n\
visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n\
visualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials\n";

/// The top-level fields of each type written, and the types it depends on.
fn parts(msgtype: &str) -> Option<(&'static str, Vec<&'static str>)> {
    Some(match msgtype {
        "sensor_msgs/msg/LaserScan" => (
            "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\n\
             float32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\n\
             float32[] ranges\nfloat32[] intensities\n",
            vec![HEADER, TIME],
        ),
        "nav_msgs/msg/Odometry" => (
            "std_msgs/Header header\nstring child_frame_id\n\
             geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            vec![
                HEADER,
                TIME,
                POSE_WITH_COVARIANCE,
                POSE,
                POINT,
                QUATERNION,
                TWIST_WITH_COVARIANCE,
                TWIST,
                VECTOR3,
            ],
        ),
        "tf2_msgs/msg/TFMessage" => (
            "geometry_msgs/TransformStamped[] transforms\n",
            vec![TRANSFORM_STAMPED, HEADER, TIME, TRANSFORM, VECTOR3, QUATERNION],
        ),
        "geometry_msgs/msg/PoseStamped" => (
            "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
            vec![HEADER, TIME, POSE, POINT, QUATERNION],
        ),
        "geometry_msgs/msg/PoseWithCovarianceStamped" => (
            "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
            vec![HEADER, TIME, POSE_WITH_COVARIANCE, POSE, POINT, QUATERNION],
        ),
        "nav_msgs/msg/Path" => (
            "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
            vec![HEADER, TIME, POSE_STAMPED, POSE, POINT, QUATERNION],
        ),
        "visualization_msgs/msg/MarkerArray" => (
            "visualization_msgs/Marker[] markers\n",
            vec![
                MARKER,
                HEADER,
                TIME,
                POSE,
                POINT,
                QUATERNION,
                VECTOR3,
                COLOR,
                DURATION,
                COMPRESSED_IMAGE,
                UV,
                MESH_FILE,
            ],
        ),
        _ => return None,
    })
}

/// The `ros2msg` definition of a type segslam writes (`pkg/msg/Name`), `None` for others.
#[must_use]
pub fn definition(msgtype: &str) -> Option<String> {
    let (top, deps) = parts(msgtype)?;
    let mut text = top.to_string();
    for d in deps {
        text.push_str(SEP);
        text.push_str(d);
    }
    Some(text)
}

fn time(w: &mut CdrWriter, t: Time) {
    w.i32(t.sec);
    w.u32(t.nanosec);
}

fn header(w: &mut CdrWriter, h: &Header) {
    time(w, h.stamp);
    w.string(&h.frame_id);
}

fn vector3(w: &mut CdrWriter, v: &[f64; 3]) {
    for x in v {
        w.f64(*x);
    }
}

fn transform(w: &mut CdrWriter, t: &Transform3) {
    vector3(w, &t.translation);
    for x in &t.rotation {
        w.f64(*x);
    }
}

fn rgba(w: &mut CdrWriter, c: &[f32; 4]) {
    for x in c {
        w.f32(*x);
    }
}

fn marker(w: &mut CdrWriter, m: &MarkerMsg) {
    header(w, &m.header);
    w.string(&m.ns);
    w.i32(m.id);
    w.i32(m.marker_type);
    w.i32(m.action);
    transform(w, &m.pose);
    vector3(w, &m.scale);
    rgba(w, &m.color);
    time(w, m.lifetime);
    w.bool(m.frame_locked);
    w.count(m.points.len());
    for p in &m.points {
        vector3(w, p);
    }
    w.count(m.colors.len());
    for c in &m.colors {
        rgba(w, c);
    }
    w.string(""); // texture_resource
    header(w, &Header { stamp: Time { sec: 0, nanosec: 0 }, frame_id: String::new() });
    w.string(""); // texture.format
    w.u8_sequence(&[]); // texture.data
    w.count(0); // uv_coordinates
    w.string(&m.text);
    w.string(""); // mesh_resource
    w.string(""); // mesh_file.filename
    w.u8_sequence(&[]); // mesh_file.data
    w.bool(false); // mesh_use_embedded_materials
}

fn laser_scan(w: &mut CdrWriter, s: &LaserScanMsg) {
    header(w, &s.header);
    for v in [
        s.angle_min,
        s.angle_max,
        s.angle_increment,
        s.time_increment,
        s.scan_time,
        s.range_min,
        s.range_max,
    ] {
        w.f32(v);
    }
    w.f32_sequence(&s.ranges);
    w.f32_sequence(&s.intensities);
}

fn odometry(w: &mut CdrWriter, o: &OdometryMsg) {
    header(w, &o.header);
    w.string(&o.child_frame_id);
    transform(w, &o.pose);
    for x in &o.pose_covariance {
        w.f64(*x);
    }
    vector3(w, &o.linear);
    vector3(w, &o.angular);
    for x in &o.twist_covariance {
        w.f64(*x);
    }
}

fn transform_stamped(w: &mut CdrWriter, t: &TransformStampedMsg) {
    header(w, &t.header);
    w.string(&t.child_frame_id);
    transform(w, &t.transform);
}

fn pose_stamped(w: &mut CdrWriter, p: &PoseStampedMsg) {
    header(w, &p.header);
    transform(w, &p.pose);
    if let Some(c) = &p.covariance {
        for x in c.iter() {
            w.f64(*x);
        }
    }
}

fn path(w: &mut CdrWriter, p: &PathMsg) {
    header(w, &p.header);
    w.count(p.poses.len());
    for pose in &p.poses {
        header(w, &pose.header);
        transform(w, &pose.pose);
    }
}

/// The ROS 2 type of a message (`pkg/msg/Name`): a [`PoseStampedMsg`] with a covariance is
/// a `PoseWithCovarianceStamped`.
#[must_use]
pub fn msgtype(msg: &Ros2Message) -> &'static str {
    match msg {
        Ros2Message::LaserScan(_) => "sensor_msgs/msg/LaserScan",
        Ros2Message::Odometry(_) => "nav_msgs/msg/Odometry",
        Ros2Message::Tf(_) => "tf2_msgs/msg/TFMessage",
        Ros2Message::Pose(p) if p.covariance.is_some() => {
            "geometry_msgs/msg/PoseWithCovarianceStamped"
        }
        Ros2Message::Pose(_) => "geometry_msgs/msg/PoseStamped",
        Ros2Message::Path(_) => "nav_msgs/msg/Path",
        Ros2Message::Markers(_) => "visualization_msgs/msg/MarkerArray",
    }
}

/// Encodes a message in CDR (little- or big-endian), as [`super::msgs::decode`] reads it
/// with the type [`msgtype`] names.
#[must_use]
pub fn encode(msg: &Ros2Message, endianness: Endianness) -> Vec<u8> {
    let mut w = CdrWriter::new(endianness);
    match msg {
        Ros2Message::LaserScan(s) => laser_scan(&mut w, s),
        Ros2Message::Odometry(o) => odometry(&mut w, o),
        Ros2Message::Tf(ts) => {
            w.count(ts.len());
            for t in ts {
                transform_stamped(&mut w, t);
            }
        }
        Ros2Message::Pose(p) => pose_stamped(&mut w, p),
        Ros2Message::Path(p) => path(&mut w, p),
        Ros2Message::Markers(ms) => {
            w.count(ms.len());
            for m in ms {
                marker(&mut w, m);
            }
        }
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::float_cmp, reason = "exact values are what is read back")]
    use super::super::msgs::{KNOWN_TYPES, decode};
    use super::*;

    fn hdr(sec: i32, frame: &str) -> Header {
        Header { stamp: Time { sec, nanosec: 123_456_789 }, frame_id: frame.into() }
    }

    fn tf3(x: f64) -> Transform3 {
        Transform3 { translation: [x, -2.0, 0.5], rotation: [0.0, 0.0, 0.6, 0.8] }
    }

    fn samples() -> Vec<Ros2Message> {
        let mut cov = [0.0; 36];
        cov[0] = 0.25;
        cov[35] = 0.01;
        vec![
            Ros2Message::LaserScan(LaserScanMsg {
                header: hdr(1, "laser"),
                angle_min: -1.5,
                angle_max: 1.5,
                angle_increment: 1.0,
                time_increment: 0.0,
                scan_time: 0.1,
                range_min: 0.1,
                range_max: 30.0,
                ranges: vec![1.0, f32::NAN, f32::INFINITY, 2.5],
                intensities: vec![],
            }),
            Ros2Message::Odometry(Box::new(OdometryMsg {
                header: hdr(2, "odom"),
                child_frame_id: "base_link".into(),
                pose: tf3(1.0),
                pose_covariance: cov,
                linear: [0.3, 0.0, 0.0],
                angular: [0.0, 0.0, 0.1],
                twist_covariance: cov,
            })),
            Ros2Message::Tf(vec![
                TransformStampedMsg {
                    header: hdr(3, "map"),
                    child_frame_id: "base_link".into(),
                    transform: tf3(2.0),
                },
                TransformStampedMsg {
                    header: hdr(3, "base_link"),
                    child_frame_id: "laser".into(),
                    transform: tf3(0.1),
                },
            ]),
            Ros2Message::Pose(PoseStampedMsg {
                header: hdr(4, "map"),
                pose: tf3(3.0),
                covariance: None,
            }),
            Ros2Message::Pose(PoseStampedMsg {
                header: hdr(4, "map"),
                pose: tf3(3.0),
                covariance: Some(Box::new(cov)),
            }),
            Ros2Message::Path(PathMsg {
                header: hdr(5, "map"),
                poses: (0..3)
                    .map(|i| PoseStampedMsg {
                        header: hdr(i, "map"),
                        pose: tf3(f64::from(i)),
                        covariance: None,
                    })
                    .collect(),
            }),
            Ros2Message::Markers(vec![
                MarkerMsg {
                    header: hdr(6, "map"),
                    ns: "segments".into(),
                    id: 0,
                    marker_type: MarkerMsg::DELETEALL,
                    action: MarkerMsg::DELETEALL,
                    pose: tf3(0.0),
                    scale: [0.0; 3],
                    color: [0.0; 4],
                    lifetime: Time { sec: 0, nanosec: 0 },
                    frame_locked: false,
                    points: vec![],
                    colors: vec![],
                    text: String::new(),
                },
                MarkerMsg {
                    header: hdr(6, "map"),
                    ns: "segments".into(),
                    id: 1,
                    marker_type: MarkerMsg::LINE_LIST,
                    action: MarkerMsg::ADD,
                    pose: tf3(0.0),
                    scale: [0.03, 0.0, 0.0],
                    color: [0.1, 0.2, 0.9, 1.0],
                    lifetime: Time { sec: 0, nanosec: 0 },
                    frame_locked: true,
                    points: vec![[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]],
                    colors: vec![[1.0; 4], [0.5; 4]],
                    text: "wall".into(),
                },
            ]),
        ]
    }

    /// NaN != NaN: compare the debug text, which prints NaN the same.
    fn same(a: &Ros2Message, b: &Ros2Message) -> bool {
        format!("{a:?}") == format!("{b:?}")
    }

    #[test]
    fn every_message_written_decodes_to_itself_in_both_byte_orders() {
        for m in samples() {
            for e in [Endianness::Little, Endianness::Big] {
                let bytes = encode(&m, e);
                let back = decode(msgtype(&m), &bytes).unwrap().unwrap();
                assert!(same(&m, &back), "{m:?}\n{back:?}");
            }
        }
    }

    #[test]
    fn a_cut_message_is_an_error_never_a_panic() {
        for m in samples() {
            let bytes = encode(&m, Endianness::Little);
            for n in 0..bytes.len().saturating_sub(8) {
                assert!(decode(msgtype(&m), &bytes[..n]).is_err(), "{} cut at {n}", msgtype(&m));
            }
        }
    }

    #[test]
    fn every_known_type_has_a_definition_naming_each_type_it_uses_once() {
        for t in KNOWN_TYPES {
            let text = definition(t).unwrap();
            let uses: Vec<&str> = text
                .lines()
                .filter(|l| !l.starts_with("MSG:") && !l.starts_with('='))
                .filter_map(|l| l.split_whitespace().next())
                .map(|ty| ty.trim_end_matches("[]").split('[').next().unwrap_or(ty))
                .filter(|ty| ty.contains('/'))
                .collect();
            for u in uses {
                let n = text.matches(&format!("MSG: {u}\n")).count();
                assert_eq!(n, 1, "{t}: {u} defined {n} times");
            }
        }
        assert!(definition("std_msgs/msg/String").is_none());
    }

    #[test]
    fn stamps_convert_to_and_from_seconds_exactly() {
        for t in [976_052_857.337_53, 0.0, 1.5, 1_700_000_000.000_000_001, -0.25] {
            let stamp = Time::from_seconds(t).unwrap();
            assert_eq!(stamp.seconds(), t, "{t}: {stamp:?}");
        }
        let s = Time::from_seconds(976_052_857.337_53).unwrap();
        assert_eq!((s.sec, s.nanosec), (976_052_857, 337_530_000));
        assert_eq!(Time::from_seconds(-0.25).unwrap(), Time { sec: -1, nanosec: 750_000_000 });
        assert!(Time::from_seconds(f64::NAN).is_none());
        assert!(Time::from_seconds(3e9).is_none());
    }
}
