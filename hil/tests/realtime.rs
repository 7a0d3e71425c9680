//! The real-time loop end to end: `hil run` starts three real processes (plant emulator,
//! controller, bridge) over iceoryx2 shared memory. No test here asserts a latency bound:
//! latency lives in the benchmark and the report.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::{build_c_lib, describe, hil, json, root, s, serial};

#[test]
fn lockstep_over_iceoryx2_equals_hil_sim_bit_for_bit() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // The scenario's modelled loop delay: the plant process holds each command as hil sim does.
    let delayed = dir.path().join("paper-sine-delayed.json");
    let mut v = json(&root().join("scenarios/paper-sine.json"));
    v["command_delay"] = serde_json::json!({ "us": 3000 });
    v["$schema"] = Value::Null;
    std::fs::write(&delayed, v.to_string()).unwrap();
    // A controller build too: the C PID of examples/c-pid, a version-2 build.
    let lib = build_c_lib(dir.path(), "pid", "examples/c-pid/pid.c", &[]);
    let build = ["--controller-lib", s(&lib)];
    // All three axes on the physical plant with sensor noise: every value crosses the link.
    for (scenario, law, duration, extra) in [
        ("scenarios/three-axis-scan.json", "proposed", "0.6", &[][..]),
        ("scenarios/paper-sine.json", "pid", "2.0", &[][..]),
        ("scenarios/three-axis-scan.json", "pid", "0.6", &build[..]),
        (s(&delayed), "pid", "2.0", &[][..]),
    ] {
        let sim = dir.path().join("sim.csv");
        let run = dir.path().join("run.csv");
        // hil sim has no --duration: run the shipped scenario's own duration for paper-sine,
        // and compare the prefix for the shortened three-axis run.
        let o = hil(&[
            &[
                "sim",
                scenario,
                "--controller",
                law,
                "--seed",
                "5",
                "--trace",
                s(&sim),
                "--json",
                s(&dir.path().join("s.json")),
                "-q",
            ][..],
            extra,
        ]
        .concat());
        assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
        let o = hil(&[
            &[
                "run",
                scenario,
                "--lockstep",
                "--controller",
                law,
                "--seed",
                "5",
                "--duration",
                duration,
                "--trace",
                s(&run),
                "--json",
                s(&dir.path().join("r.json")),
                "--out",
                s(&dir.path().join("runs")),
                "-q",
            ][..],
            extra,
        ]
        .concat());
        assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
        let sim = std::fs::read_to_string(&sim).unwrap();
        let run = std::fs::read_to_string(&run).unwrap();
        let n_run = run.lines().count();
        assert!(n_run > 500, "{scenario}: only {n_run} trace lines");
        let sim_prefix: Vec<&str> = sim.lines().take(n_run).collect();
        let run_lines: Vec<&str> = run.lines().collect();
        for (i, (a, b)) in sim_prefix.iter().zip(&run_lines).enumerate() {
            assert_eq!(
                a, b,
                "{scenario} {law} {extra:?}: line {i} of the lockstep trace differs from hil sim"
            );
        }
        assert_eq!(sim_prefix.len(), run_lines.len());
        let r = json(&dir.path().join("r.json"));
        assert_eq!(r["mode"], "lockstep");
        assert_eq!(r["runs"][0]["timing"]["lost_samples"], 0);
        assert_eq!(r["runs"][0]["complete"], true);
        let t = &r["runs"][0]["timing"];
        for k in [
            "lost_truth",
            "lost_telemetry",
            "missing_truth",
            "missing_telemetry",
        ] {
            assert_eq!(t[k], 0, "{k}: {t}");
        }
        if scenario == "scenarios/paper-sine.json" {
            // The whole run: the bridge's metrics (from its trace on disk, streamed) are
            // hil sim's (from the rows in memory), bit for bit.
            let sim = json(&dir.path().join("s.json"));
            assert_eq!(r["runs"][0]["axes"], sim["runs"][0]["axes"]);
            assert_eq!(
                r["runs"][0]["diverged_at_s"],
                sim["runs"][0]["diverged_at_s"]
            );
        }
    }
}

