//! The faults' windows: what the harness observed of each fault of the scenario over
//! `[start, end + recovery]` (and the second before it), streamed, and the typed evidence
//! each fault kind judges (`faults::FaultEvidence`, `Fault::detect`).

use std::collections::BTreeMap;

use faults::FaultEntry;
use serde::{Deserialize, Serialize};

use super::{deg, Analyzer, NAMES};
use crate::soak::record::PeriodRecord;
use transport::wire::AXES;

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
    /// Over CAN: error frames and interface-down events the bridge's bus monitor saw.
    // Default: `report.json` files written before the key existed lack it (this and the next).
    #[serde(default)]
    pub bus_error_frames: u64,
    #[serde(default)]
    pub bus_down_events: u64,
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
    /// No period of the fault's window is in the trace (it ends before the fault starts: a
    /// run cut short, a truncated trace): nothing was observed, and its gate is not judged.
    // Default: `report.json` files written before the key existed lack it.
    #[serde(default)]
    pub not_observed: bool,
    /// As the orchestrator logged it (process and bus faults).
    // Default: only process and bus faults have one (not written otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injection: Option<serde_json::Value>,
}

/// The streaming state of one fault.
#[derive(Debug, Clone)]
pub(super) struct FaultAcc {
    pub(super) entry: FaultEntry,
    pub(super) index: usize,
    pub(super) recovery_s: f64,
    first: Option<PeriodRecord>,
    last: Option<PeriodRecord>,
    pub(super) injected: faults::LinkEventCounts,
    max_err: f64,
    max_err_before: f64,
    max_sensor: f64,
    max_sensor_before: f64,
    max_rate: f64,
    max_rate_before: f64,
    max_rt_ns: Option<u64>,
    /// Over the fault (outside the safe state, with the controller's telemetry), on its
    /// axis: `sum |u|` of the demands and `sum |u_applied|` of what the drive delivered.
    sum_demand: f64,
    sum_delivered: f64,
    safe_entered: Option<f64>,
    safe_left: Option<f64>,
    last_bad_s: Option<f64>,
    /// The last period seen in the window, and whether it was out of bounds.
    last_t: f64,
    last_was_bad: bool,
    window_closed: bool,
}

impl FaultAcc {
    /// The streaming state of the scenario's fault `index`, `e`, nothing seen yet
    /// (`default_recovery_s`: the soak's `fault_recovery_s`, for a fault without its own).
    pub(super) fn new(index: usize, e: &FaultEntry, default_recovery_s: f64) -> Self {
        Self {
            recovery_s: e.recovery_s.unwrap_or(default_recovery_s),
            entry: e.clone(),
            index,
            first: None,
            last: None,
            injected: faults::LinkEventCounts::default(),
            max_err: 0.0,
            max_err_before: 0.0,
            max_sensor: 0.0,
            max_sensor_before: 0.0,
            max_rate: 0.0,
            max_rate_before: 0.0,
            max_rt_ns: None,
            sum_demand: 0.0,
            sum_delivered: 0.0,
            safe_entered: None,
            safe_left: None,
            last_bad_s: None,
            last_t: f64::NEG_INFINITY,
            last_was_bad: false,
            window_closed: false,
        }
    }
}

impl FaultAcc {
    /// A period `r` of the second before the fault (`t` in `[start - 1 s, start)`): the
    /// largest tracking error and sensor errors on its axis (`axis`), the baseline its
    /// effect is compared with.
    fn observe_before(
        &mut self,
        r: &PeriodRecord,
        err_rad: &[Option<f64>; AXES],
        axis: Option<usize>,
    ) {
        self.max_err_before = self.max_err_before.max(error_of(err_rad, axis));
        let (sa, sr) = sensor_error_of(r, axis);
        self.max_sensor_before = self.max_sensor_before.max(sa);
        self.max_rate_before = self.max_rate_before.max(sr);
    }

