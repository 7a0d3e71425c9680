//! `hil controller`: the controller process.
//!
//! Sleeps on the sample event (or spins with `--busy-poll`), takes the newest sample (an older
//! one still queued is stale: counted and skipped, never used), runs every axis's law, and
//! publishes the command with the sample's sequence number, its receive and send times and
//! its compute time; then the laws' terms, to the bridge.
//!
//! Which sample to step on (newest intact wins; gaps, duplicates, stale, corrupt) is the
//! `cycle` crate's [`ControllerRx`], and the bench's cycle master its [`CycleMaster`]; these
//! loops do the I/O (clock, link, records, files, logs) and feed them.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{bail, Result};

use cycle::{
    ControllerRx, ControllerRxConfig, CycleMaster, MasterMiss, RxDecision, RxPolicy,
    SendErrorAction, SeqOrigin,
};
use rt::monotonic_ns;
use transport::ipc::{IpcNode, IpcPublisher};
use transport::link::early_wake::EarlyWake;
use transport::link::{ControllerEnd, SeqTracker};
use transport::wire::{SampleMsg, TelemetryMsg};

use super::{LinkSpec, RunConfig};
use sim::node::{telemetry_of, ControllerNode};

/// Counters of a controller run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerCounters {
    pub steps: u64,
    pub gaps: u64,
    pub duplicates: u64,
    pub stale: u64,
}

/// Runs the controller until the plant's last sample, an abort, or `stop`.
pub fn run(cfg: &RunConfig, stop: &AtomicBool) -> Result<ControllerCounters> {
    let (_, plan) = cfg.plan()?;
    let library = match &cfg.controller_build {
        Some(super::ControllerBuild::Library { path }) => {
            Some(controller_ffi::ExternalLibrary::load(path)?)
        }
        _ => None,
    };
    // The same controller as `hil sim`'s: the built-in laws or the build, one interface.
    let mut ctrl = ControllerNode::of_plan(&plan, library.as_ref(), cfg.deadline_us * 1_000)?;
    let r = run_links(cfg, &plan, &mut ctrl, stop);
    write_build_contract(cfg, &ctrl, r.as_ref().err())?;
    r
}

/// A controller build's contract over the run (`controller-build.json`): its step times,
/// its C allocations and, when the run ended on it, the step that failed (the axis, k and
/// the cause, which the report carries into its failures).
fn write_build_contract(
    cfg: &RunConfig,
    ctrl: &ControllerNode,
    err: Option<&anyhow::Error>,
) -> Result<()> {
    let Some(b) = ctrl.build_run() else {
        return Ok(());
    };
    let failure = err
        .and_then(|e| e.downcast_ref::<controller_ffi::FfiError>())
        .and_then(controller_ffi::FfiError::step_failure)
        .map(|f| run_folder::BuildStepFailure {
            axis: scenarios::doc::Axis::NAMES[f.axis as usize % 3].to_string(),
            k: f.k,
            cause: f.cause,
        });
    cfg.folder()
        .controller_build()
        .write(&run_folder::BuildContract {
            steps: b.times.steps,
            step_allocations: b.step_allocations,
            step_max_us: b.times.max_us,
            step_wall_max_us: b.times.wall_max_us,
            step_p99_us: b.times.p99_us,
            deadline_us: cfg.deadline_us as f64,
            steps_over_deadline: b.times.over_deadline,
            steps_blocked: b.times.blocked,
            step_blocked_wall_max_us: b.times.blocked_wall_max_us,
            failure,
        })
}

/// The loop over the run's link (iceoryx2, or CAN as the plant's peer or the bench's cycle
/// master).
fn run_links(
    cfg: &RunConfig,
    plan: &scenarios::plan::RunPlan,
    ctrl: &mut ControllerNode,
    stop: &AtomicBool,
) -> Result<ControllerCounters> {
    let node = IpcNode::open("hil-controller", cfg.ipc())?;
    let mut telemetry = node.telemetry_publisher()?;
    match &cfg.link {
        LinkSpec::Iceoryx2 => {
            let mut link = node.controller_end(cfg.busy_poll)?;
            // Busy-polling already never sleeps; lockstep has no time to wake early for.
            let lead_ns = match cfg.lockstep || cfg.busy_poll {
                true => 0,
                false => cfg.wake_lead_us * 1_000,
            };
            let early = EarlyWake::new(lead_ns, plan.plant.period_ns);
            run_loop(
                cfg,
                plan.sample_count(),
                ctrl,
                stop,
                &mut link,
                &mut telemetry,
                early,
            )
        }
        LinkSpec::Can { iface, fd } => {
            let mut link = transport::socketcan_link::CanControllerEnd::open(
                iface,
                *fd,
                &plan.present_axes(),
                plan.plant.period_ns,
            )?
            .with_key(cfg.can_fd_key());
            if cfg.no_plant {
                run_cycle_master(cfg, plan, ctrl, stop, &mut link, &mut telemetry)
            } else {
                run_loop(
                    cfg,
                    plan.sample_count(),
                    ctrl,
                    stop,
                    &mut link,
                    &mut telemetry,
                    EarlyWake::new(0, plan.plant.period_ns),
                )
            }
        }
    }
}

