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

use std::collections::BTreeMap;

use bridge::stats::{LatencyHistogram, LatencySummary};
use bridge::wire::{TruthMsg, AXES};
use faults::{Fault, FaultEntry};
use serde::{Deserialize, Serialize};

use super::record::PeriodRecord;
use crate::doc::{AxisName, Scenario};
use crate::report::GateResult;
use crate::runner::RunPlan;

/// Buckets of the plots' envelopes (two points each).
pub const PLOT_BUCKETS: usize = 1500;
const NAMES: [&str; AXES] = ["A", "R", "P"];
/// The window before a fault that its effect is compared with, s.
const PRE_WINDOW_S: f64 = 1.0;

/// What the harness observed during one fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultObservation {
    /// Index in the scenario's `faults`.
    pub index: usize,
    pub kind: String,
    pub class: String,
    pub label: String,
    pub axis: Option<String>,
    pub start_s: f64,
    pub duration_s: f64,
    pub recovery_s: f64,
    /// The parameters as the scenario gave them.
    pub params: serde_json::Value,
    /// The harness saw the fault's effect (see `observed` for what).
    pub detected: bool,
    /// What was seen, for people.
    pub observed: String,
    /// Counts over `[start, end + recovery]`: deadline misses, overruns, samples lost,
    /// duplicated, stale, corrupt messages dropped by the CRC checks.
    pub deadline_misses: u64,
    pub overruns: u64,
    pub lost_samples: u64,
    pub duplicate_samples: u64,
    pub stale_samples: u64,
    pub corrupt_dropped: u64,
    /// What the link faults did over `[start, end]`, in periods: dropped, duplicated,
    /// reordered, corrupted, delayed messages.
    pub injected: BTreeMap<String, u64>,
    /// Largest |tracking error| of the fault's axis (all axes for faults without one), deg,
    /// over `[start, end + recovery]`, and over the second before the fault.
    pub max_error_deg: f64,
    pub max_error_before_deg: f64,
    /// Largest |measured - true| angle, deg, and rate, deg/s, of the fault's axis during the
    /// fault, and before it.
    pub max_sensor_error_deg: f64,
    pub max_sensor_error_before_deg: f64,
    pub max_rate_error_dps: f64,
    pub max_rate_error_before_dps: f64,
    /// Largest round trip during the fault, us.
    pub max_round_trip_us: Option<f64>,
    /// The plant entered its safe state at this time, s, and the latency from the fault's
    /// start, ms (the watchdog's reaction); left it at this time, s.
    pub safe_state_entered_s: Option<f64>,
    pub watchdog_latency_ms: Option<f64>,
    pub safe_state_left_s: Option<f64>,
    /// Time after the fault's end until the loop was last out of bounds, s (0 = never after
    /// the end); `null` when the run ended before the recovery window closed.
    pub recovery_time_s: Option<f64>,
    pub recovered: bool,
    /// As the orchestrator logged it (process and bus faults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injection: Option<serde_json::Value>,
}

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

/// At most this many unexpected safe-state entries are listed (all are counted).
const MAX_LISTED: usize = 100;

/// The streaming state of one fault.
#[derive(Debug, Clone)]
struct FaultAcc {
    entry: FaultEntry,
    index: usize,
    recovery_s: f64,
    first: Option<PeriodRecord>,
    last: Option<PeriodRecord>,
    injected: [u64; 7],
    max_err: f64,
    max_err_before: f64,
    max_sensor: f64,
    max_sensor_before: f64,
    max_rate: f64,
    max_rate_before: f64,
    max_rt_ns: Option<u64>,
    safe_entered: Option<f64>,
    safe_left: Option<f64>,
    last_bad_s: Option<f64>,
    /// The last period seen in the window, and whether it was out of bounds.
    last_t: f64,
    last_was_bad: bool,
    window_closed: bool,
}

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

/// One plot's data: named envelopes.
#[derive(Debug, Clone)]
pub struct PlotData {
    pub name: &'static str,
    pub title: String,
    pub y_label: String,
    pub series: Vec<(String, plots::Decimator)>,
    pub hlines: Vec<(f64, String)>,
    pub log_y: bool,
}

