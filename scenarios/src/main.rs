//! `hil`: the command-line front end of the gimbal HIL harness.
//!
//! Exit codes: 0 pass, 1 a gate (verdict) failed, 2 an error (bad input, I/O, ...).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};

use controller::LawKind;
use scenarios::doc::AxisName;
use scenarios::metrics::AxisMetrics;
use scenarios::report::{evaluate_gates, Report, RunReport};
use scenarios::runner::{plan, run_lockstep, RunFilter};
use scenarios::trace::TraceWriter;

#[derive(Debug, Parser)]
#[command(
    name = "hil",
    version,
    about = "Hardware-in-the-loop test harness for gimbal motion controllers"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario in-process, in lockstep, as fast as the CPU allows.
    Sim {
        /// The scenario file (scenarios/*.json).
        scenario: PathBuf,
        /// Only the runs of this law (pid, nftsmc, anftsmc, proposed); repeatable.
        #[arg(long = "controller", value_name = "NAME", value_parser = parse_law)]
        controllers: Vec<LawKind>,
        /// Run every run with this seed instead of the scenario's seeds; repeatable.
        #[arg(long = "seed", value_name = "N")]
        seeds: Vec<u64>,
        /// Where to write the JSON report [default: out/<scenario name>/sim-report.json].
        #[arg(long, value_name = "OUT")]
        json: Option<PathBuf>,
        /// Write the trace (one CSV row per period and run) to this file.
        #[arg(long, value_name = "OUT.csv")]
        trace: Option<PathBuf>,
        /// Print only the verdict line.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Check scenario files without running them.
    Check {
        /// Scenario files.
        #[arg(required = true)]
        scenarios: Vec<PathBuf>,
    },
    /// Print the JSON Schema of scenario files.
    Schema {
        /// Write it to this file instead of standard output.
        #[arg(long, value_name = "OUT")]
        out: Option<PathBuf>,
    },
}