/// The controller's sample selection: lockstep or real time is its policy.
fn rx_config(cfg: &RunConfig, n: u64) -> ControllerRxConfig {
    // The run's first controller counts every sample from k = 0 it never received; one
    // restarted after a crash joins the run late and counts from its first.
    let restarted = std::env::var_os(super::CONTROLLER_RESTART_ENV).is_some();
    ControllerRxConfig {
        policy: if cfg.lockstep {
            RxPolicy::Lockstep
        } else {
            RxPolicy::RealTime
        },
        origin: if restarted {
            SeqOrigin::FromFirst
        } else {
            SeqOrigin::FromZero
        },
        peer_timeout_ns: (cfg.peer_timeout_s * 1e9) as u64,
        sample_count: n,
    }
}

fn run_loop<L: ControllerEnd>(
    cfg: &RunConfig,
    n: u64,
    ctrl: &mut ControllerNode,
    stop: &AtomicBool,
    link: &mut L,
    telemetry: &mut IpcPublisher<TelemetryMsg>,
    mut early: EarlyWake,
) -> Result<ControllerCounters> {
    let (granted, _dma) = rt::apply(&cfg.rt_controller);
    cfg.folder().rt("controller").write(&granted)?;
    super::mark_ready(cfg, "controller")?;
    // Before the first sample the plant is still starting: allow it the peer timeout too.
    let mut rx = ControllerRx::new(rx_config(cfg, n), monotonic_ns());
    let mut m = Meters {
        allocs: super::LoopAllocations::default(),
        clocks: StepClocks::open(),
        wake_spin_ns: 0,
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        // Early (when due), else on the event, waking at least every 100 ms to look at the
        // stop flag.
        let got = match early.poll(link)? {
            Some(s) => Some(s),
            None => link.recv_sample(monotonic_ns() + 100_000_000)?,
        };
        let Some(sample) = got else {
            if rx.peer_silent(monotonic_ns()) {
                bail!(
                    "no sample for {} s: the plant is not running",
                    cfg.peer_timeout_s
                );
            }
            continue;
        };
        let received_ns = monotonic_ns();
        rx.received(sample, received_ns);
        m.allocs.period(rx.counters().steps);
        // Newest intact one wins: anything older still queued is stale; a sample whose CRC
        // does not match was corrupted on the way and is dropped.
        if rx.drains_queue() {
            while let Some(newer) = link.recv_sample(0)? {
                rx.queued(newer);
            }
        }
        let RxDecision::Step(sample) = rx.take() else {
            continue;
        };
        // Only a sample stepped on (intact, the newest) times the next wake: a corrupted one
        // could say any time.
        early.seen(&sample);
        m.wake_spin_ns = early.spun_ns;
        answer(ctrl, &mut rx, &sample, received_ns, link, &mut m, telemetry)?;
        if rx.is_last(&sample) {
            break;
        }
    }
    m.allocs.finish(cfg, "controller")?;
    write_link_saturations(cfg, link.field_saturations())?;
    let c = rx.counters();
    Ok(ControllerCounters {
        steps: c.steps,
        gaps: c.gaps,
        duplicates: c.duplicates,
        stale: c.stale,
    })
}

/// Who held the CPU in the controller's steps (`rt::sched`): the thread's CPU time around
/// each step, the totals of the steps' wall and CPU time, and the thread's run-queue wait.
/// Opened on the loop's thread before the loop; per period two `clock_gettime` and one
/// `pread`, no allocation.
#[derive(Debug)]
struct StepClocks {
    sched: Option<rt::sched::SchedStat>,
    wall_total_ns: u64,
    cpu_total_ns: u64,
    cpu_measured: bool,
}

impl StepClocks {
    fn open() -> Self {
        Self {
            sched: rt::sched::SchedStat::open_current_thread().ok(),
            wall_total_ns: 0,
            cpu_total_ns: 0,
            cpu_measured: rt::sched::thread_cpu_ns().is_some(),
        }
    }

