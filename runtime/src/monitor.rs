//! `hil bridge`: the passive third process. It subscribes to every service of the run and
//! publishes nothing, so it adds no latency to the loop. Every few milliseconds it drains its
//! subscriptions, measures the loop's timing from the timestamps the plant and the controller
//! put in their messages, assembles the trace (the plant's truth and the controller's terms of
//! each period), and, at the end, writes the run's report.
//!
//! Beside the loop a machine-noise canary timestamps the gaps this VM suffers (host
//! descheduling, invisible to the guest scheduler); each deadline miss and overrun is then
//! attributed to machine noise when a gap overlaps it, or to the harness when none does.

use std::fs::File;
use std::io::BufWriter;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use rt::noise::{NoiseCanary, NoiseConfig, NoiseReport};
use rt::stats::LatencyHistogram;
use rt::{monotonic_ns, sleep_until_ns};
use transport::ipc::IpcNode;
use transport::link::SeqTracker;
use transport::wire::{TelemetryMsg, TruthMsg, AXES};

use super::RunConfig;
use analysis::report::RunReport;
use analysis::timing::{PeriodTiming, TimingFold};
use analysis::trace::TraceWriter;
use sim::node::axis_step_of;
use sim::runner::{AxisRow, TraceRow};

/// Entries kept while a period's messages come together.
const WINDOW: usize = 8192;
/// A period whose messages are still incomplete this many periods later is written as is; in
/// lockstep half the window (the plant runs through an outage without waiting for a
/// controller that has not yet sent the period's telemetry: the trace must never depend on
/// which process the machine ran first).
const GIVE_UP_AFTER: [u64; 2] = [256, WINDOW as u64 / 2];
/// Misses and overruns kept for the machine-noise attribution at the end of the run (the
/// canary keeps a bounded list of gaps too): the oldest beyond this are dropped and counted
/// as unexplained (`machine_noise.unattributed`), so memory stays constant at any duration.
const MAX_WINDOWS: usize = 65_536;
/// A miss up to this long after a gap of machine noise is explained by it: after a host stall
/// the loop catches up (overruns, stale samples skipped) and its first periods miss too.
const RECOVERY_NS: u64 = 5_000_000;
/// How often the bridge drains its subscriptions.
const POLL_NS: u64 = 2_000_000;

pub use run_folder::{BridgeReport, MonitorLoss, NoiseAttribution, Timing, WakeMode};

mod noise;
use noise::push_bounded;

/// What the bridge saw of each stream of the plant's periods (gaps are records it lost).
#[derive(Debug, Clone, Copy)]
struct Streams {
    samples: SeqTracker,
    commands: SeqTracker,
    truth: SeqTracker,
    telemetry: SeqTracker,
}

#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    truth: Option<TruthMsg>,
    telemetry: Option<TelemetryMsg>,
    /// The bus monitor's counts when the truth arrived (the period's own time, not the later
    /// time it is written at).
    bus_errors: (u64, u64),
}

