//! `hil bench loop`: the harness loop against a bare loop over the same link, in one run.
//!
//! Absolute latencies drift 2-3x between days on these shared VMs, so the figure of merit is
//! a ratio measured in one run: the harness's 1 kHz round trip (a real `hil run` of the
//! scenario: three processes, the physics, the laws, the bridge) over the round trip of a bare
//! 1 kHz ping-pong (`hil bench link`'s iceoryx2 loop: the same services, the same wake mode,
//! no physics, no law), the two alternating in slices so that a drift of the machine weighs on
//! both alike; and beside them the bare link back to back (no idle between messages: the cost
//! of the cold wake-up is the difference).
//!
//! Both loops wake alike: with `--wake-lead-us L > 0` (the harness's default) the plant end
//! wakes L us before each period and spins to its start, and the controller end polls the
//! shared memory from L us before its sample is due ([`transport::link::early_wake`]); with 0
//! both are event-driven. Each end's spin is reported as a share of one CPU.
//!
//! Both round trips are measured the same way: from the plant's `sent_ns` of a sample to the
//! plant's receipt of its command. The harness slices' values come from each run's
//! `round-trip.hlog` (`hil run --hlog`, every period's round trip), decoded and added; the bare
//! ones from the bench's histogram.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use base64::Engine;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use hdrhistogram::serialization::Deserializer;
use rt::stats::{LatencyHistogram, LatencySummary};
use serde::Serialize;

use run_folder::WakeMode;

use crate::bench_link::{iceoryx2_round_trips, BenchOptions};

/// What to measure.
#[derive(Debug, Clone)]
pub struct LoopOptions {
    pub scenario: PathBuf,
    /// The law of the harness runs (`--controller`); the scenario's first run's when `None`.
    pub controller: Option<String>,
    pub slices: u32,
    /// Each slice's length, s (the bare slice: as many 1 ms round trips).
    pub slice_s: f64,
    pub realtime: bool,
    /// Both loops' early wake, us (0: event-driven).
    pub wake_lead_us: u64,
    /// Where the harness runs' folders go.
    pub out: PathBuf,
}

/// What each end's wake cost, in one loop: `mode`, `lead_us`, `spin_cpu_pct` per end
/// (`null` where the loop did not report it).
#[derive(Debug, Clone, Default, Serialize)]
pub struct LoopWake {
    pub plant: Option<WakeMode>,
    pub controller: Option<WakeMode>,
}

/// One side of the comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Side {
    pub round_trip_us: LatencySummary,
}

/// `harness / bare`; `null` when either is missing.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LoopRatio {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
}

/// The JSON report of `hil bench loop`.
#[derive(Debug, Clone, Serialize)]
pub struct LoopReport {
    pub scenario: String,
    pub controller: Option<String>,
    pub slices: u32,
    pub slice_s: f64,
    /// How both loops' ends wake: `early_wake_spin` (`--wake-lead-us` > 0, the harness's
    /// default) or `event-driven` (an iceoryx2 event only, `--wake-lead-us 0`).
    pub wake_mode: &'static str,
    pub wake_lead_us: u64,
    /// What the wake cost each end of each loop (the harness's: the mean over its slices).
    pub bare_wake: LoopWake,
    pub harness_wake: LoopWake,
    /// The bare 1 kHz ping-pong over iceoryx2, its slices added.
    pub bare: Side,
    /// The same ping-pong with the harness link's settings: each message sealed (CRC-32),
    /// signed with a run key (HMAC-SHA-256) and both checked on receipt; its slices added.
    pub bare_mac: Side,
    /// The harness loop (`hil run` of the scenario), its slices added.
    pub harness: Side,
    /// The bare link back to back (no idle between the messages).
    pub back_to_back: Side,
    pub ratio: LoopRatio,
    /// harness / `bare_mac`: what the harness adds beyond its link's per-message checks.
    pub ratio_mac: LoopRatio,
    /// Each harness slice's exit code (0 pass, 1 fail, 3 inconclusive: the loop ran; the
    /// verdict is the scenario's, not this bench's).
    pub harness_exit_codes: Vec<i32>,
}

/// Decodes every interval of an HdrHistogram interval log (`round-trip.hlog`) into `into`.
fn add_hlog(path: &Path, into: &mut LatencyHistogram) -> Result<u64> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut n = 0;
    for entry in IntervalLogIterator::new(&bytes) {
        let entry = entry.map_err(|e| anyhow::anyhow!("{}: {e:?}", path.display()))?;
        if let LogEntry::Interval(i) = entry {
            let raw = base64::engine::general_purpose::STANDARD
                .decode(i.encoded_histogram())
                .with_context(|| {
                    format!("{}: an interval's histogram is not base64", path.display())
                })?;
            let h: hdrhistogram::Histogram<u64> = Deserializer::new()
                .deserialize(&mut raw.as_slice())
                .map_err(|e| anyhow::anyhow!("{}: {e:?}", path.display()))?;
            n += h.len();
            into.add_hdr(&h);
        }
    }
    Ok(n)
}

