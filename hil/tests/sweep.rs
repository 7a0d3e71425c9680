//! `hil sweep`: a grid of lockstep runs in parallel, its summary, and its shards merged back
//! into the same summary, byte for byte (issue 13, item 4).

mod common;

use common::{describe, hil, json, s};

const SCENARIO: &str = "scenarios/bench-sine.json";

#[test]
fn four_shards_as_processes_merge_into_the_unsharded_sweeps_summary_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let grid = ["--seeds", "0..2", "--dj", "-0.1,0,0.1"];
    let all = d.join("all.json");
    let all_lines = d.join("all.jsonl");
    let mut args = vec!["sweep", SCENARIO];
    args.extend(grid);
    args.extend([
        "--workers",
        "2",
        "-q",
        "--json",
        s(&all),
        "--jsonl",
        s(&all_lines),
    ]);
    let o = hil(&args);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    // 4 laws x 3 inertia deviations x 3 seeds.
    let summary = json(&all);
    assert_eq!(summary["points"], 36, "{summary}");
    assert_eq!(summary["runs"], 36);
    assert_eq!(
        std::fs::read_to_string(&all_lines).unwrap().lines().count(),
        36
    );
    let m = &summary["metrics"]["A/pos_mae_deg"];
    assert_eq!(m["count"], 36, "{m}");
    assert!(m["p50"].as_f64().unwrap() <= m["p99"].as_f64().unwrap());
    assert!(m["max_run"]["label"].is_string(), "{m}");
    // Four slices, each its own process, one worker each.
    let mut parts = Vec::new();
    let children: Vec<_> = (1..=4)
        .map(|k| {
            let part = d.join(format!("part{k}.jsonl"));
            let shard = format!("{k}/4");
            let mut a: Vec<String> = vec!["sweep".into(), SCENARIO.into()];
            a.extend(grid.iter().map(|x| x.to_string()));
            a.extend(
                [
                    "--shard",
                    &shard,
                    "--workers",
                    "1",
                    "-q",
                    "--jsonl",
                    s(&part),
                ]
                .map(String::from),
            );
            a.extend(["--json".into(), s(&d.join(format!("s{k}.json"))).into()]);
            parts.push(part);
            std::process::Command::new(common::hil_bin())
                .args(&a)
                .current_dir(common::root())
                .output()
                .unwrap()
        })
        .collect();
    for o in &children {
        assert_eq!(o.status.code(), Some(0), "{}", describe(o));
    }
    assert_eq!(json(&d.join("s2.json"))["shard"], "2/4");
    assert_eq!(json(&d.join("s2.json"))["runs"], 9);
    let merged = d.join("merged.json");
    let mut a = vec!["sweep", "merge"];
    a.extend(parts.iter().map(|p| s(p)));
    a.extend(["--json", s(&merged)]);
    let o = hil(&a);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    assert_eq!(
        std::fs::read(&merged).unwrap(),
        std::fs::read(&all).unwrap(),
        "the merged shards differ from the unsharded sweep"
    );
    // A part of another sweep (another grid) is refused, naming the file and line.
    let other = d.join("other.jsonl");
    let o = hil(&[
        "sweep",
        SCENARIO,
        "--seeds",
        "5..5",
        "-q",
        "--jsonl",
        s(&other),
        "--json",
        s(&d.join("o.json")),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    let y = d.join("y.json");
    let mut a = vec!["sweep", "merge"];
    a.extend(parts.iter().map(|p| s(p)));
    a.extend([s(&other), "--json", s(&y)]);
    let o = hil(&a);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("other.jsonl: line 1"),
        "{}",
        describe(&o)
    );
    // A missing shard is an error that says so.
    let o = hil(&[
        "sweep",
        "merge",
        s(&parts[0]),
        "--json",
        s(&d.join("x.json")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("27 of the sweep's 36 points are in none of the parts"));
}

#[test]
fn a_set_grid_names_its_values_and_a_failing_point_fails_the_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.json");
    // The nominal B0 right, and off by 10x, for one law.
    let sweep_b0 = |law: &str| {
        hil(&[
            "sweep",
            SCENARIO,
            "--controller",
            law,
            "--set",
            "axes.A.nominal.b0_rad_s2_per_u=25,2.5",
            "-q",
            "--json",
            s(&out),
        ])
    };
    let o = sweep_b0("pid");
    let summary = json(&out);
    assert_eq!(summary["runs"], 2, "{summary}");
    // B0 off by 10x: the SMC laws would feel it; the PID ignores the nominal model, so both
    // points pass, and the summary says which value each run had.
    assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
    let worst = &summary["metrics"]["A/pos_mae_deg"]["max_run"]["set"];
    assert!(
        worst["axes.A.nominal.b0_rad_s2_per_u"].is_number(),
        "{worst}"
    );
    // A sweep over a field the scenario does not have is an error naming the field.
    let o = hil(&["sweep", SCENARIO, "--set", "axes.A.nominal.bogus=1", "-q"]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("axes.A.nominal.bogus"));
    // A grid point whose gains fail a gate fails the sweep (exit 1), counted in pass_rate.
    let o = sweep_b0("nftsmc");
    let summary = json(&out);
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    assert_eq!(summary["passed"], 1, "{summary}");
    assert_eq!(summary["pass_rate"], 0.5);
}

/// `--integrator fast` reaches every point (the lines' metrics differ from RK4's, every point
/// still passes), is part of the sweep's fingerprint (a merge of both kinds of line is
/// refused), and leaves the fingerprint of a sweep without it as it was.
#[test]
fn the_integrator_flag_reaches_every_point_and_the_fingerprint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let sweep = |name: &str, extra: &[&str]| {
        let lines = d.join(format!("{name}.jsonl"));
        let mut args = vec!["sweep", "scenarios/three-axis-scan.json", "--seeds", "0..1"];
        args.extend(["--controller", "pid", "-q", "--jsonl", s(&lines)]);
        let summary = d.join(format!("{name}.json"));
        args.extend(["--json", s(&summary)]);
        args.extend_from_slice(extra);
        let o = hil(&args);
        assert_eq!(o.status.code(), Some(0), "{}", describe(&o));
        let text = std::fs::read_to_string(&lines).unwrap();
        let v: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (lines, v)
    };
    let (rk4_lines, rk4) = sweep("rk4", &[]);
    let (_, rk4_again) = sweep("rk4-flag-less", &[]);
    let (fast_lines, fast) = sweep("fast", &["--integrator", "fast"]);
    assert_eq!(rk4.len(), 2);
    assert_eq!(rk4[0]["sweep"], rk4_again[0]["sweep"]);
    assert_ne!(
        rk4[0]["sweep"], fast[0]["sweep"],
        "the integrator is not in the fingerprint"
    );
    for (r, f) in rk4.iter().zip(&fast) {
        assert_eq!(f["verdict"], "pass", "{f}");
        assert_ne!(
            r["axes"]["A"]["pos_mae_deg"], f["axes"]["A"]["pos_mae_deg"],
            "{f}"
        );
    }
    let o = hil(&[
        "sweep",
        "merge",
        s(&rk4_lines),
        s(&fast_lines),
        "--json",
        s(&d.join("m.json")),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
}
