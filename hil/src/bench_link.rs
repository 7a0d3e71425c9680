//! `hil bench link`: the round trip of the harness's messages over three transports, measured
//! the same way in the same run.
//!
//! Two threads ping-pong: the initiator ("plant", CPU 0) sends a [`SampleMsg`] stamped with
//! `sent_ns = monotonic_ns()`; the echo ("controller", CPU 1) receives it, stamps a
//! [`CommandMsg`] (`seq` echoed, `received_ns`, `sent_ns`) and sends it back. The initiator
//! records, per round trip, in nanoseconds:
//!
//! - round trip: command received - sample sent;
//! - plant -> controller: `command.received_ns` - `sample.sent_ns`;
//! - controller -> plant: command received - `command.sent_ns`.
//!
//! Both threads read the same `CLOCK_MONOTONIC`, so the one-way figures need no clock sync.
//!
//! Transports, each with the same message sizes ([`SAMPLE_BYTES`], [`COMMAND_BYTES`]):
//!
//! 1. `iceoryx2`: the harness's own link ([`transport::ipc`]), event-driven (no busy polling),
//!    a unique run id per bench, real-time (not lockstep) services;
//! 2. `unix_datagram`: a `UnixDatagram::pair` ([`transport::datagram_link::unix_pair`]);
//! 3. `udp_loopback`: two UDP sockets on 127.0.0.1 connected to each other
//!    ([`transport::datagram_link::udp_loopback_pair`]).
//!
//! Every transport is driven through [`PlantEnd`]/[`ControllerEnd`] only, the same loop for
//! each. The sockets carry the messages' bytes, written field by field in little-endian order
//! ([`transport::codec`]): 168 and 104 bytes, the sizes of the shared-memory payloads; a receive
//! waits in `ppoll` until its deadline, as iceoryx2's does. Every receive gives up after
//! [`TIMEOUT`], so a bench never hangs; the error names the transport.
//!
//! The measured loop does not allocate: the buffers and histograms are made before it and
//! [`LatencyHistogram::record`] never allocates. The process's allocation counter
//! ([`runtime::alloc_count`]) is read around the measured round trips and reported.

use std::io;
use std::sync::Barrier;
use std::thread;
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use rt::stats::{cyclictest_line, LatencyHistogram, LatencySummary};
use rt::{self, monotonic_ns, RtGranted, RtRequest};
use serde::Serialize;
use transport::datagram_link;
use transport::ipc::{IpcConfig, IpcNode};
use transport::link::early_wake::EarlyWake;
use transport::link::{ControllerEnd, LinkError, PlantEnd};
use transport::wire::{CommandMsg, SampleMsg};

use runtime::alloc_count::allocations;

/// Bytes of a [`SampleMsg`] and of a [`CommandMsg`] on every transport (their `repr(C)`
/// sizes, and those of their [`transport::codec`] encodings).
pub use transport::codec::{COMMAND_BYTES, SAMPLE_BYTES};
/// How long a receive waits before the bench gives up.
pub const TIMEOUT: Duration = Duration::from_secs(2);

/// Names of the transports, in the order they run and appear in the report.
pub const TRANSPORTS: [&str; 3] = [
    "iceoryx2",
    datagram_link::UNIX_DATAGRAM,
    datagram_link::UDP_LOOPBACK,
];

/// CPU of the initiator ("plant") and of the echo ("controller").
const INITIATOR_CPU: usize = 0;
const ECHO_CPU: usize = 1;
/// `SCHED_FIFO` priority of both threads.
const PRIORITY: u8 = 80;

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchOptions {
    /// Measured round trips per transport.
    pub count: u64,
    /// Round trips before the measured ones, per transport (not recorded).
    pub warmup: u64,
    /// 0: back to back; P > 0: the initiator sleeps until the next multiple of P us of the
    /// monotonic clock shifted by `runtime::grid_offset_ns(P)` (off the kernel tick's grid,
    /// as the harness's periods) before each sample.
    pub period_us: u64,
    /// Ask for SCHED_FIFO, pinning, mlockall and cpu_dma_latency.
    pub realtime: bool,
    /// With a period: both ends wake this long before their message is due and spin, as the
    /// harness's `--wake-lead-us` (the initiator on the clock to the period's start,
    /// [`rt::sleep_then_spin_until_ns`], then polling for the reply for up to as long, as
    /// the harness's plant does for the command; the echo polling for the sample,
    /// [`EarlyWake`]). 0: event-driven, as before.
    pub wake_lead_us: u64,
    /// Each receive first polls the link (a receive that does not wait) for up to this long
    /// before it waits: the reader already awake when its message comes, where shared memory
    /// needs no system call and a socket still makes one per poll. 0: it waits at once.
    pub poll_us: u64,
    /// Every message sealed (its CRC-32) before it is sent and checked when it comes, and over
    /// iceoryx2 signed with a fresh run key and verified, as the harness's link does.
    pub authenticated: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            count: 20_000,
            warmup: 1_000,
            period_us: 0,
            realtime: true,
            wake_lead_us: 0,
            poll_us: 0,
            authenticated: false,
        }
    }
}

