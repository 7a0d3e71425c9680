//! The soak analysis: one streaming pass over the period records (live in no process, and
//! after the run from the trace: the report is always rebuilt from `trace.mcap`), in memory
//! that does not grow with the run's length: histograms, counters, per-fault windows and
//! plot envelopes of a fixed number of buckets.
//!
//! What is judged:
//! - tracking: per axis, `|theta - theta_d(t)|` with `theta_d` from the scenario's reference
//!   (not from the controller, so a silent controller cannot hide its error), outside every
//!   fault's window `[start, end + recovery]` and after `settle_s`;
//! - recovery: after each fault's end, the last period that was out of bounds (error above
//!   the axis's bound, or the plant in its safe state) must be at most `recovery_s` later;
//! - the safe state: entered only inside the window of a fault that expects it (a controller
//!   hang or crash, a burst of loss, a bus-off), unless the scenario expects it anyway;
//! - link corruption: every corrupted message injected was dropped by a CRC check.
//!
//! Each fault's detection is its kind's own (`faults::detect`, `Fault::detect`): this module
//! gathers the typed evidence of each fault's window (`faults::FaultEvidence`) and the
//! report shows what the kind says of it. To add a fault, see the `faults` crate's doc.
//!
//! This module is the pass itself (`Analyzer`: a period taken, analysed [`LAG_S`] later; the
//! tracking figures; the timing, folded by `crate::timing::TimingFold` as the live monitor
//! folds it). Beside it, by concern: `stall` (the harness stalls and their evidence),
//! `fault_windows` (what was observed of each fault), `gates` (the soak's gates) and
//! `envelopes` (the plots' data).

use std::collections::BTreeMap;

use rt::stats::{LatencyHistogram, LatencySummary};
use serde::{Deserialize, Serialize};
use transport::wire::AXES;

use super::record::{AxisRecord, PeriodRecord};
use crate::timing::TimingFold;
use scenarios::doc::{Axis, Scenario};
use scenarios::plan::RunPlan;

mod cpu_evidence;
mod envelopes;
mod fault_windows;
mod gates;
mod metric_gates;
mod stall;

pub use cpu_evidence::CpuEvidence;
pub use envelopes::{PlotData, PLOT_BUCKETS};
use fault_windows::FaultAcc;
pub use fault_windows::FaultObservation;
pub use metric_gates::SoakMetrics;
use stall::FaultAt;
pub use stall::{Attribution, HarnessStall, RoundTripsOver, LAG_S};
use stall::{CtrlMark, Evidence, StallAcc};

const NAMES: [&str; AXES] = plant_emulator::Axis::NAMES;

/// A safe-state entry outside the faults that expect one, with what preceded it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UnexpectedSafeState {
    /// Plant time of the entry, s.
    pub t_s: f64,
    /// Time since the controller's last telemetry, ms: how long it had been silent.
    pub controller_silent_ms: f64,
    /// Periods the plant itself overran meanwhile: non-zero when the whole machine stalled,
    /// zero when only the controller did (its CPU taken, or the controller itself).
    pub plant_overruns_meanwhile: u64,
}

/// The command deadline when the run does not say, ns (`hil run`/`soak`'s default).
const DEFAULT_DEADLINE_NS: u64 = 500_000;

/// At most this many unexpected safe-state entries (and harness stalls) are listed (all are
/// counted).
const MAX_LISTED: usize = 100;

/// Per axis, the streaming tracking figures.
#[derive(Debug, Clone, Copy, Default)]
struct AxisAcc {
    n: u64,
    sum_sq: f64,
    sum_abs: f64,
    max_abs: f64,
    n_all: u64,
    max_abs_all: f64,
    saturated: u64,
}

/// The tracking figures of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisFigures {
    /// Outside the faults' windows (and after `settle_s`), deg.
    pub max_tracking_error_deg: Option<f64>,
    pub rms_tracking_error_deg: Option<f64>,
    pub mean_abs_tracking_error_deg: Option<f64>,
    /// Over the whole run, faults included, deg.
    pub max_tracking_error_all_deg: Option<f64>,
    /// Periods judged (outside the faults) and in all.
    pub periods_judged: u64,
    pub periods: u64,
    /// Share of the periods with the drive saturated, %.
    pub saturated_pct: f64,
}

/// The loop's timing over the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakTiming {
    pub periods: u64,
    pub round_trip_us: LatencySummary,
    pub plant_wake_lateness_us: LatencySummary,
    pub controller_compute_us: LatencySummary,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    pub max_consecutive_misses: u64,
    pub lost_samples: u64,
    pub duplicate_samples: u64,
    pub stale_samples: u64,
    /// Messages dropped by the CRC checks (samples at the controller, commands at the plant).
    pub corrupt_dropped: u64,
    pub safe_state_entries: u64,
    pub safe_state_exits: u64,
    /// Periods in the safe state.
    pub safe_state_periods: u64,
    /// Periods without the controller's telemetry (it was stopped, dead, or its message lost).
    pub periods_without_controller: u64,
}

