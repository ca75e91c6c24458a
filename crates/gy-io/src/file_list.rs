//! TUM RGB-D file lists (`rgb.txt`, `depth.txt`: `timestamp filename`) and their association,
//! reproducing the benchmark's `associate.py` exactly, only without its quadratic cost:
//!
//! - lines are split on spaces, commas and tabs; a line whose first character is `#` is a
//!   comment; a line with fewer than two fields is skipped;
//! - a repeated timestamp keeps the last line's data (Python `dict` semantics);
//! - candidate pairs are those with `|a - (b + offset)| < max_difference` (strict), sorted by
//!   `(difference, a, b)` and taken greedily, each stamp at most once; the result is sorted by `a`.

use crate::text::{numbered_lines, read_text};
use crate::{IoError, Result};
use std::collections::HashMap;
use std::path::Path;

/// `associate.py`'s default `--max_difference`.
pub const DEFAULT_MAX_DIFFERENCE: f64 = 0.02;

/// One entry of a TUM file list.
#[derive(Debug, Clone, PartialEq)]
pub struct FileListEntry {
    pub stamp: f64,
    /// The fields after the timestamp (for `rgb.txt`: the image path).
    pub fields: Vec<String>,
    /// Line of the file the entry came from.
    pub line: usize,
}

/// Read a TUM file list, sorted by timestamp.
pub fn read_file_list(path: impl AsRef<Path>) -> Result<Vec<FileListEntry>> {
    let path = path.as_ref();
    parse_file_list(&read_text(path)?, path)
}

/// Parse file-list text; `path` names the source in error messages.
pub fn parse_file_list(text: &str, path: &Path) -> Result<Vec<FileListEntry>> {
    let mut entries: Vec<FileListEntry> = Vec::new();
    let mut index_of_stamp: HashMap<u64, usize> = HashMap::new();
    for (line_no, line) in numbered_lines(text) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line
            .split([' ', ',', '\t'])
            .map(str::trim)
            .filter(|f| !f.is_empty())
            .collect();
        if fields.len() < 2 {
            continue;
        }
        let stamp: f64 = fields[0]
            .parse()
            .map_err(|_| IoError::parse(path, line_no, format!("timestamp `{}` is not a number", fields[0])))?;
        if !stamp.is_finite() {
            return Err(IoError::parse(
                path,
                line_no,
                format!("timestamp `{}` is not finite", fields[0]),
            ));
        }
        let entry = FileListEntry {
            stamp,
            fields: fields[1..].iter().map(|s| s.to_string()).collect(),
            line: line_no,
        };
        // -0.0 and 0.0 are one dict key in Python.
        let key = if stamp == 0.0 { 0 } else { stamp.to_bits() };
        match index_of_stamp.get(&key) {
            Some(&i) => entries[i] = entry,
            None => {
                index_of_stamp.insert(key, entries.len());
                entries.push(entry);
            }
        }
    }
    entries.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
    Ok(entries)
}

