//! Miss windows and who caused them, measured: the machine (the hypervisor stole a CPU, a
//! process's thread was runnable but not running), the harness (the plant emulator itself
//! woke late), or the controller (its step's wall time was long and the run-queue wait did
//! not explain it: it ran, or it blocked in its own code). A window the machine or the
//! harness caused is a harness stall, judged like a fault by its recovery; one the
//! controller caused is listed with its numbers and excuses nothing.

use serde::{Deserialize, Serialize};

use super::{deg, Analyzer, CpuEvidence, MAX_LISTED};
use crate::soak::record::PeriodRecord;

/// A plant that woke this many periods late (or later) did not keep real time itself.
const STALL_LATE_PERIODS: u64 = 2;
/// Steal of one CPU over a sampling interval that counts as a stall, ms. `/proc/stat` counts
/// in clock ticks (10 ms) of a running total, so one tick can be almost nothing; two ticks
/// are at least 10 ms.
const STEAL_MIN_MS: f64 = 20.0;
/// A silence or a run of misses that began at most this long before a stall's first
/// evidence is the stall's (the evidence can come last: the plant's lateness shows when it
/// wakes), s.
const STALL_LEAD_S: f64 = 0.1;

/// Who caused a miss window, on measured evidence (see [`HarnessStall`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Attribution {
    /// The hypervisor's steal, or a thread's run-queue wait, explains the lateness.
    // Default: `report.json` files written before the key existed listed only stalls the
    // machine (or the plant's lateness) explained.
    #[default]
    Machine,
    /// The plant emulator (the harness, not the unit under test) woke late, and its own
    /// run-queue wait does not explain it.
    Harness,
    /// The controller's steps took the time (its wall time long; its CPU time long, or its
    /// run-queue wait short: it blocked in its own code).
    Controller,
}

/// A miss window (named a harness stall: the windows the machine or the harness caused are
/// the ones that excuse anything): an interval in which something stopped the loop, with who
/// did it ([`Attribution`]) and the measured numbers. Its evidence:
/// - machine: the hypervisor stole 20 ms or more of a CPU in a sampling interval
///   (`host-steal.jsonl`): over the interval, widened back by the steal (the kernel accounts
///   steal when the vCPU runs again); the plant woke two periods late or more and its
///   thread's run-queue wait over the period explains half of it or more; the controller's
///   telemetry resumed after two periods or more, its steps short (under the deadline), and
///   its thread's run-queue wait over the silence is half of it or more (over the silence);
/// - harness: the plant emulator woke two periods late or more, its run-queue wait not
///   explaining it (or not measured): over `[wake - lateness, wake]`;
/// - controller: the wall time of the controller's steps since its previous telemetry (the
///   totals it sends, so a lost record hides nothing) reached the deadline, and its
///   run-queue wait over it was under half of it (or not measured): it was running (CPU long)
///   or blocked in its own code (CPU short). A window with controller evidence is the
///   controller's: from then on it excuses nothing, and its misses and safe state are judged
///   (`unexpected_safe_states`, the consecutive-miss gate).
///
/// The analysis runs [`LAG_S`] behind the newest period, so evidence that shows only when the
/// loop resumes still covers the periods it explains. A stall opens at the first period with
/// evidence (never inside a fault's window) and stays open while the evidence lasts and
/// while what it caused lasts (the safe state or a run of misses that began in it); `end_s`
/// is the first period with none of these. From the first period in which it does what a
/// gate judges to `end_s + recovery_s`, its window is excluded from the tracking, safe-state
/// and consecutive-miss gates, and the loop must be back within its bounds by then. Only stalls that did what a gate judges (an
/// error out of bounds, the safe state, a run of misses longer than
/// `timing_gates.max_consecutive_misses`) are listed and counted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HarnessStall {
    /// Who caused it, on measured evidence.
    // Default: `report.json` files written before the key existed (this and the next four).
    #[serde(default)]
    pub attribution: Attribution,
    /// Run-queue wait (runnable, not running) of the controller's thread and of the plant's
    /// over the window's evidence, ms (summed); the wall and thread CPU time of the
    /// controller's steps over its controller evidence, ms (`null`: not measured).
    #[serde(default)]
    pub controller_sched_wait_ms: f64,
    #[serde(default)]
    pub plant_sched_wait_ms: f64,
    #[serde(default)]
    pub controller_step_wall_ms: f64,
    #[serde(default)]
    pub controller_step_cpu_ms: Option<f64>,
    pub start_s: f64,
    pub end_s: Option<f64>,
    pub recovery_s: f64,
    /// What showed the stall, for people.
    pub evidence: String,
    /// Largest wake-up lateness of the plant in the stall, ms.
    pub max_plant_lateness_ms: f64,
    /// Largest steal of one CPU over the sampling intervals in the stall, ms (summed over
    /// the intervals).
    pub host_steal_ms: f64,
    /// Longest time without the controller's telemetry in the stall, ms.
    pub controller_silent_ms: f64,
    /// Longest wait of the controller's thread with samples queued for it (its steps short)
    /// in the stall, ms.
    // Default: `report.json` files written before the key existed lack it.
    #[serde(default)]
    pub controller_unscheduled_ms: f64,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub safe_state_entered_s: Option<f64>,
    pub safe_state_left_s: Option<f64>,
    /// Largest |tracking error| over the axes in the window, deg.
    pub max_error_deg: f64,
    /// Time after `end_s` until the loop was last out of bounds, s.
    pub recovery_time_s: Option<f64>,
    pub recovered: bool,
}