/// The streaming analysis of a soak run.
#[derive(Debug)]
pub struct Analyzer {
    period_s: f64,
    settle_s: f64,
    references: [Option<controller::Reference>; AXES],
    bounds_rad: [Option<f64>; AXES],
    expect_safe_state: bool,
    /// The loop's timing (the fold the live monitor uses too).
    timing: TimingFold,
    max_consecutive_outside: u64,
    /// Deadline misses inside the closed windows the machine caused.
    machine_window_misses: u64,
    /// `timing_gates.max_round_trip_p99_us`, and the round trips counted against it: over
    /// the run, and inside the closed windows the machine caused.
    round_trip_bound_us: Option<f64>,
    round_trips: RoundTripsOver,
    machine_window_round_trips: RoundTripsOver,
    unexpected_safe_s: Option<f64>,
    unexpected: Vec<UnexpectedSafeState>,
    /// Plant time and overrun counter at the controller's last telemetry.
    last_ctrl: (f64, u64),
    period_ns: u64,
    recovery_s: f64,
    /// `timing_gates.max_consecutive_misses` (0 when absent).
    max_consecutive_allowed: u64,
    /// The host's steal intervals (`host-steal.jsonl`) and the first one not yet passed.
    steal: Vec<run_folder::steal::StealInterval>,
    steal_next: usize,
    /// The periods not yet analysed (the newest [`LAG_S`]), the evidence found in them, and
    /// the controller's last telemetry as the detection saw it: (t, stale count, compute).
    lag: std::collections::VecDeque<PeriodRecord>,
    evidence: std::collections::VecDeque<Evidence>,
    evidence_next_id: u64,
    detect_last_ctrl: Option<CtrlMark>,
    /// The plant thread's run-queue wait at the previous period, ns.
    detect_last_plant_sched: Option<u64>,
    cpu_evidence: CpuEvidence,
    /// The command deadline after the period's start, ns: a step this long is the
    /// controller's evidence (see [`HarnessStall`]).
    deadline_ns: u64,
    stall: Option<StallAcc>,
    stalls: Vec<HarnessStall>,
    stalls_total: u64,
    controller_windows_total: u64,
    /// Periods whose tracking was judged (outside every window, after `settle_s`), and all.
    periods_judged: u64,
    periods_seen: u64,
    was_safe: bool,
    axes: [AxisAcc; AXES],
    faults: Vec<FaultAcc>,
    last: Option<PeriodRecord>,
    /// The axes' plots and the jitter plot (fed per second by `latency_seconds`).
    pub plots: Vec<PlotData>,
    /// The round trip's and the plant's wake lateness's values of the current second.
    latency_seconds: [envelopes::PerSecond; 2],
    /// Per axis, the first judged period whose tracking error exceeded the bound, s.
    first_over_bound_s: [Option<f64>; AXES],
    /// The run's planned length, s.
    duration_s: f64,
    /// The metrics of the scenario's metric `gates` over the judged periods (their first
    /// pass); `None` without such gates.
    pub metrics: Option<SoakMetrics>,
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

impl Analyzer {
    /// The analysis of `plan`'s run of scenario `s` lasting `duration_s`.
    pub fn new(s: &Scenario, plan: &RunPlan, duration_s: f64) -> Self {
        let soak = s.soak.clone().unwrap_or(scenarios::doc::SoakSpec {
            duration_s: None,
            max_tracking_error_deg: BTreeMap::new(),
            settle_s: 0.0,
            fault_recovery_s: 2.0,
            rearm_after_commands: None,
            max_harness_stalls: None,
        });
        let mut bounds_rad = [None; AXES];
        for (name, b) in &soak.max_tracking_error_deg {
            bounds_rad[name.index()] = Some(b.to_radians());
        }
        let references = [0, 1, 2].map(|i| plan.laws[i].as_ref().map(|l| l.2.clone()));
        // Faults scheduled after the end of a shortened run never happen: not listed.
        let faults = s
            .faults
            .iter()
            .enumerate()
            .filter(|(_, e)| e.start_s < duration_s)
            .map(|(index, e)| FaultAcc::new(index, e, soak.fault_recovery_s))
            .collect();
        let plots = envelopes::plots_of(plan, &bounds_rad, duration_s);
        Self {
            period_s: plan.plant.period_ns as f64 * 1e-9,
            settle_s: soak.settle_s,
            references,
            bounds_rad,
            expect_safe_state: s.timing_gates.expect_safe_state,
            timing: TimingFold::new(),
            max_consecutive_outside: 0,
            machine_window_misses: 0,
            round_trip_bound_us: s.timing_gates.max_round_trip_p99_us,
            round_trips: RoundTripsOver::default(),
            machine_window_round_trips: RoundTripsOver::default(),
            unexpected_safe_s: None,
            unexpected: Vec::new(),
            last_ctrl: (0.0, 0),
            period_ns: plan.plant.period_ns,
            recovery_s: soak.fault_recovery_s,
            max_consecutive_allowed: s.timing_gates.max_consecutive_misses.unwrap_or(0),
            steal: Vec::new(),
            steal_next: 0,
            lag: std::collections::VecDeque::new(),
            evidence: std::collections::VecDeque::new(),
            evidence_next_id: 0,
            detect_last_ctrl: None,
            detect_last_plant_sched: None,
            cpu_evidence: CpuEvidence::default(),
            deadline_ns: DEFAULT_DEADLINE_NS,
            stall: None,
            stalls: Vec::new(),
            stalls_total: 0,
            controller_windows_total: 0,
            periods_judged: 0,
            periods_seen: 0,
            was_safe: false,
            axes: [AxisAcc::default(); AXES],
            faults,
            last: None,
            latency_seconds: Default::default(),
            first_over_bound_s: [None; AXES],
            duration_s,
            plots,
            metrics: SoakMetrics::new(s, plan),
        }
    }

    /// The run's command deadline after the period's start, us (`run.json`'s
    /// `deadline_us`; 500 when not given): a controller step this long is its own evidence.
    pub fn with_deadline_us(mut self, deadline_us: u64) -> Self {
        self.deadline_ns = deadline_us * 1_000;
        self
    }

    /// The share of the periods whose tracking was judged (outside every fault's and
    /// stall's window, after `settle_s`): `periods_judged / periods`; `None` before any.
    pub fn judged_fraction(&self) -> Option<f64> {
        (self.periods_seen > 0).then(|| self.periods_judged as f64 / self.periods_seen as f64)
    }

    /// The host's steal intervals, in time order (see [`HarnessStall`]).
    pub fn with_steal(mut self, steal: Vec<run_folder::steal::StealInterval>) -> Self {
        self.steal = steal;
        self
    }

    /// Analyses the buffered periods older than `LAG_S` before `newest_s` (all with `None`).
    fn drain_lag(&mut self, newest_s: Option<f64>) {
        while let Some(front) = self.lag.front() {
            if newest_s.is_some_and(|n| front.t_s > n - LAG_S) {
                break;
            }
            let r = self.lag.pop_front().expect("front");
            self.process(r);
        }
    }

    /// Analyses every period still buffered: call once the last period has been pushed, before
    /// asking for the results (they cover only the periods analysed).
    pub fn finish(&mut self) {
        self.drain_lag(None);
    }

    /// Takes one period (analysed [`LAG_S`] later, or at [`Analyzer::finish`]).
    pub fn push(&mut self, mut r: PeriodRecord) {
        // A period without the controller's telemetry: its cumulative counters stand as last
        // seen (they are not zero).
        if let (false, Some(l)) = (r.has_ctrl, self.lag.back().or(self.last.as_ref())) {
            r.rx_gaps = l.rx_gaps;
            r.rx_duplicates = l.rx_duplicates;
            r.rx_stale = l.rx_stale;
            r.rx_corrupt = l.rx_corrupt;
        }
        self.detect(&r);
        let t = r.t_s;
        self.lag.push_back(r);
        self.drain_lag(Some(t));
    }

    /// Analyses one period: its timing, its tracking error per axis, the harness stalls and
    /// the faults' windows it is in (what they excuse), then the figures the gates judge.
    fn process(&mut self, r: PeriodRecord) {
        let t = r.t_s;
        let safe = r.in_safe_state();
        let times = self.timing.push(&r.timing());
        self.plot_latencies(t, times);
        let (err_rad, bad) = self.tracking_errors(&r, safe);
        // A harness stall first: the periods of one that did what a gate judges are the
        // stall's to judge, not the fault's whose window they fall in.
        let err_max = err_rad
            .iter()
            .flatten()
            .fold(0.0, |m: f64, e| m.max(e.abs()));
        let fault = FaultAt {
            stopping: self.in_stopping_fault(t),
            latest_start_s: self.latest_fault_start(t),
        };
        let stalled = self.stall_step(&r, bad, err_max, fault);
        self.count_round_trip(times);
        let mut ex = self.observe_fault_windows(&r, &err_rad, bad, stalled);
        if stalled {
            ex = faults::Excuses::ALL;
        }
        self.count_excused(&r, ex);
        self.follow_safe_state(&r, safe, ex.safe_state);
        if r.has_ctrl {
            self.last_ctrl = (t, r.overruns);
        }
        self.fold_tracking(&r, &err_rad, ex.tracking);
        self.last = Some(r);
    }

