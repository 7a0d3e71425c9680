//! The scenario's process and bus faults, done by the orchestrator: SIGSTOP/SIGKILL to the
//! controller (a hang, a crash, its restart) and, over CAN, the interface down or error frames
//! on the bus, each timed by plant time.

use std::process::Command;

use nix::sys::signal::Signal;

use super::processes::{status_text, Proc};
use super::InjectionLog;

/// What the orchestrator does to the controller process for the scenario's process faults
/// (and to the bus for the CAN faults), timed by plant time from the plant's `t0`.
#[derive(Debug)]
pub(super) struct ProcessFaults {
    entries: Vec<(usize, faults::FaultEntry)>,
    state: Vec<Phase>,
    /// The controller was killed by a fault and not restarted (yet).
    killed: bool,
    pub(super) log: Vec<InjectionLog>,
    iface: Option<String>,
    /// Writes the `can_error_frames` faults' frames (opened at the first one).
    error_writer: Option<transport::socketcan_link::ErrorFrameWriter>,
}

/// Where a process or bus fault is in its schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Pending,
    Active,
    Over,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Action {
    Injected,
    Restart,
}

impl ProcessFaults {
    /// The process and bus faults of `entries`. In a `lockstep` run over CAN the plant does
    /// the `can_bus_off`s itself, by plant time (its end of the bus silent for the window:
    /// see `faults::FaultyPlantEnd::lockstep`): they are logged here as done then, and the
    /// interface is left up.
    pub(super) fn new(
        entries: &[faults::FaultEntry],
        link: &crate::LinkSpec,
        lockstep: bool,
    ) -> Self {
        let entries: Vec<(usize, faults::FaultEntry)> = entries
            .iter()
            .cloned()
            .enumerate()
            .filter(|(_, e)| e.fault.is_process() || e.fault.is_can())
            .collect();
        let iface = match link {
            crate::LinkSpec::Can { iface, .. } => Some(iface.clone()),
            crate::LinkSpec::Iceoryx2 => None,
        };
        let mut faults = Self {
            state: vec![Phase::Pending; entries.len()],
            log: entries
                .iter()
                .map(|(i, e)| InjectionLog {
                    index: *i,
                    kind: e.fault.kind().to_string(),
                    injected_at_s: None,
                    ended_at_s: None,
                    restarted_at_s: None,
                    note: String::new(),
                    error_frames_written: None,
                })
                .collect(),
            entries,
            killed: false,
            iface,
            error_writer: None,
        };
        if lockstep && faults.iface.is_some() {
            for (j, (_, e)) in faults.entries.iter().enumerate() {
                if matches!(e.fault, faults::Fault::CanBusOff {}) {
                    faults.state[j] = Phase::Over;
                    let log = &mut faults.log[j];
                    log.injected_at_s = Some(e.start_s);
                    log.ended_at_s = Some(e.end_s());
                    log.note = "lockstep: the plant's end of the bus silent for the window, \
                                in plant time (nothing sent or received); the interface left up"
                        .into();
                }
            }
        }
        faults
    }

    pub(super) fn killed_by_fault(&self) -> bool {
        self.killed
    }

    fn ip_link(&self, up: bool) -> String {
        let Some(iface) = &self.iface else {
            return "not injected: the link is iceoryx2, not CAN".into();
        };
        let st = Command::new("ip")
            .args(["link", "set", iface, if up { "up" } else { "down" }])
            .status();
        match st {
            Ok(s) if s.success() => {
                format!("ip link set {iface} {}", if up { "up" } else { "down" })
            }
            Ok(s) => format!("ip link set {iface} failed: {}", status_text(&s)),
            Err(e) => format!("cannot run ip: {e}"),
        }
    }

    /// Opens the error-frame writer on the CAN link; says what will be done.
    fn open_error_writer(&mut self, per_second: f64) -> String {
        let Some(iface) = self.iface.clone() else {
            return "not injected: the link is iceoryx2, not CAN".into();
        };
        if self.error_writer.is_none() {
            match transport::socketcan_link::ErrorFrameWriter::open(&iface) {
                Ok(w) => self.error_writer = Some(w),
                Err(e) => return format!("not injected: {e}"),
            }
        }
        format!(
            "error frames (protocol error: bit stuffing in a data field) written to {iface}, {per_second}/s"
        )
    }

    /// Acts on the faults whose start or end has come.
    pub(super) fn poll(&mut self, now_s: f64, ctrl: &Proc) -> Option<Action> {
        let mut action = None;
        for j in 0..self.entries.len() {
            let (start, end) = (self.entries[j].1.start_s, self.entries[j].1.end_s());
            let fault = self.entries[j].1.fault.clone();
            if self.state[j] == Phase::Pending && now_s >= start {
                self.state[j] = Phase::Active;
                self.log[j].injected_at_s = Some(now_s);
                self.log[j].note = match fault {
                    faults::Fault::ControllerHang {} => {
                        ctrl.signal_group(Signal::SIGSTOP);
                        format!("SIGSTOP to the controller (pid {})", ctrl.pid())
                    }
                    faults::Fault::ControllerCrash { .. } => {
                        ctrl.signal_group(Signal::SIGKILL);
                        self.killed = true;
                        format!("SIGKILL to the controller (pid {})", ctrl.pid())
                    }
                    faults::Fault::CanBusOff {} => self.ip_link(false),
                    faults::Fault::CanErrorFrames { per_second } => {
                        self.open_error_writer(per_second)
                    }
                    _ => String::new(),
                };
                action = Some(Action::Injected);
            }
            if let (Phase::Active, faults::Fault::CanErrorFrames { per_second }, Some(w)) =
                (self.state[j], &fault, self.error_writer.as_ref())
            {
                // Paced from the injection: frame n at injected + n / per_second (at most 100
                // per poll, so a late poll does not flood the bus).
                let since = now_s.min(end) - self.log[j].injected_at_s.unwrap_or(start);
                let due = (since * per_second).floor() as u64 + 1;
                let sent = self.log[j].error_frames_written.get_or_insert(0);
                let mut budget = 100;
                while *sent < due && budget > 0 {
                    if w.send().is_err() {
                        break;
                    }
                    *sent += 1;
                    budget -= 1;
                }
            }
            if self.state[j] == Phase::Active && now_s >= end {
                self.state[j] = Phase::Over;
                self.log[j].ended_at_s = Some(now_s);
                match fault {
                    faults::Fault::ControllerHang {} => ctrl.signal_group(Signal::SIGCONT),
                    faults::Fault::ControllerCrash { restart: true } => {
                        self.killed = false;
                        self.log[j].restarted_at_s = Some(now_s);
                        return Some(Action::Restart);
                    }
                    faults::Fault::CanBusOff {} => {
                        let n = self.ip_link(true);
                        self.log[j].note.push_str(&format!("; {n}"));
                    }
                    _ => {}
                }
            }
        }
        action
    }
}