/// Message sizes, as in the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MessageBytes {
    pub sample: usize,
    pub command: usize,
}

/// The real-time settings the two threads obtained (from the first transport's threads; every
/// transport's threads ask the same).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BenchRt {
    pub initiator: RtGranted,
    pub echo: RtGranted,
}

/// The latencies of one transport, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TransportResult {
    pub round_trip_us: LatencySummary,
    pub plant_to_controller_us: LatencySummary,
    pub controller_to_plant_us: LatencySummary,
    /// Allocations in the process while the measured round trips ran (both threads).
    pub allocations_in_loop: u64,
}

/// Results per transport.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Transports {
    pub iceoryx2: TransportResult,
    pub unix_datagram: TransportResult,
    pub udp_loopback: TransportResult,
}

/// A transport's round trip against iceoryx2's: `other / iceoryx2`, `None` (JSON `null`) when
/// not a finite number.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratio {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
}

/// Ratios of the socket transports' round trips to iceoryx2's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratios {
    pub unix_datagram: Ratio,
    pub udp_loopback: Ratio,
}

/// The JSON report of `hil bench link`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinkBenchReport {
    pub count: u64,
    pub warmup: u64,
    pub period_us: u64,
    /// How long each receive polled before it waited, us (0: it waited at once).
    pub poll_us: u64,
    /// With a period: both ends' early wake, us (0: event-driven).
    pub wake_lead_us: u64,
    pub message_bytes: MessageBytes,
    pub rt: BenchRt,
    pub transports: Transports,
    pub ratios_vs_iceoryx2: Ratios,
}

