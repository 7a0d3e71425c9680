//! The machine-noise attribution at the end of a run: which of the loop's misses, overruns
//! and slow round trips fell in the gaps the noise canary measured.

use anyhow::Result;
use rt::noise::{explains, NoiseReport};

use transport::wire::{TelemetryMsg, TruthMsg};

use super::{Assembler, NoiseAttribution, MAX_WINDOWS, RECOVERY_NS};

impl Assembler {
    /// Counts round trip `rt` against the scenario's p99 bound, as the p99 reads it (the top
    /// of its histogram bucket); one over it is kept for the noise attribution only when the
    /// controller's own step did not take the time: a step of half the round trip or more is
    /// the controller's, whatever else the canary saw (its stall may be the controller's own
    /// doing).
    pub(super) fn count_round_trip(&mut self, t: &TruthMsg, tel: Option<&TelemetryMsg>, rt: u64) {
        let read_us = self.h_interval.reported_us(rt);
        if !self.round_trip_bound_us.is_some_and(|b| read_us > b) {
            return;
        }
        self.round_trips_over += 1;
        let own = tel.is_none_or(|c| c.compute_ns.saturating_mul(2) >= rt);
        if !self.lockstep && !own {
            let w = (t.sample_sent_ns, t.command_rx_ns);
            push_bounded(&mut self.slow_round_trips, &mut self.slow_dropped, w);
        }
    }
}

/// Appends to a bounded list, dropping (and counting) the oldest when it is full.
pub(super) fn push_bounded(
    list: &mut std::collections::VecDeque<(u64, u64)>,
    dropped: &mut u64,
    w: (u64, u64),
) {
    if list.len() == MAX_WINDOWS {
        list.pop_front();
        *dropped += 1;
    }
    list.push_back(w);
}

/// Which deadline misses, overruns and round trips over the scenario's p99 bound the
/// machine-noise canary explains: one whose window (widened by the recovery time) holds a gap
/// the canary measured.
pub(super) fn attribution(a: &Assembler, noise: Option<NoiseReport>) -> Result<NoiseAttribution> {
    let margin_ns = 100_000;
    let count = |windows: &std::collections::VecDeque<(u64, u64)>, dropped: u64| -> (u64, u64) {
        match &noise {
            Some(r) => {
                let e = windows
                    .iter()
                    .filter(|(s, e)| {
                        explains(&r.gap_list, s.saturating_sub(RECOVERY_NS), *e, margin_ns)
                    })
                    .count() as u64;
                (e, windows.len() as u64 - e + dropped)
            }
            None => (0, windows.len() as u64 + dropped),
        }
    };
    let (me, mu) = count(&a.miss_windows, a.windows_dropped.0);
    let (oe, ou) = count(&a.overrun_windows, a.windows_dropped.1);
    let (re, _) = count(&a.slow_round_trips, a.slow_dropped);
    Ok(NoiseAttribution {
        canary: noise.as_ref().map(serde_json::to_value).transpose()?,
        recovery_window_ms: RECOVERY_NS as f64 * 1e-6,
        misses_explained: me,
        misses_unexplained: mu,
        overruns_explained: oe,
        overruns_unexplained: ou,
        unattributed: a.windows_dropped.0 + a.windows_dropped.1,
        round_trip_bound_us: a.round_trip_bound_us,
        round_trips_over_bound: a.round_trip_bound_us.map(|_| a.round_trips_over),
        round_trips_over_explained: a.round_trip_bound_us.map(|_| re),
    })
}
