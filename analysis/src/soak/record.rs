//! One period of a soak run as it is streamed to the trace: the plant's truth and timing,
//! and the controller's terms, flattened for robotics viewers (Foxglove, PlotJuggler read
//! the JSON messages of an MCAP file) and complete enough that the whole report can be
//! rebuilt from the trace alone.

use plant_emulator::AxisSample;
use serde::{Deserialize, Serialize};
use transport::wire::{TelemetryMsg, TruthMsg, AXES};

use crate::timing::{ControllerTiming, PeriodTiming};

/// One axis of one period: the plant's [`AxisSample`] (its fields flattened into the record,
/// so the trace's JSON keeps one flat object per axis), the demand applied, and the
/// controller's terms.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AxisRecord {
    /// The plant's true state and what the controller saw (after the sensor faults).
    #[serde(flatten)]
    pub plant: AxisSample,
    /// The demand the plant applied over the period (0 in the safe state).
    pub applied_u: f64,
    /// From the controller (0 when its telemetry is missing, `has_ctrl` false).
    pub ref_rad: f64,
    pub ref_rad_s: f64,
    pub u: f64,
    pub e1_rad: f64,
    pub e2_rad_s: f64,
    pub s: f64,
    pub kbar: f64,
    pub d_hat: [f64; 3],
    pub integral: f64,
}

/// One period.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PeriodRecord {
    pub k: u64,
    pub t_s: f64,
    /// Monotonic timestamps of the period, ns (see `TruthMsg`).
    pub planned_ns: u64,
    pub wake_ns: u64,
    pub sample_sent_ns: u64,
    pub deadline_ns: u64,
    /// 0 when the command missed its deadline.
    pub command_rx_ns: u64,
    /// `TruthMsg::FLAG_*` bits.
    pub flags: u32,
    /// Bit i: the scenario's fault i was active.
    pub faults_active: u32,
    /// What the link faults did (bits of `faults::link_events`).
    pub link_events: u64,
    /// How many times each happened: byte b counts bit b's event (read with
    /// `faults::link_events::count`). Absent (0) in traces written before it existed.
    // Default: traces written before the counts existed lack them (read as 0).
    #[serde(default)]
    pub link_event_counts: u64,
    /// The plant's cumulative counters.
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    pub consecutive_misses: u64,
    pub safe_state_entries: u64,
    pub safe_state_exits: u64,
    pub rejected_commands: u64,
    /// The controller's telemetry of this period arrived.
    pub has_ctrl: bool,
    pub ctrl_received_ns: u64,
    pub ctrl_sent_ns: u64,
    pub ctrl_compute_ns: u64,
    /// The controller's cumulative receive counters.
    pub rx_gaps: u64,
    pub rx_duplicates: u64,
    pub rx_stale: u64,
    pub rx_corrupt: u64,
    /// Per axis present: `A`, `R`, `P`.
    pub axes: std::collections::BTreeMap<String, AxisRecord>,
    /// Over CAN, the bridge's bus monitor's cumulative counts: error frames, and the times the
    /// interface went down (bus-off); 0 over iceoryx2.
    // Default: traces written before the keys existed, and over iceoryx2 (this and the next).
    #[serde(default)]
    pub bus_error_frames: u64,
    #[serde(default)]
    pub bus_down_events: u64,
    /// Who held the CPU (`rt::sched`), `null` where not measured (an executable controller,
    /// a kernel without schedstats, a trace written before the keys existed): the thread CPU
    /// time of the controller's step of this period, ns; its totals over every step so far,
    /// wall and CPU, ns; the controller thread's and the plant thread's cumulative run-queue
    /// wait (runnable, not running), ns.
    // Default: traces written before the keys existed lack them (this and the next four).
    #[serde(default)]
    pub ctrl_cpu_ns: Option<u64>,
    #[serde(default)]
    pub ctrl_step_wall_total_ns: Option<u64>,
    #[serde(default)]
    pub ctrl_step_cpu_total_ns: Option<u64>,
    #[serde(default)]
    pub ctrl_sched_wait_total_ns: Option<u64>,
    #[serde(default)]
    pub plant_sched_wait_total_ns: Option<u64>,
}

const NAMES: [&str; AXES] = plant_emulator::Axis::NAMES;