/// Associate two sorted lists of timestamps as `associate.py` does; returns index pairs
/// `(i_first, i_second)` sorted by the first stamp.
pub fn associate(first: &[f64], second: &[f64], offset: f64, max_difference: f64) -> Vec<(usize, usize)> {
    debug_assert!(first.windows(2).all(|w| w[0] <= w[1]));
    debug_assert!(second.windows(2).all(|w| w[0] <= w[1]));
    if max_difference.is_nan() || max_difference <= 0.0 {
        return Vec::new();
    }
    let shifted: Vec<f64> = second.iter().map(|b| b + offset).collect();
    // Candidates: for each `a`, the shifted stamps within the window. Rounding is monotone, so a
    // window twice as wide, filtered by the exact predicate, finds every pair the quadratic
    // search of associate.py finds.
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &a) in first.iter().enumerate() {
        let start = shifted.partition_point(|&c| c < a - 2.0 * max_difference);
        for (j, &c) in shifted.iter().enumerate().skip(start) {
            if c > a + 2.0 * max_difference {
                break;
            }
            let diff = (a - c).abs();
            if diff < max_difference {
                candidates.push((diff, i, j));
            }
        }
    }
    // Python sorts tuples (diff, a, b); the lists are sorted, so indices order like stamps.
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut first_used = vec![false; first.len()];
    let mut second_used = vec![false; second.len()];
    let mut matches = Vec::new();
    for (_, i, j) in candidates {
        if !first_used[i] && !second_used[j] {
            first_used[i] = true;
            second_used[j] = true;
            matches.push((i, j));
        }
    }
    matches.sort_unstable();
    matches
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::path::PathBuf;

    /// associate.py, transcribed literally (quadratic), as the oracle.
    fn associate_py(first: &[f64], second: &[f64], offset: f64, max_difference: f64) -> Vec<(f64, f64)> {
        let mut pm: Vec<(f64, f64, f64)> = Vec::new();
        for &a in first {
            for &b in second {
                if (a - (b + offset)).abs() < max_difference {
                    pm.push(((a - (b + offset)).abs(), a, b));
                }
            }
        }
        pm.sort_by(|x, y| x.partial_cmp(y).unwrap());
        let mut fk: Vec<f64> = first.to_vec();
        let mut sk: Vec<f64> = second.to_vec();
        let mut matches = Vec::new();
        for (_, a, b) in pm {
            if fk.contains(&a) && sk.contains(&b) {
                fk.retain(|&x| x != a);
                sk.retain(|&x| x != b);
                matches.push((a, b));
            }
        }
        matches.sort_by(|x, y| x.partial_cmp(y).unwrap());
        matches
    }

    #[test]
    fn matches_associate_py_on_jittered_streams() {
        // Two 30 Hz streams with jitter and drop-outs, several offsets and windows.
        let mut rng = ChaCha8Rng::seed_from_u64(12345);
        let mut rnd = || rng.gen::<f64>();
        let mut first = Vec::new();
        let mut second = Vec::new();
        for k in 0..400 {
            let t = 1305031102.0 + k as f64 / 30.0;
            if rnd() > 0.1 {
                first.push(t + 0.004 * rnd());
            }
            if rnd() > 0.15 {
                second.push(t + 0.015 * (rnd() - 0.5));
            }
        }
        for &(offset, max_diff) in &[(0.0, 0.02), (0.01, 0.02), (-0.03, 0.05), (0.0, 0.004), (0.0, 0.1)] {
            let ours: Vec<(f64, f64)> = associate(&first, &second, offset, max_diff)
                .into_iter()
                .map(|(i, j)| (first[i], second[j]))
                .collect();
            assert_eq!(
                ours,
                associate_py(&first, &second, offset, max_diff),
                "offset {offset} max {max_diff}"
            );
            assert!(!ours.is_empty());
        }
    }

    #[test]
    fn difference_must_be_strictly_below_the_maximum() {
        assert!(associate(&[1.0], &[1.5], 0.0, 0.5).is_empty());
        assert_eq!(associate(&[1.0], &[1.25], 0.0, 0.5), vec![(0, 0)]);
        assert_eq!(associate(&[1.0], &[1.5], -0.5, 0.01), vec![(0, 0)]);
    }

    #[test]
    fn each_stamp_is_used_once_and_the_nearest_wins() {
        // 1.00 is closest to 1.004; 1.01 then gets 1.02, not 1.004.
        assert_eq!(associate(&[1.0, 1.01], &[1.004, 1.02], 0.0, 0.02), vec![(0, 0), (1, 1)]);
        assert_eq!(associate(&[1.0, 1.001], &[1.0005], 0.0, 0.02), vec![(0, 0)]);
    }

    #[test]
    fn file_lists_follow_associate_py_parsing() {
        let text = "# color images\n# timestamp filename\n1.0 rgb/1.png\r\n2.0,rgb/2.png\n 3.0\n\n2.0\trgb/2b.png\n0.5 rgb/0.png extra\n";
        let list = parse_file_list(text, &PathBuf::from("rgb.txt")).unwrap();
        let stamps: Vec<f64> = list.iter().map(|e| e.stamp).collect();
        assert_eq!(stamps, vec![0.5, 1.0, 2.0]);
        assert_eq!(list[1].fields, vec!["rgb/1.png"]);
        assert_eq!(list[2].fields, vec!["rgb/2b.png"], "the last duplicate wins");
        assert_eq!(list[0].fields, vec!["rgb/0.png", "extra"]);
        let err = parse_file_list("1.0 a.png\nabc b.png\n", &PathBuf::from("rgb.txt")).unwrap_err();
        assert_eq!(err.to_string(), "rgb.txt:2: timestamp `abc` is not a number");
    }
}
