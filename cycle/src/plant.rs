//! The plant's side of a period: [`PlantCycle`].

use transport::wire::{CommandMsg, SampleMsg, TruthMsg, AXES};

/// How a period waits for its command: the one difference between lockstep and real time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeadlinePolicy {
    /// No timer: each period waits for its command, as long as it takes, up to
    /// `peer_timeout_ns` after its sample was sent, so the run is the in-process `hil sim`
    /// run, through the link. A period that gets no command ends the run
    /// ([`NoCommand`]): lockstep never misses, never overruns, never enters the safe state.
    /// A sample the link refuses to send ends the run too.
    Lockstep {
        /// How long a period waits for its command before the run gives up, ns.
        peer_timeout_ns: u64,
    },
    /// Each period k on an absolute timer: it starts at `t0 + k period_ns`, and its command
    /// is waited for until `deadline_offset_ns` after that start. A command that has not
    /// arrived by then is a counted miss and the previous command is held (ZOH). A sample the
    /// link refuses to send (a CAN bus-off, a full queue) is a lost sample, counted; the loop
    /// and its watchdog go on.
    RealTime {
        /// The period, ns.
        period_ns: u64,
        /// The command deadline after the start of each period, ns.
        deadline_offset_ns: u64,
    },
}

/// The settings of a [`PlantCycle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlantCycleConfig {
    /// Lockstep or real time.
    pub policy: DeadlinePolicy,
    /// Consecutive periods without their command after which the plant enters its safe
    /// state (zero demand, flagged); also how many periods a catch-up keeps waiting for a
    /// controller it last heard from.
    pub safe_after_misses: u64,
    /// Consecutive on-time commands after which the plant leaves its safe state; latched
    /// when `None` (a `Some(0)` is taken as `None`).
    pub rearm_after_commands: Option<u64>,
}

/// The counters of a plant run, cumulative (the truth record's fields of the same names).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlantCounters {
    /// Periods whose command did not arrive by the deadline, the plant on time.
    pub deadline_misses: u64,
    /// Periods the plant itself started a whole period late or more (the harness's
    /// failure, never the controller's), and bus cycles a drive never saw.
    pub overruns: u64,
    /// Commands that answered an older sample, after that sample's deadline.
    pub late_commands: u64,
    /// Periods in a row without their command (late or not); 0 after an on-time command.
    pub consecutive_misses: u64,
    /// Times the plant entered its safe state.
    pub safe_state_entries: u64,
    /// Commands whose CRC did not match: corrupted on the way, never applied.
    pub rejected_commands: u64,
    /// Times the plant left its safe state (re-armed).
    pub safe_state_exits: u64,
    /// Samples the link refused to send (real time only).
    pub send_errors: u64,
}

/// The start of a period, as the driver saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeriodStart {
    /// The plant's period index (its physics index, never skipped).
    pub k: u64,
    /// When the period should have started, ns (0 in lockstep; the SYNC's time for a drive).
    pub planned_ns: u64,
    /// When the plant woke, ns.
    pub wake_ns: u64,
    /// The run's last period (k = N): recorded, not stepped past.
    pub last: bool,
    /// The run is being stopped: this period is its last, flagged abort.
    pub aborting: bool,
}

/// What [`PlantCycle::begin`] says about the period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// The plant woke a whole period late or more: this period is caught up (an overrun).
    pub overrun: bool,
    /// How late the plant woke, ns, for the lateness histogram; `None` in lockstep.
    pub wake_lateness_ns: Option<u64>,
    /// The flags the period's sample carries (`SampleMsg::FLAG_*`: safe state, last, abort).
    pub sample_flags: u32,
}

/// What became of a received command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandVerdict {
    /// Its CRC does not match: corrupted on the way, counted (`rejected_commands`), never
    /// applied, and not a sign of life from the controller.
    Rejected,
    /// It answers an older sample, after that sample's deadline: counted (`late_commands`),
    /// never applied.
    Late,
    /// It carries a sequence number beyond this period's sample: ignored.
    Ahead,
    /// This period's command: held from now on. Stop receiving for this period.
    Accepted,
}

/// What to do about a sample the link refused to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SendErrorAction {
    /// Lockstep: the run cannot go on.
    Fatal,
    /// Real time: a lost sample, counted; `first` when it is the run's first (log it once).
    Counted { first: bool },
}

/// A lockstep period got no command within the peer timeout: the controller is not
/// answering, and the run ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NoCommand {
    /// The period.
    pub k: u64,
}

impl std::fmt::Display for NoCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "no command for sample {}", self.k)
    }
}

impl std::error::Error for NoCommand {}

