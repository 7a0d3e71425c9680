//! `hil soak`: a long real-time run of one controller with the scenario's faults injected;
//! the report is built from the run folder alone, as `hil report` rebuilds it.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;
use controller::LawKind;

use analysis::soak::report::SoakReport;
use analysis::verdict::{Attempt, Failure, Verdict};
use run_folder::names;
use runtime::orchestrate::RunOptions;
use runtime::stop_flag;

use super::loop_args::{LoopArgs, VerdictArgs};
use super::write_json;
use super::{check_run_values, parse_duration, parse_law};

#[derive(Debug, Parser)]
pub struct Args {
    /// The scenario file (scenarios/soak-*.json).
    pub scenario: PathBuf,
    /// How long: `90` (s), `90s`, `30m`, `2h`, `1h30m` [default: the scenario's
    /// soak.duration_s, else its duration_s] (at least one period, at most 1e7 s).
    #[arg(long, value_name = "D", value_parser = parse_duration)]
    pub duration: Option<f64>,
    #[command(flatten)]
    pub lp: LoopArgs,
    /// Only the run of this law (the scenario's first run by default).
    #[arg(long = "controller", value_name = "NAME", value_parser = parse_law)]
    pub controller: Option<LawKind>,
    /// The seed [default: the scenario's first].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Write the JSON report here too (it is always in the run folder as report.json).
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// The folder of the run folders [default: out/<scenario name>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub verdict: VerdictArgs,
}

pub fn run(a: Args) -> Result<Verdict> {
    let (json, junit, quiet) = (a.json.clone(), a.verdict.junit.clone(), a.verdict.quiet);
    let (require_gates, retries) = (a.verdict.require_gates, a.verdict.retry_inconclusive);
    let opts = validate(a)?;
    let stop = stop_flag()?;
    let (mut r, attempts) = super::retry_inconclusive(
        retries,
        |_| soak_once(&opts, &stop),
        |r| r.verdict,
        |n, r| Attempt {
            attempt: n,
            verdict: r.verdict,
            failures: r.failures.clone(),
            inconclusive_gates: super::run::inconclusive_gates(&r.gates),
            run_dirs: vec![r.run_dir.clone()],
        },
    )?;
    r.attempts = attempts;
    if r.verdict.requiring_gates(require_gates) != r.verdict {
        r.verdict = Verdict::Fail;
        r.failures.push(Failure::NoGates);
    }
    print_soak(&r, json.as_deref(), junit.as_deref(), quiet)
}

