//! The state machines in simulated time: a plant driver and a link on a fake clock, a
//! scripted controller. Deterministic: no process, no real clock.

use transport::wire::{AxisCommand, CommandMsg, SampleMsg, TruthMsg};

use crate::*;

const TS_NS: u64 = 1_000_000;
const DEADLINE_NS: u64 = 800_000;
const T0_NS: u64 = 1_000_000_000;
/// What the simulated send of a sample costs the plant.
const SEND_NS: u64 = 5_000;
/// The scripted controller's usual answer time after a sample is sent.
const ANSWER_NS: u64 = 200_000;

fn command(seq: u64) -> CommandMsg {
    let mut c = CommandMsg {
        seq,
        axes: [AxisCommand {
            u: 1.0 + seq as f64,
        }; 3],
        ..CommandMsg::default()
    };
    c.seal();
    c
}

fn corrupt(seq: u64) -> CommandMsg {
    let mut c = command(seq);
    c.axes[0].u = -99.0; // changed after the seal
    c
}

fn sample(seq: u64) -> SampleMsg {
    let mut s = SampleMsg {
        seq,
        plant_time_ns: seq * TS_NS,
        ..SampleMsg::default()
    };
    s.seal();
    s
}

fn real_time(safe_after_misses: u64, rearm: Option<u64>) -> PlantCycleConfig {
    PlantCycleConfig {
        policy: DeadlinePolicy::RealTime {
            period_ns: TS_NS,
            deadline_offset_ns: DEADLINE_NS,
        },
        safe_after_misses,
        rearm_after_commands: rearm,
    }
}

/// A scripted controller: given (k, sample sent at), the commands it sends and when each
/// arrives at the plant.
type Script = Box<dyn FnMut(u64, u64) -> Vec<(u64, CommandMsg)>>;

/// One simulated period, as the driver saw it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    wake: Wake,
    sent_ns: u64,
    wait_until_ns: u64,
    end: PeriodEnd,
}

/// The plant process's loop on a fake clock: sleeps to each period's start (unless late),
/// sends the sample, waits for commands on a simulated link, ends the period.
struct Sim {
    cycle: PlantCycle,
    now_ns: u64,
    /// Commands in flight: (arrival, command), in arrival order.
    link: Vec<(u64, CommandMsg)>,
    controller: Script,
    seen: Vec<Seen>,
}

impl Sim {
    fn new(
        cfg: PlantCycleConfig,
        controller: impl FnMut(u64, u64) -> Vec<(u64, CommandMsg)> + 'static,
    ) -> Self {
        Sim {
            cycle: PlantCycle::new(cfg),
            now_ns: T0_NS,
            link: Vec::new(),
            controller: Box::new(controller),
            seen: Vec::new(),
        }
    }

    /// The link's `recv_command(deadline)`: the next command that has arrived by the
    /// deadline (waiting for it), else `None` at the deadline; a past deadline polls once.
    fn recv(&mut self, deadline_ns: u64) -> Option<CommandMsg> {
        match self.link.first() {
            Some(&(at, c)) if at <= deadline_ns.max(self.now_ns) => {
                self.link.remove(0);
                self.now_ns = self.now_ns.max(at);
                Some(c)
            }
            _ => {
                self.now_ns = self.now_ns.max(deadline_ns);
                None
            }
        }
    }

    /// Period k; the host stops the plant for `stall_ns` before it wakes.
    fn period(&mut self, k: u64, stall_ns: u64) -> Seen {
        let planned_ns = self.cycle.planned_ns(T0_NS, k);
        if self.cycle.sleeps() {
            self.now_ns = self.now_ns.max(planned_ns);
        }
        self.now_ns += stall_ns;
        let wake = self.cycle.begin(PeriodStart {
            k,
            planned_ns,
            wake_ns: self.now_ns,
            last: false,
            aborting: false,
        });
        let sent_ns = self.now_ns;
        self.now_ns += SEND_NS;
        let wait_until_ns = self.cycle.sample_sent(k, sent_ns);
        let mut answers = (self.controller)(k, sent_ns);
        self.link.append(&mut answers);
        self.link.sort_by_key(|(at, _)| *at);
        while let Some(c) = self.recv(wait_until_ns) {
            let rx_ns = self.now_ns;
            if self.cycle.command(&c, rx_ns) == CommandVerdict::Accepted {
                break;
            }
        }
        let end = self.cycle.end().expect("real time never ends a run");
        let s = Seen {
            wake,
            sent_ns,
            wait_until_ns,
            end,
        };
        self.seen.push(s);
        s
    }

