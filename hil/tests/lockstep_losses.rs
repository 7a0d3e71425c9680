//! A scheduled outage in lockstep (issue 10, item 5): the loss faults (`link_burst_loss`,
//! `link_drop`, and on a CAN wire `can_bus_off`) act by plant time and seed, so `hil sim` and
//! `hil run --lockstep` lose the same periods and give the same trace, bit for bit; after an
//! outage of any length the controller steps on the right cycle (its reference is the one of
//! the period, never one shifted by the outage), and every lost sample and period is counted.
//!
//! The same over a real vcan is in `can.rs` (run in the VM).

use std::path::{Path, PathBuf};

use serde_json::{json as j, Value};

mod common;
use common::{describe, hil, json, root, s};

/// `scenarios/NAME.json` with these faults (and a re-arm after 10 on-time commands, so the
/// loop closes again after the outage and the plant's motion depends on every command after
/// it), written into `dir`.
fn with_faults(dir: &Path, name: &str, faults: Value) -> PathBuf {
    let text = std::fs::read_to_string(root().join(format!("scenarios/{name}.json"))).unwrap();
    let mut doc: Value = serde_json::from_str(&text).unwrap();
    doc["name"] = j!(format!("{name}-outage"));
    doc["faults"] = faults;
    doc["soak"] = j!({ "rearm_after_commands": 10 });
    let p = dir.join(format!("{name}-outage.json"));
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap()).unwrap();
    p
}

/// `hil sim` of `scenario` (one law, one seed) with `extra` arguments: (trace text, report).
fn sim(dir: &Path, scenario: &Path, tag: &str, extra: &[&str]) -> (String, Value) {
    let (trace, report) = (
        dir.join(format!("{tag}.csv")),
        dir.join(format!("{tag}.json")),
    );
    let mut args = vec![
        "sim",
        s(scenario),
        "--controller",
        "pid",
        "--seed",
        "5",
        "--trace",
        s(&trace),
        "--json",
        s(&report),
        "-q",
    ];
    args.extend_from_slice(extra);
    let o = hil(&args);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    (std::fs::read_to_string(&trace).unwrap(), json(&report))
}

/// A column of a trace, by name, as text cells.
fn column(trace: &str, name: &str) -> Vec<String> {
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header.iter().position(|h| *h == name).unwrap();
    lines
        .map(|l| l.split(',').nth(i).unwrap().to_string())
        .collect()
}

