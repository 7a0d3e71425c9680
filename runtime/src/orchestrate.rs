//! `hil run`: starts the bridge, the controller and the plant emulator as three processes for
//! each selected run of a scenario, watches them, stops them cleanly, and assembles the report.
//!
//! - Ctrl-C (SIGINT, SIGTERM) is forwarded to the three; each stops at once, the bridge writes
//!   what it has, and the report says the run was interrupted.
//! - A process that dies is reported by name with its exit status; the others are stopped
//!   (after a short grace so the plant's watchdog can act and be recorded).
//! - iceoryx2 resources left by a killed run are removed when the next run's nodes are created;
//!   each run names its services by its own id, so runs never collide.

mod process_faults;
mod processes;
mod progress;
mod report;
mod watch;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{bail, Context, Result};
use controller::LawKind;
use rt::{monotonic_ns, RtRequest};

use super::RunConfig;
use processes::{start_processes, write_run_folder, Start};
use report::{rt_report, run_report, startup_interrupted};
use scenarios::plan::{plan, RunFilter};
use watch::Watch;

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
    /// The plant's early wake before each period, us (0: none).
    pub wake_lead_us: u64,
    /// Ask for SCHED_FIFO, CPU pinning, mlockall and cpu_dma_latency.
    pub realtime: bool,
    pub priority: u8,
    /// The CPUs the plant and the controller are pinned to (with `realtime`).
    pub plant_cpu: usize,
    pub controller_cpu: usize,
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
    /// The plant leaves its safe state after this many on-time commands (the scenario's
    /// `soak.rearm_after_commands` when `None`).
    pub rearm_after_commands: Option<u64>,
    /// The controller build under test (built-in laws when `None`).
    pub controller_build: Option<super::ControllerBuild>,
    /// Its identity (path, SHA-256) for the reports.
    pub controller_build_id: Option<run_folder::BuildIdentity>,
    /// Soak mode: streamed trace, progress line, memory sampling.
    pub soak: bool,
}

pub use report::{RtReport, RtRunReport, TraceStop, NOT_STARTED, STARTUP_INTERRUPTED};
pub use run_folder::{InjectionLog, MemoryUse, MemoryWatch, ProcessExit};

/// Runs one plan as three processes. Returns the run's report entry. Whatever the way out
/// (the end, Ctrl-C, a process that died or could not start), the iceoryx2 resources that
/// the run's processes could not remove themselves (killed) are removed before it returns.
fn run_one(
    cfg: &RunConfig,
    scenario: &scenarios::Scenario,
    expected_s: f64,
    stop: &AtomicBool,
) -> Result<RtRunReport> {
    let r = run_one_processes(cfg, scenario, expected_s, stop);
    transport::ipc::remove_dead_nodes();
    r
}

/// One run's processes from the first file of its folder to its report entry: the folder
/// written, the processes started, watched until they end, and the entry assembled from what
/// they left (or, interrupted during start-up, the entry that says so).
fn run_one_processes(
    cfg: &RunConfig,
    scenario: &scenarios::Scenario,
    expected_s: f64,
    stop: &AtomicBool,
) -> Result<RtRunReport> {
    let cfg_path = match write_run_folder(cfg, scenario) {
        Ok(p) => p,
        // A full disk or a read-only `--out`: nothing can run, and the reports elsewhere
        // (`--json`, `--junit`) say why.
        Err(e) => return report::not_started(cfg, &e),
    };
    if stop.load(Ordering::Relaxed) {
        return startup_interrupted(cfg, Vec::new());
    }
    let started = match start_processes(cfg, &cfg_path, stop)? {
        Start::Running(started) => started,
        Start::Interrupted(started) => return startup_interrupted(cfg, started),
    };
    let mut watch = Watch::new(cfg, &cfg_path, started, expected_s)?;
    watch.watch(stop)?;
    run_report(cfg, watch.finish(), stop)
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
        cpu: Some(o.plant_cpu),
        mlock: true,
        dma_latency: true,
    };
    let mut controller = RtRequest {
        priority: fifo,
        cpu: Some(o.controller_cpu),
        mlock: true,
        dma_latency: true,
    };
    if o.busy_poll {
        if let Err(why) = rt::busy_poll_fifo_allowed(&controller) {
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

/// Refuses a bench run (`--no-plant`, torque to a real drive) without what it needs.
fn check_bench_options(o: &RunOptions) -> Result<()> {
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
    Ok(())
}

/// The scenario of `hil run`: the document as loaded (defaults filled in), and the one to run
/// (with `--duration`). A `link_corrupt` fault cannot go over CAN.
fn load_scenario(o: &RunOptions) -> Result<(scenarios::Scenario, scenarios::Scenario)> {
    let loaded = scenarios::load(&o.scenario)?;
    let mut s = loaded.scenario;
    if matches!(o.link, super::LinkSpec::Can { .. }) {
        if let Some((i, _)) = s
            .faults
            .iter()
            .enumerate()
            .find(|(_, f)| matches!(f.fault, faults::Fault::LinkCorrupt { .. }))
        {
            bail!(
                "{}: faults[{i}] is link_corrupt, which acts on the messages before a CAN \
                 link encodes them (their E2E CRC would cover the corruption): use it over \
                 iceoryx2",
                o.scenario.display()
            );
        }
    }
    // The document as loaded (defaults filled in), for the run folders' `scenario.json`: the
    // command line's overrides are applied from `run.json` (a shortened run is not a valid
    // document when faults lie after its end).
    let document = s.clone();
    if let Some(d) = o.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a number of seconds > 0, got {d}");
        }
        s.duration_s = d;
    }
    Ok((document, s))
}