    fn run(&mut self, ks: std::ops::Range<u64>) {
        for k in ks {
            self.period(k, 0);
        }
    }
}

/// A controller that answers every sample `ANSWER_NS` after it was sent.
fn prompt(k: u64, sent_ns: u64) -> Vec<(u64, CommandMsg)> {
    vec![(sent_ns + ANSWER_NS, command(k))]
}

#[test]
fn on_time_commands_are_held_and_never_missed() {
    let mut sim = Sim::new(real_time(20, None), prompt);
    sim.run(0..50);
    for s in &sim.seen {
        assert!(!s.wake.overrun);
        assert_eq!(s.wait_until_ns, T0_NS + s.end.k * TS_NS + DEADLINE_NS);
        assert_eq!(s.end.deadline_ns, s.wait_until_ns);
        assert_eq!(s.end.command_seq, s.end.k);
        assert_eq!(s.end.demand, command(s.end.k).u());
        assert_eq!(s.end.round_trip_ns, Some(ANSWER_NS));
        assert_eq!(s.end.command_rx_ns, s.sent_ns + ANSWER_NS);
        assert_eq!(s.end.flags, 0);
        assert!(s.end.apply);
    }
    assert_eq!(sim.cycle.counters(), PlantCounters::default());
}

/// The plant wakes 150 periods late: every period is still gone through (the loop stays
/// closed in plant time), each late one an overrun, never a deadline miss.
#[test]
fn host_stall_of_150_ms_is_caught_up_as_overruns() {
    let mut sim = Sim::new(real_time(20, None), prompt);
    sim.run(0..100);
    let first = sim.period(100, 150 * TS_NS);
    assert!(first.wake.overrun);
    assert_eq!(first.wake.wake_lateness_ns, Some(150 * TS_NS));
    sim.run(101..600);
    let overrun: Vec<u64> = sim
        .seen
        .iter()
        .filter(|s| s.wake.overrun)
        .map(|s| s.end.k)
        .collect();
    // One run of catch-up periods from k = 100 on, at least the 150 periods lost.
    assert!(overrun.len() >= 150, "{}", overrun.len());
    assert_eq!(
        overrun,
        (100..100 + overrun.len() as u64).collect::<Vec<_>>()
    );
    let c = sim.cycle.counters();
    assert_eq!(c.overruns, overrun.len() as u64);
    assert_eq!(c.deadline_misses, 0);
    assert_eq!(c.consecutive_misses, 0);
    assert_eq!(c.safe_state_entries, 0);
    for s in &sim.seen {
        // Physics time never skips: every period held its own command.
        assert_eq!(s.end.command_seq, s.end.k);
        assert!(s.end.apply);
        assert_eq!(s.end.flags & TruthMsg::FLAG_MISS, 0);
        if s.wake.overrun {
            assert_eq!(s.end.flags, TruthMsg::FLAG_OVERRUN);
            // Waited for a deadline's budget after the send: the controller was heard.
            assert_eq!(s.wait_until_ns, s.sent_ns + DEADLINE_NS);
            // The record keeps the period's own deadline.
            assert_eq!(s.end.deadline_ns, T0_NS + s.end.k * TS_NS + DEADLINE_NS);
        }
    }
}

/// The controller stops for good with the stall: the catch-up waits for it while it was
/// heard from within `safe_after_misses` periods, then polls once per period.
#[test]
fn catch_up_polls_a_controller_not_heard_from_for_the_watchdog_count() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| {
        if k < 100 {
            prompt(k, sent)
        } else {
            Vec::new()
        }
    });
    sim.run(0..100);
    sim.period(100, 150 * TS_NS);
    sim.run(101..400);
    for s in sim.seen.iter().filter(|s| s.wake.overrun) {
        let k = s.end.k;
        if k - 99 < 20 {
            assert_eq!(s.wait_until_ns, s.sent_ns + DEADLINE_NS, "k = {k}");
        } else {
            assert_eq!(s.wait_until_ns, 0, "k = {k}");
        }
        assert_eq!(s.end.flags & TruthMsg::FLAG_MISS, 0);
    }
    // The watchdog counts the catch-up's periods too: it trips at the 20th, k = 119.
    let tripped: Vec<_> = sim
        .seen
        .iter()
        .filter(|s| s.end.entered_safe.is_some())
        .collect();
    assert_eq!(tripped.len(), 1);
    assert_eq!(tripped[0].end.k, 119);
    assert_eq!(tripped[0].end.entered_safe, Some(20));
    let c = sim.cycle.counters();
    let overruns = sim.seen.iter().filter(|s| s.wake.overrun).count() as u64;
    assert_eq!(c.overruns, overruns);
    // Only the periods after the catch-up, the plant on time again, are deadline misses.
    assert_eq!(c.deadline_misses, 300 - overruns);
    assert_eq!(c.consecutive_misses, 300);
}

