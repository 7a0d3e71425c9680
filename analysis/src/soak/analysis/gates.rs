//! The soak's gates: tracking per axis, the safe state only where expected, recovery after
//! each fault and each harness stall, no corruption missed, and the scenario's timing gates.
//!
//! The harness stalls are the machine's, not the controller's: their gates (each stall's
//! recovery, `max_harness_stalls`) are machine evidence (`GateKind::MachineEvidence`),
//! consumed through [`Analyzer::harness_stalls`] alone: listed, never a failure of the run;
//! failed, they make the verdict inconclusive when no other gate failed.

use super::{Analyzer, FaultObservation};
use crate::report::{GateBuilder, GateResult};
use scenarios::doc::Scenario;

impl Analyzer {
    /// The soak's gates: tracking per axis, recovery after each fault, no corruption
    /// missed, the safe state only where expected.
    pub fn gates(
        &self,
        s: &Scenario,
        label: &str,
        seed: u64,
        faults: &[FaultObservation],
    ) -> Vec<GateResult> {
        let mut b = GateBuilder::new(label, seed);
        self.tracking_gates(&mut b, s);
        self.safe_state_gate(&mut b);
        for f in faults {
            self.fault_gates(&mut b, f);
        }
        self.harness_stall_gates(&mut b, s);
        self.timing_gates(&mut b, s, faults);
        b.finish()
    }

    /// Per axis with a bound in `soak.max_tracking_error_deg`: the largest |tracking error|
    /// over the judged periods (outside the faults' and stalls' windows, after `settle_s`)
    /// is at most the bound; no period judged fails it.
    fn tracking_gates(&self, b: &mut GateBuilder, s: &Scenario) {
        let axes = self.axes();
        let Some(sk) = &s.soak else { return };
        for (name, bound) in &sk.max_tracking_error_deg {
            let v = axes
                .get(name.as_str())
                .and_then(|a| a.max_tracking_error_deg);
            let none = if v.is_none() {
                " (no period judged: all inside fault or stall windows, or before settle_s)"
            } else {
                ""
            };
            b.check(
                format!(
                    "{} tracking error <= {bound} deg outside the faults{none}",
                    name.as_str()
                ),
                v,
                None,
                Some(*bound),
                v.is_some_and(|v| v <= *bound),
            );
        }
    }

    /// The safe state: entered at least once when the scenario expects it; else never
    /// outside the windows of the faults that expect one (a rule of the harness).
    fn safe_state_gate(&self, b: &mut GateBuilder) {
        match (self.unexpected_safe_s, self.expect_safe_state) {
            (_, true) => b.safe_state_expected(self.timing().safe_state_entries),
            (t, false) => b
                .check(
                    format!(
                        "no safe state outside the faults that expect one ({} entries{})",
                        self.unexpected.len(),
                        t.map_or(String::new(), |t| format!(", the first at {t:.3} s"))
                    ),
                    t,
                    None,
                    None,
                    t.is_none(),
                )
                .builtin(),
        };
    }

    /// Fault `f`'s gates: recovered within its `recovery_s` (not judged when the trace
    /// ends before it), and, for the kinds that check it, every corrupted message injected
    /// dropped by a CRC check (`corrupt_dropped >= injected > 0`).
    fn fault_gates(&self, b: &mut GateBuilder, f: &FaultObservation) {
        if f.not_observed {
            b.check(
                format!(
                    "faults[{}] {} at {} s: not observed (the trace ends before it)",
                    f.index, f.label, f.start_s
                ),
                None,
                None,
                Some(f.recovery_s),
                true,
            );
            return;
        }
        b.check(
            format!(
                "faults[{}] {} at {} s: recovered within {} s",
                f.index, f.label, f.start_s, f.recovery_s
            ),
            f.recovery_time_s,
            None,
            Some(f.recovery_s),
            f.recovered,
        );
        let acc = self.faults.iter().find(|a| a.index == f.index);
        if let Some(acc) = acc.filter(|a| a.entry.fault.checks_every_corruption_dropped()) {
            let injected = acc.injected.corrupted();
            b.check(
                format!(
                    "faults[{}] every corrupted message dropped by a CRC check",
                    f.index
                ),
                Some(f.corrupt_dropped as f64),
                Some(injected as f64),
                None,
                f.corrupt_dropped >= injected && injected > 0,
            );
        }
    }

