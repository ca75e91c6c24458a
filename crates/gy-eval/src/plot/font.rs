//! A TrueType font for plot labels, found on the system at run time.
//!
//! plotters' pure-Rust text path (`ab_glyph`) needs font bytes; linking fontconfig instead would
//! make every build depend on system libraries. `GYSLAM_FONT` names a font file explicitly.

use super::PlotError;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const CANDIDATES: [&str; 6] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

fn find_any_ttf(dir: &Path, depth: usize) -> Option<PathBuf> {
    let entries = std::fs::read_dir(dir).ok()?;
    let mut subdirs = Vec::new();
    for entry in entries.flatten() {
        let p = entry.path();
        if p.is_dir() {
            subdirs.push(p);
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ttf")) {
            return Some(p);
        }
    }
    if depth == 0 {
        return None;
    }
    subdirs.sort();
    subdirs.into_iter().find_map(|d| find_any_ttf(&d, depth - 1))
}

fn load() -> Result<(), String> {
    let path = std::env::var_os("GYSLAM_FONT")
        .map(PathBuf::from)
        .or_else(|| CANDIDATES.iter().map(PathBuf::from).find(|p| p.is_file()))
        .or_else(|| find_any_ttf(Path::new("/usr/share/fonts"), 4))
        .ok_or("none found under /usr/share/fonts; install one (e.g. `apt-get install fonts-dejavu-core`) or set GYSLAM_FONT=/path/to/font.ttf")?;
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    // plotters keeps fonts for the whole process; the one font is leaked once on purpose.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| format!("{}: not a usable TrueType font", path.display()))
}

/// Register the label font once per process.
pub fn ensure_font() -> Result<(), PlotError> {
    static LOADED: OnceLock<Result<(), String>> = OnceLock::new();
    LOADED.get_or_init(load).clone().map_err(PlotError::Font)
}