/// One harness slice: `hil run SCENARIO --duration S --hlog`, its round trips added to `into`,
/// its runs' `timing.plant_wake` and `timing.controller_wake` pushed to `wakes`; the run's
/// exit code.
fn harness_slice(
    o: &LoopOptions,
    i: u32,
    into: &mut LatencyHistogram,
    wakes: &mut Vec<LoopWake>,
) -> Result<i32> {
    let json = o.out.join(format!("slice-{i}.json"));
    let exe = std::env::current_exe().context("the hil executable")?;
    let mut cmd = Command::new(exe);
    cmd.arg("run")
        .arg(&o.scenario)
        .args(["--duration", &format!("{}", o.slice_s), "--hlog", "--quiet"])
        // The bare loop's ends wake the same way, or the ratio would compare two wake modes.
        .args(["--wake-lead-us", &o.wake_lead_us.to_string()])
        .arg("--json")
        .arg(&json)
        .arg("--out")
        .arg(o.out.join("runs"));
    if let Some(c) = &o.controller {
        cmd.args(["--controller", c]);
    }
    if !o.realtime {
        cmd.arg("--no-rt");
    }
    // Its verdict lines are the scenario's (a slice shorter than the scenario fails the gates
    // of what it did not reach): not this bench's; its errors still show on stderr.
    cmd.stdout(std::process::Stdio::null());
    let status = cmd.status().context("cannot start hil run")?;
    let code = status.code().unwrap_or(2);
    if code == 2 || !json.exists() {
        bail!("harness slice {i}: hil run ended with {status} (see its output above)");
    }
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)
        .with_context(|| format!("{}", json.display()))?;
    for run in report["runs"].as_array().into_iter().flatten() {
        let dir = run["run_dir"]
            .as_str()
            .with_context(|| format!("{}: a run without its run_dir", json.display()))?;
        add_hlog(
            &Path::new(dir).join(run_folder::names::ROUND_TRIP_HLOG),
            into,
        )?;
        let wake = |key: &str| serde_json::from_value(run["timing"][key].clone()).ok();
        wakes.push(LoopWake {
            plant: wake("plant_wake"),
            controller: wake("controller_wake"),
        });
    }
    Ok(code)
}

fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    a.zip(b).map(|(a, b)| a / b).filter(|r| r.is_finite())
}

/// One end's wake over the harness slices: the mean spin share, the stalled and overslept
/// periods added (`null` where a slice did not count them); no lateness histogram (the
/// slices' summaries cannot be merged: each slice's is in its own report). `None` unless
/// every slice reported the end's wake.
fn mean_wake(wakes: &[Option<WakeMode>]) -> Option<WakeMode> {
    let all: Vec<&WakeMode> = wakes.iter().map(Option::as_ref).collect::<Option<_>>()?;
    let first = all.first()?;
    let sum = |f: fn(&WakeMode) -> Option<u64>| all.iter().map(|w| f(w)).sum::<Option<u64>>();
    Some(WakeMode {
        spin_cpu_pct: all.iter().map(|w| w.spin_cpu_pct).sum::<f64>() / all.len() as f64,
        stalled_periods: sum(|w| w.stalled_periods),
        overslept_periods: sum(|w| w.overslept_periods),
        lateness_outside_stalls_us: None,
        ..(*first).clone()
    })
}

/// The bare loop's wake: both ends spun `*_spun_ns` of `measured_ns`.
fn bare_wake(lead_us: u64, b: &BareTotals) -> LoopWake {
    let end = |spun_ns: u64| WakeMode {
        spin_cpu_pct: match b.measured_ns {
            0 => 0.0,
            m => 100.0 * spun_ns as f64 / m as f64,
        },
        ..WakeMode::of(lead_us, 0, 0, 0)
    };
    LoopWake {
        plant: Some(WakeMode {
            // The initiator polls for the reply for up to the lead, as the plant does.
            command_poll: Some(lead_us > 0),
            ..end(b.initiator_spun_ns)
        }),
        controller: Some(end(b.echo_spun_ns)),
    }
}

/// The bare slices' spin and wall times, added.
#[derive(Debug, Default)]
struct BareTotals {
    measured_ns: u64,
    initiator_spun_ns: u64,
    echo_spun_ns: u64,
}

