//! The loop's timing, folded one period at a time: one fold for the live monitor (the
//! bridge process of a real-time run, `timing` of `bridge-report.json` and `run-report.json`)
//! and for the soak analysis (`timing` of the soak's `report.json`, from `trace.mcap`).
//!
//! A period is the plant's truth and, when it arrived, the controller's telemetry
//! ([`PeriodTiming`], made from the messages with [`PeriodTiming::of`] or from a soak's
//! record with `PeriodRecord::timing`). The fold keeps histograms of the round trip, the
//! plant's wake-up lateness, the controller's compute time and the two one-way latencies, the
//! longest run of misses, the periods in the safe state and without the controller, and the
//! newest cumulative counters of the plant and of the controller ([`TimingSummary`]).
//!
//! What each report makes of it, where the two differ:
//! - `periods`: the monitor reports the periods it folded ([`TimingSummary::periods`]); the
//!   soak the number of periods of the run (`k + 1` of its last record, or more).
//! - `lost_samples`, `duplicate_samples`, `stale_samples`: the soak reports the controller's
//!   counters of the newest period folded with telemetry ([`TimingSummary`]); the monitor
//!   those of the newest telemetry it received (in arrival order, including telemetry of a
//!   period already written without it), which it keeps itself.
//! - the wake-up lateness: the monitor of a lockstep run measures none (the plant does not
//!   wake on a clock there: [`TimingFold::without_wake_lateness`]).

use rt::stats::{LatencyHistogram, LatencySummary};
use transport::wire::{TelemetryMsg, TruthMsg};

/// What the controller's telemetry says of one period's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControllerTiming {
    /// Monotonic time the controller received the sample and sent the command, ns.
    pub received_ns: u64,
    pub sent_ns: u64,
    /// Time its laws took, ns.
    pub compute_ns: u64,
    /// Its cumulative receive counters: samples lost, duplicated, skipped as stale, and
    /// dropped by the CRC check.
    pub rx_gaps: u64,
    pub rx_duplicates: u64,
    pub rx_stale: u64,
    pub rx_corrupt: u64,
}

/// The timing of one period: the plant's timestamps and cumulative counters (its truth) and
/// the controller's, when its telemetry arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PeriodTiming {
    /// Monotonic timestamps of the period, ns (see `TruthMsg`); `planned_ns` 0 when the plant
    /// did not say, `command_rx_ns` 0 when the command missed its deadline.
    pub planned_ns: u64,
    pub wake_ns: u64,
    pub sample_sent_ns: u64,
    pub command_rx_ns: u64,
    /// `TruthMsg::FLAG_*` bits.
    pub flags: u32,
    /// The plant's cumulative counters.
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    pub consecutive_misses: u64,
    pub safe_state_entries: u64,
    pub safe_state_exits: u64,
    pub rejected_commands: u64,
    /// `None` when the controller's telemetry of the period is missing.
    pub controller: Option<ControllerTiming>,
}

impl PeriodTiming {
    /// The timing of a period from the plant's truth and the controller's telemetry.
    pub fn of(t: &TruthMsg, c: Option<&TelemetryMsg>) -> Self {
        Self {
            planned_ns: t.planned_ns,
            wake_ns: t.wake_ns,
            sample_sent_ns: t.sample_sent_ns,
            command_rx_ns: t.command_rx_ns,
            flags: t.flags,
            deadline_misses: t.deadline_misses,
            overruns: t.overruns,
            late_commands: t.late_commands,
            consecutive_misses: t.consecutive_misses,
            safe_state_entries: t.safe_state_entries,
            safe_state_exits: t.safe_state_exits,
            rejected_commands: t.rejected_commands,
            controller: c.map(|c| ControllerTiming {
                received_ns: c.received_ns,
                sent_ns: c.sent_ns,
                compute_ns: c.compute_ns,
                rx_gaps: c.rx_gaps,
                rx_duplicates: c.rx_duplicates,
                rx_stale: c.rx_stale,
                rx_corrupt: c.rx_corrupt,
            }),
        }
    }