#[test]
fn a_real_time_run_loses_and_duplicates_nothing_and_reports_its_timing() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let o = hil(&[
        "run",
        "scenarios/three-axis-scan.json",
        "--controller",
        "nftsmc",
        "--duration",
        "2",
        "--json",
        s(&report),
        "--out",
        s(&dir.path().join("runs")),
        "--hlog",
    ]);
    // A verdict may fail on this shared VM (a host stall can trip the watchdog); an error may not.
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&report);
    let run = &r["runs"][0];
    let t = &run["timing"];
    assert_eq!(run["complete"], true, "{run}");
    assert_eq!(t["periods"], 2001, "{t}");
    assert_eq!(t["lost_samples"], 0, "{t}");
    assert_eq!(t["duplicate_samples"], 0, "{t}");
    for k in ["samples", "truth"] {
        assert_eq!(t["monitor_loss"][k], 0, "the bridge missed {k}: {t}");
    }
    for k in [
        "round_trip_us",
        "plant_wake_lateness_us",
        "controller_compute_us",
    ] {
        for q in ["min", "p50", "p99", "p999", "max"] {
            assert!(t[k][q].as_f64().is_some_and(|v| v >= 0.0), "{k}.{q}: {t}");
        }
        assert!(
            t[k]["count"].as_u64().is_some_and(|n| n > 0),
            "{k}.count: {t}"
        );
    }
    // Every period is accounted for, however noisy the machine: the plant woke for each, and
    // each either got its command (a round trip), missed its deadline, or overran. An overrun
    // period is caught up with the loop closed, so it may also have its command (a round trip
    // and an overrun both): round trips + misses <= periods <= round trips + misses + overruns.
    let n = |k: &str| t[k].as_u64().unwrap();
    assert_eq!(t["plant_wake_lateness_us"]["count"], 2001, "{t}");
    let answered_or_missed = t["round_trip_us"]["count"].as_u64().unwrap() + n("deadline_misses");
    assert!(answered_or_missed <= 2001, "a period counted twice: {t}");
    assert!(
        answered_or_missed + n("overruns") >= 2001,
        "a period neither answered, missed nor overrun: {t}"
    );
    for k in ["deadline_misses", "overruns", "safe_state_entries"] {
        assert!(t[k].is_u64(), "{k}: {t}");
    }
    let mn = &t["machine_noise"];
    assert!(
        mn["canary"]["windows"].as_u64().is_some_and(|w| w > 0),
        "{mn}"
    );
    assert_eq!(
        mn["misses_explained"].as_u64().unwrap() + mn["misses_unexplained"].as_u64().unwrap(),
        t["deadline_misses"].as_u64().unwrap()
    );
    for p in ["plant", "controller", "bridge"] {
        for k in ["priority", "affinity", "mlock", "dma_latency"] {
            assert!(
                run["rt"][p][k]["granted"].is_boolean(),
                "rt.{p}.{k}: {}",
                run["rt"]
            );
        }
    }
    // The harness's real-time loops allocate nothing (the link's own allocations are apart).
    // Counted over the run: every plant period after the first few; the controller's steps
    // (a busy machine makes it skip stale samples, so only a share of them is certain).
    let plant_periods = t["plant_periods"].as_u64().unwrap();
    for p in ["plant", "controller"] {
        let a = &run["loop_allocations"][p];
        let (n, from) = (
            a["periods"].as_u64().unwrap(),
            a["from_period"].as_u64().unwrap(),
        );
        if p == "plant" {
            assert_eq!(n + from, plant_periods, "{a}");
        } else {
            assert!(n > 0 && n + from <= plant_periods, "{a}");
        }
        assert_eq!(a["allocations"], 0, "the {p} loop allocated: {a}");
    }
    // The HdrHistogram interval log: a header and one interval per second.
    let hlog = std::fs::read_to_string(
        Path::new(run["run_dir"].as_str().unwrap()).join("round-trip.hlog"),
    )
    .unwrap();
    assert!(hlog.contains("#[StartTime: "), "{hlog}");
    let intervals = hlog
        .lines()
        .filter(|l| l.starts_with("Tag=round_trip,"))
        .count();
    assert_eq!(
        intervals, 3,
        "2001 periods: two full seconds and one period: {hlog}"
    );
    // The tracking metrics are there, as hil sim reports them.
    assert!(run["axes"]["A"]["pos_mae_deg"].is_number(), "{run}");
    assert!(run["axes"]["P"]["steps"].is_array(), "{run}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("round trip") && stdout.contains("p99.9"),
        "{stdout}"
    );
}