impl LinkBenchReport {
    /// `(name, result)` in [`TRANSPORTS`] order.
    pub fn transports(&self) -> [(&'static str, &TransportResult); 3] {
        [
            (TRANSPORTS[0], &self.transports.iceoryx2),
            (TRANSPORTS[1], &self.transports.unix_datagram),
            (TRANSPORTS[2], &self.transports.udp_loopback),
        ]
    }
}

/// The deadline of a receive: [`TIMEOUT`] from now.
fn timeout_deadline() -> u64 {
    monotonic_ns() + TIMEOUT.as_nanos() as u64
}

// ---------------------------------------------------------------------------------------------
// The bench.

/// The thread's real-time request.
fn rt_request(realtime: bool, cpu: usize) -> RtRequest {
    if !realtime {
        return RtRequest::default();
    }
    RtRequest {
        priority: Some(PRIORITY),
        cpu: Some(cpu),
        mlock: true,
        dma_latency: true,
    }
}

/// What the initiator thread brings back.
struct InitiatorOutcome {
    granted: RtGranted,
    notes: Vec<u8>,
    round_trip: LatencyHistogram,
    p2c: LatencyHistogram,
    c2p: LatencyHistogram,
    allocations: u64,
    /// Over the measured round trips: the wall time, and the time each end spun in its early
    /// wake (the echo's filled in after its thread ended), ns.
    measured_ns: u64,
    spun_ns: u64,
    echo_spun_ns: u64,
}

impl InitiatorOutcome {
    fn new(granted: RtGranted, notes: Vec<u8>) -> Self {
        Self {
            granted,
            notes,
            round_trip: LatencyHistogram::new(),
            p2c: LatencyHistogram::new(),
            c2p: LatencyHistogram::new(),
            allocations: 0,
            measured_ns: 0,
            spun_ns: 0,
            echo_spun_ns: 0,
        }
    }
}

/// The initiator's loop: `warmup + count` round trips, the last `count` recorded.
fn initiate(
    end: &mut impl PlantEnd,
    transport: &'static str,
    opts: &BenchOptions,
    out: &mut InitiatorOutcome,
) -> Result<(), LinkError> {
    let total = opts.warmup + opts.count;
    let period_ns = opts.period_us * 1000;
    let lead_ns = opts.wake_lead_us * 1000;
    let mut sample = SampleMsg::default();
    let mut allocs_at_start = allocations();
    let mut measured_from = monotonic_ns();
    for i in 0..total {
        if i == opts.warmup {
            allocs_at_start = allocations();
            measured_from = monotonic_ns();
            out.spun_ns = 0;
        }
        // Off the kernel tick's grid, as the harness's periods.
        let offset_ns = runtime::grid_offset_ns(period_ns) % period_ns.max(1);
        if let Some(periods) = monotonic_ns()
            .saturating_sub(offset_ns)
            .checked_div(period_ns)
        {
            // The period's start on the shared clock: what the echo's early wake expects.
            sample.plant_time_ns = (periods + 1) * period_ns + offset_ns;
            out.spun_ns += rt::sleep_then_spin_until_ns(sample.plant_time_ns, lead_ns);
        }
        sample.seq = i;
        sample.flags = if i + 1 == total {
            SampleMsg::FLAG_LAST
        } else {
            0
        };
        sample.sent_ns = monotonic_ns();
        if opts.authenticated {
            sample.seal();
        }
        end.send_sample(&sample)?;
        // The reply polled for as the harness's plant polls for its command (the lead).
        let reply_lead_ns = if period_ns > 0 { lead_ns } else { 0 };
        let poll_ns = (opts.poll_us * 1000).max(reply_lead_ns);
        let polled_from = monotonic_ns();
        let got = poll_then_wait(poll_ns, |d| end.recv_command(d))?;
        if reply_lead_ns > 0 {
            out.spun_ns += (monotonic_ns() - polled_from).min(poll_ns);
        }
        let Some(cmd) = got else {
            return Err(LinkError::Receive {
                transport,
                detail: format!("no reply to sample {i} within {} s", TIMEOUT.as_secs()),
            });
        };
        let rx = monotonic_ns();
        if opts.authenticated && !cmd.is_intact() {
            return Err(LinkError::Receive {
                transport,
                detail: format!("the reply to sample {i} failed its CRC"),
            });
        }
        if cmd.seq != i {
            return Err(LinkError::Receive {
                transport,
                detail: format!("reply {} to sample {i}", cmd.seq),
            });
        }
        if i >= opts.warmup {
            out.round_trip.record(rx.saturating_sub(sample.sent_ns));
            out.p2c
                .record(cmd.received_ns.saturating_sub(sample.sent_ns));
            out.c2p.record(rx.saturating_sub(cmd.sent_ns));
        }
    }
    out.allocations = allocations() - allocs_at_start;
    out.measured_ns = monotonic_ns() - measured_from;
    Ok(())
}

/// A receive that first polls (`recv(0)`: no wait) for up to `poll_ns`, then waits until
/// [`TIMEOUT`] from now. No allocation.
fn poll_then_wait<T>(
    poll_ns: u64,
    mut recv: impl FnMut(u64) -> Result<Option<T>, LinkError>,
) -> Result<Option<T>, LinkError> {
    if poll_ns > 0 {
        let until = monotonic_ns() + poll_ns;
        loop {
            if let Some(x) = recv(0)? {
                return Ok(Some(x));
            }
            if monotonic_ns() >= until {
                break;
            }
            std::hint::spin_loop();
        }
    }
    recv(timeout_deadline())
}

/// The echo's loop: answers every sample until the one flagged last; the ns it spun in its
/// early wake over the measured round trips.
fn echo(
    end: &mut impl ControllerEnd,
    transport: &'static str,
    opts: &BenchOptions,
) -> Result<u64, LinkError> {
    let mut cmd = CommandMsg::default();
    let lead_ns = match opts.period_us {
        0 => 0,
        _ => opts.wake_lead_us * 1000,
    };
    let mut early = EarlyWake::new(lead_ns, opts.period_us * 1000);
    let mut spun_before_measuring = 0;
    loop {
        let got = match early.poll(end)? {
            Some(s) => Some(s),
            None => poll_then_wait(opts.poll_us * 1000, |d| end.recv_sample(d))?,
        };
        let Some(s) = got else {
            return Err(LinkError::Receive {
                transport,
                detail: format!("no sample within {} s", TIMEOUT.as_secs()),
            });
        };
        cmd.received_ns = monotonic_ns();
        if opts.authenticated && !s.is_intact() {
            return Err(LinkError::Receive {
                transport,
                detail: format!("sample {} failed its CRC", s.seq),
            });
        }
        early.seen(&s);
        if s.seq + 1 == opts.warmup {
            spun_before_measuring = early.spun_ns;
        }
        cmd.seq = s.seq;
        cmd.sent_ns = monotonic_ns();
        if opts.authenticated {
            cmd.seal();
        }
        end.send_command(&cmd)?;
        if s.flags & SampleMsg::FLAG_LAST != 0 {
            return Ok(early.spun_ns - spun_before_measuring);
        }
    }
}

/// Runs one transport on a fresh pair of threads. `make_*` build the ends inside their
/// threads (iceoryx2's ports stay on the thread that made them), each with what must outlive
/// it (iceoryx2's node; `()` for a socket), dropped after the end.
fn bench_transport<MI, ME, I, E, GI, GE>(
    transport: &'static str,
    opts: &BenchOptions,
    make_initiator: MI,
    make_echo: ME,
) -> Result<TransportRun>
where
    MI: FnOnce() -> Result<(I, GI), LinkError> + Send,
    ME: FnOnce() -> Result<(E, GE), LinkError> + Send,
    I: PlantEnd,
    E: ControllerEnd,
{
    let barrier = Barrier::new(2);
    let (init, echo_result) = thread::scope(|s| -> Result<_> {
        let barrier = &barrier;
        let init = thread::Builder::new()
            .name(format!("bench-{transport}-plant"))
            .spawn_scoped(s, move || -> Result<InitiatorOutcome, LinkError> {
                let mut notes = Vec::new();
                let (granted, _guard) =
                    rt::apply_with_notes(&rt_request(opts.realtime, INITIATOR_CPU), &mut notes);
                let mut out = InitiatorOutcome::new(granted, notes);
                let made = make_initiator();
                // Both ends exist before the first sample (iceoryx2 keeps no history).
                barrier.wait();
                let (mut end, keep) = made?;
                initiate(&mut end, transport, opts, &mut out)?;
                drop(end);
                drop(keep);
                Ok(out)
            })
            .context("cannot start the initiator thread")?;
        let echo_thread = thread::Builder::new()
            .name(format!("bench-{transport}-echo"))
            .spawn_scoped(
                s,
                move || -> Result<(RtGranted, Vec<u8>, u64), LinkError> {
                    let mut notes = Vec::new();
                    let (granted, _guard) =
                        rt::apply_with_notes(&rt_request(opts.realtime, ECHO_CPU), &mut notes);
                    let made = make_echo();
                    barrier.wait();
                    let (mut end, keep) = made?;
                    let spun_ns = echo(&mut end, transport, opts)?;
                    drop(end);
                    drop(keep);
                    Ok((granted, notes, spun_ns))
                },
            )
            .context("cannot start the echo thread")?;
        let init = init
            .join()
            .map_err(|_| anyhow!("{transport}: the initiator thread panicked"))?;
        let echo_result = echo_thread
            .join()
            .map_err(|_| anyhow!("{transport}: the echo thread panicked"))?;
        Ok((init, echo_result))
    })?;
    // The initiator's error says more (the echo then only timed out).
    let mut init = init.with_context(|| format!("{transport}: initiator"))?;
    let (echo_granted, echo_notes, echo_spun_ns) =
        echo_result.with_context(|| format!("{transport}: echo"))?;
    init.echo_spun_ns = echo_spun_ns;
    let result = TransportResult {
        round_trip_us: init.round_trip.summary(),
        plant_to_controller_us: init.p2c.summary(),
        controller_to_plant_us: init.c2p.summary(),
        allocations_in_loop: init.allocations,
    };
    Ok((result, init, echo_granted, echo_notes))
}

fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    let r = a? / b?;
    r.is_finite().then_some(r)
}