/// What showed a miss window (see [`HarnessStall`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum EvidenceKind {
    /// The plant woke late; `wait_ms` of its run-queue wait over the period.
    PlantLate {
        wait_ms: Option<f64>,
    },
    Steal,
    /// The controller's thread was runnable, not running, `wait_ms` over the silence.
    ControllerUnscheduled {
        wait_ms: f64,
    },
    /// The controller's steps took `ms` of wall time, `cpu_ms` of CPU, `wait_ms` of run-queue
    /// wait meanwhile.
    ControllerStep {
        cpu_ms: Option<f64>,
        wait_ms: Option<f64>,
    },
}

impl EvidenceKind {
    /// Who the evidence blames.
    fn attribution(self) -> Attribution {
        match self {
            EvidenceKind::Steal | EvidenceKind::ControllerUnscheduled { .. } => {
                Attribution::Machine
            }
            EvidenceKind::PlantLate { wait_ms } => match wait_ms {
                Some(_) => Attribution::Machine,
                None => Attribution::Harness,
            },
            EvidenceKind::ControllerStep { .. } => Attribution::Controller,
        }
    }
}

/// An interval of plant time that evidence covers; `ms` is its size (the lateness, the
/// steal, the controller's silence or its steps' wall time).
#[derive(Debug, Clone, Copy)]
pub(super) struct Evidence {
    id: u64,
    start_s: f64,
    end_s: f64,
    kind: EvidenceKind,
    ms: f64,
}

/// The controller's last telemetry as the detection saw it: plant time, its steps' wall and
/// CPU totals and its thread's run-queue wait, ns.
#[derive(Debug, Clone, Copy)]
pub(super) struct CtrlMark {
    t_s: f64,
    compute_ns: u64,
    wall_total_ns: Option<u64>,
    cpu_total_ns: Option<u64>,
    sched_ns: Option<u64>,
}

/// A run-queue wait that explains a lateness explains at least this share of it.
const EXPLAINS: f64 = 0.5;

/// Whether a measured run-queue wait of `wait_ms` explains `late_ms` (half of it or more).
pub(super) fn wait_explains(wait_ms: f64, late_ms: f64) -> bool {
    wait_ms >= EXPLAINS * late_ms
}

/// The analysis runs this far behind the newest period, s (see [`HarnessStall`]).
pub const LAG_S: f64 = 2.0;