/// Starts `hil run` in the background; returns the child and its runs folder.
fn start_run(dir: &Path, duration: &str) -> (std::process::Child, PathBuf) {
    let runs = dir.join("runs");
    let child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "--junit",
            s(&dir.join("j.xml")),
            "scenarios/three-axis-scan.json",
            "--controller",
            "pid",
            "--duration",
            duration,
            "--json",
            s(&dir.join("r.json")),
            "--out",
            s(&runs),
            "-q",
        ])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (child, runs)
}

/// Starts a real-time `hil run` of paper-sine (pid) for `duration` s in the background, its
/// report in `dir/r.json` and its folder under `dir/runs`.
fn start_paper_sine(dir: &Path, duration: &str) -> (std::process::Child, PathBuf) {
    let runs = dir.join("runs");
    let child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "scenarios/paper-sine.json",
            "--controller",
            "pid",
            "--duration",
            duration,
            "--json",
            s(&dir.join("r.json")),
            "--out",
            s(&runs),
            "-q",
        ])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (child, runs)
}

/// Waits for `<runs>/run-*/<name>.ready` and returns the pid in it.
fn wait_pid(runs: &Path, name: &str) -> i32 {
    common::wait_ready(runs, name).1
}

fn kill(pid: i32, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig} {pid}");
}

#[test]
fn killing_the_controller_sends_the_plant_to_its_safe_state_and_the_report_says_so() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (child, runs) = start_run(dir.path(), "4");
    let _plant = wait_pid(&runs, "plant");
    let controller = wait_pid(&runs, "controller");
    std::thread::sleep(Duration::from_millis(500));
    kill(controller, "-KILL");
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&dir.path().join("r.json"));
    let run = &r["runs"][0];
    assert_eq!(r["verdict"], "fail");
    let t = &run["timing"];
    assert!(t["safe_state_entries"].as_u64().unwrap() >= 1, "{t}");
    assert!(t["max_consecutive_misses"].as_u64().unwrap() >= 20, "{t}");
    let procs = run["processes"].as_array().unwrap();
    let c = procs.iter().find(|p| p["name"] == "controller").unwrap();
    assert_eq!(c["status"], "killed by SIGKILL", "{procs:?}");
    assert!(
        r["failures"].as_array().unwrap().iter().any(|f| f
            .as_str()
            .unwrap()
            .contains("the controller process died: killed by SIGKILL")),
        "{}",
        r["failures"]
    );
    assert!(
        r["failures"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f.as_str().unwrap().contains("safe state")),
        "{}",
        r["failures"]
    );
    // The JUnit report says the same.
    let xml = std::fs::read_to_string(dir.path().join("j.xml")).unwrap();
    assert!(
        xml.contains("the controller process died: killed by SIGKILL"),
        "{xml}"
    );
    assert!(
        xml.contains("the plant never enters its safe state (pid, seed 0)"),
        "{xml}"
    );
    // The others were stopped, and the bridge still wrote the trace up to the end.
    assert!(run["interrupted"] == true || run["complete"] == false);
    let trace =
        std::fs::read_to_string(Path::new(run["run_dir"].as_str().unwrap()).join("trace.csv"))
            .unwrap();
    assert!(
        trace.lines().count() > 500,
        "trace lost: {} lines",
        trace.lines().count()
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("the controller process died: killed by SIGKILL"),
        "{stderr}"
    );
}