/// A controller heard from again during a catch-up (even with a command for an older
/// sample) is waited for again.
#[test]
fn catch_up_waits_again_for_a_controller_heard_from_again() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| {
        if (100..130).contains(&k) {
            Vec::new()
        } else {
            prompt(k, sent)
        }
    });
    sim.run(0..100);
    sim.period(100, 150 * TS_NS);
    sim.run(101..600);
    // Polled from k = 119 on; command 130 arrives while the plant polls, late.
    let polled: Vec<u64> = sim
        .seen
        .iter()
        .filter(|s| s.wake.overrun && s.wait_until_ns == 0)
        .map(|s| s.end.k)
        .collect();
    assert_eq!(polled.first(), Some(&119));
    let heard = sim
        .seen
        .iter()
        .find(|s| s.end.counters.late_commands > 0)
        .expect("command 130, late")
        .end
        .k;
    assert!(heard > 130 && sim.seen[heard as usize].wake.overrun);
    assert_eq!(*polled.last().unwrap(), heard);
    let next = &sim.seen[heard as usize + 1];
    assert!(next.wake.overrun);
    assert_eq!(next.wait_until_ns, next.sent_ns + DEADLINE_NS);
    assert_eq!(next.end.command_seq, next.end.k, "the loop is closed again");
    // The watchdog tripped at k = 119 (latched): all of it overruns, no deadline miss.
    assert_eq!(sim.cycle.counters().safe_state_entries, 1);
    assert_eq!(sim.cycle.counters().deadline_misses, 0);
}

/// The controller resumes late after the stall: its first catch-up answers come after the
/// budget (late, each period a watchdog count but no deadline miss), then on time.
#[test]
fn catch_up_with_a_late_controller() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| {
        let answer = if (100..105).contains(&k) {
            DEADLINE_NS + 300_000
        } else {
            ANSWER_NS
        };
        vec![(sent + answer, command(k))]
    });
    sim.run(0..100);
    sim.period(100, 150 * TS_NS);
    sim.run(101..500);
    let c = sim.cycle.counters();
    assert_eq!(c.deadline_misses, 0);
    assert_eq!(c.safe_state_entries, 0);
    // Commands 100..105 each came during the next period: late, never applied.
    assert_eq!(c.late_commands, 5);
    for s in &sim.seen[100..106] {
        assert!(s.wake.overrun);
        assert_eq!(s.wait_until_ns, s.sent_ns + DEADLINE_NS);
        assert_eq!(s.end.flags, TruthMsg::FLAG_OVERRUN);
    }
    for s in &sim.seen[100..105] {
        assert_eq!(s.end.command_rx_ns, 0);
        assert_eq!(s.end.command_seq, 99);
        assert_eq!(s.end.demand, command(99).u());
    }
    assert_eq!(sim.seen[104].end.counters.consecutive_misses, 5);
    assert_eq!(sim.seen[105].end.command_seq, 105);
    assert_eq!(sim.seen[105].end.counters.consecutive_misses, 0);
    assert!(sim
        .seen
        .iter()
        .all(|s| s.end.command_seq != 100 && s.end.k < 500));
}

/// Command k arrives after deadline k, during period k + 1: a deadline miss for k, a late
/// command in k + 1, never applied to k + 1.
#[test]
fn a_command_late_by_one_period_is_a_miss_and_a_late_command() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| {
        let answer = if k == 10 { TS_NS + 100_000 } else { ANSWER_NS };
        vec![(sent + answer, command(k))]
    });
    sim.run(0..20);
    let s10 = sim.seen[10].end;
    assert_eq!(s10.flags, TruthMsg::FLAG_MISS);
    assert_eq!(s10.counters.deadline_misses, 1);
    assert_eq!(s10.counters.late_commands, 0);
    assert_eq!(s10.command_seq, 9);
    assert_eq!(s10.demand, command(9).u());
    let s11 = sim.seen[11].end;
    assert_eq!(s11.flags, 0);
    assert_eq!(s11.counters.late_commands, 1);
    assert_eq!(s11.counters.deadline_misses, 1);
    assert_eq!(s11.command_seq, 11);
    assert_eq!(s11.demand, command(11).u());
    assert!(sim.seen.iter().all(|s| s.end.command_seq != 10));
    assert_eq!(sim.cycle.counters().overruns, 0);
}