/// The streaming state of the open harness stall.
#[derive(Debug, Clone)]
pub(super) struct StallAcc {
    s: HarnessStall,
    /// The misses and overruns before the window, plus those of the periods a later fault
    /// held (the fault's, not the window's).
    misses0: u64,
    overruns0: u64,
    /// The misses and overruns as of the window's newest period.
    last_counters: (u64, u64),
    /// The newest period is a later fault's ([`StallAcc::hold`]): its round trip is not the
    /// window's either.
    held_by_fault: bool,
    /// When the stall last joined the loop: its start, or the newest period in which new
    /// evidence came while a later fault held the loop. A fault that began after it holds
    /// its periods.
    rejoined_s: f64,
    /// The evidence counted (each is counted once).
    counted: Vec<u64>,
    last_bad_s: Option<f64>,
    last_was_bad: bool,
    touched: bool,
    /// The round trips inside the window, against `timing_gates.max_round_trip_p99_us`.
    round_trips: RoundTripsOver,
}

/// Round trips counted against a bound (`timing_gates.max_round_trip_p99_us`): how many, and
/// how many over it. The p99 is within the bound when at most 1 % are over.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RoundTripsOver {
    pub n: u64,
    pub over: u64,
}

impl RoundTripsOver {
    pub(super) fn add(&mut self, over: bool) {
        self.n += 1;
        self.over += u64::from(over);
    }
}

/// Adds evidence `ev` (counted once) to the window `s`: its numbers, and who is blamed. The
/// controller's evidence wins: a window in which its steps took the time is its own.
fn count_evidence(s: &mut HarnessStall, ev: &Evidence) {
    match ev.kind {
        EvidenceKind::PlantLate { wait_ms } => {
            s.max_plant_lateness_ms = s.max_plant_lateness_ms.max(ev.ms);
            s.plant_sched_wait_ms += wait_ms.unwrap_or(0.0);
        }
        EvidenceKind::Steal => s.host_steal_ms += ev.ms,
        EvidenceKind::ControllerUnscheduled { wait_ms } => {
            s.controller_unscheduled_ms = s.controller_unscheduled_ms.max(ev.ms);
            s.controller_sched_wait_ms += wait_ms;
        }
        EvidenceKind::ControllerStep { cpu_ms, wait_ms } => {
            s.controller_step_wall_ms += ev.ms;
            if let Some(c) = cpu_ms {
                s.controller_step_cpu_ms = Some(s.controller_step_cpu_ms.unwrap_or(0.0) + c);
            }
            s.controller_sched_wait_ms += wait_ms.unwrap_or(0.0);
        }
    }
    s.attribution = match (s.attribution, ev.kind.attribution()) {
        (Attribution::Controller, _) | (_, Attribution::Controller) => Attribution::Controller,
        (Attribution::Machine, _) | (_, Attribution::Machine) => Attribution::Machine,
        _ => Attribution::Harness,
    };
}

impl HarnessStall {
    /// A window opened at `t` with `recovery_s`, nothing counted yet (the harness's until
    /// evidence says otherwise).
    fn opened(t: f64, recovery_s: f64) -> Self {
        HarnessStall {
            attribution: Attribution::Harness,
            controller_sched_wait_ms: 0.0,
            plant_sched_wait_ms: 0.0,
            controller_step_wall_ms: 0.0,
            controller_step_cpu_ms: None,
            start_s: t,
            end_s: None,
            recovery_s,
            evidence: String::new(),
            max_plant_lateness_ms: 0.0,
            host_steal_ms: 0.0,
            controller_silent_ms: 0.0,
            controller_unscheduled_ms: 0.0,
            deadline_misses: 0,
            overruns: 0,
            safe_state_entered_s: None,
            safe_state_left_s: None,
            max_error_deg: 0.0,
            recovery_time_s: None,
            recovered: false,
        }
    }
}

impl StallAcc {
    /// A stall opened at `t` (`last`: the period analysed before, whose counters the
    /// window's counts start from).
    fn open(t: f64, recovery_s: f64, last: Option<&PeriodRecord>) -> Self {
        StallAcc {
            s: HarnessStall::opened(t, recovery_s),
            misses0: last.map_or(0, |l| l.deadline_misses),
            overruns0: last.map_or(0, |l| l.overruns),
            last_counters: last.map_or((0, 0), |l| (l.deadline_misses, l.overruns)),
            held_by_fault: false,
            rejoined_s: t,
            counted: Vec::new(),
            last_bad_s: None,
            last_was_bad: false,
            touched: false,
            round_trips: RoundTripsOver::default(),
        }
    }

