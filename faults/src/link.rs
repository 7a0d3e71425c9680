//! The link faults: a [`PlantEnd`] wrapping the real transport, and the events it records.

use super::*;

/// Bits of `TruthMsg::link_events`: what the link faults did in a period.
pub mod link_events {
    /// A sample was dropped.
    pub const SAMPLE_DROPPED: u64 = 1 << 0;
    /// A command was dropped.
    pub const COMMAND_DROPPED: u64 = 1 << 1;
    /// A sample was sent twice.
    pub const SAMPLE_DUPLICATED: u64 = 1 << 2;
    /// A sample was held back, to be sent after the next one.
    pub const SAMPLE_REORDERED: u64 = 1 << 3;
    /// A sample was corrupted after sealing.
    pub const SAMPLE_CORRUPTED: u64 = 1 << 4;
    /// A command was corrupted after sealing (before the plant's CRC check).
    pub const COMMAND_CORRUPTED: u64 = 1 << 5;
    /// A command was delayed.
    pub const COMMAND_DELAYED: u64 = 1 << 6;
    /// How many kinds of event there are (bits 0 to `KINDS - 1`).
    pub const KINDS: usize = 7;

    /// How many times the event of bit `kind` (0 to [`KINDS`] - 1) happened, from the
    /// packed counts of `TruthMsg::link_event_counts`: byte `kind` is that count, saturating
    /// at 255.
    ///
    /// `bits` is the period's `link_events`: counts of 0 with bits set are a trace written
    /// before the counts existed, read as one event per bit.
    pub fn count(bits: u64, counts: u64, kind: usize) -> u64 {
        if counts == 0 {
            (bits >> kind) & 1
        } else {
            (counts >> (8 * kind)) & 0xff
        }
    }

    /// The bits of the events that happened at least once, from packed counts.
    pub fn bits_of(counts: u64) -> u64 {
        (0..KINDS)
            .filter(|k| (counts >> (8 * k)) & 0xff != 0)
            .fold(0, |b, k| b | 1 << k)
    }
}

/// Commands held back by a `link_delay` fault, at most this many (the rest are dropped,
/// counted as such).
const DELAY_SLOTS: usize = 64;

/// A [`PlantEnd`] that applies the link faults to the real transport it wraps: the plant
/// sends and receives through it, so the controller sees every fault as the link would make
/// it. Allocation-free per period.
#[derive(Debug)]
pub struct FaultyPlantEnd<L> {
    inner: L,
    entries: Vec<(usize, FaultEntry)>,
    rngs: Vec<ChaCha8Rng>,
    /// Plant time of the last sample sent, s: the time the faults are judged at.
    t_s: f64,
    /// A sample held back by `link_reorder`.
    held_sample: Option<SampleMsg>,
    /// Commands delayed by `link_delay`: (release time, command), oldest first.
    delayed: [(u64, CommandMsg); DELAY_SLOTS],
    delayed_len: usize,
    /// Counts of each [`link_events`] kind since the last [`FaultyPlantEnd::take_events`],
    /// packed one byte per kind (saturating), so that two corruptions in one period count two.
    events: u64,
    /// A lockstep run ([`FaultyPlantEnd::lockstep`]): only the losses apply, and a period
    /// whose sample or command was lost ends its wait at once.
    lockstep: bool,
    /// This period's sample or command was lost by a fault (since the last sample sent).
    period_lost: bool,
}

/// Whether a fault is a loss that a lockstep run applies: a message lost is a period without
/// its command, decided by plant time and the seed alone. Corruption, duplicates, reordering
/// and delay are judged by the real-time loop's clock and queues, and a lockstep run skips
/// them (`hil sim` and `hil run --lockstep` say so).
pub fn applies_in_lockstep(fault: &Fault, bus: bool) -> bool {
    match fault {
        Fault::LinkDrop { .. } | Fault::LinkBurstLoss {} => true,
        Fault::CanBusOff {} => bus,
        _ => false,
    }
}

impl<L: PlantEnd> FaultyPlantEnd<L> {
    /// Wraps `inner` with the link faults of `entries` (others are ignored).
    pub fn new(inner: L, entries: &[FaultEntry], seed: u64) -> Self {
        let entries: Vec<(usize, FaultEntry)> = entries
            .iter()
            .cloned()
            .enumerate()
            .filter(|(_, e)| e.fault.is_link())
            .collect();
        Self {
            rngs: entries.iter().map(|(i, _)| stream(seed, *i)).collect(),
            inner,
            entries,
            t_s: 0.0,
            held_sample: None,
            delayed: [(0, CommandMsg::default()); DELAY_SLOTS],
            delayed_len: 0,
            events: 0,
            lockstep: false,
            period_lost: false,
        }
    }

