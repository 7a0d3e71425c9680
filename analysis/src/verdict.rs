//! The verdict of a command and the failures that make it fail, as types: the reports
//! (`hil sim`, `hil run`, `hil soak`, `hil report`) hold these and render them to the strings
//! they have always printed and written (`"pass"`, `"gate failed: ..."`), so nothing reads a
//! failure's kind back from its text.
//!
//! Four verdicts a report can hold (`crate::report::judge` decides which):
//! `pass` (0: at least one gate of the scenario judged the run, and nothing failed), `fail`
//! (1: a gate or the run failed), `inconclusive` (3: nothing failed but a gate over a window
//! the machine caused, a harness stall, so the run says nothing of the controller) and
//! `not_judged` (0, or 1 with `--require-gates`: nothing failed, and no gate of the scenario
//! judged anything). `error` (2) is never in a report.

use serde::{Serialize, Serializer};

/// What a command concluded; its exit code is the process's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    /// Every gate passed and nothing else failed: exit 0.
    Pass,
    /// A gate or the run failed: exit 1.
    Fail,
    /// Nothing failed but a gate over a window the machine caused (a harness stall the loop
    /// did not recover from in time, more stalls than allowed): exit 3. Rerun it
    /// (`--retry-inconclusive N`).
    Inconclusive,
    /// Nothing failed and no gate of the scenario judged the run (it has none, or none that
    /// applied): exit 0, or 1 with `--require-gates`.
    NotJudged,
    /// The command could not conclude (bad input, I/O, a process that could not start):
    /// exit 2. No report holds it: the error is printed instead.
    Error,
}

impl Verdict {
    /// `Pass` when `failures` is empty, else `Fail`.
    pub fn of(failures: &[Failure]) -> Self {
        Self::from_passed(failures.is_empty())
    }

    pub fn from_passed(passed: bool) -> Self {
        if passed {
            Verdict::Pass
        } else {
            Verdict::Fail
        }
    }

    /// Exactly `Pass` (a `NotJudged` run did not pass anything).
    pub fn passed(self) -> bool {
        self == Verdict::Pass
    }

    /// The process's exit code: 0 pass (and not judged), 1 the verdict failed, 2 an error,
    /// 3 inconclusive.
    pub fn exit_code(self) -> u8 {
        match self {
            Verdict::Pass | Verdict::NotJudged => 0,
            Verdict::Fail => 1,
            Verdict::Error => 2,
            Verdict::Inconclusive => 3,
        }
    }