    /// Adds one step (`wall_ns`, and `cpu_ns` when measured) to the totals and writes the
    /// evidence into the telemetry record: the totals, the step's CPU time, the run-queue
    /// wait read now, and which of them were measured (`TelemetryMsg::EVIDENCE_*`).
    fn record(&mut self, wall_ns: u64, cpu_ns: Option<u64>, t: &mut TelemetryMsg) {
        self.wall_total_ns += wall_ns;
        self.cpu_measured &= cpu_ns.is_some();
        self.cpu_total_ns += cpu_ns.unwrap_or(0);
        t.compute_cpu_ns = cpu_ns.unwrap_or(0);
        t.step_wall_total_ns = self.wall_total_ns;
        t.step_cpu_total_ns = self.cpu_total_ns;
        let wait = self.sched.as_ref().and_then(rt::sched::SchedStat::wait_ns);
        t.sched_wait_total_ns = wait.unwrap_or(0);
        t.evidence = if self.cpu_measured {
            TelemetryMsg::EVIDENCE_CPU
        } else {
            0
        } | wait.map_or(0, |_| TelemetryMsg::EVIDENCE_SCHED);
    }
}

/// What the loop measures of itself: its allocations and who held the CPU.
#[derive(Debug)]
struct Meters {
    allocs: super::LoopAllocations,
    clocks: StepClocks,
    /// The early wake's polling so far, ns.
    wake_spin_ns: u64,
}

/// Steps the laws on `sample` and sends the command, then the telemetry record (with the
/// evidence of who held the CPU, `m.clocks`).
fn answer<L: ControllerEnd>(
    ctrl: &mut ControllerNode,
    rx: &mut ControllerRx,
    sample: &SampleMsg,
    received_ns: u64,
    link: &mut L,
    m: &mut Meters,
    telemetry: &mut IpcPublisher<TelemetryMsg>,
) -> Result<()> {
    let cpu_start = rt::sched::thread_cpu_ns();
    let t_start = monotonic_ns();
    let (mut cmd, out) = ctrl.step(sample)?;
    let t_end = monotonic_ns();
    let cpu_step = rt::sched::thread_cpu_ns()
        .zip(cpu_start)
        .map(|(b, a)| b.saturating_sub(a));
    cmd.received_ns = received_ns;
    cmd.compute_ns = t_end - t_start;
    rx.stamp(&mut cmd);
    cmd.sent_ns = monotonic_ns();
    cmd.seal();
    if let Err(e) = m.allocs.link(|| link.send_command(&cmd)) {
        // In real time a refused send (a CAN bus-off) is a missed command; go on.
        match rx.on_send_error() {
            SendErrorAction::Fatal => return Err(e.into()),
            SendErrorAction::Counted { first: true } => eprintln!(
                "controller: cannot send command {}: {e} (counted; the loop goes on)",
                cmd.seq
            ),
            SendErrorAction::Counted { first: false } => {}
        }
    }
    let mut record = telemetry_of(sample.seq, &out);
    record.received_ns = cmd.received_ns;
    record.sent_ns = cmd.sent_ns;
    record.compute_ns = cmd.compute_ns;
    record.rx_gaps = cmd.rx_gaps;
    record.rx_duplicates = cmd.rx_duplicates;
    record.rx_stale = cmd.rx_stale;
    record.rx_corrupt = rx.counters().corrupt;
    record.rx_forged = link.forged();
    record.wake_spin_total_ns = m.wake_spin_ns;
    m.clocks.record(cmd.compute_ns, cpu_step, &mut record);
    m.allocs.link(|| telemetry.send(&record))?;
    Ok(())
}

/// The file the controller leaves over CAN: the demands it sent saturated
/// (`FieldSaturations`, only `demand` is the controller's), read by the bridge's report.
pub const LINK_SATURATIONS_FILE: &str = run_folder::names::CONTROLLER_LINK;

fn write_link_saturations(
    cfg: &RunConfig,
    s: Option<transport::can::protocol::FieldSaturations>,
) -> Result<()> {
    if let Some(s) = s {
        cfg.folder().controller_link().write(&s)?;
    }
    Ok(())
}

