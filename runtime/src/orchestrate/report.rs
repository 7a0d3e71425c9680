//! The report of `hil run`: each run's entry, assembled from the files its processes left in
//! the run folder, and the whole report with its gates and its verdict.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use serde::Serialize;

use super::processes::{stop_started, Proc};
use super::watch::Watched;
use super::{ProcessExit, RunOptions};
use crate::monitor::{BridgeReport, Timing};
use crate::RunConfig;
use analysis::report::{evaluate_gates, gate_failures, judge, GateBuilder, GateResult, RunReport};
use analysis::verdict::{Failure, Verdict};
use run_folder::{StopRecord, LOOP_PROCESSES, PROCESSES};

/// One run of `hil run` in the report.
#[derive(Debug, Clone, Serialize)]
pub struct RtRunReport {
    #[serde(flatten)]
    pub run: RunReport,
    pub timing: Option<Timing>,
    /// The plant's own view of the timing (independent of the bridge).
    pub plant_timing: Option<serde_json::Value>,
    /// The real-time settings of each process, as granted.
    pub rt: serde_json::Map<String, serde_json::Value>,
    pub processes: Vec<ProcessExit>,
    /// CPU time of each process.
    pub cpu: serde_json::Map<String, serde_json::Value>,
    /// Allocations in the plant's and the controller's real-time loops (must be 0).
    pub loop_allocations: serde_json::Map<String, serde_json::Value>,
    pub complete: bool,
    pub interrupted: bool,
    /// Why the run stopped before its end when the usual reasons do not say it (`interrupted
    /// during start-up`); `null` otherwise.
    pub stop_reason: Option<String>,
    /// Files of the run folder that could not be written (a full disk), with the cause;
    /// empty normally.
    pub io_errors: Vec<String>,
    /// Where the trace on disk stops when the run folder could not be written; `null`
    /// otherwise.
    pub trace_stopped: Option<TraceStop>,
    pub run_dir: String,
    /// The run's configuration, when its folder could not be written (there is no `run.json`
    /// to read it back from): what a soak's report is then built from. Not in the report.
    #[serde(skip)]
    pub unwritten_config: Option<Box<RunConfig>>,
}

/// Where the trace of a run whose folder could not be written stops.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TraceStop {
    /// The period of the last whole record on disk (`null`: none).
    pub last_k: Option<u64>,
    /// Whole records on disk.
    pub records: u64,
    /// The cause (`No space left on device (os error 28)`).
    pub reason: String,
}

/// The last whole record of a run's trace on disk: its period k and the count of whole
/// records (`trace.csv`: whole lines after the header; `trace.mcap`: whole chunks).
fn trace_end(cfg: &RunConfig) -> Option<(u64, u64)> {
    if cfg.soak {
        let mut last = None;
        let st = analysis::soak::trace::read(&cfg.folder().trace_mcap(), |r| {
            last = Some(r.k);
            Ok(())
        })
        .ok()?;
        return Some((last?, st.records));
    }
    // Streamed, line by line: only whole lines (ending in a newline) count, and memory does
    // not grow with the trace.
    use std::io::BufRead;
    let mut r = std::io::BufReader::new(std::fs::File::open(cfg.folder().trace_csv()).ok()?);
    let mut line = Vec::new();
    let mut whole_line = |r: &mut std::io::BufReader<std::fs::File>| -> Option<String> {
        line.clear();
        r.read_until(b'\n', &mut line).ok()?;
        (line.last() == Some(&b'\n')).then(|| String::from_utf8_lossy(&line).trim_end().to_string())
    };
    let header = whole_line(&mut r)?;
    let col = header.split(',').position(|c| c == "k")?;
    let mut n = 0u64;
    let mut last = None;
    while let Some(l) = whole_line(&mut r) {
        if l.is_empty() {
            continue;
        }
        n += 1;
        last = Some(l);
    }
    Some((last?.split(',').nth(col)?.parse().ok()?, n))
}