    /// The period's round trip and wake lateness (at least 0.1 us: the plot is
    /// logarithmic) into their seconds' values, a finished second on the jitter plot.
    fn plot_latencies(&mut self, t: f64, times: crate::timing::PeriodTimes) {
        if let Some(rt) = times.round_trip_ns {
            let s = self.latency_seconds[0].push(t, rt as f64 * 1e-3);
            self.plot_second(0, s);
        }
        if let Some(late) = times.wake_lateness_ns {
            let s = self.latency_seconds[1].push(t, (late as f64 * 1e-3).max(0.1));
            self.plot_second(1, s);
        }
    }

    /// Tracking error per axis of period `r`, `e = theta - theta_d(t)` against the
    /// scenario's reference, rad, each plotted; and whether the period is out of bounds
    /// (`safe`: the plant in its safe state, or some `|e|` over its axis's bound).
    fn tracking_errors(&mut self, r: &PeriodRecord, safe: bool) -> ([Option<f64>; AXES], bool) {
        let t = r.t_s;
        let mut err_rad = [None; AXES];
        let mut bad = safe;
        for i in 0..AXES {
            let Some(a) = r.axes.get(NAMES[i]) else {
                continue;
            };
            let Some(reference) = &self.references[i] else {
                continue;
            };
            let rs = reference.eval(t);
            let e = a.plant.angle_rad - rs.pos_rad;
            err_rad[i] = Some(e);
            if self.bounds_rad[i].is_some_and(|b| e.abs() > b) {
                bad = true;
            }
            self.plot_axis(NAMES[i], t, rs.pos_rad, a, e, r.has_ctrl);
        }
        (err_rad, bad)
    }

    /// Axis `n`'s period at `t` on its plots: the reference `ref_rad` and the angle, the
    /// error `e`, the demand (with the controller's telemetry, `has_ctrl`) and what the drive
    /// applied, the sliding variable and the disturbance estimates (with the telemetry).
    fn plot_axis(&mut self, n: &str, t: f64, ref_rad: f64, a: &AxisRecord, e: f64, has_ctrl: bool) {
        self.plot("tracking", Some(n), 0, t, deg(ref_rad));
        self.plot("tracking", Some(n), 1, t, deg(a.plant.angle_rad));
        self.plot("error", Some(n), 0, t, deg(e));
        if has_ctrl {
            self.plot("control", Some(n), 0, t, a.u);
        }
        self.plot("control", Some(n), 1, t, a.applied_u);
        if has_ctrl {
            self.plot("sliding", Some(n), 0, t, a.s);
            for j in 0..3 {
                self.plot("sliding", Some(n), 1 + j, t, a.d_hat[j]);
            }
        }
    }

    /// The latest start of the faults whose window `[start, end + recovery]` holds `t`.
    fn latest_fault_start(&self, t: f64) -> Option<f64> {
        self.faults
            .iter()
            .filter(|f| t >= f.entry.start_s && t <= f.entry.end_s() + f.recovery_s)
            .map(|f| f.entry.start_s)
            .reduce(f64::max)
    }

    /// Whether `t` is inside the window `[start, end + recovery]` of a fault that stops the
    /// loop (expects the safe state: hang, crash, burst loss, bus-off).
    fn in_stopping_fault(&self, t: f64) -> bool {
        self.faults.iter().any(|f| {
            f.entry.fault.expects_safe_state()
                && t >= f.entry.start_s
                && t <= f.entry.end_s() + f.recovery_s
        })
    }

    /// Counts the period's round trip against `timing_gates.max_round_trip_p99_us` (when
    /// given): over the bound as the p99 reads it (the top of its histogram bucket), over
    /// the run and in the open stall's window.
    fn count_round_trip(&mut self, times: crate::timing::PeriodTimes) {
        if let (Some(rt_ns), Some(bound_us)) = (times.round_trip_ns, self.round_trip_bound_us) {
            // Over the bound as the p99 reads it (the top of its histogram bucket).
            let over = self.timing.round_trip_histogram().reported_us(rt_ns) > bound_us;
            self.round_trips.add(over);
            self.stall_round_trip(over);
        }
    }

    /// What the windows period `r` is in excuse (`ex`): the metrics' first pass sees
    /// whether its tracking is judged; its run of misses counts unless excused; it is judged
    /// when its tracking is not excused and `t >= settle_s`.
    fn count_excused(&mut self, r: &PeriodRecord, ex: faults::Excuses) {
        if let Some(m) = self.metrics.as_mut() {
            m.first(r, ex.tracking);
        }
        if !ex.deadline_misses {
            self.max_consecutive_outside = self.max_consecutive_outside.max(r.consecutive_misses);
        }
        self.periods_seen += 1;
        if !ex.tracking && r.t_s >= self.settle_s {
            self.periods_judged += 1;
        }
    }

    /// The safe state of period `r` (`safe`) outside the faults that excuse it
    /// (`excused`), unless the scenario expects it: the first such time, and each entry
    /// listed (the first [`MAX_LISTED`]) with how long the controller had been silent and the
    /// plant's overruns since its last telemetry.
    fn follow_safe_state(&mut self, r: &PeriodRecord, safe: bool, excused: bool) {
        let t = r.t_s;
        if safe && !excused && !self.expect_safe_state {
            self.unexpected_safe_s.get_or_insert(t);
            if !self.was_safe && self.unexpected.len() < MAX_LISTED {
                self.unexpected.push(UnexpectedSafeState {
                    t_s: t,
                    controller_silent_ms: (t - self.last_ctrl.0) * 1e3,
                    plant_overruns_meanwhile: r.overruns.saturating_sub(self.last_ctrl.1),
                });
            }
        }
        self.was_safe = safe;
    }

    /// Folds period `r`'s tracking errors `err_rad` per axis: over every period (the
    /// largest, the saturated share) and over the judged ones (not `in_window`, after
    /// `settle_s`): `n`, `sum e^2`, `sum |e|`, `max |e|`, the first over the bound.
    fn fold_tracking(&mut self, r: &PeriodRecord, err_rad: &[Option<f64>; AXES], in_window: bool) {
        let t = r.t_s;
        for i in 0..AXES {
            let Some(e) = err_rad[i] else { continue };
            let a = &mut self.axes[i];
            a.n_all += 1;
            a.max_abs_all = a.max_abs_all.max(e.abs());
            if r.axes
                .get(NAMES[i])
                .is_some_and(|x| x.plant.status & plant_emulator::status::SATURATED != 0)
            {
                a.saturated += 1;
            }
            if !in_window && t >= self.settle_s {
                a.n += 1;
                a.sum_sq += e * e;
                a.sum_abs += e.abs();
                a.max_abs = a.max_abs.max(e.abs());
                if self.bounds_rad[i].is_some_and(|b| e.abs() > b) {
                    self.first_over_bound_s[i].get_or_insert(t);
                }
            }
        }
    }

    /// A second's latency summary (`which`: 0 round trip, 1 wake lateness) on the jitter
    /// plot's lines.
    fn plot_second(&mut self, which: usize, s: Option<envelopes::SecondSummary>) {
        let Some((t, p50, p99, max)) = s else { return };
        if which == 0 {
            self.plot("jitter", None, 0, t, p50);
            self.plot("jitter", None, 1, t, p99);
            self.plot("jitter", None, 2, t, max);
        } else {
            self.plot("jitter", None, 3, t, p99);
            self.plot("jitter", None, 4, t, max);
        }
    }

