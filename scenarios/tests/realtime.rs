//! The real-time loop end to end: `hil run` starts three real processes (plant emulator,
//! controller, bridge) over iceoryx2 shared memory. No test here asserts a latency bound:
//! latency lives in the benchmark and the report.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::{describe, hil, root};

/// Real-time runs pin FIFO threads to both CPUs: one at a time, or they measure each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn lockstep_over_iceoryx2_equals_hil_sim_bit_for_bit() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // All three axes on the physical plant with sensor noise: every value crosses the link.
    for (scenario, law, duration) in [
        ("scenarios/three-axis-scan.json", "proposed", "0.6"),
        ("scenarios/paper-sine.json", "pid", "2.0"),
    ] {
        let sim = dir.path().join("sim.csv");
        let run = dir.path().join("run.csv");
        // hil sim has no --duration: run the shipped scenario's own duration for paper-sine,
        // and compare the prefix for the shortened three-axis run.
        let o = hil(&[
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
        ]);
        assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
        let o = hil(&[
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
        ]);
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
                "{scenario} {law}: line {i} of the lockstep trace differs from hil sim"
            );
        }
        assert_eq!(sim_prefix.len(), run_lines.len());
        let r = json(&dir.path().join("r.json"));
        assert_eq!(r["mode"], "lockstep");
        assert_eq!(r["runs"][0]["timing"]["lost_samples"], 0);
        assert_eq!(r["runs"][0]["complete"], true);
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
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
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
    // each either got its command in time (a round trip), missed its deadline, or overran.
    let n = |k: &str| t[k].as_u64().unwrap();
    assert_eq!(t["plant_wake_lateness_us"]["count"], 2001, "{t}");
    assert_eq!(
        t["round_trip_us"]["count"].as_u64().unwrap() + n("deadline_misses") + n("overruns"),
        2001,
        "{t}"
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
    for p in ["plant", "controller"] {
        let a = &run["loop_allocations"][p];
        assert!(a["periods"].as_u64().is_some_and(|n| n > 1900), "{a}");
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

/// Waits for `<runs>/run-*/<name>.ready` and returns the pid in it.
fn wait_pid(runs: &Path, name: &str) -> i32 {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if let Ok(rd) = std::fs::read_dir(runs) {
            for e in rd.flatten() {
                if let Ok(pid) = std::fs::read_to_string(e.path().join(format!("{name}.ready"))) {
                    return pid.trim().parse().unwrap();
                }
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("the {name} process never got ready");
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
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let r = json(&dir.path().join("r2.json"));
    assert_eq!(r["runs"][0]["complete"], true, "{r}");
    assert_eq!(r["runs"][0]["timing"]["periods"], 501);
}
