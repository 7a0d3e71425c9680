//! The architecture's rules, checked on the code itself (docs/architecture.md, "Invariants").
//!
//! - **Dependency directions**: each workspace crate depends only on the workspace crates its
//!   layer allows (read from `cargo metadata`); the pure cores depend on no I/O crate.
//! - **No module cycle** inside a crate (`crate::a` uses `crate::b` and `b` uses `a`).
//! - **Sizes**: no source file over 800 lines (its `#[cfg(test)] mod` apart) and no function
//!   over 80 lines in any crate.
//!
//! The module cycles and sizes still over the limits are listed below as known debts of
//! issue 12. The lists only shrink: a listed item that is now within the limit fails the
//! test until it is taken off the list, and anything new over a limit fails at once.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use hil_tests::root;

/// Each workspace crate and the workspace crates it may depend on (normal dependencies; the
/// dev-dependencies of tests are free). A new crate must be added here, in its layer.
const ALLOWED: &[(&str, &[&str])] = &[
    // The one axis type and the per-axis records (the plant's sample, the law's terms).
    ("axis", &[]),
    // The pure cores: plain data and plain `step` functions.
    ("plant-emulator", &["axis"]),
    ("controller", &["axis"]),
    ("plots", &[]),
    // The controller build under test, behind the C ABI.
    ("controller-ffi", &["controller"]),
    // The real-time utilities: clocks, sleeps, waits, scheduling, timing statistics.
    ("rt", &[]),
    // The wire, the Link traits and their transports.
    ("transport", &["axis", "rt"]),
    // The conformance suite every transport passes.
    ("link-conformance", &["rt", "transport"]),
    // The period as state machines (deadline, commands, watchdog, safe state; the
    // controller's newest intact sample), the clock injected: no I/O.
    ("cycle", &["transport"]),
    // Faults: their definitions, their effect on the plant and the link, their detection.
    ("faults", &["plant-emulator", "rt", "transport"]),
    // The scenario document and the plan of its runs.
    (
        "scenarios",
        &["controller", "faults", "plant-emulator", "transport"],
    ),
    // The nodes around the pure cores and the lockstep runner.
    (
        "sim",
        &[
            "controller",
            "controller-ffi",
            "cycle",
            "faults",
            "plant-emulator",
            "scenarios",
            "transport",
        ],
    ),
    // The run folder: the boundary between the processes and the report.
    (
        "run-folder",
        &["controller", "rt", "scenarios", "transport"],
    ),
    // Metrics, trace, gates, verdict, soak analysis and report: reads, never runs.
    (
        "analysis",
        &[
            "controller",
            "faults",
            "plant-emulator",
            "plots",
            "rt",
            "run-folder",
            "scenarios",
            "sim",
            "transport",
        ],
    ),
    // The processes and the orchestrator: the I/O around everything below.
    (
        "runtime",
        &[
            "analysis",
            "controller",
            "controller-ffi",
            "cycle",
            "faults",
            "rt",
            "run-folder",
            "scenarios",
            "sim",
            "transport",
        ],
    ),
    // The command line: on top of everything.
    (
        "hil",
        &[
            "analysis",
            "controller",
            "controller-ffi",
            "plant-emulator",
            "rt",
            "run-folder",
            "runtime",
            "scenarios",
            "sim",
            "transport",
        ],
    ),
    // Structured random and mutated inputs for what reads another party's bytes.
    ("fuzz", &["scenarios", "transport"]),
    // End-to-end tests through the libraries.
    ("hil-tests", &["scenarios"]),
];

/// Crates that do I/O (shared memory, sockets, signals, processes, dynamic loading): the pure
/// cores must not depend on them, so the same code runs in simulation, in the loop and in
/// tests with the clock and the transport injected.
const IO_CRATES: &[&str] = &[
    "iceoryx2",
    "socketcan",
    "nix",
    "libc",
    "thread-priority",
    "signal-hook",
    "libloading",
    "mcap",
];
const PURE_CORES: &[&str] = &["axis", "plant-emulator", "controller", "plots", "scenarios"];

#[derive(Debug)]
struct Package {
    name: String,
    /// Normal (not dev, not build) dependencies.
    deps: Vec<String>,
    src: PathBuf,
}

fn workspace() -> Vec<Package> {
    let o = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo metadata");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).expect("metadata JSON");
    m["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| Package {
            name: p["name"].as_str().unwrap().to_string(),
            deps: p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| d["name"].as_str().unwrap().to_string())
                .collect(),
            src: Path::new(p["manifest_path"].as_str().unwrap())
                .parent()
                .unwrap()
                .join("src"),
        })
        .collect()
}

