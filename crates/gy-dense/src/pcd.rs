//! PCD files (PCL's format, v0.7): read ascii, binary and binary_compressed with any field
//! layout that has x, y and z (rgb/rgba optional, other fields skipped); write binary with
//! `x y z rgb` (colour packed as PCL does, 0x00RRGGBB in a float's bytes).

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{DenseError, Result};
use crate::lzf;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Float,
    Signed,
    Unsigned,
}

#[derive(Debug, Clone)]
struct Field {
    name: String,
    size: usize,
    kind: Kind,
    count: usize,
    /// Byte offset of the field within one point (binary layouts).
    offset: usize,
}

impl Field {
    fn bytes(&self) -> usize {
        self.size * self.count
    }

    /// The first element of this field from little-endian bytes, as f64.
    fn decode(&self, b: &[u8]) -> f64 {
        match (self.kind, self.size) {
            (Kind::Float, 4) => f32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            (Kind::Float, 8) => f64::from_le_bytes(b[..8].try_into().unwrap()),
            (Kind::Unsigned, 1) => b[0] as f64,
            (Kind::Unsigned, 2) => u16::from_le_bytes(b[..2].try_into().unwrap()) as f64,
            (Kind::Unsigned, 4) => u32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            (Kind::Signed, 1) => b[0] as i8 as f64,
            (Kind::Signed, 2) => i16::from_le_bytes(b[..2].try_into().unwrap()) as f64,
            (Kind::Signed, 4) => i32::from_le_bytes(b[..4].try_into().unwrap()) as f64,
            (Kind::Unsigned, 8) => u64::from_le_bytes(b[..8].try_into().unwrap()) as f64,
            (Kind::Signed, 8) => i64::from_le_bytes(b[..8].try_into().unwrap()) as f64,
            _ => f64::NAN, // refused when the header is read
        }
    }
}

#[derive(Debug)]
struct Header {
    fields: Vec<Field>,
    points: usize,
    data: String,
    /// Byte offset of the data after the `DATA` line.
    data_start: usize,
    point_bytes: usize,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let err = |line: usize, m: String| DenseError::format(path, format!("line {line}: {m}"));
    let mut pos = 0;
    let mut line_no = 0;
    let (mut names, mut sizes, mut types, mut counts) = (None, None, None, None);
    let (mut width, mut height, mut points) = (None, None, None);
    loop {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e)
            .ok_or_else(|| DenseError::format(path, "no DATA line: not a PCD file or truncated header"))?;
        line_no += 1;
        let line = std::str::from_utf8(&bytes[pos..end])
            .map_err(|_| err(line_no, "header line is not text".into()))?
            .trim();
        pos = end + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut words = line.split_whitespace();
        let key = words.next().unwrap_or("");
        let rest: Vec<&str> = words.collect();
        let numbers = |what: &str| -> Result<Vec<usize>> {
            rest.iter()
                .map(|w| {
                    w.parse::<usize>()
                        .map_err(|_| err(line_no, format!("{what}: '{w}' is not a count")))
                })
                .collect()
        };
        match key {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect::<Vec<_>>()),
            "SIZE" => sizes = Some(numbers("SIZE")?),
            "TYPE" => types = Some(rest.iter().map(|s| s.to_string()).collect::<Vec<_>>()),
            "COUNT" => counts = Some(numbers("COUNT")?),
            "WIDTH" => width = numbers("WIDTH")?.first().copied(),
            "HEIGHT" => height = numbers("HEIGHT")?.first().copied(),
            "POINTS" => points = numbers("POINTS")?.first().copied(),
            "DATA" => {
                let data = rest.first().copied().unwrap_or("").to_string();
                if !matches!(data.as_str(), "ascii" | "binary" | "binary_compressed") {
                    return Err(err(
                        line_no,
                        format!("unknown DATA kind '{data}' (ascii, binary, binary_compressed)"),
                    ));
                }
                let names = names.ok_or_else(|| err(line_no, "no FIELDS line".into()))?;
                let sizes = sizes.ok_or_else(|| err(line_no, "no SIZE line".into()))?;
                let types = types.ok_or_else(|| err(line_no, "no TYPE line".into()))?;
                let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
                if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
                    return Err(err(
                        line_no,
                        format!(
                            "{} FIELDS but {} SIZE, {} TYPE, {} COUNT entries",
                            names.len(),
                            sizes.len(),
                            types.len(),
                            counts.len()
                        ),
                    ));
                }
                let mut fields = Vec::new();
                let mut offset = 0;
                for i in 0..names.len() {
                    let kind = match types[i].as_str() {
                        "F" => Kind::Float,
                        "I" => Kind::Signed,
                        "U" => Kind::Unsigned,
                        t => return Err(err(line_no, format!("field {}: unknown TYPE '{t}'", names[i]))),
                    };
                    let ok = match kind {
                        Kind::Float => matches!(sizes[i], 4 | 8),
                        _ => matches!(sizes[i], 1 | 2 | 4 | 8),
                    };
                    if !ok || counts[i] == 0 {
                        return Err(err(
                            line_no,
                            format!(
                                "field {}: unsupported SIZE {} TYPE {} COUNT {}",
                                names[i], sizes[i], types[i], counts[i]
                            ),
                        ));
                    }
                    fields.push(Field {
                        name: names[i].clone(),
                        size: sizes[i],
                        kind,
                        count: counts[i],
                        offset,
                    });
                    offset += sizes[i] * counts[i];
                }
                let points = match (points, width, height) {
                    (Some(p), _, _) => p,
                    (None, Some(w), Some(h)) => w * h,
                    (None, Some(w), None) => w,
                    _ => return Err(err(line_no, "no POINTS (or WIDTH and HEIGHT) line".into())),
                };
                return Ok(Header {
                    fields,
                    points,
                    data,
                    data_start: pos,
                    point_bytes: offset,
                });
            }
            other => return Err(err(line_no, format!("unknown header key '{other}'"))),
        }
    }
}

