//! YOLO dataset files as ultralytics/yolov5 reads and writes them: label files (`class cx cy w
//! h`, normalised), prediction files as detect.py writes them with `--save-txt --save-conf`
//! (`class cx cy w h conf`), and `data.yaml` (`path`, `train`, `val`, `nc`, `names` as a list or
//! an index map).

use std::path::Path;

use yaml_rust2::{Yaml, YamlLoader};

use crate::metrics::{Box2, Label, Prediction};

#[derive(Debug, thiserror::Error)]
pub enum YoloFileError {
    #[error("{path}:{line}: {message}")]
    Line { path: String, line: usize, message: String },
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

fn fields(path: &Path, n: usize, text: &str) -> Result<Vec<(usize, Vec<f64>)>, YoloFileError> {
    fields_of(path, &[n], text)
}

fn fields_of(path: &Path, counts: &[usize], text: &str) -> Result<Vec<(usize, Vec<f64>)>, YoloFileError> {
    let mut rows = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bad = |message: String| YoloFileError::Line {
            path: path.display().to_string(),
            line: k + 1,
            message,
        };
        let values: Vec<f64> = line
            .split_whitespace()
            .map(|v| v.parse::<f64>().map_err(|_| bad(format!("`{v}` is not a number"))))
            .collect::<Result<_, _>>()?;
        if !counts.contains(&values.len()) {
            let want = counts.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(" or ");
            return Err(bad(format!("expected {want} values, found {}", values.len())));
        }
        if values[0] < 0.0 || values[0].fract() != 0.0 {
            return Err(bad(format!("class `{}` is not a class index", values[0])));
        }
        if values.iter().any(|v| !v.is_finite()) || values[3] < 0.0 || values[4] < 0.0 {
            return Err(bad("box sizes must be finite and not negative".into()));
        }
        rows.push((k + 1, values));
    }
    Ok(rows)
}

/// A YOLO label file: one `class cx cy w h` per line.
pub fn parse_labels(path: &Path, text: &str) -> Result<Vec<Label>, YoloFileError> {
    Ok(fields(path, 5, text)?
        .into_iter()
        .map(|(_, v)| Label {
            class: v[0] as usize,
            bbox: Box2::from_xywh(v[1], v[2], v[3], v[4]),
        })
        .collect())
}

/// A prediction file as detect.py `--save-txt --save-conf` writes it: `class cx cy w h conf`.
/// Returned by descending confidence (the order NMS gives, which matching depends on).
pub fn parse_predictions(path: &Path, text: &str) -> Result<Vec<Prediction>, YoloFileError> {
    let mut out: Vec<Prediction> = fields(path, 6, text)?
        .into_iter()
        .map(|(_, v)| Prediction {
            bbox: Box2::from_xywh(v[1], v[2], v[3], v[4]),
            conf: v[5],
            class: v[0] as usize,
        })
        .collect();
    out.sort_by(|a, b| b.conf.total_cmp(&a.conf));
    Ok(out)
}

/// A detections file from any detector: YOLO label lines with an optional confidence column
/// (`class cx cy w h [conf]`, normalised; confidence 1 when absent).
pub fn parse_detections(path: &Path, text: &str) -> Result<Vec<Prediction>, YoloFileError> {
    Ok(fields_of(path, &[5, 6], text)?
        .into_iter()
        .map(|(_, v)| Prediction {
            bbox: Box2::from_xywh(v[1], v[2], v[3], v[4]),
            conf: v.get(5).copied().unwrap_or(1.0),
            class: v[0] as usize,
        })
        .collect())
}

/// The parts of a `data.yaml` that evaluation and training read.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DataYaml {
    pub path: Option<String>,
    pub train: Option<String>,
    pub val: Option<String>,
    pub nc: Option<usize>,
    pub names: Vec<String>,
}

