//! The JSON report of a scenario run, and the evaluation of its gates.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use controller::LawKind;

use crate::metrics::AxisMetrics;
use crate::verdict::Verdict;
use scenarios::doc::{Axis, Gate};

/// The report of one run (one law, one J deviation, one seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Index in the scenario's `runs`.
    pub run_index: usize,
    pub label: String,
    /// `pid`, `nftsmc`, `anftsmc` or `proposed`.
    pub controller: LawKind,
    /// J deviation, a fraction.
    pub dj: f64,
    pub seed: u64,
    /// Simulated time of the first non-finite state or command; `null` when the run stayed finite.
    pub diverged_at_s: Option<f64>,
    /// Metrics per axis.
    pub axes: BTreeMap<Axis, AxisMetrics>,
    /// Over a CAN wire (`hil sim --wire can|can-fd`): the values that were sent saturated,
    /// per field and axis (A, R, P), so a run the frame set distorts says so; absent on the
    /// direct wire.
    // Default: absent on the direct wire (not written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field_saturations: Option<transport::can::protocol::FieldSaturations>,
    /// With a controller build (`--controller-lib`): its real-time contract over the run
    /// (step times against the deadline, C allocations in the steps, the failed step);
    /// absent for the built-in laws.
    // Default: absent for the built-in laws (not written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub build_contract: Option<run_folder::BuildContract>,
    /// `hil sim` of a scenario with loss faults (`link_drop`, `link_burst_loss`, and on a CAN
    /// wire `can_bus_off`): what they did to the loop (samples and commands lost, periods
    /// without a command, the controller's own lost-sample count, the safe state); absent
    /// without such faults and in the real-time reports (their `timing` has the same).
    // Default: absent without loss faults (not written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_losses: Option<sim::runner::LinkLosses>,
}

impl RunReport {
    /// The report of `plan`'s run with these metrics (empty: nothing measured), no CAN
    /// saturations and no build contract (set them after, where there are any).
    pub fn of_plan(
        plan: &scenarios::plan::RunPlan,
        diverged_at_s: Option<f64>,
        axes: BTreeMap<Axis, AxisMetrics>,
    ) -> Self {
        Self {
            run_index: plan.run_index,
            label: plan.label.clone(),
            controller: plan.controller,
            dj: plan.dj,
            seed: plan.seed,
            diverged_at_s,
            axes,
            field_saturations: None,
            build_contract: None,
            link_losses: None,
        }
    }
}

/// What a gate is: what its failure means for the verdict (see [`judge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GateKind {
    /// A bound the scenario sets (`gates`, `timing_gates`, the soak's tracking bounds and
    /// its faults' recoveries): it judges the controller; a run that no such gate judged is
    /// `not_judged`.
    Scenario,
    /// A rule of the harness that holds for every run (the state stays finite, no safe
    /// state unless expected, the run went to its end): it fails a run, but judges nothing
    /// by itself.
    Builtin,
    /// Evidence of the machine (a harness stall and its recovery, the count of stalls):
    /// listed as information; failed, it makes the verdict `inconclusive` when no other
    /// gate failed, and never fails a run.
    MachineEvidence,
}

/// The outcome of one gate on one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GateResult {
    /// What was checked, for people: `A pos_mae_deg <= 0.01 (proposed, seed 0)`.
    pub name: String,
    /// Index in the scenario's `gates`; `null` for the built-in finiteness gate.
    pub gate_index: Option<usize>,
    pub run_label: String,
    pub seed: u64,
    /// The metric's value; `null` when the metric is undefined (never converged, ...).
    pub value: Option<f64>,
    pub max: Option<f64>,
    pub min: Option<f64>,
    pub passed: bool,
    /// `scenario`, `builtin` or `machine_evidence` (see [`GateKind`]).
    pub kind: GateKind,
    /// False when the gate did not judge: its metric is missing and the gate is
    /// `"optional": true` (then it passes, and says so in `note`).
    pub judged: bool,
    /// Why the gate did not judge as it would (`metric missing`), or what machine evidence
    /// it is; absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl GateResult {
    /// A failed gate that fails the run (machine evidence never does).
    pub fn fails_the_run(&self) -> bool {
        !self.passed && self.kind != GateKind::MachineEvidence
    }
}

