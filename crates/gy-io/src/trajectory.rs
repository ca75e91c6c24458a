//! TUM trajectory files: one pose per line, `timestamp tx ty tz qx qy qz qw`, camera-to-world.
//!
//! Reading is strict where a silent mistake would corrupt an evaluation (a field that is not a
//! number, a zero-norm quaternion, timestamps that do not increase) and tolerant where files in
//! the wild differ harmlessly (`#` comments, blank lines, CRLF, tabs or runs of spaces, a BOM).
//! Writing uses Rust's shortest round-trip formatting, so a written file reads back bit-exactly.

use crate::text::{numbered_lines, parse_f64, read_text};
use crate::{IoError, Result};
use gy_geom::{Se3, Sim3, Vec3};
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use std::fmt::Write as _;
use std::path::Path;

/// Quaternions shorter than this are rejected instead of being normalised into noise.
const MIN_QUATERNION_NORM: f64 = 1e-9;

/// What a trajectory reader accepts of repeated timestamps. Decreasing timestamps are always an
/// error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StampOrder {
    /// Each timestamp greater than the one before.
    #[default]
    Increasing,
    /// Equal consecutive timestamps allowed. TUM's own ground truth has them (fr2/desk repeats
    /// 1311868229.5760), and evo evaluates such files as they are.
    AllowRepeats,
}

/// A timestamped sequence of camera-to-world poses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    pub stamps: Vec<f64>,
    pub poses: Vec<Se3>,
}

impl Trajectory {
    pub fn new(stamps: Vec<f64>, poses: Vec<Se3>) -> Self {
        assert_eq!(stamps.len(), poses.len(), "one stamp per pose");
        Trajectory { stamps, poses }
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    pub fn positions(&self) -> Vec<Vec3> {
        self.poses.iter().map(|p| p.translation.vector).collect()
    }

    /// Keep only the poses at `ids` (in that order).
    pub fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps: ids.iter().map(|&i| self.stamps[i]).collect(),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }

    /// The same trajectory with every pose mapped through `transform` (e.g. an alignment that
    /// takes it into a reference's frame).
    pub fn transformed(&self, transform: &Sim3) -> Trajectory {
        Trajectory {
            stamps: self.stamps.clone(),
            poses: self.poses.iter().map(|p| transform.transform_pose(p)).collect(),
        }
    }

