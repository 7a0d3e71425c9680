//! `hil bench link`: the round trip of the harness's messages over iceoryx2, a Unix datagram
//! socket pair and UDP on 127.0.0.1, measured the same way in one run.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Round trip of a sample and its command over iceoryx2, a Unix datagram socket pair and
    /// UDP on 127.0.0.1, between two threads pinned to CPU 0 and CPU 1.
    Link {
        /// Measured round trips per transport.
        #[arg(long, default_value_t = 20_000, value_name = "N")]
        count: u64,
        /// Round trips before the measured ones, per transport.
        #[arg(long, default_value_t = 1_000, value_name = "N")]
        warmup: u64,
        /// 0: back to back; P > 0: one sample each P us (on the harness's grid: a multiple of P
        /// us plus 500 us modulo P).
        #[arg(long, default_value_t = 0, value_name = "P")]
        period_us: u64,
        /// With --period-us: both ends wake this many us before their message is due and
        /// spin, and the initiator polls for the reply for as long (as `hil run
        /// --wake-lead-us`: the plant polls for its command); 0: event-driven.
        #[arg(long, default_value_t = 0, value_name = "US")]
        wake_lead_us: u64,
        /// Each receive polls the link for up to US us before it waits (both ends already
        /// awake: shared memory then needs no system call); 0: event-driven.
        #[arg(long, default_value_t = 0, value_name = "US")]
        poll_us: u64,
        /// Do not ask for SCHED_FIFO, CPU pinning, mlockall or cpu_dma_latency.
        #[arg(long)]
        no_rt: bool,
        /// Where to write the JSON report.
        #[arg(long, value_name = "OUT", default_value = "out/bench/link.json")]
        json: PathBuf,
    },
    /// The harness loop (a real-time `hil run` of the scenario) against a bare 1 kHz
    /// ping-pong over the same iceoryx2 link and wake-up, alternating in slices, and the bare
    /// link back to back: `bare`, `harness`, `back_to_back` round trips and `ratio` (harness /
    /// bare), the figure of merit on a machine whose absolute times drift.
    Loop {
        /// The scenario of the harness loop.
        #[arg(default_value = "scenarios/three-axis-scan.json")]
        scenario: PathBuf,
        /// The law of the harness loop.
        #[arg(long, default_value = "proposed", value_name = "NAME")]
        controller: String,
        /// Slices of each loop, alternating.
        #[arg(long, default_value_t = 3, value_name = "N")]
        slices: u32,
        /// Each slice's length, s.
        #[arg(long, default_value_t = 2.0, value_name = "S")]
        slice_s: f64,
        /// Both loops' early wake and reply poll, us, as `hil run --wake-lead-us` (its
        /// default); 0: both event-driven.
        #[arg(long, value_name = "US", default_value_t = super::DEFAULT_WAKE_LEAD_US)]
        wake_lead_us: u64,
        /// Do not ask for SCHED_FIFO, CPU pinning, mlockall or cpu_dma_latency.
        #[arg(long)]
        no_rt: bool,
        /// Where to write the JSON report (the harness runs' folders go beside it).
        #[arg(long, value_name = "OUT", default_value = "out/bench/loop.json")]
        json: PathBuf,
    },
}

pub fn run(what: BenchCommand) -> Result<bool> {
    let (count, warmup, period_us, wake_lead_us, poll_us, no_rt, json) = match what {
        BenchCommand::Link {
            count,
            warmup,
            period_us,
            wake_lead_us,
            poll_us,
            no_rt,
            json,
        } => (count, warmup, period_us, wake_lead_us, poll_us, no_rt, json),
        BenchCommand::Loop {
            scenario,
            controller,
            slices,
            slice_s,
            wake_lead_us,
            no_rt,
            json,
        } => {
            let opts = crate::bench_loop::LoopOptions {
                scenario,
                controller: Some(controller),
                slices,
                slice_s,
                realtime: !no_rt,
                wake_lead_us,
                out: json
                    .parent()
                    .map(|d| d.join("loop-runs"))
                    .unwrap_or_else(|| PathBuf::from("loop-runs")),
            };
            return run_loop(opts, json);
        }
    };
    if count == 0 {
        bail!("--count must be at least 1");
    }
    if poll_us > 100_000 {
        bail!("--poll-us: expected at most 100000 us (0.1 s), got {poll_us}");
    }
    if wake_lead_us > 0 && (period_us == 0 || wake_lead_us.saturating_mul(4) > period_us) {
        bail!(
            "--wake-lead-us: expected at most a quarter of --period-us ({} us), got {wake_lead_us}",
            period_us / 4
        );
    }
    let opts = crate::bench_link::BenchOptions {
        count,
        warmup,
        period_us,
        realtime: !no_rt,
        wake_lead_us,
        poll_us,
        authenticated: false,
    };
    let report = crate::bench_link::run(&opts)?;
    super::write_json(&json, &report)?;
    let mut out = std::io::stdout().lock();
    crate::bench_link::print_report(&mut out, &report)?;
    writeln!(out, "report {}", json.display())?;
    Ok(true)
}

fn run_loop(opts: crate::bench_loop::LoopOptions, json: PathBuf) -> Result<bool> {
    scenarios::load(&opts.scenario)?;
    if opts.wake_lead_us.saturating_mul(4) > 1000 {
        bail!(
            "--wake-lead-us: expected at most a quarter of the 1000 us period (250 us), got {}",
            opts.wake_lead_us
        );
    }
    let report = crate::bench_loop::run(&opts)?;
    super::write_json(&json, &report)?;
    let mut out = std::io::stdout().lock();
    crate::bench_loop::print_report(&mut out, &report)?;
    writeln!(out, "report {}", json.display())?;
    Ok(true)
}
