//! `hil run`: a scenario in real time, the plant emulator, the controller and the bridge as
//! three processes closing the loop; the metrics, the timing report and the verdict.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Parser;
use controller::LawKind;

use analysis::report::RunReport;
use analysis::table::print_tables;
use analysis::verdict::{Attempt, Failure, Verdict};
use run_folder::RunFolder;
use runtime::orchestrate::{RtReport, RtRunReport, RunOptions};
use runtime::stop_flag;

use super::loop_args::{LoopArgs, VerdictArgs};
use super::{check_run_values, parse_duration, parse_law};
use super::{write_file, write_json};

#[derive(Debug, Parser)]
pub struct Args {
    /// The scenario file (scenarios/*.json).
    pub scenario: PathBuf,
    #[command(flatten)]
    pub lp: LoopArgs,
    /// Only the runs of this law; repeatable.
    #[arg(long = "controller", value_name = "NAME", value_parser = parse_law)]
    pub controllers: Vec<LawKind>,
    /// Run with this seed instead of the scenario's seeds; repeatable.
    #[arg(long = "seed", value_name = "N")]
    pub seeds: Vec<u64>,
    /// Run for this long instead of the scenario's duration: `90` (s), `90s`, `30m`, `2h`,
    /// `1h30m` (at least one period, at most 1e7 s).
    #[arg(long, value_name = "D", value_parser = parse_duration)]
    pub duration: Option<f64>,
    /// The plant advances only when the command for the current sample has arrived, as
    /// fast as possible (the trace then equals `hil sim`'s).
    #[arg(long)]
    pub lockstep: bool,
    /// The controller spins on its subscriber instead of sleeping on the event.
    #[arg(long)]
    pub busy_poll: bool,
    /// The plant wakes this many us before each period and spins to its start, and the
    /// controller as long before each sample is due and polls for it, so the timer's and the
    /// scheduler's wake-up lateness is paid before the period; after its sample the plant
    /// polls for the command for up to as long (on two CPUs). The CPU cost is reported in
    /// `timing.plant_wake` and `timing.controller_wake`; 0: both wait on events (the
    /// event-driven fallback).
    #[arg(long, value_name = "US", default_value_t = super::DEFAULT_WAKE_LEAD_US)]
    pub wake_lead_us: u64,
    /// SCHED_FIFO priority of the plant and the controller.
    #[arg(long, default_value_t = 80, value_name = "1-99")]
    pub priority: u8,
    /// The CPU the plant emulator is pinned to (real time) [default: 1].
    #[arg(long, value_name = "N")]
    pub plant_cpu: Option<usize>,
    /// The CPU the controller is pinned to (real time) [default: 0]; the same as
    /// --plant-cpu puts both ends on one CPU.
    #[arg(long, value_name = "N")]
    pub controller_cpu: Option<usize>,
    /// Do not run the machine-noise canary.
    #[arg(long)]
    pub no_noise_canary: bool,
    /// Do not start the bridge (no trace, no metrics; only the plant's own timing): to
    /// measure what the bridge costs the loop.
    #[arg(long)]
    pub no_bridge: bool,
    /// Write an HdrHistogram interval log of the round trip (one interval per second) to
    /// `round-trip.hlog` in each run's folder.
    #[arg(long)]
    pub hlog: bool,
    /// The bench: no plant emulator; the controller sends SYNC and drives the real drive
    /// on `--link can:IFACE` (needs --max-demand and --confirm-torque).
    #[arg(long)]
    pub no_plant: bool,
    /// With --no-plant: the largest |demand| sent, drive units (volts for a voltage drive).
    #[arg(long, value_name = "U")]
    pub max_demand: Option<f64>,
    /// With --no-plant: confirms that torque may be sent to the real drive.
    #[arg(long)]
    pub confirm_torque: bool,
    /// Run as root all the same (a run does not need root; with --no-plant root is refused
    /// without this flag). `hil doctor` says what a normal user needs.
    #[arg(long)]
    pub allow_root: bool,
    /// Where to write the JSON report [default: out/<scenario name>/run-report.json].
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Write the trace (the same columns as `hil sim --trace`) to this file.
    #[arg(long, value_name = "OUT.csv")]
    pub trace: Option<PathBuf>,
    /// The folder of the runs' files (run.json, traces, per-process reports)
    /// [default: out/<scenario name>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

pub fn run(args: Args) -> Result<Verdict> {
    let (require_gates, retries) = (args.verdict.require_gates, args.verdict.retry_inconclusive);
    let (opts, outputs) = validate(args)?;
    let stop = stop_flag()?;
    let (mut report, attempts) = super::retry_inconclusive(
        retries,
        |_| runtime::orchestrate::run(&opts, &stop),
        |r| r.verdict,
        |n, r| Attempt {
            attempt: n,
            verdict: r.verdict,
            failures: r.failures.clone(),
            inconclusive_gates: inconclusive_gates(&r.gates),
            run_dirs: r.runs.iter().map(|x| x.run_dir.clone()).collect(),
        },
    )?;
    report.attempts = attempts;
    if report.verdict.requiring_gates(require_gates) != report.verdict {
        report.verdict = Verdict::Fail;
        report.failures.push(Failure::NoGates);
    }
    let json_path = outputs.json.clone().unwrap_or_else(|| {
        PathBuf::from("out")
            .join(&report.scenario)
            .join(run_folder::RUN_REPORT_FILE)
    });
    write_reports(&report, &outputs, &json_path)?;
    print(&report, &outputs, &json_path)?;
    Ok(report.verdict)
}

/// The names of the gates of machine evidence that failed (an inconclusive verdict's).
pub fn inconclusive_gates(gates: &[analysis::report::GateResult]) -> Vec<String> {
    gates
        .iter()
        .filter(|g| g.kind == analysis::report::GateKind::MachineEvidence && !g.passed)
        .map(|g| g.name.clone())
        .collect()
}

/// Where the reports go, and how much is printed.
struct Outputs {
    json: Option<PathBuf>,
    junit: Option<PathBuf>,
    trace: Option<PathBuf>,
    quiet: bool,
}

/// Every flag checked against its limits and the scenario before any process starts.
fn validate(a: Args) -> Result<(RunOptions, Outputs)> {
    super::doctor::check_user(a.no_plant, a.allow_root)?;
    scenarios::limits::check_priority(a.priority).map_err(anyhow::Error::msg)?;
    let lp = a.lp.validate()?;
    let pins = lp.realtime && !a.lockstep;
    let (plant_cpu, controller_cpu) =
        super::placement(a.plant_cpu, a.controller_cpu, pins, a.busy_poll)?;
    if let Some(u) = a.max_demand {
        scenarios::limits::check_max_demand(u).map_err(anyhow::Error::msg)?;
    }
    let loaded = scenarios::load(&a.scenario)?;
    check_run_values(
        &loaded,
        a.duration,
        Some(lp.deadline_us),
        Some(lp.safe_after_misses),
    )?;
    let period_us = loaded.scenario.period_ns / 1_000;
    if a.wake_lead_us.saturating_mul(4) > period_us {
        bail!(
            "--wake-lead-us: expected at most a quarter of the period ({} us for {}), got {}",
            period_us / 4,
            loaded.file.display(),
            a.wake_lead_us
        );
    }
    let build = a.lp.build()?;
    // Before any work: the trace is the bridge's record.
    if a.trace.is_some() && a.no_bridge {
        bail!("--trace needs the bridge (it records the trace): drop --no-bridge");
    }
    let opts = RunOptions {
        link: lp.link,
        scenario: a.scenario,
        controllers: a.controllers,
        seeds: a.seeds,
        duration_s: a.duration,
        lockstep: a.lockstep,
        deadline_us: lp.deadline_us,
        safe_after_misses: lp.safe_after_misses,
        busy_poll: a.busy_poll,
        wake_lead_us: a.wake_lead_us,
        realtime: lp.realtime,
        priority: a.priority,
        plant_cpu,
        controller_cpu,
        noise_canary: !a.no_noise_canary,
        with_bridge: !a.no_bridge,
        hlog: a.hlog,
        no_plant: a.no_plant,
        max_demand: a.max_demand,
        confirm_torque: a.confirm_torque,
        out_dir: a.out,
        rearm_after_commands: None,
        controller_build: build.as_ref().map(|b| b.build.clone()),
        controller_build_id: build.map(|b| b.id),
        soak: false,
    };
    let outputs = Outputs {
        json: a.json,
        junit: a.verdict.junit,
        trace: a.trace,
        quiet: a.verdict.quiet,
    };
    Ok((opts, outputs))
}

/// The JSON report, the JUnit file and the one trace of all runs.
fn write_reports(report: &RtReport, o: &Outputs, json_path: &Path) -> Result<()> {
    write_json(json_path, report)?;
    if let Some(j) = &o.junit {
        let other = analysis::verdict::non_gate_texts(&report.failures);
        analysis::junit::write(j, &report.scenario, &report.gates, &other, report.verdict)?;
    }
    if let Some(t) = &o.trace {
        // One file for all runs: the header once, then each run's rows.
        let mut out = String::new();
        for (i, r) in report.runs.iter().enumerate() {
            let part = std::fs::read_to_string(RunFolder::new(&r.run_dir).trace_csv())
                .with_context(|| format!("cannot read the trace of run {}", r.run.label))?;
            let mut lines = part.split_inclusive('\n');
            let header = lines.next().unwrap_or_default();
            if i == 0 {
                out.push_str(header);
            }
            out.extend(lines);
        }
        write_file(t, out.as_bytes())?;
    }
    Ok(())
}

fn print(report: &RtReport, o: &Outputs, json_path: &Path) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if !o.quiet {
        let runs: Vec<RunReport> = report.runs.iter().map(|r| r.run.clone()).collect();
        print_tables(&mut out, &runs)?;
        for r in &report.runs {
            print_run(&mut out, r)?;
        }
    }
    if let Some(id) = &report.controller_build {
        writeln!(out, "{}", super::build_line(id))?;
    }
    for f in &report.failures {
        writeln!(out, "FAILED: {f}")?;
    }
    writeln!(
        out,
        "{}: {} runs over {}, {}; verdict {}; report {}{}",
        report.scenario,
        report.runs.len(),
        report.link,
        report.mode,
        report.verdict.upper(),
        json_path.display(),
        o.trace
            .as_ref()
            .map(|t| format!(", trace {}", t.display()))
            .unwrap_or_default()
    )?;
    Ok(())
}

