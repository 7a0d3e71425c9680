//! `hil sim`: every run of a scenario in-process, in lockstep, as fast as the CPU allows;
//! the tracking metrics, the gates and the verdict.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;
use controller::LawKind;

use analysis::report::{evaluate_gates, judge, Report, RunReport};
use analysis::table::print_tables;
use analysis::trace::TraceWriter;
use analysis::verdict::{Failure, Verdict};
use run_folder::SIM_REPORT_FILE;
use scenarios::doc::Axis;
use scenarios::plan::{plan, RunFilter, RunPlan};
use sim::node::ControllerNode;
use sim::runner::{run_lockstep_with, RunRecord, Wire};

use super::{parse_law, write_json};

#[derive(Debug, Parser)]
pub struct Args {
    /// The scenario file (scenarios/*.json).
    pub scenario: PathBuf,
    /// Only the runs of this law (pid, nftsmc, anftsmc, proposed); repeatable.
    #[arg(long = "controller", value_name = "NAME", value_parser = parse_law)]
    pub controllers: Vec<LawKind>,
    /// Run every run with this seed instead of the scenario's seeds; repeatable.
    #[arg(long = "seed", value_name = "N")]
    pub seeds: Vec<u64>,
    /// Where to write the JSON report [default: out/<scenario name>/sim-report.json].
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Write the trace (one CSV row per period and run) to this file.
    #[arg(long, value_name = "OUT.csv")]
    pub trace: Option<PathBuf>,
    /// Write a JUnit report (one test case per gate) to this file.
    #[arg(long, value_name = "OUT.xml")]
    pub junit: Option<PathBuf>,
    /// Carry samples and commands as this link would: `direct` (the wire types, as
    /// iceoryx2 does), `can` or `can-fd` (through the CAN frame protocol and its scaling,
    /// so the run equals `hil run --link can:IFACE --lockstep`).
    #[arg(long, default_value = "direct", value_parser = ["direct", "can", "can-fd"])]
    pub wire: String,
    /// A run that no gate of the scenario judged fails (exit 1) instead of ending
    /// `NOT JUDGED (no gates)` (exit 0).
    #[arg(long)]
    pub require_gates: bool,
    /// The controller under test is this build: a shared library implementing
    /// include/hil_controller.h, stepped in place of the built-in laws (its parameters per
    /// axis are the scenario's `gains.build`, else the PID gains of a `pid` run).
    #[arg(long, value_name = "LIB.so")]
    pub controller_lib: Option<PathBuf>,
    /// Integrate the plant with this integrator instead of the scenario's: `rk4` (sub-steps
    /// of `rk4_step_ns` on every axis, the default and the reference of the equivalence
    /// tests); `exact` (the reference plant's axes in closed form under the zero-order hold,
    /// within 1e-11 rad of RK4 in the plant's test (bounded there at 1e-9), about 7x faster
    /// per period; physical axes as the scenario says); `fast` (the physical plant's axes with
    /// the current loop in closed form and sub-steps of 100 us, within the tolerance
    /// docs/performance.md states, about 6x faster; reference axes as the scenario says).
    /// The report's `integrators` says which ran on each axis.
    #[arg(long, value_name = "rk4|exact|fast", value_parser = ["rk4", "exact", "fast"])]
    pub integrator: Option<String>,
    /// A controller build's steps are judged against this deadline after each sample, us
    /// (the one `hil run --deadline-us` gives the real-time loop).
    #[arg(long, default_value_t = 500, value_name = "US")]
    pub deadline_us: u64,
    /// The plant's watchdog: consecutive periods without a command (lost by a loss fault)
    /// before its safe state, as `hil run --safe-after-misses`.
    #[arg(long, default_value_t = scenarios::plan::DEFAULT_SAFE_AFTER_MISSES, value_name = "N")]
    pub safe_after_misses: u64,
    /// Print only the verdict line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// A validated `hil sim`: the scenario loaded, its runs planned and checked, the trace open.
struct Job {
    args: Args,
    loaded: scenarios::LoadedScenario,
    plans: Vec<RunPlan>,
    wire: Wire,
    tracer: Option<TraceWriter<BufWriter<File>>>,
    /// The controller build under test (the built-in laws when `None`).
    build: Option<super::BuildArg>,
}

/// What the runs gave.
struct Outcome {
    runs: Vec<RunReport>,
    wall_s: f64,
    simulated_s: f64,
}

pub fn run(args: Args) -> Result<Verdict> {
    let mut job = validate(args)?;
    let outcome = execute(&mut job)?;
    finish(job, outcome)
}

/// The report's `integrators`: each present axis's, by name.
fn integrators_of(p: &RunPlan) -> std::collections::BTreeMap<String, String> {
    use plant_emulator::{Integrator, PhysicalIntegrator, PlantModel};
    Axis::ALL
        .iter()
        .zip(&p.plant.axes)
        .filter_map(|(ax, a)| {
            let name = match &a.as_ref()?.dynamics {
                PlantModel::Reference(r) if r.integrator == Integrator::Exact => "exact",
                PlantModel::Physical(q) if q.integrator == PhysicalIntegrator::Fast => "fast",
                _ => "rk4",
            };
            Some((ax.name().to_string(), name.to_string()))
        })
        .collect()
}

fn validate(args: Args) -> Result<Job> {
    let file = &args.scenario;
    let loaded = scenarios::load(file)?;
    let s = &loaded.scenario;
    let filter = RunFilter {
        controllers: args.controllers.clone(),
        seeds: (!args.seeds.is_empty()).then(|| args.seeds.clone()),
    };
    let mut plans = plan(s, &filter).with_context(|| format!("{}", file.display()))?;
    if let Some(i) = args.integrator.as_deref() {
        let mut applied = 0;
        for p in &mut plans {
            applied += super::set_integrator(&mut p.plant, i);
        }
        if applied == 0 {
            eprintln!(
                "hil sim: --integrator {i} applies to no axis of {} (exact: the reference \
                 plant's; fast: the physical plant's): every axis keeps its integrator",
                file.display()
            );
        }
    }
    super::check_run_values(
        &loaded,
        None,
        Some(args.deadline_us),
        Some(args.safe_after_misses),
    )?;
    for p in &mut plans {
        p.safe_after_misses = args.safe_after_misses;
    }
    let build = super::controller_build_arg(args.controller_lib.as_deref(), None)?;
    for p in &plans {
        scenarios::limits::check_sim_periods(p.sample_count())
            .map_err(|e| anyhow::anyhow!("{}: duration_s: run {}: {e}", file.display(), p.label))?;
    }
    let wire = match args.wire.as_str() {
        "can" => Wire::Can(transport::can::Variant::Classic),
        "can-fd" => Wire::Can(transport::can::Variant::Fd),
        _ => Wire::Direct,
    };
    if !args.quiet {
        warn_skipped_faults(s, wire);
    }
    let axes: Vec<Axis> = s.axes.keys().copied().collect();
    let tracer = match &args.trace {
        Some(p) => Some(open_trace(p, &axes)?),
        None => None,
    };
    Ok(Job {
        args,
        loaded,
        plans,
        wire,
        tracer,
        build,
    })
}

/// Lockstep applies the plant-side faults and the losses (`link_drop`, `link_burst_loss`,
/// on a CAN wire `can_bus_off`); says which ones it leaves out.
fn warn_skipped_faults(s: &scenarios::Scenario, wire: Wire) {
    let skipped: Vec<String> = s
        .faults
        .iter()
        .filter(|e| e.fault.is_link() || e.fault.is_process() || e.fault.is_can())
        .filter(|e| !wire.applies(&e.fault))
        .map(|e| format!("{} at {} s", e.fault.kind(), e.start_s))
        .collect();
    if !skipped.is_empty() {
        eprintln!(
            "hil sim: {} of the scenario's faults act on the link's timing, the processes or \
             the bus and are not applied in lockstep (`hil soak` injects them; lockstep applies \
             the losses: link_drop, link_burst_loss, and can_bus_off on a CAN wire): {}",
            skipped.len(),
            skipped.join(", ")
        );
    }
}

fn open_trace(p: &std::path::Path, axes: &[Axis]) -> Result<TraceWriter<BufWriter<File>>> {
    if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    let f = File::create(p).with_context(|| format!("cannot create {}", p.display()))?;
    TraceWriter::new(BufWriter::new(f), axes)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// Runs every plan, writes its rows to the trace, and computes its metrics.
fn execute(job: &mut Job) -> Result<Outcome> {
    let file = job.args.scenario.display().to_string();
    let mut out = Outcome {
        runs: Vec::with_capacity(job.plans.len()),
        wall_s: 0.0,
        simulated_s: 0.0,
    };
    for (i, p) in job.plans.iter().enumerate() {
        let t0 = Instant::now();
        let library = job.build.as_ref().and_then(|b| b.library.as_ref());
        let ctrl = ControllerNode::of_plan(p, library, job.args.deadline_us * 1_000)
            .with_context(|| format!("{file}: run {}", p.label))?;
        let record = run_lockstep_with(p, job.wire, ctrl)
            .with_context(|| format!("{file}: run {}", p.label))?;
        // Values beyond a CAN field were sent saturated: counted in the report, and said.
        let field_saturations = match job.wire {
            Wire::Can(v) => {
                let r = crate::can_tools::ranges_of_rows(v, &record.rows);
                for w in crate::can_tools::range_warnings(v, &r) {
                    eprintln!("warning: {file}: run {}: {w}", p.label);
                }
                Some(r.saturations)
            }
            _ => None,
        };
        out.wall_s += t0.elapsed().as_secs_f64();
        out.simulated_s += (p.sample_count() - 1) as f64 * p.plant.period_ns as f64 * 1e-9;
        if let (Some(t), Some(path)) = (job.tracer.as_mut(), job.args.trace.as_ref()) {
            t.write_run(i, p.seed, &record.rows)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        let axes = analysis::trace::record_metrics(&record, p, &job.loaded.scenario.metrics);
        out.runs.push(RunReport {
            field_saturations,
            build_contract: build_contract(&record, job.args.deadline_us),
            link_losses: record.link_losses,
            ..RunReport::of_plan(p, record.diverged_at_s(), axes)
        });
    }
    Ok(out)
}

/// A controller build's contract over a lockstep run, as the reports give it.
fn build_contract(record: &RunRecord, deadline_us: u64) -> Option<run_folder::BuildContract> {
    let b = record.build?;
    Some(run_folder::BuildContract {
        steps: b.times.steps,
        step_allocations: b.step_allocations,
        step_max_us: b.times.max_us,
        step_wall_max_us: b.times.wall_max_us,
        step_p99_us: b.times.p99_us,
        deadline_us: deadline_us as f64,
        steps_over_deadline: b.times.over_deadline,
        steps_blocked: b.times.blocked,
        step_blocked_wall_max_us: b.times.blocked_wall_max_us,
        failure: record
            .controller_failure
            .as_ref()
            .map(|f| run_folder::BuildStepFailure {
                axis: scenarios::doc::Axis::NAMES[f.axis as usize % 3].to_string(),
                k: f.k,
                cause: f.cause.clone(),
            }),
    })
}

/// Closes the trace, judges the gates, writes the reports and prints the verdict.
fn finish(job: Job, o: Outcome) -> Result<Verdict> {
    let Job {
        args,
        loaded,
        plans,
        tracer,
        build,
        ..
    } = job;
    if let (Some(t), Some(path)) = (tracer, args.trace.as_ref()) {
        t.finish()
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let s = &loaded.scenario;
    let gates = evaluate_gates(&s.gates, &o.runs);
    let mut failures: Vec<analysis::verdict::Failure> = o
        .runs
        .iter()
        .filter_map(|r| Some((r, r.build_contract.as_ref()?)))
        .flat_map(|(r, b)| {
            analysis::verdict::build_failures(b)
                .into_iter()
                .map(|f| analysis::verdict::Failure::of_run(&r.label, f))
        })
        .collect();
    let judged = judge(&gates, &failures);
    let verdict = judged.requiring_gates(args.require_gates);
    if verdict != judged {
        failures.push(Failure::NoGates);
    }
    let report = Report {
        mode: "sim",
        scenario: s.name.clone(),
        file: args.scenario.display().to_string(),
        verdict,
        failures,
        sim_speed_x: if o.wall_s > 0.0 {
            o.simulated_s / o.wall_s
        } else {
            f64::INFINITY
        },
        simulated_s: o.simulated_s,
        wall_s: o.wall_s,
        integrators: plans.first().map(integrators_of).unwrap_or_default(),
        runs: o.runs,
        gates,
        controller_build: build.map(|b| b.id),
    };
    let json_path = args
        .json
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&s.name).join(SIM_REPORT_FILE));
    if let Some(j) = &args.junit {
        let other = analysis::verdict::non_gate_texts(&report.failures);
        analysis::junit::write(j, &s.name, &report.gates, &other, report.verdict)?;
    }
    write_json(&json_path, &report)?;
    print(&report, &args, &json_path)?;
    if report.runs.is_empty() {
        bail!("no run was executed");
    }
    Ok(report.verdict)
}

fn print(report: &Report, args: &Args, json_path: &std::path::Path) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if !args.quiet {
        print_tables(&mut out, &report.runs)?;
    }
    if let Some(id) = &report.controller_build {
        writeln!(out, "{}", super::build_line(id))?;
    }
    for f in &report.failures {
        writeln!(out, "FAILED: {f}")?;
    }
    for g in report.gates.iter().filter(|g| !g.passed) {
        writeln!(
            out,
            "FAILED gate: {} ({})",
            g.name,
            analysis::junit::gate_message(g)
        )?;
    }
    for g in report.gates.iter().filter(|g| !g.judged) {
        let note = g.note.as_deref().unwrap_or("");
        writeln!(out, "gate not judged: {} ({note})", g.name)?;
    }
    for f in &report.failures {
        writeln!(out, "FAILED: {f}")?;
    }
    writeln!(
        out,
        "{}: {} runs, {:.3} s simulated in {:.3} s wall ({:.0}x real time); verdict {}; report {}{}",
        report.scenario,
        report.runs.len(),
        report.simulated_s,
        report.wall_s,
        report.sim_speed_x,
        report.verdict.upper(),
        json_path.display(),
        args.trace
            .as_ref()
            .map(|t| format!(", trace {}", t.display()))
            .unwrap_or_default()
    )?;
    Ok(())
}