/// A controller silent for `n` periods after k = 10.
fn silent_for(n: u64) -> impl FnMut(u64, u64) -> Vec<(u64, CommandMsg)> {
    move |k, sent| {
        if (10..10 + n).contains(&k) {
            Vec::new()
        } else {
            prompt(k, sent)
        }
    }
}

#[test]
fn nineteen_misses_do_not_trip_the_watchdog() {
    let mut sim = Sim::new(real_time(20, None), silent_for(19));
    sim.run(0..60);
    let c = sim.cycle.counters();
    assert_eq!(c.deadline_misses, 19);
    assert_eq!(c.safe_state_entries, 0);
    assert!(!sim.cycle.is_safe());
    assert_eq!(sim.seen[28].end.counters.consecutive_misses, 19);
    assert_eq!(sim.seen[29].end.counters.consecutive_misses, 0);
    assert!(sim
        .seen
        .iter()
        .all(|s| s.end.flags & TruthMsg::FLAG_SAFE_STATE == 0));
}

#[test]
fn twenty_misses_trip_the_watchdog_at_the_twentieth_latched() {
    let mut sim = Sim::new(real_time(20, None), silent_for(20));
    sim.run(0..60);
    for s in &sim.seen[..29] {
        assert_eq!(s.end.entered_safe, None);
        assert_eq!(s.end.flags & TruthMsg::FLAG_SAFE_STATE, 0);
    }
    let trip = sim.seen[29].end;
    assert_eq!(trip.entered_safe, Some(20));
    assert_eq!(trip.flags, TruthMsg::FLAG_MISS | TruthMsg::FLAG_SAFE_STATE);
    assert_eq!(trip.demand, [0.0; 3]);
    assert_eq!(trip.counters.safe_state_entries, 1);
    // The sample of the next period carries the flag; latched though the controller is
    // back (rearm None): zero demand, entered once.
    assert_eq!(sim.seen[30].wake.sample_flags, SampleMsg::FLAG_SAFE_STATE);
    for s in &sim.seen[30..] {
        assert_eq!(s.end.demand, [0.0; 3]);
        assert_eq!(s.end.flags, TruthMsg::FLAG_SAFE_STATE);
        assert_eq!(
            s.end.command_seq, s.end.k,
            "commands still held, not applied"
        );
        assert_eq!(s.end.left_safe, None);
    }
    assert_eq!(sim.cycle.counters().safe_state_entries, 1);
    assert_eq!(sim.cycle.counters().safe_state_exits, 0);
}

/// No trip while the controller starts up: the watchdog arms with the first command.
#[test]
fn the_watchdog_arms_with_the_first_command() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| {
        if k < 100 || (110..130).contains(&k) {
            Vec::new()
        } else {
            prompt(k, sent)
        }
    });
    sim.run(0..100);
    let c = sim.cycle.counters();
    assert_eq!((c.deadline_misses, c.consecutive_misses), (100, 100));
    assert_eq!(c.safe_state_entries, 0);
    assert!(sim.seen.iter().all(|s| s.end.demand == [0.0; 3]));
    assert!(sim.seen.iter().all(|s| s.end.command_seq == 0));
    sim.run(100..140);
    let tripped: Vec<u64> = sim
        .seen
        .iter()
        .filter(|s| s.end.entered_safe.is_some())
        .map(|s| s.end.k)
        .collect();
    assert_eq!(tripped, vec![129]);
}

#[test]
fn rearm_after_exactly_n_on_time_commands() {
    // Silent 10..30 (trips at 29); back at 30, but misses 33; back for good at 34.
    let mut sim = Sim::new(real_time(20, Some(5)), |k, sent| {
        if (10..30).contains(&k) || k == 33 {
            Vec::new()
        } else {
            prompt(k, sent)
        }
    });
    sim.run(0..50);
    assert_eq!(sim.seen[29].end.entered_safe, Some(20));
    for s in &sim.seen[29..38] {
        assert_eq!(s.end.demand, [0.0; 3], "k = {}", s.end.k);
        assert_eq!(s.end.left_safe, None);
        assert_ne!(s.end.flags & TruthMsg::FLAG_SAFE_STATE, 0);
    }
    let left = sim.seen[38].end;
    assert_eq!(left.left_safe, Some(5));
    assert_eq!(left.demand, command(38).u());
    assert_eq!(left.flags, 0);
    assert_eq!(left.counters.safe_state_exits, 1);
    assert_eq!(sim.seen[39].wake.sample_flags, 0);
    let c = sim.cycle.counters();
    assert_eq!((c.safe_state_entries, c.safe_state_exits), (1, 1));
}