    /// Keeps the stall open through period `r` while it has `evidence` or while what it
    /// caused lasts: a run of misses or a safe state that began while it was active (or at
    /// most [`STALL_LEAD_S`] before its first evidence: a stall stops both processes at
    /// once), never one that was there before or that began in its recovery. Else its end
    /// is the first period with none of these.
    ///
    /// In a period a later fault holds (`held_from`: its start) only what began before the
    /// fault counts: the stall's own safe state while it lasts, a run of misses that began
    /// earlier; the fault's safe state and misses never move the stall's end (and so its
    /// deadline).
    fn extend(&mut self, r: &PeriodRecord, evidence: bool, period_s: f64, held_from: Option<f64>) {
        let t = r.t_s;
        let safe = r.in_safe_state();
        let began_in = |since_s: f64| {
            since_s >= self.s.start_s - STALL_LEAD_S
                && self.s.end_s.is_none_or(|e| since_s < e)
                && held_from.is_none_or(|f| since_s < f)
        };
        let misses_since_s = t - r.consecutive_misses as f64 * period_s;
        let own_safe = self.s.safe_state_entered_s.is_some()
            && (held_from.is_none() || self.s.safe_state_left_s.is_none());
        // (A silent controller shows as a run of misses: its telemetry is not used here, since
        // a `--controller-cmd` executable sends none.)
        let caused = (safe && (own_safe || began_in(t)))
            || (r.consecutive_misses > 0 && began_in(misses_since_s));
        if evidence || caused {
            self.s.end_s = None;
        } else if self.s.end_s.is_none() {
            self.s.end_s = Some(t);
        }
    }

    /// The window's numbers through period `r`: the evidence `found` (each counted once),
    /// the controller's silence `silent_ms`, the misses and overruns since it opened, the
    /// largest tracking error `err_rad`, the safe state's entry and exit.
    fn count(&mut self, r: &PeriodRecord, found: &[Evidence], silent_ms: f64, err_rad: f64) {
        let t = r.t_s;
        let safe = r.in_safe_state();
        for ev in found {
            if !self.counted.contains(&ev.id) {
                self.counted.push(ev.id);
                count_evidence(&mut self.s, ev);
            }
        }
        let s = &mut self.s;
        s.controller_silent_ms = s.controller_silent_ms.max(silent_ms);
        s.deadline_misses = r.deadline_misses.saturating_sub(self.misses0);
        s.overruns = r.overruns.saturating_sub(self.overruns0);
        s.max_error_deg = s.max_error_deg.max(deg(err_rad));
        if safe && s.safe_state_entered_s.is_none() {
            s.safe_state_entered_s = Some(t);
        }
        if !safe && s.safe_state_entered_s.is_some() && s.safe_state_left_s.is_none() {
            s.safe_state_left_s = Some(t);
        }
    }

    /// Period `r`, `held` by a fault that began after the stall or not: a held period's
    /// misses and overruns are the fault's (they move the window's baseline), and so is its
    /// round trip.
    fn hold(&mut self, r: &PeriodRecord, held: bool) {
        if held {
            self.misses0 += r.deadline_misses.saturating_sub(self.last_counters.0);
            self.overruns0 += r.overruns.saturating_sub(self.last_counters.1);
            // The stall's own safe state ends in the fault's periods too.
            let s = &mut self.s;
            if !r.in_safe_state() && s.safe_state_entered_s.is_some() {
                s.safe_state_left_s.get_or_insert(r.t_s);
            }
        }
        self.last_counters = (r.deadline_misses, r.overruns);
        self.held_by_fault = held;
    }

    /// A period (at `t`, out of bounds: `bad`) that a fault which began after the stall
    /// holds: the fault's to count, excuse and judge, except for an excursion out of bounds
    /// that was going on when the fault began. That one began in the stall and is followed
    /// to its end: its periods out of bounds after `end_s` count against the stall's
    /// recovery deadline, and the first period back within bounds ends it (later ones are
    /// the fault's). So a stall that had not recovered when the fault began is judged on
    /// its own deadline, neither charged with the fault's excursions nor excused by the
    /// fault's later deadline.
    /// True while the excursion lasts (the period is the stall's).
    fn follow_excursion(&mut self, t: f64, bad: bool) -> bool {
        if !self.last_was_bad {
            return false;
        }
        if !bad {
            self.last_was_bad = false;
        } else if self.s.end_s.is_some_and(|e| t >= e) {
            self.last_bad_s = Some(t);
        }
        self.last_was_bad
    }