struct Assembler {
    slots: Vec<Slot>,
    next: u64,
    newest_truth: Option<u64>,
    period_ns: u64,
    /// Rows written without truth, and with truth but without telemetry.
    missing_truth: u64,
    missing_telemetry: u64,
    /// Samples the link faults dropped and duplicated on purpose (summed from the truth).
    injected_sample_drops: u64,
    injected_sample_duplicates: u64,
    trace_rows: u64,
    trace: Option<TraceWriter<BufWriter<File>>>,
    /// Soak mode: the streamed MCAP trace instead of the CSV and the rows in memory.
    mcap: Option<analysis::soak::trace::TraceWriter>,
    /// Over CAN, the bus monitor's error frames and interface-down events: as of the newest
    /// truth's period, and each later change with the monotonic time the monitor saw it (a
    /// period is given the counts seen before its plant woke, however late the bridge
    /// handles its truth).
    bus_errors: (u64, u64),
    bus_changes: std::collections::VecDeque<(u64, (u64, u64))>,
    /// The round trip's p99 of the last whole interval and the worst so far, us.
    interval_p99_us: Option<f64>,
    worst_p99_us: Option<f64>,
    plan_index: usize,
    seed: u64,
    lockstep: bool,
    /// The loop's timing, folded over the periods recorded (shared with the soak analysis).
    timing: TimingFold,
    /// The round trip of the current interval, and the interval log it goes to.
    h_interval: LatencyHistogram,
    hlog: Option<(rt::stats::IntervalLog<BufWriter<File>>, u64)>,
    last_truth: Option<TruthMsg>,
    last_telemetry: Option<TelemetryMsg>,
    /// The newest misses and overruns (bounded, see [`MAX_WINDOWS`]), and how many older
    /// ones were dropped.
    miss_windows: std::collections::VecDeque<(u64, u64)>,
    overrun_windows: std::collections::VecDeque<(u64, u64)>,
    windows_dropped: (u64, u64),
    /// The scenario's `timing_gates.max_round_trip_p99_us`, the round trips over it, and the
    /// newest of their windows (sent, received; bounded like the misses') with the count of
    /// those dropped: which of them the canary explains is found at the end.
    round_trip_bound_us: Option<f64>,
    round_trips_over: u64,
    slow_round_trips: std::collections::VecDeque<(u64, u64)>,
    slow_dropped: u64,
    complete: bool,
    aborted: bool,
}

impl Assembler {
    fn slot(&mut self, seq: u64) -> Option<&mut Slot> {
        // Too old (already written) or too far ahead of what is being written: dropped.
        if seq < self.next || seq >= self.next + WINDOW as u64 {
            return None;
        }
        Some(&mut self.slots[(seq % WINDOW as u64) as usize])
    }

    fn on_truth(&mut self, t: TruthMsg) {
        let count = |bit: u64| {
            faults::link_events::count(
                t.link_events,
                t.link_event_counts,
                bit.trailing_zeros() as usize,
            )
        };
        self.injected_sample_drops += count(faults::link_events::SAMPLE_DROPPED);
        self.injected_sample_duplicates += count(faults::link_events::SAMPLE_DUPLICATED);
        self.newest_truth = Some(self.newest_truth.map_or(t.seq, |n| n.max(t.seq)));
        if t.flags & TruthMsg::FLAG_LAST != 0 {
            self.complete = t.flags & TruthMsg::FLAG_ABORT == 0;
            self.aborted = t.flags & TruthMsg::FLAG_ABORT != 0;
        }
        let woke_ns = t.wake_ns.max(t.planned_ns);
        while let Some(&(seen_ns, counts)) = self.bus_changes.front() {
            if woke_ns != 0 && seen_ns > woke_ns {
                break;
            }
            self.bus_errors = counts;
            self.bus_changes.pop_front();
        }
        let bus = self.bus_errors;
        if let Some(s) = self.slot(t.seq) {
            s.truth = Some(t);
            s.bus_errors = bus;
        }
    }

    fn on_telemetry(&mut self, t: TelemetryMsg) {
        self.last_telemetry = Some(t);
        if let Some(s) = self.slot(t.seq) {
            s.telemetry = Some(t);
        }
    }

