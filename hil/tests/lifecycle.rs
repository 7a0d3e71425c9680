//! How a real-time run stops and what it leaves (issue 10, items 9 and 11): the three
//! processes never outlive the orchestrator (`kill -9`, SIGHUP, SIGTERM), a Ctrl-C at any point
//! of the start-up still ends with a report, and no run leaves iceoryx2 resources behind.
//! Real `hil run` processes throughout; no test bounds a latency (only generous liveness
//! timeouts).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::{describe, hil_bin, json, root, s, serial};

/// Starts `hil run` of three-axis-scan (pid) in the background.
fn start_run(dir: &Path, duration: &str) -> (Child, PathBuf) {
    let runs = dir.join("runs");
    let child = Command::new(hil_bin())
        .args([
            "run",
            "scenarios/three-axis-scan.json",
            "--controller",
            "pid",
            "--duration",
            duration,
            "--json",
            s(&dir.join("r.json")),
            "--junit",
            s(&dir.join("j.xml")),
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

/// The one run folder under `runs` (waits up to 30 s for it).
fn run_dir(runs: &Path) -> PathBuf {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if let Some(d) = std::fs::read_dir(runs)
            .ok()
            .and_then(|rd| rd.flatten().map(|e| e.path()).find(|p| p.is_dir()))
        {
            return d;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no run folder under {}", runs.display());
}

/// Waits for `<run>/<name>.ready` and returns the pid in it.
fn wait_pid(run: &Path, name: &str) -> i32 {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if let Ok(pid) = std::fs::read_to_string(run.join(format!("{name}.ready"))) {
            if let Ok(pid) = pid.trim().parse() {
                return pid;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("the {name} process never got ready");
}

/// The process exists and is not a zombie.
fn alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|st| {
            st.rsplit_once(") ")
                .and_then(|(_, rest)| rest.chars().next())
        })
        .is_some_and(|state| state != 'Z' && state != 'X')
}

fn signal(pid: i32, sig: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig)
        .unwrap_or_else(|e| panic!("kill {sig:?} {pid}: {e}"));
}

/// The process has installed its handler of SIGINT (bit 2 of `SigCgt`).
fn catches_sigint(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|st| {
            st.lines()
                .find_map(|l| l.strip_prefix("SigCgt:"))
                .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
        })
        .is_some_and(|mask| mask & (1 << (libc_sigint() - 1)) != 0)
}

fn libc_sigint() -> u32 {
    nix::sys::signal::Signal::SIGINT as u32
}

/// The iceoryx2 resources of a run are gone: no service named by its id, no node (alive or
/// dead) of any of its processes.
fn assert_no_iceoryx2_leftovers(run: &Path, pids: &[u32]) {
    let cfg = json(&run.join("run.json"));
    let run_id = cfg["run_id"].as_str().unwrap();
    let services = transport::ipc::run_services(run_id);
    assert!(services.is_empty(), "left by run {run_id}: {services:?}");
    let nodes = transport::ipc::node_pids();
    let left: Vec<&u32> = pids.iter().filter(|p| nodes.contains(p)).collect();
    assert!(
        left.is_empty(),
        "iceoryx2 nodes of the run's processes {left:?} are left (nodes of pids {nodes:?})"
    );
}

#[test]
fn kill_9_of_the_orchestrator_stops_all_three_and_the_bridge_leaves_its_report() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let (mut child, runs) = start_run(dir.path(), "60");
    let run = run_dir(&runs);
    let pids: Vec<i32> = ["bridge", "controller", "plant"]
        .iter()
        .map(|n| wait_pid(&run, n))
        .collect();
    // Killed once the trace holds 600 periods (a busy machine only makes that wait longer).
    let t0 = Instant::now();
    while std::fs::read_to_string(run.join("trace.csv")).map_or(0, |t| t.lines().count()) < 601
        && t0.elapsed() < Duration::from_secs(30)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    signal(child.id() as i32, nix::sys::signal::Signal::SIGKILL);
    let _ = child.wait();
    // A liveness bound, not a latency one: the scenario would run for another minute.
    let t0 = Instant::now();
    while pids.iter().any(|&p| alive(p)) && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left: Vec<&i32> = pids.iter().filter(|&&p| alive(p)).collect();
    for &&p in &left {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(p),
            nix::sys::signal::Signal::SIGKILL,
        );
    }
    assert!(
        left.is_empty(),
        "still running 10 s after the orchestrator's death: {left:?}"
    );
    // The bridge wrote what it had: its report (aborted) and the trace up to that point.
    let b = json(&run.join("bridge-report.json"));
    assert_eq!(b["aborted"], true, "{b}");
    let periods = b["timing"]["periods"].as_u64().unwrap();
    assert!(periods > 500, "{periods} periods recorded");
    let trace = std::fs::read_to_string(run.join("trace.csv")).unwrap();
    assert!(
        trace.lines().count() > 500,
        "{} lines",
        trace.lines().count()
    );
}

