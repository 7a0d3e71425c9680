//! `hil plant`: the plant-emulator process.
//!
//! Real time, each period k on an absolute timer (`clock_nanosleep(TIMER_ABSTIME)`):
//! 1. wake at `t0 + k Ts`, measure the sensors, publish sample k and notify;
//! 2. wait for command k until `t0 + k Ts + deadline` (ppoll, precise); a command that has not
//!    arrived by then is a counted miss and the previous command is held; after
//!    `safe_after_misses` consecutive misses the plant enters its safe state (zero demand,
//!    latched, flagged);
//! 3. integrate the period with the command held (ZOH) and publish the period's record
//!    (truth and timing) to the bridge.
//!
//! Physics time never skips: after a late wake-up the plant goes through every period it
//! missed, without waiting for their commands (each counted as an overrun).
//!
//! Lockstep: no timer; each period waits for its command, as long as it takes (up to the peer
//! timeout), so the run is the in-process `hil sim` run, through the link.
//!
//! The period's logic (deadline, late / corrupt / duplicate commands, watchdog, safe state,
//! re-arm, catch-up) is the `cycle` crate's [`PlantCycle`], whose policy is lockstep or real
//! time; this loop does the I/O (clock, timer, link, records, files, logs) and feeds it.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{bail, Context, Result};
use cycle::{
    BusCycles, CommandVerdict, DeadlinePolicy, NoCommand, PeriodStart, PlantCycle,
    PlantCycleConfig, SendErrorAction,
};
use faults::FaultyPlantEnd;
use rt::{monotonic_ns, sleep_then_spin, SpinWake};
use transport::ipc::{IpcNode, IpcPublisher};
use transport::link::PlantEnd;
use transport::wire::{SampleMsg, TruthMsg};

use super::{LinkSpec, RunConfig};
use sim::node::{truth_axes, PlantNode};

pub use run_folder::PlantTiming;

/// Counters of a plant run: the cycle's own.
pub use cycle::PlantCounters;

/// Whether the plant polls for its command after the sample (up to the early wake's lead):
/// with the lead on, over iceoryx2 (a poll reads the shared memory, no system call; over CAN
/// each poll would be a read, and a real bus's frames take longer than the lead), and only
/// where the controller can answer meanwhile, on another CPU. Both pinned to one CPU, or a
/// machine with one, the spinning plant (at the controller's priority) would hold the CPU
/// the controller needs: then it waits on the event at once.
pub fn command_poll(cfg: &RunConfig) -> bool {
    // The machine's online CPUs (not this process's affinity: the plant is pinned to one).
    let online = nix::unistd::sysconf(nix::unistd::SysconfVar::_NPROCESSORS_ONLN);
    let one_cpu = !matches!(online, Ok(Some(n)) if n >= 2);
    let same_cpu = matches!(
        (cfg.rt_plant.cpu, cfg.rt_controller.cpu),
        (Some(p), Some(c)) if p == c
    );
    cfg.wake_lead_us > 0 && matches!(cfg.link, LinkSpec::Iceoryx2) && !one_cpu && !same_cpu
}

/// Runs the plant process to the end of the run, or until `stop` is set.
pub fn run(cfg: &RunConfig, stop: &AtomicBool) -> Result<PlantCounters> {
    let (_, plan) = cfg.plan()?;
    let mut plant = PlantNode::of_plan(&plan).context("plant")?;
    if cfg.lockstep {
        // The scenario's modelled loop delay: a real-time loop has its own, real one.
        plant = plant.with_command_delay(plan.command_delay_periods);
    }
    let node = IpcNode::open("hil-plant", cfg.ipc())?;
    let mut truth = node.truth_publisher()?;
    // The link faults act on the plant's side of whatever transport closes the loop.
    match &cfg.link {
        LinkSpec::Iceoryx2 => {
            let mut link = faulty(cfg, node.plant_end()?, &plan, false);
            run_loop(cfg, &plan, plant, stop, &mut link, &mut truth)
        }
        LinkSpec::Can { iface, fd } if cfg.plant_is_drive => {
            let drive = transport::socketcan_link::CanDriveEnd::open(iface, *fd)?;
            let mut link = faulty(cfg, drive, &plan, true);
            run_loop(cfg, &plan, plant, stop, &mut link, &mut truth)
        }
        LinkSpec::Can { iface, fd } => {
            let end =
                transport::socketcan_link::CanPlantEnd::open(iface, *fd, &plan.present_axes())?
                    .with_key(cfg.can_fd_key());
            let mut link = faulty(cfg, end, &plan, true);
            run_loop(cfg, &plan, plant, stop, &mut link, &mut truth)
        }
    }
}