#[test]
fn every_crate_depends_only_on_the_crates_its_layer_allows() {
    let pkgs = workspace();
    let names: BTreeSet<&str> = pkgs.iter().map(|p| p.name.as_str()).collect();
    let mut wrong = Vec::new();
    for p in &pkgs {
        let Some((_, allowed)) = ALLOWED.iter().find(|(n, _)| *n == p.name) else {
            wrong.push(format!(
                "{}: a new crate: add it to ALLOWED with its layer",
                p.name
            ));
            continue;
        };
        for d in p.deps.iter().filter(|d| names.contains(d.as_str())) {
            if !allowed.contains(&d.as_str()) {
                wrong.push(format!(
                    "{} depends on {d}, which its layer does not allow",
                    p.name
                ));
            }
        }
        if PURE_CORES.contains(&p.name.as_str()) {
            for d in p.deps.iter().filter(|d| IO_CRATES.contains(&d.as_str())) {
                wrong.push(format!(
                    "{} is a pure core but depends on {d} (I/O)",
                    p.name
                ));
            }
        }
    }
    for (n, _) in ALLOWED {
        if !names.contains(n) {
            wrong.push(format!("ALLOWED names {n}, which is not in the workspace"));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// The lines of a source file before its trailing `#[cfg(test)] mod` (its tests apart).
fn code_lines(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    let end = lines
        .windows(2)
        .position(|w| w[0].starts_with("#[cfg(test)]") && w[1].starts_with("mod "))
        .unwrap_or(lines.len());
    lines[..end].to_vec()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap().display().to_string()
}

/// Every `fn` of a rustfmt-formatted file with its length in lines: from its `fn` line to the
/// closing brace at the same indentation.
fn functions(lines: &[String]) -> Vec<(String, usize)> {
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let t = l.trim_start();
        let indent = &l[..l.len() - t.len()];
        let t = t
            .trim_start_matches("pub(crate) ")
            .trim_start_matches("pub(super) ")
            .trim_start_matches("pub ")
            .trim_start_matches("const ")
            .trim_start_matches("unsafe ")
            .trim_start_matches("extern \"C\" ");
        let Some(rest) = t.strip_prefix("fn ") else {
            continue;
        };
        if l.trim_end().ends_with(';') {
            continue; // a declaration in a trait
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let close = format!("{indent}}}");
        if let Some(j) = lines[i + 1..].iter().position(|x| *x == close) {
            out.push((name, j + 2));
        }
    }
    out
}

/// Files still over 800 lines (issue 12 splits them): path and its line count today.
const FILES_OVER_800: &[&str] = &[];

/// Functions still over 80 lines (issue 12 split them all; first the loop, the runtime and
/// the command line, then every crate): `path::name`.
const FUNCTIONS_OVER_80: &[&str] = &[];

#[test]
fn no_source_file_over_800_lines_and_no_function_over_80_lines_in_any_crate() {
    let mut files = Vec::new();
    for p in workspace() {
        rust_files(&p.src, &mut files);
    }
    files.sort();
    let mut problems = Vec::new();
    let mut big = BTreeSet::new();
    let mut long = BTreeSet::new();
    for f in &files {
        let r = rel(f);
        if f.file_name().is_some_and(|n| n == "tests.rs") {
            continue; // a crate's `#[cfg(test)] mod tests;` in a file of its own
        }
        let lines = code_lines(f);
        if lines.len() > 800 {
            big.insert(r.clone());
            if !FILES_OVER_800.contains(&r.as_str()) {
                problems.push(format!("{r}: {} lines (at most 800)", lines.len()));
            }
        }
        for (name, n) in functions(&lines) {
            if n > 80 {
                let key = format!("{r}::{name}");
                if !FUNCTIONS_OVER_80.contains(&key.as_str()) {
                    problems.push(format!("{key}: {n} lines (at most 80)"));
                }
                long.insert(key);
            }
        }
    }
    for f in FILES_OVER_800 {
        if !big.contains(*f) {
            problems.push(format!(
                "{f} is within 800 lines now: take it off FILES_OVER_800"
            ));
        }
    }
    for f in FUNCTIONS_OVER_80 {
        if !long.contains(*f) {
            problems.push(format!(
                "{f} is within 80 lines now: take it off FUNCTIONS_OVER_80"
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// Module cycles still there (issue 12 breaks them): `crate: a <-> b`.
const MODULE_CYCLES: &[&str] = &[];

/// The top-level modules of a crate and the top-level modules each one names
/// (`crate::x`).
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let r = f.strip_prefix(src).unwrap();
        let top = r
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_string();
        if top == "lib" || top == "main" {
            continue;
        }
        // Code only: a doc comment naming another module is not a dependency.
        let text = code_lines(&f)
            .into_iter()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let uses = g.entry(top.clone()).or_default();
        for (i, _) in text.match_indices("crate::") {
            let name: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() && name != top {
                uses.insert(name);
            }
        }
    }
    g
}

/// The groups of modules that reach each other (strongly connected components with more
/// than one module), each as its sorted names.
fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    let reach = |from: &String| {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from.clone()];
        while let Some(m) = stack.pop() {
            for n in g.get(&m).into_iter().flatten() {
                if seen.insert(n.clone()) {
                    stack.push(n.clone());
                }
            }
        }
        seen
    };
    let reaches: BTreeMap<&String, BTreeSet<String>> = g.keys().map(|k| (k, reach(k))).collect();
    let mut out: BTreeSet<Vec<String>> = BTreeSet::new();
    for (a, ra) in &reaches {
        let group: Vec<String> = reaches
            .iter()
            .filter(|(b, rb)| ra.contains(**b) && rb.contains(*a))
            .map(|(b, _)| (*b).clone())
            .collect();
        if group.len() > 1 {
            out.insert(group);
        }
    }
    out.into_iter().collect()
}

#[test]
fn no_module_cycle_inside_a_crate() {
    let mut found = BTreeSet::new();
    for p in workspace() {
        for c in cycles(&module_graph(&p.src)) {
            found.insert(format!("{}: {}", p.name, c.join(" ")));
        }
    }
    let new: Vec<_> = found
        .iter()
        .filter(|c| !MODULE_CYCLES.contains(&c.as_str()))
        .collect();
    let gone: Vec<_> = MODULE_CYCLES
        .iter()
        .filter(|c| !found.contains(**c))
        .collect();
    assert!(
        new.is_empty() && gone.is_empty(),
        "module cycles not on the list: {new:?}; listed cycles now broken (take them off MODULE_CYCLES): {gone:?}"
    );
}