#[test]
fn rearm_of_zero_is_latched() {
    let mut sim = Sim::new(real_time(20, Some(0)), silent_for(20));
    sim.run(0..80);
    assert!(sim.cycle.is_safe());
    assert_eq!(sim.cycle.counters().safe_state_exits, 0);
}

#[test]
fn corrupt_commands_are_rejected_and_never_applied() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| match k {
        // Only a corrupted one: a miss.
        5 => vec![(sent + ANSWER_NS, corrupt(5))],
        // A corrupted one, then the intact one: the intact one is taken.
        6 => vec![
            (sent + ANSWER_NS, corrupt(6)),
            (sent + ANSWER_NS + 1, command(6)),
        ],
        _ => prompt(k, sent),
    });
    sim.run(0..10);
    let s5 = sim.seen[5].end;
    assert_eq!(s5.flags, TruthMsg::FLAG_MISS);
    assert_eq!(s5.command_seq, 4);
    assert_eq!(s5.demand, command(4).u());
    assert_eq!(s5.counters.rejected_commands, 1);
    let s6 = sim.seen[6].end;
    assert_eq!(s6.command_seq, 6);
    assert_eq!(s6.demand, command(6).u());
    assert_eq!(s6.counters.rejected_commands, 2);
    assert!(sim.seen.iter().all(|s| s.end.demand[0] != -99.0));
    assert_eq!(sim.cycle.counters().late_commands, 0);
}

#[test]
fn a_corrupt_command_is_no_sign_of_life_in_a_catch_up() {
    let mut cycle = PlantCycle::new(real_time(3, None));
    let mut k = 0;
    let mut period = |cycle: &mut PlantCycle, cmds: &[CommandMsg], wake_ns: u64| {
        let planned = cycle.planned_ns(T0_NS, k);
        cycle.begin(PeriodStart {
            k,
            planned_ns: planned,
            wake_ns: planned + wake_ns,
            last: false,
            aborting: false,
        });
        let until = cycle.sample_sent(k, planned + wake_ns);
        for c in cmds {
            cycle.command(c, planned + wake_ns + 1);
        }
        k += 1;
        (until, cycle.end().unwrap())
    };
    period(&mut cycle, &[command(0)], 0);
    for _ in 1..3 {
        period(&mut cycle, &[corrupt(99)], 5 * TS_NS);
    }
    let (until, end) = period(&mut cycle, &[], 5 * TS_NS);
    assert_eq!(until, 0, "last heard at k = 0, three periods ago: polled");
    assert_eq!(end.counters.rejected_commands, 2);
    assert_eq!(end.entered_safe, Some(3));
}

#[test]
fn duplicate_and_older_commands_then_the_right_one() {
    let mut sim = Sim::new(real_time(20, None), |k, sent| match k {
        // Twice: the second stays queued and is an older one in period 4.
        3 => vec![
            (sent + ANSWER_NS, command(3)),
            (sent + ANSWER_NS, command(3)),
        ],
        // Older ones first, then the right one.
        7 => vec![
            (sent + 1_000, command(2)),
            (sent + 2_000, command(6)),
            (sent + 3_000, command(7)),
        ],
        // One for a sample not sent yet: ignored.
        9 => vec![(sent + 1_000, command(12)), (sent + 2_000, command(9))],
        _ => prompt(k, sent),
    });
    sim.run(0..10);
    assert_eq!(sim.seen[3].end.counters.late_commands, 0);
    assert_eq!(sim.seen[4].end.counters.late_commands, 1);
    assert_eq!(sim.seen[4].end.command_seq, 4);
    let s7 = sim.seen[7].end;
    assert_eq!(s7.counters.late_commands, 3);
    assert_eq!(s7.command_seq, 7);
    assert_eq!(s7.demand, command(7).u());
    // All three had arrived before the send was done.
    assert_eq!(s7.command_rx_ns, sim.seen[7].sent_ns + SEND_NS);
    let s9 = sim.seen[9].end;
    assert_eq!(s9.counters.late_commands, 3);
    assert_eq!(s9.command_seq, 9);
    assert_eq!(sim.cycle.counters().deadline_misses, 0);
}