    /// Writes every period whose messages are complete, in order; `flush_all` writes what is
    /// left too (end of run).
    fn emit(&mut self, flush_all: bool) -> Result<()> {
        loop {
            let i = (self.next % WINDOW as u64) as usize;
            let slot = self.slots[i];
            let Some(truth) = slot.truth else {
                // Nothing of this period yet: wait, unless later periods are in.
                let behind = self
                    .newest_truth
                    .is_some_and(|n| n >= self.next + GIVE_UP_AFTER[0]);
                if (flush_all || behind) && self.newest_truth.is_some_and(|n| n > self.next) {
                    // The period has no truth: it is marked in the trace (every axis cell
                    // empty) and counted, never filled in.
                    self.record_missing_truth(self.next)?;
                    self.slots[i] = Slot::default();
                    self.next += 1;
                    continue;
                }
                return Ok(());
            };
            // Telemetry comes in order: once a later period's is in, this one's never comes.
            let waiting =
                slot.telemetry.is_none() && self.last_telemetry.is_none_or(|t| t.seq < truth.seq);
            let give_up = GIVE_UP_AFTER[usize::from(self.lockstep)];
            let overdue = self.newest_truth.is_some_and(|n| n >= truth.seq + give_up);
            if waiting && !overdue && !flush_all {
                return Ok(());
            }
            self.record(&truth, slot.telemetry.as_ref(), slot.bus_errors)?;
            self.slots[i] = Slot::default();
            self.next += 1;
        }
    }

    /// Marks every period from the next one to write up to `end_k` (exclusive) as without
    /// truth: the periods after the last truth received, at the end of the run.
    fn mark_trailing(&mut self, end_k: u64) -> Result<()> {
        while self.next < end_k {
            self.record_missing_truth(self.next)?;
            self.next += 1;
        }
        Ok(())
    }

    fn record_missing_truth(&mut self, k: u64) -> Result<()> {
        self.missing_truth += 1;
        if let Some(w) = self.trace.as_mut() {
            let row = TraceRow {
                k,
                t_ns: k * self.period_ns,
                axes: [None; AXES],
                missing_telemetry: true,
            };
            w.write_run(self.plan_index, self.seed, std::slice::from_ref(&row))?;
            self.trace_rows += 1;
        }
        Ok(())
    }

    fn record(
        &mut self,
        t: &TruthMsg,
        tel: Option<&TelemetryMsg>,
        bus_errors: (u64, u64),
    ) -> Result<()> {
        let times = self.timing.push(&PeriodTiming::of(t, tel));
        if !self.lockstep && t.planned_ns != 0 {
            if t.flags & TruthMsg::FLAG_MISS != 0 {
                let d = &mut self.windows_dropped.0;
                push_bounded(&mut self.miss_windows, d, (t.planned_ns, t.deadline_ns));
            }
            if t.flags & TruthMsg::FLAG_OVERRUN != 0 {
                let d = &mut self.windows_dropped.1;
                push_bounded(&mut self.overrun_windows, d, (t.planned_ns, t.wake_ns));
            }
        }
        if let Some(rt) = times.round_trip_ns {
            self.h_interval.record(rt);
            self.count_round_trip(t, tel, rt);
        }
        // One interval of the HdrHistogram log per second of plant time.
        if let Some((log, start_k)) = self.hlog.as_mut() {
            if t.seq + 1 - *start_k >= 1000 {
                if self.h_interval.count() > 0 {
                    let p99 = self.h_interval.histogram().value_at_quantile(0.99) as f64 * 1e-3;
                    self.interval_p99_us = Some(p99);
                    self.worst_p99_us = Some(self.worst_p99_us.map_or(p99, |w| w.max(p99)));
                }
                log.write_interval(
                    &self.h_interval,
                    *start_k * 1_000_000,
                    (t.seq + 1 - *start_k) * 1_000_000,
                    Some("round_trip"),
                )?;
                self.h_interval.reset();
                *start_k = t.seq + 1;
            }
        }
        self.last_truth = Some(*t);
        if let Some(m) = self.mcap.as_mut() {
            // Soak: stream the period; nothing is kept.
            let mut rec = analysis::soak::record::PeriodRecord::of(t, tel);
            (rec.bus_error_frames, rec.bus_down_events) = bus_errors;
            m.write(&rec)?;
            return Ok(());
        }
        // A period without telemetry is marked missing (empty cells), never zero-filled; the
        // metrics are computed from the trace afterwards and leave such periods out.
        if tel.is_none() {
            self.missing_telemetry += 1;
        }
        let mut row = TraceRow {
            k: t.seq,
            t_ns: t.plant_time_ns,
            axes: [None; AXES],
            missing_telemetry: tel.is_none(),
        };
        for (i, slot) in row.axes.iter_mut().enumerate() {
            *slot = t.axes[i].sample().map(|plant| AxisRow {
                plant,
                step: tel.map(|x| axis_step_of(&x.axes[i])).unwrap_or_default(),
                applied_u: t.applied_u[i],
            });
        }
        if let Some(w) = self.trace.as_mut() {
            w.write_run(self.plan_index, self.seed, std::slice::from_ref(&row))?;
            self.trace_rows += 1;
        }
        Ok(())
    }
}