#[test]
fn ctrl_c_stops_all_three_and_still_writes_the_report_and_trace() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (child, runs) = start_run(dir.path(), "30");
    let _plant = wait_pid(&runs, "plant");
    std::thread::sleep(Duration::from_millis(800));
    kill(child.id() as i32, "-INT");
    let t0 = Instant::now();
    let o = child.wait_with_output().unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(20),
        "the run did not stop on SIGINT"
    );
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&dir.path().join("r.json"));
    let run = &r["runs"][0];
    assert_eq!(run["interrupted"], true);
    let rows = run["timing"]["periods"].as_u64().unwrap();
    assert!(rows > 300 && rows < 30_000, "{rows} periods recorded");
    // Periods without truth have a row too (marked, every axis cell empty).
    let rows = rows + run["timing"]["missing_truth"].as_u64().unwrap();
    let trace =
        std::fs::read_to_string(Path::new(run["run_dir"].as_str().unwrap()).join("trace.csv"))
            .unwrap();
    assert_eq!(
        trace.lines().count() as u64,
        rows + 1,
        "the trace has every recorded period"
    );
}

#[test]
fn a_run_after_kill_9_of_every_process_starts_cleanly() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (mut child, runs) = start_run(dir.path(), "30");
    let pids: Vec<i32> = ["plant", "controller", "bridge"]
        .iter()
        .map(|n| wait_pid(&runs, n))
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    kill(child.id() as i32, "-KILL");
    for p in pids {
        kill(p, "-KILL");
    }
    let _ = child.wait();
    // A new run: its nodes remove the dead nodes' resources; its services are its own.
    let o = hil(&[
        "run",
        "scenarios/paper-steps.json",
        "--lockstep",
        "--controller",
        "nftsmc",
        "--duration",
        "0.5",
        "--json",
        s(&dir.path().join("r2.json")),
        "--out",
        s(&dir.path().join("runs2")),
        "-q",
    ]);
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&dir.path().join("r2.json"));
    assert_eq!(r["runs"][0]["complete"], true, "{r}");
    assert_eq!(r["runs"][0]["timing"]["periods"], 501);
}

/// A trace read as text: the header's column index by name, and the rows' cells.
struct Csv {
    cols: std::collections::HashMap<String, usize>,
    rows: Vec<Vec<String>>,
}

impl Csv {
    fn read(p: &Path) -> Csv {
        let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let mut lines = text.lines();
        let cols = lines
            .next()
            .unwrap()
            .split(',')
            .enumerate()
            .map(|(i, c)| (c.to_string(), i))
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        Csv { cols, rows }
    }
    fn cell<'a>(&self, row: &'a [String], col: &str) -> &'a str {
        &row[self.cols[col]]
    }
    fn f64(&self, row: &[String], col: &str) -> Option<f64> {
        let c = self.cell(row, col);
        (!c.is_empty()).then(|| c.parse().unwrap())
    }
}

fn signal_for(pid: i32, ms: u64) {
    kill(pid, "-STOP");
    std::thread::sleep(Duration::from_millis(ms));
    kill(pid, "-CONT");
}