/// The verdict of a run from its gates and its other failures (`failures` may hold the
/// gates' own [`gate_failures`]):
/// - `fail`: a failure, or a gate that is not machine evidence failed;
/// - `inconclusive`: else a machine-evidence gate failed (the loop did not recover from a
///   stall the machine caused, or the machine stalled more often than allowed);
/// - `not_judged`: else no gate of kind `scenario` judged the run;
/// - `pass` otherwise.
pub fn judge(gates: &[GateResult], failures: &[crate::verdict::Failure]) -> Verdict {
    if !failures.is_empty() || gates.iter().any(GateResult::fails_the_run) {
        Verdict::Fail
    } else if gates.iter().any(|g| !g.passed) {
        Verdict::Inconclusive
    } else if !gates
        .iter()
        .any(|g| g.kind == GateKind::Scenario && g.judged)
    {
        Verdict::NotJudged
    } else {
        Verdict::Pass
    }
}

/// The failures of the gates that fail the run, in order (machine evidence left out).
pub fn gate_failures(gates: &[GateResult]) -> Vec<crate::verdict::Failure> {
    gates
        .iter()
        .filter(|g| g.fails_the_run())
        .map(|g| crate::verdict::Failure::GateFailed {
            gate: g.name.clone(),
        })
        .collect()
}

/// The whole report of `hil sim`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// `sim` for the in-process lockstep runner.
    pub mode: &'static str,
    /// The scenario's `name`.
    pub scenario: String,
    /// The scenario file.
    pub file: String,
    /// `pass`, `fail` or `not_judged` (no gate of the scenario: exit 0, or 1 with
    /// `--require-gates`); see [`judge`].
    pub verdict: Verdict,
    /// Why the verdict failed beside the gates: a controller build's failed step, its
    /// allocations, its steps over the deadline, or no gate judging the run with
    /// `--require-gates`; empty when only gates decide.
    pub failures: Vec<crate::verdict::Failure>,
    /// Simulated seconds per wall-clock second over the whole file.
    pub sim_speed_x: f64,
    /// Simulated seconds over all runs.
    pub simulated_s: f64,
    /// Wall-clock seconds spent in the runs.
    pub wall_s: f64,
    /// How each axis's plant was integrated: `rk4`, `exact` (reference plant) or `fast`
    /// (physical plant), after `--integrator`.
    pub integrators: std::collections::BTreeMap<String, String>,
    pub runs: Vec<RunReport>,
    pub gates: Vec<GateResult>,
    /// The controller build the runs ran (`--controller-lib`): its path and SHA-256;
    /// absent for the built-in laws.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub controller_build: Option<run_folder::BuildIdentity>,
}

/// The metric at path `metric` of an axis's metrics: a number, or a flag as 1 (true) or 0
/// (false) (`steps/0/reached`); `None` when it is missing or `null`.
fn metric_value(m: &AxisMetrics, metric: &str) -> Option<f64> {
    let v = serde_json::to_value(m).ok()?;
    let x = v.pointer(&format!("/{}", metric.trim_start_matches('/')))?;
    x.as_f64()
        .or_else(|| x.as_bool().map(|b| f64::from(u8::from(b))))
}

/// Builds the gates of one run: the one place a [`GateResult`] is made. Each gate is a name
/// for people, the value judged, its bounds and whether it passed; the builder adds the run's
/// label and seed (and, [`GateBuilder::naming_the_run`], says them in every name).
#[derive(Debug, Clone)]
pub struct GateBuilder {
    run_label: String,
    seed: u64,
    name_the_run: bool,
    out: Vec<GateResult>,
}