/// One run's timing: the bridge's view, or the plant's own when there was no bridge; and
/// every process that did not end well.
fn print_run(out: &mut impl Write, r: &RtRunReport) -> Result<()> {
    if let Some(t) = &r.timing {
        writeln!(
            out,
            "-- {} (seed {}): {} periods, timing in us",
            r.run.label, r.run.seed, t.periods
        )?;
        for (n, s) in [
            ("round trip", &t.round_trip_us),
            ("plant wake lateness", &t.plant_wake_lateness_us),
            ("controller compute", &t.controller_compute_us),
            ("plant -> controller", &t.plant_to_controller_us),
            ("controller -> plant", &t.controller_to_plant_us),
        ] {
            writeln!(out, "{}", rt::stats::cyclictest_line(n, s))?;
        }
        let mn = &t.machine_noise;
        writeln!(
            out,
            "deadline misses {} ({} explained by machine noise), overruns {} ({} explained), late commands {}, lost {}, duplicated {}, stale {}, safe-state entries {}",
            t.deadline_misses, mn.misses_explained, t.overruns, mn.overruns_explained,
            t.late_commands, t.lost_samples, t.duplicate_samples, t.stale_samples, t.safe_state_entries
        )?;
        let plant = t.plant_periods.map_or("?".to_string(), |p| p.to_string());
        writeln!(
            out,
            "records: the plant ran {plant} of {} periods; the bridge lost {} truth and {} telemetry records; trace rows without truth {}, without telemetry {} (missing, left out of the metrics)",
            t.periods_planned, t.lost_truth, t.lost_telemetry, t.missing_truth, t.missing_telemetry
        )?;
    }
    if let (None, Some(pt)) = (&r.timing, &r.plant_timing) {
        print_plant_view(out, r, pt)?;
    }
    for p in &r.processes {
        if !p.success {
            writeln!(
                out,
                "process {}: {}{}",
                p.name,
                p.status,
                if p.stopped { " (stopped)" } else { "" }
            )?;
        }
    }
    Ok(())
}

fn print_plant_view(out: &mut impl Write, r: &RtRunReport, pt: &serde_json::Value) -> Result<()> {
    writeln!(
        out,
        "-- {} (seed {}): plant's view, no bridge, timing in us",
        r.run.label, r.run.seed
    )?;
    for (n, k) in [
        ("round trip", "round_trip_us"),
        ("plant wake lateness", "plant_wake_lateness_us"),
    ] {
        if let Ok(s) = serde_json::from_value::<rt::stats::LatencySummary>(pt[k].clone()) {
            writeln!(out, "{}", rt::stats::cyclictest_line(n, &s))?;
        }
    }
    writeln!(
        out,
        "deadline misses {}, overruns {}, safe-state entries {}",
        pt["deadline_misses"], pt["overruns"], pt["safe_state_entries"]
    )?;
    Ok(())
}
