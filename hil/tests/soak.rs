//! `hil soak` and `hil report` end to end: real processes over real iceoryx2, real faults
//! (the link's messages dropped and corrupted, the controller stopped and killed by signals),
//! real files. The soaks are short here (60 s for the two shipped soak scenarios, as the
//! issue asks; a few seconds for the rest); docs/soak.md shows an hour.
//!
//! The assertions judge what a fault must do whatever the machine's noise (a corruption is
//! caught, a hang trips the watchdog), never counts that a host stall can change.
//!
//! Two stages. The long soaks and the soaks whose verdict is judged when the machine kept
//! real time are `#[ignore]`d with "stage 2": `cargo test --workspace` (the README's test
//! command, which must stay green on a busy machine) reports them as ignored, and `.ci/run`
//! runs them (`cargo test --workspace --test soak -- --ignored`). The rest (errors, a killed
//! bridge, the report rebuilt from a trace) run in the first stage.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{build_c_lib, describe, hil_bin, json, kept_real_time, root, serial};

/// The one run folder under `out`.
fn run_dir(out: &Path) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(out)
        .expect("out dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs[0].clone()
}

/// A verdict (exit 0, 1 or 3: inconclusive), and a pass when the machine kept real time.
fn assert_passed_if_real_time(o: &std::process::Output, r: &serde_json::Value) {
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(o)
    );
    if kept_real_time(r) {
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}\n{:#}",
            describe(o),
            r["failures"]
        );
    }
}

fn soak(args: &[&str], out: &Path) -> std::process::Output {
    let mut a = vec!["soak"];
    a.extend_from_slice(args);
    let out_s = out.display().to_string();
    a.extend_from_slice(&["--out", &out_s]);
    Command::new(hil_bin())
        .args(&a)
        .current_dir(root())
        .output()
        .expect("spawn hil soak")
}