/// The link faults around the plant's end: in real time all of them, on the loop's clock; in
/// lockstep the losses alone, by plant time (`hil sim`'s, so that the runs are equal), with a
/// `can_bus_off` on a CAN bus as the plant's end silent for its window.
fn faulty<L: PlantEnd>(
    cfg: &RunConfig,
    end: L,
    plan: &scenarios::plan::RunPlan,
    can: bool,
) -> FaultyPlantEnd<L> {
    if cfg.lockstep {
        FaultyPlantEnd::lockstep(end, &plan.faults, plan.seed, can)
    } else {
        FaultyPlantEnd::new(end, &plan.faults, plan.seed)
    }
}

/// Consecutive on-time commands after which the plant leaves its safe state, if it may.
fn plan_rearm(cfg: &RunConfig) -> Option<u64> {
    cfg.rearm_after_commands.filter(|n| *n > 0)
}

/// The run's period state machine: lockstep or real time is its policy.
fn cycle_config(cfg: &RunConfig, period_ns: u64) -> PlantCycleConfig {
    let policy = if cfg.lockstep {
        DeadlinePolicy::Lockstep {
            peer_timeout_ns: peer_timeout_ns(cfg),
        }
    } else {
        DeadlinePolicy::RealTime {
            period_ns,
            deadline_offset_ns: cfg.deadline_us * 1_000,
        }
    };
    PlantCycleConfig {
        policy,
        safe_after_misses: cfg.safe_after_misses,
        rearm_after_commands: plan_rearm(cfg),
    }
}

fn peer_timeout_ns(cfg: &RunConfig) -> u64 {
    (cfg.peer_timeout_s * 1e9) as u64
}

/// The plant loop's I/O: the link, the record publisher and what the loop measures.
struct PlantIo<'a, L: PlantEnd> {
    cfg: &'a RunConfig,
    link: &'a mut FaultyPlantEnd<L>,
    truth_pub: &'a mut IpcPublisher<TruthMsg>,
    allocs: super::LoopAllocations,
    h_rt: rt::stats::LatencyHistogram,
    h_wake: rt::stats::LatencyHistogram,
    periods: u64,
    /// The spin of the early wake so far, ns.
    wake_spin_ns: u64,
    /// The loop thread's run-queue wait (`rt::sched`), when the kernel has schedstats.
    sched: Option<rt::sched::SchedStat>,
    /// Poll for the command after the sample ([`command_poll`]).
    command_poll: bool,
}

/// One period as the loop starts it.
#[derive(Clone, Copy)]
struct Tick {
    start: PeriodStart,
    /// The bus's cycle a drive answers (its sample's seq), `None` on the plant's own timer.
    bus_seq: Option<u64>,
    /// `TruthMsg::FLAG_WAKE_*`: what the early wake says of the period's lateness.
    wake_flags: u32,
}