/// Alternates `slices` bare and harness slices, then measures the bare link back to back.
pub fn run(o: &LoopOptions) -> Result<LoopReport> {
    if o.slices == 0 || !(o.slice_s > 0.0 && o.slice_s <= 3600.0) {
        bail!("--slices must be at least 1 and --slice-s within (0, 3600] s");
    }
    std::fs::create_dir_all(&o.out)
        .with_context(|| format!("cannot create {}", o.out.display()))?;
    let (mut bare, mut harness) = (LatencyHistogram::new(), LatencyHistogram::new());
    let mut bare_mac = LatencyHistogram::new();
    let (mut codes, mut wakes, mut totals) = (Vec::new(), Vec::new(), BareTotals::default());
    let bare_opts = BenchOptions {
        count: (o.slice_s * 1000.0).round().max(1.0) as u64,
        warmup: 100,
        period_us: 1000,
        realtime: o.realtime,
        wake_lead_us: o.wake_lead_us,
        poll_us: 0,
        authenticated: false,
    };
    for i in 0..o.slices {
        let b = iceoryx2_round_trips(&bare_opts)?;
        bare.add(&b.round_trip);
        totals.measured_ns += b.measured_ns;
        totals.initiator_spun_ns += b.initiator_spun_ns;
        totals.echo_spun_ns += b.echo_spun_ns;
        let m = iceoryx2_round_trips(&BenchOptions {
            authenticated: true,
            ..bare_opts
        })?;
        bare_mac.add(&m.round_trip);
        codes.push(harness_slice(o, i, &mut harness, &mut wakes)?);
    }
    let b2b = iceoryx2_round_trips(&BenchOptions {
        count: 20_000,
        period_us: 0,
        ..bare_opts
    })?
    .round_trip;
    let harness_wake = LoopWake {
        plant: mean_wake(&wakes.iter().map(|w| w.plant.clone()).collect::<Vec<_>>()),
        controller: mean_wake(
            &wakes
                .iter()
                .map(|w| w.controller.clone())
                .collect::<Vec<_>>(),
        ),
    };
    let (bs, hs, ms) = (bare.summary(), harness.summary(), bare_mac.summary());
    Ok(LoopReport {
        scenario: o.scenario.display().to_string(),
        controller: o.controller.clone(),
        slices: o.slices,
        slice_s: o.slice_s,
        wake_mode: match o.wake_lead_us {
            0 => "event-driven",
            _ => "early_wake_spin",
        },
        wake_lead_us: o.wake_lead_us,
        bare_wake: bare_wake(o.wake_lead_us, &totals),
        harness_wake,
        ratio: LoopRatio {
            p50: ratio(hs.p50, bs.p50),
            p99: ratio(hs.p99, bs.p99),
        },
        ratio_mac: LoopRatio {
            p50: ratio(hs.p50, ms.p50),
            p99: ratio(hs.p99, ms.p99),
        },
        bare: Side { round_trip_us: bs },
        bare_mac: Side { round_trip_us: ms },
        harness: Side { round_trip_us: hs },
        back_to_back: Side {
            round_trip_us: b2b.summary(),
        },
        harness_exit_codes: codes,
    })
}

/// The report as lines for people.
pub fn print_report(out: &mut dyn std::io::Write, r: &LoopReport) -> std::io::Result<()> {
    writeln!(
        out,
        "bench loop: {} slices of {} s, {} wake-up, round trip in us",
        r.slices, r.slice_s, r.wake_mode
    )?;
    for (name, s) in [
        ("bare 1 kHz", &r.bare),
        ("bare 1 kHz, CRC+MAC", &r.bare_mac),
        ("harness 1 kHz", &r.harness),
        ("bare back to back", &r.back_to_back),
    ] {
        writeln!(
            out,
            "{}",
            rt::stats::cyclictest_line(name, &s.round_trip_us)
        )?;
    }
    let spin = |w: &LoopWake| {
        let pct = |e: &Option<WakeMode>| {
            e.as_ref()
                .map_or("-".into(), |e| format!("{:.1}", e.spin_cpu_pct))
        };
        format!(
            "plant {} %, controller {} %",
            pct(&w.plant),
            pct(&w.controller)
        )
    };
    if r.wake_lead_us > 0 {
        writeln!(
            out,
            "early-wake spin, share of one CPU: bare {}; harness {}",
            spin(&r.bare_wake),
            spin(&r.harness_wake)
        )?;
    }
    let f = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
    writeln!(
        out,
        "harness / bare: p50 {}x, p99 {}x; harness / bare with CRC+MAC: p50 {}x, p99 {}x",
        f(r.ratio.p50),
        f(r.ratio.p99),
        f(r.ratio_mac.p50),
        f(r.ratio_mac.p99)
    )
}