#[test]
fn an_outage_in_hil_run_lockstep_equals_hil_sim_bit_for_bit_and_every_loss_is_counted() {
    let dir = tempfile::tempdir().unwrap();
    // 1,000 periods without a sample (the watchdog trips at 20, re-arms after 10 commands),
    // then 30 % of the messages dropped both ways for 0.3 s.
    let scenario = with_faults(
        dir.path(),
        "paper-sine",
        j!([
            { "start_s": 0.3, "duration_s": 1.0, "fault": { "link_burst_loss": {} } },
            { "start_s": 1.5, "duration_s": 0.3,
              "fault": { "link_drop": { "direction": "both", "probability": 0.3 } } }
        ]),
    );
    let (sim_trace, sim_report) = sim(dir.path(), &scenario, "sim", &[]);
    let losses = &sim_report["runs"][0]["link_losses"];
    // The burst: 1,000 samples (k = 300 .. 1299), the drops: some of the 300 after.
    let lost = losses["samples_lost"].as_u64().unwrap();
    assert!((1_050..1_200).contains(&lost), "{losses}");
    assert!(losses["commands_lost"].as_u64().unwrap() > 30, "{losses}");
    assert_eq!(losses["controller_lost_samples"], losses["samples_lost"]);
    assert_eq!(
        losses["periods_without_command"].as_u64().unwrap(),
        lost + losses["commands_lost"].as_u64().unwrap()
    );
    assert_eq!(losses["safe_state_entries"], 1, "{losses}");
    assert_eq!(losses["safe_state_exits"], 1, "{losses}");
    // A period the controller never stepped is missing in the trace, never zero.
    let u = column(&sim_trace, "A_u");
    assert_eq!(u.iter().filter(|c| c.is_empty()).count() as u64, lost);
    assert!(u[300..1300].iter().all(String::is_empty));

    let run_trace = dir.path().join("run.csv");
    let report = dir.path().join("r.json");
    let o = hil(&[
        "run",
        s(&scenario),
        "--lockstep",
        "--controller",
        "pid",
        "--seed",
        "5",
        "--trace",
        s(&run_trace),
        "--json",
        s(&report),
        "--out",
        s(&dir.path().join("runs")),
        "-q",
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    let run_trace = std::fs::read_to_string(&run_trace).unwrap();
    assert_eq!(run_trace.lines().count(), 2002, "a header and 2001 periods");
    for (i, (a, b)) in sim_trace.lines().zip(run_trace.lines()).enumerate() {
        assert_eq!(a, b, "line {i}: hil run --lockstep differs from hil sim");
    }
    let r = json(&report);
    let t = &r["runs"][0]["timing"];
    assert_eq!(t["lost_samples"], losses["controller_lost_samples"], "{t}");
    assert_eq!(t["injected_sample_drops"], losses["samples_lost"], "{t}");
    assert_eq!(
        t["deadline_misses"], losses["periods_without_command"],
        "{t}"
    );
    assert_eq!(t["safe_state_entries"], 1, "{t}");
    assert_eq!(t["missing_telemetry"].as_u64(), Some(lost), "{t}");
    assert_eq!(r["runs"][0]["complete"], true);
    // The losses are the faults' (injected), not the link's: no link-loss failure.
    let failures = r["failures"].as_array().cloned().unwrap_or_default();
    assert!(
        !failures
            .iter()
            .any(|f| f.as_str().unwrap_or("").contains("lost and")),
        "{failures:?}"
    );
}

#[test]
fn after_a_bus_off_of_any_length_the_controller_steps_on_the_right_cycle_over_the_can_wire() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, _) = sim(
        dir.path(),
        &root().join("scenarios/bench-sine.json"),
        "clean",
        &["--wire", "can"],
    );
    // Outages of 300 (more than the old 8-bit SYNC counter's 256) and 1,000 periods, on the
    // classic and the FD wire: the reference after the outage is the clean run's, period for
    // period (a controller whose cycle shifted steps against a reference 256 periods stale).
    for (periods, wire) in [(300, "can"), (1000, "can"), (1000, "can-fd")] {
        let duration_s = periods as f64 * 1e-3;
        let scenario = with_faults(
            dir.path(),
            "bench-sine",
            j!([{ "start_s": 0.3, "duration_s": duration_s, "fault": { "can_bus_off": {} } }]),
        );
        let (trace, report) = sim(dir.path(), &scenario, "off", &["--wire", wire]);
        let losses = &report["runs"][0]["link_losses"];
        assert_eq!(losses["samples_lost"], periods, "{wire}: {losses}");
        assert_eq!(
            losses["controller_lost_samples"], periods,
            "{wire}: {losses}"
        );
        let (r_clean, r_off) = (column(&clean, "A_ref_rad"), column(&trace, "A_ref_rad"));
        let end = 300 + periods as usize;
        assert!(r_off[300..end].iter().all(String::is_empty), "{wire}");
        assert_eq!(r_off[..300], r_clean[..300], "{wire}");
        assert_eq!(
            r_off[end..],
            r_clean[end..],
            "{wire}: after a {periods}-period bus-off the controller's reference is not the period's"
        );
        // On a CAN wire a bus-off is the same outage as a burst loss of the same window.
        let burst = with_faults(
            dir.path(),
            "bench-sine",
            j!([{ "start_s": 0.3, "duration_s": duration_s, "fault": { "link_burst_loss": {} } }]),
        );
        let (burst_trace, _) = sim(dir.path(), &burst, "burst", &["--wire", wire]);
        assert_eq!(trace, burst_trace, "{wire}: bus-off and burst loss differ");
    }
    // On the direct wire (iceoryx2) there is no bus to take down: not applied, and said.
    let scenario = with_faults(
        dir.path(),
        "bench-sine",
        j!([{ "start_s": 0.3, "duration_s": 1.0, "fault": { "can_bus_off": {} } }]),
    );
    let o = hil(&[
        "sim",
        s(&scenario),
        "--controller",
        "pid",
        "--json",
        s(&dir.path().join("d.json")),
    ]);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", describe(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("can_bus_off at 0.3 s"),
        "{}",
        describe(&o)
    );
    assert!(json(&dir.path().join("d.json"))["runs"][0]["link_losses"].is_null());
}
