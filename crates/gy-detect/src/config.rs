//! YOLOv5 model YAML (`nc`, `depth_multiple`, `width_multiple`, `anchors`, `backbone` and
//! `head` rows `[from, number, module, args]`), and the eight shipped configurations of the
//! GY-SLAM paper's Table 4.

use crate::DetectError;
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

/// The shipped model configurations, by name (Table 4's rows).
pub const SHIPPED_MODELS: [(&str, &str); 8] = [
    ("yolov5s", include_str!("../models/yolov5s.yaml")),
    ("ghost", include_str!("../models/ghost.yaml")),
    ("ghost-coord", include_str!("../models/ghost-coord.yaml")),
    ("ghost-carafe", include_str!("../models/ghost-carafe.yaml")),
    ("ghost-coord-carafe", include_str!("../models/ghost-coord-carafe.yaml")),
    ("ghost-se", include_str!("../models/ghost-se.yaml")),
    ("ghost-coord-se", include_str!("../models/ghost-coord-se.yaml")),
    ("gy", include_str!("../models/gy.yaml")),
];

/// A module argument as the YAML writes it.
#[derive(Debug, Clone, PartialEq)]
pub enum Arg {
    Int(i64),
    Float(f64),
    Bool(bool),
    /// `None`.
    Null,
    /// A bare word: `nc`, `anchors`, `'nearest'`.
    Word(String),
    List(Vec<Arg>),
}

impl Arg {
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Arg::Int(v) => Some(*v),
            Arg::Float(v) if v.fract() == 0.0 => Some(*v as i64),
            _ => None,
        }
    }
}

/// One `[from, number, module, args]` row.
#[derive(Debug, Clone, PartialEq)]
pub struct LayerRow {
    pub from: Vec<i64>,
    pub number: i64,
    pub module: String,
    pub args: Vec<Arg>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    pub nc: usize,
    pub depth_multiple: f64,
    pub width_multiple: f64,
    /// Per output level, the anchors in pixels `[w0, h0, w1, h1, ...]`.
    pub anchors: Vec<Vec<f64>>,
    /// Backbone rows followed by head rows (layer indices run across both).
    pub layers: Vec<LayerRow>,
    /// Where the YAML came from (a file path or a shipped name), for messages.
    pub source: String,
}

fn arg(y: &Yaml) -> Arg {
    match y {
        Yaml::Integer(v) => Arg::Int(*v),
        Yaml::Real(s) => s.parse().map(Arg::Float).unwrap_or_else(|_| Arg::Word(s.clone())),
        Yaml::Boolean(b) => Arg::Bool(*b),
        Yaml::Null => Arg::Null,
        Yaml::String(s) => match s.as_str() {
            "None" => Arg::Null,
            "True" => Arg::Bool(true),
            "False" => Arg::Bool(false),
            w => Arg::Word(w.to_string()),
        },
        Yaml::Array(a) => Arg::List(a.iter().map(arg).collect()),
        other => Arg::Word(format!("{other:?}")),
    }
}

impl ModelConfig {
    /// A shipped model by name, or a YAML file by path.
    pub fn load(spec: &str) -> Result<ModelConfig, DetectError> {
        if let Some((name, text)) = SHIPPED_MODELS.iter().find(|(n, _)| *n == spec) {
            return Self::parse(text, name);
        }
        let path = Path::new(spec);
        if path.is_file() {
            let text = std::fs::read_to_string(path).map_err(|e| DetectError::Config {
                source_name: spec.to_string(),
                message: e.to_string(),
            })?;
            return Self::parse(&text, spec);
        }
        Err(DetectError::UnknownModel(spec.to_string()))
    }