    /// Puts the last (unfinished) second's latency on the jitter plot: call once, after the
    /// last period, before the plots are drawn.
    pub fn finish_plots(&mut self) {
        for which in 0..2 {
            let s = self.latency_seconds[which].summary();
            self.latency_seconds[which] = envelopes::PerSecond::default();
            self.plot_second(which, s);
        }
    }

    /// Per axis, the first judged period whose tracking error exceeded the scenario's bound
    /// (where the tracking gate failed), s, with the bound, deg.
    pub fn first_over_bound(&self) -> [Option<(f64, f64)>; AXES] {
        std::array::from_fn(|i| self.first_over_bound_s[i].zip(self.bounds_rad[i].map(deg)))
    }

    /// The run's planned length, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// The run's timing.
    pub fn timing(&self) -> SoakTiming {
        let f = self.timing.summary();
        let corrupt_dropped = f.corrupt_dropped();
        SoakTiming {
            periods: self
                .axes
                .iter()
                .map(|a| a.n_all)
                .max()
                .unwrap_or(0)
                .max(self.last.as_ref().map_or(0, |r| r.k + 1)),
            round_trip_us: f.round_trip_us,
            plant_wake_lateness_us: f.plant_wake_lateness_us,
            controller_compute_us: f.controller_compute_us,
            deadline_misses: f.deadline_misses,
            overruns: f.overruns,
            late_commands: f.late_commands,
            max_consecutive_misses: f.max_consecutive_misses,
            lost_samples: f.lost_samples,
            duplicate_samples: f.duplicate_samples,
            stale_samples: f.stale_samples,
            corrupt_dropped,
            safe_state_entries: f.safe_state_entries,
            safe_state_exits: f.safe_state_exits,
            safe_state_periods: f.safe_state_periods,
            periods_without_controller: f.periods_without_controller,
        }
    }

    /// The safe-state entries outside the faults that expect one (the first 100).
    pub fn unexpected_safe_states(&self) -> &[UnexpectedSafeState] {
        &self.unexpected
    }

    /// The round-trip histogram, for the latency plot.
    pub fn round_trip_histogram(&self) -> &LatencyHistogram {
        self.timing.round_trip_histogram()
    }