/// Over CAN, the values sent saturated: the sample fields as the plant (or the drive
/// emulator) counted them, the demand as the controller did. `None` over iceoryx2, and when
/// either side's count is missing (not measured, never zero).
fn link_saturations(cfg: &RunConfig) -> Option<transport::can::protocol::FieldSaturations> {
    if cfg.no_plant {
        return None; // the drive's own sample fields are not the harness's to count
    }
    let folder = cfg.folder();
    let plant = folder.plant_timing().get()?.field_saturations?;
    let ctrl = folder.controller_link().get()?;
    Some(transport::can::protocol::FieldSaturations {
        demand: ctrl.demand,
        ..plant
    })
}

/// Runs the bridge until the plant's last record (or `stop`), then writes the report.
pub fn run(cfg: &RunConfig, stop: &AtomicBool) -> Result<BridgeReport> {
    let (scenario, plan) = cfg.plan()?;
    let node = IpcNode::open("hil-bridge", cfg.ipc())?;
    let monitor = node.monitor()?;
    let (trace, mcap, mut bus, canary) = open_outputs(cfg, &scenario, &plan)?;
    let n = plan.sample_count();
    let mut a = assembler(cfg, &scenario, &plan, trace, mcap)?;
    if let Some(b) = bus.as_mut() {
        b.keep_samples(cfg.no_plant);
    }
    // Every stream of the plant's periods starts at k = 0: a record before the first one
    // received is lost too.
    let mut seen = Streams {
        samples: SeqTracker::starting_at(0),
        commands: SeqTracker::starting_at(0),
        truth: SeqTracker::starting_at(0),
        telemetry: SeqTracker::starting_at(0),
    };
    drain(cfg, stop, &monitor, &mut a, &mut bus, &mut seen, n)?;
    finish_outputs(cfg, &mut a)?;
    let noise: Option<NoiseReport> = canary.map(NoiseCanary::stop);
    let timing = timing_of(cfg, &a, &seen, noise, n)?;
    let timing = with_bus_timing(cfg, &a, timing, &mut bus);
    write_report(cfg, &scenario, &plan, &a, timing)
}