fn ratios(other: &TransportResult, base: &TransportResult) -> Ratio {
    Ratio {
        p50: ratio(other.round_trip_us.p50, base.round_trip_us.p50),
        p99: ratio(other.round_trip_us.p99, base.round_trip_us.p99),
    }
}

/// What [`bench_transport`] brings back: the transport's figures, the initiator's outcome, and
/// the echo thread's real-time settings and notes.
type TransportRun = (TransportResult, InitiatorOutcome, RtGranted, Vec<u8>);

/// The `note:` lines already shown (each goes to stderr once) and the real-time settings of
/// the first transport's threads.
#[derive(Default)]
struct Kept {
    notes: Vec<String>,
    rt: Option<BenchRt>,
}

impl Kept {
    /// Shows a transport's new `note:` lines on stderr and keeps the first real-time settings.
    fn keep(&mut self, init: &InitiatorOutcome, echo_granted: RtGranted, echo_notes: Vec<u8>) {
        for text in [&init.notes, &echo_notes] {
            for line in String::from_utf8_lossy(text).lines() {
                if !self.notes.iter().any(|n| n == line) {
                    eprintln!("{line}");
                    self.notes.push(line.to_string());
                }
            }
        }
        self.rt.get_or_insert_with(|| BenchRt {
            initiator: init.granted.clone(),
            echo: echo_granted,
        });
    }
}

