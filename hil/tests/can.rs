//! The loop over a real kernel CAN bus (vcan). This kernel may have no CAN: these tests are
//! `#[ignore]`d with the reason, and `scripts/vcan-in-vm` runs them (`--ignored`) inside a VM
//! whose stock kernel has vcan (CI does, on every run). On a machine where
//! `ip link add dev vcan0 type vcan` works they run natively the same way.

use std::path::Path;

use serde_json::Value;

mod common;
use common::{describe, hil, json, root, s};

const WHY: &str = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)";

fn iface() -> String {
    std::env::var("HIL_CAN_IFACE").unwrap_or_else(|_| "vcan0".into())
}

fn lockstep_equals_sim(fd: bool) {
    let dir = tempfile::tempdir().unwrap();
    let (sim, run) = (dir.path().join("sim.csv"), dir.path().join("run.csv"));
    let wire = if fd { "can-fd" } else { "can" };
    let o = hil(&[
        "sim",
        "scenarios/three-axis-scan.json",
        "--controller",
        "proposed",
        "--seed",
        "3",
        "--wire",
        wire,
        "--trace",
        s(&sim),
        "--json",
        s(&dir.path().join("s.json")),
        "-q",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let link = format!("can:{}", iface());
    let (report, runs) = (dir.path().join("r.json"), dir.path().join("runs"));
    let mut args = vec![
        "run",
        "scenarios/three-axis-scan.json",
        "--link",
        &link,
        "--lockstep",
        "--controller",
        "proposed",
        "--seed",
        "3",
        "--duration",
        "1.0",
        "--trace",
        s(&run),
        "--json",
        s(&report),
        "--out",
        s(&runs),
        "-q",
    ];
    if fd {
        args.push("--can-fd");
    }
    let o = hil(&args);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    // The values sent saturated are counted over the real bus too (the plant's sample fields,
    // the controller's demand), and the 1 s run is a prefix of the 4 s sim: no more than it.
    let sat = &json(&report)["runs"][0]["field_saturations"];
    let sim_sat = &json(&dir.path().join("s.json"))["runs"][0]["field_saturations"];
    for field in ["encoder_counts", "gyro_lsb", "demand"] {
        for i in 0..3 {
            let (r, m) = (sat[field][i].as_u64(), sim_sat[field][i].as_u64());
            assert!(
                r.is_some() && m.is_some() && r <= m,
                "{field}[{i}]: run {sat} against sim {sim_sat}"
            );
        }
    }
    let sim = std::fs::read_to_string(&sim).unwrap();
    let run = std::fs::read_to_string(&run).unwrap();
    let run_lines: Vec<&str> = run.lines().collect();
    assert_eq!(run_lines.len(), 1002, "one header and 1001 periods");
    for (i, (a, b)) in sim.lines().zip(&run_lines).enumerate() {
        assert_eq!(
            a, *b,
            "line {i} of the CAN lockstep trace differs from hil sim --wire {wire}"
        );
    }
    let r = json(&report);
    let t = &r["runs"][0]["timing"];
    for k in ["crc_errors", "counter_errors", "lost_frames"] {
        assert_eq!(t[k], 0, "{k}: {t}");
    }
    // CAN FD frames carry the run's MAC (checked: none forged); classic frames have no room
    // for one (not checked: null).
    for k in ["forged_commands", "forged_samples"] {
        match fd {
            true => assert_eq!(t[k], 0, "{k}: {t}"),
            false => assert!(t[k].is_null(), "{k}: {t}"),
        }
    }
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn lockstep_over_classic_can_equals_hil_sim_with_the_can_scaling() {
    let _ = WHY;
    lockstep_equals_sim(false);
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn lockstep_over_can_fd_equals_hil_sim_with_the_can_fd_scaling() {
    lockstep_equals_sim(true);
}

/// Issue 10, item 5: a lockstep run over the real bus with a bus-off of 1,000 periods (the
/// plant's end of the bus silent for the window, by plant time) equals `hil sim --wire` with
/// the same outage, bit for bit: after it the controller resynchronises on the plant's full
/// cycle counter, and the 1,000 lost samples are counted as 1,000.
fn lockstep_bus_off_equals_sim(fd: bool) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("scenarios/bench-sine.json")).unwrap();
    let mut doc: Value = serde_json::from_str(&text).unwrap();
    doc["name"] = "bench-sine-bus-off".into();
    doc["faults"] = serde_json::json!([
        { "start_s": 0.3, "duration_s": 1.0, "fault": { "can_bus_off": {} } }
    ]);
    doc["soak"] = serde_json::json!({ "rearm_after_commands": 10 });
    let scenario = dir.path().join("bench-sine-bus-off.json");
    std::fs::write(&scenario, doc.to_string()).unwrap();
    let wire = if fd { "can-fd" } else { "can" };
    let (sim, run) = (dir.path().join("sim.csv"), dir.path().join("run.csv"));
    let o = hil(&[
        "sim",
        s(&scenario),
        "--controller",
        "proposed",
        "--seed",
        "3",
        "--wire",
        wire,
        "--trace",
        s(&sim),
        "--json",
        s(&dir.path().join("s.json")),
        "-q",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let losses = json(&dir.path().join("s.json"))["runs"][0]["link_losses"].clone();
    assert_eq!(losses["samples_lost"], 1000, "{losses}");
    let link = format!("can:{}", iface());
    let (report, runs) = (dir.path().join("r.json"), dir.path().join("runs"));
    let mut args = vec![
        "run",
        s(&scenario),
        "--link",
        &link,
        "--lockstep",
        "--controller",
        "proposed",
        "--seed",
        "3",
        "--trace",
        s(&run),
        "--json",
        s(&report),
        "--out",
        s(&runs),
        "-q",
    ];
    if fd {
        args.push("--can-fd");
    }
    let o = hil(&args);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let sim = std::fs::read_to_string(&sim).unwrap();
    let run = std::fs::read_to_string(&run).unwrap();
    assert_eq!(run.lines().count(), 2002, "one header and 2001 periods");
    for (i, (a, b)) in sim.lines().zip(run.lines()).enumerate() {
        assert_eq!(
            a, b,
            "line {i}: the lockstep run over {link} with a 1000-period bus-off differs from hil sim --wire {wire}"
        );
    }
    let r = json(&report);
    let t = &r["runs"][0]["timing"];
    assert_eq!(t["lost_samples"], 1000, "the controller's count: {t}");
    assert_eq!(t["injected_sample_drops"], 1000, "{t}");
    assert_eq!(
        t["deadline_misses"], losses["periods_without_command"],
        "{t}"
    );
    assert_eq!(t["crc_errors"], 0, "{t}");
    // The bus monitor saw the outage as it is: 1,000 cycles without a SYNC, one jump of the
    // SYNC counter across them (the protocol counts a jump as one counter irregularity).
    assert_eq!(t["bus"]["lost_cycles"], 1000, "{t}");
    assert_eq!(t["counter_errors"], 1, "{t}");
    println!(
        "{wire}: lockstep bus-off of 1000 periods: {} lines identical to hil sim",
        run.lines().count()
    );
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn a_lockstep_bus_off_of_1000_periods_over_classic_can_equals_hil_sim() {
    lockstep_bus_off_equals_sim(false);
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn a_lockstep_bus_off_of_1000_periods_over_can_fd_equals_hil_sim() {
    lockstep_bus_off_equals_sim(true);
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn a_real_time_run_over_vcan_loses_and_corrupts_no_frame() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let link = format!("can:{}", iface());
    let o = hil(&[
        "run",
        "scenarios/three-axis-scan.json",
        "--link",
        &link,
        "--controller",
        "nftsmc",
        "--duration",
        "3",
        "--json",
        s(&report),
        "--out",
        s(&dir.path().join("runs")),
    ]);
    // The verdict may fail on emulator noise (a stall tripping the watchdog); an error may not.
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&report);
    assert_eq!(r["link"], link);
    let run = &r["runs"][0];
    let t = &run["timing"];
    assert_eq!(run["complete"], true, "{run}");
    assert_eq!(t["periods"], 3001, "{t}");
    // CAN frames carry no MAC: the forged counts are not checked, `null`, never a 0 that
    // reads as "checked, none found".
    for k in ["forged_commands", "forged_samples"] {
        assert!(t[k].is_null(), "{k} over CAN: {t}");
    }
    // Never corrupted, never duplicated.
    for k in ["crc_errors", "duplicate_samples"] {
        assert_eq!(t[k], 0, "{k}: {t}");
    }
    // No frame lost while the loop keeps real time. Under software emulation a stall of the
    // whole guest can stop it for tens of ms (the loop then overruns); such a run is reported,
    // its losses counted, but not judged here.
    // The bus load and the frame count follow from the loop keeping its period, so they are
    // judged under the same condition.
    let overruns = t["overruns"].as_u64().unwrap();
    if overruns * 100 < 3001 {
        for k in ["counter_errors", "lost_frames", "lost_samples"] {
            assert_eq!(t[k], 0, "{k}: {t}");
        }
        assert!(
            t["bus_load_pct"]
                .as_f64()
                .is_some_and(|l| l > 10.0 && l < 100.0),
            "{t}"
        );
        assert!(
            t["bus"]["frames"].as_u64().is_some_and(|n| n >= 3 * 3000),
            "{t}"
        );
    } else {
        eprintln!(
            "not judged: the emulator did not keep real time ({overruns} overruns in 3001 \
             periods): losses, bus load and frame count not judged: {t}"
        );
        // What still holds: frames were sent, and the load is a load.
        assert!(t["bus"]["frames"].as_u64().is_some_and(|n| n > 0), "{t}");
        assert!(
            t["bus_load_pct"]
                .as_f64()
                .is_some_and(|l| l > 0.0 && l < 100.0),
            "{t}"
        );
    }
    // The bus log is in candump's format.
    let log = std::fs::read_to_string(Path::new(run["run_dir"].as_str().unwrap()).join("bus.log"))
        .unwrap();
    let first = log.lines().next().unwrap();
    assert!(
        first.starts_with('(') && first.contains(&format!(") {} ", iface())) && first.contains('#'),
        "{first}"
    );
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn the_bench_procedure_against_a_drive_emulator_on_vcan() {
    let dir = tempfile::tempdir().unwrap();
    let link = format!("can:{}", iface());
    // The drive: the bench-sine plant answering SYNC, as a real drive would. It runs until
    // killed (30 s at most), and says when it is ready: no guess of its start-up time.
    let mut drive = std::process::Command::new(common::hil_bin())
        .args([
            "drive-emulator",
            "scenarios/bench-sine.json",
            "--link",
            &link,
            "--duration",
            "30",
        ])
        .current_dir(common::root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut ready = String::new();
    // Kept open until the drive is killed (a closed pipe would fail its later prints).
    let mut drive_out = std::io::BufReader::new(drive.stdout.take().unwrap());
    std::io::BufRead::read_line(&mut drive_out, &mut ready).unwrap();
    assert!(
        ready.contains("ready"),
        "the drive emulator did not start: {ready:?}"
    );
    let report = dir.path().join("r.json");
    let run = || {
        hil(&[
            "run",
            "scenarios/bench-sine.json",
            "--link",
            &link,
            "--no-plant",
            "--allow-root",
            "--max-demand",
            "28",
            "--confirm-torque",
            "--controller",
            "pid",
            "--duration",
            "2",
            "--json",
            s(&report),
            "--out",
            s(&dir.path().join("runs")),
        ])
    };
    let mut o = run();
    // The cycle master stops, by design, when the drive has not answered 20 cycles in a row;
    // a stall of the emulated guest at the start can make that happen once. Twice is a drive
    // that does not answer.
    if o.status.code() == Some(2)
        && String::from_utf8_lossy(&o.stderr).contains("no feedback from the drive")
    {
        eprintln!(
            "not judged: the first attempt: the drive did not answer 20 cycles in a row; retrying once: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        o = run();
    }
    let _ = drive.kill();
    let d = drive.wait_with_output().unwrap();
    drop(drive_out);
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}\n--- drive\n{}",
        describe(&o),
        String::from_utf8_lossy(&d.stderr)
    );
    let r = json(&report);
    let run = &r["runs"][0];
    let t = &run["timing"];
    // Never a corrupted frame, whatever the emulator did.
    assert_eq!(t["crc_errors"], 0, "{t}");
    // A guest that keeps no time at all (seen in CI: 3000 overruns in 3001 periods) starves
    // the drive: the cycle master then stops by design before the end. Reported, not judged.
    let overruns = t["overruns"].as_u64().unwrap_or(u64::MAX);
    let periods = t["periods"].as_u64().unwrap_or(0);
    if run["complete"] != true || overruns.saturating_mul(100) >= periods.max(1) {
        eprintln!(
            "not judged: the emulator did not keep real time ({overruns} overruns in {periods} periods, complete {}): the bench run not judged: {t}",
            run["complete"]
        );
        return;
    }
    assert_eq!(t["counter_errors"], 0, "{t}");
    // Every one of the 2000 cycles is accounted for: answered by the drive, or counted lost
    // (a stall of the emulated guest can make the cycle master miss cycles; how many is
    // noise, so only the accounting and a working majority are asserted).
    let periods = t["periods"].as_u64().unwrap();
    let lost = t["bus"]["lost_cycles"].as_u64().unwrap();
    assert!(periods + lost >= 2000, "{t}");
    let overruns = t["overruns"].as_u64().unwrap();
    if overruns * 100 < periods {
        assert!(periods >= 1000, "{t}");
        assert!(
            t["round_trip_us"]["count"]
                .as_u64()
                .is_some_and(|c| c >= periods * 9 / 10),
            "{t}"
        );
    } else {
        eprintln!(
            "not judged: the emulator did not keep real time ({overruns} overruns in {periods} \
             periods): the drive's answers not counted: {t}"
        );
    }
    // The processes: a bridge and a controller, no plant.
    let names: Vec<&str> = run["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["bridge", "controller"]);
}

/// `hil soak scenarios/soak-can.json` over the vcan for `duration` s with `extra` arguments
/// (and `--junit j.xml` in the returned folder); its JSON report. A verdict may fail, an error
/// may not.
fn soak_can(duration: &str, extra: &[&str]) -> (tempfile::TempDir, Value) {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let junit = dir.path().join("j.xml");
    let runs = dir.path().join("runs");
    let link = format!("can:{}", iface());
    let mut args = vec![
        "soak",
        "scenarios/soak-can.json",
        "--link",
        &link,
        "--duration",
        duration,
        "--json",
        s(&report),
        "--junit",
        s(&junit),
        "--out",
        s(&runs),
    ];
    args.extend_from_slice(extra);
    let o = hil(&args);
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&report);
    (dir, r)
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn a_soak_over_vcan_sees_the_error_frames_and_recovers_from_a_bus_off() {
    let (dir, r) = soak_can("16", &[]);
    let link = format!("can:{}", iface());
    let junit = dir.path().join("j.xml");
    let faults = r["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 2, "{faults:#?}");
    let (ef, off) = (&faults[0], &faults[1]);
    assert_eq!(ef["kind"], "can_error_frames");
    assert_eq!(off["kind"], "can_bus_off");
    // What holds whatever the emulator does: both faults were injected (late or not), and
    // the bus-off took the interface down and up.
    for f in [ef, off] {
        assert!(
            f["injection"]["injected_at_s"].is_number(),
            "never injected: {f:#}"
        );
    }
    assert!(
        ef["injection"]["error_frames_written"]
            .as_u64()
            .unwrap_or(0)
            >= 1,
        "{ef:#}"
    );
    let note = off["injection"]["note"].as_str().unwrap_or("");
    assert!(
        note.contains("down") && note.contains("up") && !note.contains("failed"),
        "{off:#}"
    );
    // The rest is timing: judged only while the emulator kept real time (as the other
    // real-time CAN tests: a guest stall of tens of ms is the emulator, not the loop), and each
    // injection only when it began on its schedule (a stalled guest starts it late, and writes
    // fewer frames; the report says when it began).
    let t = &r["timing"];
    let overruns = t["overruns"].as_u64().unwrap();
    let periods = t["periods"].as_u64().unwrap();
    eprintln!(
        "soak over {link}: verdict {} ({overruns} overruns in {periods} periods); failures {}",
        r["verdict"], r["failures"]
    );
    let kept_real_time = overruns * 100 < periods;
    let on_schedule = |f: &Value| {
        let late_s = f["injection"]["injected_at_s"]
            .as_f64()
            .unwrap_or(f64::INFINITY)
            - f["start_s"].as_f64().unwrap();
        kept_real_time && late_s < 0.1
    };
    if on_schedule(ef) {
        // The error frames were written (2 s at 200/s) and the bridge's monitor saw them.
        let written = ef["injection"]["error_frames_written"]
            .as_u64()
            .unwrap_or(0);
        assert!((380..=420).contains(&written), "{ef:#}");
        assert_eq!(ef["detected"], true, "{ef:#}");
        assert!(
            ef["bus_error_frames"].as_u64().unwrap() >= written * 9 / 10,
            "{ef:#}"
        );
        assert_eq!(ef["recovered"], true, "{ef:#}");
    } else {
        eprintln!(
            "not judged: the emulator did not keep real time or began the error frames late: \
             {}",
            ef["injection"]
        );
    }
    if on_schedule(off) {
        // The bus-off: the monitor saw the interface go down, the plant's watchdog reached the
        // safe state and the loop left it after the bus came back.
        assert!(off["bus_down_events"].as_u64().unwrap() >= 1, "{off:#}");
        assert_eq!(off["detected"], true, "{off:#}");
        let entered = off["safe_state_entered_s"].as_f64().expect("safe state");
        let left = off["safe_state_left_s"]
            .as_f64()
            .expect("left the safe state");
        assert!((8.0..8.5).contains(&entered) && left > 8.5, "{off:#}");
        assert_eq!(off["recovered"], true, "{off:#}");
    } else {
        eprintln!(
            "not judged: the emulator did not keep real time or began the bus-off late: {}",
            off["injection"]
        );
    }
    assert!(std::fs::read_to_string(&junit)
        .unwrap()
        .contains("can_bus_off"));
}

/// The C controller of `examples/c-can-controller` (built by `.ci/run`; see the README, CAN),
/// named by `$HIL_CAN_PID`.
fn can_pid_bin() -> String {
    std::env::var("HIL_CAN_PID").unwrap_or_else(|_| {
        panic!(
            "HIL_CAN_PID is not set: build examples/c-can-controller (cc -O2 -static -I include \
             -o target/examples/can-pid examples/c-can-controller/can_pid.c \
             examples/c-pid/pid.c -lm) and pass its path, as .ci/run does"
        )
    })
}

#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn an_external_c_executable_speaking_the_can_protocol_is_the_controller() {
    let link = format!("can:{}", iface());
    // soak-can.json runs at 500 Hz, with the PID retuned for it.
    let cmd = format!(
        "{} --iface {} --axes A --period-ms 2 --kp 400 --ki 5 --kd 2",
        can_pid_bin(),
        iface()
    );
    let (_dir, r) = soak_can("6", &["--controller-cmd", &cmd]);
    assert_eq!(r["controller"], format!("command:{cmd}"));
    // The C controller answered: commands reached the plant on time.
    let t = &r["timing"];
    let periods = t["periods"].as_u64().unwrap();
    let answered = t["round_trip_us"]["count"].as_u64().unwrap();
    let overruns = t["overruns"].as_u64().unwrap();
    eprintln!(
        "C controller over {link}: verdict {}, {answered} of {periods} periods answered on time, \
         {overruns} overruns; failures {}",
        r["verdict"], r["failures"]
    );
    assert_eq!(periods, 3001, "{t}");
    if overruns * 100 < periods {
        // While the emulator kept real time: most periods answered, and the azimuth
        // tracked within its bound (the controller is a real PID, not an echo).
        // (It runs at normal priority: the harness gives SCHED_FIFO to its own processes only.)
        assert!(answered * 100 >= periods * 90, "{t}");
        let gate = r["gates"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["name"].as_str().unwrap().starts_with("A tracking error"))
            .cloned()
            .unwrap();
        assert_eq!(gate["passed"], true, "{gate}");
    } else {
        eprintln!("not judged: the emulator did not keep real time: tracking not judged");
    }
}

/// Issue 14, item 2 on CAN FD: a node on the bus that knows the frame set but not the run's
/// key, and answers every SYNC with a command whose ID, alive counter, echo and E2E CRC are
/// right, has none of them applied: each is refused for its MAC and counted
/// (`timing.forged_commands`), and the run fails naming the cause.
#[test]
#[ignore = "needs a kernel with vcan: `scripts/vcan-in-vm` runs it (see README, CAN)"]
fn commands_forged_on_the_fd_bus_without_the_key_are_refused_counted_and_fail_the_run() {
    use transport::can::protocol::{encode_command, TxCounters};
    use transport::can::{Variant, SYNC_ID};
    use transport::socketcan_link::{open_socket, read_frame, write_frame};
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r.json");
    let link = format!("can:{}", iface());
    let forger = open_socket(&iface(), true, &[SYNC_ID]).expect("a CAN FD socket");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
        .current_dir(root())
        .args([
            "run",
            "scenarios/three-axis-scan.json",
            "--link",
            &link,
            "--can-fd",
        ])
        .args([
            "--controller",
            "pid",
            "--duration",
            "3",
            "--json",
            s(&report),
        ])
        .args(["--out", s(&dir.path().join("runs"))])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("hil run");
    // The guest has one CPU, and the run's plant and controller hold it at SCHED_FIFO 80: a
    // forger at the normal policy got RT throttling's 5 % of it under emulation and answered
    // 3 SYNCs in CI. An attacker above the loop's priority (set after the spawn, so the run's
    // processes do not inherit it); where it is refused, the forger runs as it is.
    let (granted, _dma) = rt::apply(&rt::RtRequest {
        priority: Some(90),
        ..rt::RtRequest::default()
    });
    eprintln!(
        "forger: SCHED_FIFO 90 granted: {}",
        granted.priority.granted
    );
    // Answer SYNCs for 2.5 s of the run with full-scale commands, MAC bytes random.
    let mut tx = TxCounters::default();
    let mut sent = 0u64;
    let until = rt::monotonic_ns() + 8_000_000_000;
    let mut answering_since = None;
    while rt::monotonic_ns() < until {
        let Some(f) = read_frame(&forger, rt::monotonic_ns() + 100_000_000).unwrap() else {
            // A quiet bus: the run has not started, is stalled (an emulated guest stops for
            // tens of ms), or has ended.
            if child.try_wait().unwrap().is_some() {
                break;
            }
            continue;
        };
        if f.id != SYNC_ID || f.len != 4 {
            continue;
        }
        // The newest SYNC queued: answer the cycle that is open now, as an attacker on the
        // bus would (answering a backlog would only make CRC errors of closed cycles).
        let mut f = f;
        while let Some(g) = read_frame(&forger, 0).unwrap() {
            if g.id == SYNC_ID && g.len == 4 {
                f = g;
            }
        }
        let since = *answering_since.get_or_insert_with(rt::monotonic_ns);
        if rt::monotonic_ns() - since > 2_500_000_000 {
            break;
        }
        let k = u64::from(u32::from_le_bytes(f.data[..4].try_into().unwrap()));
        let c = transport::CommandMsg {
            seq: k,
            axes: [transport::AxisCommand { u: 20.0 }; 3],
            ..transport::CommandMsg::default()
        };
        let mut cmd = encode_command(Variant::Fd, &c, &mut tx);
        let n = usize::from(cmd.len);
        let mut junk = [0u8; 16];
        junk.iter_mut()
            .enumerate()
            .for_each(|(i, b)| *b = (k as u8).wrapping_mul(31).wrapping_add(i as u8));
        cmd.data[n..n + 16].copy_from_slice(&junk);
        cmd.len += 16;
        if write_frame(&forger, &cmd).is_ok() {
            sent += 1;
        }
    }
    let o = child.wait_with_output().unwrap();
    assert!(sent > 100, "the forger sent {sent} commands");
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&report);
    let t = &r["runs"][0]["timing"];
    let forged = t["forged_commands"].as_u64().unwrap_or(0);
    let crc = t["crc_errors"].as_u64().unwrap_or(0);
    // Each forged frame is refused: for its MAC when it fits a cycle the plant could take it
    // for (`forged_commands`), else for its CRC (under emulation the forger is scheduled late
    // and answers cycles already closed). A few may still sit unread when the run ends.
    eprintln!("forger on the FD bus: {sent} sent, {forged} refused for the MAC, {crc} for the CRC");
    assert!(forged > 0, "no forged command counted: {t}");
    assert!(
        (forged + crc) * 10 >= sent * 9,
        "{forged} forged and {crc} CRC errors of {sent} sent: {t}"
    );
    let failures = r["failures"].to_string();
    assert!(
        failures.contains("keyed MAC was not the run's"),
        "{failures}"
    );
    // The controller's side was not attacked: its feedback frames all carried the MAC.
    assert_eq!(t["forged_samples"], 0, "{t}");
}
