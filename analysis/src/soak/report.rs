//! The soak report of a run folder, built from its files alone: `run.json` (what was run),
//! `trace.mcap` (every period), and the processes' own records (`memory.json`,
//! `process-faults.json`, `processes.json`, `*-loop.json`, `*-rt.json`). `hil soak` calls it
//! at the end of the run and `hil report RUN_DIR` calls it again later (after a crash too:
//! the trace is read up to its last whole chunk).
//!
//! Writes `report.json`, `summary.html`, `summary.md` and `plots/*.svg` (and `.png`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;

use super::analysis::{Analyzer, AxisFigures, FaultObservation, SoakTiming};
use super::trace::TraceStatus;
use crate::report::{gate_failures, judge, GateBuilder, GateResult};
use crate::verdict::{Failure, Verdict};
use run_folder::{RunFolder, LOOP_PROCESSES, PROCESSES};
use scenarios::plan::RunPlan;

mod summary;
use summary::write_summary;

/// The JSON report of a soak (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// `soak`.
    pub mode: &'static str,
    pub scenario: String,
    pub file: String,
    pub link: String,
    /// `builtin:<law>`, `library:<path>` or `command:<cmd>`.
    pub controller: String,
    /// The controller build (`--controller-lib`, `--controller-cmd`): its path and SHA-256;
    /// absent for the built-in laws.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_build: Option<run_folder::BuildIdentity>,
    /// A library build's real-time contract over the soak (step times against the
    /// deadline, C allocations in the steps, the failed step); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub build_contract: Option<run_folder::BuildContract>,
    /// `pass`, `fail`, `inconclusive` (a harness stall's gate failed and nothing else) or
    /// `not_judged` (no gate of the scenario).
    pub verdict: Verdict,
    pub failures: Vec<Failure>,
    /// With `--retry-inconclusive N`: every attempt, in order (this report is the last's);
    /// absent without retries.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts: Vec<crate::verdict::Attempt>,
    /// The metrics of `hil sim` over the periods the soak judged (outside the faults' and
    /// the stalls' windows), per axis; present when the scenario has metric `gates`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics:
        Option<std::collections::BTreeMap<scenarios::doc::Axis, crate::metrics::AxisMetrics>>,
    /// Planned and recorded duration, s.
    pub duration_s: f64,
    pub recorded_s: f64,
    pub seed: u64,
    pub timing: SoakTiming,
    pub axes: std::collections::BTreeMap<String, AxisFigures>,
    /// Every fault injected and what was observed during it.
    pub faults: Vec<FaultObservation>,
    /// Safe-state entries that no fault explains, with what preceded them.
    pub unexpected_safe_states: Vec<super::analysis::UnexpectedSafeState>,
    /// Intervals in which the machine, not the controller, stopped the loop (the first 100),
    /// and how many there were; each is judged like a fault (see `HarnessStall`).
    pub harness_stalls: Vec<super::analysis::HarnessStall>,
    pub harness_stall_count: u64,
    /// Hypervisor steal time over the run, summed over the CPUs, ms (`host-steal.jsonl`);
    /// `null` when the run has no such file.
    pub host_steal_ms: Option<f64>,
    /// Of the windows listed in `harness_stalls`, how many the machine caused (measured:
    /// steal, a thread's run-queue wait) and how many the controller did (its steps took
    /// the time; they excuse nothing).
    pub machine_window_count: u64,
    pub controller_window_count: u64,
    /// What was measured of who held the CPU (the controller step's thread CPU time, the
    /// run-queue wait of the controller's and the plant's threads).
    pub cpu_evidence: super::analysis::CpuEvidence,
    /// The share of the periods whose tracking was judged: outside every fault's and
    /// stall's window, after `settle_s` (`null`: no period).
    pub judged_fraction: Option<f64>,
    pub gates: Vec<GateResult>,
    /// Resident set size of each process at the start and end of the run, KiB.
    pub memory: serde_json::Value,
    pub processes: serde_json::Value,
    pub loop_allocations: serde_json::Map<String, serde_json::Value>,
    pub rt: serde_json::Map<String, serde_json::Value>,
    pub trace: TraceStatus,
    /// Periods of the run that are not in the trace (the bridge fell behind the loop).
    pub missing_periods: u64,
    /// The HdrHistogram interval log of the round trip (one interval per second).
    pub interval_log: Option<String>,
    pub plots: Vec<String>,
    pub run_dir: String,
    /// Where the scenario of the report came from: the folder's `scenario.json`, or (an older
    /// folder) the scenario file as it is now, with that note.
    pub scenario_source: String,
    /// Files of the run folder that could not be written (a full disk); empty normally.
    pub io_errors: Vec<String>,
}