    /// Length of the travelled path in metres.
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .sum()
    }

    /// Read a TUM trajectory file whose timestamps increase strictly.
    pub fn read_tum(path: impl AsRef<Path>) -> Result<Trajectory> {
        Self::read_tum_with(path, StampOrder::Increasing).map(|(t, _)| t)
    }

    /// Read a TUM trajectory file; also returns the lines that repeated the previous timestamp
    /// (always empty with [`StampOrder::Increasing`]).
    pub fn read_tum_with(path: impl AsRef<Path>, order: StampOrder) -> Result<(Trajectory, Vec<usize>)> {
        let path = path.as_ref();
        Self::parse_tum_with(&read_text(path)?, path, order)
    }

    /// Parse TUM trajectory text with strictly increasing timestamps; `path` names the source in
    /// error messages.
    pub fn parse_tum(text: &str, path: &Path) -> Result<Trajectory> {
        Self::parse_tum_with(text, path, StampOrder::Increasing).map(|(t, _)| t)
    }

    /// Parse TUM trajectory text (see [`Trajectory::read_tum_with`]).
    pub fn parse_tum_with(text: &str, path: &Path, order: StampOrder) -> Result<(Trajectory, Vec<usize>)> {
        let mut traj = Trajectory::default();
        let mut repeated = Vec::new();
        let mut previous: Option<(f64, usize)> = None;
        for (line_no, line) in numbered_lines(text) {
            let content = line.trim();
            if content.is_empty() || content.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = content
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|f| !f.is_empty())
                .collect();
            if fields.len() != 8 {
                return Err(IoError::parse(
                    path,
                    line_no,
                    format!(
                        "expected 8 values `timestamp tx ty tz qx qy qz qw`, found {}",
                        fields.len()
                    ),
                ));
            }
            const NAMES: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
            let mut v = [0.0f64; 8];
            for (k, field) in fields.iter().enumerate() {
                v[k] = parse_f64(path, line_no, field, NAMES[k])?;
            }
            let stamp = v[0];
            if let Some((prev, prev_line)) = previous {
                if stamp == prev && order == StampOrder::AllowRepeats {
                    repeated.push(line_no);
                } else if stamp <= prev {
                    return Err(IoError::parse(
                        path,
                        line_no,
                        format!("timestamps must increase: {stamp} follows {prev} (line {prev_line})"),
                    ));
                }
            }
            previous = Some((stamp, line_no));
            let q = Quaternion::new(v[7], v[4], v[5], v[6]);
            // The components are finite (checked above), so the norm is too.
            if q.norm() < MIN_QUATERNION_NORM {
                return Err(IoError::parse(
                    path,
                    line_no,
                    format!(
                        "quaternion ({}, {}, {}, {}) has (near) zero norm",
                        v[4], v[5], v[6], v[7]
                    ),
                ));
            }
            traj.stamps.push(stamp);
            traj.poses.push(Se3::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ));
        }
        if traj.is_empty() {
            return Err(IoError::invalid(path, "trajectory has no poses"));
        }
        Ok((traj, repeated))
    }

    /// TUM text for this trajectory, one pose per line, full precision.
    pub fn to_tum_string(&self) -> String {
        let mut out = String::with_capacity(self.len() * 96);
        for (stamp, pose) in self.stamps.iter().zip(&self.poses) {
            let t = pose.translation.vector;
            let q = pose.rotation.quaternion();
            let _ = writeln!(out, "{stamp} {} {} {} {} {} {} {}", t.x, t.y, t.z, q.i, q.j, q.k, q.w);
        }
        out
    }

    /// Write a TUM trajectory file (with a header comment, as the TUM tools write).
    pub fn write_tum(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let mut text = String::from("# timestamp tx ty tz qx qy qz qw\n");
        text.push_str(&self.to_tum_string());
        std::fs::write(path, text).map_err(|source| IoError::Write {
            path: path.to_path_buf(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn parse(text: &str) -> Result<Trajectory> {
        Trajectory::parse_tum(text, &PathBuf::from("t.txt"))
    }

    #[test]
    fn tolerates_comments_blank_lines_crlf_and_tabs() {
        let text =
            "# ground truth\r\n\r\n1.0 1 2 3 0 0 0 1\r\n  \n2.5\t4  5 6 0 0 0.7071067811865476 0.7071067811865476\n";
        let t = parse(text).unwrap();
        assert_eq!(t.stamps, vec![1.0, 2.5]);
        assert_eq!(t.poses[1].translation.vector, Vec3::new(4.0, 5.0, 6.0));
        assert!((t.poses[1].rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn quaternions_are_normalised() {
        let t = parse("0 0 0 0 0 0 0 2\n").unwrap();
        assert_eq!(t.poses[0].rotation.quaternion().w, 1.0);
    }

    #[test]
    fn write_then_read_is_bit_exact() {
        let text = "1305031102.160407 1.344379 0.627206 1.661754 0.658249 0.611043 -0.294444 -0.326553\n1305031102.194330 0.1 -1e-7 123456.789012345 0.1 0.2 0.3 0.9273618495495703\n";
        let t = parse(text).unwrap();
        let again = parse(&t.to_tum_string()).unwrap();
        assert_eq!(t.stamps, again.stamps);
        for (a, b) in t.poses.iter().zip(&again.poses) {
            assert_eq!(a.translation.vector, b.translation.vector);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-15);
        }
        let twice = parse(&again.to_tum_string()).unwrap();
        assert_eq!(again, twice, "a written file reads back unchanged");
    }

    fn error_of(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn malformed_lines_name_file_and_line() {
        assert_eq!(
            error_of("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n"),
            "t.txt:2: expected 8 values `timestamp tx ty tz qx qy qz qw`, found 7"
        );
        assert_eq!(error_of("0 0 0 x 0 0 0 1\n"), "t.txt:1: tz: `x` is not a number");
        assert_eq!(error_of("0 0 0 nan 0 0 0 1\n"), "t.txt:1: tz: `nan` is not finite");
    }

    #[test]
    fn non_increasing_timestamps_are_rejected() {
        let e = error_of("# c\n2 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n");
        assert_eq!(e, "t.txt:3: timestamps must increase: 2 follows 2 (line 2)");
        assert!(error_of("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n").starts_with("t.txt:2:"));
    }

    #[test]
    fn repeated_stamps_only_where_allowed() {
        let text = "1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n3 0 0 0 0 0 0 1\n";
        let (t, repeated) = Trajectory::parse_tum_with(text, Path::new("gt.txt"), StampOrder::AllowRepeats).unwrap();
        assert_eq!((t.len(), repeated), (4, vec![3]));
        let backwards = "1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n";
        assert!(Trajectory::parse_tum_with(backwards, Path::new("gt.txt"), StampOrder::AllowRepeats).is_err());
    }

    #[test]
    fn zero_quaternion_and_empty_file_are_rejected() {
        assert!(error_of("0 0 0 0 0 0 0 0\n").contains("t.txt:1: quaternion (0, 0, 0, 0) has (near) zero norm"));
        assert_eq!(error_of("# only a comment\n\n"), "t.txt: trajectory has no poses");
    }
}