#[test]
#[ignore = "stage 2 (a soak judged on real time): .ci/run runs it with --ignored, see README Development"]
fn soak_faults_passes_with_every_fault_listed_and_the_report_rebuilds_from_the_trace() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let (rj, junit) = (tmp.path().join("r.json"), tmp.path().join("r.xml"));
    let o = soak(
        &[
            "scenarios/soak-faults.json",
            "--duration",
            "166",
            "--junit",
            junit.to_str().unwrap(),
            "--json",
            rj.to_str().unwrap(),
        ],
        &tmp.path().join("out"),
    );
    let r = json(&rj);
    assert_passed_if_real_time(&o, &r);
    let faults = r["faults"].as_array().expect("faults");
    let scenario = json(&root().join("scenarios/soak-faults.json"));
    assert_eq!(faults.len(), scenario["faults"].as_array().unwrap().len());
    for f in faults {
        for key in ["kind", "start_s", "duration_s", "detected", "observed"] {
            assert!(!f[key].is_null(), "{key} missing in {f}");
        }
    }
    let by_kind = |k: &str| {
        faults
            .iter()
            .find(|f| f["kind"] == k)
            .unwrap_or_else(|| panic!("no {k}"))
    };
    // Every class the issue names is there.
    for k in [
        "link_drop",
        "link_delay",
        "link_duplicate",
        "link_reorder",
        "link_corrupt",
        "link_burst_loss",
        "encoder_stuck",
        "encoder_jump",
        "gyro_bias_step",
        "gyro_dropout",
        "noise_burst",
        "torque_loss",
        "saturation_drop",
        "inertia_step",
        "friction_increase",
        "torque_pulse",
        "controller_hang",
        "controller_crash",
    ] {
        by_kind(k);
    }
    // Each corruption injected was dropped by a CRC check.
    let c = by_kind("link_corrupt");
    let injected = c["injected"]["samples_corrupted"].as_u64().unwrap_or(0)
        + c["injected"]["commands_corrupted"].as_u64().unwrap_or(0);
    assert!(injected > 0, "{c}");
    assert_eq!(c["corrupt_dropped"].as_u64(), Some(injected), "{c}");
    // The watchdog reached the safe state on the hang and on the crash, and the plant left it
    // when the controller came back (the crash: a new process re-synchronised).
    for k in ["controller_hang", "controller_crash"] {
        let f = by_kind(k);
        assert_eq!(f["detected"], true, "{f}");
        assert!(f["watchdog_latency_ms"].as_f64().is_some(), "{f}");
        assert!(f["safe_state_left_s"].as_f64().is_some(), "{f}");
    }
    let crash = by_kind("controller_crash");
    assert!(
        crash["injection"]["restarted_at_s"].as_f64().is_some(),
        "{crash}"
    );
    let d = by_kind("link_duplicate");
    assert_eq!(d["detected"], true, "{d}");
    // Memory was measured at the start and the end.
    for p in ["plant", "controller", "bridge"] {
        let m = &r["memory"]["processes"][p];
        assert!(m["start_kib"].as_u64().unwrap_or(0) > 0, "{p}: {m}");
        assert!(m["end_kib"].as_u64().unwrap_or(0) > 0, "{p}: {m}");
    }
    // One JUnit test case per gate, and one that says the run completed cleanly.
    let xml = std::fs::read_to_string(&junit).expect("junit");
    // (The cases that are not gates: one per other failure, or one "completes cleanly".)
    let all = r["failures"].as_array().unwrap();
    let other = all
        .iter()
        .filter(|f| !f.as_str().unwrap().starts_with("gate failed: "))
        .count();
    assert_eq!(
        xml.matches("<testcase").count(),
        r["gates"].as_array().unwrap().len() + other.max(1),
        "{xml}"
    );
    // The run folder has the trace, the interval log, the plots and the summary.
    let dir = run_dir(&tmp.path().join("out"));
    for f in [
        "trace.mcap",
        "round-trip.hlog",
        "summary.html",
        "summary.md",
        "plots/latency-histogram.svg",
        "plots/timeline.svg",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing in {}", dir.display());
    }
    // The timeline names every fault that ran, each on its lane (issue 11, item 9), and the
    // latency is drawn per second as p50 / p99 / max lines.
    let timeline = std::fs::read_to_string(dir.join("plots/timeline.svg")).unwrap();
    for f in r["faults"].as_array().unwrap() {
        let name = f["label"].as_str().unwrap();
        assert!(timeline.contains(name), "{name} is not on the timeline");
    }
    let jitter = r["plots"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p.as_str())
        .find(|p| p.contains("per-second"))
        .expect("the latency-per-second plot");
    let jitter = std::fs::read_to_string(dir.join(jitter)).unwrap();
    for line in ["round trip p50", "round trip p99", "round trip max"] {
        assert!(
            jitter.contains(line),
            "{line} missing from the latency plot"
        );
    }
    // `hil report` rebuilds the same report from the folder alone, and exits with the same
    // verdict (1 when a run the machine disturbed failed).
    let soak_status = o.status.code();
    let again = tmp.path().join("again.json");
    let o = Command::new(hil_bin())
        .args([
            "report",
            dir.to_str().unwrap(),
            "--json",
            again.to_str().unwrap(),
        ])
        .current_dir(root())
        .output()
        .expect("hil report");
    assert_eq!(o.status.code(), soak_status, "{}", describe(&o));
    let b = json(&again);
    for key in ["verdict", "faults", "timing", "axes", "gates"] {
        assert_eq!(r[key], b[key], "{key} differs after the rebuild");
    }
}

