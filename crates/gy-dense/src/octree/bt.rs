//! OctoMap's binary `.bt` format (OcTree, version 1.9): text header, then the tree in
//! pre-order, two bytes per inner node giving each child's state in two bits (00 unknown,
//! 01 occupied leaf, 10 free leaf, 11 inner node). Writing first converts to maximum
//! likelihood and prunes, as OctoMap's writeBinary does; so octovis, octomap_server and
//! octomap's command-line tools read the files written here.

use std::io::Write;
use std::path::Path;

use super::OcTree;
use crate::error::{DenseError, Result};

const HEADER: &str = "# Octomap OcTree binary file";

/// A number as C++ streams print a double by default (`%g`, 6 significant digits).
fn format_g6(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let exponent = x.abs().log10().floor() as i32;
    if !(-5..6).contains(&exponent) {
        let s = format!("{:.5e}", x);
        let (mantissa, exp) = s.split_once('e').expect("an exponent");
        let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
        let exp: i32 = exp.parse().expect("an integer exponent");
        return format!("{mantissa}e{}{:02}", if exp < 0 { '-' } else { '+' }, exp.abs());
    }
    let decimals = (5 - exponent).max(0) as usize;
    let s = format!("{:.*}", decimals, x);
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

impl OcTree {
    /// The `.bt` bytes of this tree, converted to maximum likelihood and pruned (on a copy;
    /// this tree keeps its probabilities).
    pub fn bt_bytes(&self) -> Vec<u8> {
        let mut tree = self.clone();
        tree.to_max_likelihood();
        tree.prune();
        let mut out = Vec::new();
        write!(
            out,
            "{HEADER}\n# (feel free to add / change comments, but leave the first line as it is!)\n#\nid OcTree\nsize {}\nres {}\ndata\n",
            tree.size(),
            format_g6(tree.resolution())
        )
        .expect("writing to a Vec");
        if let Some(root) = tree.root() {
            tree.write_node(root, &mut out);
        }
        out
    }

    fn write_node(&self, node: u32, out: &mut Vec<u8>) {
        let mut bits = [0u8; 2];
        for pos in 0..8 {
            if let Some(c) = self.child(node, pos) {
                let code = if self.has_children(c) {
                    0b11
                } else if self.is_occupied_log_odds(self.value(c)) {
                    0b10 // bit 2i+1 set: occupied
                } else {
                    0b01 // bit 2i set: free
                };
                bits[pos / 4] |= code << ((pos % 4) * 2);
            }
        }
        out.extend_from_slice(&bits);
        for pos in 0..8 {
            if let Some(c) = self.child(node, pos) {
                if self.has_children(c) {
                    self.write_node(c, out);
                }
            }
        }
    }

    pub fn write_bt(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.bt_bytes()).map_err(|e| DenseError::write(path, e))
    }
}

pub fn read_bt(path: impl AsRef<Path>) -> Result<OcTree> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| DenseError::io(path, e))?;
    parse_bt(&bytes, path)
}

