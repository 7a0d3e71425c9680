//! The scenario's metric `gates` in a soak, judged as `hil sim` judges them: the same
//! metrics (`crate::metrics::MetricsAccumulator`, spec section 6) of the soak's periods, but
//! only of the periods the soak judges: outside every fault's window and every harness
//! stall's (the windows the tracking gates leave out). The first pass is folded in the
//! analysis's own pass; the second reads the trace again ([`SoakMetrics::second`]), leaving
//! out the same periods, which the first pass noted as ranges (memory: one range per window).

use std::collections::BTreeMap;

use super::super::record::PeriodRecord;
use super::NAMES;
use crate::metrics::{AxisMetrics, EffortSpec, MetricSample, MetricsAccumulator, Pass};
use crate::report::{evaluate_gates, GateKind, GateResult, RunReport};
use scenarios::doc::{Axis, Scenario};
use scenarios::plan::RunPlan;

/// One axis's sample of period `r` for the metrics: the scenario's reference, not the
/// controller's (a silent controller cannot hide its error); its missing command is left
/// out of the effort.
fn sample_of(
    period_ns: u64,
    axis: Axis,
    reference: &controller::Reference,
    r: &PeriodRecord,
) -> Option<MetricSample> {
    let a = r.axes.get(NAMES[axis.index()])?;
    let rs = reference.eval(r.t_s);
    Some(MetricSample {
        t_ns: r.k * period_ns,
        ref_rad: rs.pos_rad,
        ref_rad_s: rs.vel_rad_s,
        angle_rad: a.plant.angle_rad,
        rate_rad_s: a.plant.rate_rad_s,
        u: if r.has_ctrl { a.u } else { f64::NAN },
    })
}

/// The metrics of a soak's judged periods, folded in two passes.
#[derive(Debug, Clone)]
pub struct SoakMetrics {
    period_ns: u64,
    references: Vec<(Axis, controller::Reference, MetricsAccumulator)>,
    /// The same metrics over every period, the left-out ones too: a gate whose metric is
    /// missing over the judged periods but not over all of them lacks it because of the
    /// windows left out (machine evidence), not because of the controller.
    all: Vec<MetricsAccumulator>,
    /// The periods left out, as inclusive ranges of k, in order.
    excluded: Vec<(u64, u64)>,
    /// In the second pass: the first range not yet passed.
    next: usize,
    diverged_at_s: Option<f64>,
}

impl SoakMetrics {
    /// The metrics of `plan`'s axes with a reference; `None` when the scenario has no
    /// metric gate (nothing to judge: no second read of the trace).
    pub(super) fn new(s: &Scenario, plan: &RunPlan) -> Option<Self> {
        if s.gates.is_empty() {
            return None;
        }
        let references = [Axis::A, Axis::R, Axis::P]
            .into_iter()
            .filter_map(|a| {
                let (_, _, r) = plan.laws[a.index()].as_ref()?;
                let acc = MetricsAccumulator::new(r, plan.duration_s, &s.metrics)
                    .with_effort(EffortSpec::of_plan(plan, a.index()));
                Some((a, r.clone(), acc))
            })
            .collect::<Vec<_>>();
        let all = references.iter().map(|(_, _, a)| a.clone()).collect();
        Some(SoakMetrics {
            period_ns: plan.plant.period_ns,
            references,
            all,
            excluded: Vec::new(),
            next: 0,
            diverged_at_s: None,
        })
    }

    /// The first pass: period `r`, left out when `excluded` (inside a fault's or a
    /// stall's window).
    pub(super) fn first(&mut self, r: &PeriodRecord, excluded: bool) {
        self.push_all(Pass::First, r);
        if excluded {
            match self.excluded.last_mut() {
                Some((_, to)) if *to + 1 == r.k => *to = r.k,
                _ => self.excluded.push((r.k, r.k)),
            }
            return;
        }
        let bad = r
            .axes
            .values()
            .any(|a| !(a.plant.angle_rad.is_finite() && a.plant.rate_rad_s.is_finite()));
        if bad && self.diverged_at_s.is_none() {
            self.diverged_at_s = Some(r.t_s);
        }
        self.push(Pass::First, r);
    }