    /// The round trip (sample sent -> command received, at the plant), ns; `None` when the
    /// command missed its deadline.
    pub fn round_trip_ns(&self) -> Option<u64> {
        (self.command_rx_ns != 0).then(|| self.command_rx_ns.saturating_sub(self.sample_sent_ns))
    }

    /// The plant's wake-up lateness (woke minus planned), ns; `None` when the plant gave no
    /// planned start.
    pub fn wake_lateness_ns(&self) -> Option<u64> {
        (self.planned_ns != 0).then(|| self.wake_ns.saturating_sub(self.planned_ns))
    }

    /// The plant was in its safe state.
    pub fn in_safe_state(&self) -> bool {
        self.flags & TruthMsg::FLAG_SAFE_STATE != 0
    }
}

/// What one period added to the fold: its round trip and wake-up lateness as measured (for
/// what a process does beside the summary: the monitor's interval log, the soak's plots).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PeriodTimes {
    pub round_trip_ns: Option<u64>,
    pub wake_lateness_ns: Option<u64>,
}

/// The loop's timing over the periods folded.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingSummary {
    /// Periods folded.
    pub periods: u64,
    /// Sample sent -> command received, at the plant, us.
    pub round_trip_us: LatencySummary,
    /// Woke minus planned, us.
    pub plant_wake_lateness_us: LatencySummary,
    /// The same over the periods whose early wake saw no machine stall and did not oversleep
    /// (neither `TruthMsg::FLAG_WAKE_STALLED` nor `FLAG_WAKE_OVERSLEPT`), us; and how many
    /// periods had each. Meaningful with the early wake only (the flags need its spin).
    pub plant_wake_lateness_outside_stalls_us: LatencySummary,
    pub plant_wake_stalled_periods: u64,
    pub plant_wake_overslept_periods: u64,
    /// The controller's laws, us.
    pub controller_compute_us: LatencySummary,
    /// Sample sent (plant) -> sample received (controller), us.
    pub plant_to_controller_us: LatencySummary,
    /// Command sent (controller) -> command received (plant), us.
    pub controller_to_plant_us: LatencySummary,
    /// The plant's counters as of the newest period.
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    pub safe_state_entries: u64,
    pub safe_state_exits: u64,
    pub rejected_commands: u64,
    /// Longest run of consecutive deadline misses.
    pub max_consecutive_misses: u64,
    /// The controller's counters as of the newest period with its telemetry (0 without).
    pub lost_samples: u64,
    pub duplicate_samples: u64,
    pub stale_samples: u64,
    pub rx_corrupt: u64,
    /// Periods in the safe state, and without the controller's telemetry.
    pub safe_state_periods: u64,
    pub periods_without_controller: u64,
}

impl TimingSummary {
    /// Messages dropped by the CRC checks: samples at the controller, commands at the plant.
    pub fn corrupt_dropped(&self) -> u64 {
        self.rx_corrupt + self.rejected_commands
    }
}

/// The streaming fold of the loop's timing (see the module's doc).
#[derive(Debug)]
pub struct TimingFold {
    wake_lateness: bool,
    periods: u64,
    h_rt: LatencyHistogram,
    h_wake: LatencyHistogram,
    h_wake_clear: LatencyHistogram,
    wake_stalled: u64,
    wake_overslept: u64,
    h_compute: LatencyHistogram,
    h_p2c: LatencyHistogram,
    h_c2p: LatencyHistogram,
    max_consecutive: u64,
    safe_periods: u64,
    no_ctrl: u64,
    last: PeriodTiming,
    last_ctrl: ControllerTiming,
}

impl Default for TimingFold {
    fn default() -> Self {
        Self::new()
    }
}

impl TimingFold {
    /// An empty fold.
    pub fn new() -> Self {
        Self {
            wake_lateness: true,
            periods: 0,
            h_rt: LatencyHistogram::new(),
            h_wake: LatencyHistogram::new(),
            h_wake_clear: LatencyHistogram::new(),
            wake_stalled: 0,
            wake_overslept: 0,
            h_compute: LatencyHistogram::new(),
            h_p2c: LatencyHistogram::new(),
            h_c2p: LatencyHistogram::new(),
            max_consecutive: 0,
            safe_periods: 0,
            no_ctrl: 0,
            last: PeriodTiming::default(),
            last_ctrl: ControllerTiming::default(),
        }
    }