/// Issue 10, item 1: a period whose controller telemetry is missing (here: the controller,
/// stopped for 30 ms twice, skips the stale samples when it resumes) is marked missing in the
/// trace (empty reference, `u` and law-term cells; the plant's cells kept), counted, and left
/// out of the tracking metrics, never taken as zeros (which gave `pos_mae_deg` 19.8 deg).
#[test]
fn a_period_without_telemetry_is_missing_in_the_trace_and_left_out_of_the_metrics() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (child, runs) = start_run(dir.path(), "3");
    let _plant = wait_pid(&runs, "plant");
    let controller = wait_pid(&runs, "controller");
    std::thread::sleep(Duration::from_millis(800));
    signal_for(controller, 30);
    std::thread::sleep(Duration::from_millis(600));
    signal_for(controller, 30);
    let o = child.wait_with_output().unwrap();
    // The verdict may fail on this shared VM (misses); an error may not.
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&dir.path().join("r.json"));
    let run = &r["runs"][0];
    let t = &run["timing"];
    let n = |k: &str| t[k].as_u64().unwrap_or_else(|| panic!("timing.{k}: {t}"));
    assert!(
        n("missing_telemetry") > 0,
        "the stops made no period without telemetry: {t}"
    );
    assert!(n("lost_telemetry") >= n("missing_telemetry"), "{t}");
    let trace = Csv::read(&Path::new(run["run_dir"].as_str().unwrap()).join("trace.csv"));
    let (mut missing, mut no_truth) = (0, 0);
    for row in &trace.rows {
        if trace.cell(row, "A_angle_rad").is_empty() {
            // A period whose truth the bridge lost (a busy machine can starve it): every
            // cell empty, counted apart (`missing_truth`).
            no_truth += 1;
            assert_eq!(trace.cell(row, "A_ref_rad"), "", "a row without truth");
            continue;
        }
        if trace.cell(row, "A_ref_rad").is_empty() {
            missing += 1;
            for c in ["A_ref_rad_s", "A_u", "A_u_eq", "A_s", "R_ref_rad", "P_u"] {
                assert_eq!(trace.cell(row, c), "", "{c} of a period without telemetry");
            }
            assert!(trace.f64(row, "A_angle_rad").is_some(), "the truth is kept");
        }
    }
    assert_eq!(
        missing,
        n("missing_telemetry"),
        "the trace marks every one: {t}"
    );
    assert_eq!(no_truth, n("missing_truth"), "rows without truth: {t}");
    // The metrics are those of the periods that have data: max |e1| and max |e2| of axis A
    // (a sine) over [0.2 s, 3 s], recomputed here from the present rows, bit for bit.
    let deg = 180.0 / std::f64::consts::PI;
    let (mut e1, mut e2) = (0.0f64, 0.0f64);
    for row in &trace.rows {
        let (Some(r), Some(rv)) = (trace.f64(row, "A_ref_rad"), trace.f64(row, "A_ref_rad_s"))
        else {
            continue;
        };
        let t_ns = (trace.f64(row, "t_s").unwrap() * 1e9).round() as u64;
        if t_ns < 200_000_000 {
            continue;
        }
        let (y, v) = (
            trace.f64(row, "A_angle_rad").unwrap(),
            trace.f64(row, "A_rate_rad_s").unwrap(),
        );
        e1 = e1.max(((y - r) * deg).abs());
        e2 = e2.max(((v - rv) * deg).abs());
    }
    let a = &run["axes"]["A"];
    assert_eq!(a["pos_mae_deg"].as_f64(), Some(e1), "{a}");
    assert_eq!(a["spd_mae_dps"].as_f64(), Some(e2), "{a}");
}

/// Issue 10, item 2: records the bridge never got are counted from k = 0, not from the first
/// one it received. The bridge is stopped before the plant starts, so its subscriptions
/// overflow and the first records it gets are those of k ~ 1,000 or later: the trace still
/// starts at k = 0 (rows without truth, marked), and the lost truth and telemetry are counted
/// against the periods the plant ran (which once read "periods 4,096, truth loss 0").
#[test]
fn records_lost_before_the_bridge_got_its_first_are_counted_from_k_0() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (child, runs) = start_paper_sine(dir.path(), "6");
    let bridge = wait_pid(&runs, "bridge");
    kill(bridge, "-STOP");
    let _plant = wait_pid(&runs, "plant");
    std::thread::sleep(Duration::from_millis(5_500));
    kill(bridge, "-CONT");
    let o = child.wait_with_output().unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&dir.path().join("r.json"));
    let run = &r["runs"][0];
    let t = &run["timing"];
    let n = |k: &str| t[k].as_u64().unwrap_or_else(|| panic!("timing.{k}: {t}"));
    assert_eq!(n("periods_planned"), 6001, "{t}");
    assert_eq!(n("plant_periods"), 6001, "the plant ran every period: {t}");
    assert!(
        n("lost_truth") > 0,
        "the stopped bridge lost the first truths: {t}"
    );
    assert_eq!(
        n("periods") + n("lost_truth"),
        6001,
        "every period counted: {t}"
    );
    assert_eq!(t["monitor_loss"]["truth"], t["lost_truth"], "{t}");
    assert!(n("lost_telemetry") > 0, "{t}");
    let trace = Csv::read(&Path::new(run["run_dir"].as_str().unwrap()).join("trace.csv"));
    assert_eq!(
        trace.cell(&trace.rows[0], "k"),
        "0",
        "the trace starts at k = 0"
    );
    let without_truth = trace
        .rows
        .iter()
        .filter(|row| trace.cell(row, "A_angle_rad").is_empty())
        .count() as u64;
    assert_eq!(without_truth, n("missing_truth"), "{t}");
    assert!(
        n("missing_truth") > 0 && n("missing_truth") <= n("lost_truth"),
        "{t}"
    );
    assert_eq!(
        trace.rows.len() as u64,
        n("periods") + n("missing_truth"),
        "a row per period with truth, and one marking each missing one"
    );
}