/// SIGHUP (the terminal closed) and SIGTERM stop a run like Ctrl-C: the three stopped, the
/// report written, exit 1 (interrupted).
#[test]
fn sighup_and_sigterm_stop_a_run_like_ctrl_c_with_a_report() {
    let _serial = serial();
    for sig in [
        nix::sys::signal::Signal::SIGHUP,
        nix::sys::signal::Signal::SIGTERM,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let (child, runs) = start_run(dir.path(), "60");
        let run = run_dir(&runs);
        let pids: Vec<i32> = ["bridge", "controller", "plant"]
            .iter()
            .map(|n| wait_pid(&run, n))
            .collect();
        std::thread::sleep(Duration::from_millis(800));
        signal(child.id() as i32, sig);
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{sig:?}: {}", describe(&o));
        let r = json(&dir.path().join("r.json"));
        assert_eq!(r["verdict"], "fail", "{sig:?}");
        assert_eq!(r["runs"][0]["interrupted"], true, "{sig:?}: {r}");
        assert!(
            r["failures"]
                .as_array()
                .unwrap()
                .iter()
                .any(|f| f.as_str().unwrap().contains("interrupted")),
            "{sig:?}: {}",
            r["failures"]
        );
        assert!(dir.path().join("j.xml").exists(), "{sig:?}: no JUnit file");
        assert!(
            pids.iter().all(|&p| !alive(p)),
            "{sig:?}: a process outlived the run"
        );
    }
}

/// A Ctrl-C at 0, 10, 20, 40 and 80 ms into the start-up (from the moment `hil` catches
/// SIGINT: before that a signal ends any process, which no program can change) ends with a
/// report (exit 1, `interrupted during start-up` or interrupted after the start) and leaves
/// no iceoryx2 resource of the run.
#[test]
fn ctrl_c_during_start_up_gives_a_report_and_leaves_no_iceoryx2_resources() {
    let _serial = serial();
    for delay_ms in [0u64, 10, 20, 40, 80] {
        let dir = tempfile::tempdir().unwrap();
        let (mut child, _runs) = start_run(dir.path(), "5");
        let t0 = Instant::now();
        while !catches_sigint(child.id()) {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "hil never installed its SIGINT handler"
            );
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        std::thread::sleep(Duration::from_millis(delay_ms));
        signal(child.id() as i32, nix::sys::signal::Signal::SIGINT);
        let o = child.wait_with_output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(1),
            "at {delay_ms} ms: {}",
            describe(&o)
        );
        let r = json(&dir.path().join("r.json"));
        assert_eq!(r["verdict"], "fail", "at {delay_ms} ms: {r}");
        let run = &r["runs"][0];
        assert_eq!(run["interrupted"], true, "at {delay_ms} ms: {r}");
        let failures = common::failures(&r);
        assert!(
            failures.iter().any(|f| f.contains("interrupted")),
            "at {delay_ms} ms: {failures:?}"
        );
        if run["stop_reason"].is_string() {
            assert_eq!(run["stop_reason"], "interrupted during start-up");
            assert!(
                failures
                    .iter()
                    .any(|f| f.ends_with("interrupted during start-up")),
                "{failures:?}"
            );
        }
        assert!(
            dir.path().join("j.xml").exists(),
            "at {delay_ms} ms: no JUnit"
        );
        let run_dir = PathBuf::from(run["run_dir"].as_str().unwrap());
        let pids: Vec<u32> = run["processes"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|p| p["pid"].as_u64().map(|p| p as u32))
            .collect();
        assert_no_iceoryx2_leftovers(&run_dir, &pids);
    }
}