/// The streaming analysis of a soak run.
#[derive(Debug)]
pub struct Analyzer {
    period_s: f64,
    settle_s: f64,
    references: [Option<controller::Reference>; AXES],
    bounds_rad: [Option<f64>; AXES],
    expect_safe_state: bool,
    h_rt: LatencyHistogram,
    h_wake: LatencyHistogram,
    h_compute: LatencyHistogram,
    max_consecutive: u64,
    max_consecutive_outside: u64,
    safe_periods: u64,
    no_ctrl: u64,
    unexpected_safe_s: Option<f64>,
    unexpected: Vec<UnexpectedSafeState>,
    /// Plant time and overrun counter at the controller's last telemetry.
    last_ctrl: (f64, u64),
    was_safe: bool,
    axes: [AxisAcc; AXES],
    faults: Vec<FaultAcc>,
    last: Option<PeriodRecord>,
    /// Round trip per period (for the jitter plot) and the axes' plots.
    pub plots: Vec<PlotData>,
}

fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

impl Analyzer {
    /// The analysis of `plan`'s run of scenario `s` lasting `duration_s`.
    pub fn new(s: &Scenario, plan: &RunPlan, duration_s: f64) -> Self {
        let soak = s.soak.clone().unwrap_or(crate::doc::SoakSpec {
            duration_s: None,
            max_tracking_error_deg: BTreeMap::new(),
            settle_s: 0.0,
            fault_recovery_s: 2.0,
            rearm_after_commands: None,
        });
        let mut bounds_rad = [None; AXES];
        for (name, b) in &soak.max_tracking_error_deg {
            bounds_rad[name.index()] = Some(b.to_radians());
        }
        let references = [0, 1, 2].map(|i| plan.laws[i].as_ref().map(|l| l.2.clone()));
        let dec = || plots::Decimator::new(0.0, duration_s, PLOT_BUCKETS);
        let mut plots = Vec::new();
        for i in 0..AXES {
            if plan.plant.axes[i].is_none() {
                continue;
            }
            let n = NAMES[i];
            let bound = bounds_rad[i].map(deg);
            plots.push(PlotData {
                name: "tracking",
                title: format!("{n}: reference and response"),
                y_label: "angle, deg".into(),
                series: vec![
                    (format!("{n} reference"), dec()),
                    (format!("{n} angle"), dec()),
                ],
                hlines: vec![],
                log_y: false,
            });
            plots.push(PlotData {
                name: "error",
                title: format!("{n}: tracking error"),
                y_label: "theta - theta_d, deg".into(),
                series: vec![(format!("{n} error"), dec())],
                hlines: bound
                    .map(|b| vec![(b, "bound".to_string()), (-b, "-bound".to_string())])
                    .unwrap_or_default(),
                log_y: false,
            });
            let phi = plan.plant.axes[i]
                .as_ref()
                .map(|a| match &a.dynamics {
                    plant_emulator::PlantModel::Reference(r) => r.phi_max,
                    plant_emulator::PlantModel::Physical(p) => p.motor.phi_max,
                })
                .unwrap_or(0.0);
            plots.push(PlotData {
                name: "control",
                title: format!("{n}: control input and its saturation"),
                y_label: "u, drive units".into(),
                series: vec![
                    (format!("{n} u (controller)"), dec()),
                    (format!("{n} u applied"), dec()),
                ],
                hlines: vec![(phi, "phi_max".into()), (-phi, "-phi_max".into())],
                log_y: false,
            });
            plots.push(PlotData {
                name: "sliding",
                title: format!("{n}: sliding variable and adaptive estimates"),
                y_label: "s, d_hat".into(),
                series: vec![
                    (format!("{n} s"), dec()),
                    (format!("{n} d0_hat"), dec()),
                    (format!("{n} d1_hat"), dec()),
                    (format!("{n} d2_hat"), dec()),
                ],
                hlines: vec![],
                log_y: false,
            });
        }
        plots.push(PlotData {
            name: "jitter",
            title: "Round trip and wake-up lateness over time".into(),
            y_label: "us".into(),
            series: vec![
                ("round trip".into(), dec()),
                ("plant wake lateness".into(), dec()),
            ],
            hlines: vec![],
            log_y: true,
        });
        // Faults scheduled after the end of a shortened run never happen: not listed.
        let faults = s
            .faults
            .iter()
            .enumerate()
            .filter(|(_, e)| e.start_s < duration_s)
            .map(|(index, e)| FaultAcc {
                recovery_s: e.recovery_s.unwrap_or(soak.fault_recovery_s),
                entry: e.clone(),
                index,
                first: None,
                last: None,
                injected: [0; 7],
                max_err: 0.0,
                max_err_before: 0.0,
                max_sensor: 0.0,
                max_sensor_before: 0.0,
                max_rate: 0.0,
                max_rate_before: 0.0,
                max_rt_ns: None,
                safe_entered: None,
                safe_left: None,
                last_bad_s: None,
                last_t: f64::NEG_INFINITY,
                last_was_bad: false,
                window_closed: false,
            })
            .collect();
        Self {
            period_s: plan.plant.period_ns as f64 * 1e-9,
            settle_s: soak.settle_s,
            references,
            bounds_rad,
            expect_safe_state: s.timing_gates.expect_safe_state,
            h_rt: LatencyHistogram::new(),
            h_wake: LatencyHistogram::new(),
            h_compute: LatencyHistogram::new(),
            max_consecutive: 0,
            max_consecutive_outside: 0,
            safe_periods: 0,
            no_ctrl: 0,
            unexpected_safe_s: None,
            unexpected: Vec::new(),
            last_ctrl: (0.0, 0),
            was_safe: false,
            axes: [AxisAcc::default(); AXES],
            faults,
            last: None,
            plots,
        }
    }

