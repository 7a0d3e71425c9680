//! What the bridge writes (`bridge-report.json`): the run's `timing` object, with the machine
//! noise's attribution, the bridge's own losses and the ends' wake modes.

use rt::stats::LatencySummary;
use serde::{Deserialize, Serialize};

/// How the machine noise explains the misses and overruns of the run: a miss or overrun is
/// explained when a gap the canary saw overlaps its period (with 100 us of margin) or ended
/// at most `recovery_window_ms` before it (the loop catching up after a stall).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseAttribution {
    /// What the canary saw; `null` when it did not run.
    pub canary: Option<serde_json::Value>,
    /// See the type's doc.
    // Default: bridge reports written before the key existed lack it.
    #[serde(default)]
    pub recovery_window_ms: f64,
    pub misses_explained: u64,
    pub misses_unexplained: u64,
    pub overruns_explained: u64,
    pub overruns_unexplained: u64,
    /// Misses and overruns beyond the bounded list the attribution keeps (the oldest are
    /// dropped): counted as unexplained.
    // Default: bridge reports written before the key existed lack it (none dropped).
    #[serde(default)]
    pub unattributed: u64,
    /// The scenario's `timing_gates.max_round_trip_p99_us`; the round trips over it, and of
    /// them those whose window (sent to received, widened by the recovery time) holds a gap
    /// the canary measured (none without the canary; those beyond the bounded list count as
    /// not explained). `null` without that gate.
    // Default: bridge reports written before the keys existed.
    #[serde(default)]
    pub round_trip_bound_us: Option<f64>,
    #[serde(default)]
    pub round_trips_over_bound: Option<u64>,
    #[serde(default)]
    pub round_trips_over_explained: Option<u64>,
}

/// Messages the bridge itself did not see (its subscriptions overflowed): the trace and the
/// statistics lack them; the loop did not. Only the plant's streams count: it publishes every
/// period, so a gap is the bridge's loss. (The controller's commands and telemetry skip the
/// samples it skipped; those are `stale_samples`.)
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MonitorLoss {
    /// Samples of the plant's periods, from k = 0 to its last, the bridge never saw; `null`
    /// over CAN, where the samples travel on the bus and not on iceoryx2 (the bus listener
    /// counts its frames: `lost_frames`).
    pub samples: Option<u64>,
    /// Truth records likewise (the same as `timing.lost_truth`).
    pub truth: u64,
}

/// How the plant woke for its periods, and what it cost (`timing.plant_wake`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WakeMode {
    /// `"early_wake_spin"` or `"sleep"`.
    pub mode: String,
    /// How long before each period it woke, us (0 when it slept).
    pub lead_us: u64,
    /// The spin's share of one CPU over the periods recorded, % (the plant's: before each
    /// period and, with `command_poll`, for the command).
    pub spin_cpu_pct: f64,
    /// The plant only (`null` otherwise, and in folders written before it): after its sample
    /// it polled the link for the command for up to `lead_us` before it waited on the event;
    /// `false` with the lead 0, over CAN, or with the plant and the controller on one CPU (the
    /// spinning plant would hold the CPU the controller answers on).
    // Default: absent for the controller's wake and older folders.
    #[serde(default)]
    pub command_poll: Option<bool>,
    /// The plant's early wake only (`null` otherwise, and in folders written before them):
    /// periods whose spin the machine stalled for at least their lateness, periods whose
    /// timer woke later than the lead, and the wake-up lateness of the other periods, us.
    // Default: absent for the controller's wake, a sleeping plant and older folders.
    #[serde(default)]
    pub stalled_periods: Option<u64>,
    #[serde(default)]
    pub overslept_periods: Option<u64>,
    #[serde(default)]
    pub lateness_outside_stalls_us: Option<LatencySummary>,
}

impl WakeMode {
    /// A plant that woke `lead_us` early and spun `spin_total_ns` over `periods` periods of
    /// `period_ns`: `spin_cpu_pct = 100 spin_total_ns / (periods period_ns)`.
    pub fn of(lead_us: u64, spin_total_ns: u64, periods: u64, period_ns: u64) -> Self {
        let span_ns = periods.saturating_mul(period_ns);
        Self {
            mode: if lead_us > 0 {
                "early_wake_spin"
            } else {
                "sleep"
            }
            .into(),
            lead_us,
            spin_cpu_pct: if span_ns > 0 {
                100.0 * spin_total_ns as f64 / span_ns as f64
            } else {
                0.0
            },
            command_poll: None,
            stalled_periods: None,
            overslept_periods: None,
            lateness_outside_stalls_us: None,
        }
    }
}