    /// As in the reports' `verdict` key: `pass`, `fail`, `inconclusive`, `not_judged`
    /// (`error`).
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::Error => "error",
            Verdict::Inconclusive => "inconclusive",
            Verdict::NotJudged => "not_judged",
        }
    }

    /// As on the verdict line: `PASS`, `FAIL`, `INCONCLUSIVE`, `NOT JUDGED (no gates)`
    /// (`ERROR`).
    pub fn upper(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::Error => "ERROR",
            Verdict::Inconclusive => "INCONCLUSIVE",
            Verdict::NotJudged => "NOT JUDGED (no gates)",
        }
    }

    /// The verdict under `--require-gates`: `NotJudged` fails (the failure it adds is
    /// [`Failure::NoGates`]); any other verdict stands.
    pub fn requiring_gates(self, require: bool) -> Self {
        match (self, require) {
            (Verdict::NotJudged, true) => Verdict::Fail,
            (v, _) => v,
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for Verdict {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl PartialEq<&str> for Verdict {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// Why a verdict failed: each kind of failure the harness reports, with what it says. Its
/// text (`Display`, and the reports' `failures` strings) is the one the harness has always
/// printed.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    /// A gate (of the scenario, a timing gate, a soak gate) failed: `gate failed: <name>`.
    GateFailed { gate: String },
    /// A failure of one run of a `hil run` (of several): `<label>: <failure>`.
    OfRun { run: String, failure: Box<Failure> },
    /// A process of the run died (not stopped by the orchestrator, not killed by a fault).
    ProcessDied { process: String, status: String },
    /// Samples lost and duplicated on the link.
    LinkLoss { lost: u64, duplicated: u64 },
    /// Messages on the run's services that were not from its processes (their keyed MAC was
    /// not the run's): refused, never used; someone else published into the loop.
    Forged { commands: u64, samples: u64 },
    /// A real-time loop allocated.
    LoopAllocated { process: String, allocations: u64 },
    /// The run folder could not be written and the trace on disk stops here.
    TraceStopped {
        last_k: Option<u64>,
        reason: String,
        records: u64,
        io_errors: Vec<String>,
    },
    /// The orchestrator stopped the run, for this reason (`interrupted during start-up`).
    Stopped { reason: String },
    /// Interrupted (Ctrl-C, a process died) before its end.
    Interrupted,
    /// No record of the run's last period.
    Incomplete,
    /// The soak's trace ends early (a crash, a truncated file).
    TraceEndsEarly {
        last_k: Option<u64>,
        records: u64,
        error: String,
    },
    /// Files of the run folder could not be written (a full disk).
    FolderNotWritten { errors: Vec<String> },
    /// `--require-gates` and no gate of the scenario judged the run.
    NoGates,
    /// A step of the controller build failed (an error code, a non-finite command): the
    /// axis, the sample k and the cause.
    ControllerStep { axis: String, k: u64, cause: String },
    /// The controller build allocated inside its steps (C `malloc` and friends).
    BuildAllocated { allocations: u64, steps: u64 },
    /// Periods whose controller-build steps took longer than the deadline.
    BuildOverDeadline {
        steps: u64,
        max_us: f64,
        deadline_us: f64,
    },
    /// Periods during which the controller build blocked inside its steps (its thread gave
    /// up the CPU of its own accord), the longest in wall time.
    BuildBlocked {
        steps: u64,
        wall_max_us: Option<f64>,
    },
}

/// The failures a controller build's contract over a run shows: its failed step, its
/// allocations in the steps, its steps over the deadline, its blocked steps (each fails the
/// run).
pub fn build_failures(b: &run_folder::BuildContract) -> Vec<Failure> {
    let mut out = Vec::new();
    if let Some(f) = &b.failure {
        out.push(Failure::ControllerStep {
            axis: f.axis.clone(),
            k: f.k,
            cause: f.cause.clone(),
        });
    }
    if let Some(n) = b.step_allocations.filter(|n| *n > 0) {
        out.push(Failure::BuildAllocated {
            allocations: n,
            steps: b.steps,
        });
    }
    if b.steps_over_deadline > 0 {
        out.push(Failure::BuildOverDeadline {
            steps: b.steps_over_deadline,
            max_us: b.step_max_us,
            deadline_us: b.deadline_us,
        });
    }
    if b.steps_blocked > 0 {
        out.push(Failure::BuildBlocked {
            steps: b.steps_blocked,
            wall_max_us: b.step_blocked_wall_max_us,
        });
    }
    out
}

impl Failure {
    /// This failure, of the run labelled `run`.
    pub fn of_run(run: &str, failure: Failure) -> Self {
        Failure::OfRun {
            run: run.to_string(),
            failure: Box::new(failure),
        }
    }

    /// The failure itself, without the run it belongs to.
    pub fn kind(&self) -> &Failure {
        match self {
            Failure::OfRun { failure, .. } => failure.kind(),
            f => f,
        }
    }

    /// A failed gate (JUnit shows gates as their own cases).
    pub fn is_gate(&self) -> bool {
        matches!(self.kind(), Failure::GateFailed { .. })
    }
}

fn k_or_dash(k: Option<u64>) -> String {
    k.map_or("-".into(), |k| k.to_string())
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::GateFailed { gate } => write!(f, "gate failed: {gate}"),
            Failure::OfRun { run, failure } => write!(f, "{run}: {failure}"),
            Failure::ProcessDied { process, status } => {
                write!(f, "the {process} process died: {status}")
            }
            Failure::LinkLoss { lost, duplicated } => {
                write!(
                    f,
                    "{lost} samples lost and {duplicated} duplicated on the link"
                )
            }
            Failure::Forged { commands, samples } => write!(
                f,
                "{commands} commands and {samples} samples on the run's services were not from \
                 its processes (their keyed MAC was not the run's): refused, never used"
            ),
            Failure::LoopAllocated {
                process,
                allocations,
            } => write!(
                f,
                "the {process} allocated {allocations} times in its real-time loop"
            ),
            Failure::TraceStopped {
                last_k,
                reason,
                records,
                io_errors,
            } => write!(
                f,
                "trace stopped at k = {}: {reason} ({records} whole records on disk; {})",
                k_or_dash(*last_k),
                io_errors.join("; ")
            ),
            Failure::Stopped { reason } => f.write_str(reason),
            Failure::Interrupted => f.write_str("interrupted before its end"),
            Failure::Incomplete => f.write_str("incomplete (no record of its last period)"),
            Failure::TraceEndsEarly {
                last_k,
                records,
                error,
            } => write!(
                f,
                "the trace ends early at k = {} ({records} periods read): {error}",
                k_or_dash(*last_k)
            ),
            Failure::FolderNotWritten { errors } => {
                write!(
                    f,
                    "the run folder could not be written: {}",
                    errors.join("; ")
                )
            }
            Failure::NoGates => {
                f.write_str("no gate of the scenario judged the run (--require-gates)")
            }
            Failure::ControllerStep { .. }
            | Failure::BuildAllocated { .. }
            | Failure::BuildOverDeadline { .. }
            | Failure::BuildBlocked { .. } => self.fmt_build(f),
        }
    }
}

impl Failure {
    /// The text of a failure of the controller build's contract (its failed step, its
    /// allocations, its steps over the deadline, its blocked steps); any other failure's is
    /// its `Display` text.
    fn fmt_build(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::ControllerStep { axis, k, cause } => write!(
                f,
                "the controller build failed at k = {k} on axis {axis}: {cause}"
            ),
            Failure::BuildAllocated { allocations, steps } => write!(
                f,
                "the controller build allocated {allocations} times in its steps ({steps} steps; a step must not allocate)"
            ),
            Failure::BuildOverDeadline {
                steps,
                max_us,
                deadline_us,
            } => write!(
                f,
                "{steps} periods of the controller build's steps took longer than the {deadline_us} us deadline (longest {max_us} us)"
            ),
            Failure::BuildBlocked { steps, wall_max_us } => write!(
                f,
                "the controller build blocked inside its steps in {steps} period{} (a sleep, I/O or a lock: its thread gave up the CPU; the longest such period took {} us of wall time; a step must not block)",
                if *steps == 1 { "" } else { "s" },
                wall_max_us.map_or("-".to_string(), |us| format!("{us:.0}"))
            ),
            other => std::fmt::Display::fmt(other, f),
        }
    }
}