/// The end of a period: what the plant holds over it and what its record says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodEnd {
    /// The period.
    pub k: u64,
    /// The demand to hold over the period (ZOH): the held command's, zero in the safe state.
    pub demand: [f64; AXES],
    /// Whether to integrate the period with `demand` (not after the last period or an abort).
    pub apply: bool,
    /// The record's flags (`TruthMsg::FLAG_*`).
    pub flags: u32,
    /// The record's deadline, ns: the start plus the deadline offset; 0 in lockstep.
    pub deadline_ns: u64,
    /// When this period's command arrived, ns; 0 without one.
    pub command_rx_ns: u64,
    /// The sequence number of the command held (0 before the first).
    pub command_seq: u64,
    /// Sample sent to command received, ns, when the command arrived.
    pub round_trip_ns: Option<u64>,
    /// The plant entered its safe state this period, after this many consecutive misses.
    pub entered_safe: Option<u64>,
    /// The plant left its safe state this period, after this many on-time commands.
    pub left_safe: Option<u64>,
    /// The counters after the period.
    pub counters: PlantCounters,
}

/// The period in progress.
#[derive(Debug, Clone, Copy, Default)]
struct Period {
    start: Option<PeriodStart>,
    overrun: bool,
    seq: u64,
    sample_sent_ns: u64,
    got: Option<(CommandMsg, u64)>,
    heard: bool,
    /// A fault lost the period's sample or command on purpose ([`PlantCycle::lost_on_link`]).
    lost: bool,
}

/// The plant's period as a state machine: deadline policy, command acceptance, watchdog,
/// safe state, re-arm and catch-up after a late wake. Time comes in as `u64` ns; it reads no
/// clock, does no I/O, allocates nothing and logs nothing (it returns what to log).
///
/// Per period: [`begin`](Self::begin) (the wake-up), [`sample_sent`](Self::sample_sent)
/// (gives the command deadline), [`command`](Self::command) for each command received until
/// one is [`CommandVerdict::Accepted`] or the deadline passes, then [`end`](Self::end).
#[derive(Debug, Clone)]
pub struct PlantCycle {
    cfg: PlantCycleConfig,
    c: PlantCounters,
    held: CommandMsg,
    safe: bool,
    armed: bool,
    on_time: u64,
    last_heard_k: u64,
    period: Period,
}