/// Builds the report of the run in `dir` and writes its files there.
pub fn build(dir: &Path) -> Result<SoakReport> {
    // The run's own folder, wherever it was moved to.
    let (folder, cfg) = RunFolder::open(dir)?;
    build_of(dir, &folder, &cfg)
}

/// The report of a soak whose run folder could not be written at all (a full disk, a
/// read-only `--out`), from its configuration in memory: nothing ran, so nothing was
/// recorded (every figure missing, the run's gates failed on `0 periods`), and `reason` (the
/// orchestrator's stop reason, with the I/O error) is its first failure.
pub fn build_unwritten(cfg: &run_folder::RunConfig, reason: &str) -> Result<SoakReport> {
    let dir = cfg.run_dir.clone();
    let folder = RunFolder::new(&dir);
    let mut r = build_of(&dir, &folder, cfg)?;
    r.failures.insert(
        0,
        Failure::Stopped {
            reason: reason.to_string(),
        },
    );
    r.verdict = Verdict::Fail;
    Ok(r)
}

fn build_of(dir: &Path, folder: &RunFolder, cfg: &run_folder::RunConfig) -> Result<SoakReport> {
    let (s, plan) = cfg.plan()?;
    let (steal, host_steal_ms) = host_steal(folder)?;
    let mut a = Analyzer::new(&s, &plan, plan.duration_s)
        .with_steal(steal)
        .with_deadline_us(cfg.deadline_us);
    let trace_path = folder.trace_mcap();
    let (status, last_k) = read_trace(&trace_path, &mut a)?;
    let (mut gates, metrics) = metric_gates(&mut a, &trace_path, &s, &plan)?;
    let injections = folder.process_faults().get().unwrap_or_default();
    let faults = a.faults(&injections, cfg.safe_after_misses, cfg.deadline_us);
    gates.extend(a.gates(&s, &plan.label, plan.seed, &faults));
    let timing = a.timing();
    // A period the bridge never received (it fell behind by more than its subscriber buffer)
    // is a hole in the evidence: the run cannot pass on what was not seen.
    let missing_periods = timing.periods.saturating_sub(status.records);
    gates.extend(record_gates(&plan, timing.periods, missing_periods));
    let mut failures = gate_failures(&gates);
    let found = FolderRecords::read(folder, &status, last_k)?;
    failures.extend(found.failures);
    let build_contract = folder.controller_build().get();
    if let Some(b) = &build_contract {
        failures.extend(crate::verdict::build_failures(b));
    }
    let (harness_stalls, harness_stall_count) = a.harness_stalls();
    let (machine_window_count, controller_window_count) = window_counts(&harness_stalls);
    // A folder that cannot be written (a full disk) still gives the report (to `--json`
    // elsewhere, and on stdout): each failed write is said in it.
    let mut io_errors = Vec::new();
    a.finish_plots();
    let plots = write_plots(dir, &a, &s.faults, &harness_stalls, &gates).unwrap_or_else(|e| {
        io_errors.push(format!("{e:#}"));
        Vec::new()
    });
    let report = SoakReport {
        mode: "soak",
        scenario: s.name.clone(),
        file: cfg.scenario.display().to_string(),
        link: cfg.link.name(),
        controller: controller_name(cfg, &plan),
        controller_build: cfg.controller_build_id.clone(),
        build_contract,
        verdict: judge(&gates, &failures),
        failures,
        attempts: Vec::new(),
        metrics,
        duration_s: plan.duration_s,
        recorded_s: timing.periods as f64 * plan.plant.period_ns as f64 * 1e-9,
        seed: plan.seed,
        timing,
        axes: a.axes(),
        faults,
        unexpected_safe_states: a.unexpected_safe_states().to_vec(),
        harness_stall_count,
        machine_window_count,
        controller_window_count,
        harness_stalls,
        host_steal_ms,
        cpu_evidence: a.cpu_evidence(),
        judged_fraction: a.judged_fraction(),
        gates,
        memory: found.memory,
        processes: found.processes,
        loop_allocations: found.loop_allocations,
        rt: found.rt,
        trace: status,
        missing_periods,
        interval_log: folder
            .round_trip_hlog()
            .exists()
            .then(|| run_folder::names::ROUND_TRIP_HLOG.to_string()),
        plots,
        run_dir: dir.display().to_string(),
        scenario_source: scenario_source(cfg)?,
        io_errors,
    };
    Ok(write_report_files(dir, folder, report))
}