    /// Between the passes.
    pub fn end_first_pass(&mut self) {
        self.references
            .iter_mut()
            .for_each(|(_, _, a)| a.end_first_pass());
        self.all.iter_mut().for_each(|a| a.end_first_pass());
    }

    /// The second pass: every period of the trace again, in order (the ones the first
    /// pass left out are left out again).
    pub fn second(&mut self, r: &PeriodRecord) {
        self.push_all(Pass::Second, r);
        while self
            .excluded
            .get(self.next)
            .is_some_and(|&(_, to)| to < r.k)
        {
            self.next += 1;
        }
        if self
            .excluded
            .get(self.next)
            .is_some_and(|&(from, to)| from <= r.k && r.k <= to)
        {
            return;
        }
        self.push(Pass::Second, r);
    }

    fn push(&mut self, pass: Pass, r: &PeriodRecord) {
        for (axis, reference, acc) in self.references.iter_mut() {
            if let Some(s) = sample_of(self.period_ns, *axis, reference, r) {
                acc.push(pass, &s);
            }
        }
    }

    /// Every period, into the metrics over all of them.
    fn push_all(&mut self, pass: Pass, r: &PeriodRecord) {
        for ((axis, reference, _), acc) in self.references.iter().zip(self.all.iter_mut()) {
            if let Some(s) = sample_of(self.period_ns, *axis, reference, r) {
                acc.push(pass, &s);
            }
        }
    }

    /// The metrics per axis, after the second pass.
    pub fn metrics(&self) -> BTreeMap<Axis, AxisMetrics> {
        self.references
            .iter()
            .map(|(a, _, acc)| (*a, acc.finish()))
            .collect()
    }

    /// The scenario's metric gates on these metrics (and the state stayed finite), for the
    /// soak's one run. A gate whose metric is missing over the judged periods but defined
    /// over all of them did not judge the controller: the periods it needs fell in the
    /// windows left out (a fault's, a harness stall's). It is machine evidence, saying so,
    /// never a failure of the controller; a metric missing over every period still fails.
    pub fn gates(&self, s: &Scenario, plan: &RunPlan) -> Vec<GateResult> {
        let run = RunReport::of_plan(plan, self.diverged_at_s, self.metrics());
        let mut judged = evaluate_gates(&s.gates, &[run]);
        let all_metrics = self
            .references
            .iter()
            .zip(&self.all)
            .map(|((a, _, _), acc)| (*a, acc.finish()))
            .collect();
        let over_all = evaluate_gates(
            &s.gates,
            &[RunReport::of_plan(plan, self.diverged_at_s, all_metrics)],
        );
        for (g, a) in judged.iter_mut().zip(&over_all) {
            if g.judged && !g.passed && g.value.is_none() && g.gate_index.is_some() {
                if let Some(v) = a.value {
                    g.kind = GateKind::MachineEvidence;
                    g.judged = false;
                    g.note = Some(format!(
                        "not judged: metric missing over the judged periods, whose windows left out (faults, harness stalls) hold what it needs; over every period it is {v}"
                    ));
                }
            }
        }
        judged
    }
}

#[cfg(test)]
mod tests {
    use super::super::super::record::AxisRecord;
    use super::*;

    /// soak-faults.json, 2 s, with one metric gate: A pos_mae_deg <= 0.1.
    fn setup() -> (Scenario, RunPlan) {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/soak-faults.json");
        let mut s = scenarios::load(&path).expect("soak-faults.json").scenario;
        s.faults.clear();
        s.duration_s = 2.0;
        s.gates = vec![scenarios::doc::Gate {
            axis: Axis::A,
            metric: "pos_mae_deg".into(),
            controller: None,
            label: None,
            max: Some(0.1),
            min: None,
            optional: false,
        }];
        let p = scenarios::plan::plan(&s, &scenarios::plan::RunFilter::default())
            .expect("plan")
            .remove(0);
        (s, p)
    }