/// The iceoryx2 transport, the harness's link: real-time services, event-driven controller
/// end, a unique run id per bench.
fn bench_iceoryx2(opts: &BenchOptions) -> Result<TransportRun> {
    let run_id = format!(
        "bench-{}-{}",
        std::process::id(),
        monotonic_ns() % 1_000_000_000
    );
    let mut cfg = IpcConfig::new(run_id, false);
    if opts.authenticated {
        let key = transport::wire::LinkKey::random().map_err(|e| anyhow::anyhow!(e))?;
        cfg = cfg.with_key(Some(key));
    }
    let cfg_echo = cfg.clone();
    bench_transport(
        TRANSPORTS[0],
        opts,
        move || {
            let node = IpcNode::open("hil-bench-plant", cfg)?;
            Ok((node.plant_end()?, node))
        },
        move || {
            let node = IpcNode::open("hil-bench-controller", cfg_echo)?;
            Ok((node.controller_end(false)?, node))
        },
    )
}

/// What the bare iceoryx2 loop of `hil bench loop` measured.
#[derive(Debug, Clone)]
pub struct BareRun {
    pub round_trip: LatencyHistogram,
    /// Over the measured round trips: the wall time and each end's early-wake spin, ns.
    pub measured_ns: u64,
    pub initiator_spun_ns: u64,
    pub echo_spun_ns: u64,
}

/// The round trips of the iceoryx2 link alone (`hil bench loop`'s bare loop).
pub fn iceoryx2_round_trips(opts: &BenchOptions) -> Result<BareRun> {
    let (_, init, _, notes) = bench_iceoryx2(opts)?;
    for line in String::from_utf8_lossy(&init.notes)
        .lines()
        .chain(String::from_utf8_lossy(&notes).lines())
    {
        eprintln!("{line}");
    }
    Ok(BareRun {
        round_trip: init.round_trip,
        measured_ns: init.measured_ns,
        initiator_spun_ns: init.spun_ns,
        echo_spun_ns: init.echo_spun_ns,
    })
}

/// Runs the three transports one after the other. `note:` lines of refused real-time settings
/// go to stderr, each once.
pub fn run(opts: &BenchOptions) -> Result<LinkBenchReport> {
    anyhow::ensure!(
        opts.count > 0,
        "the count of round trips must be at least 1"
    );
    let mut kept = Kept::default();

    // 1. iceoryx2, the harness's link: real-time services, event-driven controller end.
    let (iceoryx2, init, g, n) = bench_iceoryx2(opts)?;
    kept.keep(&init, g, n);

    // 2. Unix datagram socket pair.
    let (plant, controller) = datagram_link::unix_pair()?;
    let (unix_datagram, init, g, n) = bench_transport(
        TRANSPORTS[1],
        opts,
        move || Ok((plant, ())),
        move || Ok((controller, ())),
    )?;
    kept.keep(&init, g, n);

    // 3. UDP on the loopback interface.
    let (plant, controller) = datagram_link::udp_loopback_pair()?;
    let (udp_loopback, init, g, n) = bench_transport(
        TRANSPORTS[2],
        opts,
        move || Ok((plant, ())),
        move || Ok((controller, ())),
    )?;
    kept.keep(&init, g, n);

    let rt = kept.rt.context("no transport ran")?;
    Ok(LinkBenchReport {
        count: opts.count,
        warmup: opts.warmup,
        period_us: opts.period_us,
        poll_us: opts.poll_us,
        wake_lead_us: opts.wake_lead_us,
        message_bytes: MessageBytes {
            sample: SAMPLE_BYTES,
            command: COMMAND_BYTES,
        },
        rt,
        ratios_vs_iceoryx2: Ratios {
            unix_datagram: ratios(&unix_datagram, &iceoryx2),
            udp_loopback: ratios(&udp_loopback, &iceoryx2),
        },
        transports: Transports {
            iceoryx2,
            unix_datagram,
            udp_loopback,
        },
    })
}