    /// Period `r` judged (out of bounds: `bad`): the stall touched the loop once it did what
    /// a gate judges (an error out of bounds, the safe state, a run of misses longer than
    /// `max_allowed`); the last period out of bounds after its end. True when `r` is
    /// excluded from the gates: the stall touched the loop and is not the controller's.
    fn judge_period(&mut self, r: &PeriodRecord, bad: bool, max_allowed: u64) -> bool {
        let t = r.t_s;
        // Listed only when it did what a gate judges: an error out of bounds, the safe
        // state, or a run of misses longer than the scenario allows.
        self.touched |= bad || r.consecutive_misses > max_allowed;
        if let Some(e) = self.s.end_s {
            if bad && t >= e {
                self.last_bad_s = Some(t);
            }
        }
        self.last_was_bad = bad;
        // Excluded from the gates only once it did what a gate judges: before that its
        // periods were within every bound, and judging them costs nothing. A window the
        // controller caused excuses nothing: its misses and safe state are the controller's.
        self.touched && self.s.attribution != Attribution::Controller
    }
}

/// A closed (or, at the run's end, the open) stall judged; `None` when it did not touch the
/// loop. Recovered: the window closed (or the run ended) with the loop within bounds and no
/// out-of-bounds period later than `recovery_s` after its end.
fn judge_stall(mut st: StallAcc, period_s: f64, period_ns: u64) -> Option<HarnessStall> {
    if !st.touched {
        return None;
    }
    st.s.recovery_time_s =
        st.s.end_s
            .map(|e| st.last_bad_s.map_or(0.0, |b| (b - e).max(0.0)));
    st.s.recovered = st.s.end_s.is_some()
        && !st.last_was_bad
        && st
            .last_bad_s
            .zip(st.s.end_s)
            .is_none_or(|(b, e)| b + period_s < e + st.s.recovery_s);
    let mut ev = Vec::new();
    if st.s.attribution == Attribution::Controller {
        ev.push(format!(
            "the controller's steps took {:.1} ms (CPU {}, run-queue wait {:.1} ms)",
            st.s.controller_step_wall_ms,
            st.s.controller_step_cpu_ms
                .map_or("not measured".into(), |c| format!("{c:.1} ms")),
            st.s.controller_sched_wait_ms
        ));
    }
    if st.s.max_plant_lateness_ms >= (STALL_LATE_PERIODS * period_ns) as f64 * 1e-6 {
        ev.push(format!(
            "the plant woke {:.1} ms late (its run-queue wait {:.1} ms)",
            st.s.max_plant_lateness_ms, st.s.plant_sched_wait_ms
        ));
    }
    if st.s.host_steal_ms > 0.0 {
        ev.push(format!(
            "the hypervisor stole {:.0} ms of a CPU",
            st.s.host_steal_ms
        ));
    }
    if st.s.controller_unscheduled_ms > 0.0 {
        ev.push(format!(
            "the controller's thread waited {:.1} ms runnable, not running, its steps short",
            st.s.controller_unscheduled_ms
        ));
    }
    st.s.evidence = ev.join("; ");
    Some(st.s)
}

/// The scheduled faults' windows at a period: inside one that stops the loop, and the latest
/// start of those that hold it.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FaultAt {
    pub(super) stopping: bool,
    pub(super) latest_start_s: Option<f64>,
}

