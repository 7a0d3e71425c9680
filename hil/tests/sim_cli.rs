//! `hil sim` end to end: every shipped scenario, the report's keys, determinism, filters,
//! gates and exit codes.

mod common;
use common::{describe, hil, root, shipped_scenarios};
use serde_json::Value;

const SINE_KEYS: [&str; 6] = [
    "pos_mae_deg",
    "pos_rms_deg",
    "spd_mae_dps",
    "spd_rms_dps",
    "convergence_s",
    "phase_lag_rad",
];
const STEP_KEYS: [&str; 6] = [
    "amplitude_deg",
    "rise_s",
    "settling_s",
    "overshoot_pct",
    "ss_rms_deg",
    "ss_rms_from_settle_deg",
];

fn read_json(p: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("report written")).expect("valid JSON")
}

#[test]
fn every_shipped_scenario_runs_and_reports_the_spec_keys() {
    let scenarios = shipped_scenarios();
    assert!(
        scenarios.len() >= 5,
        "expected the five shipped scenarios, found {scenarios:?}"
    );
    let dir = tempfile::tempdir().unwrap();
    for sc in &scenarios {
        let out = dir.path().join("r.json");
        let o = hil(&[
            "sim",
            sc.to_str().unwrap(),
            "--json",
            out.to_str().unwrap(),
            "-q",
        ]);
        assert!(
            matches!(o.status.code(), Some(0 | 1)),
            "{}: {}",
            sc.display(),
            describe(&o)
        );
        let r = read_json(&out);
        assert!(r["sim_speed_x"].as_f64().is_some_and(|x| x > 0.0), "{r}");
        let runs = r["runs"].as_array().expect("runs");
        assert!(!runs.is_empty());
        for run in runs {
            assert!(["pid", "nftsmc", "anftsmc", "proposed"]
                .contains(&run["controller"].as_str().unwrap()));
            assert!(run["dj"].is_number() && run["seed"].is_u64(), "{run}");
            let axes = run["axes"].as_object().expect("axes");
            assert!(!axes.is_empty());
            for (name, m) in axes {
                assert!(["A", "R", "P"].contains(&name.as_str()));
                if let Some(steps) = m.get("steps") {
                    for s in steps.as_array().unwrap() {
                        for k in STEP_KEYS {
                            assert!(
                                s.get(k).is_some(),
                                "{}: {name} step lacks {k}",
                                sc.display()
                            );
                        }
                    }
                } else if m.get("convergence_s").is_some() {
                    for k in SINE_KEYS {
                        assert!(m.get(k).is_some(), "{}: {name} lacks {k}", sc.display());
                    }
                    for k in &SINE_KEYS[..4] {
                        assert!(m["pre_disturbance"][k].is_number(), "pre_disturbance.{k}");
                    }
                } else {
                    for k in &SINE_KEYS[..4] {
                        assert!(
                            m[k].is_number(),
                            "{}: hold axis {name} lacks {k}",
                            sc.display()
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn paper_sine_has_the_four_methods_and_the_inertia_variants() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let o = hil(&[
        "sim",
        "scenarios/paper-sine.json",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = read_json(&out);
    let runs: Vec<(String, f64)> = r["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| {
            (
                x["controller"].as_str().unwrap().to_string(),
                x["dj"].as_f64().unwrap(),
            )
        })
        .collect();
    for law in ["pid", "nftsmc", "anftsmc", "proposed"] {
        assert!(runs.contains(&(law.to_string(), 0.0)), "{runs:?}");
    }
    assert!(runs.contains(&("proposed".into(), -0.15)));
    assert!(runs.contains(&("proposed".into(), 0.15)));
    // The table is printed with the simulation speed.
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("posMAE deg") && stdout.contains("real time"),
        "{stdout}"
    );
}

#[test]
fn same_seed_gives_identical_traces_and_another_seed_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let trace = |name: &str, seed: &str| {
        let t = dir.path().join(name);
        let o = hil(&[
            "sim",
            "scenarios/bench-sine.json",
            "--controller",
            "proposed",
            "--seed",
            seed,
            "--json",
            dir.path().join("r.json").to_str().unwrap(),
            "--trace",
            t.to_str().unwrap(),
            "-q",
        ]);
        assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
        std::fs::read(&t).unwrap()
    };
    let a = trace("a.csv", "7");
    let b = trace("b.csv", "7");
    let c = trace("c.csv", "8");
    assert!(a.len() > 100_000, "trace too short: {} bytes", a.len());
    assert!(a == b, "same seed, different traces");
    assert!(
        a != c,
        "seed 7 and 8 gave the same trace: the noise is not seeded"
    );
    // The header names the per-axis columns, one row per sample k = 0..=2000.
    let text = String::from_utf8(a).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("run,seed,k,t_s,A_ref_rad,"), "{header}");
    assert_eq!(lines.count(), 2001);
}

#[test]
fn controller_filter_and_unknown_controller() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let o = hil(&[
        "sim",
        "scenarios/paper-steps.json",
        "--controller",
        "pid",
        "--controller",
        "nftsmc",
        "--seed",
        "3",
        "--json",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", describe(&o));
    let r = read_json(&out);
    let laws: Vec<&str> = r["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["controller"].as_str().unwrap())
        .collect();
    assert_eq!(laws, ["pid", "nftsmc"]);
    assert!(r["runs"][0]["seed"] == 3);

    let o = hil(&["sim", "scenarios/paper-steps.json", "--controller", "lqr"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown controller `lqr`"));
}

#[test]
fn a_failing_gate_exits_1_and_says_which() {
    let dir = tempfile::tempdir().unwrap();
    let mut doc: Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("scenarios/paper-sine.json")).unwrap(),
    )
    .unwrap();
    doc["gates"] = serde_json::json!([
        {"axis": "A", "metric": "pos_mae_deg", "controller": "pid", "max": 1e-9},
        {"axis": "A", "metric": "pre_disturbance/pos_rms_deg", "controller": "nftsmc", "max": 1.0}
    ]);
    doc.as_object_mut().unwrap().remove("$schema");
    let sc = dir.path().join("gated.json");
    std::fs::write(&sc, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    let out = dir.path().join("r.json");
    let o = hil(&["sim", sc.to_str().unwrap(), "--json", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("FAILED gate: A pos_mae_deg <= 0.000000001 (pid"),
        "{stdout}"
    );
    // The comparison that failed, the value in full.
    assert!(
        stdout.contains("(value ") && stdout.contains(" > max 0.000000001 (expected"),
        "{stdout}"
    );
    let r = read_json(&out);
    assert_eq!(r["verdict"], "fail");
    // The same verdict as JUnit: one case per gate, the failed one with its value.
    let junit = dir.path().join("j.xml");
    let o = hil(&[
        "sim",
        sc.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("failures=\"1\""), "{xml}");
    assert!(
        xml.contains("A pos_mae_deg &lt;= 0.000000001 (pid, seed 0)")
            && xml.contains("expected &lt;= 0.000000001"),
        "{xml}"
    );
    let gates = r["gates"].as_array().unwrap();
    let pid_gate = gates.iter().find(|g| g["gate_index"] == 0).unwrap();
    assert_eq!(pid_gate["passed"], false);
    let ok_gate = gates.iter().find(|g| g["gate_index"] == 1).unwrap();
    assert_eq!(ok_gate["passed"], true);
}

#[test]
fn a_scenario_without_gates_is_not_judged_and_require_gates_fails_it() {
    // bench-steps.json without its gates (and `hil sim` judges no timing gate).
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let junit = dir.path().join("j.xml");
    let ungated = dir.path().join("bench-steps-ungated.json");
    let mut v = read_json(&root().join("scenarios/bench-steps.json"));
    v["gates"] = Value::Array(Vec::new());
    v["$schema"] = Value::Null;
    std::fs::write(&ungated, v.to_string()).unwrap();
    let args = [
        "sim",
        ungated.to_str().unwrap(),
        "--json",
        out.to_str().unwrap(),
        "--junit",
        junit.to_str().unwrap(),
        "-q",
    ];
    let o = hil(&args);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("verdict NOT JUDGED (no gates)"), "{stdout}");
    assert!(!stdout.contains("PASS"), "{stdout}");
    let r = read_json(&out);
    assert_eq!(r["verdict"], "not_judged");
    // The new metrics are there: the step's signed offset, whether it was reached, the
    // effort; the built-in finiteness gate judged nothing.
    let a = &r["runs"][0]["axes"]["A"];
    assert!(a["steps"][0]["final_offset_deg"].is_number(), "{a}");
    assert!(a["steps"][0]["reached"].is_boolean(), "{a}");
    assert!(
        a["u_sat_fraction"].is_number() && a["du_rms"].is_number(),
        "{a}"
    );
    assert!(r["gates"]
        .as_array()
        .unwrap()
        .iter()
        .all(|g| g["kind"] == "builtin"));
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("<skipped message=\"not judged"), "{xml}");
    let o = hil(&[&args[..], &["--require-gates"]].concat());
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("verdict FAIL"), "{stdout}");
    assert!(stdout.contains("--require-gates"), "{stdout}");
    assert_eq!(read_json(&out)["verdict"], "fail");
    // A scenario with gates that pass still passes under --require-gates.
    let o = hil(&[
        "sim",
        "scenarios/paper-sine.json",
        "--controller",
        "nftsmc",
        "--json",
        out.to_str().unwrap(),
        "--require-gates",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    assert_eq!(read_json(&out)["verdict"], "pass");
}

#[test]
fn the_shipped_schema_is_the_generated_one() {
    let o = hil(&["schema"]);
    assert!(o.status.success(), "{}", describe(&o));
    let shipped = std::fs::read_to_string(root().join("scenarios/schema.json")).unwrap();
    assert!(
        String::from_utf8_lossy(&o.stdout) == shipped,
        "scenarios/schema.json is stale: run `cargo run --bin hil -- schema --out scenarios/schema.json`"
    );
}

#[test]
fn check_accepts_every_shipped_scenario() {
    let files: Vec<String> = shipped_scenarios()
        .iter()
        .map(|p| p.to_str().unwrap().to_string())
        .collect();
    let mut args = vec!["check"];
    args.extend(files.iter().map(String::as_str));
    let o = hil(&args);
    assert!(o.status.success(), "{}", describe(&o));
}

#[test]
fn the_bench_mode_refuses_to_send_torque_without_its_safeguards() {
    for (args, why) in [
        (
            vec!["--no-plant", "--max-demand", "2", "--confirm-torque"],
            "needs --link can:IFACE",
        ),
        (
            vec!["--no-plant", "--link", "can:can0", "--confirm-torque"],
            "needs a demand limit",
        ),
        (
            vec!["--no-plant", "--link", "can:can0", "--max-demand", "2"],
            "refusing without --confirm-torque",
        ),
    ] {
        // --allow-root: each safeguard is checked for itself, also as root.
        let mut a = vec!["run", "scenarios/bench-sine.json", "--allow-root"];
        a.extend(args);
        let o = hil(&a);
        assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(why), "{err}");
    }
    // Root drives no real motor without --allow-root (issue 14).
    let full = [
        "run",
        "scenarios/bench-sine.json",
        "--no-plant",
        "--link",
        "can:can0",
        "--max-demand",
        "2",
        "--confirm-torque",
    ];
    let o = hil(&full);
    let err = String::from_utf8_lossy(&o.stderr);
    if nix::unistd::geteuid().is_root() {
        assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
        assert!(err.contains("give --allow-root"), "{err}");
    } else {
        assert!(
            !err.contains("--allow-root"),
            "a normal user was refused as root: {err}"
        );
        eprintln!("not judged: the root refusal (this test runs as a normal user)");
    }
}

#[test]
fn sim_over_the_can_wire_needs_the_protocol_s_sensors() {
    let o = hil(&["sim", "scenarios/paper-sine.json", "--wire", "can", "-q"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sensors.encoder.enabled"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.json");
    let o = hil(&[
        "sim",
        "scenarios/bench-sine.json",
        "--wire",
        "can-fd",
        "--controller",
        "pid",
        "--json",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
}

#[test]
fn check_reports_every_invalid_file_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let good = root().join("scenarios/paper-steps.json");
    let text = std::fs::read_to_string(&good).unwrap();
    let bad1 = dir.path().join("bad1.json");
    std::fs::write(
        &bad1,
        text.replace("\"duration_s\": 3.0", "\"duration_s\": -1"),
    )
    .unwrap();
    let bad2 = dir.path().join("bad2.json");
    std::fs::write(
        &bad2,
        text.replace("\"period_ns\"", "\"period_nss\"").replace(
            "\"duration_s\": 3.0",
            "\"duration_s\": 3.0, \"period_ns\": 0",
        ),
    )
    .unwrap();
    let o = hil(&[
        "check",
        bad1.to_str().unwrap(),
        good.to_str().unwrap(),
        bad2.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        err.contains("bad1.json:") && err.contains("at `duration_s`"),
        "{err}"
    );
    assert!(
        err.contains("bad2.json:") && err.contains("at `period_ns`"),
        "{err}"
    );
    assert!(out.contains("paper-steps.json: ok"), "{out}");
    assert!(err.contains("checked 3 files: 1 ok, 2 invalid"), "{err}");
    let o = hil(&["check", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("checked 1 files: 1 ok, 0 invalid"));
}

/// Every flag's value is checked before any work starts: exit 2 with the flag, what was
/// expected and the value (no process is started, no folder written).
#[test]
fn out_of_range_flags_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o_ = out.to_str().unwrap();
    let sc = "scenarios/three-axis-scan.json";
    for (args, says) in [
        (
            vec!["run", sc, "--deadline-us", "0"],
            "--deadline-us: expected a deadline > 0 and < the period (1000 us), got 0",
        ),
        (
            vec!["run", sc, "--deadline-us", "1000"],
            "--deadline-us: expected a deadline > 0",
        ),
        (
            vec!["soak", "scenarios/soak-faults.json", "--deadline-us", "0"],
            "--deadline-us: expected",
        ),
        (
            vec!["run", sc, "--duration", "1e-9"],
            "--duration: expected a duration in [0.001 s (one period), 1e7 s]",
        ),
        (
            vec!["soak", "scenarios/soak-faults.json", "--duration", "1e-9"],
            "--duration: expected a duration in",
        ),
        (
            vec!["run", sc, "--duration", "1e12"],
            "expected a duration > 0",
        ),
        (
            vec!["run", sc, "--duration", "1e308"],
            "expected a duration > 0",
        ),
        (
            vec!["run", sc, "--duration", "nan"],
            "expected a duration > 0",
        ),
        (
            vec!["soak", "scenarios/soak-faults.json", "--duration", "1e12"],
            "expected a duration > 0",
        ),
        (
            vec!["run", sc, "--safe-after-misses", "0"],
            "--safe-after-misses: expected at least 1",
        ),
        (
            vec![
                "soak",
                "scenarios/soak-faults.json",
                "--safe-after-misses",
                "0",
            ],
            "--safe-after-misses",
        ),
        (
            vec!["run", sc, "--priority", "0"],
            "--priority: expected a SCHED_FIFO priority in 1..=99, got 0",
        ),
        (
            vec!["run", sc, "--max-demand", "NaN"],
            "--max-demand: expected a finite demand limit > 0",
        ),
        (vec!["run", sc, "--max-demand=-1"], "--max-demand: expected"),
        (vec!["busload", "--period-us", "0"], "--period-us"),
    ] {
        let mut a = args.clone();
        a.extend(["--out", o_].iter().filter(|_| args[0] != "busload"));
        let o = hil(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}\n{}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} started work");
    }
    // One duration parser: `run` takes what `soak` takes (here refused for the deadline, so
    // that nothing runs; the duration parsed).
    let o = hil(&[
        "run",
        sc,
        "--duration",
        "2h",
        "--deadline-us",
        "0",
        "--out",
        o_,
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--deadline-us") && !err.contains("--duration"),
        "{err}"
    );
    let o = hil(&[
        "run",
        sc,
        "--duration",
        "1h30m",
        "--deadline-us",
        "0",
        "--out",
        o_,
    ]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--deadline-us"),
        "{}",
        describe(&o)
    );
}

/// A lockstep run longer than `hil sim` can hold in memory is refused before any work, with
/// the file and the field, instead of aborting on an allocation hours later.
#[test]
fn a_sim_longer_than_memory_holds_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let mut doc = read_json(&root().join("scenarios/paper-sine.json"));
    doc["duration_s"] = serde_json::json!(1.0e5); // 1e8 periods at 1 ms
    let file = dir.path().join("long.json");
    std::fs::write(&file, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    let o = hil(&["sim", file.to_str().unwrap(), "-q"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("long.json") && e.contains("duration_s") && e.contains("holds at most"),
        "{}",
        describe(&o)
    );
}

/// `hil doctor` (issue 14): every check of what a real-time run needs, each with what it
/// found, its status and, when not ok, the change to make; as root the user check warns.
#[test]
fn doctor_reports_what_the_machine_grants_and_what_to_change() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("doctor.json");
    let o = hil(&["doctor", "--json", out.to_str().unwrap()]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let checks = v["checks"].as_array().unwrap();
    let names: Vec<&str> = checks.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "user",
            "rtprio",
            "memlock",
            "rt_throttling",
            "cpu_dma_latency",
            "cpu_isolation",
            "steal_accounting",
            "iceoryx2_dir",
            "can"
        ]
    );
    let mut any_not_ok = false;
    for c in checks {
        let status = c["status"].as_str().unwrap();
        assert!(
            ["ok", "warn", "fail", "not_measured"].contains(&status),
            "{c}"
        );
        assert!(!c["found"].as_str().unwrap().is_empty(), "{c}");
        if status == "warn" || status == "fail" {
            any_not_ok = true;
            assert!(
                c["fix"].as_str().is_some_and(|f| !f.is_empty()),
                "no fix: {c}"
            );
        }
    }
    // The exit code follows the checks: 1 when one warned or failed.
    assert_eq!(
        o.status.code(),
        Some(i32::from(any_not_ok)),
        "{}",
        describe(&o)
    );
    if nix::unistd::geteuid().is_root() {
        assert_eq!(checks[0]["status"], "warn", "{}", checks[0]);
    }
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("iceoryx2_dir"), "{text}");
}

/// `--integrator fast` on the physical plant: the same trace as the scenario's
/// `"integrator": "fast"`, a different one from RK4 (the fast path ran), both passing every
/// gate (exit 0), the report naming the integrator of each axis, and the proposed run's
/// metrics close to RK4's.
#[test]
fn the_fast_integrator_is_selectable_and_keeps_the_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("scenarios/three-axis-scan.json")).unwrap();
    let mut doc: Value = serde_json::from_str(&text).unwrap();
    doc.as_object_mut().unwrap().remove("$schema");
    for ax in doc["axes"].as_object_mut().unwrap().values_mut() {
        ax["plant"]["dynamics"]["physical"]["integrator"] = "fast".into();
    }
    let in_file = dir.path().join("fast.json");
    std::fs::write(&in_file, doc.to_string()).unwrap();
    let sim = |file: &str, extra: &[&str], name: &str| {
        let (t, j) = (
            dir.path().join(format!("{name}.csv")),
            dir.path().join(name),
        );
        let mut args = vec!["sim", file, "--controller", "proposed", "-q"];
        args.extend_from_slice(extra);
        args.extend([
            "--trace",
            t.to_str().unwrap(),
            "--json",
            j.to_str().unwrap(),
        ]);
        let o = hil(&args);
        assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
        (std::fs::read(&t).unwrap(), read_json(&j))
    };
    let scan = "scenarios/three-axis-scan.json";
    let (rk4, rk4_report) = sim(scan, &[], "rk4");
    let (fast, fast_report) = sim(scan, &["--integrator", "fast"], "fast");
    let (field, _) = sim(in_file.to_str().unwrap(), &[], "field");
    assert!(
        fast == field,
        "--integrator fast and the scenario's field differ"
    );
    assert!(fast != rk4, "the fast integrator gave RK4's trace");
    for ax in ["A", "R", "P"] {
        assert_eq!(rk4_report["integrators"][ax], "rk4", "{rk4_report}");
        assert_eq!(fast_report["integrators"][ax], "fast", "{fast_report}");
    }
    let axes = |r: &Value| r["runs"][0]["axes"].clone();
    let (a, b) = (axes(&rk4_report), axes(&fast_report));
    let close = |key: &str, x: &Value, y: &Value, rel: f64| {
        let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
        assert!(
            (x - y).abs() <= rel * x.abs().max(1e-3),
            "{key}: rk4 {x} fast {y}"
        );
    };
    close(
        "A pos_mae_deg",
        &a["A"]["pos_mae_deg"],
        &b["A"]["pos_mae_deg"],
        0.01,
    );
    close(
        "R pos_rms_deg",
        &a["R"]["pos_rms_deg"],
        &b["R"]["pos_rms_deg"],
        0.01,
    );
    // The azimuth's RMS is the law's chatter at the encoder's step: RK4 itself gives
    // 0.0055-0.0064 deg at sub-steps of 10, 5 and 2.5 us.
    close(
        "A pos_rms_deg",
        &a["A"]["pos_rms_deg"],
        &b["A"]["pos_rms_deg"],
        0.25,
    );
    for (i, s) in a["P"]["steps"].as_array().unwrap().iter().enumerate() {
        let f = &b["P"]["steps"][i];
        close("P rise_s", &s["rise_s"], &f["rise_s"], 0.02);
        close(
            "P overshoot_pct",
            &s["overshoot_pct"],
            &f["overshoot_pct"],
            0.01,
        );
    }
}