/// The bridge's outputs, opened before it says it is ready: its real-time settings, the trace
/// (`trace.csv`, or a soak's `trace.mcap`), over CAN the bus monitor and its `bus.log`, and the
/// machine-noise canary.
#[allow(clippy::type_complexity)]
fn open_outputs(
    cfg: &RunConfig,
    scenario: &scenarios::Scenario,
    plan: &scenarios::plan::RunPlan,
) -> Result<(
    Option<TraceWriter<BufWriter<File>>>,
    Option<analysis::soak::trace::TraceWriter>,
    Option<transport::socketcan_link::CanMonitor>,
    Option<NoiseCanary>,
)> {
    let (granted, _dma) = rt::apply(&cfg.rt_bridge);
    cfg.folder().rt("bridge").write(&granted)?;
    let axes: Vec<scenarios::doc::Axis> = scenario.axes.keys().copied().collect();
    let (trace, mcap) = if cfg.soak {
        let m = analysis::soak::trace::TraceWriter::create(
            &cfg.folder().trace_mcap(),
            &[
                ("scenario", cfg.scenario.display().to_string()),
                ("run_id", cfg.run_id.clone()),
                ("seed", cfg.seed.to_string()),
                ("link", cfg.link.name()),
            ],
        )?;
        (None, Some(m))
    } else {
        let trace_path = cfg.folder().trace_csv();
        let t = TraceWriter::new(
            BufWriter::new(
                File::create(&trace_path)
                    .with_context(|| format!("cannot create {}", trace_path.display()))?,
            ),
            &axes,
        )?;
        (Some(t), None)
    };
    let bus = match &cfg.link {
        super::LinkSpec::Can { iface, fd } => {
            let path = cfg.folder().bus_log();
            let log =
                File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
            Some(
                transport::socketcan_link::CanMonitor::open(
                    iface,
                    *fd,
                    &plan.present_axes(),
                    plan.plant.period_ns,
                    Some(log),
                )?
                .with_key(cfg.can_fd_key()),
            )
        }
        super::LinkSpec::Iceoryx2 => None,
    };
    // Gaps over 50 us: longer than the loop's own threads run per period (so their preemption
    // of the canary is not counted as noise), far shorter than the host's 10-35 ms stalls.
    let canary = cfg.noise_canary.then(|| {
        NoiseCanary::start(NoiseConfig {
            threshold_ns: 50_000,
            ..NoiseConfig::default()
        })
    });
    super::mark_ready(cfg, "bridge")?;
    Ok((trace, mcap, bus, canary))
}

/// The assembler of the run's periods, empty, writing to the trace opened by [`open_outputs`]
/// (and to the round trip's interval log with `hlog`).
fn assembler(
    cfg: &RunConfig,
    scenario: &scenarios::Scenario,
    plan: &scenarios::plan::RunPlan,
    trace: Option<TraceWriter<BufWriter<File>>>,
    mcap: Option<analysis::soak::trace::TraceWriter>,
) -> Result<Assembler> {
    Ok(Assembler {
        slots: vec![Slot::default(); WINDOW],
        next: 0,
        newest_truth: None,
        period_ns: plan.plant.period_ns,
        missing_truth: 0,
        missing_telemetry: 0,
        injected_sample_drops: 0,
        injected_sample_duplicates: 0,
        trace_rows: 0,
        trace,
        mcap,
        bus_errors: (0, 0),
        bus_changes: std::collections::VecDeque::new(),
        interval_p99_us: None,
        worst_p99_us: None,
        plan_index: cfg.plan_index,
        seed: plan.seed,
        lockstep: cfg.lockstep,
        timing: match cfg.lockstep {
            false => TimingFold::new(),
            true => TimingFold::without_wake_lateness(),
        },
        h_interval: LatencyHistogram::new(),
        hlog: match cfg.hlog {
            false => None,
            true => {
                let path = cfg.folder().round_trip_hlog();
                let f = File::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                Some((
                    rt::stats::IntervalLog::new(
                        BufWriter::new(f),
                        std::time::SystemTime::now(),
                        &format!("gimbal-hil round trip (ns), run {}", cfg.run_id),
                    )?,
                    0,
                ))
            }
        },
        last_truth: None,
        last_telemetry: None,
        miss_windows: std::collections::VecDeque::with_capacity(MAX_WINDOWS),
        overrun_windows: std::collections::VecDeque::with_capacity(MAX_WINDOWS),
        windows_dropped: (0, 0),
        round_trip_bound_us: scenario.timing_gates.max_round_trip_p99_us,
        round_trips_over: 0,
        // Allocated once, like the misses' (none without the gate).
        slow_round_trips: std::collections::VecDeque::with_capacity(
            match scenario.timing_gates.max_round_trip_p99_us {
                Some(_) => MAX_WINDOWS,
                None => 0,
            },
        ),
        slow_dropped: 0,
        complete: false,
        aborted: false,
    })
}