/// Read a PCD file.
pub fn read_pcd(path: impl AsRef<Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| DenseError::io(path, e))?;
    parse_pcd(&bytes, path)
}

/// Parse PCD bytes; `path` names the source in errors.
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let header = parse_header(bytes, path)?;
    let find = |name: &str| header.fields.iter().position(|f| f.name == name);
    let (x, y, z) = match (find("x"), find("y"), find("z")) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => {
            let names: Vec<&str> = header.fields.iter().map(|f| f.name.as_str()).collect();
            return Err(DenseError::format(
                path,
                format!("unknown field layout [{}]: x, y and z are needed", names.join(" ")),
            ));
        }
    };
    let rgb = find("rgb")
        .or_else(|| find("rgba"))
        .filter(|&i| header.fields[i].size == 4);
    let n = header.points;
    let data = &bytes[header.data_start..];
    let mut cloud = PointCloud {
        points: Vec::with_capacity(n),
        colors: rgb.map(|_| Vec::with_capacity(n)),
    };
    match header.data.as_str() {
        "ascii" => read_ascii(&header, data, path, [x, y, z], rgb, &mut cloud)?,
        "binary" => {
            let need = n * header.point_bytes;
            if data.len() < need {
                return Err(DenseError::format(
                    path,
                    format!(
                        "truncated: {n} points need {need} bytes of data, the file has {}",
                        data.len()
                    ),
                ));
            }
            for i in 0..n {
                let row = &data[i * header.point_bytes..(i + 1) * header.point_bytes];
                let at = |f: usize| &row[header.fields[f].offset..];
                push_point(&mut cloud, &header, [x, y, z], [at(x), at(y), at(z)], rgb.map(at));
            }
        }
        _ => {
            // binary_compressed: sizes, then LZF of the fields one after another (structure of arrays).
            if data.len() < 8 {
                return Err(DenseError::format(
                    path,
                    "truncated: binary_compressed data has no size words",
                ));
            }
            let compressed = u32::from_le_bytes(data[0..4].try_into().unwrap()) as usize;
            let raw = u32::from_le_bytes(data[4..8].try_into().unwrap()) as usize;
            let stream = data.get(8..8 + compressed).ok_or_else(|| {
                DenseError::format(
                    path,
                    format!(
                        "truncated: {compressed} compressed bytes announced, {} present",
                        data.len() - 8
                    ),
                )
            })?;
            if raw != n * header.point_bytes {
                return Err(DenseError::format(
                    path,
                    format!(
                        "binary_compressed: {raw} bytes announced, {n} points of {} bytes expected",
                        header.point_bytes
                    ),
                ));
            }
            let soa = lzf::decompress(stream, raw).map_err(|m| DenseError::format(path, m))?;
            // Start of each field's block.
            let mut starts = Vec::new();
            let mut s = 0;
            for f in &header.fields {
                starts.push(s);
                s += f.bytes() * n;
            }
            for i in 0..n {
                let at = |f: usize| &soa[starts[f] + i * header.fields[f].bytes()..];
                push_point(&mut cloud, &header, [x, y, z], [at(x), at(y), at(z)], rgb.map(at));
            }
        }
    }
    Ok(cloud)
}

/// Append one point from the bytes of its x, y, z (fields `which`) and packed rgb fields.
fn push_point(cloud: &mut PointCloud, header: &Header, which: [usize; 3], xyz: [&[u8]; 3], rgb: Option<&[u8]>) {
    let f = |k: usize| header.fields[which[k]].decode(xyz[k]) as f32;
    cloud.points.push([f(0), f(1), f(2)]);
    // PCL packs colour as 0x00RRGGBB, little-endian: the bytes are b, g, r.
    if let (Some(colors), Some(b)) = (&mut cloud.colors, rgb) {
        colors.push([b[2], b[1], b[0]]);
    }
}