    /// The plant's end for a lockstep run (`hil sim`, `hil run --lockstep`): only the faults
    /// of `entries` that [`applies_in_lockstep`] (with `bus`: a CAN wire, where a
    /// `can_bus_off` is the plant's end of the bus silent for its window, in plant time:
    /// nothing sent, nothing received, the same periods in both); the run's last sample
    /// (flagged last or abort) always goes through, since it ends the run; and a period whose
    /// sample or command was lost does not wait for its command
    /// ([`FaultyPlantEnd::period_lost`]).
    pub fn lockstep(inner: L, entries: &[FaultEntry], seed: u64, bus: bool) -> Self {
        let mut end = Self::new(inner, &[], seed);
        end.entries = entries
            .iter()
            .cloned()
            .enumerate()
            .filter(|(_, e)| applies_in_lockstep(&e.fault, bus))
            .collect();
        end.rngs = end.entries.iter().map(|(i, _)| stream(seed, *i)).collect();
        end.lockstep = true;
        end
    }

    /// Whether this period's sample or command was lost by a fault (since the last sample
    /// sent): in lockstep no command is coming for it.
    pub fn period_lost(&self) -> bool {
        self.period_lost
    }

    /// The transport wrapped.
    pub fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    /// What the faults did since the last call: per kind of [`link_events`], how many
    /// times, packed one byte per kind (read with [`link_events::count`]).
    pub fn take_events(&mut self) -> u64 {
        std::mem::take(&mut self.events)
    }

    /// Counts one event of `bit` (one of [`link_events`]), saturating at 255.
    fn note(&mut self, bit: u64) {
        let shift = 8 * bit.trailing_zeros();
        if (self.events >> shift) & 0xff != 0xff {
            self.events += 1 << shift;
        }
    }

    /// Draws whether an active fault of this shape hits one message.
    fn hit(&mut self, pick: impl Fn(&Fault) -> Option<f64>) -> bool {
        let t = self.t_s;
        for (j, (_, e)) in self.entries.iter().enumerate() {
            if !e.active(t) {
                continue;
            }
            if let Some(p) = pick(&e.fault) {
                // Draw for every message while active, so the pattern does not depend on
                // which other faults run.
                if self.rngs[j].random::<f64>() < p {
                    return true;
                }
            }
        }
        false
    }

    /// Whether a message going `way` is lost: a burst of loss, or a drop drawn.
    fn lost(&mut self, way: fn(Direction) -> bool) -> bool {
        let burst = self.entries.iter().any(|(_, e)| {
            matches!(e.fault, Fault::LinkBurstLoss {} | Fault::CanBusOff {}) && e.active(self.t_s)
        });
        // Drawn even in a burst, so the drop pattern does not depend on the burst.
        let drop = self.hit(|f| match f {
            Fault::LinkDrop {
                direction,
                probability,
            } if way(*direction) => Some(*probability),
            _ => None,
        });
        burst || drop
    }

    fn corrupt_bit(&mut self) -> u32 {
        self.rngs.first_mut().map_or(0, |r| r.random::<u32>())
    }

    fn delay_ns(&self) -> Option<u64> {
        self.entries.iter().find_map(|(_, e)| match e.fault {
            Fault::LinkDelay { delay_us } if e.active(self.t_s) => Some((delay_us * 1e3) as u64),
            _ => None,
        })
    }

    fn release_delayed(&mut self, now_ns: u64) -> Option<CommandMsg> {
        if self.delayed_len > 0 && self.delayed[0].0 <= now_ns {
            let c = self.delayed[0].1;
            self.delayed.copy_within(1..self.delayed_len, 0);
            self.delayed_len -= 1;
            return Some(c);
        }
        None
    }
}

/// Flips bit `r % 64` of one of the sample's fields, chosen by `r`.
fn corrupt_sample(s: &mut SampleMsg, r: u32) {
    let bit = 1u64 << (r % 64);
    let axis = ((r >> 6) % AXES as u32) as usize;
    match (r >> 8) % 6 {
        0 => s.seq ^= bit,
        1 => s.plant_time_ns ^= bit,
        2 => s.axes[axis].angle_rad = f64::from_bits(s.axes[axis].angle_rad.to_bits() ^ bit),
        3 => s.axes[axis].rate_rad_s = f64::from_bits(s.axes[axis].rate_rad_s.to_bits() ^ bit),
        4 => s.axes[axis].encoder_counts ^= bit as i64,
        _ => s.flags ^= 1 << (r % 32),
    }
}

