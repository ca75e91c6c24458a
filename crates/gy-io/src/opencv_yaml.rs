//! The subset of YAML that OpenCV's `cv::FileStorage` reads and writes, as ORB-SLAM settings use it.
//!
//! Written by hand because general YAML crates reject OpenCV's `%YAML:1.0` header (YAML wants
//! `%YAML 1.0`), and they do not tell which line a value came from — which our error messages
//! must name. Supported: `key: value` mappings nested by indentation (keys may contain dots, as
//! `Camera.fx`), plain and quoted scalars, flow sequences `[a, b, ...]` spanning lines, block
//! sequences (`- item`), tags such as `!!opencv-matrix` (ignored), `#` comments, `---`/`...`.
//! Nested keys are flattened with `.`: `T_c1_c2: !!opencv-matrix {data: ..}` gives `T_c1_c2.data`.

use crate::IoError;
use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub enum YamlValue {
    Scalar {
        text: String,
        quoted: bool,
    },
    Sequence(Vec<String>),
    /// A mapping; its children follow as their own flattened entries.
    Mapping,
}

#[derive(Debug, Clone, PartialEq)]
pub struct YamlEntry {
    pub key: String,
    pub value: YamlValue,
    pub line: usize,
}

#[derive(Debug, Clone, Default)]
pub struct YamlDoc {
    pub entries: Vec<YamlEntry>,
}

impl YamlDoc {
    /// The last entry with this flattened key (a repeated key overrides, as in OpenCV).
    pub fn get(&self, key: &str) -> Option<&YamlEntry> {
        self.entries.iter().rev().find(|e| e.key == key)
    }

    pub fn parse(text: &str, path: &Path) -> Result<YamlDoc, IoError> {
        Parser {
            path,
            lines: text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).collect(),
            pos: 0,
        }
        .parse()
    }
}

struct Parser<'a> {
    path: &'a Path,
    lines: Vec<&'a str>,
    pos: usize,
}

/// Remove a `#` comment that is not inside quotes and starts the line or follows a blank.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut previous = ' ';
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && previous.is_whitespace() => return &line[..i],
            None => {}
        }
        previous = c;
    }
    line
}

fn unquote(text: &str) -> (String, bool) {
    let t = text.trim();
    for q in ['"', '\''] {
        if t.len() >= 2 && t.starts_with(q) && t.ends_with(q) {
            return (t[1..t.len() - 1].to_string(), true);
        }
    }
    (t.to_string(), false)
}