fn read_ascii(
    header: &Header,
    data: &[u8],
    path: &Path,
    xyz: [usize; 3],
    rgb: Option<usize>,
    cloud: &mut PointCloud,
) -> Result<()> {
    let text = std::str::from_utf8(data).map_err(|_| DenseError::format(path, "ascii data is not text"))?;
    // Column of each field's first element.
    let mut column = Vec::new();
    let mut c = 0;
    for f in &header.fields {
        column.push(c);
        c += f.count;
    }
    let columns = c;
    let mut rows = text.lines().filter(|l| !l.trim().is_empty());
    for i in 0..header.points {
        let line = rows.next().ok_or_else(|| {
            DenseError::format(
                path,
                format!("truncated: {} points announced, {i} present", header.points),
            )
        })?;
        let words: Vec<&str> = line.split_whitespace().collect();
        if words.len() != columns {
            return Err(DenseError::format(
                path,
                format!("point {i}: {} values, {columns} expected", words.len()),
            ));
        }
        let value = |f: usize| -> Result<f64> {
            let w = words[column[f]];
            w.parse::<f64>()
                .or_else(|_| {
                    if w.eq_ignore_ascii_case("nan") {
                        Ok(f64::NAN)
                    } else {
                        Err(())
                    }
                })
                .map_err(|_| DenseError::format(path, format!("point {i}: '{w}' is not a number")))
        };
        cloud
            .points
            .push([value(xyz[0])? as f32, value(xyz[1])? as f32, value(xyz[2])? as f32]);
        if let (Some(colors), Some(f)) = (&mut cloud.colors, rgb) {
            // PCL writes a float rgb field as the float whose bytes are the packed colour.
            let v = value(f)?;
            let packed = match header.fields[f].kind {
                Kind::Float => (v as f32).to_bits(),
                _ => v as u32,
            };
            colors.push([(packed >> 16) as u8, (packed >> 8) as u8, packed as u8]);
        }
    }
    Ok(())
}

/// PCD bytes, binary, `x y z` plus `rgb` when the cloud is coloured.
pub fn pcd_bytes(cloud: &PointCloud) -> Vec<u8> {
    let n = cloud.len();
    let colored = cloud.colors.is_some();
    let (fields, size, types, count) = if colored {
        ("x y z rgb", "4 4 4 4", "F F F F", "1 1 1 1")
    } else {
        ("x y z", "4 4 4", "F F F", "1 1 1")
    };
    let mut out = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {types}\nCOUNT {count}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    .into_bytes();
    out.reserve(n * if colored { 16 } else { 12 });
    for i in 0..n {
        for v in cloud.points[i] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if colored {
            let c = cloud.color(i);
            let packed = ((c[0] as u32) << 16) | ((c[1] as u32) << 8) | c[2] as u32;
            out.extend_from_slice(&packed.to_le_bytes());
        }
    }
    out
}

pub fn write_pcd(path: impl AsRef<Path>, cloud: &PointCloud) -> Result<()> {
    let path = path.as_ref();
    std::fs::write(path, pcd_bytes(cloud)).map_err(|e| DenseError::write(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        PointCloud {
            points: vec![[0.0, 1.0, 2.0], [-1.5, 0.25, 3.0]],
            colors: Some(vec![[255, 0, 10], [1, 2, 3]]),
        }
    }

    #[test]
    fn binary_round_trip() {
        let c = sample();
        assert_eq!(parse_pcd(&pcd_bytes(&c), Path::new("t.pcd")).unwrap(), c);
        let plain = PointCloud::from_points(c.points.clone());
        assert_eq!(parse_pcd(&pcd_bytes(&plain), Path::new("t.pcd")).unwrap(), plain);
    }

    #[test]
    fn ascii_with_extra_fields() {
        let text = "VERSION .7\nFIELDS x y z normal_x rgb\nSIZE 4 4 4 4 4\nTYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3 0.5 16711680\n4 5 6 0.5 255\n";
        let c = parse_pcd(text.as_bytes(), Path::new("a.pcd")).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(c.colors.unwrap(), vec![[255, 0, 0], [0, 0, 255]]);
    }

    #[test]
    fn truncated_and_unknown_layouts_are_errors() {
        let bytes = pcd_bytes(&sample());
        let e = parse_pcd(&bytes[..bytes.len() - 3], Path::new("cut.pcd")).unwrap_err();
        assert!(e.to_string().contains("cut.pcd: truncated"), "{e}");
        let text = "FIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
        let e = parse_pcd(text.as_bytes(), Path::new("u.pcd")).unwrap_err();
        assert!(e.to_string().contains("unknown field layout [a b c]"), "{e}");
        let e = parse_pcd(b"FIELDS x y z\n", Path::new("h.pcd")).unwrap_err();
        assert!(e.to_string().contains("no DATA line"), "{e}");
    }
}