fn parse_law(s: &str) -> Result<LawKind, String> {
    LawKind::from_name(s).ok_or_else(|| {
        format!("unknown controller `{s}`: expected one of pid, nftsmc, anftsmc, proposed")
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Returns whether the verdict passed.
fn run(cli: Cli) -> Result<bool> {
    match cli.command {
        Command::Sim {
            scenario,
            controllers,
            seeds,
            json,
            trace,
            quiet,
        } => sim(&scenario, controllers, seeds, json, trace, quiet),
        Command::Check { scenarios } => {
            for f in &scenarios {
                let s = scenarios::load(f)?;
                println!("{}: ok ({} runs)", f.display(), s.scenario.runs.len());
            }
            Ok(true)
        }
        Command::Schema { out } => {
            let text = scenarios::schema_json();
            match out {
                Some(p) => write_file(&p, text.as_bytes())?,
                None => print!("{text}"),
            }
            Ok(true)
        }
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    // Write beside, then rename: a reader never sees half a report.
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn sim(
    file: &Path,
    controllers: Vec<LawKind>,
    seeds: Vec<u64>,
    json: Option<PathBuf>,
    trace: Option<PathBuf>,
    quiet: bool,
) -> Result<bool> {
    let loaded = scenarios::load(file)?;
    let s = &loaded.scenario;
    let filter = RunFilter {
        controllers,
        seeds: (!seeds.is_empty()).then_some(seeds),
    };
    let plans = plan(s, &filter).with_context(|| format!("{}", file.display()))?;
    let axes: Vec<AxisName> = s.axes.keys().copied().collect();
    let mut tracer = match &trace {
        Some(p) => {
            if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("cannot create the folder {}", dir.display()))?;
            }
            let f = File::create(p).with_context(|| format!("cannot create {}", p.display()))?;
            Some(
                TraceWriter::new(BufWriter::new(f), &axes)
                    .with_context(|| format!("cannot write {}", p.display()))?,
            )
        }
        None => None,
    };
    let mut runs = Vec::with_capacity(plans.len());
    let mut wall_s = 0.0;
    let mut simulated_s = 0.0;
    for (i, p) in plans.iter().enumerate() {
        let t0 = Instant::now();
        let record =
            run_lockstep(p).with_context(|| format!("{}: run {}", file.display(), p.label))?;
        wall_s += t0.elapsed().as_secs_f64();
        simulated_s += (p.sample_count() - 1) as f64 * p.plant.period_ns as f64 * 1e-9;
        if let (Some(t), Some(path)) = (tracer.as_mut(), trace.as_ref()) {
            t.write_run(i, p.seed, &record.rows)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        runs.push(RunReport {
            run_index: p.run_index,
            label: p.label.clone(),
            controller: p.controller,
            dj: p.dj,
            seed: p.seed,
            diverged_at_s: record.diverged_at_s(),
            axes: record.metrics(p, &s.metrics),
        });
    }
    if let (Some(t), Some(path)) = (tracer, trace.as_ref()) {
        t.finish()
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    let gates = evaluate_gates(&s.gates, &runs);
    let passed = gates.iter().all(|g| g.passed);
    let report = Report {
        mode: "sim",
        scenario: s.name.clone(),
        file: file.display().to_string(),
        verdict: if passed { "pass" } else { "fail" },
        sim_speed_x: if wall_s > 0.0 {
            simulated_s / wall_s
        } else {
            f64::INFINITY
        },
        simulated_s,
        wall_s,
        runs,
        gates,
    };
    let json_path =
        json.unwrap_or_else(|| PathBuf::from("out").join(&s.name).join("sim-report.json"));
    let text = serde_json::to_string_pretty(&report).context("cannot serialise the report")?;
    write_file(&json_path, format!("{text}\n").as_bytes())?;

    let mut out = std::io::stdout().lock();
    if !quiet {
        print_tables(&mut out, &report)?;
    }
    let failed: Vec<_> = report.gates.iter().filter(|g| !g.passed).collect();
    for g in &failed {
        writeln!(out, "FAILED gate: {} (value {:?})", g.name, g.value)?;
    }
    writeln!(
        out,
        "{}: {} runs, {:.3} s simulated in {:.3} s wall ({:.0}x real time); verdict {}; report {}{}",
        s.name,
        report.runs.len(),
        simulated_s,
        wall_s,
        report.sim_speed_x,
        report.verdict.to_uppercase(),
        json_path.display(),
        trace.map(|t| format!(", trace {}", t.display())).unwrap_or_default()
    )?;
    if report.runs.is_empty() {
        bail!("no run was executed");
    }
    Ok(passed)
}

fn opt(v: Option<f64>, width: usize, prec: usize) -> String {
    match v {
        Some(x) => format!("{x:>width$.prec$}"),
        None => format!("{:>width$}", "-"),
    }
}

fn print_tables(out: &mut impl Write, r: &Report) -> Result<()> {
    let sine: Vec<_> = rows_of(r, |m| {
        matches!(m, AxisMetrics::Sine(_) | AxisMetrics::Hold(_))
    });
    if !sine.is_empty() {
        writeln!(
            out,
            "{:<22} {:>4} {:>4} {:>11} {:>11} {:>11} {:>11} {:>8} {:>10} {:>11}",
            "run",
            "seed",
            "axis",
            "posMAE deg",
            "posRMS deg",
            "spdMAE dps",
            "spdRMS dps",
            "conv s",
            "lag rad",
            "preRMS deg"
        )?;
        for (run, axis, m) in sine {
            let (w, conv, lag, pre) = match m {
                AxisMetrics::Sine(s) => (
                    s.window,
                    s.convergence_s,
                    Some(s.phase_lag_rad),
                    Some(s.pre_disturbance.pos_rms_deg),
                ),
                AxisMetrics::Hold(h) => (*h, None, None, None),
                AxisMetrics::Steps(_) => continue,
            };
            writeln!(
                out,
                "{:<22} {:>4} {:>4} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e} {} {} {}",
                run.label,
                run.seed,
                axis.as_str(),
                w.pos_mae_deg,
                w.pos_rms_deg,
                w.spd_mae_dps,
                w.spd_rms_dps,
                opt(conv, 8, 3),
                opt(lag, 10, 6),
                match pre {
                    Some(p) => format!("{p:>11.3e}"),
                    None => format!("{:>11}", "-"),
                }
            )?;
        }
    }
    let steps: Vec<_> = rows_of(r, |m| matches!(m, AxisMetrics::Steps(_)));
    if !steps.is_empty() {
        writeln!(
            out,
            "{:<22} {:>4} {:>4} {:>7} {:>8} {:>8} {:>8} {:>11} {:>11}",
            "run", "seed", "axis", "A deg", "rise s", "settle s", "OS %", "ssRMS deg", "ssRMS@ts"
        )?;
        for (run, axis, m) in steps {
            let AxisMetrics::Steps(st) = m else { continue };
            for p in &st.steps {
                writeln!(
                    out,
                    "{:<22} {:>4} {:>4} {:>7.2} {} {} {:>8.2} {} {}",
                    run.label,
                    run.seed,
                    axis.as_str(),
                    p.amplitude_deg,
                    opt(p.rise_s, 8, 4),
                    opt(p.settling_s, 8, 4),
                    p.overshoot_pct,
                    opt(p.ss_rms_deg, 11, 6),
                    opt(p.ss_rms_from_settle_deg, 11, 6),
                )?;
            }
        }
    }
    Ok(())
}

fn rows_of(
    r: &Report,
    pick: impl Fn(&AxisMetrics) -> bool,
) -> Vec<(&RunReport, AxisName, &AxisMetrics)> {
    r.runs
        .iter()
        .flat_map(|run| run.axes.iter().map(move |(a, m)| (run, *a, m)))
        .filter(|(_, _, m)| pick(m))
        .collect()
}
