//! Helpers for the `hil` command-line tests: the binary cargo built for this package.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("hil/ has a parent")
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

/// Real-time runs pin FIFO threads to both CPUs: one at a time in a test binary, or they
/// measure each other (cargo runs the test binaries one after another).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the one-real-time-run-at-a-time lock (a panicked holder does not poison it).
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A JSON file, parsed; a missing or broken one panics with its path.
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `failures` of a report, as text.
pub fn failures(r: &serde_json::Value) -> Vec<&str> {
    r["failures"]
        .as_array()
        .expect("a report's failures")
        .iter()
        .map(|f| f.as_str().expect("a failure is text"))
        .collect()
}

/// Waits (30 s at most) for `<runs>/run-*/<name>.ready`; returns the run's folder and the pid
/// in it.
pub fn wait_ready(runs: &Path, name: &str) -> (PathBuf, i32) {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < std::time::Duration::from_secs(30) {
        for e in std::fs::read_dir(runs).into_iter().flatten().flatten() {
            if let Ok(pid) = std::fs::read_to_string(e.path().join(format!("{name}.ready"))) {
                return (e.path(), pid.trim().parse().unwrap());
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("the {name} process never got ready");
}

/// A path as the `&str` a command line takes.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Compiles the C controller build `src` (relative to the workspace root) into
/// `dir/lib<name>.so` with the system's C compiler (`$CC`, else `cc`), without FMA contraction.
pub fn build_c_lib(dir: &Path, name: &str, src: &str, extra: &[&str]) -> PathBuf {
    let lib = dir.join(format!("lib{name}.so"));
    let o = Command::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args([
            "-shared",
            "-fPIC",
            "-O2",
            "-ffp-contract=off",
            "-std=c99",
            "-Wall",
            "-Werror",
        ])
        .args(extra)
        .arg("-I")
        .arg(root().join("include"))
        .arg("-o")
        .arg(&lib)
        .arg(root().join(src))
        .output()
        .expect("a C compiler (cc) is needed to build the test controllers");
    assert!(o.status.success(), "cc failed: {}", describe(&o));
    lib
}

/// Whether the machine kept real time during the run: at most 0.5 % of the periods overran
/// (quiet runs here overrun 10-150 of 60 000; a host stall of tens of ms makes hundreds), and
/// the plant emulator never woke 20 ms late or more (quiet runs: a few ms at most; one host
/// stall of 54 ms in a 60 s soak, with 143 overruns, held the loop open long enough that the
/// bench PID missed a fault's 2 s recovery). A verdict is only judged on such a run, as the
/// CAN tests judge frame losses; otherwise the reason is printed and the checks that no stall
/// can change still run.
pub fn kept_real_time(r: &serde_json::Value) -> bool {
    let periods = r["timing"]["periods"].as_u64().unwrap_or(0).max(1);
    let overruns = r["timing"]["overruns"].as_u64().unwrap_or(u64::MAX);
    let late_max_us = r["timing"]["plant_wake_lateness_us"]["max"]
        .as_f64()
        .unwrap_or(f64::INFINITY);
    let ok = overruns.saturating_mul(200) <= periods && late_max_us < 20_000.0;
    if !ok {
        eprintln!(
            "verdict NOT JUDGED: the machine did not keep real time ({overruns} overruns in {periods} periods, plant wake lateness p99.9 {} us, max {late_max_us} us); failures: {}",
            r["timing"]["plant_wake_lateness_us"]["p999"], r["failures"]
        );
    }
    ok
}