#[test]
fn command_verdicts() {
    let mut cycle = PlantCycle::new(real_time(20, None));
    cycle.begin(PeriodStart {
        k: 5,
        planned_ns: T0_NS,
        wake_ns: T0_NS,
        last: false,
        aborting: false,
    });
    cycle.sample_sent(5, T0_NS);
    assert_eq!(cycle.command(&corrupt(5), T0_NS), CommandVerdict::Rejected);
    assert_eq!(cycle.command(&command(4), T0_NS), CommandVerdict::Late);
    assert_eq!(cycle.command(&command(6), T0_NS), CommandVerdict::Ahead);
    assert_eq!(cycle.command(&command(5), T0_NS), CommandVerdict::Accepted);
}

fn lockstep() -> PlantCycle {
    PlantCycle::new(PlantCycleConfig {
        policy: DeadlinePolicy::Lockstep {
            peer_timeout_ns: 10_000_000_000,
        },
        safe_after_misses: 20,
        rearm_after_commands: None,
    })
}

#[test]
fn lockstep_waits_for_each_command_and_never_misses() {
    let mut cycle = lockstep();
    assert!(!cycle.sleeps());
    assert_eq!(cycle.planned_ns(T0_NS, 7), 0);
    let wake = cycle.begin(PeriodStart {
        k: 0,
        planned_ns: 0,
        wake_ns: 123 * TS_NS,
        last: false,
        aborting: false,
    });
    assert!(!wake.overrun);
    assert_eq!(wake.wake_lateness_ns, None);
    assert_eq!(cycle.sample_sent(0, 5), 10_000_000_005);
    assert_eq!(cycle.end(), Err(NoCommand { k: 0 }));
    assert_eq!(cycle.counters(), PlantCounters::default());
    assert_eq!(cycle.on_send_error(), SendErrorAction::Fatal);
    // The command arrives: held, applied; the record has no deadline.
    cycle.command(&command(0), 9);
    let end = cycle.end().unwrap();
    assert_eq!((end.deadline_ns, end.flags, end.command_rx_ns), (0, 0, 9));
    assert_eq!(end.demand, command(0).u());
    assert!(end.apply);
}

#[test]
fn a_lockstep_period_lost_on_the_link_is_a_miss_and_the_watchdog_counts_it() {
    let mut cycle = lockstep();
    let start = |k| PeriodStart {
        k,
        planned_ns: 0,
        wake_ns: 0,
        last: false,
        aborting: false,
    };
    cycle.begin(start(0));
    cycle.sample_sent(0, 0);
    cycle.command(&command(0), 1);
    cycle.end().unwrap();
    // 20 periods lost (an outage): each a miss with the command held, then the safe state.
    for k in 1..=20 {
        cycle.begin(start(k));
        cycle.sample_sent(k, 0);
        cycle.lost_on_link();
        let end = cycle
            .end()
            .expect("a lost period is a miss, not the end of the run");
        assert_eq!(end.counters.deadline_misses, k);
        assert_ne!(end.flags & TruthMsg::FLAG_MISS, 0);
        if k < 20 {
            assert_eq!(end.demand, command(0).u(), "held at k = {k}");
            assert_eq!(end.entered_safe, None);
        } else {
            assert_eq!(end.entered_safe, Some(20));
            assert_eq!(end.demand, [0.0; 3]);
        }
    }
    // The next period not lost and not answered is the end of a lockstep run again.
    cycle.begin(start(21));
    cycle.sample_sent(21, 0);
    assert_eq!(cycle.end(), Err(NoCommand { k: 21 }));
}

#[test]
fn last_and_aborted_periods_are_flagged_and_not_stepped() {
    let mut cycle = lockstep();
    let wake = cycle.begin(PeriodStart {
        k: 3,
        planned_ns: 0,
        wake_ns: 0,
        last: true,
        aborting: false,
    });
    assert_eq!(wake.sample_flags, SampleMsg::FLAG_LAST);
    cycle.sample_sent(3, 0);
    cycle.command(&command(3), 0);
    let end = cycle.end().unwrap();
    assert_eq!(end.flags, TruthMsg::FLAG_LAST);
    assert!(!end.apply);
    // Aborting: no command is no error, but still a counted miss; last and abort.
    let wake = cycle.begin(PeriodStart {
        k: 4,
        planned_ns: 0,
        wake_ns: 0,
        last: false,
        aborting: true,
    });
    assert_eq!(wake.sample_flags, SampleMsg::FLAG_ABORT);
    cycle.sample_sent(4, 0);
    let end = cycle.end().unwrap();
    assert_eq!(
        end.flags,
        TruthMsg::FLAG_MISS | TruthMsg::FLAG_LAST | TruthMsg::FLAG_ABORT
    );
    assert_eq!(end.counters.deadline_misses, 1);
    assert!(!end.apply);
    assert_eq!(end.demand, command(3).u());
}

