//! The `Link` abstraction: the two ends of a plant/controller connection, whatever carries it.
//!
//! A transport provides a [`PlantEnd`] (sends samples, receives commands) and a
//! [`ControllerEnd`] (receives samples, sends commands). Waits take an absolute deadline on the
//! monotonic clock (`crate::rt::monotonic_ns`), so a deadline inside a 1 ms period is exact.
//! [`conformance`] is the one test suite every transport passes.

use crate::wire::{CommandMsg, SampleMsg};

/// A transport failure.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The transport could not be set up.
    #[error("cannot open the {transport} link: {detail}")]
    Open {
        transport: &'static str,
        detail: String,
    },
    /// A send failed.
    #[error("{transport} send failed: {detail}")]
    Send {
        transport: &'static str,
        detail: String,
    },
    /// A receive or wait failed.
    #[error("{transport} receive failed: {detail}")]
    Receive {
        transport: &'static str,
        detail: String,
    },
}

/// The plant emulator's end.
pub trait PlantEnd {
    /// Publishes one sample and wakes the controller.
    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError>;
    /// Returns the next command received, waiting until `deadline_ns` at most (monotonic ns);
    /// `None` when the deadline passed with nothing. A deadline in the past polls once.
    /// Commands come in the order they were sent; the caller checks `seq`.
    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError>;

    /// Whether the bus, not the plant's timer, starts each cycle (a drive answering SYNC).
    fn is_cycle_slave(&self) -> bool {
        false
    }

    /// For a cycle slave: waits until `deadline_ns` for the next cycle start; returns the
    /// cycle index and the monotonic time it was seen, `None` on timeout. A cycle master never
    /// calls it.
    fn wait_cycle(&mut self, deadline_ns: u64) -> Result<Option<(u64, u64)>, LinkError> {
        let _ = deadline_ns;
        Ok(None)
    }
    /// The values this end sent saturated, per field and axis, for a transport whose fields
    /// have a range (CAN); `None` for one that carries the values as they are.
    fn field_saturations(&self) -> Option<crate::can::protocol::FieldSaturations> {
        None
    }
}

/// The controller's end.
pub trait ControllerEnd {
    /// Returns the next sample received, waiting until `deadline_ns` at most; `None` on timeout.
    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError>;
    /// Publishes one command and wakes the plant.
    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError>;
    /// The values this end sent saturated (the demand field), for a transport whose fields
    /// have a range (CAN); `None` for one that carries the values as they are.
    fn field_saturations(&self) -> Option<crate::can::protocol::FieldSaturations> {
        None
    }
}

/// What a sequence number says about the stream it arrived in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqEvent {
    /// The next one expected (or the first).
    InOrder,
    /// `missing` numbers were skipped before this one.
    Gap { missing: u64 },
    /// Seen before (or older than the newest seen): not to be used.
    Duplicate,
}

/// Tracks a stream of sequence numbers: gaps (lost), repeats (duplicate or stale).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqTracker {
    last: Option<u64>,
    /// The number expected first, for a stream that starts at a known number (the bridge's
    /// records start at k = 0): numbers before the first one received are gaps too.
    /// `None` (the default): counting starts at the first number received.
    first: Option<u64>,
    /// Numbers never seen between two received ones, cumulative.
    pub gaps: u64,
    /// Numbers received again or out of order, cumulative.
    pub duplicates: u64,
    /// Numbers received in order, cumulative.
    pub received: u64,
}

impl SeqTracker {
    /// A tracker of a stream that starts at `first`: a stream whose first message received is
    /// `first + n` has lost `n` (counted in `gaps`), which the default tracker cannot know.
    pub fn starting_at(first: u64) -> Self {
        SeqTracker {
            first: Some(first),
            ..SeqTracker::default()
        }
    }

    /// The numbers missing from a stream that should have carried every number before `end`:
    /// `gaps` plus those before the first received (with [`SeqTracker::starting_at`]) and those
    /// after the newest received. Everything, when nothing was received.
    pub fn missing_before(&self, end: u64) -> u64 {
        match self.last {
            None => end.saturating_sub(self.first.unwrap_or(0)),
            Some(last) => self.gaps + end.saturating_sub(last + 1),
        }
    }

    /// Accounts for `seq`.
    pub fn observe(&mut self, seq: u64) -> SeqEvent {
        if self.last.is_none() {
            if let Some(first) = self.first.filter(|&f| seq > f) {
                let missing = seq - first;
                self.gaps += missing;
                self.received += 1;
                self.last = Some(seq);
                return SeqEvent::Gap { missing };
            }
        }
        match self.last {
            Some(last) if seq <= last => {
                self.duplicates += 1;
                SeqEvent::Duplicate
            }
            Some(last) if seq > last + 1 => {
                let missing = seq - last - 1;
                self.gaps += missing;
                self.received += 1;
                self.last = Some(seq);
                SeqEvent::Gap { missing }
            }
            _ => {
                self.received += 1;
                self.last = Some(seq);
                SeqEvent::InOrder
            }
        }
    }

