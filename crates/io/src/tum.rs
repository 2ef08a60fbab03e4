//! TUM trajectory files (`timestamp tx ty tz qx qy qz qw`, one pose per line, `#` comments),
//! the format of the TUM RGB-D benchmark that `evo` reads.
//!
//! Planar poses are written with `tz = 0` and the rotation about z as the quaternion
//! `(0, 0, sin(θ/2), cos(θ/2))`. On reading, the yaw is taken from the quaternion
//! (`atan2(2(wz + xy), 1 − 2(y² + z²))`); the quaternion must have a non-zero finite norm
//! (it is normalised). Numbers are written in shortest round-trip form.

use std::io::{BufRead, Write};
use std::path::Path;

use segslam_eval::StampedPose;
use segslam_geometry::Pose2;

use crate::IoError;
use crate::text::{Fields, for_each_data_line, open_maybe_gzip};

/// Longest TUM line accepted (bytes).
const MAX_LINE: usize = 4096;

/// The unit quaternion `(x, y, z, w)` of a rotation by `theta` about z.
#[must_use]
pub fn yaw_to_quaternion(theta: f64) -> [f64; 4] {
    let (s, c) = (0.5 * theta).sin_cos();
    [0.0, 0.0, s, c]
}

/// The rotation about z of a quaternion `(x, y, z, w)` (normalised first), or `None` for a
/// zero or non-finite one.
#[must_use]
pub fn quaternion_to_yaw(q: [f64; 4]) -> Option<f64> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n.is_finite() && n > 1e-12) {
        return None;
    }
    let [x, y, z, w] = q.map(|v| v / n);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some(exact_yaw(yaw, q).unwrap_or(yaw))
}

/// Of the angles within 8 ulps of `yaw` (or of `yaw ± 2π`) whose [`yaw_to_quaternion`] is
/// `q` bit for bit, the one with the shortest decimal digits (the nearest to `yaw` among
/// those): a quaternion that [`yaw_to_quaternion`] wrote (a TUM file, a ROS 2 bag of
/// segslam's) gives back the angle it was written from whenever that angle is the only one
/// with its quaternion or the shortest in decimals (a logged `-0.002458`), not one a few ulps
/// off, even an angle outside (−π, π] (a logged `3.141593`: its quaternion has `w < 0`).
/// Between 0.5 and 1 rad neighbouring angles can share a quaternion; then a full-precision
/// angle may come back one ulp off, with the same quaternion. `None` when no angle near
/// those gives `q`.
fn exact_yaw(yaw: f64, q: [f64; 4]) -> Option<f64> {
    let bits = |a: [f64; 4]| a.map(f64::to_bits);
    let target = bits(q);
    let hits = |t: f64| bits(yaw_to_quaternion(t)) == target;
    let tau = std::f64::consts::TAU;
    let mut candidates = Vec::with_capacity(51);
    for centre in [yaw, yaw + tau, yaw - tau] {
        candidates.push(centre);
        let (mut up, mut down) = (centre, centre);
        for _ in 0..8 {
            up = up.next_up();
            down = down.next_down();
            candidates.extend([up, down]);
        }
    }
    // In order of distance from the centres: the first of the shortest wins.
    candidates.into_iter().filter(|t| hits(*t)).min_by_key(|t| t.to_string().len())
}

/// Reads a TUM trajectory (plain or gzip).
///
/// # Errors
/// [`IoError::File`]/[`IoError::Read`] for I/O, [`IoError::Parse`] naming the field of a
/// malformed line, [`IoError::NoData`] for a file without poses.
pub fn read_tum(path: impl AsRef<Path>) -> Result<Vec<StampedPose>, IoError> {
    let path = path.as_ref();
    read_tum_from(open_maybe_gzip(path)?, path)
}

/// Reads a TUM trajectory from a reader, naming it `label` in errors.
///
/// # Errors
/// As [`read_tum`].
pub fn read_tum_from(reader: impl BufRead, label: &Path) -> Result<Vec<StampedPose>, IoError> {
    let mut out = Vec::new();
    for_each_data_line(reader, label, MAX_LINE, |line, n| {
        let mut f = Fields::new(line, label, n, "TUM pose");
        let t = f.f64("timestamp")?;
        let x = f.f64("tx")?;
        let y = f.f64("ty")?;
        let _z = f.f64("tz")?;
        let q = [f.f64("qx")?, f.f64("qy")?, f.f64("qz")?, f.f64("qw")?];
        f.end()?;
        let theta = quaternion_to_yaw(q)
            .ok_or_else(|| f.error("qw", "a quaternion with a non-zero norm", format!("{q:?}")))?;
        out.push(StampedPose::new(t, Pose2::new(x, y, theta)));
        Ok(())
    })?;
    if out.is_empty() {
        return Err(IoError::NoData { file: label.to_path_buf(), what: "no TUM poses".into() });
    }
    Ok(out)
}

/// Writes a TUM trajectory to `path`.
///
/// # Errors
/// [`IoError::File`] if the file cannot be written, [`IoError::Unwritable`] for a
/// non-finite pose or time (checked before anything is written).
pub fn write_tum(path: impl AsRef<Path>, poses: &[StampedPose]) -> Result<(), IoError> {
    let path = path.as_ref();
    check_writable(poses)?;
    crate::files::write_with(path, |w| write_lines(w, poses))
}