#[test]
fn real_time_send_errors_are_counted() {
    let mut cycle = PlantCycle::new(real_time(20, None));
    assert_eq!(
        cycle.on_send_error(),
        SendErrorAction::Counted { first: true }
    );
    assert_eq!(
        cycle.on_send_error(),
        SendErrorAction::Counted { first: false }
    );
    assert_eq!(cycle.counters().send_errors, 2);
}

#[test]
fn bus_cycles_missed_syncs_are_gone_through() {
    let mut bus = BusCycles::default();
    assert_eq!(bus.sample_seq(), None);
    assert_eq!(bus.seen(40, 0, 100), 0, "the first SYNC: nothing missed");
    assert_eq!(bus.sample_seq(), Some(40));
    assert_eq!(bus.seen(41, 1, 100), 0);
    assert_eq!(bus.seen(45, 2, 100), 3, "42, 43, 44 missed");
    assert_eq!(bus.sample_seq(), Some(45));
    // Never past the run's last period.
    assert_eq!(bus.seen(1_000, 95, 100), 4);
    let mut cycle = PlantCycle::new(real_time(20, None));
    assert_eq!(cycle.skip_period(), [0.0; 3]);
    assert_eq!(cycle.counters().overruns, 1);
    assert_eq!(cycle.counters().consecutive_misses, 0);
}

fn rx(policy: RxPolicy, origin: SeqOrigin) -> ControllerRx {
    ControllerRx::new(
        ControllerRxConfig {
            policy,
            origin,
            peer_timeout_ns: 10 * TS_NS,
            sample_count: 100,
        },
        T0_NS,
    )
}

#[test]
fn newest_intact_sample_wins_older_queued_ones_are_stale() {
    let mut r = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    assert!(r.drains_queue());
    r.received(sample(0), T0_NS);
    assert_eq!(r.take(), RxDecision::Step(sample(0)));
    r.received(sample(1), T0_NS);
    r.queued(sample(2));
    r.queued(sample(3));
    assert_eq!(r.take(), RxDecision::Step(sample(3)));
    let c = r.counters();
    assert_eq!((c.stale, c.gaps, c.duplicates, c.steps), (2, 0, 0, 2));
    let mut cmd = command(3);
    r.stamp(&mut cmd);
    assert_eq!((cmd.rx_gaps, cmd.rx_duplicates, cmd.rx_stale), (0, 0, 2));
}

#[test]
fn corrupt_samples_are_counted_and_dropped() {
    let mut r = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    let mut bad = sample(1);
    bad.axes[0].angle_rad = 1.0;
    // Corrupt alone: nothing to answer.
    r.received(bad, T0_NS);
    assert_eq!(r.take(), RxDecision::Corrupt);
    // A corrupt one replaced by an intact one; a corrupt newer one does not replace.
    r.received(bad, T0_NS);
    r.queued(sample(2));
    r.queued(bad);
    assert_eq!(r.take(), RxDecision::Step(sample(2)));
    let c = r.counters();
    assert_eq!((c.corrupt, c.stale, c.steps), (3, 0, 1));
    assert_eq!(c.gaps, 2, "0 and 1 were never received intact");
}

#[test]
fn duplicate_samples_are_skipped() {
    let mut r = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    r.received(sample(0), T0_NS);
    assert!(matches!(r.take(), RxDecision::Step(_)));
    r.received(sample(0), T0_NS);
    assert_eq!(r.take(), RxDecision::Duplicate);
    // A duplicate replaced by a newer one is a duplicate, not stale.
    r.received(sample(0), T0_NS);
    r.queued(sample(1));
    assert_eq!(r.take(), RxDecision::Step(sample(1)));
    let c = r.counters();
    assert_eq!((c.duplicates, c.stale, c.steps), (2, 0, 2));
    assert_eq!(r.take(), RxDecision::Nothing);
}

