//! The defect matrix (issue 11, item 8; docs/soak.md, "The defect matrix"): the controller
//! builds of `examples/defects/defects.c`, each the sound PID with one defect, run against the
//! shipped three-axis scenario (`scenarios/three-axis-scan.json`, the one that exercises every
//! axis: a sine, a hold and steps), in lockstep (`hil sim`, every time) and in real time
//! (`hil soak` between real processes, stage 2). Each defect build must FAIL, with a cause
//! that names the defect's effect; the sound build must pass in lockstep, and in real time
//! pass when the machine kept real time (on a machine that did not, its verdict is reported,
//! not judged: see the test).

mod common;

use std::path::{Path, PathBuf};

use serde_json::Value;

use common::{build_c_lib, describe, hil, json, kept_real_time, s, serial};

const SCENARIO: &str = "scenarios/three-axis-scan.json";

/// One build of the matrix: its `-DDEFECT=` and what its failure must name.
struct Build {
    name: &'static str,
    define: &'static str,
    /// Each must appear in the report's `failures` (a gate's name, or a contract failure).
    causes: &'static [&'static str],
    /// Axes none of whose gates may fail in lockstep (the defect is on another axis: the
    /// cause is named, not smeared over the run).
    clean_axes: &'static [&'static str],
}

const MATRIX: &[Build] = &[
    Build {
        name: "sound",
        define: "DEFECT_NONE",
        causes: &[],
        clean_axes: &["A", "R", "P"],
    },
    Build {
        // A 0.5 deg dead band: the azimuth creeps behind its sine, the roll axis rests off
        // its hold.
        name: "stall",
        define: "DEFECT_STALL",
        causes: &["A pos_mae_deg", "R pos_mae_deg"],
        clean_axes: &[],
    },
    Build {
        name: "sign-error",
        define: "DEFECT_SIGN_ERROR",
        causes: &["R pos_mae_deg", "R u_sat_fraction"],
        clean_axes: &["A", "P"],
    },
    Build {
        name: "limit-cycle",
        define: "DEFECT_LIMIT_CYCLE",
        causes: &["A u_sat_fraction", "A du_rms", "R du_rms"],
        clean_axes: &[],
    },
    Build {
        name: "nan",
        define: "DEFECT_NAN",
        causes: &["failed at k = 2499 on axis P: u = NaN, expected a finite command"],
        clean_axes: &["A", "R"],
    },
    Build {
        name: "over-deadline",
        define: "DEFECT_OVER_DEADLINE",
        causes: &["steps took longer than the 500 us deadline"],
        clean_axes: &["A", "R", "P"],
    },
    Build {
        name: "block",
        define: "DEFECT_BLOCK",
        causes: &["the controller build blocked inside its steps"],
        clean_axes: &["A", "R", "P"],
    },
    Build {
        // 0.2 deg off on every axis: the sine's and the hold's mean error.
        name: "bias",
        define: "DEFECT_BIAS",
        causes: &["A mean_error_deg", "R mean_error_deg"],
        clean_axes: &[],
    },
    Build {
        name: "swapped-axes",
        define: "DEFECT_SWAPPED_AXES",
        causes: &["R pos_mae_deg", "P steps/0/final_offset_deg"],
        clean_axes: &["A"],
    },
    Build {
        name: "delay-20",
        define: "DEFECT_DELAY",
        causes: &[
            "A pos_rms_deg",
            "A u_sat_fraction",
            "P steps/0/overshoot_pct",
        ],
        clean_axes: &[],
    },
];

/// Every build of the matrix, compiled into `dir`.
fn build_all(dir: &Path) -> Vec<(&'static Build, PathBuf)> {
    MATRIX
        .iter()
        .map(|b| {
            let define = format!("-DDEFECT={}", b.define);
            let lib = build_c_lib(dir, b.name, "examples/defects/defects.c", &[&define]);
            (b, lib)
        })
        .collect()
}

/// The report's failures and failed gates, as one text (`hil sim` lists its failed gates
/// under `gates` only, `hil soak` under `failures` too).
fn failures(r: &Value) -> String {
    let listed = r["failures"]
        .as_array()
        .unwrap_or_else(|| panic!("no failures list: {r}"))
        .iter()
        .map(|f| f.as_str().unwrap_or_default().to_string());
    let gates = r["gates"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|g| g["passed"] == false)
        .map(|g| format!("gate failed: {}", g["name"].as_str().unwrap_or_default()));
    listed.chain(gates).collect::<Vec<_>>().join("\n")
}