    /// A period `r` inside the fault's window `[start, end + recovery]` (`prev`: the period
    /// analysed before it): the window's first and last periods (their counters' differences
    /// are the window's counts), the largest tracking error, what happened during the fault,
    /// and the safe state's entry and exit.
    fn observe_in_window(
        &mut self,
        r: &PeriodRecord,
        err_rad: &[Option<f64>; AXES],
        axis: Option<usize>,
        prev: &Option<PeriodRecord>,
    ) {
        let t = r.t_s;
        let safe = r.in_safe_state();
        if self.first.is_none() {
            self.first = prev.clone().or_else(|| Some(r.clone()));
        }
        self.last = Some(r.clone());
        self.max_err = self.max_err.max(error_of(err_rad, axis));
        if t < self.entry.end_s() {
            self.observe_during(r, axis, safe);
        }
        if safe && self.safe_entered.is_none() {
            self.safe_entered = Some(t);
        }
        if !safe && self.safe_entered.is_some() && self.safe_left.is_none() {
            self.safe_left = Some(t);
        }
    }

    /// A period `r` during the fault (`t` in `[start, end)`): the largest sensor errors and
    /// round trip, on its axis `sum |u|` and `sum |u_applied|` (outside the safe state, with
    /// the controller's telemetry), and what the link faults did.
    fn observe_during(&mut self, r: &PeriodRecord, axis: Option<usize>, safe: bool) {
        let (sa, sr) = sensor_error_of(r, axis);
        self.max_sensor = self.max_sensor.max(sa);
        self.max_rate = self.max_rate.max(sr);
        if let Some(rt) = r.round_trip_ns() {
            self.max_rt_ns = Some(self.max_rt_ns.map_or(rt, |m| m.max(rt)));
        }
        if let (false, true, Some(a)) = (safe, r.has_ctrl, axis.and_then(|i| r.axes.get(NAMES[i])))
        {
            self.sum_demand += a.u.abs();
            self.sum_delivered += a.applied_u.abs();
        }
        self.injected.add_period(r.link_events, r.link_event_counts);
    }

    /// The recovery's follow-up at period `t` (no later fault active; `bad`: out of bounds
    /// and not a stall's): the last period out of bounds after the fault's `end`, and
    /// whether the last period seen was.
    fn follow_recovery(&mut self, t: f64, end: f64, bad: bool) {
        if t >= end && bad {
            self.last_bad_s = Some(t);
        }
        self.last_t = t;
        self.last_was_bad = bad;
    }

    /// Counters over the window: the last period's minus the first's (`saturating_sub`).
    fn window_counts(&self) -> WindowCounts {
        let (a, b) = (
            self.first.clone().unwrap_or_default(),
            self.last.clone().unwrap_or_default(),
        );
        let d = |x: fn(&PeriodRecord) -> u64| x(&b).saturating_sub(x(&a));
        WindowCounts {
            misses: d(|r| r.deadline_misses),
            overruns: d(|r| r.overruns),
            lost: d(|r| r.rx_gaps),
            dup: d(|r| r.rx_duplicates),
            stale: d(|r| r.rx_stale),
            corrupt: d(|r| r.rx_corrupt) + d(|r| r.rejected_commands),
            bus_errors: d(|r| r.bus_error_frames),
            bus_down: d(|r| r.bus_down_events),
        }
    }

    /// The typed evidence the fault's kind judges (`faults::detect`): the window's counts
    /// `c`, the largest errors during and before it, the share of the demand the drive
    /// delivered (`sum |u_applied| / sum |u|`, `None` without demand), the watchdog's
    /// latency `watchdog_ms` against `bound_ms`.
    fn evidence(
        &self,
        c: &WindowCounts,
        watchdog_ms: Option<f64>,
        bound_ms: f64,
    ) -> faults::FaultEvidence {
        faults::FaultEvidence {
            deadline_misses: c.misses,
            lost_samples: c.lost,
            duplicate_samples: c.dup,
            stale_samples: c.stale,
            corrupt_dropped: c.corrupt,
            bus_error_frames: c.bus_errors,
            bus_down_events: c.bus_down,
            injected: self.injected,
            max_round_trip_us: self.max_rt_ns.map(|x| x as f64 * 1e-3),
            max_error: self.max_err,
            max_error_before: self.max_err_before,
            max_sensor: self.max_sensor,
            max_sensor_before: self.max_sensor_before,
            max_rate: self.max_rate,
            max_rate_before: self.max_rate_before,
            delivered_fraction: (self.sum_demand > 0.0)
                .then(|| self.sum_delivered / self.sum_demand),
            watchdog_ms,
            watchdog_bound_ms: bound_ms,
            safe_state_entered_s: self.safe_entered,
            safe_state_left_s: self.safe_left,
        }
    }

