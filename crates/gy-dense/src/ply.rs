//! PLY files: write binary little-endian `x y z red green blue` vertices (Open3D, CloudCompare,
//! MeshLab read them); read ascii and binary (either byte order) vertex elements with any
//! scalar property layout that has x, y and z. Hand-written rather than with a PLY crate:
//! the generic property maps of those crates cost an allocation per point on clouds of
//! millions, and only the vertex element matters here.

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn decode(self, b: &[u8], big: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().unwrap();
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => num!(i16, 2),
            Scalar::U16 => num!(u16, 2),
            Scalar::I32 => num!(i32, 4),
            Scalar::U32 => num!(u32, 4),
            Scalar::F32 => num!(f32, 4),
            Scalar::F64 => num!(f64, 8),
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Little,
    Big,
}

pub fn read_ply(path: impl AsRef<Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| DenseError::io(path, e))?;
    parse_ply(&bytes, path)
}

/// Parse PLY bytes; `path` names the source in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let err = |m: String| DenseError::format(path, m);
    let mut pos = 0;
    let mut line_no = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .ok_or_else(|| err("no end_header line: not a PLY file or truncated header".into()))?;
        line_no += 1;
        let line = String::from_utf8_lossy(&bytes[pos..end]).trim().to_string();
        pos = end + 1;
        let words: Vec<&str> = line.split_whitespace().collect();
        let bad = |m: &str| err(format!("line {line_no}: {m}: '{line}'"));
        match words.first().copied() {
            _ if line_no == 1 => {
                if line != "ply" {
                    return Err(err("line 1: not a PLY file (no 'ply' magic)".into()));
                }
            }
            Some("format") => {
                format = Some(match words.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Little,
                    Some("binary_big_endian") => Format::Big,
                    _ => return Err(bad("unknown format")),
                })
            }
            Some("comment") | Some("obj_info") | None => {}
            Some("element") => {
                let (Some(name), Some(count)) = (words.get(1), words.get(2).and_then(|c| c.parse().ok())) else {
                    return Err(bad("element needs a name and a count"));
                };
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    properties: Vec::new(),
                });
            }
            Some("property") => {
                let element = elements.last_mut().ok_or_else(|| bad("property before any element"))?;
                let property = if words.get(1) == Some(&"list") {
                    match (
                        words.get(2).and_then(|t| Scalar::parse(t)),
                        words.get(3).and_then(|t| Scalar::parse(t)),
                        words.get(4),
                    ) {
                        (Some(c), Some(i), Some(n)) => Property::List(n.to_string(), c, i),
                        _ => return Err(bad("unknown list property type")),
                    }
                } else {
                    match (words.get(1).and_then(|t| Scalar::parse(t)), words.get(2)) {
                        (Some(t), Some(n)) => Property::Scalar(n.to_string(), t),
                        _ => return Err(bad("unknown property type")),
                    }
                };
                element.properties.push(property);
            }
            Some("end_header") => break,
            Some(_) => return Err(bad("unknown header line")),
        }
    }
    let format = format.ok_or_else(|| err("no format line".into()))?;
    let mut data = &bytes[pos..];
    let mut text_rows = std::str::from_utf8(data).ok().map(|t| t.lines());
    if format == Format::Ascii && text_rows.is_none() {
        return Err(err("ascii data is not text".into()));
    }
    for element in &elements {
        if element.name != "vertex" {
            // Skip an element that comes before the vertices.
            for row in 0..element.count {
                match format {
                    Format::Ascii => {
                        text_rows
                            .as_mut()
                            .unwrap()
                            .next()
                            .ok_or_else(|| err(format!("truncated in element {} at row {row}", element.name)))?;
                    }
                    _ => {
                        data = skip_binary_row(data, element, format == Format::Big)
                            .ok_or_else(|| err(format!("truncated in element {} at row {row}", element.name)))?
                    }
                }
            }
            continue;
        }
        let mut column = std::collections::HashMap::new();
        let mut offset = 0;
        for (k, p) in element.properties.iter().enumerate() {
            match p {
                Property::Scalar(name, t) => {
                    column.insert(name.as_str(), (k, offset, *t));
                    offset += t.size();
                }
                Property::List(name, ..) => {
                    return Err(err(format!("vertex property list '{name}' is not supported")));
                }
            }
        }
        let row_bytes = offset;
        let (Some(x), Some(y), Some(z)) = (column.get("x"), column.get("y"), column.get("z")) else {
            let names: Vec<String> = element
                .properties
                .iter()
                .map(|p| match p {
                    Property::Scalar(n, _) | Property::List(n, ..) => n.clone(),
                })
                .collect();
            return Err(err(format!(
                "unknown vertex layout [{}]: x, y and z are needed",
                names.join(" ")
            )));
        };
        let rgb = match (column.get("red"), column.get("green"), column.get("blue")) {
            (Some(r), Some(g), Some(b)) => Some([*r, *g, *b]),
            _ => None,
        };
        let n = element.count;
        let mut cloud = PointCloud {
            points: Vec::with_capacity(n),
            colors: rgb.map(|_| Vec::with_capacity(n)),
        };
        let xyz = [*x, *y, *z];
        match format {
            Format::Ascii => {
                let rows = text_rows.as_mut().unwrap();
                for i in 0..n {
                    let line = rows
                        .next()
                        .ok_or_else(|| err(format!("truncated: {n} vertices announced, {i} present")))?;
                    let words: Vec<&str> = line.split_whitespace().collect();
                    if words.len() != element.properties.len() {
                        return Err(err(format!(
                            "vertex {i}: {} values, {} expected",
                            words.len(),
                            element.properties.len()
                        )));
                    }
                    let value = |k: usize| -> Result<f64> {
                        words[k]
                            .parse::<f64>()
                            .map_err(|_| err(format!("vertex {i}: '{}' is not a number", words[k])))
                    };
                    cloud.points.push([
                        value(xyz[0].0)? as f32,
                        value(xyz[1].0)? as f32,
                        value(xyz[2].0)? as f32,
                    ]);
                    if let (Some(c), Some(rgb)) = (&mut cloud.colors, rgb) {
                        c.push([value(rgb[0].0)? as u8, value(rgb[1].0)? as u8, value(rgb[2].0)? as u8]);
                    }
                }
            }
            _ => {
                let big = format == Format::Big;
                if data.len() < n * row_bytes {
                    return Err(err(format!(
                        "truncated: {n} vertices need {} bytes, the file has {}",
                        n * row_bytes,
                        data.len()
                    )));
                }
                for i in 0..n {
                    let row = &data[i * row_bytes..];
                    let v = |c: &(usize, usize, Scalar)| c.2.decode(&row[c.1..], big);
                    cloud
                        .points
                        .push([v(&xyz[0]) as f32, v(&xyz[1]) as f32, v(&xyz[2]) as f32]);
                    if let (Some(c), Some(rgb)) = (&mut cloud.colors, rgb) {
                        c.push([v(&rgb[0]) as u8, v(&rgb[1]) as u8, v(&rgb[2]) as u8]);
                    }
                }
            }
        }
        return Ok(cloud);
    }
    Err(err("no vertex element".into()))
}