    /// The newest number seen.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

/// The conformance suite: call each function with a fresh pair of ends of the transport
/// under test, and the transport's [`conformance::Delivery`] (what of a message it carries).
/// Each panics with a message naming what the transport got wrong.
pub mod conformance {
    use super::*;
    use crate::rt::monotonic_ns;
    use crate::wire::{AxisCommand, AxisFeedback};

    /// What a transport delivers of a message: everything (shared memory), or what its frames
    /// carry (CAN: counts, scaled demands, no timestamps).
    pub trait Delivery {
        fn sample(&self, sent: &SampleMsg) -> SampleMsg;
        fn command(&self, sent: &CommandMsg) -> CommandMsg;
    }

    /// A transport that carries every bit of every field.
    #[derive(Debug, Clone, Copy)]
    pub struct Exact;

    impl Delivery for Exact {
        fn sample(&self, sent: &SampleMsg) -> SampleMsg {
            *sent
        }
        fn command(&self, sent: &CommandMsg) -> CommandMsg {
            *sent
        }
    }

    /// A sample whose fields all differ from their defaults (within every transport's range).
    pub fn sample(seq: u64) -> SampleMsg {
        let mut s = SampleMsg {
            seq,
            plant_time_ns: seq * 1_000_000,
            sent_ns: 17 + seq,
            flags: (seq % 2) as u32,
            ..SampleMsg::default()
        };
        for (i, a) in s.axes.iter_mut().enumerate() {
            let counts = seq as i64 * 7 - 3 + i as i64;
            let lsb = -(seq as i64) * 11 + 5;
            *a = AxisFeedback {
                angle_rad: counts as f64 * 1.0e-5,
                rate_rad_s: lsb as f64 * 4.0e-7,
                encoder_counts: counts,
                gyro_lsb: lsb,
                status: (i as u32) & 0x7,
                present: 1,
            };
        }
        s.seal();
        s
    }

    /// A command whose fields all differ from their defaults.
    pub fn command(seq: u64) -> CommandMsg {
        let mut c = CommandMsg {
            seq,
            received_ns: 5,
            sent_ns: 6,
            compute_ns: 7,
            rx_gaps: 1,
            rx_duplicates: 2,
            rx_stale: 3,
            axes: [
                AxisCommand {
                    u: seq as f64 * 0.5,
                },
                AxisCommand { u: -1.25 },
                AxisCommand { u: 27.99 },
            ],
            ..CommandMsg::default()
        };
        c.seal();
        c
    }

    fn soon() -> u64 {
        monotonic_ns() + 1_000_000_000
    }

    /// A sample and a command cross as the transport promises, every bit of it.
    pub fn round_trip_preserves_every_field(
        p: &mut impl PlantEnd,
        c: &mut impl ControllerEnd,
        d: &impl Delivery,
    ) {
        let s = sample(42);
        p.send_sample(&s).expect("send_sample");
        let got = c
            .recv_sample(soon())
            .expect("recv_sample")
            .expect("a sample within 1 s");
        assert_eq!(got, d.sample(&s), "the sample changed on the way");
        let cmd = command(42);
        c.send_command(&cmd).expect("send_command");
        let got = p
            .recv_command(soon())
            .expect("recv_command")
            .expect("a command within 1 s");
        let want = d.command(&cmd);
        assert_eq!(got, want, "the command changed on the way");
        for (a, b) in got.axes.iter().zip(want.axes.iter()) {
            assert_eq!(a.u.to_bits(), b.u.to_bits());
        }
    }

    /// Samples sent back to back arrive in order, none lost (`n` within every transport's
    /// buffer); then `n` lockstep cycles, each command answering its own sample.
    pub fn order_is_kept(p: &mut impl PlantEnd, c: &mut impl ControllerEnd, n: u64) {
        for k in 0..n {
            p.send_sample(&sample(k)).expect("send_sample");
        }
        for k in 0..n {
            let got = c.recv_sample(soon()).expect("recv_sample");
            assert_eq!(
                got.map(|s| s.seq),
                Some(k),
                "sample {k} out of order or lost"
            );
        }
        for k in n..2 * n {
            p.send_sample(&sample(k)).expect("send_sample");
            let s = c
                .recv_sample(soon())
                .expect("recv_sample")
                .expect("a sample");
            assert_eq!(s.seq, k, "sample {k} out of order or lost");
            c.send_command(&command(k)).expect("send_command");
            let got = p.recv_command(soon()).expect("recv_command");
            assert_eq!(
                got.map(|c| c.seq),
                Some(k),
                "command {k} out of order or lost"
            );
        }
    }