    /// Parse model YAML; `source` names it in error messages.
    pub fn parse(text: &str, source: &str) -> Result<ModelConfig, DetectError> {
        let err = |message: String| DetectError::Config {
            source_name: source.to_string(),
            message,
        };
        let docs = YamlLoader::load_from_str(text).map_err(|e| err(e.to_string()))?;
        let doc = docs.first().ok_or_else(|| err("empty YAML".into()))?;
        let num = |key: &str| -> Result<f64, DetectError> {
            match &doc[key] {
                Yaml::Integer(v) => Ok(*v as f64),
                Yaml::Real(s) => s.parse().map_err(|_| err(format!("`{key}` is not a number"))),
                Yaml::BadValue => Err(err(format!("missing key `{key}`"))),
                _ => Err(err(format!("`{key}` is not a number"))),
            }
        };
        let nc = num("nc")?;
        if nc < 1.0 || nc.fract() != 0.0 {
            return Err(err(format!("`nc` must be a positive integer, got {nc}")));
        }
        let anchors = match &doc["anchors"] {
            Yaml::Array(levels) => levels
                .iter()
                .map(|l| match l {
                    Yaml::Array(v) => v
                        .iter()
                        .map(|x| match x {
                            Yaml::Integer(i) => Ok(*i as f64),
                            Yaml::Real(s) => s.parse().map_err(|_| err("anchor is not a number".into())),
                            _ => Err(err("anchor is not a number".into())),
                        })
                        .collect::<Result<Vec<f64>, _>>(),
                    _ => Err(err("`anchors` must be a list of lists".into())),
                })
                .collect::<Result<Vec<_>, _>>()?,
            Yaml::BadValue => return Err(err("missing key `anchors`".into())),
            _ => {
                return Err(err(
                    "`anchors` must be a list of lists (an anchor count is not supported)".into(),
                ))
            }
        };
        if anchors.is_empty()
            || anchors
                .iter()
                .any(|a| a.is_empty() || a.len() % 2 != 0 || a.len() != anchors[0].len())
        {
            return Err(err("every anchor level needs the same even number of values".into()));
        }
        let mut layers = Vec::new();
        for part in ["backbone", "head"] {
            let Yaml::Array(rows) = &doc[part] else {
                return Err(err(format!("missing or malformed `{part}`")));
            };
            for (k, row) in rows.iter().enumerate() {
                let where_ = format!("{part} row {k} (layer {})", layers.len());
                let Yaml::Array(r) = row else {
                    return Err(err(format!("{where_}: expected [from, number, module, args]")));
                };
                if r.len() != 4 {
                    return Err(err(format!(
                        "{where_}: expected [from, number, module, args], found {} items",
                        r.len()
                    )));
                }
                let from = match &r[0] {
                    Yaml::Integer(v) => vec![*v],
                    Yaml::Array(v) => v
                        .iter()
                        .map(|x| {
                            x.as_i64()
                                .ok_or_else(|| err(format!("{where_}: `from` must be integers")))
                        })
                        .collect::<Result<_, _>>()?,
                    _ => return Err(err(format!("{where_}: `from` must be an integer or a list"))),
                };
                let number = r[1]
                    .as_i64()
                    .ok_or_else(|| err(format!("{where_}: `number` must be an integer")))?;
                let module = r[2]
                    .as_str()
                    .ok_or_else(|| err(format!("{where_}: `module` must be a name")))?
                    .to_string();
                let args = match &r[3] {
                    Yaml::Array(a) => a.iter().map(arg).collect(),
                    _ => return Err(err(format!("{where_}: `args` must be a list"))),
                };
                layers.push(LayerRow {
                    from,
                    number,
                    module,
                    args,
                });
            }
        }
        Ok(ModelConfig {
            nc: nc as usize,
            depth_multiple: num("depth_multiple")?,
            width_multiple: num("width_multiple")?,
            anchors,
            layers,
            source: source.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_models_parse() {
        for (name, _) in SHIPPED_MODELS {
            let c = ModelConfig::load(name).unwrap();
            assert_eq!(c.nc, 3);
            assert_eq!(c.anchors.len(), 3);
            assert_eq!(c.layers.last().unwrap().module, "Detect", "{name}");
        }
        let gy = ModelConfig::load("gy").unwrap();
        assert_eq!(gy.layers.len(), 26);
        assert_eq!(
            gy.layers[12].args,
            vec![Arg::Int(2), Arg::Int(5), Arg::Int(3), Arg::Int(64)]
        );
        let y = ModelConfig::load("yolov5s").unwrap();
        assert_eq!(
            y.layers[11].args,
            vec![Arg::Null, Arg::Int(2), Arg::Word("nearest".into())]
        );
        assert_eq!(y.layers[13].args, vec![Arg::Int(512), Arg::Bool(false)]);
    }

    #[test]
    fn bad_yaml_is_named() {
        let e = ModelConfig::parse("nc: 3\n", "m.yaml").unwrap_err().to_string();
        assert!(e.starts_with("m.yaml: missing key"), "{e}");
        let text = SHIPPED_MODELS[0].1.replace("[-1, 3, C3, [128]]", "[-1, 3, C3]");
        let e = ModelConfig::parse(&text, "m.yaml").unwrap_err().to_string();
        assert!(
            e.contains("backbone row 2 (layer 2): expected [from, number, module, args], found 3"),
            "{e}"
        );
        assert!(matches!(ModelConfig::load("nope"), Err(DetectError::UnknownModel(_))));
    }
}