    /// Tracking figures per axis present.
    pub fn axes(&self) -> BTreeMap<String, AxisFigures> {
        let mut out = BTreeMap::new();
        for (a, name) in self.axes.iter().zip(NAMES) {
            if a.n_all == 0 {
                continue;
            }
            let n = a.n as f64;
            out.insert(
                name.to_string(),
                AxisFigures {
                    max_tracking_error_deg: (a.n > 0).then(|| deg(a.max_abs)),
                    rms_tracking_error_deg: (a.n > 0).then(|| deg((a.sum_sq / n).sqrt())),
                    mean_abs_tracking_error_deg: (a.n > 0).then(|| deg(a.sum_abs / n)),
                    max_tracking_error_all_deg: Some(deg(a.max_abs_all)),
                    periods_judged: a.n,
                    periods: a.n_all,
                    saturated_pct: a.saturated as f64 / a.n_all as f64 * 100.0,
                },
            );
        }
        out
    }
}

/// Axis names used by the records.
pub fn axis_name(a: Axis) -> &'static str {
    NAMES[a.index()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::GateResult;
    use run_folder::steal::StealInterval;
    use transport::wire::TruthMsg;

    const T0_NS: u64 = 1_000_000_000;

    /// soak-faults.json without its faults, 10 s.
    fn setup() -> (Scenario, RunPlan) {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/soak-faults.json");
        let mut s = scenarios::load(&path).expect("soak-faults.json").scenario;
        s.faults.clear();
        s.duration_s = 10.0;
        let p = scenarios::plan::plan(&s, &scenarios::plan::RunFilter::default())
            .expect("plan")
            .remove(0);
        (s, p)
    }

    /// A perfect period k; `off_rad` added to every angle.
    fn record(p: &RunPlan, k: u64, off_rad: f64) -> PeriodRecord {
        let t = k as f64 * 1e-3;
        let mut axes = BTreeMap::new();
        for (law, name) in p.laws.iter().zip(NAMES) {
            if let Some(l) = law.as_ref() {
                let angle_rad = l.2.eval(t).pos_rad + off_rad;
                let a = AxisRecord {
                    plant: plant_emulator::AxisSample {
                        angle_rad,
                        measured_angle_rad: angle_rad,
                        ..Default::default()
                    },
                    ..AxisRecord::default()
                };
                axes.insert(name.to_string(), a);
            }
        }
        let planned_ns = T0_NS + k * 1_000_000;
        PeriodRecord {
            k,
            t_s: t,
            planned_ns,
            wake_ns: planned_ns + 20_000,
            sample_sent_ns: planned_ns + 30_000,
            command_rx_ns: planned_ns + 70_000,
            has_ctrl: true,
            axes,
            ..PeriodRecord::default()
        }
    }

    use super::super::record::AxisRecord;

    /// 10 s in which the controller falls silent at 5.000 s for 30 ms: the plant's watchdog
    /// trips at 5.020 s and re-arms at 5.050 s; the angles are off by `off_rad` from the
    /// trip until `off_until_s`. `late_ms`: the plant's wake-up lateness at 5.000 s.
    fn run(steal: Vec<StealInterval>, late_ms: u64, off_rad: f64, off_until_s: f64) -> Analyzer {
        run_with(steal, late_ms, off_rad, off_until_s, |_, _| {})
    }

    /// [`run`], each record passed through `tweak(k, record)` last.
    fn run_with(
        steal: Vec<StealInterval>,
        late_ms: u64,
        off_rad: f64,
        off_until_s: f64,
        tweak: impl Fn(u64, &mut PeriodRecord),
    ) -> Analyzer {
        run_in(setup(), steal, late_ms, off_rad, off_until_s, tweak)
    }

    /// [`run_with`] on a scenario of one's own.
    fn run_in(
        (s, p): (Scenario, RunPlan),
        steal: Vec<StealInterval>,
        late_ms: u64,
        off_rad: f64,
        off_until_s: f64,
        tweak: impl Fn(u64, &mut PeriodRecord),
    ) -> Analyzer {
        let mut a = Analyzer::new(&s, &p, 10.0).with_steal(steal);
        let (mut misses, mut consecutive, mut entries) = (0, 0, 0);
        for k in 0..10_000u64 {
            let t = k as f64 * 1e-3;
            let off = if (5.02..off_until_s).contains(&t) {
                off_rad
            } else {
                0.0
            };
            let mut r = record(&p, k, off);
            if k == 5000 {
                r.wake_ns += late_ms * 1_000_000;
            }
            if (5000..5030).contains(&k) {
                r.has_ctrl = false;
                r.command_rx_ns = 0;
                misses += 1;
                consecutive += 1;
            } else {
                consecutive = 0;
            }
            if (5020..5050).contains(&k) {
                r.flags |= TruthMsg::FLAG_SAFE_STATE;
                if k == 5020 {
                    entries += 1;
                }
            }
            r.deadline_misses = misses;
            r.consecutive_misses = consecutive;
            r.safe_state_entries = entries;
            r.safe_state_exits = entries;
            tweak(k, &mut r);
            a.push(r);
        }
        a.finish();
        a
    }

    /// One scheduled fault with the scenario's default recovery.
    fn fault_entry(start_s: f64, duration_s: f64, fault: faults::Fault) -> faults::FaultEntry {
        faults::FaultEntry {
            start_s,
            duration_s,
            recovery_s: None,
            label: None,
            fault,
        }
    }

    fn gate<'a>(g: &'a [GateResult], starts: &str) -> Option<&'a GateResult> {
        g.iter().find(|g| g.name.starts_with(starts))
    }

    fn steal_at_5s(ms: f64) -> Vec<StealInterval> {
        vec![StealInterval {
            from_ns: T0_NS + 4_950_000_000,
            to_ns: T0_NS + 5_050_000_000,
            steal_ms: vec![0.0, ms],
        }]
    }

    #[test]
    fn a_silent_controller_without_evidence_fails_the_safe_state_gate() {
        // One clock tick of steal (10 ms) is no evidence: it can be almost nothing.
        let a = run(steal_at_5s(10.0), 0, 0.0, 0.0);
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        assert!(!gate(&g, "no safe state").unwrap().passed);
        assert_eq!(a.unexpected_safe_states().len(), 1);
        assert_eq!(a.harness_stalls().1, 0);
        assert!(!gate(&g, "consecutive deadline misses").unwrap().passed);
    }

    #[test]
    fn steal_time_makes_it_a_harness_stall_judged_by_recovery() {
        let a = run(steal_at_5s(30.0), 0, 0.0, 0.0);
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        assert!(gate(&g, "no safe state").unwrap().passed, "{g:#?}");
        assert!(gate(&g, "consecutive deadline misses").unwrap().passed);
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1);
        let h = &stalls[0];
        // The steal interval widened back by its 30 ms and a tick: the kernel accounts steal
        // when the vCPU runs again.
        assert!((h.start_s - 4.91).abs() < 1e-6, "{h:?}");
        // The steal interval ends at 5.050 s inclusive: the first clean period is 5.051 s.
        assert!((h.end_s.unwrap() - 5.051).abs() < 1e-9, "{h:?}");
        assert_eq!(h.deadline_misses, 30);
        assert!(h
            .safe_state_entered_s
            .is_some_and(|t| (t - 5.02).abs() < 1e-9));
        assert!(h.evidence.contains("stole 30 ms"), "{}", h.evidence);
        assert_eq!(h.attribution, Attribution::Machine);
        assert!(h.recovered);
        assert!(gate(&g, "harness stall at 4.910 s").unwrap().passed);
        assert!(gate(&g, "harness stalls <=").is_none_or(|g| g.passed));
    }

    #[test]
    fn deadline_misses_over_the_bound_only_in_the_machines_windows_are_its_evidence() {
        // 30 misses in the window the 30 ms of steal opened: over a bound of 10, all the
        // machine's (measured), so the gate's failure is machine evidence, not a failure.
        let (mut s, p) = setup();
        s.timing_gates.max_deadline_misses = Some(10);
        let a = run_in(
            (s.clone(), p.clone()),
            steal_at_5s(30.0),
            0,
            0.0,
            0.0,
            |_, _| {},
        );
        assert_eq!(a.machine_window_misses(), 30);
        let g = a.gates(&s, "x", 0, &[]);
        let miss = gate(&g, "deadline misses <= 10").unwrap();
        assert!(!miss.passed);
        assert_eq!(
            miss.kind,
            crate::report::GateKind::MachineEvidence,
            "{miss:?}"
        );
        assert!(!miss.fails_the_run(), "{miss:?}");
        // The same misses without the steal: nothing says it was the machine, a failure.
        let a = run_in((s.clone(), p), steal_at_5s(10.0), 0, 0.0, 0.0, |_, _| {});
        assert_eq!(a.machine_window_misses(), 0);
        let g = a.gates(&s, "x", 0, &[]);
        let miss = gate(&g, "deadline misses <= 10").unwrap();
        assert!(!miss.passed);
        assert!(miss.fails_the_run(), "{miss:?}");
    }

    #[test]
    fn round_trips_over_the_p99_bound_only_in_the_machines_windows_are_its_evidence() {
        // 150 round trips of 900 us (1.5 % of the run: its p99 is over a bound of 100 us).
        let (mut s, p) = setup();
        s.timing_gates.max_round_trip_p99_us = Some(100.0);
        let slow_from = |k0: u64| {
            move |k: u64, r: &mut PeriodRecord| {
                if (k0..k0 + 150).contains(&k) {
                    r.command_rx_ns = r.sample_sent_ns + 900_000;
                }
            }
        };
        let judge = |steal_ms: f64, k0: u64| {
            let a = run_in(
                (s.clone(), p.clone()),
                steal_at_5s(steal_ms),
                0,
                0.0,
                0.0,
                slow_from(k0),
            );
            let g = a.gates(&s, "x", 0, &[]);
            let rt = gate(&g, "round trip p99 <= 100 us").unwrap().clone();
            assert!(!rt.passed, "{rt:?}");
            (a.machine_window_round_trips(), rt)
        };
        // Inside the window the 30 ms of steal opened (from 4.91 s to its recovery, 2 s
        // after 5.051 s): the machine's, so the failure is its evidence.
        let (m, rt) = judge(30.0, 5_100);
        assert_eq!(m.over, 150, "{m:?}");
        assert_eq!(rt.kind, crate::report::GateKind::MachineEvidence, "{rt:?}");
        assert!(!rt.fails_the_run(), "{rt:?}");
        assert!(
            rt.note.as_deref().unwrap().contains("150 of the 150"),
            "{rt:?}"
        );
        // The same round trips with no evidence (one tick of steal): a failure.
        let (m, rt) = judge(10.0, 5_100);
        assert_eq!(m.over, 0, "{m:?}");
        assert!(rt.fails_the_run(), "{rt:?}");
        // With the steal, but the slow round trips after the window closed: a failure.
        let (m, rt) = judge(30.0, 8_000);
        assert_eq!(m.over, 0, "{m:?}");
        assert!(rt.fails_the_run(), "{rt:?}");
    }

    #[test]
    fn a_gate_failed_only_inside_a_stall_window_is_inconclusive_not_a_failure() {
        // The stall at 5 s recovers; a second one (steal at 9.95 s) stops the controller to
        // the end of the run: the safe state from 9.98 s, never left. Its window is left out
        // of every other gate, which pass; its own recovery gate fails: the machine's.
        let mut steal = steal_at_5s(30.0);
        steal.push(StealInterval {
            from_ns: T0_NS + 9_940_000_000,
            to_ns: T0_NS + 10_000_000_000,
            steal_ms: vec![0.0, 30.0],
        });
        let a = run_with(steal, 0, 0.0, 0.0, |k, r| {
            if k >= 9960 {
                r.has_ctrl = false;
                r.command_rx_ns = 0;
                r.consecutive_misses = k - 9959;
                r.deadline_misses = 30 + k - 9959;
            }
            if k >= 9980 {
                r.flags |= TruthMsg::FLAG_SAFE_STATE;
                r.safe_state_entries = 2;
            }
        });
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 2, "{stalls:?}");
        assert!(stalls[0].recovered && !stalls[1].recovered, "{stalls:?}");
        let failed: Vec<_> = g.iter().filter(|g| !g.passed).collect();
        assert_eq!(failed.len(), 1, "{g:#?}");
        assert_eq!(failed[0].kind, crate::report::GateKind::MachineEvidence);
        assert!(failed[0].name.starts_with("harness stall at"), "{g:#?}");
        assert_eq!(
            crate::report::judge(&g, &crate::report::gate_failures(&g)),
            crate::verdict::Verdict::Inconclusive
        );
        assert_eq!(crate::verdict::Verdict::Inconclusive.exit_code(), 3);
        // The same run with a defect of its own (a failure besides) fails, and the stall's
        // gate is still no failure of it.
        assert!(crate::report::gate_failures(&g).is_empty());
        let own = [crate::verdict::Failure::Interrupted];
        assert_eq!(
            crate::report::judge(&g, &own),
            crate::verdict::Verdict::Fail
        );
    }

    #[test]
    fn a_late_plant_is_evidence_too_and_an_unrecovered_loop_fails() {
        // Off by 10 deg for 3 s after the trip: longer than the 2 s recovery.
        let a = run(Vec::new(), 5, 10f64.to_radians(), 8.05);
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1);
        assert!(
            stalls[0].evidence.contains("woke 5.0 ms late"),
            "{:?}",
            stalls[0]
        );
        // Its run-queue wait not measured: the harness's, not the machine's.
        assert_eq!(stalls[0].attribution, Attribution::Harness);
        assert!(!stalls[0].recovered);
        // The evidence covers the 5 ms the plant did not run: the stall opens at 4.995 s.
        assert!(!gate(&g, "harness stall at 4.995 s").unwrap().passed);
        // What lies after the window is judged by the tracking gate as ever.
        assert!(g
            .iter()
            .any(|g| g.name.contains("tracking error") && !g.passed));
    }

    /// The controller resumes at 5.030 s having found 29 samples queued (stale), its step of
    /// that period taking `compute_ns`.
    fn resume(compute_ns: u64) -> impl Fn(u64, &mut PeriodRecord) {
        move |k, r| {
            r.ctrl_compute_ns = 2_000;
            if k >= 5030 {
                r.rx_stale = 29;
            }
            if k == 5030 {
                r.ctrl_compute_ns = compute_ns;
            }
        }
    }

    /// [`resume`], with the evidence the controller sends: its steps' wall and CPU totals
    /// (2 us and 1.5 us a step, plus `extra_wall_ns`/`extra_cpu_ns` in the step of 5.000 s,
    /// whose own record is lost), and its thread's run-queue wait (`wait_ns` over the
    /// silence).
    fn measured(
        extra_wall_ns: u64,
        extra_cpu_ns: u64,
        wait_ns: u64,
    ) -> impl Fn(u64, &mut PeriodRecord) {
        move |k, r| {
            resume(3_000)(k, r);
            let (w, c, q) = if k >= 5030 {
                (extra_wall_ns, extra_cpu_ns, wait_ns)
            } else {
                (0, 0, 0)
            };
            r.ctrl_step_wall_total_ns = Some(k * 2_000 + w);
            r.ctrl_step_cpu_total_ns = Some(k * 1_500 + c);
            r.ctrl_cpu_ns = Some(1_500);
            r.ctrl_sched_wait_total_ns = Some(k * 100 + q);
            r.plant_sched_wait_total_ns = Some(k * 100);
        }
    }

    #[test]
    fn a_controller_thread_runnable_but_not_running_is_the_machines() {
        // Its thread waited 30 ms on a run queue over the 31 ms silence, its steps short.
        let a = run_with(Vec::new(), 0, 0.0, 0.0, measured(0, 0, 30_000_000));
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        assert!(gate(&g, "no safe state").unwrap().passed, "{g:#?}");
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1);
        let h = &stalls[0];
        assert_eq!(h.attribution, Attribution::Machine, "{h:?}");
        // From the controller's last telemetry (4.999 s): the safe state at 5.020 s is in it.
        assert!((h.start_s - 4.999).abs() < 1e-6, "{h:?}");
        assert!(h.evidence.contains("waited 31.0 ms"), "{h:?}");
        assert!((h.controller_sched_wait_ms - 30.0031).abs() < 1e-6, "{h:?}");
        assert!(h.recovered);
        assert_eq!(a.machine_windows().len(), 1);
    }

    #[test]
    fn a_silence_with_samples_queued_but_no_measured_wait_is_no_evidence() {
        // What used to be inferred (stale samples, short steps) is not a measurement.
        let a = run_with(Vec::new(), 0, 0.0, 0.0, resume(3_000));
        let (s, _) = setup();
        assert_eq!(a.harness_stalls().1, 0);
        assert!(
            !gate(&a.gates(&s, "x", 0, &[]), "no safe state")
                .unwrap()
                .passed
        );
    }

    #[test]
    fn a_controller_blocked_in_its_own_step_is_the_controllers_even_in_a_plant_stall() {
        // Its step at 5.000 s took 30 ms of wall time, 0.1 ms of CPU, with 0.1 ms of run-queue
        // wait: blocked in its own code. The plant woke 5 ms late at 5.000 s too (harness
        // evidence that opens a window first): the controller's evidence makes the window
        // the controller's, and its misses and safe state are reported.
        let a = run_with(
            Vec::new(),
            5,
            0.0,
            0.0,
            measured(30_000_000, 100_000, 100_000),
        );
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        assert!(!gate(&g, "no safe state").unwrap().passed, "{g:#?}");
        assert_eq!(a.unexpected_safe_states().len(), 1);
        assert!(!gate(&g, "consecutive deadline misses").unwrap().passed);
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 0, "{stalls:?}");
        let h = &stalls[0];
        assert_eq!(h.attribution, Attribution::Controller, "{h:?}");
        assert!((h.controller_step_wall_ms - 30.062).abs() < 1e-6, "{h:?}");
        assert!(h.controller_step_cpu_ms.is_some_and(|c| c < 1.0), "{h:?}");
        assert!(h.evidence.contains("steps took 30.1 ms"), "{h:?}");
        assert!(a.machine_windows().is_empty());
        assert!(gate(&g, "harness stall at").is_none(), "{g:#?}");
    }

    #[test]
    fn a_controller_step_preempted_on_a_run_queue_is_the_machines() {
        // The same 30 ms step, but 29 ms of it on a run queue: the machine's.
        let a = run_with(
            Vec::new(),
            0,
            0.0,
            0.0,
            measured(30_000_000, 100_000, 29_000_000),
        );
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1, "{stalls:?}");
        assert_eq!(stalls[0].attribution, Attribution::Machine);
    }

    #[test]
    fn a_late_plant_is_the_machines_when_its_run_queue_wait_explains_it_else_the_harness() {
        let late = |wait_ns: u64| {
            run_with(Vec::new(), 5, 0.0, 0.0, move |k, r| {
                r.plant_sched_wait_total_ns = Some(if k >= 5000 { wait_ns } else { 0 });
            })
        };
        let (stalls, _) = late(4_000_000).harness_stalls();
        assert_eq!(stalls[0].attribution, Attribution::Machine, "{stalls:?}");
        assert!((stalls[0].plant_sched_wait_ms - 4.0).abs() < 1e-9);
        let (stalls, _) = late(100_000).harness_stalls();
        assert_eq!(stalls[0].attribution, Attribution::Harness, "{stalls:?}");
    }

    #[test]
    fn a_link_faults_misses_are_the_links_a_sensor_faults_are_not() {
        // 30 misses in a row at 5 s (no safe state here: the plant's flags cleared).
        let gates_with = |fault: faults::Fault| {
            let (mut s, p) = setup();
            s.faults = vec![fault_entry(4.9, 0.2, fault)];
            let a = run_in((s.clone(), p), Vec::new(), 0, 0.0, 0.0, |_, r| {
                r.flags &= !TruthMsg::FLAG_SAFE_STATE;
            });
            a.gates(&s, "x", 0, &[])
        };
        let g = gates_with(faults::Fault::LinkDrop {
            direction: faults::Direction::Both,
            probability: 0.3,
        });
        assert!(
            gate(&g, "consecutive deadline misses").unwrap().passed,
            "{g:#?}"
        );
        let g = gates_with(faults::Fault::EncoderStuck {
            axis: plant_emulator::Axis::P,
        });
        assert!(!gate(&g, "consecutive deadline misses").unwrap().passed);
    }

    #[test]
    fn the_judged_fraction_leaves_out_settle_and_the_faults_windows() {
        // settle_s 1 s, one fault 4.9 s + 0.2 s + 2 s recovery: 6.8 s of 10 s judged.
        let (mut s, p) = setup();
        s.faults = vec![fault_entry(
            4.9,
            0.2,
            faults::Fault::LinkDelay { delay_us: 300.0 },
        )];
        let mut a = Analyzer::new(&s, &p, 10.0);
        for k in 0..10_000 {
            a.push(record(&p, k, 0.0));
        }
        a.finish();
        let f = a.judged_fraction().unwrap();
        assert!((f - 0.68).abs() < 2e-3, "{f}");
    }

    #[test]
    fn a_controller_whose_own_step_took_the_time_is_not_excused() {
        // The step that resumed took 25 ms: the law's time, not the machine's.
        let a = run_with(Vec::new(), 0, 0.0, 0.0, resume(25_000_000));
        let (s, _) = setup();
        let g = a.gates(&s, "x", 0, &[]);
        assert!(!gate(&g, "no safe state").unwrap().passed);
        assert_eq!(a.harness_stalls().1, 0);
    }

    #[test]
    fn steal_that_touched_nothing_is_not_a_stall() {
        let (s, p) = setup();
        let mut a = Analyzer::new(&s, &p, 10.0).with_steal(steal_at_5s(40.0));
        for k in 0..10_000 {
            a.push(record(&p, k, 0.0));
        }
        a.finish();
        assert_eq!(a.harness_stalls().1, 0);
        assert!(a.gates(&s, "x", 0, &[]).iter().all(|g| g.passed));
    }

    #[test]
    fn a_controller_a_hang_fault_stopped_is_the_faults_not_a_harness_stall() {
        // The same silence and resumption with stale samples, but a controller_hang fault
        // stopped it (SIGSTOP at 5.000 s for 30 ms): the fault's, judged by its recovery.
        let (mut s, p) = setup();
        s.faults = vec![fault_entry(5.0, 0.03, faults::Fault::ControllerHang {})];
        let a = run_in((s.clone(), p), Vec::new(), 0, 0.0, 0.0, resume(3_000));
        assert_eq!(a.harness_stalls().1, 0, "{:?}", a.harness_stalls());
        let g = a.gates(&s, "x", 0, &[]);
        assert!(gate(&g, "no safe state").unwrap().passed, "{g:#?}");
    }

    /// The setup with one fault that stops nothing and excuses the tracking: a 0.3 s gyro
    /// noise burst on A from 6.0 s, inside the 2 s recovery window of the stall at 5 s.
    fn setup_with_a_noise_burst_at_6s() -> (Scenario, RunPlan) {
        let (mut s, p) = setup();
        s.faults = vec![fault_entry(
            6.0,
            0.3,
            faults::Fault::NoiseBurst {
                axis: scenarios::doc::Axis::A,
                gyro_noise_dps: 1.0,
                encoder_noise_counts: 0.0,
            },
        )];
        (s, p)
    }

    /// Found by CI: an 8.5 ms harness stall at 83.2 s, a gyro dropout scheduled at 85.0 s
    /// inside the stall's 2 s recovery window, and the stall's recovery gate failed on the
    /// fault's tracking errors. A fault that begins after the stall keeps its periods.
    #[test]
    fn a_fault_that_begins_inside_a_stalls_recovery_window_keeps_its_own_periods() {
        let (s, p) = setup_with_a_noise_burst_at_6s();
        // The plant 5 ms late at 5 s, the loop off by 10 deg until 5.2 s (the stall's, back
        // within 0.2 s), then off again from the fault's start to 7.5 s: past the stall's
        // window (it ends near 7.0 s), inside the fault's.
        let fault_error = |k: u64, r: &mut PeriodRecord| {
            if (6000..7500).contains(&k) {
                for a in r.axes.values_mut() {
                    a.plant.angle_rad += 10f64.to_radians();
                    a.plant.measured_angle_rad += 10f64.to_radians();
                }
            }
        };
        let a = run_in(
            (s.clone(), p),
            Vec::new(),
            5,
            10f64.to_radians(),
            5.2,
            fault_error,
        );
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1, "{stalls:?}");
        assert!(stalls[0].recovered, "{:?}", stalls[0]);
        let g = a.gates(&s, "x", 0, &[]);
        assert!(gate(&g, "harness stall at").unwrap().passed, "{g:#?}");
        // The fault's own recovery judges its periods: back 1.2 s after its end.
        let f = &a.faults(&[], 20, 500)[0];
        assert!(f.recovery_time_s.is_some_and(|r| r > 1.0), "{f:?}");
    }

    /// The stall still out of bounds when a later fault begins: that excursion is the
    /// stall's, followed through the fault's periods to its end and judged on the stall's
    /// own deadline (its end + 2 s, about 7.05 s): back at 6.5 s it recovered; still out at
    /// 8.0 s it did not, though the fault's later deadline (6.3 + 2 s) would have excused it.
    #[test]
    fn a_stall_still_out_of_bounds_when_a_fault_begins_is_judged_on_its_own_deadline() {
        let (s, p) = setup_with_a_noise_burst_at_6s();
        for (off_until_s, recovered) in [(6.5, true), (8.0, false)] {
            // The plant 5 ms late at 5 s, the loop off by 10 deg from 5.02 s on.
            let a = run_in(
                (s.clone(), p.clone()),
                Vec::new(),
                5,
                10f64.to_radians(),
                off_until_s,
                |_, _| {},
            );
            let (stalls, n) = a.harness_stalls();
            assert_eq!(n, 1, "{stalls:?}");
            let h = &stalls[0];
            assert_eq!(h.recovered, recovered, "off until {off_until_s} s: {h:?}");
            // Recovered: last out of bounds at 6.499 s, 1.449 s after its end (5.05 s); not
            // recovered: out of bounds until its deadline, where the window closes.
            let t = h.recovery_time_s.expect("measured");
            let want = if recovered { 1.449 } else { h.recovery_s };
            assert!((t - want).abs() < 0.01, "{h:?}");
            let g = a.gates(&s, "x", 0, &[]);
            let sg = gate(&g, "harness stall at").unwrap();
            assert_eq!(sg.passed, recovered, "{sg:#?}");
            // The followed excursion is the stall's alone: not charged to the fault.
            let f = &a.faults(&[], 20, 500)[0];
            if recovered {
                assert_eq!(f.recovery_time_s, Some(0.0), "{f:?}");
            }
        }
    }

    /// In the periods a later fault holds, the fault's safe state never moves the stall's
    /// end (and its deadline), and new evidence there rejoins the stall: the machine's
    /// excursion after it is the stall's, not charged to the fault.
    #[test]
    fn a_faults_safe_state_never_moves_a_stalls_end_and_new_evidence_rejoins_it() {
        let (s, p) = setup_with_a_noise_burst_at_6s();
        // A safe state from 6.0 s to 6.1 s, inside the noise burst's periods.
        let a = run_in((s.clone(), p.clone()), Vec::new(), 5, 0.0, 0.0, |k, r| {
            if (6000..6100).contains(&k) {
                r.flags |= TruthMsg::FLAG_SAFE_STATE;
                r.safe_state_entries = 2;
            }
            if k >= 6100 {
                r.safe_state_entries = 2;
                r.safe_state_exits = 2;
            }
        });
        let (stalls, _) = a.harness_stalls();
        let end = stalls[0].end_s.expect("ended");
        assert!((end - 5.05).abs() < 0.002, "{:?}", stalls[0]);
        // The plant 5 ms late again at 6.5 s (the stall still open), the loop off by 10 deg
        // from 6.52 s to 6.7 s: the stall's (rejoined), so the fault's recovery is clean.
        let a = run_in((s, p), Vec::new(), 5, 0.0, 0.0, |k, r| {
            if k == 6500 {
                r.wake_ns += 5_000_000;
            }
            if (6520..6700).contains(&k) {
                for ax in r.axes.values_mut() {
                    ax.plant.angle_rad += 10f64.to_radians();
                    ax.plant.measured_angle_rad += 10f64.to_radians();
                }
            }
        });
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1, "{stalls:?}");
        assert!(stalls[0].end_s.is_some_and(|e| e > 6.5), "{:?}", stalls[0]);
        let f = &a.faults(&[], 20, 500)[0];
        assert_eq!(f.recovery_time_s, Some(0.0), "{f:?}");
    }

    /// The periods a later fault holds are the fault's in every count: their misses are not
    /// the window's, and their round trips are not the machine's evidence. 30 ms of steal at
    /// 5 s opens a machine window to about 7.05 s; the noise burst from 6.0 s holds the
    /// periods from there; 150 slow round trips and 10 misses at 6.1 s are the fault's.
    #[test]
    fn the_counts_of_the_periods_a_later_fault_holds_are_not_the_stalls() {
        let (mut s, p) = setup_with_a_noise_burst_at_6s();
        s.timing_gates.max_round_trip_p99_us = Some(100.0);
        let judge = |k0: u64| {
            let a = run_in(
                (s.clone(), p.clone()),
                steal_at_5s(30.0),
                0,
                0.0,
                0.0,
                move |k, r: &mut PeriodRecord| {
                    if (k0..k0 + 150).contains(&k) {
                        r.command_rx_ns = r.sample_sent_ns + 900_000;
                    }
                    r.deadline_misses += k.saturating_sub(k0).min(10);
                },
            );
            let g = a.gates(&s, "x", 0, &[]);
            let rt = gate(&g, "round trip p99 <= 100 us").unwrap().clone();
            let (stalls, _) = a.harness_stalls();
            (
                a.machine_window_round_trips(),
                rt,
                stalls[0].deadline_misses,
            )
        };
        // Inside the window, before the fault: the machine's (as before).
        let (m, rt, misses) = judge(5_100);
        assert_eq!(m.over, 150, "{m:?}");
        assert!(!rt.fails_the_run(), "{rt:?}");
        assert_eq!(misses, 30 + 10);
        // Inside the window, in the fault's periods: the fault's, so the gate fails the run.
        let (m, rt, misses) = judge(6_100);
        assert_eq!(m.over, 0, "{m:?}");
        assert!(rt.fails_the_run(), "{rt:?}");
        assert_eq!(misses, 30, "the stall's own 30 misses only");
    }

    #[test]
    fn a_host_stall_inside_a_link_fault_is_the_stalls_to_judge_not_the_faults() {
        // A link_delay from 4.9 s to 5.1 s (it stops nothing), and inside it the steal at 5 s
        // that trips the watchdog; the loop is off by 10 deg until 6.5 s.
        let (mut s, p) = setup();
        s.faults = vec![fault_entry(
            4.9,
            0.2,
            faults::Fault::LinkDelay { delay_us: 300.0 },
        )];
        let a = run_in(
            (s.clone(), p),
            steal_at_5s(30.0),
            0,
            10f64.to_radians(),
            6.5,
            |_, _| {},
        );
        let (stalls, n) = a.harness_stalls();
        assert_eq!(n, 1, "{stalls:?}");
        assert!(stalls[0].recovered, "{:?}", stalls[0]);
        let g = a.gates(&s, "x", 0, &[]);
        // The safe state is the stall's, not unexplained; the fault's recovery is not charged
        // with the stall's periods.
        assert!(gate(&g, "no safe state").unwrap().passed, "{g:#?}");
        let f = &a.faults(&[], 20, 500)[0];
        assert!(f.recovered, "{f:?}");
        assert_eq!(f.recovery_time_s, Some(0.0), "{f:?}");
        assert!(g.iter().all(|g| g.passed), "{g:#?}");
    }

    #[test]
    fn a_torque_loss_is_seen_in_what_the_drive_delivered_of_the_demand() {
        // A torque_loss of half on A from 4 s to 5 s: the truth's applied demand is half the
        // controller's demand there, and the loop's tracking does not change.
        let (mut s, p) = setup();
        s.faults = vec![fault_entry(
            4.0,
            1.0,
            faults::Fault::TorqueLoss {
                axis: plant_emulator::Axis::A,
                fraction: 0.5,
            },
        )];
        let mut a = Analyzer::new(&s, &p, 10.0);
        for k in 0..8_000u64 {
            let mut r = record(&p, k, 0.0);
            let a_axis = r.axes.get_mut("A").expect("A");
            a_axis.u = 0.8;
            a_axis.applied_u = if (4000..5000).contains(&k) { 0.4 } else { 0.8 };
            a.push(r);
        }
        a.finish();
        let f = &a.faults(&[], 20, 500)[0];
        assert!(f.detected, "{f:?}");
        assert!(
            f.observed.contains("delivered 50.0 % of the demand"),
            "{f:?}"
        );
        assert!(f.recovered, "{f:?}");
    }
}
