//! The `Link` abstraction: the two ends of a plant/controller connection, whatever carries it.
//!
//! A transport provides a [`PlantEnd`] (sends samples, receives commands) and a
//! [`ControllerEnd`] (receives samples, sends commands). Waits take an absolute deadline on the
//! monotonic clock (`rt::monotonic_ns`), so a deadline inside a 1 ms period is exact.
//!
//! Transports: [`crate::ipc`] (iceoryx2), [`crate::socketcan_link`] (SocketCAN),
//! [`crate::datagram_link`] (Unix datagram, UDP) and [`inproc`] (in memory, one process).
//! Every one passes the one conformance suite, the `link-conformance` crate.

pub mod early_wake;
pub mod inproc;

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
    /// Commands refused so far because their keyed MAC was not the run's
    /// ([`crate::wire::LinkKey`]); 0 for a transport without one.
    fn forged(&self) -> u64 {
        0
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
    /// Samples refused so far because their keyed MAC was not the run's; 0 for a transport
    /// without one.
    fn forged(&self) -> u64 {
        0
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
