//! Where the shared reference data lives for tests (`../shared` beside the repository), and a
//! clear skip message when it is absent. The data is read in place, never copied into the repo.
//!
//! Use the [`shared!`] macro: it resolves the path from the *calling* crate's manifest
//! directory at its compile time, so a build cached from another checkout cannot point tests
//! at the wrong folder.

use std::path::{Path, PathBuf};

/// `../shared/<relative>` seen from a crate at `crates/<name>` whose manifest directory is
/// `manifest_dir`; `None` (after printing why the test skips) when it does not exist.
pub fn shared_from(manifest_dir: &str, relative: &str) -> Option<PathBuf> {
    let path = Path::new(manifest_dir).join("../../../shared").join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!(
            "SKIPPED: {} not found (the shared reference data is absent)",
            path.display()
        );
        None
    }
}

/// `gy_testdata::shared!("fixtures/eval")`: the shared folder's path, or `None` with a skip
/// message. Use as `let Some(dir) = gy_testdata::shared!("fixtures/eval") else { return };`.
#[macro_export]
macro_rules! shared {
    ($relative:expr) => {
        $crate::shared_from(env!("CARGO_MANIFEST_DIR"), $relative)
    };
}
