//! The machine-noise attribution at the end of a run: which of the loop's misses, overruns
//! and slow round trips fell in the gaps the noise canary measured.

use anyhow::Result;
use rt::noise::{explains, NoiseReport};

use super::{Assembler, NoiseAttribution, RECOVERY_NS};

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