/// The run's hypervisor steal time (`host-steal.jsonl`): its intervals, for the analysis,
/// and their sum over the CPUs, ms (`None`: the run has no such file).
fn host_steal(folder: &RunFolder) -> Result<(Vec<run_folder::steal::StealInterval>, Option<f64>)> {
    let steal_path = folder.host_steal();
    let steal = run_folder::steal::read(&steal_path)?;
    let host_steal_ms = steal_path
        .exists()
        .then(|| steal.iter().map(|iv| iv.steal_ms.iter().sum::<f64>()).sum());
    Ok((steal, host_steal_ms))
}

/// Of the stall windows listed, how many the machine caused and how many the controller did.
fn window_counts(harness_stalls: &[super::analysis::HarnessStall]) -> (u64, u64) {
    let count_of = |who| {
        harness_stalls
            .iter()
            .filter(|h| h.attribution == who)
            .count() as u64
    };
    (
        count_of(super::analysis::Attribution::Machine),
        count_of(super::analysis::Attribution::Controller),
    )
}

/// Where the report's scenario came from: the run's own copy, or (a folder older than the
/// copy) the file as it is now.
fn scenario_source(cfg: &run_folder::RunConfig) -> Result<String> {
    Ok(match cfg.scenario()?.1 {
        true => format!("{} (the run's own resolved copy)", run_folder::names::SCENARIO),
        false => format!(
            "{} as it is now: the folder predates its own {} copy, so the report follows later edits of the file",
            cfg.scenario.display(),
            run_folder::names::SCENARIO
        ),
    })
}

/// Feeds the trace to the analysis (then finished); its status and the last period read. A
/// run stopped before its first period has no trace: nothing read, and the status says so.
fn read_trace(trace_path: &Path, a: &mut Analyzer) -> Result<(TraceStatus, Option<u64>)> {
    let mut last_k: Option<u64> = None;
    let status = if trace_path.exists() {
        super::trace::read(trace_path, |r| {
            last_k = Some(r.k);
            a.push(r);
            Ok(())
        })?
    } else {
        TraceStatus {
            file: trace_path.display().to_string(),
            truncated: true,
            error: Some(format!(
                "no {} in the run folder",
                run_folder::names::TRACE_MCAP
            )),
            ..TraceStatus::default()
        }
    };
    a.finish();
    Ok((status, last_k))
}

/// The gates of the record itself: the run went to its end, and every period is in the trace.
fn record_gates(plan: &RunPlan, periods: u64, missing_periods: u64) -> Vec<GateResult> {
    let mut b = GateBuilder::new(&plan.label, plan.seed);
    b.check(
        "the run went to its end (every period recorded)",
        Some(periods as f64),
        Some(plan.sample_count() as f64),
        None,
        periods >= plan.sample_count(),
    )
    .builtin();
    b.check(
        format!("every period is in the trace ({missing_periods} missing)"),
        Some(missing_periods as f64),
        None,
        Some(0.0),
        missing_periods == 0,
    )
    .builtin();
    b.finish()
}

/// What the run folder's other files say: the failures they record (in this order: the
/// trace ending early, forged messages, the orchestrator's stop, a process that died, the
/// loop's allocations) and the records the report shows as the files' JSON (null when
/// missing).
struct FolderRecords {
    failures: Vec<Failure>,
    memory: serde_json::Value,
    processes: serde_json::Value,
    loop_allocations: serde_json::Map<String, serde_json::Value>,
    rt: serde_json::Map<String, serde_json::Value>,
}