    /// Whether the fault was detected and what was seen: its kind's judgement of
    /// `evidence` (`Fault::detect`), or, when the trace ends before the fault, not observed
    /// (neither detected nor failed).
    fn detection(&self, evidence: &faults::FaultEvidence) -> (bool, String) {
        let faults::Detection { detected, observed } = self.entry.fault.detect(evidence);
        if self.first.is_none() {
            (
                false,
                "not observed: the trace ends before the fault's start".to_string(),
            )
        } else {
            (detected, observed)
        }
    }

    /// The recovery's time and verdict. Judged when the recovery window closed; a run that
    /// ended inside it is judged by its last period: the fault over and the loop within
    /// bounds. Time: `max(last_bad - end, 0)` (0 without a period out of bounds after the
    /// end); recovered: `last_bad + period_s < end + recovery_s`.
    fn recovery(&self, period_s: f64) -> (Option<f64>, bool) {
        let e = &self.entry;
        let ended_ok = self.last_t >= e.end_s() && !self.last_was_bad;
        let judged = self.window_closed || ended_ok;
        let recovery_time_s =
            judged.then(|| self.last_bad_s.map_or(0.0, |t| (t - e.end_s()).max(0.0)));
        let recovered = judged
            && self
                .last_bad_s
                .is_none_or(|t| t + period_s < e.end_s() + self.recovery_s);
        (recovery_time_s, recovered)
    }

    /// The link faults' events over the fault, by name, those that happened.
    fn injected_named(&self) -> BTreeMap<String, u64> {
        self.injected
            .named()
            .into_iter()
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| (k.to_string(), n))
            .collect()
    }
}

/// Counters over a fault's window (see [`FaultObservation`]): deadline misses, overruns,
/// samples lost, duplicated, stale, corrupt messages dropped (samples and commands), bus
/// error frames and interface-down events.
struct WindowCounts {
    misses: u64,
    overruns: u64,
    lost: u64,
    dup: u64,
    stale: u64,
    corrupt: u64,
    bus_errors: u64,
    bus_down: u64,
}

/// |tracking error| of axis `i`, rad (0 when not known); of all axes the largest when
/// the fault has no axis.
fn error_of(err_rad: &[Option<f64>; AXES], i: Option<usize>) -> f64 {
    match i {
        Some(i) => err_rad[i].map_or(0.0, f64::abs),
        None => err_rad.iter().flatten().fold(0.0, |m, e| m.max(e.abs())),
    }
}

/// `|measured - true|` angle, rad, and rate, rad/s, of axis `i` in period `r` (0 for a
/// fault without an axis, or an axis absent).
fn sensor_error_of(r: &PeriodRecord, i: Option<usize>) -> (f64, f64) {
    let ax = i.and_then(|i| r.axes.get(NAMES[i]));
    ax.map_or((0.0, 0.0), |a| {
        (
            (a.plant.measured_angle_rad - a.plant.angle_rad).abs(),
            (a.plant.measured_rate_rad_s - a.plant.rate_rad_s).abs(),
        )
    })
}

/// Whether a fault that starts after `start_s` is active at `t` (`spans`: every fault's
/// `[start, end)`, its window extended by `recovery_s`): a fault's recovery is judged until
/// a later fault starts, what that one does is its own.
fn later_fault_active(spans: &[(f64, f64)], start_s: f64, t: f64, recovery_s: f64) -> bool {
    spans
        .iter()
        .any(|(s0, e0)| *s0 > start_s && t >= *s0 && t < *e0 + recovery_s)
}