/// Parse `.bt` bytes; a header `size` that differs from the nodes read is refused, as OctoMap
/// refuses it ("Tree size mismatch").
pub fn parse_bt(bytes: &[u8], path: &Path) -> Result<OcTree> {
    let err = |m: String| DenseError::format(path, m);
    let mut pos = 0;
    let mut line_no = 0;
    let (mut id, mut size, mut res) = (None, None, None);
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .ok_or_else(|| err("no 'data' line: truncated header".into()))?;
        line_no += 1;
        let line = String::from_utf8_lossy(&bytes[pos..end])
            .trim_end_matches('\r')
            .to_string();
        pos = end + 1;
        if line_no == 1 {
            if !line.starts_with(HEADER) {
                return Err(err(format!("line 1: not an OctoMap binary file (expected '{HEADER}')")));
            }
            continue;
        }
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let mut words = line.split_whitespace();
        match words.next() {
            Some("id") => id = words.next().map(str::to_string),
            Some("size") => {
                size = Some(
                    words
                        .next()
                        .and_then(|w| w.parse::<usize>().ok())
                        .ok_or_else(|| err(format!("line {line_no}: bad size '{line}'")))?,
                )
            }
            Some("res") => {
                res = Some(
                    words
                        .next()
                        .and_then(|w| w.parse::<f64>().ok())
                        .filter(|r| *r > 0.0 && r.is_finite())
                        .ok_or_else(|| err(format!("line {line_no}: bad resolution '{line}'")))?,
                )
            }
            Some("data") => break,
            _ => return Err(err(format!("line {line_no}: unknown header line '{line}'"))),
        }
    }
    match id.as_deref() {
        Some("OcTree") => {}
        Some(other) => return Err(err(format!("tree type '{other}': only OcTree .bt files are read"))),
        None => return Err(err("no 'id' line".into())),
    }
    let size = size.ok_or_else(|| err("no 'size' line".into()))?;
    let res = res.ok_or_else(|| err("no 'res' line".into()))?;
    let mut tree = OcTree::new(res);
    if size > 0 {
        let root = tree.new_root();
        let mut reader = Reader {
            data: &bytes[pos..],
            at: 0,
        };
        tree.read_node(root, &mut reader, 0)
            .map_err(|m| err(format!("{m} (byte {} of the data)", reader.at)))?;
        // Bytes after the tree are ignored, as OctoMap ignores them.
    }
    if tree.size() != size {
        return Err(err(format!(
            "tree size mismatch: {} nodes read, {size} in the header",
            tree.size()
        )));
    }
    Ok(tree)
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl OcTree {
    fn read_node(&mut self, node: u32, r: &mut Reader, depth: u32) -> std::result::Result<(), String> {
        if depth >= super::TREE_DEPTH {
            return Err("tree deeper than 16 levels".into());
        }
        let bits = r.data.get(r.at..r.at + 2).ok_or("truncated tree data")?;
        let bits = [bits[0], bits[1]];
        r.at += 2;
        let (min, max) = self.clamping_log_odds();
        let mut inner = Vec::new();
        for pos in 0..8 {
            let code = (bits[pos / 4] >> ((pos % 4) * 2)) & 0b11;
            if code == 0 {
                continue;
            }
            let c = self.create_child(node, pos);
            match code {
                0b01 => self.set_value(c, min),
                0b10 => self.set_value(c, max),
                _ => inner.push(c),
            }
        }
        for c in inner {
            self.read_node(c, r, depth + 1)?;
            let v = self.max_child_log_odds(c);
            self.set_value(c, v);
        }
        let v = self.max_child_log_odds(node);
        self.set_value(node, v);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn g6_matches_cpp_streams() {
        assert_eq!(format_g6(0.05), "0.05");
        assert_eq!(format_g6(0.1), "0.1");
        assert_eq!(format_g6(0.025), "0.025");
        assert_eq!(format_g6(1.0), "1");
        assert_eq!(format_g6(0.123456789), "0.123457");
        assert_eq!(format_g6(1e-7), "1e-07");
    }

    #[test]
    fn round_trip_and_size_check() {
        let mut t = OcTree::new(0.05);
        let cloud: Vec<[f32; 3]> = (0..50).map(|i| [1.0, i as f32 * 0.02 - 0.5, 0.3]).collect();
        t.insert_point_cloud(&cloud, [0.0, 0.0, 0.0], -1.0);
        let bytes = t.bt_bytes();
        let back = parse_bt(&bytes, Path::new("t.bt")).unwrap();
        assert_eq!(back.bt_bytes(), bytes);
        let text = String::from_utf8_lossy(&bytes);
        let wrong = text.replacen(
            &format!("size {}", back.size()),
            &format!("size {}", back.size() + 1),
            1,
        );
        let mut wrong_bytes = wrong.as_bytes()[..wrong.find("data\n").unwrap() + 5].to_vec();
        wrong_bytes.extend_from_slice(&bytes[text.find("data\n").unwrap() + 5..]);
        let e = parse_bt(&wrong_bytes, Path::new("w.bt")).unwrap_err();
        assert!(e.to_string().contains("tree size mismatch"), "{e}");
        let e = parse_bt(&bytes[..bytes.len() - 2], Path::new("c.bt")).unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
        assert!(parse_bt(b"hello\n", Path::new("x.bt")).is_err());
    }
}