impl FolderRecords {
    fn read(folder: &RunFolder, status: &TraceStatus, last_k: Option<u64>) -> Result<Self> {
        let mut failures = Vec::new();
        if status.truncated {
            failures.push(Failure::TraceEndsEarly {
                last_k,
                records: status.records,
                error: status.error.clone().unwrap_or_default(),
            });
        }
        // Messages not from the run's processes (their MAC failed), as the bridge counted.
        if let Some((commands, samples)) =
            folder.bridge_report().get().and_then(|b| b.timing.forged())
        {
            failures.push(Failure::Forged { commands, samples });
        }
        // Why the orchestrator stopped the run, when it wrote it (Ctrl-C during start-up).
        if let Some(stop) = folder.stop().get() {
            failures.push(Failure::Stopped {
                reason: stop.reason,
            });
        }
        let processes = folder.processes().get();
        for p in processes
            .iter()
            .flatten()
            .filter(|p| !p.success && !p.stopped)
        {
            failures.push(Failure::ProcessDied {
                process: p.name.clone(),
                status: p.status.clone(),
            });
        }
        let mut loop_allocations = serde_json::Map::new();
        for name in LOOP_PROCESSES {
            if let Some(c) = folder.loop_allocations(name).get() {
                if c.allocations > 0 {
                    failures.push(Failure::LoopAllocated {
                        process: name.into(),
                        allocations: c.allocations,
                    });
                }
                loop_allocations.insert(name.into(), serde_json::to_value(c)?);
            }
        }
        let mut rt = serde_json::Map::new();
        for name in PROCESSES {
            if let Some(g) = folder.rt(name).get() {
                rt.insert(name.into(), serde_json::to_value(g)?);
            }
        }
        Ok(Self {
            failures,
            memory: folder
                .memory()
                .get()
                .map_or(Ok(serde_json::Value::Null), serde_json::to_value)?,
            processes: processes.map_or(Ok(serde_json::Value::Null), serde_json::to_value)?,
            loop_allocations,
            rt,
        })
    }
}

/// `builtin:LAW`, `library:PATH` or `command:CMD`.
fn controller_name(cfg: &run_folder::RunConfig, plan: &RunPlan) -> String {
    match &cfg.controller_build {
        None => format!("builtin:{}", plan.controller.name()),
        Some(run_folder::ControllerBuild::Library { path }) => {
            format!("library:{}", path.display())
        }
        Some(run_folder::ControllerBuild::Command { command }) => format!("command:{command}"),
    }
}

/// Writes `report.json` and the summary page; a write that failed (a full disk) is said in
/// the report, which then fails: the folder lacks what the verdict rests on.
fn write_report_files(dir: &Path, folder: &RunFolder, mut report: SoakReport) -> SoakReport {
    let written = serde_json::to_string_pretty(&report)
        .map_err(anyhow::Error::from)
        .and_then(|json| run_folder::write_atomic(&folder.soak_report(), json.as_bytes()))
        .and_then(|()| write_summary(dir, &report));
    if let Err(e) = written {
        report.io_errors.push(format!("{e:#}"));
    }
    if !report.io_errors.is_empty() {
        report.verdict = Verdict::Fail;
        report.failures.push(Failure::FolderNotWritten {
            errors: report.io_errors.clone(),
        });
    }
    report
}

/// The scenario's metric gates judged over the soak's judged periods: the second pass over
/// the trace (the first was the analysis's); none, and no second read, without such gates.
#[allow(clippy::type_complexity)]
fn metric_gates(
    a: &mut Analyzer,
    trace_path: &Path,
    s: &scenarios::Scenario,
    plan: &scenarios::plan::RunPlan,
) -> Result<(
    Vec<GateResult>,
    Option<std::collections::BTreeMap<scenarios::doc::Axis, crate::metrics::AxisMetrics>>,
)> {
    let Some(mut m) = a.metrics.take() else {
        return Ok((Vec::new(), None));
    };
    m.end_first_pass();
    if trace_path.exists() {
        super::trace::read(trace_path, |r| {
            m.second(&r);
            Ok(())
        })?;
    }
    Ok((m.gates(s, plan), Some(m.metrics())))
}