impl GateBuilder {
    /// The gates of the run `run_label` with `seed`, named as given (a soak: one run).
    pub fn new(run_label: &str, seed: u64) -> Self {
        Self {
            run_label: run_label.to_string(),
            seed,
            name_the_run: false,
            out: Vec::new(),
        }
    }

    /// Every name ends with ` (label, seed N)`: the gates of a file of several runs.
    pub fn naming_the_run(mut self) -> Self {
        self.name_the_run = true;
        self
    }

    /// A gate whose outcome is `passed`.
    pub fn check(
        &mut self,
        name: impl Into<String>,
        value: Option<f64>,
        min: Option<f64>,
        max: Option<f64>,
        passed: bool,
    ) -> &mut Self {
        self.push(None, name.into(), value, min, max, passed)
    }

    /// A gate that passes when `value` is defined and within `min` and `max` (each when
    /// given).
    pub fn bounded(
        &mut self,
        name: impl Into<String>,
        value: Option<f64>,
        min: Option<f64>,
        max: Option<f64>,
    ) -> &mut Self {
        self.push(None, name.into(), value, min, max, within(value, min, max))
    }

    /// The scenario's gate `gate_index` (see [`GateBuilder::bounded`]). A missing metric
    /// (`value` `None`) fails with the note `metric missing`, unless the gate is
    /// `optional`: then it passes without judging (`judged: false`) and says so.
    pub fn scenario_gate(
        &mut self,
        gate_index: usize,
        name: impl Into<String>,
        value: Option<f64>,
        (min, max): (Option<f64>, Option<f64>),
        optional: bool,
    ) -> &mut Self {
        let passed = within(value, min, max);
        self.push(Some(gate_index), name.into(), value, min, max, passed);
        if value.is_none() {
            let g = self.out.last_mut().expect("pushed");
            g.judged = !optional;
            g.passed = optional;
            g.note = Some(match optional {
                true => "metric missing: optional, not judged".into(),
                false => "metric missing".into(),
            });
        }
        self
    }

    /// The gate built last is a rule of the harness ([`GateKind::Builtin`]).
    pub fn builtin(&mut self) -> &mut Self {
        if let Some(g) = self.out.last_mut() {
            g.kind = GateKind::Builtin;
        }
        self
    }

    /// The gate built last is evidence of the machine ([`GateKind::MachineEvidence`]),
    /// `note` saying what.
    pub fn machine_evidence(&mut self, note: impl Into<String>) -> &mut Self {
        if let Some(g) = self.out.last_mut() {
            g.kind = GateKind::MachineEvidence;
            g.note = Some(note.into());
        }
        self
    }

    /// The plant entered its safe state at least once (a scenario that expects it).
    pub fn safe_state_expected(&mut self, entries: u64) -> &mut Self {
        let name = "the plant enters its safe state (expected)";
        self.bounded(name, Some(entries as f64), Some(1.0), None)
    }

    /// The plant never entered its safe state (a rule of the harness: [`GateKind::Builtin`]).
    pub fn safe_state_never(&mut self, entries: u64) -> &mut Self {
        let name = "the plant never enters its safe state";
        self.bounded(name, Some(entries as f64), None, Some(0.0))
            .builtin()
    }

    /// `timing_gates.max_consecutive_misses`: the longest run of misses `value` (counted
    /// `outside`, said after the name: `""` for the whole run).
    pub fn consecutive_misses(&mut self, max: u64, value: u64, outside: &str) -> &mut Self {
        self.check(
            format!("consecutive deadline misses <= {max}{outside}"),
            Some(value as f64),
            None,
            Some(max as f64),
            value <= max,
        )
    }

