//! Helpers for the `hil` command-line tests: the binary cargo built for this package.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("scenarios/ has a parent")
        .to_path_buf()
}

/// The `hil` binary under test: this package's (`CARGO_BIN_EXE_hil`), or `$HIL_BIN` when set
/// (the CAN suite in the VM uses the release build: the debug build is too slow for a 1 kHz
/// loop under software emulation).
pub fn hil_bin() -> PathBuf {
    std::env::var_os("HIL_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_hil")))
}

/// Runs `hil` with `args` in the workspace root.
pub fn hil(args: &[&str]) -> Output {
    Command::new(hil_bin())
        .args(args)
        .current_dir(root())
        .output()
        .expect("spawn hil")
}

/// The shipped scenario files.
pub fn shipped_scenarios() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("scenarios"))
        .expect("scenarios/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "json")
                && p.file_name().is_some_and(|n| n != "schema.json")
        })
        .collect();
    v.sort();
    v
}

/// Standard output and error of a finished command, for assertion messages.
pub fn describe(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
