//! Two users (issue 14): a loop runs as root while a second, unprivileged user tries to read,
//! write, signal, open and squat its resources; every attempt must be refused and the run
//! unaffected. And the second user runs a loop of its own, unprivileged, with its own private
//! resources.
//!
//! These need root (to create the second user and to run as it): `.ci/run` runs them as root
//! with `--ignored`; run by hand elsewhere they fail saying so, never pass on nothing.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use common::{describe, failures, hil_bin, json, root, s, wait_ready};

const INTRUDER: &str = "hil-intruder";

fn require_root() {
    let euid = nix::unistd::geteuid().as_raw();
    assert_eq!(
        euid, 0,
        "not run: this test needs root, to create the user {INTRUDER} and act as it \
         (.ci/run runs it as root)"
    );
}

/// The uid of the second user, created (a system user without a home) when missing.
fn intruder_uid() -> u32 {
    let id = |u: &str| {
        Command::new("id")
            .args(["-u", u])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
    };
    if let Some(uid) = id(INTRUDER) {
        return uid;
    }
    let o = Command::new("useradd")
        .args([
            "--system",
            "--no-create-home",
            "--shell",
            "/bin/sh",
            INTRUDER,
        ])
        .output()
        .expect("useradd");
    // Two tests may race to create it: one wins, both go on.
    let uid = id(INTRUDER);
    assert!(uid.is_some(), "cannot create {INTRUDER}: {}", describe(&o));
    uid.unwrap()
}

/// Runs `script` with `sh -c` as the second user.
fn as_intruder(script: &str, env: &[(&str, &str)]) -> Output {
    let mut c = Command::new("runuser");
    c.args(["-u", INTRUDER, "--", "sh", "-c", script])
        .env_remove("HIL_IPC_DIR")
        .env_remove("XDG_RUNTIME_DIR")
        .current_dir("/");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("runuser")
}

/// A directory every user can enter, for the second user to reach the binary and the files.
fn open_dir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    d
}

/// A directory `name` in `parent` that the second user owns (mode 0700), as it would have
/// made it.
fn intruders_dir(parent: &Path, name: &str, uid: u32) -> PathBuf {
    let d = parent.join(name);
    std::fs::create_dir(&d).unwrap();
    std::os::unix::fs::chown(&d, Some(uid), None).unwrap();
    std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
    d
}

/// A copy of the `hil` binary the second user can run, in `dir`.
fn shared_hil(dir: &Path) -> PathBuf {
    let p = dir.join("hil");
    std::fs::copy(hil_bin(), &p).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    p
}

/// The shared-memory files of root's runs (the prefix of `transport::ipc::private`).
fn roots_segments() -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("iox2_hil0_"))
        })
        .collect()
}

#[test]
#[ignore = "needs root (a second user): .ci/run runs it with --ignored"]
fn a_second_user_can_neither_read_write_signal_open_nor_squat_a_running_loop() {
    require_root();
    let uid = intruder_uid();
    let tmp = open_dir();
    let runs = tmp.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o755)).unwrap();
    let hil = shared_hil(tmp.path());
    let report = tmp.path().join("r.json");
    let run = Command::new(&hil)
        .args([
            "run",
            "scenarios/paper-sine.json",
            "--controller",
            "pid",
            "--duration",
            "5",
            "--json",
            s(&report),
            "--out",
            s(&runs),
            "-q",
        ])
        .env_remove("HIL_IPC_DIR")
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (folder, plant) = wait_ready(&runs, "plant");
    let _ = wait_ready(&runs, "controller");
    let segments = roots_segments();
    assert!(
        !segments.is_empty(),
        "the run has no shared memory under /dev/shm"
    );

    // Each attempt, as the second user; each must fail.
    let mut attempts: Vec<(String, String)> = vec![
        (
            "read the run's key".into(),
            format!("cat {}", folder.join("run.json").display()),
        ),
        (
            "list root's iceoryx2 directory".into(),
            "ls /run/gimbal-hil".into(),
        ),
        ("stop the plant".into(), format!("kill -STOP {plant}")),
        (
            "squat root's iceoryx2 directory".into(),
            "mkdir /run/gimbal-hil/iceoryx2/services/squat".into(),
        ),
    ];
    for seg in &segments {
        attempts.push((
            format!("write {}", seg.display()),
            format!("printf 'corrupt' >> {}", seg.display()),
        ));
        attempts.push((
            format!("read {}", seg.display()),
            format!("head -c 16 {} > /dev/null", seg.display()),
        ));
    }
    let mut refused = 0;
    for (what, script) in &attempts {
        let o = as_intruder(script, &[]);
        assert!(
            !o.status.success(),
            "the second user (uid {uid}) could {what}: {}",
            describe(&o)
        );
        refused += 1;
    }
    assert_eq!(refused, attempts.len());
    // Through root's iceoryx2 directory: refused by the harness itself, naming it.
    let o = as_intruder(
        &format!(
            "{} bench link --no-rt --count 10 --warmup 1 --json /tmp/{INTRUDER}-bench.json",
            hil.display()
        ),
        &[("HIL_IPC_DIR", "/run/gimbal-hil")],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("/run/gimbal-hil") && err.contains("owned by uid 0"),
        "the second user opened root's iceoryx2 directory: {}",
        describe(&o)
    );
    refused += 1;
    eprintln!(
        "{refused} attempts of the second user refused ({} segments)",
        segments.len()
    );

    let o = run.wait_with_output().unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&report);
    let t = &r["runs"][0]["timing"];
    assert_eq!(t["forged_commands"], 0, "{t}");
    assert_eq!(t["forged_samples"], 0, "{t}");
    assert_eq!(t["plant_periods"], t["periods_planned"], "{t}");
    for p in r["runs"][0]["processes"].as_array().unwrap() {
        assert_eq!(p["success"], true, "{p}");
    }
}

