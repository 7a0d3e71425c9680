//! Helpers shared by the end-to-end tests in `tests/tests/`.

use std::path::{Path, PathBuf};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Loads a shipped scenario by file name.
pub fn shipped(name: &str) -> scenarios::Scenario {
    scenarios::load(&root().join("scenarios").join(name))
        .unwrap_or_else(|e| panic!("{e}"))
        .scenario
}