/// The whole report of `hil run`.
#[derive(Debug, Clone, Serialize)]
pub struct RtReport {
    /// `run` (real time) or `lockstep`.
    pub mode: &'static str,
    /// `iceoryx2`, `can:vcan0`, `canfd:vcan0`.
    pub link: String,
    pub scenario: String,
    pub file: String,
    pub verdict: Verdict,
    /// Why the verdict failed, for people.
    pub failures: Vec<Failure>,
    /// The timing of the run (of the first run when there are several; each run has its own).
    pub timing: Option<Timing>,
    pub runs: Vec<RtRunReport>,
    pub gates: Vec<GateResult>,
    /// With `--retry-inconclusive N`: every attempt, in order (this report is the last's);
    /// absent without retries.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub attempts: Vec<analysis::verdict::Attempt>,
    /// The controller build the runs ran (`--controller-lib`, `--controller-cmd`): its path
    /// and SHA-256; absent for the built-in laws.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_build: Option<run_folder::BuildIdentity>,
}

/// Why a run interrupted before its plant started stopped (in `failures` and `stop_reason`).
pub const STARTUP_INTERRUPTED: &str = "interrupted during start-up";

/// A run's metrics entry with nothing measured (no bridge report).
fn unmeasured(plan: &scenarios::plan::RunPlan) -> RunReport {
    RunReport::of_plan(plan, None, Default::default())
}

/// The report of a run interrupted before its loop started: the started processes stopped,
/// nothing measured.
pub(super) fn startup_interrupted(cfg: &RunConfig, mut procs: Vec<Proc>) -> Result<RtRunReport> {
    stop_started(&mut procs);
    let processes: Vec<ProcessExit> = procs.iter().map(|p| p.result()).collect();
    let folder = cfg.folder();
    folder.processes().write(&processes)?;
    folder.stop().write(&StopRecord {
        reason: STARTUP_INTERRUPTED.into(),
    })?;
    let (_, plan) = cfg.plan()?;
    Ok(RtRunReport {
        run: unmeasured(&plan),
        timing: None,
        plant_timing: None,
        rt: Default::default(),
        processes,
        cpu: Default::default(),
        loop_allocations: Default::default(),
        complete: false,
        interrupted: true,
        stop_reason: Some(STARTUP_INTERRUPTED.into()),
        io_errors: Vec::new(),
        trace_stopped: None,
        run_dir: cfg.run_dir.display().to_string(),
        unwritten_config: None,
    })
}

/// The entry of a run that could not start because its folder could not be written (a full
/// disk, a read-only `--out`): nothing ran, nothing was measured (every metric missing, never
/// zero), and the cause is the run's stop reason and its I/O error, so that the `--json` and
/// `--junit` reports (written elsewhere) say why.
pub(super) fn not_started(cfg: &RunConfig, error: &anyhow::Error) -> Result<RtRunReport> {
    let (_, plan) = cfg.plan()?;
    let why = format!("{error:#}");
    Ok(RtRunReport {
        run: unmeasured(&plan),
        timing: None,
        plant_timing: None,
        rt: Default::default(),
        processes: Vec::new(),
        cpu: Default::default(),
        loop_allocations: Default::default(),
        complete: false,
        interrupted: false,
        stop_reason: Some(format!("{NOT_STARTED}: {why}")),
        io_errors: vec![why],
        trace_stopped: None,
        run_dir: cfg.run_dir.display().to_string(),
        unwritten_config: Some(Box::new(cfg.clone())),
    })
}

/// The stop reason of a run whose folder could not be written.
pub const NOT_STARTED: &str = "not started: the run folder could not be written";