impl Analyzer {
    /// Follows the harness stalls through period `r` (out of bounds: `bad`; the largest
    /// tracking error over the axes: `err_rad`; the faults' windows at it: `fault`); true
    /// when `r` is inside the window of a stall that has done what a gate judges (from that
    /// period on). No stall opens inside the window of a fault that stops the loop (hang,
    /// crash, burst loss, bus-off): the loop is meant to be down there, and that fault's own
    /// recovery judges the time. Inside any other fault's window a stall opens, and the
    /// fault's recovery leaves the stall's periods to the stall. A fault that begins after
    /// the stall opened (inside its recovery window) keeps its own periods: they are not the
    /// stall's to judge, and its recovery gate judges them; only an excursion out of bounds
    /// still going on when it began is followed to its end (`StallAcc::follow_excursion`).
    pub(super) fn stall_step(
        &mut self,
        r: &PeriodRecord,
        bad: bool,
        err_rad: f64,
        fault: FaultAt,
    ) -> bool {
        let in_stopping_fault = fault.stopping;
        let t = r.t_s;
        let found = self.evidence_at(t);
        let evidence = !found.is_empty();
        if evidence && self.stall.is_none() && !in_stopping_fault {
            self.stall = Some(StallAcc::open(t, self.recovery_s, self.last.as_ref()));
        }
        let Some(st) = self.stall.as_ref() else {
            return false;
        };
        if st.s.end_s.is_some_and(|e| t > e + st.s.recovery_s) && !evidence {
            self.close_stall();
            return false;
        }
        let silent_ms = if r.has_ctrl {
            0.0
        } else {
            (t - self.last_ctrl.0) * 1e3
        };
        let (period_s, max_allowed) = (self.period_s, self.max_consecutive_allowed);
        let st = self.stall.as_mut().expect("open");
        // Held by a fault that began after the stall (re)joined the loop; new evidence in a
        // held period rejoins it, as a stall opening inside a fault's window takes its
        // periods.
        let mut held_from = fault.latest_start_s.filter(|&f| f > st.rejoined_s);
        if held_from.is_some() && found.iter().any(|e| !st.counted.contains(&e.id)) {
            st.rejoined_s = t;
            held_from = None;
        }
        st.extend(r, evidence, period_s, held_from);
        st.hold(r, held_from.is_some());
        if held_from.is_some() {
            // The followed excursion is the stall's: excused as its other periods are.
            let following = st.follow_excursion(t, bad);
            return following && st.touched && st.s.attribution != Attribution::Controller;
        }
        st.count(r, &found, silent_ms, err_rad);
        st.judge_period(r, bad, max_allowed)
    }

    /// Looks for evidence in the newest period `r` (see [`HarnessStall`]).
    pub(super) fn detect(&mut self, r: &PeriodRecord) {
        let t = r.t_s;
        if r.planned_ns != 0 {
            let late_ns = r.wake_ns.saturating_sub(r.planned_ns);
            if late_ns >= STALL_LATE_PERIODS * self.period_ns {
                let ms = late_ns as f64 * 1e-6;
                // The plant thread's run-queue wait since its previous period.
                let wait_ms = r
                    .plant_sched_wait_total_ns
                    .zip(self.detect_last_plant_sched)
                    .map(|(b, a)| b.saturating_sub(a) as f64 * 1e-6)
                    .filter(|w| wait_explains(*w, ms));
                let kind = EvidenceKind::PlantLate { wait_ms };
                Self::add_evidence(self, t - ms * 1e-3, t + 1e-9, kind, ms);
            }
            self.detect_steal(r);
        }
        let prev_ctrl = self.detect_last_ctrl.and_then(|c| c.sched_ns);
        self.cpu_evidence
            .add(r, prev_ctrl, self.detect_last_plant_sched);
        self.detect_last_plant_sched = r.plant_sched_wait_total_ns;
        if r.has_ctrl {
            self.detect_controller(r);
        }
    }

    /// What the run measured of who held the CPU.
    pub fn cpu_evidence(&self) -> CpuEvidence {
        self.cpu_evidence
    }

    /// Steal intervals that have begun by period `r`, mapped to plant time by it.
    fn detect_steal(&mut self, r: &PeriodRecord) {
        let t = r.t_s;
        while let Some(iv) = self
            .steal
            .get(self.steal_next)
            .filter(|iv| iv.from_ns <= r.planned_ns)
            .cloned()
        {
            self.steal_next += 1;
            let ms = iv.max_ms();
            if ms >= STEAL_MIN_MS {
                let at = |ns: u64| t + (ns as f64 - r.planned_ns as f64) * 1e-9;
                Self::add_evidence(
                    self,
                    at(iv.from_ns) - (ms + 10.0) * 1e-3,
                    at(iv.to_ns),
                    EvidenceKind::Steal,
                    ms,
                );
            }
        }
    }

