//! `hil bench link` end to end: the JSON report's structure. No latency bound is checked (the
//! machine is a shared, noisy VM): latency lives in the report.

use std::process::Command;

use serde_json::Value;

mod common;
use common::{describe, root};

const TRANSPORTS: [&str; 3] = ["iceoryx2", "unix_datagram", "udp_loopback"];
const SERIES: [&str; 3] = [
    "round_trip_us",
    "plant_to_controller_us",
    "controller_to_plant_us",
];

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what}: not a number: {v}"))
}

#[test]
fn bench_link_reports_three_transports() {
    let dir = tempfile::tempdir().unwrap();
    let json_path = dir.path().join("nested").join("link.json");
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["bench", "link", "--count", "300", "--json"])
        .arg(&json_path)
        .current_dir(root())
        .output()
        .expect("spawn hil");
    assert!(out.status.success(), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for name in TRANSPORTS {
        assert!(stdout.contains(&format!("-- {name}")), "{}", describe(&out));
    }
    assert!(
        stdout.contains("unix_datagram / iceoryx2 round trip p50 = "),
        "{}",
        describe(&out)
    );

    let text = std::fs::read_to_string(&json_path).unwrap();
    let r: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["count"], 300);
    assert_eq!(r["period_us"], 0);
    assert_eq!(r["message_bytes"]["sample"], 168);
    assert_eq!(r["message_bytes"]["command"], 104);
    for side in ["initiator", "echo"] {
        for key in ["priority", "affinity", "mlock", "dma_latency"] {
            assert!(
                r["rt"][side][key]["granted"].is_boolean(),
                "rt.{side}.{key}: {}",
                r["rt"]
            );
        }
    }

    let transports = r["transports"].as_object().expect("transports");
    assert_eq!(transports.len(), 3, "{text}");
    for name in TRANSPORTS {
        for series in SERIES {
            let s = &r["transports"][name][series];
            let what = format!("{name}.{series}");
            assert_eq!(s["count"], 300, "{what}: {s}");
            let (min, p50, p99, p999, max) = (
                num(&s["min"], &what),
                num(&s["p50"], &what),
                num(&s["p99"], &what),
                num(&s["p999"], &what),
                num(&s["max"], &what),
            );
            assert!(
                min <= p50 && p50 <= p99 && p99 <= p999 && p999 <= max,
                "{what}: {s}"
            );
        }
    }

    let ratios = r["ratios_vs_iceoryx2"].as_object().expect("ratios");
    assert_eq!(ratios.len(), 2, "{text}");
    for name in ["unix_datagram", "udp_loopback"] {
        for q in ["p50", "p99"] {
            let v = num(&r["ratios_vs_iceoryx2"][name][q], &format!("{name}.{q}"));
            assert!(v.is_finite() && v > 0.0, "{name}.{q} = {v}");
        }
    }
}

/// `--poll-us`: every receive polls before it waits; the report says so, each transport still
/// makes every round trip and the in-loop allocation counts stay what they are waiting (the
/// sockets none; no latency bound).
#[test]
fn bench_link_polls_before_waiting_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let json_path = dir.path().join("link.json");
    let out = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "bench",
            "link",
            "--count",
            "200",
            "--poll-us",
            "50",
            "--json",
        ])
        .arg(&json_path)
        .current_dir(root())
        .output()
        .expect("spawn hil");
    assert!(out.status.success(), "{}", describe(&out));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(r["poll_us"], 50, "{r}");
    for name in TRANSPORTS {
        assert_eq!(
            r["transports"][name]["round_trip_us"]["count"], 200,
            "{name}: {r}"
        );
    }
    for name in ["unix_datagram", "udp_loopback"] {
        assert_eq!(
            r["transports"][name]["allocations_in_loop"], 0,
            "{name}: {r}"
        );
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(["bench", "link", "--poll-us", "200000"])
        .current_dir(root())
        .output()
        .expect("spawn hil");
    assert_eq!(bad.status.code(), Some(2), "{}", describe(&bad));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--poll-us: expected at most"));
}

/// `hil bench loop`: the bare and the harness loop, alternating, and the ratio; the report's
/// structure and counts only (no latency bound: this is a shared VM). Both loops wake the
/// same way: early by default (the harness's `--wake-lead-us`), event-driven with 0.
#[test]
fn bench_loop_reports_the_bare_and_the_harness_loop_and_their_ratio() {
    let _g = common::serial();
    let dir = tempfile::tempdir().unwrap();
    for (lead, mode) in [(None, "early_wake_spin"), (Some("0"), "event-driven")] {
        let json_path = dir.path().join(format!("loop-{mode}.json"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_hil"));
        cmd.args([
            "bench",
            "loop",
            "--slices",
            "2",
            "--slice-s",
            "0.5",
            "--json",
        ])
        .arg(&json_path)
        .current_dir(root());
        if let Some(l) = lead {
            cmd.args(["--wake-lead-us", l]);
        }
        let out = cmd.output().expect("spawn hil");
        assert!(out.status.success(), "{}", describe(&out));
        let r: Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
        assert_eq!(r["wake_mode"], mode, "{r}");
        assert_eq!(r["slices"], 2);
        // Two bare slices of 500 round trips; the harness's two runs of 501 periods each (a
        // period whose command the machine made miss has no round trip: fewer, never more).
        assert_eq!(r["bare"]["round_trip_us"]["count"], 1000, "{r}");
        assert_eq!(r["bare_mac"]["round_trip_us"]["count"], 1000, "{r}");
        let harness = r["harness"]["round_trip_us"]["count"].as_u64().unwrap();
        assert!((1..=1002).contains(&harness), "{r}");
        assert_eq!(r["back_to_back"]["round_trip_us"]["count"], 20000, "{r}");
        for side in ["bare", "bare_mac", "harness", "back_to_back"] {
            let s = &r[side]["round_trip_us"];
            assert!(num(&s["p50"], side) > 0.0 && num(&s["p99"], side) >= num(&s["p50"], side));
        }
        let p50 = num(&r["ratio"]["p50"], "ratio.p50");
        let want = num(&r["harness"]["round_trip_us"]["p50"], "h")
            / num(&r["bare"]["round_trip_us"]["p50"], "b");
        assert!((p50 - want).abs() < 1e-9, "{p50} vs {want}");
        let p99 = num(&r["ratio_mac"]["p99"], "ratio_mac.p99");
        let want = num(&r["harness"]["round_trip_us"]["p99"], "h")
            / num(&r["bare_mac"]["round_trip_us"]["p99"], "m");
        assert!((p99 - want).abs() < 1e-9, "{p99} vs {want}");
        assert_eq!(r["harness_exit_codes"].as_array().unwrap().len(), 2);
        // Each end of each loop says how it woke and what its spin cost.
        let lead_us = if lead.is_some() { 0 } else { 60 };
        assert_eq!(r["wake_lead_us"], lead_us, "{r}");
        for side in ["bare_wake", "harness_wake"] {
            for end in ["plant", "controller"] {
                let w = &r[side][end];
                assert_eq!(w["lead_us"], lead_us, "{side}.{end}: {r}");
                let pct = num(&w["spin_cpu_pct"], "spin_cpu_pct");
                assert!((0.0..=100.0).contains(&pct), "{side}.{end}: {r}");
                if lead.is_some() {
                    assert_eq!(pct, 0.0, "{side}.{end} spun with the early wake off: {r}");
                }
            }
        }
    }
}