/// A run's entry in the report, from the files its processes left in the run folder: the
/// bridge's report (the metrics and the timing), each process's real-time settings, CPU time
/// and loop allocations, and what could not be written.
pub(super) fn run_report(
    cfg: &RunConfig,
    watched: Watched,
    stop: &AtomicBool,
) -> Result<RtRunReport> {
    let Watched {
        plan,
        processes,
        io_errors,
    } = watched;
    let folder = cfg.folder();

    // The report shows each file as its JSON (the keys in the order the report has always
    // had them).
    let rt = json_map(PROCESSES.map(|n| (n, folder.rt(n).get())));
    let cpu = json_map(PROCESSES.map(|n| (n, folder.cpu(n).get())));
    let loop_allocations = json_map(LOOP_PROCESSES.map(|n| (n, folder.loop_allocations(n).get())));
    let bridge_report: Option<BridgeReport> = folder.bridge_report().get();
    let (mut run, timing, complete, aborted) = match bridge_report {
        Some(b) => (
            serde_json::from_value::<RunReport>(b.run).context("bridge-report.json: run")?,
            Some(b.timing),
            b.complete,
            b.aborted,
        ),
        None => (
            unmeasured(&plan),
            None,
            // Without a bridge there is no report to miss: the plant's exit says it all.
            !cfg.with_bridge && processes.iter().all(|p| p.success),
            cfg.with_bridge,
        ),
    };
    // The controller's own record of a build's contract (the bridge never sees it).
    run.build_contract = folder.controller_build().get();
    let trace_end = (!io_errors.is_empty()).then(|| trace_end(cfg)).flatten();
    Ok(RtRunReport {
        io_errors: io_errors.iter().map(|e| format!("{e:#}")).collect(),
        trace_stopped: io_errors.first().map(|e| TraceStop {
            last_k: trace_end.map(|t| t.0),
            records: trace_end.map_or(0, |t| t.1),
            reason: e.root_cause().to_string(),
        }),
        run,
        timing,
        plant_timing: folder
            .plant_timing()
            .get()
            .and_then(|t| serde_json::to_value(t).ok()),
        rt,
        processes,
        cpu,
        loop_allocations,
        complete,
        interrupted: aborted || stop.load(Ordering::Relaxed),
        stop_reason: None,
        run_dir: cfg.run_dir.display().to_string(),
        unwritten_config: None,
    })
}

/// The files of some processes as a JSON object keyed by process, those missing left out.
fn json_map<T: Serialize, const N: usize>(
    files: [(&str, Option<T>); N],
) -> serde_json::Map<String, serde_json::Value> {
    files
        .into_iter()
        .filter_map(|(n, v)| Some((n.to_string(), serde_json::to_value(v?).ok()?)))
        .collect()
}

/// The whole report of `hil run` from its runs: the scenario's gates and timing gates, and
/// the failures that make the verdict.
pub(super) fn rt_report(
    o: &RunOptions,
    s: &scenarios::Scenario,
    runs: Vec<RtRunReport>,
) -> Result<RtReport> {
    let run_reports: Vec<RunReport> = runs.iter().map(|r| r.run.clone()).collect();
    let mut gates = evaluate_gates(&s.gates, &run_reports);
    let mut failures = Vec::new();
    for r in &runs {
        failures.extend(
            run_failures(o, &s.timing_gates, r, &mut gates)
                .into_iter()
                .map(|f| Failure::of_run(&r.run.label, f)),
        );
    }
    failures.splice(0..0, gate_failures(&gates));
    Ok(RtReport {
        mode: if o.lockstep { "lockstep" } else { "run" },
        link: o.link.name(),
        scenario: s.name.clone(),
        file: o.scenario.display().to_string(),
        verdict: judge(&gates, &failures),
        attempts: Vec::new(),
        failures,
        timing: runs.first().and_then(|r| r.timing.clone()),
        runs,
        gates,
        controller_build: o.controller_build_id.clone(),
    })
}

/// One run's failures (its timing gates appended to `gates`): a controller build's, a
/// process that died, the link's losses, a loop that allocated, a trace that stopped, an
/// early stop.
fn run_failures(
    o: &RunOptions,
    g: &scenarios::doc::TimingGates,
    r: &RtRunReport,
    gates: &mut Vec<GateResult>,
) -> Vec<Failure> {
    let mut failures = Vec::new();
    let mut of_run = |f: Failure| failures.push(f);
    // A build's failed step first: it is why its process died.
    if let Some(b) = &r.run.build_contract {
        for f in analysis::verdict::build_failures(b) {
            of_run(f);
        }
    }
    for p in r.processes.iter().filter(|p| !p.success && !p.stopped) {
        of_run(Failure::ProcessDied {
            process: p.name.clone(),
            status: p.status.clone(),
        });
    }
    if let Some(t) = &r.timing {
        timing_gates(g, r, t, gates);
        // The link's own losses: beyond what the scenario's link faults dropped and
        // duplicated on purpose (those are the faults' effects, judged by their gates).
        let lost = t.lost_samples.saturating_sub(t.injected_sample_drops);
        let duplicated = t
            .duplicate_samples
            .saturating_sub(t.injected_sample_duplicates);
        if lost > 0 || duplicated > 0 {
            of_run(Failure::LinkLoss { lost, duplicated });
        }
        if let Some((commands, samples)) = t.forged() {
            of_run(Failure::Forged { commands, samples });
        }
    }
    for (name, v) in &r.loop_allocations {
        let n = serde_json::from_value::<run_folder::LoopAllocationCounts>(v.clone())
            .map_or(0, |c| c.allocations);
        if n > 0 {
            of_run(Failure::LoopAllocated {
                process: name.clone(),
                allocations: n,
            });
        }
    }
    if let Some(t) = &r.trace_stopped {
        of_run(Failure::TraceStopped {
            last_k: t.last_k,
            reason: t.reason.clone(),
            records: t.records,
            io_errors: r.io_errors.clone(),
        });
    }
    if let Some(why) = &r.stop_reason {
        of_run(Failure::Stopped {
            reason: why.clone(),
        });
    } else if !o.with_bridge {
        // No bridge, no trace: only the plant's timing is reported.
    } else if r.interrupted {
        of_run(Failure::Interrupted);
    } else if !r.complete {
        of_run(Failure::Incomplete);
    }
    failures
}