/// The configuration of one run, `run.json`: the options, the plan's seed and its index among
/// the seed's plans, and its run id.
fn run_config(
    o: &RunOptions,
    s: &scenarios::Scenario,
    rt: (RtRequest, RtRequest, RtRequest),
    out_dir: &std::path::Path,
    run_id: String,
    seed: u64,
    plan_index: usize,
) -> RunConfig {
    let (rt_plant, rt_controller, rt_bridge) = rt;
    RunConfig {
        format_version: run_folder::RUN_FORMAT_VERSION,
        run_id: run_id.clone(),
        // Set by the caller, who draws it.
        link_key: None,
        link: o.link.clone(),
        scenario: o.scenario.clone(),
        plan_index,
        controllers: o.controllers.iter().map(|c| c.name().to_string()).collect(),
        seed,
        duration_s: o.duration_s,
        lockstep: o.lockstep,
        deadline_us: o.deadline_us,
        safe_after_misses: o.safe_after_misses,
        busy_poll: o.busy_poll,
        wake_lead_us: o.wake_lead_us,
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
        rearm_after_commands: o
            .rearm_after_commands
            .or(s.soak.as_ref().and_then(|k| k.rearm_after_commands)),
        controller_build: o.controller_build.clone(),
        controller_build_id: o.controller_build_id.clone(),
        soak: o.soak,
    }
}

/// Runs `hil run`; returns the report and where it was written.
pub fn run(o: &RunOptions, stop: &AtomicBool) -> Result<RtReport> {
    check_bench_options(o)?;
    let (document, s) = load_scenario(o)?;
    let filter = RunFilter {
        controllers: o.controllers.clone(),
        seeds: (!o.seeds.is_empty()).then(|| o.seeds.clone()),
    };
    let plans = plan(&s, &filter).with_context(|| o.scenario.display().to_string())?;
    let rt = rt_requests(o);
    let out_dir = o
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&s.name));
    let mut runs = Vec::new();
    // Per seed, the plans of the filter are numbered from 0 in scenario order.
    let mut index_in_seed = std::collections::BTreeMap::<u64, usize>::new();
    // Stale resources of dead runs (killed before they could remove them).
    transport::ipc::remove_dead_nodes();
    for p in &plans {
        // Interrupted before the first run started: that run reports it; after: stop.
        if stop.load(Ordering::Relaxed) && !runs.is_empty() {
            break;
        }
        let idx = index_in_seed.entry(p.seed).or_insert(0);
        let run_id = format!(
            "{}-{}-{}",
            std::process::id(),
            runs.len(),
            monotonic_ns() % 1_000_000_000
        );
        // A fresh key per run: its processes' messages carry its MAC.
        let key = transport::wire::LinkKey::random().map_err(anyhow::Error::msg)?;
        let cfg = RunConfig {
            link_key: Some(key.to_hex()),
            ..run_config(o, &s, rt, &out_dir, run_id, p.seed, *idx)
        };
        *idx += 1;
        runs.push(run_one(&cfg, &document, s.duration_s, stop)?);
    }
    rt_report(o, &s, runs)
}