impl Parser<'_> {
    fn error(&self, line: usize, message: impl Into<String>) -> IoError {
        IoError::parse(self.path, line, message)
    }

    fn parse(mut self) -> Result<YamlDoc, IoError> {
        let mut doc = YamlDoc::default();
        // (indent, flattened key) of the mappings that enclose the current line.
        let mut stack: Vec<(usize, String)> = Vec::new();
        while self.pos < self.lines.len() {
            let line_no = self.pos + 1;
            let raw = self.lines[self.pos];
            self.pos += 1;
            if line_no == 1 && raw.starts_with("%YAML") {
                continue;
            }
            let line = strip_comment(raw);
            let content = line.trim();
            if content.is_empty() || content == "---" || content == "..." {
                continue;
            }
            let indent = line.len() - line.trim_start_matches([' ', '\t']).len();
            if line[..indent].contains('\t') {
                return Err(self.error(line_no, "tab in indentation (YAML allows spaces only)"));
            }
            while stack.last().is_some_and(|(i, _)| *i >= indent) {
                stack.pop();
            }
            let prefix = stack.last().map(|(_, k)| k.clone());
            if let Some(item) = content.strip_prefix('-').filter(|r| r.is_empty() || r.starts_with(' ')) {
                // A block-sequence item belongs to the enclosing key.
                let Some(parent) = prefix else {
                    return Err(self.error(line_no, "sequence item without a key"));
                };
                let (text, _) = unquote(item);
                match doc.entries.iter_mut().rev().find(|e| e.key == parent) {
                    Some(e) => match &mut e.value {
                        YamlValue::Sequence(items) => items.push(text),
                        v => *v = YamlValue::Sequence(vec![text]),
                    },
                    None => return Err(self.error(line_no, "sequence item without a key")),
                }
                continue;
            }
            let Some(colon) = content.find(':') else {
                return Err(self.error(line_no, format!("expected `key: value`, found `{content}`")));
            };
            let (key_text, _) = unquote(&content[..colon]);
            if key_text.is_empty() {
                return Err(self.error(line_no, "empty key"));
            }
            let key = match &prefix {
                Some(p) => format!("{p}.{key_text}"),
                None => key_text,
            };
            let mut value = content[colon + 1..].trim();
            if value.starts_with("!!") {
                // A tag such as `!!opencv-matrix`; the structure that follows is what matters.
                value = value
                    .split_once(char::is_whitespace)
                    .map_or("", |(_, rest)| rest.trim());
            }
            let value = if value.is_empty() {
                stack.push((indent, key.clone()));
                YamlValue::Mapping
            } else if value.starts_with('[') {
                YamlValue::Sequence(self.flow_sequence(value, line_no)?)
            } else if value.starts_with('{') {
                return Err(self.error(line_no, format!("flow mappings are not supported (key `{key}`)")));
            } else {
                let (text, quoted) = unquote(value);
                YamlValue::Scalar { text, quoted }
            };
            doc.entries.push(YamlEntry {
                key,
                value,
                line: line_no,
            });
        }
        Ok(doc)
    }

    /// A flow sequence starting on `first`, possibly continued on the following lines.
    fn flow_sequence(&mut self, first: &str, line_no: usize) -> Result<Vec<String>, IoError> {
        let mut text = first.to_string();
        while !text.contains(']') {
            if self.pos >= self.lines.len() {
                return Err(self.error(line_no, "unterminated `[` sequence"));
            }
            text.push(' ');
            text.push_str(strip_comment(self.lines[self.pos]).trim());
            self.pos += 1;
        }
        let close = text.find(']').unwrap_or(text.len());
        if !text[close + 1..].trim().is_empty() {
            return Err(self.error(line_no, "unexpected text after `]`"));
        }
        Ok(text[1..close]
            .split(',')
            .map(|s| unquote(s).0)
            .filter(|s| !s.is_empty())
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn scalar(doc: &YamlDoc, key: &str) -> String {
        match &doc.get(key).unwrap().value {
            YamlValue::Scalar { text, .. } => text.clone(),
            v => panic!("{key}: {v:?}"),
        }
    }

    #[test]
    fn reads_orbslam_style_files() {
        let text = "%YAML:1.0\r\n\r\n# comment\nFile.version: \"1.0\"\nCamera.type: \"PinHole\" # trailing\nCamera1.fx: 535.4\nViewer.PointSize:2\nStereo.T_c1_c2: !!opencv-matrix\n  rows: 4\n  cols: 4\n  dt: f\n  data: [0.99, 0.01,\n         0.02, 1.0]\nORBextractor.nFeatures: 1000\nlist:\n  - 1\n  - \"two\"\n";
        let doc = YamlDoc::parse(text, &PathBuf::from("s.yaml")).unwrap();
        assert_eq!(scalar(&doc, "File.version"), "1.0");
        assert_eq!(scalar(&doc, "Camera.type"), "PinHole");
        assert_eq!(scalar(&doc, "Camera1.fx"), "535.4");
        assert_eq!(scalar(&doc, "Viewer.PointSize"), "2");
        assert_eq!(scalar(&doc, "Stereo.T_c1_c2.dt"), "f");
        assert_eq!(
            doc.get("Stereo.T_c1_c2.data").unwrap().value,
            YamlValue::Sequence(vec!["0.99".into(), "0.01".into(), "0.02".into(), "1.0".into()])
        );
        assert_eq!(doc.get("ORBextractor.nFeatures").unwrap().line, 14);
        assert_eq!(
            doc.get("list").unwrap().value,
            YamlValue::Sequence(vec!["1".into(), "two".into()])
        );
    }

    #[test]
    fn errors_name_the_line() {
        let e = YamlDoc::parse("%YAML:1.0\nCamera.fx 500\n", &PathBuf::from("s.yaml")).unwrap_err();
        assert_eq!(e.to_string(), "s.yaml:2: expected `key: value`, found `Camera.fx 500`");
        let e = YamlDoc::parse("a: [1, 2\n", &PathBuf::from("s.yaml")).unwrap_err();
        assert_eq!(e.to_string(), "s.yaml:1: unterminated `[` sequence");
    }
}