    /// The controller's evidence at its telemetry `r`, against its previous telemetry:
    /// - its steps' wall time over the interval `dw` (the difference of its totals; this
    ///   step's `compute_ns` where the totals were not sent) reached the deadline: the
    ///   controller's, unless its run-queue wait `dq` explains half of it (then the
    ///   machine's: it was preempted in its step);
    /// - else, after a silence of two periods or more (not one a fault stopped), its
    ///   run-queue wait over the silence explains half of it: the machine's. Without a
    ///   measured wait a silence is no evidence.
    fn detect_controller(&mut self, r: &PeriodRecord) {
        let t = r.t_s;
        let deadline_ms = self.deadline_ns as f64 * 1e-6;
        let now = CtrlMark {
            t_s: t,
            compute_ns: r.ctrl_compute_ns,
            wall_total_ns: r.ctrl_step_wall_total_ns,
            cpu_total_ns: r.ctrl_step_cpu_total_ns,
            sched_ns: r.ctrl_sched_wait_total_ns,
        };
        let Some(prev) = self.detect_last_ctrl.replace(now) else {
            return;
        };
        let ms = |b: Option<u64>, a: Option<u64>| {
            b.zip(a).map(|(b, a)| b.saturating_sub(a) as f64 * 1e-6)
        };
        let dq = ms(now.sched_ns, prev.sched_ns);
        // A restarted controller starts its totals again: then only this step counts.
        let dw = ms(now.wall_total_ns, prev.wall_total_ns)
            .filter(|_| now.wall_total_ns >= prev.wall_total_ns)
            .unwrap_or(now.compute_ns as f64 * 1e-6);
        let dc = ms(now.cpu_total_ns, prev.cpu_total_ns)
            .filter(|_| now.cpu_total_ns >= prev.cpu_total_ns)
            .or(r.ctrl_cpu_ns.map(|c| c as f64 * 1e-6));
        let gap_ms = (t - prev.t_s) * 1e3;
        let start_s = prev.t_s.max(t - dw * 1e-3);
        if dw >= deadline_ms {
            let kind = match dq.filter(|q| wait_explains(*q, dw)) {
                Some(wait_ms) => EvidenceKind::ControllerUnscheduled { wait_ms },
                None => EvidenceKind::ControllerStep {
                    cpu_ms: dc,
                    wait_ms: dq,
                },
            };
            Self::add_evidence(self, start_s, t, kind, dw);
            return;
        }
        // A controller a fault stopped (hung, crashed, cut off) resumes exactly like an
        // unscheduled one: that silence is the fault's, never evidence.
        let stopped_by_fault = self.faults.iter().any(|f| {
            f.entry.fault.expects_safe_state()
                && prev.t_s <= f.entry.end_s() + STALL_LEAD_S
                && t >= f.entry.start_s - STALL_LEAD_S
        });
        let period_ms = self.period_ns as f64 * 1e-6;
        if let Some(wait_ms) = dq.filter(|q| wait_explains(*q, gap_ms)) {
            if gap_ms >= STALL_LATE_PERIODS as f64 * period_ms && !stopped_by_fault {
                let kind = EvidenceKind::ControllerUnscheduled { wait_ms };
                Self::add_evidence(self, prev.t_s, t, kind, gap_ms);
            }
        }
    }

    fn add_evidence(&mut self, start_s: f64, end_s: f64, kind: EvidenceKind, ms: f64) {
        self.evidence.push_back(Evidence {
            id: self.evidence_next_id,
            start_s,
            end_s,
            kind,
            ms,
        });
        self.evidence_next_id += 1;
    }

    /// The evidence covering plant time `t`; forgets what ended long before.
    fn evidence_at(&mut self, t: f64) -> Vec<Evidence> {
        while self.evidence.front().is_some_and(|e| e.end_s < t - LAG_S) {
            self.evidence.pop_front();
        }
        self.evidence
            .iter()
            .filter(|e| e.start_s <= t && t <= e.end_s)
            .copied()
            .collect()
    }