/// One line on what a thread obtained: `SCHED_FIFO 80, CPU 0, mlockall, cpu_dma_latency 0 us`,
/// refusals with their reason.
pub fn describe_rt(g: &RtGranted) -> String {
    let mut parts = Vec::new();
    let mut add = |asked: bool, granted: bool, what: &str, detail: &str| {
        if asked {
            parts.push(if granted {
                format!("{what} {detail}")
            } else {
                format!("{what} refused ({detail})")
            });
        }
    };
    add(
        g.priority.requested.is_some(),
        g.priority.granted,
        "priority",
        &g.priority.detail,
    );
    add(
        g.affinity.requested.is_some(),
        g.affinity.granted,
        "pinned to",
        &g.affinity.detail,
    );
    add(
        g.mlock.requested,
        g.mlock.granted,
        "mlockall",
        &g.mlock.detail,
    );
    add(
        g.dma_latency.requested,
        g.dma_latency.granted,
        "cpu_dma_latency",
        &g.dma_latency.detail,
    );
    if parts.is_empty() {
        "nothing requested".to_string()
    } else {
        parts.join(", ")
    }
}

fn fmt_ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"))
}

/// The cyclictest-style tables, the real-time settings and the ratios.
pub fn print_report(out: &mut dyn io::Write, r: &LinkBenchReport) -> io::Result<()> {
    let pacing = if r.period_us == 0 {
        "back to back".to_string()
    } else {
        format!("one every {} us", r.period_us)
    };
    writeln!(
        out,
        "link bench: {} round trips per transport after {} warm-up, {pacing}; sample {} B, command {} B",
        r.count, r.warmup, r.message_bytes.sample, r.message_bytes.command
    )?;
    writeln!(out, "initiator (plant): {}", describe_rt(&r.rt.initiator))?;
    writeln!(out, "echo (controller): {}", describe_rt(&r.rt.echo))?;
    for (name, t) in r.transports() {
        writeln!(
            out,
            "-- {name} (allocations in the measured loop: {})",
            t.allocations_in_loop
        )?;
        for (what, s) in [
            ("round trip", &t.round_trip_us),
            ("plant -> controller", &t.plant_to_controller_us),
            ("controller -> plant", &t.controller_to_plant_us),
        ] {
            writeln!(out, "{}", cyclictest_line(what, s))?;
        }
    }
    for (name, ratio) in [
        (TRANSPORTS[1], &r.ratios_vs_iceoryx2.unix_datagram),
        (TRANSPORTS[2], &r.ratios_vs_iceoryx2.udp_loopback),
    ] {
        writeln!(
            out,
            "{name} / iceoryx2 round trip p50 = {}, p99 = {}",
            fmt_ratio(ratio.p50),
            fmt_ratio(ratio.p99)
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_names_the_transports_as_the_datagram_link_does() {
        assert_eq!(TRANSPORTS, ["iceoryx2", "unix_datagram", "udp_loopback"]);
        assert_eq!((SAMPLE_BYTES, COMMAND_BYTES), (168, 104));
    }

    #[test]
    fn ratio_is_none_when_not_finite() {
        assert_eq!(ratio(Some(2.0), Some(4.0)), Some(0.5));
        assert_eq!(ratio(Some(2.0), Some(0.0)), None);
        assert_eq!(ratio(None, Some(1.0)), None);
    }
}