#[test]
#[ignore = "stage 2 (a soak judged on real time): .ci/run runs it with --ignored, see README Development"]
fn soak_broken_controller_fails_with_a_clear_verdict() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let (rj, junit) = (tmp.path().join("r.json"), tmp.path().join("r.xml"));
    let o = soak(
        &[
            "scenarios/soak-broken-controller.json",
            "--duration",
            "60",
            "--junit",
            junit.to_str().unwrap(),
            "--json",
            rj.to_str().unwrap(),
        ],
        &tmp.path().join("out"),
    );
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&rj);
    assert_eq!(r["verdict"], "fail");
    let failures: Vec<String> = r["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    let text = failures.join("\n");
    assert!(text.contains("tracking error"), "{text}");
    assert!(
        text.contains("controller_hang") && text.contains("recovered"),
        "{text}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("verdict FAIL"), "{stdout}");
    let xml = std::fs::read_to_string(&junit).expect("junit");
    assert!(xml.contains("<failure"), "{xml}");
}

#[test]
fn a_killed_bridge_leaves_a_trace_that_hil_report_reads_up_to_the_crash() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("out");
    let mut child = Command::new(hil_bin())
        .args([
            "soak",
            "scenarios/soak-faults.json",
            "--duration",
            "30",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    // Wait for the run to be well under way, then kill -9 the process writing the trace.
    let t0 = std::time::Instant::now();
    let bridge_pid = loop {
        assert!(t0.elapsed().as_secs() < 60, "the soak did not start");
        let ready = std::fs::read_dir(&out)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| e.ok())
            .map(|e| e.path());
        if let Some(st) = ready
            .as_ref()
            .and_then(|d| std::fs::read_to_string(d.join("status.json")).ok())
        {
            let v: serde_json::Value = serde_json::from_str(&st).unwrap_or_default();
            if v["cycles"].as_u64().unwrap_or(0) >= 5000 {
                let pid =
                    std::fs::read_to_string(ready.unwrap().join("bridge.ready")).expect("pid");
                break pid.trim().parse::<i32>().expect("pid");
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(bridge_pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .expect("kill -9 the bridge");
    let status = child.wait().expect("wait");
    assert_eq!(
        status.code(),
        Some(1),
        "a run with a dead bridge fails its verdict"
    );
    let dir = run_dir(&out);
    let o = Command::new(hil_bin())
        .args(["report", dir.to_str().unwrap(), "--quiet"])
        .current_dir(root())
        .output()
        .expect("hil report");
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&dir.join("report.json"));
    // Everything up to the last flushed second is there: at least the 5 s seen before the kill.
    let records = r["trace"]["records"].as_u64().unwrap();
    assert!(records >= 4000, "{}", r["trace"]);
    assert_eq!(r["trace"]["truncated"], true, "{}", r["trace"]);
    assert!(
        r["failures"].to_string().contains("bridge"),
        "{}",
        r["failures"]
    );
}

#[test]
#[ignore = "stage 2 (a soak judged on real time): .ci/run runs it with --ignored, see README Development"]
fn the_c_pid_library_soaks_in_the_loop_and_passes() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let lib = build_c_lib(tmp.path(), "pid", "examples/c-pid/pid.c", &[]);
    let rj = tmp.path().join("r.json");
    let o = soak(
        &[
            "scenarios/soak-faults.json",
            "--duration",
            "14",
            "--controller-lib",
            lib.to_str().unwrap(),
            "--json",
            rj.to_str().unwrap(),
        ],
        &tmp.path().join("out"),
    );
    let r = json(&rj);
    assert_passed_if_real_time(&o, &r);
    assert!(
        r["controller"].as_str().unwrap().starts_with("library:"),
        "{}",
        r["controller"]
    );
}

#[test]
#[ignore = "stage 2 (a soak judged on real time): .ci/run runs it with --ignored, see README Development"]
fn a_controller_command_runs_as_the_controller_here_hil_itself_as_the_external_executable() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let rj = tmp.path().join("r.json");
    let cmd = format!(
        "exec '{}' controller --config \"$HIL_RUN_CONFIG\"",
        hil_bin().display()
    );
    let o = soak(
        &[
            "scenarios/soak-faults.json",
            "--duration",
            "8",
            "--controller-cmd",
            &cmd,
            "--json",
            rj.to_str().unwrap(),
        ],
        &tmp.path().join("out"),
    );
    let r = json(&rj);
    assert_passed_if_real_time(&o, &r);
    assert!(r["controller"].as_str().unwrap().starts_with("command:"));
}

#[test]
fn a_missing_controller_library_is_an_error_naming_the_file() {
    let o = common::hil(&[
        "soak",
        "scenarios/soak-faults.json",
        "--controller-lib",
        "/nonexistent/libnothing.so",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent/libnothing.so"), "{err}");
}

/// The pid of the `hil plant` process whose config lies under `out`, once it runs (by its
/// environment: the path is not on its command line).
fn plant_pid_under(out: &Path) -> Option<i32> {
    let out = out.to_str()?;
    std::fs::read_dir("/proc").ok()?.find_map(|e| {
        let e = e.ok()?;
        let pid: i32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        // Its run.json's path is in its environment (HIL_RUN_CONFIG), not on its command line.
        let environ = std::fs::read(e.path().join("environ")).ok()?;
        let is_plant = args.get(1) == Some(&&b"plant"[..])
            && environ.split(|b| *b == 0).any(|v| {
                std::str::from_utf8(v).is_ok_and(|v| {
                    v.strip_prefix("HIL_RUN_CONFIG=")
                        .is_some_and(|p| p.starts_with(out))
                })
            });
        is_plant.then_some(pid)
    })
}

/// A host stall of the emulator, made real: the plant process is stopped (SIGSTOP) for
/// 150 ms and continued. The plant then catches up its periods, physics time never skipping,
/// and the loop must stay closed in plant time: the controller answers each caught-up period,
/// so the catch-up is not open loop with the command held.
#[test]
#[ignore = "stage 2 (a soak judged on real time): .ci/run runs it with --ignored, see README Development"]
fn a_plant_stopped_by_the_host_catches_up_with_the_loop_closed() {
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("out");
    let rj = tmp.path().join("r.json");
    let child = Command::new(hil_bin())
        .args(["soak", "scenarios/soak-faults.json", "--duration", "4"])
        .args([
            "--json",
            rj.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .current_dir(root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn hil soak");
    // Wait for the plant to start its loop (it writes plant-start.json), then 1.5 s more:
    // past the settling second, before the first fault at 3 s.
    let start = std::time::Instant::now();
    let pid = loop {
        let started = std::fs::read_dir(&out)
            .ok()
            .and_then(|mut d| d.next())
            .and_then(|e| e.ok())
            .is_some_and(|e| e.path().join("plant-start.json").exists());
        if let (true, Some(pid)) = (started, plant_pid_under(&out)) {
            break pid;
        }
        assert!(
            start.elapsed().as_secs() < 30,
            "the plant did not start within 30 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let signal = |sig: &str| {
        let st = Command::new("kill")
            .args([sig, &pid.to_string()])
            .status()
            .expect("kill");
        assert!(st.success(), "kill {sig} {pid}");
    };
    signal("-STOP");
    std::thread::sleep(std::time::Duration::from_millis(150));
    signal("-CONT");
    let o = child.wait_with_output().expect("hil soak");
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&rj);
    // The stop made at least 140 periods late (noise only adds).
    let overruns = r["timing"]["overruns"].as_u64().unwrap();
    assert!(overruns >= 140, "{overruns} overruns: {:#}", r["timing"]);
    // Each overrun period whose command came: the loop closed during the catch-up.
    let dir = run_dir(&out);
    let csv = tmp.path().join("trace.csv");
    let rep = common::hil(&[
        "report",
        dir.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(
        matches!(rep.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&rep)
    );
    let text = std::fs::read_to_string(&csv).expect("csv");
    let (mut overrun, mut answered) = (0u64, 0u64);
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let flags: u32 = f[3].parse().expect("flags");
        if flags & 2 != 0 {
            overrun += 1;
            answered += u64::from(!f[2].is_empty());
        }
    }
    assert!(overrun >= 140, "{overrun} overrun periods in the trace");
    // Open-loop catch-up answers none; closed-loop answers nearly all (a few may miss their
    // budget to noise).
    assert!(
        answered * 2 >= overrun,
        "{answered} of {overrun} overrun periods were answered by the controller"
    );
    eprintln!("{answered} of {overrun} overrun periods answered during the catch-up");
}

#[test]
fn the_evidence_of_who_held_the_cpu_is_in_the_trace_and_the_report() {
    // Only what holds on a busy machine: the controller's step CPU time was measured in
    // most periods (CLOCK_THREAD_CPUTIME_ID exists everywhere), every measure is finite, and
    // every listed window says who caused it.
    let _g = serial();
    let tmp = tempfile::tempdir().expect("tmp");
    let rj = tmp.path().join("r.json");
    let o = soak(
        &[
            "scenarios/soak-faults.json",
            "--duration",
            "3",
            "--json",
            rj.to_str().unwrap(),
        ],
        &tmp.path().join("out"),
    );
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&rj);
    let e = &r["cpu_evidence"];
    let periods = r["timing"]["periods"].as_u64().unwrap_or(0);
    let cpu = e["controller_cpu_periods"]
        .as_u64()
        .expect("controller_cpu_periods");
    assert!(cpu > 0 && cpu <= periods, "{e}");
    assert!(
        e["controller_step_cpu_max_us"]
            .as_f64()
            .is_some_and(f64::is_finite),
        "{e}"
    );
    for k in ["controller_sched_wait_ms", "plant_sched_wait_ms"] {
        assert!(
            e[k].is_null() || e[k].as_f64().is_some_and(|v| v.is_finite() && v >= 0.0),
            "{k}: {e}"
        );
    }
    // Measuring it costs the loops no allocation.
    for p in ["plant", "controller"] {
        let n = &r["loop_allocations"][p]["allocations"];
        assert_eq!(n.as_u64(), Some(0), "{p}: {}", r["loop_allocations"]);
    }
    let f = r["judged_fraction"].as_f64().expect("judged_fraction");
    assert!((0.0..=1.0).contains(&f), "{f}");
    for h in r["harness_stalls"].as_array().expect("harness_stalls") {
        assert!(
            ["machine", "harness", "controller"].contains(&h["attribution"].as_str().unwrap_or("")),
            "{h}"
        );
    }
}