/// The drain loop: every [`POLL_NS`] it takes what the bus monitor and the subscriptions have,
/// writes the periods that are whole, and flushes the trace each second; it ends 300 ms after
/// the plant's last record (or `stop`), once nothing more comes in.
fn drain(
    cfg: &RunConfig,
    stop: &AtomicBool,
    monitor: &transport::ipc::IpcMonitor,
    a: &mut Assembler,
    bus: &mut Option<transport::socketcan_link::CanMonitor>,
    seen: &mut Streams,
    n: u64,
) -> Result<()> {
    let mut stop_at: Option<u64> = None;
    let mut last_flush = monotonic_ns();
    loop {
        let mut got_any = false;
        if let Some(b) = bus.as_mut() {
            got_any |= b.drain()? > 0;
            let counts = b.error_counts();
            let last = a.bus_changes.back().map_or(a.bus_errors, |c| c.1);
            if counts != last {
                a.bus_changes.push_back((monotonic_ns(), counts));
            }
            if cfg.no_plant {
                // No plant emulator: the drive's feedback on the bus is the only record.
                for smp in b.take_samples() {
                    let t = TruthMsg::from_drive_sample(&smp, n);
                    seen.truth.observe(t.seq);
                    a.on_truth(t);
                }
            }
        }
        while let Some(s) = monitor.next_sample()? {
            seen.samples.observe(s.seq);
            got_any = true;
        }
        while let Some(c) = monitor.next_command()? {
            seen.commands.observe(c.seq);
            got_any = true;
        }
        while let Some(t) = monitor.next_telemetry()? {
            seen.telemetry.observe(t.seq);
            a.on_telemetry(t);
            got_any = true;
        }
        while let Some(t) = monitor.next_truth()? {
            seen.truth.observe(t.seq);
            a.on_truth(t);
            got_any = true;
        }
        a.emit(false)?;
        let now = monotonic_ns();
        if now - last_flush > 1_000_000_000 {
            // Bounded loss on a crash: the trace on disk is at most a second behind.
            if let Some(w) = a.trace.as_mut() {
                w.flush()?;
            }
            if let Some(m) = a.mcap.as_mut() {
                m.flush()?;
                write_status(cfg, a)?;
            }
            last_flush = now;
        }
        if (a.complete || a.aborted) && stop_at.is_none() {
            // The plant is done: let the last telemetry and commands come in.
            stop_at = Some(now + 300_000_000);
        }
        if stop.load(Ordering::Relaxed) && stop_at.is_none() {
            a.aborted = true;
            stop_at = Some(now + 300_000_000);
        }
        if let Some(t) = stop_at {
            if now >= t && !got_any {
                break;
            }
        }
        sleep_until_ns(now + POLL_NS);
    }
    Ok(())
}

/// The end of the run's outputs: the periods still waiting written, the trace finished, a
/// soak's last `status.json`, and the interval log's last, partial interval.
fn finish_outputs(cfg: &RunConfig, a: &mut Assembler) -> Result<()> {
    a.emit(true)?;
    // The periods the plant ran after the last truth the bridge got (its own count, in
    // `plant-timing.json`) are marked too: the trace has a row for every period it ran.
    if let Some(periods) = cfg.folder().plant_timing().get().map(|t| t.periods) {
        a.mark_trailing(periods)?;
    }
    if let Some(w) = a.trace.take() {
        w.finish()?;
    }
    if let Some(m) = a.mcap.take() {
        m.finish()?;
        write_status(cfg, a)?;
    }
    if let Some((mut log, start_k)) = a.hlog.take() {
        // The last, partial interval, written like every other one even when none of its
        // periods got a command (an empty interval is a measurement too: nothing answered).
        let end_k = a.last_truth.map_or(start_k, |t| t.seq + 1);
        if end_k > start_k {
            log.write_interval(
                &a.h_interval,
                start_k * 1_000_000,
                (end_k - start_k) * 1_000_000,
                Some("round_trip"),
            )?;
        }
        log.into_inner()?;
    }
    Ok(())
}

