//! Reading text files line by line with their line numbers, tolerant of CRLF and of a UTF-8 BOM.

use crate::{IoError, Result};
use std::path::Path;

pub(crate) fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| IoError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    String::from_utf8(bytes.to_vec()).map_err(|e| {
        let line = 1 + bytes[..e.utf8_error().valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        IoError::parse(path, line, "not valid UTF-8 text")
    })
}

/// Lines with 1-based numbers, a trailing `\r` removed.
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.split('\n')
        .enumerate()
        .map(|(i, line)| (i + 1, line.strip_suffix('\r').unwrap_or(line)))
}

pub(crate) fn parse_f64(path: &Path, line: usize, field: &str, what: &str) -> Result<f64> {
    let value: f64 = field
        .parse()
        .map_err(|_| IoError::parse(path, line, format!("{what}: `{field}` is not a number")))?;
    if !value.is_finite() {
        return Err(IoError::parse(path, line, format!("{what}: `{field}` is not finite")));
    }
    Ok(value)
}