#[test]
fn a_duplicated_sample_is_answered_once_and_a_reordered_one_costs_no_command() {
    // The link_duplicate fault: sample k queued twice behind the wake-up. Before, the first
    // copy was counted stale when the second replaced it, and the second was then a
    // duplicate of the first: neither was answered (493 misses for 499 duplicates).
    let mut r = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    r.received(sample(0), T0_NS);
    assert_eq!(r.take(), RxDecision::Step(sample(0)));
    r.received(sample(1), T0_NS + TS_NS);
    r.queued(sample(1));
    assert_eq!(r.take(), RxDecision::Step(sample(1)));
    let c = r.counters();
    assert_eq!((c.steps, c.duplicates, c.stale, c.gaps), (2, 1, 0, 0));
    // Three copies, then the newer one behind them: the newer one wins, once.
    r.received(sample(2), T0_NS + 2 * TS_NS);
    r.queued(sample(2));
    r.queued(sample(3));
    r.queued(sample(3));
    assert_eq!(r.take(), RxDecision::Step(sample(3)));
    let c = r.counters();
    assert_eq!((c.steps, c.duplicates, c.stale, c.gaps), (3, 3, 1, 0));
    // The link_reorder fault: sample 5 arrives before sample 4. The newest (5) is answered,
    // 4 is stale (received, not lost: no gap), and a later copy of 5 is a duplicate.
    r.received(sample(5), T0_NS + 5 * TS_NS);
    r.queued(sample(4));
    assert_eq!(r.take(), RxDecision::Step(sample(5)));
    r.received(sample(5), T0_NS + 5 * TS_NS);
    assert_eq!(r.take(), RxDecision::Duplicate);
    let c = r.counters();
    assert_eq!((c.steps, c.duplicates, c.stale, c.gaps), (4, 4, 2, 0));
    let mut cmd = command(5);
    r.stamp(&mut cmd);
    assert_eq!((cmd.rx_duplicates, cmd.rx_stale), (4, 2));
}

#[test]
fn gaps_count_from_zero_or_from_a_restarted_controllers_first() {
    let mut first = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    first.received(sample(5), T0_NS);
    assert!(matches!(first.take(), RxDecision::Step(_)));
    assert_eq!(first.counters().gaps, 5);
    let mut restarted = rx(RxPolicy::RealTime, SeqOrigin::FromFirst);
    restarted.received(sample(5), T0_NS);
    assert!(matches!(restarted.take(), RxDecision::Step(_)));
    assert_eq!(restarted.counters().gaps, 0);
    restarted.received(sample(8), T0_NS);
    assert!(matches!(restarted.take(), RxDecision::Step(_)));
    assert_eq!(restarted.counters().gaps, 2);
}

#[test]
fn lockstep_rx_does_not_drain_and_fails_on_a_send_error() {
    let mut r = rx(RxPolicy::Lockstep, SeqOrigin::FromZero);
    assert!(!r.drains_queue());
    assert_eq!(r.on_send_error(), SendErrorAction::Fatal);
    let mut rt = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    assert_eq!(rt.on_send_error(), SendErrorAction::Counted { first: true });
    assert_eq!(
        rt.on_send_error(),
        SendErrorAction::Counted { first: false }
    );
    assert_eq!(rt.counters().send_errors, 2);
}

#[test]
fn rx_peer_timeout_and_last_sample() {
    let mut r = rx(RxPolicy::RealTime, SeqOrigin::FromZero);
    assert!(!r.peer_silent(T0_NS + 10 * TS_NS));
    assert!(r.peer_silent(T0_NS + 10 * TS_NS + 1));
    r.received(sample(0), T0_NS + 20 * TS_NS);
    assert!(!r.peer_silent(T0_NS + 25 * TS_NS));
    assert!(!r.is_last(&sample(98)));
    assert!(r.is_last(&sample(99)));
    let mut s = sample(3);
    s.flags = SampleMsg::FLAG_ABORT;
    assert!(r.is_last(&s));
}

#[test]
fn cycle_master_gives_the_drive_the_peer_timeout_then_the_watchdog() {
    let mut m = CycleMaster::new(TS_NS, 5 * TS_NS, 3);
    for k in 0..4 {
        assert_eq!(m.missed(k), MasterMiss::Continue);
    }
    assert_eq!(m.missed(4), MasterMiss::Continue);
    assert_eq!(m.missed(5), MasterMiss::NeverAnswered);
    let mut m = CycleMaster::new(TS_NS, 5 * TS_NS, 3);
    assert_eq!(m.missed(0), MasterMiss::Continue);
    m.feedback();
    m.answered();
    assert_eq!(m.missed(2), MasterMiss::Continue);
    m.feedback();
    m.answered();
    assert_eq!(m.missed(4), MasterMiss::Continue);
    assert_eq!(m.missed(5), MasterMiss::Continue);
    assert_eq!(
        m.missed(6),
        MasterMiss::Silent {
            consecutive: 3,
            misses: 5
        }
    );
    assert!(CycleMaster::is_feedback_of(&sample(6), 6));
}