/// Writes a TUM trajectory to any writer: a `#` header line, then one line per pose.
///
/// # Errors
/// [`IoError::Unwritable`] for a non-finite pose or time (nothing is written then),
/// [`IoError::File`] (file `<writer>`) if the writer fails.
pub fn write_tum_to(mut w: impl Write, poses: &[StampedPose]) -> Result<(), IoError> {
    check_writable(poses)?;
    write_lines(&mut w, poses).map_err(|source| IoError::File {
        file: "<writer>".into(),
        action: "write",
        source,
    })
}

fn check_writable(poses: &[StampedPose]) -> Result<(), IoError> {
    match poses.iter().position(|p| !(p.timestamp.is_finite() && p.pose.is_finite())) {
        Some(i) => Err(IoError::Unwritable {
            what: format!("TUM pose #{i}"),
            why: format!("not finite: t = {}, pose = {}", poses[i].timestamp, poses[i].pose),
        }),
        None => Ok(()),
    }
}

fn write_lines(w: &mut impl Write, poses: &[StampedPose]) -> std::io::Result<()> {
    writeln!(w, "# timestamp tx ty tz qx qy qz qw")?;
    for p in poses {
        let [qx, qy, qz, qw] = yaw_to_quaternion(p.pose.theta);
        writeln!(
            w,
            "{:?} {:?} {:?} 0.0 {qx:?} {qy:?} {qz:?} {qw:?}",
            p.timestamp, p.pose.x, p.pose.y
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn round_trip_is_exact_up_to_the_quaternion() {
        let poses: Vec<StampedPose> = (0..50)
            .map(|i| {
                let t = 976052857.337284 + f64::from(i) * 0.2;
                StampedPose::new(
                    t,
                    Pose2::new(
                        f64::from(i).sin() * 10.0,
                        0.1 * f64::from(i),
                        -PI + 0.13 * f64::from(i),
                    ),
                )
            })
            .chain([StampedPose::new(1e9, Pose2::new(0.0, 0.0, PI))])
            .collect();
        let mut buf = Vec::new();
        write_tum_to(&mut buf, &poses).unwrap();
        let back = read_tum_from(buf.as_slice(), Path::new("mem.tum")).unwrap();
        assert_eq!(back.len(), poses.len());
        for (a, b) in poses.iter().zip(&back) {
            assert_eq!(a.timestamp.to_bits(), b.timestamp.to_bits());
            assert_eq!(
                (a.pose.x.to_bits(), a.pose.y.to_bits()),
                (b.pose.x.to_bits(), b.pose.y.to_bits())
            );
            assert_eq!(a.pose.theta.to_bits(), b.pose.theta.to_bits(), "{}", a.pose.theta);
        }
    }

    #[test]
    fn every_yaw_comes_back_from_its_quaternion_bit_for_bit() {
        // Logged angles (six decimals, as CARMEN writes them) come back bit for bit; any
        // angle comes back with the same quaternion, within 2 ulps.
        let mut missed = 0;
        for i in 0..200_000 {
            let t = -PI + (f64::from(i) + 0.5) * (2.0 * PI / 200_000.0);
            let logged: f64 = format!("{t:.6}").parse().unwrap();
            // Also beyond (-pi, pi], as logs write them (3.141593, -3.2).
            let beyond: f64 =
                format!("{:.6}", t + if t > 0.0 { 0.3 } else { -0.3 }).parse().unwrap();
            for theta in [logged, logged * 1e-3, beyond] {
                let back = quaternion_to_yaw(yaw_to_quaternion(theta)).unwrap();
                if back.to_bits() != theta.to_bits() {
                    missed += 1;
                }
            }
            let back = quaternion_to_yaw(yaw_to_quaternion(t)).unwrap();
            let bits = |q: [f64; 4]| q.map(f64::to_bits);
            assert_eq!(bits(yaw_to_quaternion(back)), bits(yaw_to_quaternion(t)), "{t}");
            assert!((back - t).abs() <= 2.0 * (t.next_up() - t).abs(), "{t} -> {back}");
        }
        assert_eq!(missed, 0);
        // A quaternion no yaw writes (not unit) is read by the formula alone.
        let yaw = quaternion_to_yaw([0.0, 0.0, 0.3, 0.9]).unwrap();
        assert!((yaw - 2.0 * 0.3f64.atan2(0.9)).abs() < 1e-15);
    }

    #[test]
    fn yaw_from_a_general_quaternion() {
        // Unnormalised quaternion of 90° about z.
        let yaw = quaternion_to_yaw([0.0, 0.0, 2.0, 2.0]).unwrap();
        assert!((yaw - PI / 2.0).abs() < 1e-15);
        assert_eq!(quaternion_to_yaw([0.0; 4]), None);
        assert_eq!(quaternion_to_yaw([f64::NAN, 0.0, 0.0, 1.0]), None);
    }

    #[test]
    fn malformed_lines_are_reported() {
        let read = |s: &str| read_tum_from(s.as_bytes(), Path::new("x.tum"));
        let e = read("1 2 3 0 0 0 0\n").unwrap_err();
        assert_eq!(e.field(), Some("qw"));
        let e = read("1 2 3 0 0 0 0 0\n").unwrap_err();
        assert!(e.to_string().contains("non-zero norm"), "{e}");
        let e = read("1 2 nan 0 0 0 0 1\n").unwrap_err();
        assert_eq!(e.field(), Some("ty"));
        assert!(matches!(read(""), Err(IoError::NoData { .. })));
        let bad = [StampedPose::new(f64::NAN, Pose2::IDENTITY)];
        let mut out = Vec::new();
        assert!(matches!(write_tum_to(&mut out, &bad), Err(IoError::Unwritable { .. })));
        assert!(out.is_empty(), "nothing written for an unwritable trajectory");
    }
}