    /// A sender that skips sequence numbers is detected by the receiver; a repeated one is
    /// either refused by the link or flagged by the tracker, never taken as new.
    pub fn sequence_gaps_are_detected(p: &mut impl PlantEnd, c: &mut impl ControllerEnd) {
        let mut t = SeqTracker::default();
        for k in [0u64, 1, 2, 5, 6, 6, 9] {
            p.send_sample(&sample(k)).expect("send_sample");
        }
        let mut events = Vec::new();
        while let Some(s) = c
            .recv_sample(monotonic_ns() + 200_000_000)
            .expect("recv_sample")
        {
            events.push(t.observe(s.seq));
            if s.seq == 9 {
                break;
            }
        }
        let fresh: Vec<SeqEvent> = events
            .iter()
            .copied()
            .filter(|e| *e != SeqEvent::Duplicate)
            .collect();
        assert_eq!(
            fresh,
            [
                SeqEvent::InOrder,
                SeqEvent::InOrder,
                SeqEvent::InOrder,
                SeqEvent::Gap { missing: 2 },
                SeqEvent::InOrder,
                SeqEvent::Gap { missing: 2 },
            ],
            "{events:?}"
        );
        assert_eq!((t.gaps, t.received, t.last()), (4, 6, Some(9)));
        assert!(t.duplicates <= 1);
    }

    /// A wait with nothing to receive returns `None`, not before its deadline.
    pub fn timeouts_return_none_after_the_deadline(
        p: &mut impl PlantEnd,
        c: &mut impl ControllerEnd,
    ) {
        let deadline = monotonic_ns() + 20_000_000;
        assert!(c.recv_sample(deadline).expect("recv_sample").is_none());
        assert!(
            monotonic_ns() >= deadline,
            "recv_sample returned before its deadline"
        );
        let deadline = monotonic_ns() + 20_000_000;
        assert!(p.recv_command(deadline).expect("recv_command").is_none());
        assert!(
            monotonic_ns() >= deadline,
            "recv_command returned before its deadline"
        );
        // A deadline in the past polls once and returns at once.
        assert!(p.recv_command(0).expect("poll").is_none());
        assert!(c.recv_sample(0).expect("poll").is_none());
    }

    /// Runs the whole suite; `make` gives a fresh connected pair for each case.
    pub fn run_all<P: PlantEnd, C: ControllerEnd>(
        mut make: impl FnMut() -> (P, C),
        d: &impl Delivery,
    ) {
        let (mut p, mut c) = make();
        round_trip_preserves_every_field(&mut p, &mut c, d);
        let (mut p, mut c) = make();
        order_is_kept(&mut p, &mut c, 50);
        let (mut p, mut c) = make();
        sequence_gaps_are_detected(&mut p, &mut c);
        let (mut p, mut c) = make();
        timeouts_return_none_after_the_deadline(&mut p, &mut c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_counts_gaps_and_repeats() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(10), SeqEvent::InOrder);
        assert_eq!(t.observe(11), SeqEvent::InOrder);
        assert_eq!(t.observe(15), SeqEvent::Gap { missing: 3 });
        assert_eq!(t.observe(12), SeqEvent::Duplicate);
        assert_eq!(t.observe(15), SeqEvent::Duplicate);
        assert_eq!(
            (t.gaps, t.duplicates, t.received, t.last()),
            (3, 2, 3, Some(15))
        );
    }

    #[test]
    fn a_tracker_from_zero_counts_the_loss_before_the_first_and_after_the_last() {
        // The bridge's case: the first truth it got was k = 905 of a 5,001-period run.
        let mut t = SeqTracker::starting_at(0);
        assert_eq!(t.observe(905), SeqEvent::Gap { missing: 905 });
        assert_eq!(t.observe(906), SeqEvent::InOrder);
        assert_eq!(t.observe(910), SeqEvent::Gap { missing: 3 });
        assert_eq!((t.gaps, t.received), (908, 3));
        assert_eq!(t.missing_before(5001), 908 + 4090);
        assert_eq!(SeqTracker::starting_at(0).missing_before(5001), 5001);
        // Starting at the expected number is no gap; the default tracker counts none before
        // its first number, as before.
        let mut t = SeqTracker::starting_at(0);
        assert_eq!(t.observe(0), SeqEvent::InOrder);
        let mut d = SeqTracker::default();
        assert_eq!(d.observe(905), SeqEvent::InOrder);
        assert_eq!(d.gaps, 0);
    }
}