    /// `timing_gates.max_deadline_misses`.
    pub fn deadline_misses(&mut self, max: u64, value: u64) -> &mut Self {
        self.check(
            format!("deadline misses <= {max}"),
            Some(value as f64),
            None,
            Some(max as f64),
            value <= max,
        )
    }

    /// `timing_gates.max_round_trip_p99_us`.
    pub fn round_trip_p99(&mut self, max_us: f64, p99_us: Option<f64>) -> &mut Self {
        self.bounded(
            format!("round trip p99 <= {max_us} us"),
            p99_us,
            None,
            Some(max_us),
        )
    }

    /// The gates built, in order.
    pub fn finish(self) -> Vec<GateResult> {
        self.out
    }

    fn push(
        &mut self,
        gate_index: Option<usize>,
        name: String,
        value: Option<f64>,
        min: Option<f64>,
        max: Option<f64>,
        passed: bool,
    ) -> &mut Self {
        let name = match self.name_the_run {
            true => format!("{name} ({}, seed {})", self.run_label, self.seed),
            false => name,
        };
        self.out.push(GateResult {
            name,
            gate_index,
            run_label: self.run_label.clone(),
            seed: self.seed,
            value,
            max,
            min,
            passed,
            kind: GateKind::Scenario,
            judged: true,
            note: None,
        });
        self
    }
}

/// `value` is defined and within the bounds given.
fn within(value: Option<f64>, min: Option<f64>, max: Option<f64>) -> bool {
    match value {
        None => false,
        Some(v) => max.is_none_or(|mx| v <= mx) && min.is_none_or(|mn| v >= mn),
    }
}