fn skip_binary_row<'a>(data: &'a [u8], element: &Element, big: bool) -> Option<&'a [u8]> {
    let mut at = 0;
    for p in &element.properties {
        match p {
            Property::Scalar(_, t) => at += t.size(),
            Property::List(_, count, item) => {
                let n = count.decode(data.get(at..at + count.size())?, big) as usize;
                at += count.size() + n * item.size();
            }
        }
    }
    data.get(at..)
}

/// PLY bytes, binary little-endian, float x y z and (for a coloured cloud) uchar red green blue.
pub fn ply_bytes(cloud: &PointCloud) -> Vec<u8> {
    let colored = cloud.colors.is_some();
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by gyslam\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n{}end_header\n",
        cloud.len(),
        if colored {
            "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        } else {
            ""
        }
    )
    .into_bytes();
    for i in 0..cloud.len() {
        for v in cloud.points[i] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if colored {
            out.extend_from_slice(&cloud.color(i));
        }
    }
    out
}

pub fn write_ply(path: impl AsRef<Path>, cloud: &PointCloud) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, ply_bytes(cloud)).map_err(|e| DenseError::write(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_round_trip_and_ascii() {
        let c = PointCloud {
            points: vec![[0.5, -1.0, 2.0], [3.0, 4.0, 5.0]],
            colors: Some(vec![[1, 2, 3], [250, 251, 252]]),
        };
        assert_eq!(parse_ply(&ply_bytes(&c), Path::new("c.ply")).unwrap(), c);
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\nproperty float nx\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n1 2 3 0.5\n";
        let a = parse_ply(text.as_bytes(), Path::new("a.ply")).unwrap();
        assert_eq!(a.points, vec![[1.0, 2.0, 3.0]]);
        assert!(a.colors.is_none());
    }

    #[test]
    fn truncated_and_odd_files_are_errors() {
        let c = PointCloud::from_points(vec![[0.0; 3]; 4]);
        let bytes = ply_bytes(&c);
        let e = parse_ply(&bytes[..bytes.len() - 1], Path::new("t.ply")).unwrap_err();
        assert!(e.to_string().contains("t.ply: truncated"), "{e}");
        let e = parse_ply(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float a\nend_header\n1\n",
            Path::new("u.ply"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown vertex layout [a]"), "{e}");
        assert!(parse_ply(b"PK\x03\x04", Path::new("z.ply")).is_err());
    }
}