    fn plot(&mut self, name: &str, axis: Option<&str>, series: usize, t: f64, v: f64) {
        if let Some(p) = self
            .plots
            .iter_mut()
            .find(|p| p.name == name && axis.is_none_or(|a| p.title.starts_with(a)))
        {
            if let Some((_, d)) = p.series.get_mut(series) {
                d.push(t, v);
            }
        }
    }

    /// Takes one period.
    pub fn push(&mut self, mut r: PeriodRecord) {
        // A period without the controller's telemetry: its cumulative counters stand as last
        // seen (they are not zero).
        if let (false, Some(l)) = (r.has_ctrl, self.last.as_ref()) {
            r.rx_gaps = l.rx_gaps;
            r.rx_duplicates = l.rx_duplicates;
            r.rx_stale = l.rx_stale;
            r.rx_corrupt = l.rx_corrupt;
        }
        let t = r.t_s;
        let safe = r.flags & TruthMsg::FLAG_SAFE_STATE != 0;
        if let Some(rt) = r.round_trip_ns() {
            self.h_rt.record(rt);
            self.plot("jitter", None, 0, t, rt as f64 * 1e-3);
        }
        if r.planned_ns != 0 {
            let late = r.wake_ns.saturating_sub(r.planned_ns);
            self.h_wake.record(late);
            self.plot("jitter", None, 1, t, (late as f64 * 1e-3).max(0.1));
        }
        if r.has_ctrl {
            self.h_compute.record(r.ctrl_compute_ns);
        } else {
            self.no_ctrl += 1;
        }
        self.max_consecutive = self.max_consecutive.max(r.consecutive_misses);
        if safe {
            self.safe_periods += 1;
        }
        // Tracking error per axis, against the scenario's reference.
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
            let e = a.angle_rad - rs.pos_rad;
            err_rad[i] = Some(e);
            if self.bounds_rad[i].is_some_and(|b| e.abs() > b) {
                bad = true;
            }
            let n = NAMES[i];
            self.plot("tracking", Some(n), 0, t, deg(rs.pos_rad));
            self.plot("tracking", Some(n), 1, t, deg(a.angle_rad));
            self.plot("error", Some(n), 0, t, deg(e));
            if r.has_ctrl {
                self.plot("control", Some(n), 0, t, a.u);
            }
            self.plot("control", Some(n), 1, t, a.applied_u);
            if r.has_ctrl {
                self.plot("sliding", Some(n), 0, t, a.s);
                for j in 0..3 {
                    self.plot("sliding", Some(n), 1 + j, t, a.d_hat[j]);
                }
            }
        }
        // Which faults' windows this period is in. A fault's recovery is judged until a later
        // fault starts: what that one does is its own.
        let spans: Vec<(f64, f64)> = self
            .faults
            .iter()
            .map(|f| (f.entry.start_s, f.entry.end_s()))
            .collect();
        let mut in_window = false;
        let mut in_safe_window = false;
        for f in &mut self.faults {
            let e = &f.entry;
            let end = e.end_s();
            let axis = e.fault.axis().map(|a| a.index());
            let err_of = |i: Option<usize>| -> f64 {
                match i {
                    Some(i) => err_rad[i].map_or(0.0, f64::abs),
                    None => err_rad.iter().flatten().fold(0.0, |m, e| m.max(e.abs())),
                }
            };
            let sensor_of = |i: Option<usize>| -> (f64, f64) {
                let ax = i.and_then(|i| r.axes.get(NAMES[i]));
                ax.map_or((0.0, 0.0), |a| {
                    (
                        (a.measured_angle_rad - a.angle_rad).abs(),
                        (a.measured_rate_rad_s - a.rate_rad_s).abs(),
                    )
                })
            };
            if t >= e.start_s - PRE_WINDOW_S && t < e.start_s {
                f.max_err_before = f.max_err_before.max(err_of(axis));
                let (sa, sr) = sensor_of(axis);
                f.max_sensor_before = f.max_sensor_before.max(sa);
                f.max_rate_before = f.max_rate_before.max(sr);
            }
            let window_end = end + f.recovery_s;
            if t < e.start_s || t > window_end {
                if t > window_end {
                    f.window_closed = true;
                }
                continue;
            }
            in_window = true;
            if e.fault.expects_safe_state() {
                in_safe_window = true;
            }
            if f.first.is_none() {
                f.first = self.last.clone().or_else(|| Some(r.clone()));
            }
            f.last = Some(r.clone());
            f.max_err = f.max_err.max(err_of(axis));
            if t < end {
                let (sa, sr) = sensor_of(axis);
                f.max_sensor = f.max_sensor.max(sa);
                f.max_rate = f.max_rate.max(sr);
                if let Some(rt) = r.round_trip_ns() {
                    f.max_rt_ns = Some(f.max_rt_ns.map_or(rt, |m| m.max(rt)));
                }
                for (b, n) in f.injected.iter_mut().enumerate() {
                    if r.link_events & (1 << b) != 0 {
                        *n += 1;
                    }
                }
            }
            if safe && f.safe_entered.is_none() {
                f.safe_entered = Some(t);
            }
            if !safe && f.safe_entered.is_some() && f.safe_left.is_none() {
                f.safe_left = Some(t);
            }
            let later_active = spans
                .iter()
                .any(|(s0, e0)| *s0 > e.start_s && t >= *s0 && t < *e0 + f.recovery_s);
            if later_active {
                continue;
            }
            if t >= end && bad {
                f.last_bad_s = Some(t);
            }
            f.last_t = t;
            f.last_was_bad = bad;
        }
        if !in_safe_window {
            self.max_consecutive_outside = self.max_consecutive_outside.max(r.consecutive_misses);
        }
        if safe && !in_safe_window && !self.expect_safe_state {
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
        if r.has_ctrl {
            self.last_ctrl = (t, r.overruns);
        }
        // Tracking outside the faults.
        for i in 0..AXES {
            let Some(e) = err_rad[i] else { continue };
            let a = &mut self.axes[i];
            a.n_all += 1;
            a.max_abs_all = a.max_abs_all.max(e.abs());
            if r.axes
                .get(NAMES[i])
                .is_some_and(|x| x.status & plant_emulator::status::SATURATED != 0)
            {
                a.saturated += 1;
            }
            if !in_window && t >= self.settle_s {
                a.n += 1;
                a.sum_sq += e * e;
                a.sum_abs += e.abs();
                a.max_abs = a.max_abs.max(e.abs());
            }
        }
        self.last = Some(r);
    }