    /// Period k on the reference, 5 deg off in 1.0 s..1.1 s.
    fn record(p: &RunPlan, k: u64) -> PeriodRecord {
        let t = k as f64 * 1e-3;
        let mut axes = std::collections::BTreeMap::new();
        for (law, name) in p.laws.iter().zip(NAMES) {
            if let Some(l) = law.as_ref() {
                let off = if (1000..1100).contains(&k) {
                    5f64.to_radians()
                } else {
                    0.0
                };
                let a = AxisRecord {
                    plant: plant_emulator::AxisSample {
                        angle_rad: l.2.eval(t).pos_rad + off,
                        ..Default::default()
                    },
                    u: 1.0,
                    ..AxisRecord::default()
                };
                axes.insert(name.to_string(), a);
            }
        }
        PeriodRecord {
            k,
            t_s: t,
            has_ctrl: true,
            axes,
            ..PeriodRecord::default()
        }
    }

    /// The gates of `s` over the 2 s soak of [`record`]'s periods, both passes, the periods
    /// `left_out` says left out.
    fn gates_of(s: &Scenario, p: &RunPlan, left_out: impl Fn(u64) -> bool) -> Vec<GateResult> {
        let mut m = SoakMetrics::new(s, p).expect("a metric gate");
        for k in 0..=2000 {
            m.first(&record(p, k), left_out(k));
        }
        m.end_first_pass();
        for k in 0..=2000 {
            m.second(&record(p, k));
        }
        m.gates(s, p)
    }

    fn judged(exclude: bool) -> Vec<GateResult> {
        let (s, p) = setup();
        gates_of(&s, &p, |k| exclude && (990..1200).contains(&k))
    }

    #[test]
    fn the_metric_gates_judge_only_the_periods_the_soak_judges() {
        let g = judged(false);
        let gate = g
            .iter()
            .find(|g| g.gate_index == Some(0))
            .expect("the gate");
        assert!(!gate.passed, "{g:#?}");
        assert!((gate.value.unwrap() - 5.0).abs() < 1e-6, "{gate:?}");
        // The same periods inside a fault's or a stall's window are left out of both passes.
        let g = judged(true);
        let gate = g
            .iter()
            .find(|g| g.gate_index == Some(0))
            .expect("the gate");
        assert!(gate.passed && gate.value.unwrap() < 1e-9, "{gate:?}");
        assert_eq!(
            crate::report::judge(&g, &crate::report::gate_failures(&g)),
            crate::verdict::Verdict::Pass
        );
    }

    /// All but the periods a metric needs left out (a harness stall's or a fault's window):
    /// the gate did not judge the controller, machine evidence, never its failure; a metric
    /// missing over every period still fails the run.
    #[test]
    fn a_metric_missing_only_over_the_left_out_periods_is_machine_evidence() {
        let (mut s, p) = setup();
        let g = gates_of(&s, &p, |_| true);
        let gate = g.iter().find(|g| g.gate_index == Some(0)).unwrap();
        assert_eq!(
            (gate.value, gate.judged, gate.kind),
            (None, false, GateKind::MachineEvidence),
            "{gate:?}"
        );
        assert!(
            gate.note.as_deref().unwrap().starts_with("not judged"),
            "{gate:?}"
        );
        assert_eq!(
            crate::report::judge(&g, &crate::report::gate_failures(&g)),
            crate::verdict::Verdict::Inconclusive
        );
        // A step metric of a sine reference is missing over every period: still a failure.
        s.gates[0].metric = "steps/0/rise_s".into();
        let g = gates_of(&s, &p, |k| (990..1200).contains(&k));
        let gate = g.iter().find(|g| g.gate_index == Some(0)).unwrap();
        assert_eq!(
            (gate.value, gate.kind),
            (None, GateKind::Scenario),
            "{gate:?}"
        );
        assert_eq!(gate.note.as_deref(), Some("metric missing"), "{gate:?}");
        assert!(gate.fails_the_run());
    }

    #[test]
    fn a_soak_without_metric_gates_reads_its_trace_once() {
        let (mut s, p) = setup();
        s.gates.clear();
        assert!(SoakMetrics::new(&s, &p).is_none());
    }
}