    /// An empty fold that measures no wake-up lateness (a lockstep run: the plant does not
    /// wake on a clock).
    pub fn without_wake_lateness() -> Self {
        Self {
            wake_lateness: false,
            ..Self::new()
        }
    }

    /// Folds one period, in order.
    pub fn push(&mut self, p: &PeriodTiming) -> PeriodTimes {
        let round_trip_ns = p.round_trip_ns();
        let wake_lateness_ns = p.wake_lateness_ns().filter(|_| self.wake_lateness);
        if let Some(late) = wake_lateness_ns {
            self.fold_wake(p.flags, late);
        }
        if let Some(rt) = round_trip_ns {
            self.h_rt.record(rt);
        }
        match &p.controller {
            Some(c) => {
                self.h_compute.record(c.compute_ns);
                self.h_p2c
                    .record(c.received_ns.saturating_sub(p.sample_sent_ns));
                if p.command_rx_ns != 0 {
                    self.h_c2p.record(p.command_rx_ns.saturating_sub(c.sent_ns));
                }
                self.last_ctrl = *c;
            }
            None => self.no_ctrl += 1,
        }
        self.max_consecutive = self.max_consecutive.max(p.consecutive_misses);
        if p.in_safe_state() {
            self.safe_periods += 1;
        }
        self.last = *p;
        self.periods += 1;
        PeriodTimes {
            round_trip_ns,
            wake_lateness_ns,
        }
    }

    /// One period's wake-up lateness, and apart from it the machine's stalls and oversleeps.
    fn fold_wake(&mut self, flags: u32, late_ns: u64) {
        self.h_wake.record(late_ns);
        let stalled = flags & TruthMsg::FLAG_WAKE_STALLED != 0;
        let overslept = flags & TruthMsg::FLAG_WAKE_OVERSLEPT != 0;
        self.wake_stalled += u64::from(stalled);
        self.wake_overslept += u64::from(overslept);
        if !stalled && !overslept {
            self.h_wake_clear.record(late_ns);
        }
    }

    /// Periods folded.
    pub fn periods(&self) -> u64 {
        self.periods
    }

    /// The round-trip histogram (ns), for the latency plot.
    pub fn round_trip_histogram(&self) -> &LatencyHistogram {
        &self.h_rt
    }