/// A start that fails (the controller cannot start) is an error (exit 2) and leaves no
/// iceoryx2 resource of the processes that did start.
#[test]
fn a_failed_start_leaves_no_iceoryx2_resources() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(hil_bin())
        .args([
            "soak",
            "scenarios/soak-faults.json",
            "--duration",
            "5",
            "--controller-cmd",
            "exit 3",
            "--out",
            s(&dir.path().join("runs")),
            "-q",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let run = run_dir(&dir.path().join("runs"));
    let bridge_pid = std::fs::read_to_string(run.join("bridge.ready"))
        .ok()
        .and_then(|p| p.trim().parse::<u32>().ok());
    let pids: Vec<u32> = bridge_pid.into_iter().collect();
    assert_no_iceoryx2_leftovers(&run, &pids);
}

/// `hil report RUN_DIR` (issue 10, item 12): a run folder holds the resolved scenario it ran
/// (`scenario.json`), so a report rebuilt from it is the same from any working directory and
/// after the scenario file was edited; a truncated trace is read up to its last whole chunk
/// and a fault after the cut is "not observed", not failed.
#[test]
fn a_run_folder_is_self_contained_and_a_fault_after_a_cut_is_not_observed() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    // A copy of the soak scenario, short: a fault at 1 s and one at 3.5 s.
    let mut sc: Value = serde_json::from_str(
        &std::fs::read_to_string(root().join("scenarios/soak-faults.json")).unwrap(),
    )
    .unwrap();
    sc["duration_s"] = 5.0.into();
    sc["faults"] = serde_json::json!([
        { "start_s": 1.0, "duration_s": 0.3, "fault": { "link_delay": { "delay_us": 300 } } },
        { "start_s": 3.5, "duration_s": 0.5, "fault": { "encoder_jump": { "axis": "R", "counts": 200 } } }
    ]);
    let scenario = dir.path().join("copy.json");
    std::fs::write(&scenario, serde_json::to_string_pretty(&sc).unwrap()).unwrap();
    let a = dir.path().join("a.json");
    let o = Command::new(hil_bin())
        .args([
            "soak",
            s(&scenario),
            "--duration",
            "5",
            "--no-rt",
            "--out",
            s(&dir.path().join("runs")),
            "--json",
            s(&a),
            "-q",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let run = run_dir(&dir.path().join("runs"));
    let own = json(&run.join("scenario.json"));
    assert_eq!(own["duration_s"], 5.0, "{own}");
    let first = json(&a);
    assert!(
        first["scenario_source"]
            .as_str()
            .unwrap()
            .starts_with("scenario.json"),
        "{}",
        first["scenario_source"]
    );
    // The scenario file is edited after the run (a gate no run can pass), and the report is
    // rebuilt from another working directory.
    sc["soak"]["max_tracking_error_deg"]["A"] = 1e-12.into();
    sc["duration_s"] = 50.0.into();
    std::fs::write(&scenario, serde_json::to_string_pretty(&sc).unwrap()).unwrap();
    let b = dir.path().join("b.json");
    let o = Command::new(hil_bin())
        .args(["report", s(&run), "--json", s(&b), "-q"])
        .current_dir("/")
        .output()
        .unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    assert_eq!(json(&b), first, "the rebuilt report differs");

    // A copy of the folder with its trace cut in the middle: read up to the cut, the fault
    // after it not observed (and not failed), the run itself not passed.
    let cut = dir.path().join("cut");
    std::fs::create_dir_all(&cut).unwrap();
    for e in std::fs::read_dir(&run).unwrap().flatten() {
        if e.path().is_file() {
            std::fs::copy(e.path(), cut.join(e.file_name())).unwrap();
        }
    }
    let trace = std::fs::read(run.join("trace.mcap")).unwrap();
    std::fs::write(cut.join("trace.mcap"), &trace[..trace.len() * 45 / 100]).unwrap();
    let c = dir.path().join("c.json");
    let o = Command::new(hil_bin())
        .args(["report", s(&cut), "--json", s(&c), "-q"])
        .current_dir("/")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&c);
    assert_eq!(r["verdict"], "fail");
    assert_eq!(r["trace"]["truncated"], true, "{}", r["trace"]);
    let periods = r["timing"]["periods"].as_u64().unwrap();
    assert!(
        periods > 1_000 && periods < 3_500,
        "{periods} periods read before the cut"
    );
    let faults = r["faults"].as_array().unwrap();
    assert_eq!(faults[0]["not_observed"], false, "{}", faults[0]);
    assert_eq!(faults[1]["not_observed"], true, "{}", faults[1]);
    assert!(
        faults[1]["observed"]
            .as_str()
            .unwrap()
            .starts_with("not observed"),
        "{}",
        faults[1]
    );
    let gates = r["gates"].as_array().unwrap();
    let g = gates
        .iter()
        .find(|g| g["name"].as_str().unwrap().starts_with("faults[1]"))
        .unwrap();
    assert_eq!(g["passed"], true, "{g}");
    assert!(g["name"].as_str().unwrap().contains("not observed"), "{g}");
}

/// Unmounts a file system when dropped.
struct Unmount(PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A full file system as `--out` (issue 10, item 10), a real one: a 2 MB tmpfs that the
/// trace fills during the run. `hil run` and `hil soak` still write their `--json` and
/// `--junit` files (on another file system), with the cause and where the trace stops; the
/// verdict is a failure (exit 1): a run whose data was cut is not a pass.
#[test]
fn a_full_disk_as_out_still_gives_the_reports_elsewhere_with_the_cause() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full");
    std::fs::create_dir_all(&full).unwrap();
    let st = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2M", "tmpfs", s(&full)])
        .status();
    assert!(
        st.as_ref().is_ok_and(|s| s.success()),
        "NOT RUN (a failure, not a pass): cannot mount a 2 MB tmpfs at {} ({st:?}); this test \
         needs root and mount(8)",
        full.display()
    );
    let _unmount = Unmount(full.clone());
    for (mode, scenario) in [
        ("run", "scenarios/three-axis-scan.json"),
        ("soak", "scenarios/soak-faults.json"),
    ] {
        let out = full.join(mode);
        let json_path = dir.path().join(format!("{mode}.json"));
        let junit_path = dir.path().join(format!("{mode}.xml"));
        let mut args = vec![mode, scenario, "--duration", "10", "--no-rt"];
        if mode == "run" {
            args.extend(["--controller", "pid"]);
        }
        args.extend([
            "--out",
            s(&out),
            "--json",
            s(&json_path),
            "--junit",
            s(&junit_path),
            "-q",
        ]);
        let o = Command::new(hil_bin())
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{mode}: {}", describe(&o));
        let r = json(&json_path);
        assert_eq!(r["verdict"], "fail", "{mode}");
        let failures = common::failures(&r);
        assert!(
            failures
                .iter()
                .any(|f| f.contains("No space left on device (os error 28)")),
            "{mode}: {failures:?}"
        );
        assert!(
            failures.iter().any(|f| f.contains("trace stopped at k = ")
                || f.contains("the trace ends early at k = ")),
            "{mode}: {failures:?}"
        );
        let xml = std::fs::read_to_string(&junit_path).unwrap();
        assert!(xml.contains("No space left on device"), "{mode}: {xml}");
        let _ = std::fs::remove_dir_all(&out);
    }
    // The disk full before the run starts: no run folder can be written, nothing runs, and
    // the reports elsewhere still say why (every metric missing, never zero).
    let mut filler = std::fs::File::create(full.join("filler")).unwrap();
    let block = vec![0u8; 64 * 1024];
    while std::io::Write::write_all(&mut filler, &block).is_ok() {}
    drop(filler);
    for mode in ["run", "soak"] {
        let json_path = dir.path().join(format!("{mode}-0.json"));
        let junit_path = dir.path().join(format!("{mode}-0.xml"));
        let mut args = vec![
            mode,
            "scenarios/paper-sine.json",
            "--duration",
            "1",
            "--no-rt",
        ];
        if mode == "run" {
            args.extend(["--controller", "pid"]);
        }
        let out = full.join(format!("{mode}-0"));
        args.extend([
            "--out",
            s(&out),
            "--json",
            s(&json_path),
            "--junit",
            s(&junit_path),
            "-q",
        ]);
        let o = Command::new(hil_bin())
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(1),
            "{mode}, full before: {}",
            describe(&o)
        );
        let r = json(&json_path);
        let text = r["failures"].to_string();
        assert!(
            text.contains("not started: the run folder could not be written")
                && text.contains("No space left on device"),
            "{mode}, full before: {text}"
        );
        let run = &r["runs"][0];
        assert!(run["timing"].is_null(), "{mode}: {run}");
        let xml = std::fs::read_to_string(&junit_path).unwrap();
        assert!(xml.contains("No space left on device"), "{mode}: {xml}");
    }
}