/// As a string: the reports' `failures` are the failures' texts.
impl Serialize for Failure {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// One attempt of a command retried while its verdict was inconclusive
/// (`--retry-inconclusive N`): the reports list every attempt under `attempts`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attempt {
    /// 1 for the first run, 2 for the first retry, ...
    pub attempt: u32,
    pub verdict: Verdict,
    pub failures: Vec<Failure>,
    /// The gates of machine evidence that failed (what made it inconclusive), by name.
    pub inconclusive_gates: Vec<String>,
    /// The run folders of the attempt.
    pub run_dirs: Vec<String>,
}

/// The texts of the failures that are not gates (JUnit's extra cases).
pub fn non_gate_texts(failures: &[Failure]) -> Vec<String> {
    failures
        .iter()
        .filter(|f| !f.is_gate())
        .map(|f| f.to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdict_exit_codes_and_texts() {
        assert_eq!(Verdict::Pass.exit_code(), 0);
        assert_eq!(Verdict::Fail.exit_code(), 1);
        assert_eq!(Verdict::Error.exit_code(), 2);
        assert_eq!(Verdict::Inconclusive.exit_code(), 3);
        assert_eq!(Verdict::NotJudged.exit_code(), 0);
        assert_eq!(Verdict::NotJudged.requiring_gates(true).exit_code(), 1);
        assert_eq!(Verdict::Pass.requiring_gates(true), Verdict::Pass);
        assert_eq!(
            Verdict::Inconclusive.requiring_gates(true),
            Verdict::Inconclusive
        );
        assert!(!Verdict::NotJudged.passed());
        assert_eq!(
            serde_json::to_string(&Verdict::NotJudged).unwrap(),
            "\"not_judged\""
        );
        assert_eq!(
            serde_json::to_string(&Verdict::Inconclusive).unwrap(),
            "\"inconclusive\""
        );
        assert_eq!(Verdict::NotJudged.upper(), "NOT JUDGED (no gates)");
        assert_eq!(Verdict::of(&[]), Verdict::Pass);
        assert_eq!(Verdict::of(&[Failure::Interrupted]), Verdict::Fail);
        assert_eq!(serde_json::to_string(&Verdict::Pass).unwrap(), "\"pass\"");
        assert_eq!(serde_json::to_string(&Verdict::Fail).unwrap(), "\"fail\"");
        assert_eq!(Verdict::Pass.upper(), "pass".to_uppercase());
        assert_eq!(Verdict::Fail.upper(), "fail".to_uppercase());
    }

    /// Each failure renders to the string the harness wrote before the types existed.
    #[test]
    fn each_failure_renders_as_before() {
        let label = "pid";
        let cases: Vec<(Failure, String)> = vec![
            (
                Failure::GateFailed { gate: "g1".into() },
                format!("gate failed: {}", "g1"),
            ),
            (
                Failure::of_run(
                    label,
                    Failure::ProcessDied {
                        process: "plant".into(),
                        status: "exit 2".into(),
                    },
                ),
                format!("{}: the {} process died: {}", label, "plant", "exit 2"),
            ),
            (
                Failure::ProcessDied {
                    process: "bridge".into(),
                    status: "killed by SIGKILL".into(),
                },
                format!("the {} process died: {}", "bridge", "killed by SIGKILL"),
            ),
            (
                Failure::of_run(
                    label,
                    Failure::LinkLoss {
                        lost: 3,
                        duplicated: 1,
                    },
                ),
                format!(
                    "{}: {} samples lost and {} duplicated on the link",
                    label, 3, 1
                ),
            ),
            (
                Failure::LoopAllocated {
                    process: "controller".into(),
                    allocations: 4,
                },
                format!(
                    "the {} allocated {} times in its real-time loop",
                    "controller", 4
                ),
            ),
            (
                Failure::of_run(
                    label,
                    Failure::TraceStopped {
                        last_k: Some(17),
                        reason: "No space left on device (os error 28)".into(),
                        records: 18,
                        io_errors: vec!["a".into(), "b".into()],
                    },
                ),
                format!(
                    "{}: trace stopped at k = {}: {} ({} whole records on disk; {})",
                    label, "17", "No space left on device (os error 28)", 18, "a; b"
                ),
            ),
            (
                Failure::TraceStopped {
                    last_k: None,
                    reason: "r".into(),
                    records: 0,
                    io_errors: vec![],
                },
                "trace stopped at k = -: r (0 whole records on disk; )".into(),
            ),
            (
                Failure::of_run(
                    label,
                    Failure::Stopped {
                        reason: "interrupted during start-up".into(),
                    },
                ),
                format!("{}: {}", label, "interrupted during start-up"),
            ),
            (
                Failure::Stopped {
                    reason: "interrupted during start-up".into(),
                },
                "interrupted during start-up".into(),
            ),
            (
                Failure::of_run(label, Failure::Interrupted),
                format!("{}: interrupted before its end", label),
            ),
            (
                Failure::of_run(label, Failure::Incomplete),
                format!("{}: incomplete (no record of its last period)", label),
            ),
            (
                Failure::TraceEndsEarly {
                    last_k: Some(9),
                    records: 10,
                    error: "e".into(),
                },
                format!(
                    "the trace ends early at k = {} ({} periods read): {}",
                    "9", 10, "e"
                ),
            ),
            (
                Failure::FolderNotWritten {
                    errors: vec!["x".into(), "y".into()],
                },
                format!("the run folder could not be written: {}", "x; y"),
            ),
        ];
        for (f, old) in &cases {
            assert_eq!(&f.to_string(), old);
            assert_eq!(
                serde_json::to_string(f).unwrap(),
                serde_json::to_string(old).unwrap()
            );
        }
    }

    #[test]
    fn gates_are_told_apart_by_kind_not_text() {
        let fs = [
            Failure::GateFailed { gate: "x".into() },
            Failure::of_run("pid", Failure::GateFailed { gate: "y".into() }),
            // A reason that reads like a gate is still not one.
            Failure::Stopped {
                reason: "gate failed: not a gate".into(),
            },
        ];
        assert_eq!(
            non_gate_texts(&fs),
            vec!["gate failed: not a gate".to_string()]
        );
        assert!(fs[1].is_gate());
    }
}