impl Analyzer {
    /// Follows every fault's window through period `r` (`err_rad`: its tracking error per
    /// axis; out of bounds: `bad`; inside the window of a harness stall that did what a gate
    /// judges: `stalled`). Returns what the windows `r` is inside excuse: each fault's kind
    /// says which gates measure its own effect (`Fault::excuses`).
    pub(super) fn observe_fault_windows(
        &mut self,
        r: &PeriodRecord,
        err_rad: &[Option<f64>; AXES],
        bad: bool,
        stalled: bool,
    ) -> faults::Excuses {
        let t = r.t_s;
        // Which faults' windows this period is in. A fault's recovery is judged until a later
        // fault starts: what that one does is its own.
        let spans: Vec<(f64, f64)> = self
            .faults
            .iter()
            .map(|f| (f.entry.start_s, f.entry.end_s()))
            .collect();
        let mut ex = faults::Excuses::NONE;
        for f in &mut self.faults {
            let start_s = f.entry.start_s;
            let end = f.entry.end_s();
            let axis = f.entry.fault.axis().map(|a| a.index());
            if t >= start_s - PRE_WINDOW_S && t < start_s {
                f.observe_before(r, err_rad, axis);
            }
            let window_end = end + f.recovery_s;
            if t < start_s || t > window_end {
                if t > window_end {
                    f.window_closed = true;
                }
                continue;
            }
            ex = ex.or(f.entry.fault.excuses());
            f.observe_in_window(r, err_rad, axis, &self.last);
            if later_fault_active(&spans, start_s, t, f.recovery_s) {
                continue;
            }
            f.follow_recovery(t, end, bad && !stalled);
        }
        ex
    }

    /// What was observed of every fault; `injections` are the orchestrator's logs.
    pub fn faults(
        &self,
        injections: &[run_folder::InjectionLog],
        safe_after_misses: u64,
        deadline_us: u64,
    ) -> Vec<FaultObservation> {
        self.faults
            .iter()
            .map(|f| self.fault_observation(f, injections, safe_after_misses, deadline_us))
            .collect()
    }

    /// What was observed of fault `f` (see [`Analyzer::faults`]). The watchdog's latency is
    /// from the fault's actual injection (the orchestrator's log, else its planned start) to
    /// the safe state, for the kinds it times; its bound
    /// `safe_after_misses * period + deadline`, ms.
    fn fault_observation(
        &self,
        f: &FaultAcc,
        injections: &[run_folder::InjectionLog],
        safe_after_misses: u64,
        deadline_us: u64,
    ) -> FaultObservation {
        let e = &f.entry;
        let c = f.window_counts();
        let injection = injections.iter().find(|v| v.index == f.index);
        let start_actual = injection.and_then(|v| v.injected_at_s).unwrap_or(e.start_s);
        let watchdog_ms = f
            .safe_entered
            .filter(|_| e.fault.times_watchdog())
            .map(|t| (t - start_actual) * 1e3);
        let bound_ms = (safe_after_misses as f64 * self.period_s + deadline_us as f64 * 1e-6) * 1e3;
        // The fault kind judges its own evidence (`faults::detect`).
        let (detected, observed) = f.detection(&f.evidence(&c, watchdog_ms, bound_ms));
        let (recovery_time_s, recovered) = f.recovery(self.period_s);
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
            deadline_misses: c.misses,
            overruns: c.overruns,
            lost_samples: c.lost,
            duplicate_samples: c.dup,
            stale_samples: c.stale,
            corrupt_dropped: c.corrupt,
            bus_error_frames: c.bus_errors,
            bus_down_events: c.bus_down,
            injected: f.injected_named(),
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
            not_observed: f.first.is_none(),
            injection: injection.and_then(|v| serde_json::to_value(v).ok()),
        }
    }
}