/// The bench: no plant emulator on the bus, so the controller is the cycle master. Each
/// period on its absolute timer it sends SYNC k, takes the drive's feedback of cycle k until
/// the deadline, and answers with the command, every demand clamped to `max_demand`. Missing
/// feedback is a counted miss (no command is sent for that cycle); after `safe_after_misses`
/// in a row, and at the end of the run or on Ctrl-C, it sends a zero demand and stops.
fn run_cycle_master(
    cfg: &RunConfig,
    plan: &scenarios::plan::RunPlan,
    ctrl: &mut ControllerNode,
    stop: &AtomicBool,
    link: &mut transport::socketcan_link::CanControllerEnd,
    telemetry: &mut IpcPublisher<TelemetryMsg>,
) -> Result<ControllerCounters> {
    let Some(max_demand) = cfg.max_demand.filter(|m| m.is_finite() && *m >= 0.0) else {
        bail!("a run with no plant needs a demand limit (--max-demand)");
    };
    let (granted, _dma) = rt::apply(&cfg.rt_controller);
    cfg.folder().rt("controller").write(&granted)?;
    super::mark_ready(cfg, "controller")?;
    let period_ns = plan.plant.period_ns;
    let n = plan.sample_count();
    let t0 = super::first_period_ns(monotonic_ns(), period_ns);
    let mut seq = SeqTracker::default();
    let mut master = CycleMaster::new(
        period_ns,
        (cfg.peer_timeout_s * 1e9) as u64,
        cfg.safe_after_misses,
    );
    let mut k = 0;
    while k < n {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let planned = t0 + k * period_ns;
        rt::sleep_until_ns(planned);
        link.send_sync(k)?;
        let deadline = planned + cfg.deadline_us * 1_000;
        let mut got = None;
        while let Some(s) = link.recv_sample(deadline)? {
            if CycleMaster::is_feedback_of(&s, k) {
                got = Some(s);
                break;
            }
        }
        let Some(sample) = got else {
            master_missed(cfg, &mut master, link, k)?;
            k += 1;
            continue;
        };
        master.feedback();
        seq.observe(sample.seq);
        master_answer(ctrl, &sample, max_demand, master.misses, link, telemetry)?;
        master.answered();
        k += 1;
    }
    // Leave the drive with no demand: one more cycle whose command is zero.
    link.send_sync(k)?;
    link.send_command(&zero_demand(k))?;
    write_link_saturations(cfg, link.field_saturations())?;
    Ok(ControllerCounters {
        steps: master.steps,
        gaps: master.misses,
        duplicates: 0,
        stale: 0,
    })
}

/// The command of cycle `k` with no demand on any axis.
fn zero_demand(k: u64) -> transport::wire::CommandMsg {
    transport::wire::CommandMsg {
        seq: k,
        ..Default::default()
    }
}

/// Cycle `k` of the bench got no feedback: go on, or (the drive never came up, or stopped
/// answering) send a zero demand and stop.
fn master_missed(
    cfg: &RunConfig,
    master: &mut CycleMaster,
    link: &mut transport::socketcan_link::CanControllerEnd,
    k: u64,
) -> Result<()> {
    match master.missed(k) {
        MasterMiss::Continue => Ok(()),
        MasterMiss::NeverAnswered => {
            link.send_command(&zero_demand(k))?;
            bail!(
                "no feedback from the drive within {} s of the first SYNC",
                cfg.peer_timeout_s
            );
        }
        MasterMiss::Silent {
            consecutive,
            misses,
        } => {
            link.send_command(&zero_demand(k))?;
            bail!(
                "no feedback from the drive for {consecutive} cycles: sent a zero demand and stopped ({misses} cycles missed in all)"
            );
        }
    }
}

/// The bench's answer to the drive's feedback: the laws' command, every demand clamped to
/// `max_demand`, then the telemetry record.
fn master_answer(
    ctrl: &mut ControllerNode,
    sample: &SampleMsg,
    max_demand: f64,
    cycle_misses: u64,
    link: &mut transport::socketcan_link::CanControllerEnd,
    telemetry: &mut IpcPublisher<TelemetryMsg>,
) -> Result<()> {
    let received_ns = monotonic_ns();
    let (mut cmd, out) = ctrl.step(sample)?;
    for a in &mut cmd.axes {
        a.u = a.u.clamp(-max_demand, max_demand);
    }
    cmd.received_ns = received_ns;
    cmd.compute_ns = monotonic_ns() - received_ns;
    cmd.sent_ns = monotonic_ns();
    cmd.seal();
    link.send_command(&cmd)?;
    let mut record = telemetry_of(sample.seq, &out);
    record.received_ns = cmd.received_ns;
    record.sent_ns = cmd.sent_ns;
    record.compute_ns = cmd.compute_ns;
    record.cycle_misses = cycle_misses;
    telemetry.send(&record)?;
    Ok(())
}