fn assert_names_its_causes(b: &Build, r: &Value, how: &str) {
    let f = failures(r);
    for c in b.causes {
        assert!(
            f.contains(c),
            "{how}: the {} build's failures do not name `{c}`:\n{f}",
            b.name
        );
    }
}

#[test]
fn in_lockstep_every_defect_build_fails_naming_its_effect_and_the_sound_build_passes() {
    let dir = tempfile::tempdir().unwrap();
    // The built-in PID's run, which the sound build must reproduce figure for figure.
    let builtin = dir.path().join("builtin.json");
    let o = hil(&[
        "sim",
        SCENARIO,
        "--controller",
        "pid",
        "-q",
        "--json",
        s(&builtin),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    let builtin = json(&builtin);
    for (b, lib) in build_all(dir.path()) {
        let rj = dir.path().join(format!("{}.json", b.name));
        let o = hil(&[
            "sim",
            SCENARIO,
            "--controller",
            "pid",
            "--controller-lib",
            s(&lib),
            "-q",
            "--json",
            s(&rj),
        ]);
        let r = json(&rj);
        if b.causes.is_empty() {
            assert_eq!(o.status.code(), Some(0), "{}: {}", b.name, describe(&o));
            assert_eq!(r["verdict"], "pass", "{}: {}", b.name, failures(&r));
            assert_eq!(
                r["runs"][0]["axes"], builtin["runs"][0]["axes"],
                "the sound build is the built-in PID, bit for bit"
            );
        } else {
            assert_eq!(o.status.code(), Some(1), "{}: {}", b.name, describe(&o));
            assert_eq!(r["verdict"], "fail", "{}", b.name);
            assert_names_its_causes(b, &r, "hil sim");
        }
        // The defect is named where it is: no gate of an axis it does not touch fails.
        for g in r["gates"].as_array().unwrap() {
            let name = g["name"].as_str().unwrap();
            let axis = name.split(' ').next().unwrap();
            assert!(
                g["passed"] == true || !b.clean_axes.contains(&axis),
                "{}: gate `{name}` of an axis the defect does not touch failed",
                b.name
            );
        }
    }
}

#[test]
#[ignore = "stage 2 (real time, judged when the machine kept real time): .ci/run runs it with --ignored, see README Development"]
fn in_real_time_every_defect_build_fails_naming_its_effect_and_the_sound_build_never_fails() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    for (b, lib) in build_all(dir.path()) {
        let rj = dir.path().join(format!("{}.json", b.name));
        let o = hil(&[
            "soak",
            SCENARIO,
            "--controller",
            "pid",
            "--controller-lib",
            s(&lib),
            "--duration",
            "4",
            "--json",
            s(&rj),
            "--out",
            s(&dir.path().join(b.name)),
        ]);
        let r = json(&rj);
        eprintln!(
            "{}: exit {:?}, verdict {}; failures: {}",
            b.name,
            o.status.code(),
            r["verdict"],
            failures(&r).replace('\n', "; ")
        );
        if b.causes.is_empty() {
            // PASS while the machine kept real time. On a machine that did not (a run with
            // 2883 overruns in 4001 periods and the plant waking 5 ms late at the median was
            // seen in CI), the soak's timing gates are not yet judged against the machine's
            // measured windows, and a step's CPU time includes the hypervisor's steal: the
            // verdict can be FAIL there, so it is reported, not judged.
            assert!(
                matches!(o.status.code(), Some(0 | 1 | 3)),
                "{}",
                describe(&o)
            );
            if kept_real_time(&r) {
                // Never FAIL; INCONCLUSIVE only on machine evidence (a harness stall's window
                // that held what a gate needed), every failed gate saying so.
                match o.status.code() {
                    Some(0) => {}
                    Some(3) => {
                        let failed: Vec<&Value> = r["gates"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .filter(|g| g["passed"] == false)
                            .collect();
                        assert!(!failed.is_empty(), "{}", describe(&o));
                        for g in failed {
                            assert_eq!(g["kind"], "machine_evidence", "{g}: {}", describe(&o));
                        }
                        eprintln!("sound: INCONCLUSIVE on machine evidence: {}", failures(&r));
                    }
                    _ => panic!("the sound build failed: {}", describe(&o)),
                }
            } else {
                eprintln!(
                    "not judged: the sound build's real-time verdict ({}): the machine did not keep real time",
                    r["verdict"]
                );
            }
        } else {
            // A defect fails whatever the machine did: its cause is measured on the build.
            assert_eq!(o.status.code(), Some(1), "{}: {}", b.name, describe(&o));
            assert_names_its_causes(b, &r, "hil soak");
        }
    }
}
