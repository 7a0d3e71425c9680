//! `hil run`: starts the bridge, the controller and the plant emulator as three processes for
//! each selected run of a scenario, watches them, stops them cleanly, and assembles the report.
//!
//! - Ctrl-C (SIGINT, SIGTERM) is forwarded to the three; each stops at once, the bridge writes
//!   what it has, and the report says the run was interrupted.
//! - A process that dies is reported by name with its exit status; the others are stopped
//!   (after a short grace so the plant's watchdog can act and be recorded).
//! - iceoryx2 resources left by a killed run are removed when the next run's nodes are created;
//!   each run names its services by its own id, so runs never collide.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bridge::rt::{monotonic_ns, RtRequest};
use controller::LawKind;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde::Serialize;

use super::bridge::{BridgeReport, Timing};
use super::{write_atomic, RunConfig};
use crate::report::{evaluate_gates, GateResult, RunReport};
use crate::runner::{plan, RunFilter};

/// What `hil run` was asked.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub scenario: PathBuf,
    /// The link that closes the loop.
    pub link: super::LinkSpec,
    pub controllers: Vec<LawKind>,
    pub seeds: Vec<u64>,
    pub duration_s: Option<f64>,
    pub lockstep: bool,
    pub deadline_us: u64,
    pub safe_after_misses: u64,
    pub busy_poll: bool,
    /// Ask for SCHED_FIFO, CPU pinning, mlockall and cpu_dma_latency.
    pub realtime: bool,
    pub priority: u8,
    pub noise_canary: bool,
    /// Write an HdrHistogram interval log of the round trip in each run's folder.
    pub hlog: bool,
    /// The bench: no plant emulator; the controller is the cycle master on a real bus.
    pub no_plant: bool,
    /// The bench's demand limit, drive units.
    pub max_demand: Option<f64>,
    /// The user's explicit confirmation that torque may be sent to a real drive.
    pub confirm_torque: bool,
    /// Start the bridge; without it there is no trace, no tracking metric and only the
    /// plant's own timing (to measure what the bridge costs the loop).
    pub with_bridge: bool,
    pub out_dir: Option<PathBuf>,
}

/// How one process of a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessExit {
    pub name: &'static str,
    /// `exit 0`, `exit 2`, `killed by SIGKILL`, ...
    pub status: String,
    pub success: bool,
    /// Stopped by the orchestrator (after another process died, or Ctrl-C).
    pub stopped: bool,
}

/// One run of `hil run` in the report.
#[derive(Debug, Clone, Serialize)]
pub struct RtRunReport {
    #[serde(flatten)]
    pub run: RunReport,
    pub timing: Option<Timing>,
    /// The plant's own view of the timing (independent of the bridge).
    pub plant_timing: Option<serde_json::Value>,
    /// The real-time settings of each process, as granted.
    pub rt: serde_json::Map<String, serde_json::Value>,
    pub processes: Vec<ProcessExit>,
    /// CPU time of each process.
    pub cpu: serde_json::Map<String, serde_json::Value>,
    /// Allocations in the plant's and the controller's real-time loops (must be 0).
    pub loop_allocations: serde_json::Map<String, serde_json::Value>,
    pub complete: bool,
    pub interrupted: bool,
    pub run_dir: String,
}

/// The whole report of `hil run`.
#[derive(Debug, Clone, Serialize)]
pub struct RtReport {
    /// `run` (real time) or `lockstep`.
    pub mode: &'static str,
    /// `iceoryx2`, `can:vcan0`, `canfd:vcan0`.
    pub link: String,
    pub scenario: String,
    pub file: String,
    pub verdict: &'static str,
    /// Why the verdict failed, for people.
    pub failures: Vec<String>,
    /// The timing of the run (of the first run when there are several; each run has its own).
    pub timing: Option<Timing>,
    pub runs: Vec<RtRunReport>,
    pub gates: Vec<GateResult>,
}

fn status_text(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(sig)) => match Signal::try_from(sig) {
            Ok(sg) => format!("killed by {sg:?}"),
            Err(_) => format!("killed by signal {sig}"),
        },
        _ => "unknown".into(),
    }
}

struct Proc {
    name: &'static str,
    child: Child,
    exit: Option<ExitStatus>,
    stopped: bool,
}

impl Proc {
    fn spawn(name: &'static str, cfg_path: &Path) -> Result<Self> {
        let exe = std::env::current_exe().context("cannot find the hil executable")?;
        let child = Command::new(exe)
            .arg(name)
            .arg("--config")
            .arg(cfg_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("cannot start the {name} process"))?;
        Ok(Self {
            name,
            child,
            exit: None,
            stopped: false,
        })
    }

