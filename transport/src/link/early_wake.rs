//! The controller end's early wake: the cold wake-up on a sample's event paid before the
//! sample is due instead of after it. Used by the harness's controller process and by the bare
//! loop of `hil bench loop`, so both wake the same way.

use rt::monotonic_ns;

use super::{ControllerEnd, LinkError};
use crate::wire::SampleMsg;

/// The controller's early wake (iceoryx2, real time): the plant sends sample k at
/// `t0 + t_k` on the shared monotonic clock, so the controller sleeps until `lead_ns` before
/// the next one is due and polls the shared memory for it (no system call), at most until
/// `lead_ns` after it is due; then it falls back to the event. The cold wake-up on the
/// sample's event is paid before the sample instead of after it. `t0` is estimated as the
/// smallest `sent_ns - plant_time_ns` seen (a late send only raises the difference).
/// `lead_ns = 0`: off (the event only).
#[derive(Debug)]
pub struct EarlyWake {
    lead_ns: u64,
    period_ns: u64,
    /// The estimate of `t0`, and the plant time of the newest sample.
    origin_ns: Option<u64>,
    last_plant_ns: u64,
    /// The time spent polling, ns (its CPU cost: the thread runs all along).
    pub spun_ns: u64,
}

impl EarlyWake {
    pub fn new(lead_ns: u64, period_ns: u64) -> Self {
        Self {
            lead_ns,
            period_ns,
            origin_ns: None,
            last_plant_ns: 0,
            spun_ns: 0,
        }
    }

    /// `s`: the sample just stepped on (intact: its CRC and MAC checked).
    pub fn seen(&mut self, s: &SampleMsg) {
        if self.lead_ns == 0 {
            return;
        }
        let o = s.sent_ns.saturating_sub(s.plant_time_ns);
        self.origin_ns = Some(self.origin_ns.map_or(o, |m| m.min(o)));
        self.last_plant_ns = s.plant_time_ns;
    }

    /// Sleeps to `lead_ns` before the next sample is due and polls for it, bounded; `None`
    /// when it did not come in the window (or the wake is off, or nothing was seen yet).
    pub fn poll<L: ControllerEnd>(&mut self, link: &mut L) -> Result<Option<SampleMsg>, LinkError> {
        let Some(origin) = self.origin_ns.filter(|_| self.lead_ns > 0) else {
            return Ok(None);
        };
        let due = origin
            .saturating_add(self.last_plant_ns)
            .saturating_add(self.period_ns);
        // Never asleep longer than a period, whatever the estimate says: then the event.
        let now = monotonic_ns();
        if due > now.saturating_add(self.period_ns) {
            return Ok(None);
        }
        rt::sleep_until_ns(due.saturating_sub(self.lead_ns));
        let until = due.saturating_add(self.lead_ns);
        let from = monotonic_ns();
        loop {
            let got = link.recv_sample(0)?;
            let now = monotonic_ns();
            if got.is_some() || now >= until {
                self.spun_ns += now - from;
                return Ok(got);
            }
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::EarlyWake;
    use crate::link::PlantEnd;
    use crate::wire::SampleMsg;
    use rt::monotonic_ns;

    /// A sample whose times put the next one far in the future (what a damaged one could
    /// say) never puts the controller to sleep past a period: the poll gives up at once and
    /// the event-driven wait takes over (soak-faults went silent at its link_corrupt fault).
    #[test]
    fn the_early_wake_never_sleeps_past_a_period_whatever_a_sample_says() {
        let (_plant, mut ctrl) = crate::link::inproc::pair(4).unwrap();
        let mut w = EarlyWake::new(60_000, 1_000_000);
        w.seen(&SampleMsg {
            plant_time_ns: 0,
            sent_ns: monotonic_ns() + 3_600_000_000_000,
            ..SampleMsg::default()
        });
        let t0 = monotonic_ns();
        assert_eq!(w.poll(&mut ctrl).unwrap(), None);
        assert!(monotonic_ns() - t0 < 1_000_000_000, "it slept");
    }

    /// Due now: it polls, and takes the sample once the plant sent it.
    #[test]
    fn the_early_wake_takes_a_sample_that_is_there() {
        let (mut plant, mut ctrl) = crate::link::inproc::pair(4).unwrap();
        let mut w = EarlyWake::new(60_000, 1_000_000);
        // Sample 0 was sent a period ago: sample 1 is due now.
        w.seen(&SampleMsg {
            plant_time_ns: 0,
            sent_ns: monotonic_ns().saturating_sub(1_000_000),
            ..SampleMsg::default()
        });
        let mut s = SampleMsg {
            seq: 1,
            plant_time_ns: 1_000_000,
            ..SampleMsg::default()
        };
        s.seal();
        plant.send_sample(&s).unwrap();
        assert_eq!(w.poll(&mut ctrl).unwrap().map(|s| s.seq), Some(1));
        assert!(w.spun_ns < 1_000_000_000);
    }
}
