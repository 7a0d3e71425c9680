//! The in-process transport: a [`PlantEnd`]/[`ControllerEnd`] pair over two bounded queues in
//! memory ([`pair`]), one per direction. Messages are copied whole, every bit of every field.
//!
//! Each queue is a ring of `capacity` slots allocated by [`pair`]; after that nothing
//! allocates. A send never waits: a full queue is a [`LinkError::Send`] (nothing is
//! overwritten, nothing lost silently).
//!
//! **Waits.** A receive on an empty queue blocks on a condition variable until a message is
//! sent or `deadline_ns` passes (monotonic clock), then returns `None`, never before the
//! deadline; a deadline in the past polls once. So the ends work across threads (each end is
//! `Send`; move one to another thread). A single thread driving both ends in lockstep (send,
//! then receive on the other end) always finds the message it just sent and never waits; a
//! wait on an empty queue from that thread can only time out, so such a caller passes a past
//! deadline (0) to poll.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use super::{ControllerEnd, LinkError, PlantEnd};
use crate::wire::{CommandMsg, SampleMsg};
use rt::monotonic_ns;

/// The transport name, in errors.
pub const TRANSPORT: &str = "in-process";

/// A bounded FIFO over a fixed slice: no allocation after construction.
#[derive(Debug)]
struct Ring<T> {
    slots: Box<[T]>,
    head: usize,
    len: usize,
    /// Receivers waiting on the condition variable: a send wakes one only if there is one
    /// (a lockstep caller on one thread never waits, and pays no `futex` call per message).
    waiters: u32,
}

impl<T: Copy + Default> Ring<T> {
    fn new(capacity: usize) -> Self {
        Ring {
            slots: vec![T::default(); capacity].into_boxed_slice(),
            head: 0,
            len: 0,
            waiters: 0,
        }
    }

    /// Appends `v`; `false` (and nothing changed) when full.
    fn push(&mut self, v: T) -> bool {
        let cap = self.slots.len();
        if self.len == cap {
            return false;
        }
        self.slots[(self.head + self.len) % cap] = v;
        self.len += 1;
        true
    }

    fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let v = self.slots[self.head];
        self.head = (self.head + 1) % self.slots.len();
        self.len -= 1;
        Some(v)
    }
}

/// One direction: a ring and the condition variable its receiver waits on.
#[derive(Debug)]
struct Queue<T> {
    ring: Mutex<Ring<T>>,
    ready: Condvar,
    /// What the queue carries, for errors: "sample", "command".
    what: &'static str,
}

impl<T: Copy + Default> Queue<T> {
    fn new(capacity: usize, what: &'static str) -> Self {
        Queue {
            ring: Mutex::new(Ring::new(capacity)),
            ready: Condvar::new(),
            what,
        }
    }

    /// The ring, also after a panic in another thread that held it: every operation leaves
    /// the ring consistent, so a poisoned lock holds valid data.
    fn lock(&self) -> MutexGuard<'_, Ring<T>> {
        self.ring.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn send(&self, v: T) -> Result<(), LinkError> {
        let mut ring = self.lock();
        if !ring.push(v) {
            return Err(LinkError::Send {
                transport: TRANSPORT,
                detail: format!(
                    "the {} queue is full: {} sent, not yet received",
                    self.what,
                    ring.slots.len()
                ),
            });
        }
        let waiting = ring.waiters > 0;
        drop(ring);
        if waiting {
            self.ready.notify_one();
        }
        Ok(())
    }

    /// The oldest message queued, waiting for one until `deadline_ns` at most.
    fn recv(&self, deadline_ns: u64) -> Option<T> {
        let mut ring = self.lock();
        loop {
            if let Some(v) = ring.pop() {
                return Some(v);
            }
            let now_ns = monotonic_ns();
            if now_ns >= deadline_ns {
                return None;
            }
            // std's condvar waits on CLOCK_MONOTONIC, the clock of `deadline_ns`; a spurious
            // or early wake-up only goes round the loop again.
            let wait = Duration::from_nanos(deadline_ns - now_ns);
            // Counted under the lock the sender takes to push, so no wake-up is lost.
            ring.waiters += 1;
            ring = self
                .ready
                .wait_timeout(ring, wait)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
            ring.waiters -= 1;
        }
    }
}

/// What both ends share.
#[derive(Debug)]
struct Shared {
    samples: Queue<SampleMsg>,
    commands: Queue<CommandMsg>,
}

/// The plant's end of an in-process pair.
#[derive(Debug)]
pub struct InprocPlantEnd(Arc<Shared>);

/// The controller's end of an in-process pair.
#[derive(Debug)]
pub struct InprocControllerEnd(Arc<Shared>);

/// A connected pair whose queues hold `capacity` messages each (samples not yet received by
/// the controller end, commands not yet received by the plant end). Allocates the two rings;
/// nothing after. `capacity` 0 is refused ([`LinkError::Open`]): nothing could ever be sent.
pub fn pair(capacity: usize) -> Result<(InprocPlantEnd, InprocControllerEnd), LinkError> {
    if capacity == 0 {
        return Err(LinkError::Open {
            transport: TRANSPORT,
            detail: "a queue capacity of 0 messages".to_string(),
        });
    }
    let shared = Arc::new(Shared {
        samples: Queue::new(capacity, "sample"),
        commands: Queue::new(capacity, "command"),
    });
    Ok((InprocPlantEnd(shared.clone()), InprocControllerEnd(shared)))
}

impl PlantEnd for InprocPlantEnd {
    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        self.0.samples.send(*sample)
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        Ok(self.0.commands.recv(deadline_ns))
    }
}

impl ControllerEnd for InprocControllerEnd {
    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError> {
        Ok(self.0.samples.recv(deadline_ns))
    }

    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError> {
        self.0.commands.send(*command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_refuses_the_send_and_keeps_what_it_holds() {
        let (mut p, mut c) = pair(2).unwrap();
        for seq in 0..2 {
            p.send_sample(&SampleMsg {
                seq,
                ..SampleMsg::default()
            })
            .unwrap();
        }
        let e = p.send_sample(&SampleMsg::default()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "in-process send failed: the sample queue is full: 2 sent, not yet received"
        );
        assert_eq!(c.recv_sample(0).unwrap().map(|s| s.seq), Some(0));
        assert_eq!(c.recv_sample(0).unwrap().map(|s| s.seq), Some(1));
        assert!(c.recv_sample(0).unwrap().is_none());
    }

    #[test]
    fn a_capacity_of_zero_is_refused() {
        assert!(matches!(pair(0), Err(LinkError::Open { .. })));
    }

    #[test]
    fn a_receiver_on_another_thread_wakes_on_the_send() {
        let (mut p, mut c) = pair(4).unwrap();
        let t = std::thread::spawn(move || {
            c.recv_sample(monotonic_ns() + 5_000_000_000)
                .unwrap()
                .map(|s| s.seq)
        });
        std::thread::sleep(Duration::from_millis(20));
        p.send_sample(&SampleMsg {
            seq: 9,
            ..SampleMsg::default()
        })
        .unwrap();
        assert_eq!(t.join().unwrap(), Some(9));
    }
}