/// The plant's own count of its periods (it writes it when its loop ends, before the
/// bridge's last 300 ms), else what the truth says.
fn plant_periods(cfg: &RunConfig, a: &Assembler) -> Option<u64> {
    cfg.folder()
        .plant_timing()
        .get()
        .map(|t| t.periods)
        .into_iter()
        .chain(a.newest_truth.map(|k| k + 1))
        .max()
}

/// The run's timing, from what the assembler measured, the streams' losses and the machine
/// noise the canary saw.
fn timing_of(
    cfg: &RunConfig,
    a: &Assembler,
    seen: &Streams,
    noise: Option<NoiseReport>,
    n: u64,
) -> Result<Timing> {
    let plant_periods = plant_periods(cfg, a);
    let end_k = plant_periods.unwrap_or(0);
    // The receive counters of the newest telemetry received (see `analysis::timing`).
    let c = a.last_telemetry.unwrap_or_default();
    let authenticated = (matches!(cfg.link, super::LinkSpec::Iceoryx2) && cfg.link_key.is_some())
        || cfg.can_fd_key().is_some();
    let f = a.timing.summary();
    let timing = Timing {
        periods: f.periods,
        round_trip_us: f.round_trip_us,
        plant_wake_lateness_us: f.plant_wake_lateness_us,
        controller_compute_us: f.controller_compute_us,
        plant_to_controller_us: f.plant_to_controller_us,
        controller_to_plant_us: f.controller_to_plant_us,
        deadline_misses: f.deadline_misses,
        overruns: f.overruns,
        late_commands: f.late_commands,
        lost_samples: c.rx_gaps,
        duplicate_samples: c.rx_duplicates,
        stale_samples: c.rx_stale,
        safe_state_entries: f.safe_state_entries,
        max_consecutive_misses: f.max_consecutive_misses,
        machine_noise: noise::attribution(a, noise)?,
        monitor_loss: MonitorLoss {
            samples: matches!(cfg.link, super::LinkSpec::Iceoryx2)
                .then(|| seen.samples.missing_before(end_k)),
            truth: seen.truth.missing_before(end_k),
        },
        periods_planned: n,
        plant_periods,
        lost_truth: seen.truth.missing_before(end_k),
        lost_telemetry: seen.telemetry.missing_before(end_k),
        missing_truth: a.missing_truth,
        missing_telemetry: a.missing_telemetry,
        injected_sample_drops: a.injected_sample_drops,
        injected_sample_duplicates: a.injected_sample_duplicates,
        // Counted only where the messages carry the run's MAC: iceoryx2 with a key.
        forged_commands: authenticated
            .then(|| a.last_truth.map(|t| t.forged_commands))
            .flatten(),
        forged_samples: authenticated
            .then(|| a.last_telemetry.map(|t| t.rx_forged))
            .flatten(),
        // The plant's own timer woke it (not lockstep, not a drive on the bus's SYNC).
        plant_wake: (!cfg.lockstep && !cfg.no_plant && !cfg.plant_is_drive)
            .then(|| plant_wake(cfg, a, &f)),
        // Over iceoryx2 in real time (busy-polling never sleeps: no early wake).
        controller_wake: (matches!(cfg.link, super::LinkSpec::Iceoryx2) && !cfg.lockstep).then(
            || {
                let lead = if cfg.busy_poll { 0 } else { cfg.wake_lead_us };
                WakeMode::of(lead, c.wake_spin_total_ns, c.seq + 1, a.period_ns)
            },
        ),
        bus_load_pct: None,
        crc_errors: None,
        counter_errors: None,
        lost_frames: None,
        bus: None,
    };
    Ok(timing)
}