fn run_loop<L: PlantEnd>(
    cfg: &RunConfig,
    plan: &scenarios::plan::RunPlan,
    mut plant: PlantNode,
    stop: &AtomicBool,
    link: &mut FaultyPlantEnd<L>,
    truth_pub: &mut IpcPublisher<TruthMsg>,
) -> Result<PlantCounters> {
    let n = plan.sample_count();
    let (granted, _dma) = rt::apply(&cfg.rt_plant);
    cfg.folder().rt("plant").write(&granted)?;
    super::mark_ready(cfg, "plant")?;
    let mut cycle = PlantCycle::new(cycle_config(cfg, plan.plant.period_ns));
    // Start a little ahead, so every process is settled, off the kernel tick's grid.
    let t0 = super::first_period_ns(monotonic_ns(), plan.plant.period_ns);
    // The orchestrator times the process faults (and the soak's progress) from t0.
    cfg.folder()
        .plant_start()
        .write(&run_folder::PlantStart { t0_ns: t0 })?;
    let mut io = PlantIo::new(cfg, link, truth_pub);
    let slave = io.link.is_cycle_slave();
    // As a drive (cycle slave), the bus numbers the cycles; the plant's own k stays its
    // physics index.
    let mut bus = BusCycles::default();
    let mut k: u64 = 0;
    while k < n {
        io.periods += 1;
        io.allocs.period(k);
        let aborting = stop.load(Ordering::Relaxed);
        let mut planned_ns = cycle.planned_ns(t0, k);
        let mut spin = SpinWake::default();
        if slave {
            let Some((ks, seen_ns)) = io.link.wait_cycle(monotonic_ns() + peer_timeout_ns(cfg))?
            else {
                bail!(
                    "no SYNC on the bus for {} s: is the controller (the cycle master) running?",
                    cfg.peer_timeout_s
                );
            };
            // SYNCs missed: physics time never skips, go through them holding the command.
            for _ in 0..bus.seen(ks, k, n) {
                let _ = plant.sample();
                let _ = plant.apply_u(cycle.skip_period());
                k += 1;
            }
            planned_ns = seen_ns;
        } else if cycle.sleeps() {
            spin = sleep_then_spin(planned_ns, cfg.wake_lead_us * 1_000);
            io.wake_spin_ns += spin.spun_ns;
        }
        let wake_ns = monotonic_ns();
        let start = PeriodStart {
            k,
            planned_ns,
            wake_ns,
            last: k + 1 == n,
            aborting,
        };
        let bus_seq = bus.sample_seq();
        let wake_flags = TruthMsg::wake_flags(&spin, wake_ns.saturating_sub(planned_ns));
        let tick = Tick {
            start,
            bus_seq,
            wake_flags,
        };
        io.period(&mut cycle, &mut plant, tick)?;
        if aborting {
            break;
        }
        k += 1;
    }
    io.finish(&cycle)
}

impl<'a, L: PlantEnd> PlantIo<'a, L> {
    /// Made on the loop's thread, before the loop (the schedstat file is opened here: each
    /// period is then one pread).
    fn new(
        cfg: &'a RunConfig,
        link: &'a mut FaultyPlantEnd<L>,
        truth_pub: &'a mut IpcPublisher<TruthMsg>,
    ) -> Self {
        Self {
            cfg,
            link,
            truth_pub,
            allocs: super::LoopAllocations::default(),
            h_rt: rt::stats::LatencyHistogram::new(),
            h_wake: rt::stats::LatencyHistogram::new(),
            periods: 0,
            wake_spin_ns: 0,
            sched: rt::sched::SchedStat::open_current_thread().ok(),
            command_poll: command_poll(cfg),
        }
    }

    /// One period from the wake-up: the sample out, the command in, the period integrated
    /// and recorded.
    fn period(&mut self, cycle: &mut PlantCycle, plant: &mut PlantNode, tick: Tick) -> Result<()> {
        let Tick {
            start,
            bus_seq,
            wake_flags,
        } = tick;
        let k = start.k;
        let wake = cycle.begin(start);
        if let Some(late_ns) = wake.wake_lateness_ns {
            self.h_wake.record(late_ns);
        }
        let (mut sample, truth) = plant.sample();
        if let Some(seq) = bus_seq {
            sample.seq = seq; // the bus's cycle, so the command's echo matches
        }
        sample.flags |= wake.sample_flags;
        sample.sent_ns = monotonic_ns();
        sample.seal();
        self.send_sample(cycle, &sample, k)?;
        let deadline_ns = cycle.sample_sent(sample.seq, sample.sent_ns);
        self.receive_command(cycle, deadline_ns)?;
        let end = match cycle.end() {
            Ok(end) => end,
            Err(NoCommand { k }) => bail!(
                "no command for sample {k} within {} s: the controller is not answering",
                self.cfg.peer_timeout_s
            ),
        };
        if let Some(rt_ns) = end.round_trip_ns {
            self.h_rt.record(rt_ns);
        }
        let t_s = sample.plant_time_ns as f64 * 1e-9;
        if let Some(misses) = end.entered_safe {
            eprintln!(
                "plant: {misses} consecutive deadline misses at t = {t_s:.3} s: safe state (zero demand)"
            );
        }
        if let Some(on_time) = end.left_safe {
            eprintln!("plant: {on_time} on-time commands at t = {t_s:.3} s: safe state left");
        }
        let applied_u = if end.apply {
            plant.apply_u(end.demand)
        } else {
            end.demand
        };
        let link_events = self.link.take_events();
        let c = end.counters;
        // Evidence of who held the CPU: the thread's run-queue wait so far (no allocation).
        let sched_wait = self.sched.as_ref().and_then(rt::sched::SchedStat::wait_ns);
        let sched_flag = sched_wait.map_or(0, |_| TruthMsg::FLAG_SCHED_WAIT);
        let record = TruthMsg {
            seq: k,
            plant_time_ns: sample.plant_time_ns,
            planned_ns: start.planned_ns,
            wake_ns: start.wake_ns,
            sample_sent_ns: sample.sent_ns,
            deadline_ns: end.deadline_ns,
            command_rx_ns: end.command_rx_ns,
            command_seq: end.command_seq,
            applied_u,
            flags: end.flags | sched_flag | wake_flags,
            faults_active: plant.faults_active(),
            deadline_misses: c.deadline_misses,
            overruns: c.overruns,
            late_commands: c.late_commands,
            consecutive_misses: c.consecutive_misses,
            safe_state_entries: c.safe_state_entries,
            rejected_commands: c.rejected_commands,
            safe_state_exits: c.safe_state_exits,
            link_events: faults::link_events::bits_of(link_events),
            link_event_counts: link_events,
            axes: truth_axes(&truth),
            sched_wait_total_ns: sched_wait.unwrap_or(0),
            forged_commands: self.link.forged(),
            wake_spin_total_ns: self.wake_spin_ns,
        };
        self.allocs.link(|| self.truth_pub.send(&record))?;
        Ok(())
    }