/// The peak resident memory (VmHWM) of the bridge of a lockstep run of `duration` s, KiB:
/// polled from /proc while it runs (its last reading is the peak up to then), and its own
/// figure at the end where it reports one.
fn bridge_peak_kib(dir: &Path, duration: &str) -> u64 {
    let runs = dir.join(format!("runs-{duration}"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "scenarios/paper-sine.json",
            "--lockstep",
            "--controller",
            "pid",
            "--duration",
            duration,
            "--out",
            s(&runs),
            "-q",
        ])
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bridge = wait_pid(&runs, "bridge");
    let mut peak = 0;
    while let Ok(text) = std::fs::read_to_string(format!("/proc/{bridge}/status")) {
        if let Some(kib) = text
            .lines()
            .find(|l| l.starts_with("VmHWM:"))
            .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        {
            peak = peak.max(kib);
        }
        if text
            .lines()
            .any(|l| l.starts_with("State:") && l.contains('Z'))
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let st = child.wait().unwrap();
    assert!(matches!(st.code(), Some(0 | 1 | 3)), "{st}");
    for e in std::fs::read_dir(&runs).unwrap().flatten() {
        if let Some(v) = std::fs::read_to_string(e.path().join("bridge-report.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        {
            peak = peak.max(v["memory_peak_kib"].as_u64().unwrap_or(0));
        }
    }
    assert!(peak > 0, "no memory figure of the bridge");
    peak
}

/// Issue 10, item 13: the bridge of `hil run` keeps nothing per period (it used to keep and
/// lock a row of ~600 bytes per period: 1.09 GB at 1,800 s): a run 12 times longer does not
/// make its peak memory grow by more than a few MB (it grew by ~35 MB here). The metrics are
/// computed from the trace on disk, in two streaming passes.
#[test]
fn the_bridge_memory_does_not_grow_with_the_run() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let short = bridge_peak_kib(dir.path(), "5");
    let long = bridge_peak_kib(dir.path(), "60");
    // 55,000 more periods: 8 MB is under 150 bytes a period.
    assert!(
        long < short + 8 * 1024,
        "the bridge's peak memory grew from {short} KiB (5 s) to {long} KiB (60 s)"
    );
}

/// The controller counts the samples it never received from k = 0 (`lost_samples`), not only
/// the gaps after its first: stopped from before the plant starts, its subscription
/// overflows and the first sample it gets is a late one.
#[test]
fn samples_the_controller_lost_before_its_first_are_counted_from_k_0() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (child, runs) = start_paper_sine(dir.path(), "3");
    let controller = wait_pid(&runs, "controller");
    kill(controller, "-STOP");
    let _plant = wait_pid(&runs, "plant");
    std::thread::sleep(Duration::from_millis(1_500));
    kill(controller, "-CONT");
    let o = child.wait_with_output().unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&dir.path().join("r.json"));
    let t = &r["runs"][0]["timing"];
    let lost = t["lost_samples"].as_u64().unwrap_or_else(|| panic!("{t}"));
    // The controller's first telemetry is of the first sample it got: every period before it
    // is a sample it lost (or skipped as stale), and none of them may be missing from the count.
    let trace = Csv::read(&Path::new(r["runs"][0]["run_dir"].as_str().unwrap()).join("trace.csv"));
    let first_answered = trace
        .rows
        .iter()
        .find(|row| !trace.cell(row, "A_ref_rad").is_empty())
        .map(|row| trace.cell(row, "k").parse::<u64>().unwrap())
        .unwrap_or_else(|| panic!("no period with telemetry: {t}"));
    assert!(first_answered > 0, "the stop delayed the controller: {t}");
    assert!(
        lost + t["stale_samples"].as_u64().unwrap() >= first_answered,
        "{first_answered} samples before the controller's first answer, {lost} counted lost: {t}"
    );
}