/// The scenario's timing gates, and the safe-state rule, on one run; appended to `gates`.
/// What the noise canary measured of a run's deadline misses: whether it ran, and how many
/// misses it did not put in one of the stalls it saw (unexplained, or beyond its bounded list).
/// A miss gate of `hil run` that failed only on the machine's misses is the machine's evidence
/// (the verdict inconclusive), never the controller's failure; without the canary, or when a
/// process of the loop died (the death is the measured cause), nothing is the machine's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct MachineShare {
    measured: bool,
    not_machine: u64,
}

impl MachineShare {
    fn of(n: &run_folder::NoiseAttribution, a_process_died: bool) -> Self {
        Self {
            measured: n.canary.is_some() && !a_process_died,
            not_machine: n.misses_unexplained + n.unattributed,
        }
    }

    /// Every miss was the machine's.
    fn all(self) -> bool {
        self.measured && self.not_machine == 0
    }

    /// The misses that were not the machine's are at most `max`.
    fn within(self, max: u64) -> bool {
        self.measured && self.not_machine <= max
    }

    /// A round-trip p99 over `max_us` that the canary explains: the round trips over the
    /// bound in stalls it measured (explained, over), when without them at most 1 % of the
    /// `count` round trips are over (the rest's p99 is within the bound). `None` when it
    /// does not, or nothing was measured (no canary, a process died, a bridge report without
    /// the counts, or counted against another bound).
    fn round_trips(
        self,
        n: &run_folder::NoiseAttribution,
        max_us: f64,
        count: u64,
    ) -> Option<(u64, u64)> {
        let over = n.round_trips_over_bound?;
        let explained = n.round_trips_over_explained?.min(over);
        let rest = (over - explained, count.saturating_sub(explained));
        let same_bound = n.round_trip_bound_us == Some(max_us);
        (self.measured && same_bound && explained > 0 && rest.1 > 0 && rest.0 * 100 <= rest.1)
            .then_some((explained, over))
    }
}