impl PlantCycle {
    /// A plant that holds zero demand (no command yet), its watchdog not armed.
    pub fn new(cfg: PlantCycleConfig) -> Self {
        let cfg = PlantCycleConfig {
            rearm_after_commands: cfg.rearm_after_commands.filter(|n| *n > 0),
            ..cfg
        };
        Self {
            cfg,
            c: PlantCounters::default(),
            held: CommandMsg::default(),
            safe: false,
            armed: false,
            on_time: 0,
            last_heard_k: 0,
            period: Period::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PlantCycleConfig {
        &self.cfg
    }

    /// The counters so far.
    pub fn counters(&self) -> PlantCounters {
        self.c
    }

    /// In the safe state (zero demand).
    pub fn is_safe(&self) -> bool {
        self.safe
    }

    /// The command held (the last accepted one).
    pub fn held(&self) -> &CommandMsg {
        &self.held
    }

    fn is_lockstep(&self) -> bool {
        matches!(self.cfg.policy, DeadlinePolicy::Lockstep { .. })
    }

    /// Whether the driver sleeps until each period's planned start (real time on the
    /// plant's own timer).
    pub fn sleeps(&self) -> bool {
        !self.is_lockstep()
    }

    /// The planned start of period `k` on a timer started at `t0_ns`: `t0_ns + k period_ns`
    /// in real time, 0 in lockstep (no timer).
    pub fn planned_ns(&self, t0_ns: u64, k: u64) -> u64 {
        match self.cfg.policy {
            DeadlinePolicy::Lockstep { .. } => 0,
            DeadlinePolicy::RealTime { period_ns, .. } => t0_ns + k * period_ns,
        }
    }

    /// The plant woke for a period. In real time a wake-up a whole period or more after the
    /// planned start is an overrun: the host stopped the plant, and physics time never
    /// skips, so the period is gone through anyway, caught up (each such period counted as
    /// an overrun at [`end`](Self::end), never as the controller's deadline miss). Returns
    /// the sample's flags: the safe state (as it stands at the start of the period), last,
    /// abort.
    pub fn begin(&mut self, start: PeriodStart) -> Wake {
        let (overrun, wake_lateness_ns) = match self.cfg.policy {
            DeadlinePolicy::Lockstep { .. } => (false, None),
            DeadlinePolicy::RealTime { period_ns, .. } => (
                start.wake_ns >= start.planned_ns + period_ns,
                Some(start.wake_ns.saturating_sub(start.planned_ns)),
            ),
        };
        let mut sample_flags = 0;
        if self.safe {
            sample_flags |= SampleMsg::FLAG_SAFE_STATE;
        }
        if start.last {
            sample_flags |= SampleMsg::FLAG_LAST;
        }
        if start.aborting {
            sample_flags |= SampleMsg::FLAG_ABORT;
        }
        self.period = Period {
            start: Some(start),
            overrun,
            ..Period::default()
        };
        Wake {
            overrun,
            wake_lateness_ns,
            sample_flags,
        }
    }

    /// The period's sample (sequence number `seq`) was sent at `sent_ns` (or refused: call
    /// it anyway). Returns until when to wait for its command, ns:
    /// - lockstep: the peer timeout after the send;
    /// - real time, on time: the period's start plus the deadline offset;
    /// - real time, catching up after a late wake: the loop stays closed in plant time, so
    ///   the command is waited for a deadline's budget after the send, as long as the
    ///   controller was heard from within `safe_after_misses` periods (a host stall stops it
    ///   too, and it may resume a little after the plant); after that 0 (each command is
    ///   polled once), so a stopped controller does not slow the catch-up down.
    pub fn sample_sent(&mut self, seq: u64, sent_ns: u64) -> u64 {
        self.period.seq = seq;
        self.period.sample_sent_ns = sent_ns;
        let k = self.period.start.map_or(0, |s| s.k);
        let planned_ns = self.period.start.map_or(0, |s| s.planned_ns);
        match self.cfg.policy {
            DeadlinePolicy::Lockstep { peer_timeout_ns } => sent_ns.saturating_add(peer_timeout_ns),
            DeadlinePolicy::RealTime {
                deadline_offset_ns, ..
            } if self.period.overrun => {
                if k.saturating_sub(self.last_heard_k) < self.cfg.safe_after_misses {
                    sent_ns + deadline_offset_ns
                } else {
                    0
                }
            }
            DeadlinePolicy::RealTime {
                deadline_offset_ns, ..
            } => planned_ns + deadline_offset_ns,
        }
    }

    /// The link refused to send the period's sample: fatal in lockstep; in real time a lost
    /// sample, counted (`send_errors`), and the loop and its watchdog go on.
    pub fn on_send_error(&mut self) -> SendErrorAction {
        if self.is_lockstep() {
            return SendErrorAction::Fatal;
        }
        self.c.send_errors += 1;
        SendErrorAction::Counted {
            first: self.c.send_errors == 1,
        }
    }

    /// A command received at `rx_ns` while waiting for this period's. A corrupted one is
    /// rejected; any other one, even for an older sample, means the controller is back (a
    /// catch-up waits for its commands again). The one for this period's sample is accepted;
    /// one for an older sample is late (counted); one for a newer sample is ignored.
    pub fn command(&mut self, cmd: &CommandMsg, rx_ns: u64) -> CommandVerdict {
        if !cmd.is_intact() {
            self.c.rejected_commands += 1;
            return CommandVerdict::Rejected;
        }
        self.period.heard = true;
        if cmd.seq == self.period.seq {
            self.period.got = Some((*cmd, rx_ns));
            return CommandVerdict::Accepted;
        }
        if cmd.seq < self.period.seq {
            self.c.late_commands += 1;
            return CommandVerdict::Late;
        }
        CommandVerdict::Ahead
    }

    /// A link fault lost this period's sample or command, by plant time and seed (a lockstep
    /// run's `link_drop`, `link_burst_loss` or `can_bus_off`): no command is coming, and in
    /// lockstep the period ends as a miss (the command held, the watchdog counting, the safe
    /// state after `safe_after_misses`), exactly as the real-time loop ends it at its
    /// deadline, instead of ending the run ([`NoCommand`]). In real time the deadline does
    /// the same, and this changes nothing.
    pub fn lost_on_link(&mut self) {
        self.period.lost = true;
    }

    /// Closes the period, in this order:
    /// 1. a controller heard from (any intact command) is remembered for the catch-up;
    /// 2. an overrun is counted and flagged, answered or not (never a deadline miss);
    /// 3. with its command: the watchdog arms, the command is held, the misses in a row
    ///    reset, one more on-time command; without: in lockstep (not aborting, not
    ///    [`lost_on_link`](Self::lost_on_link)) the run ends ([`NoCommand`], nothing
    ///    changed); else the on-time run resets and the watchdog
    ///    counts the period (late or not: a drive whose controller is silent that long stops,
    ///    however the time passed), and a period the plant was on time for is a deadline
    ///    miss, flagged;
    /// 4. the watchdog, armed by the first command (before it the plant holds zero demand
    ///    anyway, and a drive emulator must not trip while its controller starts up), trips
    ///    at `safe_after_misses` misses in a row: safe state (zero demand), entered once;
    /// 5. re-arm: with `rearm_after_commands = Some(n)`, a controller that came back with `n`
    ///    on-time commands in a row leaves the safe state;
    /// 6. the demand (zero when safe) and the record's flags (safe, last, abort).
    pub fn end(&mut self) -> Result<PeriodEnd, NoCommand> {
        let p = self.period;
        let start = p.start.unwrap_or(PeriodStart {
            k: 0,
            planned_ns: 0,
            wake_ns: 0,
            last: false,
            aborting: false,
        });
        let k = start.k;
        if p.got.is_none() && self.is_lockstep() && !start.aborting && !p.lost {
            return Err(NoCommand { k });
        }
        if p.heard {
            self.last_heard_k = k;
        }
        let mut flags = 0;
        if p.overrun {
            self.c.overruns += 1;
            flags |= TruthMsg::FLAG_OVERRUN;
        }
        let (command_rx_ns, round_trip_ns) = match p.got {
            Some((cmd, rx_ns)) => {
                self.armed = true;
                self.held = cmd;
                self.c.consecutive_misses = 0;
                self.on_time += 1;
                (rx_ns, Some(rx_ns.saturating_sub(p.sample_sent_ns)))
            }
            None => {
                self.on_time = 0;
                self.c.consecutive_misses += 1;
                if !p.overrun {
                    self.c.deadline_misses += 1;
                    flags |= TruthMsg::FLAG_MISS;
                }
                (0, None)
            }
        };
        let (entered_safe, left_safe) = self.watchdog();
        let demand = if self.safe {
            [0.0; AXES]
        } else {
            self.held.u()
        };
        if self.safe {
            flags |= TruthMsg::FLAG_SAFE_STATE;
        }
        if start.last || start.aborting {
            flags |= TruthMsg::FLAG_LAST;
        }
        if start.aborting {
            flags |= TruthMsg::FLAG_ABORT;
        }
        let deadline_ns = match self.cfg.policy {
            DeadlinePolicy::Lockstep { .. } => 0,
            DeadlinePolicy::RealTime {
                deadline_offset_ns, ..
            } => start.planned_ns + deadline_offset_ns,
        };
        Ok(PeriodEnd {
            k,
            demand,
            apply: !start.last && !start.aborting,
            flags,
            deadline_ns,
            command_rx_ns,
            command_seq: self.held.seq,
            round_trip_ns,
            entered_safe,
            left_safe,
            counters: self.c,
        })
    }

    /// Steps 4 and 5 of [`end`](Self::end): returns (entered after n misses, left after n
    /// on-time commands).
    fn watchdog(&mut self) -> (Option<u64>, Option<u64>) {
        let mut entered = None;
        if !self.safe && self.armed && self.c.consecutive_misses >= self.cfg.safe_after_misses {
            self.safe = true;
            self.c.safe_state_entries += 1;
            entered = Some(self.c.consecutive_misses);
        }
        let mut left = None;
        if let Some(n) = self.cfg.rearm_after_commands {
            if self.safe && self.on_time >= n {
                self.safe = false;
                self.c.safe_state_exits += 1;
                left = Some(self.on_time);
            }
        }
        (entered, left)
    }

    /// A drive's bus cycle the plant never saw (a SYNC missed, see [`BusCycles`]): physics
    /// time never skips, so the period is gone through holding the command (zero when
    /// safe), counted as an overrun, with no sample, no command and no watchdog count.
    /// Returns the demand to hold over it.
    pub fn skip_period(&mut self) -> [f64; AXES] {
        self.c.overruns += 1;
        if self.safe {
            [0.0; AXES]
        } else {
            self.held.u()
        }
    }
}

/// As a drive (a cycle slave), the bus numbers the cycles: the plant answers the SYNC it
/// saw, and goes through the cycles it missed ([`PlantCycle::skip_period`]); its own k stays
/// its physics index.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BusCycles {
    next: Option<u64>,
}

impl BusCycles {
    /// SYNC `ks` seen at plant period `k` of a run of `n` periods: returns how many periods
    /// to skip before answering it (the SYNCs missed since the last one, none at the first,
    /// and never the run's last period).
    pub fn seen(&mut self, ks: u64, k: u64, n: u64) -> u64 {
        let skip = match self.next {
            Some(expected) => ks
                .min(expected + n.saturating_sub(k))
                .saturating_sub(expected)
                .min(n.saturating_sub(k + 1)),
            None => 0,
        };
        self.next = Some(ks + 1);
        skip
    }

    /// The sequence number the period's sample carries: the bus's cycle, so the command's
    /// echo matches; `None` before the first SYNC (the plant's own k).
    pub fn sample_seq(&self) -> Option<u64> {
        self.next.map(|n| n - 1)
    }
}