/// One soak: the run, then its report built from the run folder.
fn soak_once(
    opts: &RunOptions,
    stop: &std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Result<SoakReport> {
    let rt = runtime::orchestrate::run(opts, stop)?;
    let run = rt
        .runs
        .first()
        .context("the soak ran no run (interrupted before it started?)")?;
    // The report is built from the run folder alone, as `hil report` would; a folder that
    // could not be written at all (a full disk) leaves the configuration in memory only.
    let mut r = match (&run.unwritten_config, &run.stop_reason) {
        (Some(cfg), Some(why)) => analysis::soak::report::build_unwritten(cfg, why)?,
        _ => analysis::soak::report::build(Path::new(&run.run_dir))?,
    };
    // What only the orchestrator knows: its own writes to the folder failed (a full disk).
    for f in rt
        .failures
        .iter()
        .filter(|f| matches!(f.kind(), Failure::TraceStopped { .. }))
    {
        r.failures.push(f.clone());
        r.verdict = Verdict::Fail;
    }
    Ok(r)
}

/// Every flag checked against its limits and the scenario, and the controller build found,
/// before any process starts.
fn validate(a: Args) -> Result<RunOptions> {
    super::doctor::check_user(false, false)?;
    let lp = a.lp.validate()?;
    let loaded = scenarios::load(&a.scenario)?;
    let s = &loaded.scenario;
    let duration_s = a
        .duration
        .or(s.soak.as_ref().and_then(|k| k.duration_s))
        .unwrap_or(s.duration_s);
    check_run_values(
        &loaded,
        Some(duration_s),
        Some(lp.deadline_us),
        Some(lp.safe_after_misses),
    )?;
    let controller = a.controller.unwrap_or_else(|| s.runs[0].controller);
    let seed = a.seed.unwrap_or(s.seeds[0]);
    let build = a.lp.build()?;
    Ok(RunOptions {
        link: lp.link,
        scenario: a.scenario,
        controllers: vec![controller],
        seeds: vec![seed],
        duration_s: Some(duration_s),
        lockstep: false,
        deadline_us: lp.deadline_us,
        safe_after_misses: lp.safe_after_misses,
        busy_poll: false,
        wake_lead_us: super::DEFAULT_WAKE_LEAD_US,
        realtime: lp.realtime,
        priority: 80,
        plant_cpu: super::DEFAULT_PLANT_CPU,
        controller_cpu: super::DEFAULT_CONTROLLER_CPU,
        noise_canary: false,
        with_bridge: true,
        hlog: true,
        no_plant: false,
        max_demand: None,
        confirm_torque: false,
        out_dir: a.out,
        rearm_after_commands: None,
        controller_build: build.as_ref().map(|b| b.build.clone()),
        controller_build_id: build.map(|b| b.id),
        soak: true,
    })
}

/// Writes the soak's JSON and JUnit reports where asked, prints it, and returns its verdict
/// (also `hil report`'s).
pub fn print_soak(
    r: &SoakReport,
    json: Option<&Path>,
    junit: Option<&Path>,
    quiet: bool,
) -> Result<Verdict> {
    if let Some(j) = json {
        write_json(j, r)?;
    }
    if let Some(j) = junit {
        let other = analysis::verdict::non_gate_texts(&r.failures);
        analysis::junit::write(j, &r.scenario, &r.gates, &other, r.verdict)?;
    }
    let mut out = std::io::stdout().lock();
    if !quiet {
        print_details(&mut out, r)?;
    }
    if let Some(id) = &r.controller_build {
        writeln!(out, "{}", super::build_line(id))?;
    }
    for g in r.gates.iter().filter(|g| !g.passed && !g.fails_the_run()) {
        writeln!(
            out,
            "INCONCLUSIVE gate (the machine's): {} ({})",
            g.name,
            analysis::junit::gate_message(g)
        )?;
    }
    for g in r.gates.iter().filter(|g| !g.judged) {
        let note = g.note.as_deref().unwrap_or("");
        writeln!(out, "gate not judged: {} ({note})", g.name)?;
    }
    for f in &r.failures {
        writeln!(out, "FAILED: {f}")?;
    }
    writeln!(
        out,
        "{}: soak of {:.1} s over {}, controller {}; verdict {}; report {}/{}, summary {}/{}",
        r.scenario,
        r.recorded_s,
        r.link,
        r.controller,
        r.verdict.upper(),
        r.run_dir,
        names::SOAK_REPORT,
        r.run_dir,
        names::SUMMARY_HTML,
    )?;
    Ok(r.verdict)
}

/// The timing, the faults, the unexplained safe states and the memory of a soak.
fn print_details(out: &mut impl Write, r: &SoakReport) -> Result<()> {
    let t = &r.timing;
    writeln!(
        out,
        "-- {}: {} periods, timing in us",
        r.scenario, t.periods
    )?;
    for (n, s) in [
        ("round trip", &t.round_trip_us),
        ("plant wake lateness", &t.plant_wake_lateness_us),
        ("controller compute", &t.controller_compute_us),
    ] {
        writeln!(out, "{}", rt::stats::cyclictest_line(n, s))?;
    }
    writeln!(
        out,
        "deadline misses {} (longest run {}), overruns {}, lost {}, duplicated {}, stale {}, corrupt dropped {}, safe state entered {} / left {}",
        t.deadline_misses, t.max_consecutive_misses, t.overruns, t.lost_samples,
        t.duplicate_samples, t.stale_samples, t.corrupt_dropped, t.safe_state_entries,
        t.safe_state_exits
    )?;
    for f in &r.faults {
        writeln!(
            out,
            "fault {:>2} {:<18} t={:>7.3}s +{:.3}s detected={} recovered={}: {}",
            f.index, f.kind, f.start_s, f.duration_s, f.detected, f.recovered, f.observed
        )?;
    }
    for u in &r.unexpected_safe_states {
        writeln!(
            out,
            "safe state at t={:.3}s, no fault explains it: the controller silent {:.1} ms, {} plant overruns meanwhile",
            u.t_s, u.controller_silent_ms, u.plant_overruns_meanwhile
        )?;
    }
    if let Some(m) = r.memory["processes"].as_object() {
        for (n, v) in m {
            writeln!(
                out,
                "memory {n}: {} KiB at start, {} KiB at end (max {} KiB)",
                v["start_kib"], v["end_kib"], v["max_kib"]
            )?;
        }
    }
    Ok(())
}