/// Evaluates every gate on every run it applies to, plus a built-in gate per run that the
/// state stayed finite.
pub fn evaluate_gates(gates: &[Gate], runs: &[RunReport]) -> Vec<GateResult> {
    let mut out = Vec::new();
    for run in runs {
        let mut b = GateBuilder::new(&run.label, run.seed).naming_the_run();
        let d = run.diverged_at_s;
        b.check("state stays finite", d, None, None, d.is_none())
            .builtin();
        out.extend(b.finish());
    }
    for (gi, g) in gates.iter().enumerate() {
        for run in runs {
            if g.controller.is_some_and(|c| c != run.controller)
                || g.label.as_ref().is_some_and(|l| *l != run.label)
            {
                continue;
            }
            let value = run
                .axes
                .get(&g.axis)
                .and_then(|m| metric_value(m, &g.metric));
            let mut bounds = Vec::new();
            if let Some(mn) = g.min {
                bounds.push(format!(">= {mn}"));
            }
            if let Some(mx) = g.max {
                bounds.push(format!("<= {mx}"));
            }
            let name = format!("{} {} {}", g.axis.as_str(), g.metric, bounds.join(" and "));
            let mut b = GateBuilder::new(&run.label, run.seed).naming_the_run();
            b.scenario_gate(gi, name, value, (g.min, g.max), g.optional);
            out.extend(b.finish());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_of_the_gates_pass_fail_inconclusive_not_judged() {
        let mut b = GateBuilder::new("pid", 0);
        b.check("finite", None, None, None, true).builtin();
        let builtin_only = b.finish();
        assert_eq!(judge(&builtin_only, &[]), Verdict::NotJudged);
        assert_eq!(judge(&[], &[]), Verdict::NotJudged);
        assert_eq!(Verdict::NotJudged.exit_code(), 0);
        assert_eq!(Verdict::NotJudged.requiring_gates(true).exit_code(), 1);
        let mut b = GateBuilder::new("pid", 0);
        b.bounded("A pos_mae_deg <= 1", Some(0.5), None, Some(1.0));
        let judged = b.finish();
        assert_eq!(judge(&judged, &[]), Verdict::Pass);
        let mut b = GateBuilder::new("pid", 0);
        b.bounded("A pos_mae_deg <= 1", Some(0.5), None, Some(1.0))
            .check("harness stall at 1 s", Some(3.0), None, Some(2.0), false)
            .machine_evidence("machine evidence");
        let stall = b.finish();
        assert_eq!(judge(&stall, &gate_failures(&stall)), Verdict::Inconclusive);
        assert!(gate_failures(&stall).is_empty());
        let mut b = GateBuilder::new("pid", 0);
        b.bounded("A pos_mae_deg <= 1", Some(2.0), None, Some(1.0))
            .check("harness stall at 1 s", Some(3.0), None, Some(2.0), false)
            .machine_evidence("machine evidence");
        let both = b.finish();
        // Its own defect: FAIL, and the stall is not listed as a failure.
        assert_eq!(judge(&both, &gate_failures(&both)), Verdict::Fail);
        assert_eq!(gate_failures(&both).len(), 1);
    }

    #[test]
    fn a_gate_on_a_missing_metric_fails_unless_optional() {
        let mut b = GateBuilder::new("pid", 0);
        b.scenario_gate(0, "A steps/0/rise_s <= 1", None, (None, Some(1.0)), false)
            .scenario_gate(
                1,
                "A steps/0/settling_s <= 1",
                None,
                (None, Some(1.0)),
                true,
            );
        let g = b.finish();
        assert!(!g[0].passed && g[0].judged);
        assert_eq!(g[0].note.as_deref(), Some("metric missing"));
        assert!(g[1].passed && !g[1].judged);
        assert!(g[1].note.as_deref().unwrap().contains("optional"));
        assert_eq!(judge(&g[1..], &[]), Verdict::NotJudged);
        assert_eq!(judge(&g, &gate_failures(&g)), Verdict::Fail);
    }

    #[test]
    fn a_flag_metric_is_judged_as_one_or_zero() {
        let m = AxisMetrics::Steps(crate::metrics::StepMetrics {
            steps: vec![crate::metrics::PlateauMetrics {
                amplitude_deg: 2.0,
                rise_s: None,
                settling_s: None,
                overshoot_pct: 0.0,
                ss_rms_deg: None,
                ss_rms_from_settle_deg: None,
                reached: Some(false),
                final_offset_deg: Some(-0.4),
                in_band_s: None,
                in_band_deg: Some(0.002),
            }],
            effort: Default::default(),
        });
        assert_eq!(metric_value(&m, "steps/0/reached"), Some(0.0));
        assert_eq!(metric_value(&m, "steps/0/final_offset_deg"), Some(-0.4));
        assert_eq!(metric_value(&m, "steps/0/rise_s"), None);
        assert_eq!(metric_value(&m, "u_sat_fraction"), None);
    }

    #[test]
    fn the_builder_names_the_run_when_asked_and_bounds_the_value() {
        let mut b = GateBuilder::new("proposed", 7).naming_the_run();
        b.consecutive_misses(3, 4, "")
            .round_trip_p99(250.0, None)
            .safe_state_never(0);
        let g = b.finish();
        assert_eq!(
            g[0].name,
            "consecutive deadline misses <= 3 (proposed, seed 7)"
        );
        assert_eq!(
            (g[0].value, g[0].max, g[0].passed),
            (Some(4.0), Some(3.0), false)
        );
        assert_eq!(g[1].name, "round trip p99 <= 250 us (proposed, seed 7)");
        assert!(!g[1].passed, "an undefined value never passes");
        assert_eq!(
            g[2].name,
            "the plant never enters its safe state (proposed, seed 7)"
        );
        assert!(g[2].passed);
        assert!(g.iter().all(|g| g.gate_index.is_none() && g.seed == 7));
        let mut soak = GateBuilder::new("proposed", 7);
        soak.consecutive_misses(3, 2, " outside controller faults");
        let g = soak.finish();
        assert_eq!(
            g[0].name,
            "consecutive deadline misses <= 3 outside controller faults"
        );
        assert_eq!(g[0].run_label, "proposed");
        assert!(g[0].passed);
    }
}