/// The `timing` object of a run's report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Periods recorded.
    pub periods: u64,
    /// Sample sent -> command received, at the plant.
    pub round_trip_us: LatencySummary,
    /// Wake-up time minus the period's planned start (the plant's jitter).
    pub plant_wake_lateness_us: LatencySummary,
    /// Time the three laws took in the controller.
    pub controller_compute_us: LatencySummary,
    /// Sample sent (plant) -> sample received (controller).
    pub plant_to_controller_us: LatencySummary,
    /// Command sent (controller) -> command received (plant).
    pub controller_to_plant_us: LatencySummary,
    /// Commands that missed their deadline (the plant held the previous one).
    pub deadline_misses: u64,
    /// Periods the plant reached after they were over (it advanced without waiting).
    pub overruns: u64,
    /// Commands that arrived after their deadline.
    pub late_commands: u64,
    /// Samples published but never received by the controller.
    pub lost_samples: u64,
    /// Samples the controller received twice.
    pub duplicate_samples: u64,
    /// Samples the controller skipped for a newer one.
    pub stale_samples: u64,
    pub safe_state_entries: u64,
    /// Longest run of consecutive deadline misses.
    pub max_consecutive_misses: u64,
    pub machine_noise: NoiseAttribution,
    pub monitor_loss: MonitorLoss,
    /// Periods the plan has (`duration_s / Ts + 1`).
    // Default (this and the five below): bridge reports written before the keys existed.
    #[serde(default)]
    pub periods_planned: u64,
    /// Periods the plant ran, from k = 0: its own count (`plant-timing.json`) or, without it,
    /// the newest truth the bridge saw plus one. `null` when nothing says.
    #[serde(default)]
    pub plant_periods: Option<u64>,
    /// Of the plant's periods, those whose truth record the bridge never got (from k = 0 to
    /// the plant's last period, whatever the cause).
    #[serde(default)]
    pub lost_truth: u64,
    /// Of the plant's periods, those whose controller telemetry the bridge never got (a
    /// sample the controller skipped as stale or never received, a record lost).
    #[serde(default)]
    pub lost_telemetry: u64,
    /// Trace rows without the plant's truth: every axis cell empty; not in the metrics.
    #[serde(default)]
    pub missing_truth: u64,
    /// Trace rows with the truth but without the controller's telemetry: the reference, `u`
    /// and law-term cells empty; not in the tracking metrics.
    #[serde(default)]
    pub missing_telemetry: u64,
    /// Samples the scenario's link faults dropped and duplicated on purpose (the plant's
    /// `link_event_counts`, summed over the truth records received): the part of
    /// `lost_samples` and `duplicate_samples` that is the injection's, not the link's.
    // Default: reports written before the key existed (nothing injected known).
    #[serde(default)]
    pub injected_sample_drops: u64,
    #[serde(default)]
    pub injected_sample_duplicates: u64,
    /// Commands the plant refused and samples the controller refused because their keyed MAC
    /// was not the run's (`run.json`'s `link_key`): messages not from the run's processes,
    /// never used; any is a failure. `null` where nothing was checked: a link without a MAC
    /// (CAN: docs/protocol.md says what its frames do not protect), or no record of the
    /// counting end came (the plant's truth, the controller's telemetry).
    // Default: reports written before the keys existed (nothing checked).
    #[serde(default)]
    pub forged_commands: Option<u64>,
    #[serde(default)]
    pub forged_samples: Option<u64>,
    /// The plant's wake mode: it woke `lead_us` before each period and spun to its start
    /// (`"early_wake_spin"`), or slept to it (`"sleep"`: `--wake-lead-us 0`, lockstep, a
    /// drive woken by the bus); `spin_cpu_pct`, the spin's share of one CPU over the run
    /// (what the early wake costs).
    // Default: reports written before the key existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant_wake: Option<WakeMode>,
    /// The controller's likewise over iceoryx2: it slept to `lead_us` before each sample was
    /// due and polled the shared memory for it (at most `lead_us` past due, then the event);
    /// `spin_cpu_pct`, the polling's share of one CPU.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_wake: Option<WakeMode>,
    /// On a CAN link: the measured bus load, %, with worst-case bit stuffing at 1 Mbit/s
    /// (and 5 Mbit/s data for CAN FD).
    // Default (this and the four below): absent over iceoryx2 (not written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus_load_pct: Option<f64>,
    /// On a CAN link: frames whose E2E CRC failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crc_errors: Option<u64>,
    /// On a CAN link: frames whose alive counter jumped or repeated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counter_errors: Option<u64>,
    /// On a CAN link: frames missing on the bus.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lost_frames: Option<u64>,
    /// On a CAN link: everything the bus listener counted (error frames, cycles, ...).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<transport::socketcan_link::BusReport>,
}

impl Timing {
    /// The forged (commands, samples) when any was counted: each a failure of the run. A
    /// count not checked (`null`) is none found, not a pass of the check: the report keeps
    /// the `null`.
    pub fn forged(&self) -> Option<(u64, u64)> {
        let (c, s) = (
            self.forged_commands.unwrap_or(0),
            self.forged_samples.unwrap_or(0),
        );
        (c > 0 || s > 0).then_some((c, s))
    }
}

/// What the bridge writes: `bridge-report.json` in the run folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeReport {
    /// The tracking metrics, as `hil sim` reports them (a `analysis::report::RunReport`, kept as
    /// its JSON here so that the folder's types do not depend on the metrics; the file's
    /// keys stay in the order they have always had).
    pub run: serde_json::Value,
    pub timing: Timing,
    /// The plant's last record was seen: the run went to its end.
    pub complete: bool,
    /// The run was stopped early (Ctrl-C, a process died).
    pub aborted: bool,
    /// Rows of `trace.csv` (periods with truth, plus the rows marking periods without it).
    pub trace_rows: u64,
    /// The bridge's peak resident memory (VmHWM), KiB; `null` where it cannot be read. It does
    /// not grow with the run's duration: nothing is kept per period.
    // Default: bridge reports written before the key existed lack it.
    #[serde(default)]
    pub memory_peak_kib: Option<u64>,
}
