//! The relations files of Kümmerle et al. 2009: one relation per line,
//! `timestamp1 timestamp2 x y z roll pitch yaw` (yaw in radians), `#` comments.
//!
//! A relation is the motion from the robot pose at `timestamp1` to the one at `timestamp2`,
//! in the frame of the first: `δ = pose(t1)⁻¹ ⊕ pose(t2)`. The files are planar: `z`, `roll`
//! and `pitch` must be 0 (to within 1e-6), or the line is rejected rather than silently
//! projected. Matching to a trajectory, and the metric, are in
//! [`segslam_eval::relations`].

use std::io::BufRead;
use std::path::Path;

use segslam_eval::Relation;
use segslam_geometry::Pose2;

use crate::IoError;
use crate::text::{Fields, for_each_data_line, open_maybe_gzip};

/// Longest relations line accepted (bytes).
const MAX_LINE: usize = 4096;

/// Reads a relations file (plain or gzip).
///
/// # Errors
/// [`IoError::File`]/[`IoError::Read`] for I/O, [`IoError::Parse`] for a malformed line
/// (naming the field), [`IoError::NoData`] for a file without relations.
pub fn read_relations(path: impl AsRef<Path>) -> Result<Vec<Relation>, IoError> {
    let path = path.as_ref();
    read_relations_from(open_maybe_gzip(path)?, path)
}

/// Reads relations from a reader, naming it `label` in errors.
///
/// # Errors
/// As [`read_relations`].
pub fn read_relations_from(reader: impl BufRead, label: &Path) -> Result<Vec<Relation>, IoError> {
    let mut out = Vec::new();
    for_each_data_line(reader, label, MAX_LINE, |line, n| {
        let mut f = Fields::new(line, label, n, "relation");
        let t1 = f.f64("timestamp1")?;
        let t2 = f.f64("timestamp2")?;
        let x = f.f64("x")?;
        let y = f.f64("y")?;
        for field in ["z", "roll", "pitch"] {
            let v = f.f64(field)?;
            if v.abs() > 1e-6 {
                return Err(f.error(field, "0 (a planar relation)", v.to_string()));
            }
        }
        let yaw = f.f64("yaw")?;
        f.end()?;
        out.push(Relation { t1, t2, delta: Pose2::new(x, y, yaw) });
        Ok(())
    })?;
    if out.is_empty() {
        return Err(IoError::NoData { file: label.to_path_buf(), what: "no relations".into() });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Vec<Relation>, IoError> {
        read_relations_from(text.as_bytes(), Path::new("test.relations"))
    }

    #[test]
    fn reads_relations_with_comments_and_crlf() {
        let r = read(
            "# timestamp1 timestamp2 x y z roll pitch yaw\r\n\
             1.5 2.25 0.1 -0.2 0.000000 0.000000 -0.000000 0.3\r\n\n\
             1134864645.90321 1134864646.32420 0.31293 0.02935 0.00000  0.00000 0.00000 0.24198\n",
        )
        .unwrap();
        assert_eq!(r.len(), 2);
        assert!((r[0].t2 - 2.25).abs() < 1e-15 && (r[0].delta.theta - 0.3).abs() < 1e-15);
        assert!((r[1].t1 - 1134864645.90321).abs() < 1e-6);
    }

    #[test]
    fn malformed_relations_name_the_field() {
        let e = read("1 2 0.1 0.2 0 0 0\n").unwrap_err();
        assert_eq!((e.line(), e.field()), (Some(1), Some("yaw")));
        let e = read("\n1 2 0.1 0.2 0.5 0 0 0\n").unwrap_err();
        assert_eq!((e.line(), e.field()), (Some(2), Some("z")));
        let e = read("1 2 x 0.2 0 0 0 0\n").unwrap_err();
        assert_eq!(e.field(), Some("x"));
        let e = read("1 2 0 0 0 0 0 0 9\n").unwrap_err();
        assert_eq!(e.field(), Some("token 9"));
        let e = read("# only a comment\n").unwrap_err();
        assert!(matches!(e, IoError::NoData { .. }));
    }
}