fn timing_gates(
    g: &scenarios::doc::TimingGates,
    r: &RtRunReport,
    t: &Timing,
    out: &mut Vec<GateResult>,
) {
    let run = &r.run;
    let mut b = GateBuilder::new(&run.label, run.seed).naming_the_run();
    let noise = &t.machine_noise;
    // A process of the loop that died is the measured cause of the misses after it: the
    // canary's stalls (a busy machine) do not explain them away.
    let died = r.processes.iter().any(|p| !p.success && !p.stopped);
    let share = MachineShare::of(noise, died);
    let note = |what: &str| {
        format!(
            "machine evidence: {what}; {} of {} deadline misses fell in stalls the noise canary measured",
            noise.misses_explained, t.deadline_misses
        )
    };
    if g.expect_safe_state {
        b.safe_state_expected(t.safe_state_entries);
    } else {
        b.safe_state_never(t.safe_state_entries);
        if share.all() && t.safe_state_entries > 0 {
            b.machine_evidence(note("every miss before the safe state was the machine's"));
        }
    }
    if let Some(m) = g.max_consecutive_misses {
        b.consecutive_misses(m, t.max_consecutive_misses, "");
        if share.all() && t.max_consecutive_misses > m {
            b.machine_evidence(note("every miss was the machine's"));
        }
    }
    if let Some(m) = g.max_deadline_misses {
        b.deadline_misses(m, t.deadline_misses);
        if t.deadline_misses > m && share.within(m) {
            b.machine_evidence(note("the misses not explained are within the bound"));
        }
    }
    if let Some(m) = g.max_round_trip_p99_us {
        b.round_trip_p99(m, t.round_trip_us.p99);
        let count = t.round_trip_us.count;
        if let Some((explained, over)) = t
            .round_trip_us
            .p99
            .filter(|p| *p > m)
            .and_then(|_| share.round_trips(noise, m, count))
        {
            b.machine_evidence(format!(
                "machine evidence: {explained} of the {over} round trips over {m} us fell in \
                 stalls the noise canary measured; without them at most 1 % of the {count} are \
                 over: the rest's p99 is within the bound"
            ));
        }
    }
    out.extend(b.finish());
}

#[cfg(test)]
mod tests {
    use super::MachineShare;
    use run_folder::NoiseAttribution;

    fn noise(
        canary: bool,
        explained: u64,
        unexplained: u64,
        unattributed: u64,
    ) -> NoiseAttribution {
        NoiseAttribution {
            canary: canary.then(|| serde_json::json!({ "gaps": 3 })),
            recovery_window_ms: 5.0,
            misses_explained: explained,
            misses_unexplained: unexplained,
            overruns_explained: 0,
            overruns_unexplained: 0,
            unattributed,
            round_trip_bound_us: None,
            round_trips_over_bound: None,
            round_trips_over_explained: None,
        }
    }

    #[test]
    fn round_trips_over_the_p99_bound_the_canary_explained_are_the_machines() {
        let with = |over, explained| NoiseAttribution {
            round_trip_bound_us: Some(450.0),
            round_trips_over_bound: Some(over),
            round_trips_over_explained: Some(explained),
            ..noise(true, 0, 0, 0)
        };
        let share = MachineShare::of(&noise(true, 0, 0, 0), false);
        // 200 of 10,000 over (p99 over the bound): 150 explained leave 50, 0.5 %: the machine's.
        assert_eq!(
            share.round_trips(&with(200, 150), 450.0, 10_000),
            Some((150, 200))
        );
        // 80 explained leave 120, 1.2 %: not explained away.
        assert_eq!(share.round_trips(&with(200, 80), 450.0, 10_000), None);
        // Counted against another bound, or without the canary, or a process died: nothing.
        assert_eq!(share.round_trips(&with(200, 150), 300.0, 10_000), None);
        let unmeasured = MachineShare::of(&noise(false, 0, 0, 0), false);
        assert_eq!(unmeasured.round_trips(&with(200, 150), 450.0, 10_000), None);
        let died = MachineShare::of(&noise(true, 0, 0, 0), true);
        assert_eq!(died.round_trips(&with(200, 150), 450.0, 10_000), None);
        // A bridge report without the counts: nothing.
        assert_eq!(
            share.round_trips(&noise(true, 0, 0, 0), 450.0, 10_000),
            None
        );
    }

    #[test]
    fn only_misses_the_canary_measured_are_the_machines() {
        let all = MachineShare::of(&noise(true, 40, 0, 0), false);
        assert!(all.all() && all.within(0));
        let some = MachineShare::of(&noise(true, 40, 3, 0), false);
        assert!(!some.all());
        assert!(some.within(3) && !some.within(2));
        // Misses beyond the canary's list were not attributed: not the machine's.
        let dropped = MachineShare::of(&noise(true, 40, 0, 1), false);
        assert!(!dropped.all() && !dropped.within(0));
        // No canary, no evidence: nothing is the machine's.
        let blind = MachineShare::of(&noise(false, 0, 0, 0), false);
        assert!(!blind.all() && !blind.within(100));
        // A process of the loop died: its death, not the machine, caused the misses, even
        // where the canary measured stalls over every one (a busy machine).
        let died = MachineShare::of(&noise(true, 40, 0, 0), true);
        assert!(!died.all() && !died.within(100));
    }
}