    /// Waits for the period's command until `deadline_ns` (or until one is accepted), first
    /// polling for it in real time with the early wake ([`Self::spin_for_command`]); a period
    /// whose sample or command a lockstep loss fault dropped ends at once, a miss.
    fn receive_command(&mut self, cycle: &mut PlantCycle, deadline_ns: u64) -> Result<()> {
        let spin = cycle.sleeps() && self.command_poll;
        let accepted = spin && self.spin_for_command(cycle, deadline_ns)?;
        if !accepted {
            while let Some(cmd) = self.allocs.link(|| self.link.recv_command(deadline_ns))? {
                if cycle.command(&cmd, monotonic_ns()) == CommandVerdict::Accepted {
                    break;
                }
            }
        }
        if self.link.period_lost() {
            cycle.lost_on_link();
        }
        Ok(())
    }

    /// Polls the link for the command (a receive that does not wait: shared memory, no system
    /// call) for up to the early wake's lead after the sample went out, and not past the
    /// deadline: the command of a round trip within the lead is taken without the cold
    /// wake-up on its event. The time is the early wake's CPU cost (`wake_spin_ns`). True
    /// when a command was accepted.
    fn spin_for_command(&mut self, cycle: &mut PlantCycle, deadline_ns: u64) -> Result<bool> {
        let from = monotonic_ns();
        let until = from
            .saturating_add(self.cfg.wake_lead_us * 1_000)
            .min(deadline_ns);
        let accepted = loop {
            let got = self.allocs.link(|| self.link.recv_command(0))?;
            let now = monotonic_ns();
            match got {
                Some(cmd) if cycle.command(&cmd, now) == CommandVerdict::Accepted => break true,
                Some(_) => {}
                None if now >= until => break false,
                None => std::hint::spin_loop(),
            }
        };
        self.wake_spin_ns += monotonic_ns() - from;
        Ok(accepted)
    }

    /// Sends the period's sample; a refusal is the policy's: fatal in lockstep, counted (and
    /// logged once) in real time.
    fn send_sample(&mut self, cycle: &mut PlantCycle, sample: &SampleMsg, k: u64) -> Result<()> {
        if let Err(e) = self.allocs.link(|| self.link.send_sample(sample)) {
            match cycle.on_send_error() {
                SendErrorAction::Fatal => return Err(e.into()),
                SendErrorAction::Counted { first: true } => {
                    eprintln!("plant: cannot send sample {k}: {e} (counted; the loop goes on)");
                }
                SendErrorAction::Counted { first: false } => {}
            }
        }
        Ok(())
    }

    /// After the loop: the allocation count and `plant-timing.json`.
    fn finish(self, cycle: &PlantCycle) -> Result<PlantCounters> {
        self.allocs.finish(self.cfg, "plant")?;
        let c = cycle.counters();
        let timing = PlantTiming {
            periods: self.periods,
            round_trip_us: self.h_rt.summary(),
            plant_wake_lateness_us: self.h_wake.summary(),
            deadline_misses: c.deadline_misses,
            overruns: c.overruns,
            late_commands: c.late_commands,
            safe_state_entries: c.safe_state_entries,
            send_errors: c.send_errors,
            field_saturations: self.link.field_saturations(),
        };
        self.cfg.folder().plant_timing().write(&timing)?;
        Ok(c)
    }
}