    fn poll(&mut self) -> Result<Option<ExitStatus>> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait()?;
        }
        Ok(self.exit)
    }

    fn signal(&mut self, sig: Signal) {
        if self.exit.is_none() {
            self.stopped = true;
            let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
        }
    }

    fn result(&self) -> ProcessExit {
        ProcessExit {
            name: self.name,
            status: self
                .exit
                .map(|s| status_text(&s))
                .unwrap_or_else(|| "running".into()),
            success: self.exit.is_some_and(|s| s.success()),
            stopped: self.stopped,
        }
    }
}

fn wait_ready(cfg: &RunConfig, procs: &mut [&mut Proc], stop: &AtomicBool) -> Result<()> {
    let t0 = Instant::now();
    loop {
        let mut all = true;
        for p in procs.iter_mut() {
            if let Some(s) = p.poll()? {
                bail!(
                    "the {} process ended while starting: {}",
                    p.name,
                    status_text(&s)
                );
            }
            all &= cfg.file(&format!("{}.ready", p.name)).exists();
        }
        if all {
            return Ok(());
        }
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted while the processes were starting");
        }
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("the processes did not get ready within 30 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn read_json(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Runs one plan as three processes. Returns the run's report entry.
fn run_one(cfg: &RunConfig, expected_s: f64, stop: &AtomicBool) -> Result<RtRunReport> {
    std::fs::create_dir_all(&cfg.run_dir)
        .with_context(|| format!("cannot create {}", cfg.run_dir.display()))?;
    let cfg_path = cfg.file("run.json");
    write_atomic(&cfg_path, serde_json::to_string_pretty(cfg)?.as_bytes())?;

    let mut bridge = if cfg.with_bridge {
        Some(Proc::spawn("bridge", &cfg_path)?)
    } else {
        None
    };
    let mut ctrl = Proc::spawn("controller", &cfg_path)?;
    if cfg.no_plant {
        // The controller starts the cycles itself: it needs the bridge listening first.
        if let Some(b) = bridge.as_mut() {
            wait_ready(cfg, &mut [b], stop)?;
        }
    }
    let ready = match bridge.as_mut() {
        Some(b) => wait_ready(cfg, &mut [b, &mut ctrl], stop),
        None => wait_ready(cfg, &mut [&mut ctrl], stop),
    };
    let mut plant = match ready {
        Ok(()) if cfg.no_plant => None,
        Ok(()) => Some(Proc::spawn("plant", &cfg_path)?),
        Err(e) => {
            // A harness process that cannot start is an error, not a verdict: stop the rest.
            for p in [bridge.as_mut(), Some(&mut ctrl)].into_iter().flatten() {
                p.signal(Signal::SIGKILL);
                let _ = p.child.wait();
            }
            return Err(e.context(format!("run {} could not start", cfg.run_id)));
        }
    };
    // Watch.
    let limit = Instant::now() + Duration::from_secs_f64(expected_s * 3.0 + 60.0);
    let mut died_at: Option<Instant> = None;
    let mut forwarded = false;
    let mut procs: Vec<&mut Proc> = bridge.iter_mut().collect();
    procs.push(&mut ctrl);
    if let Some(p) = plant.as_mut() {
        procs.push(p);
    } else if !cfg.no_plant {
        died_at = Some(Instant::now());
    }
    loop {
        let mut running = 0;
        for p in procs.iter_mut() {
            match p.poll()? {
                None => running += 1,
                Some(s) if !s.success() && !p.stopped && died_at.is_none() => {
                    eprintln!("hil run: the {} process died: {}", p.name, status_text(&s));
                    died_at = Some(Instant::now());
                }
                Some(_) => {}
            }
        }
        if running == 0 {
            break;
        }
        let interrupted = stop.load(Ordering::Relaxed);
        // A death: give the plant's watchdog 200 ms to act, then stop the rest.
        let grace_over = died_at.is_some_and(|t| t.elapsed() > Duration::from_millis(200));
        if (interrupted || grace_over) && !forwarded {
            forwarded = true;
            for p in procs.iter_mut() {
                p.signal(Signal::SIGINT);
            }
        }
        if Instant::now() > limit || died_at.is_some_and(|t| t.elapsed() > Duration::from_secs(10))
        {
            for p in procs.iter_mut() {
                p.signal(Signal::SIGKILL);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let processes: Vec<ProcessExit> = procs.iter().map(|p| p.result()).collect();
    drop(procs);

    let mut rt = serde_json::Map::new();
    for name in ["plant", "controller", "bridge"] {
        if let Some(v) = read_json(&cfg.file(&format!("{name}-rt.json"))) {
            rt.insert(name.to_string(), v);
        }
    }
    let mut cpu = serde_json::Map::new();
    for name in ["plant", "controller", "bridge"] {
        if let Some(v) = read_json(&cfg.file(&format!("{name}-cpu.json"))) {
            cpu.insert(name.to_string(), v);
        }
    }
    let mut loop_allocations = serde_json::Map::new();
    for name in ["plant", "controller"] {
        if let Some(v) = read_json(&cfg.file(&format!("{name}-loop.json"))) {
            loop_allocations.insert(name.to_string(), v);
        }
    }
    let bridge_report: Option<BridgeReport> =
        read_json(&cfg.file("bridge-report.json")).and_then(|v| serde_json::from_value(v).ok());
    let (_, plan) = cfg.plan()?;
    let (run, timing, complete, aborted) = match bridge_report {
        Some(b) => (
            serde_json::from_value::<RunReport>(b.run).context("bridge-report.json: run")?,
            Some(b.timing),
            b.complete,
            b.aborted,
        ),
        None => (
            RunReport {
                run_index: plan.run_index,
                label: plan.label.clone(),
                controller: plan.controller,
                dj: plan.dj,
                seed: plan.seed,
                diverged_at_s: None,
                axes: Default::default(),
            },
            None,
            // Without a bridge there is no report to miss: the plant's exit says it all.
            !cfg.with_bridge && processes.iter().all(|p| p.success),
            cfg.with_bridge,
        ),
    };
    Ok(RtRunReport {
        run,
        timing,
        plant_timing: read_json(&cfg.file("plant-timing.json")),
        rt,
        processes,
        cpu,
        loop_allocations,
        complete,
        interrupted: aborted || stop.load(Ordering::Relaxed),
        run_dir: cfg.run_dir.display().to_string(),
    })
}

fn rt_requests(o: &RunOptions) -> (RtRequest, RtRequest, RtRequest) {
    // Lockstep measures no time: FIFO processes that never sleep would only starve the
    // bridge (and everything else) on a small machine.
    if !o.realtime || o.lockstep {
        return Default::default();
    }
    let fifo = Some(o.priority);
    let plant = RtRequest {
        priority: fifo,
        cpu: Some(1),
        mlock: true,
        dma_latency: true,
    };
    let mut controller = RtRequest {
        priority: fifo,
        cpu: Some(0),
        mlock: true,
        dma_latency: true,
    };
    if o.busy_poll {
        if let Err(why) = bridge::rt::busy_poll_fifo_allowed(&controller) {
            eprintln!("note: --busy-poll: the controller runs at normal priority: {why}");
            controller.priority = None;
        }
    }
    // The bridge is passive: no priority, no pinning.
    let bridge = RtRequest {
        mlock: true,
        ..RtRequest::default()
    };
    (plant, controller, bridge)
}

/// Runs `hil run`; returns the report and where it was written.
pub fn run(o: &RunOptions, stop: &AtomicBool) -> Result<RtReport> {
    if o.no_plant {
        if !matches!(o.link, super::LinkSpec::Can { .. }) {
            bail!("--no-plant runs against a real drive bus: it needs --link can:IFACE");
        }
        if o.lockstep {
            bail!("--no-plant cannot be --lockstep: a real drive keeps its own time");
        }
        if !o.max_demand.is_some_and(|m| m.is_finite() && m >= 0.0) {
            bail!("--no-plant needs a demand limit: --max-demand U (drive units, e.g. volts)");
        }
        if !o.confirm_torque {
            bail!(
                "--no-plant sends torque to a real drive: refusing without --confirm-torque \
                 (read the README's CAN bench procedure first)"
            );
        }
    }
    let loaded = crate::load(&o.scenario)?;
    let mut s = loaded.scenario;
    if let Some(d) = o.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a number of seconds > 0, got {d}");
        }
        s.duration_s = d;
    }
    let filter = RunFilter {
        controllers: o.controllers.clone(),
        seeds: (!o.seeds.is_empty()).then(|| o.seeds.clone()),
    };
    let plans = plan(&s, &filter).with_context(|| o.scenario.display().to_string())?;
    let (rt_plant, rt_controller, rt_bridge) = rt_requests(o);
    let out_dir = o
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&s.name));
    let mut runs = Vec::new();
    // Per seed, the plans of the filter are numbered from 0 in scenario order.
    let mut index_in_seed = std::collections::BTreeMap::<u64, usize>::new();
    for p in &plans {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let idx = index_in_seed.entry(p.seed).or_insert(0);
        let run_id = format!(
            "{}-{}-{}",
            std::process::id(),
            runs.len(),
            monotonic_ns() % 1_000_000_000
        );
        let cfg = RunConfig {
            run_id: run_id.clone(),
            link: o.link.clone(),
            scenario: o.scenario.clone(),
            plan_index: *idx,
            controllers: o.controllers.iter().map(|c| c.name().to_string()).collect(),
            seed: p.seed,
            duration_s: o.duration_s,
            lockstep: o.lockstep,
            deadline_us: o.deadline_us,
            safe_after_misses: o.safe_after_misses,
            busy_poll: o.busy_poll,
            rt_plant,
            rt_controller,
            rt_bridge,
            noise_canary: o.noise_canary && !o.lockstep,
            with_bridge: o.with_bridge,
            hlog: o.hlog,
            plant_is_drive: false,
            no_plant: o.no_plant,
            max_demand: o.max_demand,
            run_dir: out_dir.join(format!("run-{run_id}")),
            peer_timeout_s: 10.0,
        };
        *idx += 1;
        runs.push(run_one(&cfg, s.duration_s, stop)?);
    }
    let run_reports: Vec<RunReport> = runs.iter().map(|r| r.run.clone()).collect();
    let mut gates = evaluate_gates(&s.gates, &run_reports);
    let mut failures = Vec::new();
    for r in &runs {
        for p in r.processes.iter().filter(|p| !p.success && !p.stopped) {
            failures.push(format!(
                "{}: the {} process died: {}",
                r.run.label, p.name, p.status
            ));
        }
        if let Some(t) = &r.timing {
            timing_gates(&s.timing_gates, r, t, &mut gates);
            if t.lost_samples > 0 || t.duplicate_samples > 0 {
                failures.push(format!(
                    "{}: {} samples lost and {} duplicated on the link",
                    r.run.label, t.lost_samples, t.duplicate_samples
                ));
            }
        }
        for (name, v) in &r.loop_allocations {
            let n = v["allocations"].as_u64().unwrap_or(0);
            if n > 0 {
                failures.push(format!(
                    "{}: the {name} allocated {n} times in its real-time loop",
                    r.run.label
                ));
            }
        }
        if !o.with_bridge {
            // No bridge, no trace: only the plant's timing is reported.
        } else if r.interrupted {
            failures.push(format!("{}: interrupted before its end", r.run.label));
        } else if !r.complete {
            failures.push(format!(
                "{}: incomplete (no record of its last period)",
                r.run.label
            ));
        }
    }
    let gate_failures: Vec<String> = gates
        .iter()
        .filter(|g| !g.passed)
        .map(|g| format!("gate failed: {}", g.name))
        .collect();
    failures.splice(0..0, gate_failures);
    Ok(RtReport {
        mode: if o.lockstep { "lockstep" } else { "run" },
        link: o.link.name(),
        scenario: s.name.clone(),
        file: o.scenario.display().to_string(),
        verdict: if failures.is_empty() { "pass" } else { "fail" },
        failures,
        timing: runs.first().and_then(|r| r.timing.clone()),
        runs,
        gates,
    })
}

/// The scenario's timing gates, and the safe-state rule, on one run; appended to `gates`.
fn timing_gates(
    g: &crate::doc::TimingGates,
    r: &RtRunReport,
    t: &Timing,
    out: &mut Vec<GateResult>,
) {
    let run = &r.run;
    let mut push =
        |what: String, value: Option<f64>, min: Option<f64>, max: Option<f64>, passed: bool| {
            out.push(GateResult {
                name: format!("{what} ({}, seed {})", run.label, run.seed),
                gate_index: None,
                run_label: run.label.clone(),
                seed: run.seed,
                value,
                max,
                min,
                passed,
            });
        };
    let entries = t.safe_state_entries as f64;
    if g.expect_safe_state {
        push(
            "the plant enters its safe state (expected)".into(),
            Some(entries),
            Some(1.0),
            None,
            entries >= 1.0,
        );
    } else {
        push(
            "the plant never enters its safe state".into(),
            Some(entries),
            None,
            Some(0.0),
            entries == 0.0,
        );
    }
    if let Some(m) = g.max_consecutive_misses {
        let v = t.max_consecutive_misses as f64;
        push(
            format!("consecutive deadline misses <= {m}"),
            Some(v),
            None,
            Some(m as f64),
            v <= m as f64,
        );
    }
    if let Some(m) = g.max_deadline_misses {
        let v = t.deadline_misses as f64;
        push(
            format!("deadline misses <= {m}"),
            Some(v),
            None,
            Some(m as f64),
            v <= m as f64,
        );
    }
    if let Some(m) = g.max_round_trip_p99_us {
        let v = t.round_trip_us.p99;
        push(
            format!("round trip p99 <= {m} us"),
            v,
            None,
            Some(m),
            v.is_some_and(|v| v <= m),
        );
    }
}