impl PeriodRecord {
    /// The record of a period from the plant's truth and the controller's telemetry.
    pub fn of(t: &TruthMsg, c: Option<&TelemetryMsg>) -> Self {
        let mut axes = std::collections::BTreeMap::new();
        for (i, (a, name)) in t.axes.iter().zip(NAMES).enumerate() {
            if a.present != 1 {
                continue;
            }
            let mut r = AxisRecord {
                plant: a.sample,
                applied_u: t.applied_u[i],
                ..AxisRecord::default()
            };
            if let Some(x) = c.map(|c| &c.axes[i]).filter(|x| x.present == 1) {
                r.ref_rad = x.reference.pos_rad;
                r.ref_rad_s = x.reference.vel_rad_s;
                r.u = x.u;
                r.e1_rad = x.terms.e1_rad;
                r.e2_rad_s = x.terms.e2_rad_s;
                r.s = x.terms.s;
                r.kbar = x.terms.kbar;
                r.d_hat = x.terms.d_hat;
                r.integral = x.terms.integral;
            }
            axes.insert(name.to_string(), r);
        }
        let c0 = TelemetryMsg::default();
        let cc = c.unwrap_or(&c0);
        let cpu = (cc.evidence & TelemetryMsg::EVIDENCE_CPU != 0).then_some(());
        let sched = (cc.evidence & TelemetryMsg::EVIDENCE_SCHED != 0).then_some(());
        Self {
            k: t.seq,
            t_s: t.plant_time_ns as f64 * 1e-9,
            planned_ns: t.planned_ns,
            wake_ns: t.wake_ns,
            sample_sent_ns: t.sample_sent_ns,
            deadline_ns: t.deadline_ns,
            command_rx_ns: t.command_rx_ns,
            flags: t.flags,
            faults_active: t.faults_active,
            link_events: t.link_events,
            link_event_counts: t.link_event_counts,
            deadline_misses: t.deadline_misses,
            overruns: t.overruns,
            late_commands: t.late_commands,
            consecutive_misses: t.consecutive_misses,
            safe_state_entries: t.safe_state_entries,
            safe_state_exits: t.safe_state_exits,
            rejected_commands: t.rejected_commands,
            has_ctrl: c.is_some(),
            ctrl_received_ns: cc.received_ns,
            ctrl_sent_ns: cc.sent_ns,
            ctrl_compute_ns: cc.compute_ns,
            rx_gaps: cc.rx_gaps,
            rx_duplicates: cc.rx_duplicates,
            rx_stale: cc.rx_stale,
            rx_corrupt: cc.rx_corrupt,
            axes,
            bus_error_frames: 0,
            bus_down_events: 0,
            ctrl_cpu_ns: cpu.map(|_| cc.compute_cpu_ns),
            ctrl_step_wall_total_ns: c
                .filter(|c| c.step_wall_total_ns > 0)
                .map(|c| c.step_wall_total_ns),
            ctrl_step_cpu_total_ns: cpu.map(|_| cc.step_cpu_total_ns),
            ctrl_sched_wait_total_ns: sched.map(|_| cc.sched_wait_total_ns),
            plant_sched_wait_total_ns: (t.flags & TruthMsg::FLAG_SCHED_WAIT != 0)
                .then_some(t.sched_wait_total_ns),
        }
    }

    /// The period's timing (the same as [`PeriodTiming::of`] of the messages it was made
    /// from).
    pub fn timing(&self) -> PeriodTiming {
        let r = self;
        PeriodTiming {
            planned_ns: r.planned_ns,
            wake_ns: r.wake_ns,
            sample_sent_ns: r.sample_sent_ns,
            command_rx_ns: r.command_rx_ns,
            flags: r.flags,
            deadline_misses: r.deadline_misses,
            overruns: r.overruns,
            late_commands: r.late_commands,
            consecutive_misses: r.consecutive_misses,
            safe_state_entries: r.safe_state_entries,
            safe_state_exits: r.safe_state_exits,
            rejected_commands: r.rejected_commands,
            controller: r.has_ctrl.then_some(ControllerTiming {
                received_ns: r.ctrl_received_ns,
                sent_ns: r.ctrl_sent_ns,
                compute_ns: r.ctrl_compute_ns,
                rx_gaps: r.rx_gaps,
                rx_duplicates: r.rx_duplicates,
                rx_stale: r.rx_stale,
                rx_corrupt: r.rx_corrupt,
            }),
        }
    }

    /// The plant was in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.timing().in_safe_state()
    }

    /// The round trip of the period (sample sent -> command received), ns.
    pub fn round_trip_ns(&self) -> Option<u64> {
        self.timing().round_trip_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plant's sample nested in the record is still one flat object per axis in the
    /// trace, its keys in the order the trace has always had (viewers and old traces read
    /// them), and it reads back the same.
    #[test]
    fn an_axis_record_is_one_flat_object_in_the_trace() {
        let r = AxisRecord {
            plant: AxisSample {
                angle_rad: 0.1,
                encoder_counts: -7,
                status: 4,
                ..AxisSample::default()
            },
            applied_u: 0.5,
            d_hat: [1.0, 2.0, 3.0],
            ..AxisRecord::default()
        };
        let json = serde_json::to_string(&r).unwrap();
        let keys: Vec<String> =
            serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(&json)
                .unwrap()
                .keys()
                .cloned()
                .collect();
        let order: Vec<usize> = [
            "angle_rad",
            "rate_rad_s",
            "current_a",
            "measured_angle_rad",
            "measured_rate_rad_s",
            "encoder_counts",
            "gyro_lsb",
            "status",
            "applied_u",
            "ref_rad",
            "ref_rad_s",
            "u",
            "e1_rad",
            "e2_rad_s",
            "s",
            "kbar",
            "d_hat",
            "integral",
        ]
        .iter()
        .map(|k| {
            json.find(&format!("\"{k}\":"))
                .unwrap_or_else(|| panic!("{k} in {json}"))
        })
        .collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{json}");
        assert_eq!(keys.len(), 18, "{json}");
        assert!(!json.contains("plant"), "{json}");
        assert_eq!(serde_json::from_str::<AxisRecord>(&json).unwrap(), r);
    }
}