/// Flips bit `r % 64` of one of the command's fields, chosen by `r`.
fn corrupt_command(c: &mut CommandMsg, r: u32) {
    let bit = 1u64 << (r % 64);
    let axis = ((r >> 6) % AXES as u32) as usize;
    match (r >> 8) % 2 {
        0 => c.seq ^= bit,
        _ => c.axes[axis].u = f64::from_bits(c.axes[axis].u.to_bits() ^ bit),
    }
}

impl<L: PlantEnd> PlantEnd for FaultyPlantEnd<L> {
    fn field_saturations(&self) -> Option<transport::can::protocol::FieldSaturations> {
        self.inner.field_saturations()
    }

    fn forged(&self) -> u64 {
        self.inner.forged()
    }

    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        self.t_s = sample.plant_time_ns as f64 * 1e-9;
        self.period_lost = false;
        if self.entries.is_empty() {
            return self.inner.send_sample(sample);
        }
        let ends_run = sample.flags & (SampleMsg::FLAG_LAST | SampleMsg::FLAG_ABORT) != 0;
        // Drawn for the last sample too, so the pattern does not depend on where the run ends.
        if self.lost(Direction::samples) && !(self.lockstep && ends_run) {
            self.note(link_events::SAMPLE_DROPPED);
            self.period_lost = true;
            return Ok(());
        }
        let mut s = *sample;
        if self.hit(|f| match f {
            Fault::LinkCorrupt {
                direction,
                probability,
            } if direction.samples() => Some(*probability),
            _ => None,
        }) {
            let r = self.corrupt_bit();
            corrupt_sample(&mut s, r);
            self.note(link_events::SAMPLE_CORRUPTED);
        }
        if self.held_sample.is_none()
            && self.hit(|f| match f {
                Fault::LinkReorder { probability } => Some(*probability),
                _ => None,
            })
        {
            self.held_sample = Some(s);
            self.note(link_events::SAMPLE_REORDERED);
            return Ok(());
        }
        self.inner.send_sample(&s)?;
        if let Some(h) = self.held_sample.take() {
            self.inner.send_sample(&h)?;
        }
        if self.hit(|f| match f {
            Fault::LinkDuplicate { probability } => Some(*probability),
            _ => None,
        }) {
            self.inner.send_sample(&s)?;
            self.note(link_events::SAMPLE_DUPLICATED);
        }
        Ok(())
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        if self.entries.is_empty() {
            return self.inner.recv_command(deadline_ns);
        }
        if self.lockstep && self.period_lost {
            // The sample never went out: no command is coming for this period.
            return Ok(None);
        }
        loop {
            let now = rt::monotonic_ns();
            if let Some(c) = self.release_delayed(now) {
                return Ok(Some(c));
            }
            // Wait for the next command, or the next delayed release, whichever is first.
            let wake = if self.delayed_len > 0 {
                deadline_ns.min(self.delayed[0].0)
            } else {
                deadline_ns
            };
            let Some(c) = self.inner.recv_command(wake)? else {
                if rt::monotonic_ns() >= deadline_ns {
                    return Ok(None);
                }
                continue;
            };
            if self.lost(Direction::commands) {
                self.note(link_events::COMMAND_DROPPED);
                if self.lockstep {
                    self.period_lost = true;
                    return Ok(None);
                }
                continue;
            }
            let mut c = c;
            if self.hit(|f| match f {
                Fault::LinkCorrupt {
                    direction,
                    probability,
                } if direction.commands() => Some(*probability),
                _ => None,
            }) {
                let r = self.corrupt_bit();
                corrupt_command(&mut c, r);
                self.note(link_events::COMMAND_CORRUPTED);
            }
            if let Some(d) = self.delay_ns() {
                self.note(link_events::COMMAND_DELAYED);
                if self.delayed_len < DELAY_SLOTS {
                    self.delayed[self.delayed_len] = (rt::monotonic_ns() + d, c);
                    self.delayed_len += 1;
                } else {
                    self.note(link_events::COMMAND_DROPPED);
                }
                continue;
            }
            return Ok(Some(c));
        }
    }

    fn is_cycle_slave(&self) -> bool {
        self.inner.is_cycle_slave()
    }

    fn wait_cycle(&mut self, deadline_ns: u64) -> Result<Option<(u64, u64)>, LinkError> {
        self.inner.wait_cycle(deadline_ns)
    }
}
