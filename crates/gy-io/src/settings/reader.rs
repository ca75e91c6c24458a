//! Typed access to a settings file's keys: every error names the file, the line and the key.

use crate::opencv_yaml::{YamlDoc, YamlValue};
use crate::{IoError, Result};
use std::path::Path;

/// A settings file's keys, read with errors that name the file, the line and the key.
pub(super) struct Reader<'a> {
    pub(super) doc: YamlDoc,
    pub(super) path: &'a Path,
}

impl Reader<'_> {
    pub(super) fn scalar(&self, key: &str) -> Result<Option<(String, usize)>> {
        match self.doc.get(key) {
            None => Ok(None),
            Some(e) => match &e.value {
                YamlValue::Scalar { text, .. } => Ok(Some((text.clone(), e.line))),
                _ => Err(IoError::parse(
                    self.path,
                    e.line,
                    format!("`{key}` must be a single value"),
                )),
            },
        }
    }

    pub(super) fn f64(&self, key: &str) -> Result<Option<f64>> {
        let Some((text, line)) = self.scalar(key)? else {
            return Ok(None);
        };
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(IoError::parse(
                self.path,
                line,
                format!("`{key}`: `{text}` is not a finite number"),
            )),
        }
    }

    pub(super) fn required_f64(&self, key: &str) -> Result<f64> {
        self.f64(key)?.ok_or_else(|| IoError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        })
    }

    /// A non-negative integer; `1000.0` is accepted as OpenCV would read it.
    pub(super) fn u32(&self, key: &str) -> Result<Option<u32>> {
        let Some(v) = self.f64(key)? else {
            return Ok(None);
        };
        if v < 0.0 || v.fract() != 0.0 || v > u32::MAX as f64 {
            let line = self.doc.get(key).map_or(0, |e| e.line);
            return Err(IoError::parse(
                self.path,
                line,
                format!("`{key}` must be a non-negative integer, found {v}"),
            ));
        }
        Ok(Some(v as u32))
    }

    pub(super) fn required_u32(&self, key: &str) -> Result<u32> {
        self.u32(key)?.ok_or_else(|| IoError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        })
    }

    /// A parse error at `key`'s line.
    pub(super) fn bad_value(&self, key: &str, message: String) -> IoError {
        let line = self.doc.get(key).map_or(0, |e| e.line);
        IoError::parse(self.path, line, message)
    }

    pub(super) fn at_least_one(&self, key: &str, value: u32) -> Result<u32> {
        if value >= 1 {
            return Ok(value);
        }
        Err(self.bad_value(key, format!("`{key}` must be at least 1")))
    }

    /// A principal-point coordinate, which must lie in the image: `0 <= value <= size`.
    pub(super) fn inside(&self, key: &str, value: f64, size: u32) -> Result<f64> {
        if (0.0..=size as f64).contains(&value) {
            return Ok(value);
        }
        Err(self.bad_value(
            key,
            format!("`{key}` {value} lies outside the image (0 to {size} pixels)"),
        ))
    }

    /// A switch written as 1 (on) or 0 (off).
    pub(super) fn flag(&self, key: &str, value: u32) -> Result<bool> {
        match value {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(self.bad_value(key, format!("`{key}` must be 0 or 1, found {value}"))),
        }
    }

    pub(super) fn positive(&self, key: &str, value: f64) -> Result<f64> {
        if value > 0.0 {
            return Ok(value);
        }
        Err(self.bad_value(key, format!("`{key}` must be positive, found {value}")))
    }

    /// An optional gyslam key whose 0 means "off": a finite, non-negative value, `default` where
    /// absent; `meaning` says what a non-zero one is, for the message.
    pub(super) fn zero_or_more(&self, key: &str, default: f64, meaning: &str) -> Result<f64> {
        match self.f64(key)? {
            None => Ok(default),
            Some(v) if v >= 0.0 && v.is_finite() => Ok(v),
            Some(v) => Err(self.bad_value(key, format!("`{key}` must be 0 (off) or {meaning}, found {v}"))),
        }
    }
}