/// The soak's plots: the timeline of the faults and the stalls (one lane each, attributed),
/// then per axis its charts with the same spans shaded by kind and, on the tracking and
/// error charts, where a gate failed: the first judged period over the tracking bound, every
/// unexpected safe-state entry, and in the title the metric gates of the axis that failed.
fn write_plots(
    dir: &Path,
    a: &Analyzer,
    faults: &[faults::FaultEntry],
    stalls: &[super::analysis::HarnessStall],
    gates: &[GateResult],
) -> Result<Vec<String>> {
    let pdir = RunFolder::new(dir).plots();
    std::fs::create_dir_all(&pdir).with_context(|| format!("cannot create {}", pdir.display()))?;
    let spans = spans_of(a, faults, stalls);
    let safe_marks = safe_state_marks(a);
    let over_bound = a.first_over_bound();
    let png = plots::font_status().is_loaded();
    let mut out = vec![write_timeline_plot(
        dir,
        a,
        &spans,
        &safe_marks,
        &over_bound,
        png,
    )?];
    let marks = ChartMarks {
        spans: &spans,
        safe_marks: &safe_marks,
        over_bound: &over_bound,
        gates,
    };
    for (i, p) in a.plots.iter().enumerate() {
        out.push(write_chart_plot(dir, i, p, &marks, png)?);
    }
    out.push(write_latency_histogram(dir, a, png)?);
    Ok(out)
}

/// The spans the plots shade: the faults, and the stalls by who caused them (measured: see
/// `Attribution`).
fn spans_of(
    a: &Analyzer,
    faults: &[faults::FaultEntry],
    stalls: &[super::analysis::HarnessStall],
) -> Vec<plots::Span> {
    use super::analysis::Attribution;
    let mut spans: Vec<plots::Span> = faults
        .iter()
        .filter(|f| f.start_s < a.duration_s())
        .map(|f| plots::Span {
            start_s: f.start_s,
            end_s: f.end_s(),
            label: f.name(),
            kind: plots::SpanKind::Fault,
        })
        .collect();
    spans.extend(stalls.iter().map(|h| {
        let kind = match h.attribution {
            Attribution::Machine => plots::SpanKind::Machine,
            Attribution::Harness => plots::SpanKind::Harness,
            Attribution::Controller => plots::SpanKind::Controller,
        };
        plots::Span {
            start_s: h.start_s,
            // A window still open at the end of the run lasts to its end; a short one is
            // drawn 50 ms wide, so that it shows.
            end_s: h.end_s.unwrap_or(a.duration_s()).max(h.start_s + 0.05),
            label: kind.name().into(),
            kind,
        }
    }));
    spans
}

/// Where a gate failed on every chart: each unexpected safe-state entry.
fn safe_state_marks(a: &Analyzer) -> Vec<plots::Marker> {
    a.unexpected_safe_states()
        .iter()
        .map(|u| plots::Marker {
            x_s: u.t_s,
            label: format!("unexpected safe state {:.3} s", u.t_s),
        })
        .collect()
}

/// Where a gate of `axis` failed: its first judged period over its tracking bound (none when
/// every judged period was within it).
fn over_bound_marks(over_bound: &[Option<(f64, f64)>], axis: &str) -> Vec<plots::Marker> {
    let i = plant_emulator::Axis::NAMES
        .iter()
        .position(|n| *n == axis)
        .unwrap_or(0);
    over_bound[i]
        .map(|(t, b)| plots::Marker {
            x_s: t,
            label: format!("{axis} tracking error > {b} deg"),
        })
        .into_iter()
        .collect()
}

/// The metrics of the axis's failed scenario gates (`A pos_rms_deg <= 0.01 (pid, seed 0)`:
/// `pos_rms_deg`), for the chart's title: at most three named, the count of the rest.
fn failed_metric_gates(gates: &[GateResult], axis: &str) -> Option<String> {
    let failed: Vec<&str> = gates
        .iter()
        .filter(|g| g.fails_the_run() && g.gate_index.is_some())
        .filter_map(|g| {
            let mut words = g.name.split(' ');
            (words.next() == Some(axis)).then(|| words.next()).flatten()
        })
        .collect();
    match failed.len() {
        0 => None,
        1..=3 => Some(failed.join(", ")),
        n => Some(format!("{} and {} more", failed[..3].join(", "), n - 3)),
    }
}

