//! Where the shared reference data lives for tests (`../shared` beside the repository), and a
//! clear skip message when it is absent. The data is read in place, never copied into the repo.

use std::path::PathBuf;

/// The repository's root (this crate sits at `crates/gy-testdata`).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `../shared/<relative>` if it exists; otherwise prints why the calling test skips and returns
/// `None`. Use as `let Some(dir) = gy_testdata::shared("fixtures/eval") else { return };`.
pub fn shared(relative: &str) -> Option<PathBuf> {
    let path = repo_root().join("../shared").join(relative);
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