    /// The harness stalls' gates: each stall (not the controller's windows) recovered
    /// within its `recovery_s`, and their number at most `soak.max_harness_stalls`.
    /// Machine evidence where the machine caused it; the harness's own lateness is a rule of
    /// the harness.
    fn harness_stall_gates(&self, b: &mut GateBuilder, s: &Scenario) {
        let (stalls, n_stalls) = self.harness_stalls();
        for h in &stalls {
            // The controller's windows excuse nothing: their misses and safe state are judged
            // by the gates above; listed in the report, not gates of their own.
            if h.attribution == super::Attribution::Controller {
                continue;
            }
            let g = b.check(
                format!(
                    "harness stall at {:.3} s ({}): recovered within {} s",
                    h.start_s, h.evidence, h.recovery_s
                ),
                h.recovery_time_s,
                None,
                Some(h.recovery_s),
                h.recovered,
            );
            // Only a window the machine caused (measured: steal or run-queue wait) may make
            // the verdict inconclusive; the harness's own lateness is a failure like any other.
            if h.attribution != super::Attribution::Machine {
                g.builtin();
            } else {
                g.machine_evidence(format!(
                    "machine evidence: {}; the window [{:.3} s, end + {} s] is left out of the other gates",
                    h.evidence, h.start_s, h.recovery_s
                ));
            }
        }
        if let Some(m) = s.soak.as_ref().and_then(|sk| sk.max_harness_stalls) {
            b.check(
                format!("harness stalls <= {m} (the machine stopped the loop)"),
                Some(n_stalls as f64),
                None,
                Some(m as f64),
                n_stalls <= m,
            )
            .machine_evidence("machine evidence: how often the machine stopped the loop");
        }
    }

    /// The scenario's `timing_gates`, in order: consecutive misses (outside the faults that
    /// cost commands), round-trip p99 and deadline misses, each with the machine's evidence
    /// where the windows it caused explain a failure.
    fn timing_gates(&self, b: &mut GateBuilder, s: &Scenario, faults: &[FaultObservation]) {
        let t = self.timing();
        let g = &s.timing_gates;
        if let Some(m) = g.max_consecutive_misses {
            // Misses inside the windows of the faults whose effect is missing commands (each
            // kind says so: `Fault::excuses`) are the faults themselves.
            let v = self.max_consecutive_outside(faults);
            b.consecutive_misses(m, v, " outside the faults that cost commands");
        }
        if let Some(m) = g.max_round_trip_p99_us {
            b.round_trip_p99(m, t.round_trip_us.p99);
            // Round trips over the bound that fell in windows the machine caused (measured),
            // with the rest's p99 within it, say nothing of the controller.
            if t.round_trip_us.p99.is_some_and(|p| p > m) {
                if let Some(note) = self.round_trip_machine_evidence(m) {
                    b.machine_evidence(note);
                }
            }
        }
        if let Some(m) = g.max_deadline_misses {
            self.deadline_miss_gate(b, m, t.deadline_misses);
        }
    }

    /// `timing_gates.max_deadline_misses` `m` over the run's `misses`: machine evidence when
    /// the misses beyond the bound all fell in windows the machine caused
    /// (`misses > m` and `misses - machine <= m`).
    fn deadline_miss_gate(&self, b: &mut GateBuilder, m: u64, misses: u64) {
        b.deadline_misses(m, misses);
        // As `hil run` judges it with its noise canary: misses beyond the bound that all
        // fell in windows the machine caused (measured) say nothing of the controller.
        let machine = self.machine_window_misses();
        if misses > m && misses.saturating_sub(machine) <= m {
            b.machine_evidence(format!(
                "machine evidence: {machine} of the {} deadline misses fell in windows the \
                 machine caused (steal or run-queue wait measured); the other {} are within \
                 the bound",
                misses,
                misses - machine.min(misses)
            ));
        }
    }

    /// Longest run of consecutive misses seen outside the windows of the faults whose effect
    /// is missing commands (`Fault::excuses`) and of the harness stalls.
    fn max_consecutive_outside(&self, _faults: &[FaultObservation]) -> u64 {
        self.max_consecutive_outside
    }
}