    /// Counts a round trip (over the bound or not) in the open window, if any, unless a
    /// fault that began after the window holds the period (its round trip is the fault's).
    /// One over the bound is what the round-trip gate judges: the window is then listed
    /// (judged, shown in the report) like one that did what any other gate judges.
    pub(super) fn stall_round_trip(&mut self, over: bool) {
        if let Some(st) = self.stall.as_mut().filter(|st| !st.held_by_fault) {
            st.round_trips.add(over);
            st.touched |= over;
        }
    }

    /// Closes the open stall: judged, listed when it touched the loop (a round trip over the
    /// bound included). Its round trips are the machine's when it caused the window.
    fn close_stall(&mut self) {
        let Some(st) = self.stall.take() else { return };
        if st.s.attribution == Attribution::Machine {
            let m = &mut self.machine_window_round_trips;
            m.n += st.round_trips.n;
            m.over += st.round_trips.over;
        }
        if let Some(h) = judge_stall(st, self.period_s, self.period_ns) {
            match h.attribution {
                Attribution::Controller => self.controller_windows_total += 1,
                _ => self.stalls_total += 1,
            }
            if h.attribution == Attribution::Machine {
                self.machine_window_misses += h.deadline_misses;
            }
            if self.stalls.len() < MAX_LISTED {
                self.stalls.push(h);
            }
        }
    }

    /// The deadline misses inside every window the machine caused (measured: steal, or a
    /// thread's run-queue wait), the open one as of the last period: all of them, listed or
    /// not.
    pub fn machine_window_misses(&self) -> u64 {
        let open = self
            .stall
            .clone()
            .and_then(|st| judge_stall(st, self.period_s, self.period_ns))
            .filter(|h| h.attribution == Attribution::Machine)
            .map_or(0, |h| h.deadline_misses);
        self.machine_window_misses + open
    }

    /// The round trips inside every window the machine caused, the open one as of the last
    /// period, counted against `timing_gates.max_round_trip_p99_us`.
    pub fn machine_window_round_trips(&self) -> RoundTripsOver {
        let mut m = self.machine_window_round_trips;
        if let Some(st) = self
            .stall
            .as_ref()
            .filter(|st| st.s.attribution == Attribution::Machine)
        {
            m.n += st.round_trips.n;
            m.over += st.round_trips.over;
        }
        m
    }

    /// The machine's evidence for a round-trip p99 over `max_us`: the round trips over it
    /// inside the windows the machine caused, when outside them at most 1 % are over (their
    /// p99 is within the bound). `None` when the windows do not explain it.
    pub fn round_trip_machine_evidence(&self, max_us: f64) -> Option<String> {
        let (all, m) = (self.round_trips, self.machine_window_round_trips());
        let (n, over) = (all.n - m.n, all.over - m.over);
        (m.over > 0 && n > 0 && over * 100 <= n).then(|| {
            format!(
                "machine evidence: {} of the {} round trips over {max_us} us fell in windows the \
                 machine caused (steal or run-queue wait measured); outside them {over} of {n} \
                 ({:.2} %) are over: their p99 is within the bound",
                m.over,
                all.over,
                100.0 * over as f64 / n as f64
            )
        })
    }

    /// The windows the machine caused (measured: steal, or a thread's run-queue wait), of
    /// those listed by [`Analyzer::harness_stalls`]: where a gate that failed only inside
    /// them says nothing of the controller.
    pub fn machine_windows(&self) -> Vec<HarnessStall> {
        let (all, _) = self.harness_stalls();
        all.into_iter()
            .filter(|h| h.attribution == Attribution::Machine)
            .collect()
    }

    /// The miss windows that touched the loop (the first 100), the open one judged as of
    /// the last period, each with its [`Attribution`]; and how many harness stalls (the
    /// machine's and the harness's windows, not the controller's) there were in all.
    pub fn harness_stalls(&self) -> (Vec<HarnessStall>, u64) {
        let mut out = self.stalls.clone();
        let mut total = self.stalls_total;
        if let Some(h) = self
            .stall
            .clone()
            .and_then(|st| judge_stall(st, self.period_s, self.period_ns))
        {
            total += u64::from(h.attribution != Attribution::Controller);
            if out.len() < MAX_LISTED {
                out.push(h);
            }
        }
        (out, total)
    }
}