/// The timeline of the faults and the stalls (one lane each), marked where a gate failed:
/// `plots/timeline.svg` (and `.png`); the SVG's path.
fn write_timeline_plot(
    dir: &Path,
    a: &Analyzer,
    spans: &[plots::Span],
    safe_marks: &[plots::Marker],
    over_bound: &[Option<(f64, f64)>],
    png: bool,
) -> Result<String> {
    let mut timeline_marks = safe_marks.to_vec();
    for axis in plant_emulator::Axis::NAMES {
        timeline_marks.extend(over_bound_marks(over_bound, axis));
    }
    let timeline = plots::Timeline {
        title: "Faults and stalls (by who caused them); red: where a gate failed".into(),
        duration_s: a.duration_s(),
        lanes: plots::Timeline::lanes_of(spans),
        markers: timeline_marks,
    };
    let svg = "plots/timeline.svg".to_string();
    plots::write_timeline(&dir.join(&svg), &timeline)?;
    if png {
        plots::write_timeline(&dir.join("plots/timeline.png"), &timeline)?;
    }
    Ok(svg)
}

/// What an axis's charts are drawn with besides their data: the spans shaded, and where
/// gates failed (the safe-state entries, the first period over the bound, the failed gates).
struct ChartMarks<'a> {
    spans: &'a [plots::Span],
    safe_marks: &'a [plots::Marker],
    over_bound: &'a [Option<(f64, f64)>],
    gates: &'a [GateResult],
}

/// Chart `i` of the analysis, `plots/NN-<title>.svg` (and `.png`): its spans shaded and, on
/// the tracking and error charts, marked where its axis's gates failed, those failed metric
/// gates in its title; the SVG's path.
fn write_chart_plot(
    dir: &Path,
    i: usize,
    p: &super::analysis::PlotData,
    marks: &ChartMarks<'_>,
    png: bool,
) -> Result<String> {
    let axis = p.title.split(':').next().unwrap_or("");
    let judged = matches!(p.name, "tracking" | "error");
    let (title, markers) = if judged {
        let mut m = marks.safe_marks.to_vec();
        m.extend(over_bound_marks(marks.over_bound, axis));
        let title = match failed_metric_gates(marks.gates, axis) {
            None => p.title.clone(),
            Some(f) => format!("{} (gates failed: {f})", p.title),
        };
        (title, m)
    } else {
        (p.title.clone(), Vec::new())
    };
    let chart = plots::Chart {
        title,
        x_label: "t, s".into(),
        y_label: p.y_label.clone(),
        series: p
            .series
            .iter()
            .map(|(n, d)| plots::Series {
                name: n.clone(),
                points: d.points(),
            })
            .collect(),
        spans: marks.spans.to_vec(),
        hlines: p.hlines.clone(),
        log_y: p.log_y,
        markers,
    };
    let stem = format!("{:02}-{}", i, slug(&p.title));
    let svg = PathBuf::from(format!("plots/{stem}.svg"));
    plots::write_chart(&dir.join(&svg), &chart)?;
    if png {
        let f = PathBuf::from(format!("plots/{stem}.png"));
        plots::write_chart(&dir.join(&f), &chart)?;
    }
    Ok(svg.display().to_string())
}

/// The latency histogram, from the HdrHistogram of the whole run:
/// `plots/latency-histogram.svg` (and `.png`); the SVG's path.
fn write_latency_histogram(dir: &Path, a: &Analyzer, png: bool) -> Result<String> {
    let h = a.round_trip_histogram().histogram();
    let buckets: Vec<(f64, f64, u64)> = h
        .iter_log(1_000, 1.25)
        .filter(|v| v.count_since_last_iteration() > 0)
        .map(|v| {
            let hi = v.value_iterated_to() as f64 * 1e-3;
            (hi / 1.25, hi, v.count_since_last_iteration())
        })
        .collect();
    let hist = plots::Histogram {
        title: "Round trip (sample sent -> command received)".into(),
        x_label: "us".into(),
        buckets,
        log_y: true,
    };
    let svg = "plots/latency-histogram.svg".to_string();
    plots::write_histogram(&dir.join(&svg), &hist)?;
    if png {
        plots::write_histogram(&dir.join("plots/latency-histogram.png"), &hist)?;
    }
    Ok(svg)
}

fn slug(s: &str) -> String {
    let mut o = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            o.push(c.to_ascii_lowercase());
        } else if !o.ends_with('-') {
            o.push('-');
        }
    }
    o.trim_matches('-').to_string()
}