#[test]
#[ignore = "needs root (a second user): .ci/run runs it with --ignored"]
fn another_users_or_an_open_iceoryx2_directory_is_refused_naming_it() {
    require_root();
    let uid = intruder_uid();
    let tmp = open_dir();
    // Squatted: created by the second user before root's run.
    let squat = intruders_dir(tmp.path(), "squat", uid);
    let run = |dir: &Path| {
        Command::new(hil_bin())
            .args(["run", "scenarios/paper-sine.json", "--duration", "1", "-q"])
            .args(["--out", s(&tmp.path().join("runs"))])
            .env("HIL_IPC_DIR", dir)
            .current_dir(root())
            .output()
            .unwrap()
    };
    let o = run(&squat);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("owned by uid {uid}")) && err.contains(s(&squat)),
        "{err}"
    );
    // Root's own, but open to everyone.
    let open = tmp.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let o = run(&open);
    assert_eq!(o.status.code(), Some(2), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("mode 0777 lets other users in"), "{err}");
}

#[test]
#[ignore = "needs root (a second user): .ci/run runs it with --ignored"]
fn an_unprivileged_user_runs_a_loop_with_private_resources_of_its_own() {
    require_root();
    let uid = intruder_uid();
    let tmp = open_dir();
    let hil = shared_hil(tmp.path());
    let out = intruders_dir(tmp.path(), "out", uid);
    let scenario = root().join("scenarios/paper-sine.json");
    let shared_scenario = tmp.path().join("paper-sine.json");
    std::fs::copy(&scenario, &shared_scenario).unwrap();
    std::fs::set_permissions(&shared_scenario, std::fs::Permissions::from_mode(0o644)).unwrap();
    let o = as_intruder(
        &format!(
            "cd {out} && {hil} run {sc} --controller pid --duration 2 --json {out}/r.json --out {out}/runs -q",
            out = out.display(),
            hil = hil.display(),
            sc = shared_scenario.display()
        ),
        &[],
    );
    assert!(
        matches!(o.status.code(), Some(0 | 1 | 3)),
        "{}",
        describe(&o)
    );
    let r = json(&out.join("r.json"));
    let t = &r["runs"][0]["timing"];
    assert_eq!(t["plant_periods"], t["periods_planned"], "{t}");
    // Its resources are its own: a 0700 directory of its uid, not root's.
    let dir = std::env::temp_dir().join(format!("gimbal-hil-{uid}"));
    let m = std::fs::metadata(&dir).unwrap();
    use std::os::unix::fs::MetadataExt;
    assert_eq!(
        (m.uid(), m.mode() & 0o777),
        (uid, 0o700),
        "{}",
        dir.display()
    );
}

/// The injection of issue 14, as the harness's own user but without the run's key: the
/// controller is a process that knows the run id and every format (it is `hil controller`
/// itself, stepping on the plant's samples) but not the key, so its commands carry no valid
/// MAC. The plant applies none of them, and the run fails naming the cause. Needs no second
/// user: runs in stage 1.
#[test]
fn commands_without_the_runs_key_are_never_applied_and_fail_the_run_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("r.json");
    let forged = tmp.path().join("forged.json");
    // The run's own run.json without the key: everything known but the secret.
    let cmd = format!(
        "sed '/\"link_key\"/d' \"$HIL_RUN_CONFIG\" > '{f}' && exec '{hil}' controller --config '{f}'",
        f = forged.display(),
        hil = hil_bin().display()
    );
    let o = Command::new(hil_bin())
        .args([
            "run",
            "scenarios/paper-sine.json",
            "--controller",
            "pid",
            "--duration",
            "2",
            "--controller-cmd",
            &cmd,
            "--json",
            s(&report),
            "--out",
            s(&tmp.path().join("runs")),
            "-q",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    let r = json(&report);
    let run = &r["runs"][0];
    let t = &run["timing"];
    // It stepped (its telemetry is in), and every command it sent was refused: none
    // applied.
    let forged_commands = t["forged_commands"].as_u64().unwrap();
    assert!(forged_commands > 1000, "{t}");
    assert!(t["lost_telemetry"].as_u64().unwrap() < 1000, "{t}");
    // No command was accepted: no round trip, no command's latency measured.
    assert_eq!(t["round_trip_us"]["count"], 0, "{t}");
    assert_eq!(t["controller_to_plant_us"]["count"], 0, "{t}");
    assert!(t["deadline_misses"].as_u64().unwrap() > 1000, "{t}");
    let failures = failures(&r);
    assert!(
        failures
            .iter()
            .any(|f| f.contains("were not from its processes") && f.contains("refused")),
        "{failures:?}"
    );
}