    /// The run's timing.
    pub fn timing(&self) -> SoakTiming {
        let l = self.last.clone().unwrap_or_default();
        SoakTiming {
            periods: self
                .axes
                .iter()
                .map(|a| a.n_all)
                .max()
                .unwrap_or(0)
                .max(self.last.as_ref().map_or(0, |r| r.k + 1)),
            round_trip_us: self.h_rt.summary(),
            plant_wake_lateness_us: self.h_wake.summary(),
            controller_compute_us: self.h_compute.summary(),
            deadline_misses: l.deadline_misses,
            overruns: l.overruns,
            late_commands: l.late_commands,
            max_consecutive_misses: self.max_consecutive,
            lost_samples: l.rx_gaps,
            duplicate_samples: l.rx_duplicates,
            stale_samples: l.rx_stale,
            corrupt_dropped: l.rx_corrupt + l.rejected_commands,
            safe_state_entries: l.safe_state_entries,
            safe_state_exits: l.safe_state_exits,
            safe_state_periods: self.safe_periods,
            periods_without_controller: self.no_ctrl,
        }
    }

    /// The safe-state entries outside the faults that expect one (the first 100).
    pub fn unexpected_safe_states(&self) -> &[UnexpectedSafeState] {
        &self.unexpected
    }

    /// The round-trip histogram, for the latency plot.
    pub fn round_trip_histogram(&self) -> &LatencyHistogram {
        &self.h_rt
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

    /// What was observed of every fault; `injections` are the orchestrator's logs.
    pub fn faults(
        &self,
        injections: &[serde_json::Value],
        safe_after_misses: u64,
        deadline_us: u64,
    ) -> Vec<FaultObservation> {
        let names = [
            "samples_dropped",
            "commands_dropped",
            "samples_duplicated",
            "samples_reordered",
            "samples_corrupted",
            "commands_corrupted",
            "commands_delayed",
        ];
        self.faults
            .iter()
            .map(|f| {
                let e = &f.entry;
                let (a, b) = (
                    f.first.clone().unwrap_or_default(),
                    f.last.clone().unwrap_or_default(),
                );
                let d = |x: fn(&PeriodRecord) -> u64| x(&b).saturating_sub(x(&a));
                let misses = d(|r| r.deadline_misses);
                let overruns = d(|r| r.overruns);
                let lost = d(|r| r.rx_gaps);
                let dup = d(|r| r.rx_duplicates);
                let stale = d(|r| r.rx_stale);
                let corrupt = d(|r| r.rx_corrupt) + d(|r| r.rejected_commands);
                let injected: BTreeMap<String, u64> = names
                    .iter()
                    .zip(f.injected.iter())
                    .filter(|(_, n)| **n > 0)
                    .map(|(k, n)| (k.to_string(), *n))
                    .collect();
                let inj_corrupt = f.injected[4] + f.injected[5];
                let injection = injections
                    .iter()
                    .find(|v| v["index"].as_u64() == Some(f.index as u64))
                    .cloned();
                let start_actual = injection
                    .as_ref()
                    .and_then(|v| v["injected_at_s"].as_f64())
                    .unwrap_or(e.start_s);
                let watchdog_ms = f
                    .safe_entered
                    .filter(|_| e.fault.is_process())
                    .map(|t| (t - start_actual) * 1e3);
                let bound_ms = (safe_after_misses as f64 * self.period_s
                    + deadline_us as f64 * 1e-6)
                    * 1e3;
                let (detected, observed) = match &e.fault {
                    Fault::LinkDrop { .. } | Fault::LinkBurstLoss {} => (
                        lost > 0 || misses > 0,
                        format!("{lost} samples lost at the controller, {misses} commands missed at the plant"),
                    ),
                    Fault::LinkDelay { delay_us } => {
                        let rt = f.max_rt_ns.map(|x| x as f64 * 1e-3);
                        (
                            rt.is_some_and(|x| x >= *delay_us) || misses > 0,
                            format!(
                                "largest round trip {} us (delay {delay_us} us), {misses} deadline misses",
                                rt.map_or("-".into(), |x| format!("{x:.0}"))
                            ),
                        )
                    }
                    Fault::LinkDuplicate { .. } => (
                        dup > 0,
                        format!("{dup} duplicate samples seen and discarded by the controller"),
                    ),
                    Fault::LinkReorder { .. } => (
                        dup + stale > 0,
                        format!("{} out-of-order samples discarded by the controller ({dup} older than the newest, {stale} stale)", dup + stale),
                    ),
                    Fault::LinkCorrupt { .. } => (
                        corrupt > 0,
                        format!("{inj_corrupt} messages corrupted, {corrupt} dropped by the CRC checks"),
                    ),
                    Fault::EncoderStuck { .. }
                    | Fault::EncoderJump { .. }
                    | Fault::GyroBiasStep { .. }
                    | Fault::GyroDropout { .. }
                    | Fault::NoiseBurst { .. } => {
                        let angle = f.max_sensor > 2.0 * f.max_sensor_before + 1e-9;
                        let rate = f.max_rate > 2.0 * f.max_rate_before + 1e-9;
                        (
                            angle || rate,
                            format!(
                                "|measured - true|: angle {:.4} deg (before {:.4}), rate {:.3} deg/s (before {:.3})",
                                deg(f.max_sensor),
                                deg(f.max_sensor_before),
                                deg(f.max_rate),
                                deg(f.max_rate_before)
                            ),
                        )
                    }
                    Fault::TorqueLoss { .. }
                    | Fault::SaturationDrop { .. }
                    | Fault::InertiaStep { .. }
                    | Fault::FrictionIncrease { .. }
                    | Fault::TorquePulse { .. } => (
                        f.max_err > 1.5 * f.max_err_before + 1e-6,
                        format!(
                            "largest tracking error {:.4} deg (the second before: {:.4} deg)",
                            deg(f.max_err),
                            deg(f.max_err_before)
                        ),
                    ),
                    Fault::ControllerHang {} | Fault::ControllerCrash { .. } => (
                        f.safe_entered.is_some(),
                        match (watchdog_ms, f.safe_left) {
                            (Some(ms), left) => format!(
                                "watchdog: safe state {ms:.1} ms after the fault (bound {bound_ms:.1} ms){}",
                                left.map_or("; never left".into(), |t| format!("; left at {t:.3} s"))
                            ),
                            (None, _) => format!("no safe-state entry; {misses} deadline misses"),
                        },
                    ),
                    Fault::CanErrorFrames { .. } | Fault::CanBusOff {} => (
                        misses > 0 || f.safe_entered.is_some(),
                        format!("{misses} deadline misses, {lost} samples lost"),
                    ),
                };
                // Judged when the recovery window closed; a run that ended inside it is
                // judged by its last period: the fault over and the loop within bounds.
                let ended_ok = f.last_t >= e.end_s() && !f.last_was_bad;
                let judged = f.window_closed || ended_ok;
                let recovery_time_s =
                    judged.then(|| f.last_bad_s.map_or(0.0, |t| (t - e.end_s()).max(0.0)));
                let recovered = judged
                    && f.last_bad_s
                        .is_none_or(|t| t + self.period_s < e.end_s() + f.recovery_s);
                FaultObservation {
                    index: f.index,
                    kind: e.fault.kind().into(),
                    class: e.fault.class().into(),
                    label: e.name(),
                    axis: e.fault.axis().map(|a| NAMES[a.index()].to_string()),
                    start_s: e.start_s,
                    duration_s: e.duration_s,
                    recovery_s: f.recovery_s,
                    params: serde_json::to_value(&e.fault)
                        .ok()
                        .and_then(|v| v.as_object().and_then(|o| o.values().next().cloned()))
                        .unwrap_or_default(),
                    detected,
                    observed,
                    deadline_misses: misses,
                    overruns,
                    lost_samples: lost,
                    duplicate_samples: dup,
                    stale_samples: stale,
                    corrupt_dropped: corrupt,
                    injected,
                    max_error_deg: deg(f.max_err),
                    max_error_before_deg: deg(f.max_err_before),
                    max_sensor_error_deg: deg(f.max_sensor),
                    max_sensor_error_before_deg: deg(f.max_sensor_before),
                    max_rate_error_dps: deg(f.max_rate),
                    max_rate_error_before_dps: deg(f.max_rate_before),
                    max_round_trip_us: f.max_rt_ns.map(|x| x as f64 * 1e-3),
                    safe_state_entered_s: f.safe_entered,
                    watchdog_latency_ms: watchdog_ms,
                    safe_state_left_s: f.safe_left,
                    recovery_time_s,
                    recovered,
                    injection,
                }
            })
            .collect()
    }

    /// The soak's gates: tracking per axis, recovery after each fault, no corruption
    /// missed, the safe state only where expected.
    pub fn gates(
        &self,
        s: &Scenario,
        label: &str,
        seed: u64,
        faults: &[FaultObservation],
    ) -> Vec<GateResult> {
        let mut out = Vec::new();
        let mut push =
            |name: String, value: Option<f64>, min: Option<f64>, max: Option<f64>, passed: bool| {
                out.push(GateResult {
                    name,
                    gate_index: None,
                    run_label: label.to_string(),
                    seed,
                    value,
                    max,
                    min,
                    passed,
                });
            };
        let axes = self.axes();
        if let Some(sk) = &s.soak {
            for (name, bound) in &sk.max_tracking_error_deg {
                let v = axes
                    .get(name.as_str())
                    .and_then(|a| a.max_tracking_error_deg);
                push(
                    format!(
                        "{} tracking error <= {bound} deg outside the faults",
                        name.as_str()
                    ),
                    v,
                    None,
                    Some(*bound),
                    v.is_some_and(|v| v <= *bound),
                );
            }
        }
        match (self.unexpected_safe_s, self.expect_safe_state) {
            (_, true) => push(
                "the plant enters its safe state (expected)".into(),
                Some(self.timing().safe_state_entries as f64),
                Some(1.0),
                None,
                self.timing().safe_state_entries >= 1,
            ),
            (t, false) => push(
                format!(
                    "no safe state outside the faults that expect one ({} entries{})",
                    self.unexpected.len(),
                    t.map_or(String::new(), |t| format!(", the first at {t:.3} s"))
                ),
                t,
                None,
                None,
                t.is_none(),
            ),
        }
        for f in faults {
            push(
                format!(
                    "faults[{}] {} at {} s: recovered within {} s",
                    f.index, f.label, f.start_s, f.recovery_s
                ),
                f.recovery_time_s,
                None,
                Some(f.recovery_s),
                f.recovered,
            );
            if f.kind == "link_corrupt" {
                let injected = f.injected.get("samples_corrupted").copied().unwrap_or(0)
                    + f.injected.get("commands_corrupted").copied().unwrap_or(0);
                push(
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
        let t = self.timing();
        let g = &s.timing_gates;
        if let Some(m) = g.max_consecutive_misses {
            // Misses inside the process faults' windows are the faults themselves.
            push(
                format!("consecutive deadline misses <= {m} outside controller faults"),
                Some(self.max_consecutive_outside(faults) as f64),
                None,
                Some(m as f64),
                self.max_consecutive_outside(faults) <= m,
            );
        }
        if let Some(m) = g.max_round_trip_p99_us {
            let v = t.round_trip_us.p99;
            push(
                format!("round trip p99 <= {m} us"),
                v,
                None,
                Some(m),
                v.is_some_and(|v| v <= m),
            );
        }
        if let Some(m) = g.max_deadline_misses {
            let v = t.deadline_misses;
            push(
                format!("deadline misses <= {m}"),
                Some(v as f64),
                None,
                Some(m as f64),
                v <= m,
            );
        }
        out
    }

    /// Longest run of consecutive misses seen outside the windows of the faults that stop
    /// the loop (a controller hang or crash, a burst of loss, a bus-off: judged by recovery).
    fn max_consecutive_outside(&self, _faults: &[FaultObservation]) -> u64 {
        self.max_consecutive_outside
    }
}

/// Axis names used by the records.
pub fn axis_name(a: AxisName) -> &'static str {
    NAMES[a.index()]
}