/// How the plant woke, what the spin cost and, with the early wake, which periods the
/// machine made late (`TruthMsg::FLAG_WAKE_*`) and the lateness of the others.
fn plant_wake(cfg: &RunConfig, a: &Assembler, f: &analysis::timing::TimingSummary) -> WakeMode {
    let t = a.last_truth.unwrap_or_default();
    let w = WakeMode {
        command_poll: Some(super::plant::command_poll(cfg)),
        ..WakeMode::of(
            cfg.wake_lead_us,
            t.wake_spin_total_ns,
            t.seq + 1,
            a.period_ns,
        )
    };
    match cfg.wake_lead_us {
        0 => w,
        _ => WakeMode {
            stalled_periods: Some(f.plant_wake_stalled_periods),
            overslept_periods: Some(f.plant_wake_overslept_periods),
            lateness_outside_stalls_us: Some(f.plant_wake_lateness_outside_stalls_us),
            ..w
        },
    }
}

/// Over CAN, the bus monitor's figures added to the timing (with no plant emulator, the bus's
/// round trip and the controller's count of the cycles the drive missed too).
fn with_bus_timing(
    cfg: &RunConfig,
    a: &Assembler,
    timing: Timing,
    bus: &mut Option<transport::socketcan_link::CanMonitor>,
) -> Timing {
    let c = a.last_telemetry.unwrap_or_default();
    let mut timing = timing;
    if let Some(b) = bus.as_mut() {
        if cfg.no_plant {
            // The plant's timestamps are missing: the bus's SYNC -> command is the round trip,
            // and the controller (the cycle master) counts the cycles the drive missed.
            timing.round_trip_us = b.bus_round_trip.summary();
            timing.deadline_misses = c.cycle_misses;
        }
        let r = b.report();
        timing.bus_load_pct = Some(r.bus_load_pct);
        timing.crc_errors = Some(r.crc_errors);
        timing.counter_errors = Some(r.counter_errors);
        timing.lost_frames = Some(r.lost_frames);
        timing.bus = Some(r);
    }
    timing
}

/// The bridge's report: the tracking metrics read back from the trace on disk and the timing;
/// written to `bridge-report.json` and returned.
fn write_report(
    cfg: &RunConfig,
    scenario: &scenarios::Scenario,
    plan: &scenarios::plan::RunPlan,
    a: &Assembler,
    timing: Timing,
) -> Result<BridgeReport> {
    // The tracking metrics from the trace on disk, read back in two streaming passes:
    // nothing of the run is held in memory, and the figures equal `hil sim`'s of the same
    // rows bit for bit. (A soak's are computed from its MCAP trace by `hil report`.)
    let (axes, diverged_at_s) = if cfg.soak {
        (Default::default(), None)
    } else {
        let path = cfg.folder().trace_csv();
        analysis::trace::metrics_from_trace(
            || File::open(&path).map(std::io::BufReader::new),
            plan,
            &scenario.metrics,
        )
        .with_context(|| format!("cannot read the trace back: {}", path.display()))?
    };
    // The build contract is the controller's own file, added by the orchestrator's report.
    let run = RunReport {
        field_saturations: link_saturations(cfg),
        ..RunReport::of_plan(plan, diverged_at_s, axes)
    };
    let report = BridgeReport {
        run: serde_json::to_value(&run)?,
        timing,
        complete: a.complete,
        aborted: a.aborted,
        trace_rows: if cfg.soak {
            a.timing.periods()
        } else {
            a.trace_rows
        },
        memory_peak_kib: peak_rss_kib(),
    };
    cfg.folder().bridge_report().write(&report)?;
    Ok(report)
}

/// This process's peak resident set (VmHWM), KiB.
fn peak_rss_kib() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The soak's `status.json`, for the progress line: cycles, misses, the round trip's p99 of
/// the last second and the worst so far.
fn write_status(cfg: &RunConfig, a: &Assembler) -> Result<()> {
    let t = a.last_truth.unwrap_or_default();
    cfg.folder().status().write(&run_folder::SoakStatus {
        cycles: a.timing.periods(),
        plant_time_s: t.plant_time_ns as f64 * 1e-9,
        deadline_misses: t.deadline_misses,
        overruns: t.overruns,
        safe_state_entries: t.safe_state_entries,
        faults_active: t.faults_active,
        p99_us: a.interval_p99_us,
        worst_p99_us: a.worst_p99_us,
    })
}