    /// The timing of the periods folded so far.
    pub fn summary(&self) -> TimingSummary {
        let (l, c) = (&self.last, &self.last_ctrl);
        TimingSummary {
            periods: self.periods,
            round_trip_us: self.h_rt.summary(),
            plant_wake_lateness_us: self.h_wake.summary(),
            plant_wake_lateness_outside_stalls_us: self.h_wake_clear.summary(),
            plant_wake_stalled_periods: self.wake_stalled,
            plant_wake_overslept_periods: self.wake_overslept,
            controller_compute_us: self.h_compute.summary(),
            plant_to_controller_us: self.h_p2c.summary(),
            controller_to_plant_us: self.h_c2p.summary(),
            deadline_misses: l.deadline_misses,
            overruns: l.overruns,
            late_commands: l.late_commands,
            safe_state_entries: l.safe_state_entries,
            safe_state_exits: l.safe_state_exits,
            rejected_commands: l.rejected_commands,
            max_consecutive_misses: self.max_consecutive,
            lost_samples: c.rx_gaps,
            duplicate_samples: c.rx_duplicates,
            stale_samples: c.rx_stale,
            rx_corrupt: c.rx_corrupt,
            safe_state_periods: self.safe_periods,
            periods_without_controller: self.no_ctrl,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::soak::analysis::Analyzer;
    use crate::soak::record::PeriodRecord;

    const T0_NS: u64 = 1_000_000_000;
    const PERIOD_NS: u64 = 1_000_000;

    /// Ten periods: the commands of k = 3 and 4 miss their deadline (the controller's
    /// telemetry of both is missing), the plant overruns at k = 5 and is in its safe state
    /// at k = 6 and 7 (entered at 6, left at 8); the controller finds a sample lost at k = 2
    /// and a stale one at k = 8.
    fn periods() -> Vec<(TruthMsg, Option<TelemetryMsg>)> {
        let (mut misses, mut consecutive, mut overruns) = (0, 0, 0);
        let (mut entries, mut exits, mut lost, mut stale) = (0, 0, 0, 0);
        let mut out = Vec::new();
        for k in 0..10u64 {
            let planned_ns = T0_NS + k * PERIOD_NS;
            let miss = k == 3 || k == 4;
            if miss {
                misses += 1;
                consecutive += 1;
            } else {
                consecutive = 0;
            }
            let mut flags = 0;
            if miss {
                flags |= TruthMsg::FLAG_MISS;
            }
            if k == 5 {
                overruns += 1;
                flags |= TruthMsg::FLAG_OVERRUN;
            }
            if k == 6 || k == 7 {
                flags |= TruthMsg::FLAG_SAFE_STATE;
            }
            if k == 6 {
                entries += 1;
            }
            if k == 8 {
                exits += 1;
                stale += 1;
            }
            if k == 2 {
                lost += 1;
            }
            let t = TruthMsg {
                seq: k,
                plant_time_ns: k * PERIOD_NS,
                planned_ns,
                wake_ns: planned_ns + 10_000 + k * 1_000,
                sample_sent_ns: planned_ns + 20_000,
                deadline_ns: planned_ns + 500_000,
                command_rx_ns: if miss { 0 } else { planned_ns + 80_000 },
                flags,
                deadline_misses: misses,
                overruns,
                consecutive_misses: consecutive,
                safe_state_entries: entries,
                safe_state_exits: exits,
                ..TruthMsg::default()
            };
            let tel = (!miss).then(|| TelemetryMsg {
                seq: k,
                received_ns: planned_ns + 30_000,
                sent_ns: planned_ns + 60_000,
                compute_ns: 5_000,
                rx_gaps: lost,
                rx_stale: stale,
                ..TelemetryMsg::default()
            });
            out.push((t, tel));
        }
        out
    }

    fn fold(fold: &mut TimingFold) -> TimingSummary {
        for (t, c) in periods() {
            fold.push(&PeriodTiming::of(&t, c.as_ref()));
        }
        fold.summary()
    }

    /// Within the histograms' precision (three significant digits).
    fn near(v: Option<f64>, x: f64) -> bool {
        v.is_some_and(|v| (v - x).abs() <= x * 1e-3)
    }

    #[test]
    fn the_fold_counts_misses_overruns_and_the_safe_state() {
        let s = fold(&mut TimingFold::new());
        assert_eq!(s.periods, 10);
        assert_eq!(s.deadline_misses, 2);
        assert_eq!(s.max_consecutive_misses, 2);
        assert_eq!(s.overruns, 1);
        assert_eq!((s.safe_state_entries, s.safe_state_exits), (1, 1));
        assert_eq!(s.safe_state_periods, 2);
        assert_eq!(s.periods_without_controller, 2);
        assert_eq!((s.lost_samples, s.stale_samples), (1, 1));
        // Eight commands in time: 60 us each, sample sent to command received.
        assert_eq!(s.round_trip_us.count, 8);
        assert!(near(s.round_trip_us.max, 60.0), "{:?}", s.round_trip_us.max);
        assert_eq!(s.plant_wake_lateness_us.count, 10);
        assert!(
            near(s.plant_wake_lateness_us.min, 10.0),
            "{:?}",
            s.plant_wake_lateness_us.min
        );
        assert!(
            near(s.plant_wake_lateness_us.max, 19.0),
            "{:?}",
            s.plant_wake_lateness_us.max
        );
        assert_eq!(s.controller_compute_us.count, 8);
        assert!(
            near(s.plant_to_controller_us.max, 10.0),
            "{:?}",
            s.plant_to_controller_us.max
        );
        assert!(
            near(s.controller_to_plant_us.max, 20.0),
            "{:?}",
            s.controller_to_plant_us.max
        );
    }

    #[test]
    fn a_lockstep_fold_measures_no_wake_lateness() {
        let s = fold(&mut TimingFold::without_wake_lateness());
        assert_eq!(s.plant_wake_lateness_us, LatencySummary::empty());
        assert_eq!(
            s,
            TimingSummary {
                plant_wake_lateness_us: LatencySummary::empty(),
                plant_wake_lateness_outside_stalls_us: LatencySummary::empty(),
                ..fold(&mut TimingFold::new())
            }
        );
    }

    /// A wake the machine stalled or the timer overslept counts apart; the lateness outside
    /// them is that of the other periods only (all of them still in the whole histogram).
    #[test]
    fn stalled_and_overslept_wakes_are_counted_apart_from_the_lateness_outside_them() {
        let mut f = TimingFold::new();
        for (k, late_ns, flags) in [
            (0u64, 100, 0),
            (1, 25_000, TruthMsg::FLAG_WAKE_STALLED),
            (2, 80_000, TruthMsg::FLAG_WAKE_OVERSLEPT),
            (3, 300, 0),
        ] {
            let planned_ns = T0_NS + k * PERIOD_NS;
            let t = TruthMsg {
                seq: k,
                planned_ns,
                wake_ns: planned_ns + late_ns,
                flags,
                ..TruthMsg::default()
            };
            f.push(&PeriodTiming::of(&t, None));
        }
        let s = f.summary();
        assert_eq!(s.plant_wake_lateness_us.count, 4);
        assert_eq!(s.plant_wake_lateness_outside_stalls_us.count, 2);
        assert!(s.plant_wake_lateness_outside_stalls_us.max.unwrap() < 1.0);
        assert_eq!(s.plant_wake_stalled_periods, 1);
        assert_eq!(s.plant_wake_overslept_periods, 1);
    }

    #[test]
    fn a_soak_record_has_the_timing_of_its_messages() {
        for (t, c) in periods() {
            let r = PeriodRecord::of(&t, c.as_ref());
            assert_eq!(r.timing(), PeriodTiming::of(&t, c.as_ref()));
        }
    }

    #[test]
    fn the_monitor_and_the_soak_analysis_report_the_same_timing() {
        // The monitor folds the messages; the soak analysis the records made of them.
        let m = fold(&mut TimingFold::new());
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/soak-faults.json");
        let mut sc = scenarios::load(&path).expect("soak-faults.json").scenario;
        sc.faults.clear();
        let plan = scenarios::plan::plan(&sc, &scenarios::plan::RunFilter::default())
            .expect("plan")
            .remove(0);
        let mut a = Analyzer::new(&sc, &plan, 1.0);
        for (t, c) in periods() {
            a.push(PeriodRecord::of(&t, c.as_ref()));
        }
        a.finish();
        let s = a.timing();
        assert_eq!(s.periods, m.periods);
        assert_eq!(s.round_trip_us, m.round_trip_us);
        assert_eq!(s.plant_wake_lateness_us, m.plant_wake_lateness_us);
        assert_eq!(s.controller_compute_us, m.controller_compute_us);
        assert_eq!(s.deadline_misses, m.deadline_misses);
        assert_eq!(s.overruns, m.overruns);
        assert_eq!(s.late_commands, m.late_commands);
        assert_eq!(s.max_consecutive_misses, m.max_consecutive_misses);
        assert_eq!(s.lost_samples, m.lost_samples);
        assert_eq!(s.duplicate_samples, m.duplicate_samples);
        assert_eq!(s.stale_samples, m.stale_samples);
        assert_eq!(s.corrupt_dropped, m.corrupt_dropped());
        assert_eq!(s.safe_state_entries, m.safe_state_entries);
        assert_eq!(s.safe_state_exits, m.safe_state_exits);
        assert_eq!(s.safe_state_periods, m.safe_state_periods);
        assert_eq!(s.periods_without_controller, m.periods_without_controller);
    }
}