pub fn parse_data_yaml(path: &Path, text: &str) -> Result<DataYaml, YoloFileError> {
    let bad = |message: String| YoloFileError::File {
        path: path.display().to_string(),
        message,
    };
    let docs = YamlLoader::load_from_str(text).map_err(|e| bad(e.to_string()))?;
    let doc = docs.first().ok_or_else(|| bad("empty file".into()))?;
    let text_of = |key: &str| doc[key].as_str().map(str::to_string);
    let names = match &doc["names"] {
        Yaml::Array(items) => items
            .iter()
            .map(|v| match v {
                Yaml::String(s) => Ok(s.clone()),
                other => Err(bad(format!("`names` entries must be strings, found {other:?}"))),
            })
            .collect::<Result<Vec<_>, _>>()?,
        Yaml::Hash(map) => {
            let mut pairs: Vec<(i64, String)> = map
                .iter()
                .map(|(k, v)| match (k.as_i64(), v.as_str()) {
                    (Some(i), Some(s)) => Ok((i, s.to_string())),
                    _ => Err(bad("`names` as a map must be `index: name`".into())),
                })
                .collect::<Result<_, _>>()?;
            pairs.sort();
            if pairs.iter().enumerate().any(|(k, (i, _))| *i != k as i64) {
                return Err(bad("`names` indices must be 0, 1, 2, ...".into()));
            }
            pairs.into_iter().map(|(_, s)| s).collect()
        }
        Yaml::BadValue => Vec::new(),
        other => return Err(bad(format!("`names` must be a list or a map, found {other:?}"))),
    };
    let nc = match &doc["nc"] {
        Yaml::Integer(n) if *n > 0 => Some(*n as usize),
        Yaml::BadValue => None,
        other => return Err(bad(format!("`nc` must be a positive integer, found {other:?}"))),
    };
    if let Some(n) = nc {
        if !names.is_empty() && names.len() != n {
            return Err(bad(format!("nc is {n} but {} names are given", names.len())));
        }
    }
    Ok(DataYaml {
        path: text_of("path"),
        train: text_of("train"),
        val: text_of("val"),
        nc,
        names,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_predictions_and_data_yaml() {
        let p = Path::new("a.txt");
        let l = parse_labels(p, "0 0.5 0.5 0.2 0.4\n\n2 0.1 0.2 0.05 0.05\n").unwrap();
        assert_eq!(l.len(), 2);
        assert_eq!(l[1].class, 2);
        assert!((l[0].bbox.x1 - 0.4).abs() < 1e-12 && (l[0].bbox.y2 - 0.7).abs() < 1e-12);
        let preds = parse_predictions(p, "1 0.5 0.5 0.1 0.1 0.3\n1 0.2 0.2 0.1 0.1 0.9\n").unwrap();
        assert_eq!(preds[0].conf, 0.9, "sorted by confidence");
        let e = parse_labels(p, "0 0.5 0.5 0.2\n").unwrap_err().to_string();
        assert!(e.starts_with("a.txt:1:"), "{e}");
        let e = parse_labels(p, "0 0.5 x 0.2 0.3\n").unwrap_err().to_string();
        assert!(e.contains("`x`"), "{e}");
        let d = parse_data_yaml(
            Path::new("d.yaml"),
            "path: /data\ntrain: images/train\nval: images/val\nnc: 3\nnames: [person, robot, package]\n",
        )
        .unwrap();
        assert_eq!(d.names, ["person", "robot", "package"]);
        assert_eq!(d.nc, Some(3));
        let d = parse_data_yaml(Path::new("d.yaml"), "names:\n  0: person\n  1: robot\n").unwrap();
        assert_eq!(d.names, ["person", "robot"]);
        assert!(parse_data_yaml(Path::new("d.yaml"), "nc: 2\nnames: [a]\n").is_err());
        let d = parse_detections(p, "0 0.5 0.5 0.2 0.2\n1 0.5 0.5 0.2 0.2 0.4\n").unwrap();
        assert_eq!((d[0].conf, d[1].conf), (1.0, 0.4));
        assert!(parse_detections(p, "0 0.5 0.5 0.2 0.2 0.4 9\n").is_err());
    }
}
