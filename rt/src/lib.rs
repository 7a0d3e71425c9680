//! Real-time setup of the calling thread and the clocks the loops run on.
//!
//! The per-cycle functions ([`monotonic_ns`], [`sleep_until_ns`], [`wait_readable`]) make
//! one or two system calls and never allocate. The setup function [`apply`] is called once,
//! before the loop, on the thread that will run it; every setting it cannot obtain is
//! recorded in [`RtGranted`] with the reason, noted in one line on stderr, and skipped: the
//! run carries on with what the machine allows.
//!
//! Everything here is about Linux (`CLOCK_MONOTONIC`, `SCHED_FIFO`, `/dev/cpu_dma_latency`,
//! `/proc/sys/kernel/sched_rt_runtime_us`).
//!
//! Beside it: the timing statistics of the loops ([`stats`]: HdrHistogram summaries and
//! interval logs), the machine-noise canary ([`noise`]) and who held the CPU ([`sched`]:
//! a thread's CPU time and run-queue wait).

pub mod noise;
pub mod sched;
pub mod stats;

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::os::fd::BorrowedFd;
use std::time::Duration;

use nix::errno::Errno;
use nix::poll::{ppoll, PollFd, PollFlags};
use nix::sched::{sched_setaffinity, CpuSet};
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};
use nix::unistd::Pid;
use serde::{Deserialize, Serialize};
use thread_priority::unix::{
    set_thread_priority_and_policy, thread_native_id, thread_schedule_policy_param,
    RealtimeThreadSchedulePolicy, ThreadSchedulePolicy,
};
use thread_priority::{ThreadPriority, ThreadPriorityValue};

/// Nanoseconds in one second.
const NS_PER_S: u64 = 1_000_000_000;

/// Path of the PM QoS device that bounds the CPU wake-up latency while it is held open.
pub const CPU_DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// Path of the RT throttling budget (microseconds of RT time per `sched_rt_period_us`).
pub const SCHED_RT_RUNTIME_PATH: &str = "/proc/sys/kernel/sched_rt_runtime_us";

/// Path of the RT throttling period (microseconds).
pub const SCHED_RT_PERIOD_PATH: &str = "/proc/sys/kernel/sched_rt_period_us";

/// Current value of `CLOCK_MONOTONIC` in nanoseconds: `tv_sec * 1e9 + tv_nsec`.
///
/// The clock all deadlines in the harness are expressed on. It is not affected by wall-clock
/// steps; it does not advance while the machine is suspended. One vDSO call, no allocation.
pub fn monotonic_ns() -> u64 {
    // CLOCK_MONOTONIC cannot fail on Linux (the clock id is valid and the pointer is ours).
    let ts = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is always readable");
    ts.tv_sec() as u64 * NS_PER_S + ts.tv_nsec() as u64
}

/// `CLOCK_MONOTONIC` nanoseconds as a `timespec` (`tv_sec = ns / 1e9`, `tv_nsec = ns % 1e9`).
fn timespec_from_ns(ns: u64) -> TimeSpec {
    TimeSpec::new((ns / NS_PER_S) as libc::time_t, (ns % NS_PER_S) as _)
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (an absolute time from
/// [`monotonic_ns`]).
///
/// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, deadline)`: an absolute timer, so a loop
/// `deadline += period; sleep_until_ns(deadline)` does not drift by the wake-up lateness of
/// each cycle, and a signal (EINTR) is answered by sleeping again to the same deadline. Returns
/// at once when the deadline is already past. Never returns before the deadline; how late it
/// returns (the wake-up latency) is what cyclictest measures. No allocation.
pub fn sleep_until_ns(deadline_ns: u64) {
    let deadline = timespec_from_ns(deadline_ns);
    loop {
        match clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &deadline,
        ) {
            Err(Errno::EINTR) => continue,
            // Ok, or an error that cannot happen with a valid clock and a normalised
            // timespec (EINVAL): either way there is nothing left to wait for.
            _ => return,
        }
    }
}

/// Sleeps until `lead_ns` before `deadline_ns`, then spins on the clock until `deadline_ns`:
/// the wake-up's lateness (the timer's slack and the scheduler's wake-up, tens of us here) is
/// paid before the deadline instead of after it. The spin is bounded by `lead_ns` (it never
/// starts once the deadline has passed), so a SCHED_FIFO thread spins at most
/// `lead_ns / period` of its CPU, far below RT throttling's 5 %-per-second reserve when the
/// lead is a few tens of us. Returns the ns spun (the wake mode's CPU cost). `lead_ns = 0`:
/// [`sleep_until_ns`]. No allocation, no system call while spinning (the vDSO clock).
pub fn sleep_then_spin_until_ns(deadline_ns: u64, lead_ns: u64) -> u64 {
    sleep_then_spin(deadline_ns, lead_ns).spun_ns
}

/// What one early wake ([`sleep_then_spin`]) did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SpinWake {
    /// The ns spun (the wake mode's CPU cost).
    pub spun_ns: u64,
    /// The gap between the spin's last two clock reads, the one across the deadline, ns: a
    /// few tens of ns while the thread runs; longer is a time it did not run (an interrupt, a
    /// preemption, the hypervisor's) that spans the deadline, which a lateness at most as
    /// long is explained by. 0 without a spin.
    pub final_gap_ns: u64,
    /// The sleep toward `deadline - lead` ended after the deadline: the timer woke the thread
    /// later than the lead. (Not when the loop came within the lead of the deadline or past
    /// it without sleeping: then the loop itself was late.)
    pub overslept: bool,
}

/// [`sleep_then_spin_until_ns`], saying what happened: the spin, its gap across the deadline,
/// and whether the sleep overslept the lead. No allocation, no system call while spinning.
pub fn sleep_then_spin(deadline_ns: u64, lead_ns: u64) -> SpinWake {
    if lead_ns == 0 {
        sleep_until_ns(deadline_ns);
        return SpinWake::default();
    }
    let before = monotonic_ns();
    sleep_until_ns(deadline_ns.saturating_sub(lead_ns));
    let spin_from = monotonic_ns();
    let (mut now, mut final_gap_ns) = (spin_from, 0);
    while now < deadline_ns {
        std::hint::spin_loop();
        let t = monotonic_ns();
        final_gap_ns = t.saturating_sub(now);
        now = t;
    }
    SpinWake {
        spun_ns: now - spin_from,
        final_gap_ns,
        overslept: before.saturating_add(lead_ns) < deadline_ns && spin_from >= deadline_ns,
    }
}

/// Waits until `fd` is readable or `CLOCK_MONOTONIC` reaches `deadline_ns`, whichever comes
/// first.
///
/// `ppoll({fd, POLLIN}, timeout = max(deadline_ns - now_ns, 0))`, the precise kind of timed
/// wait on this machine (requested time plus about 80 us, where socket receive timeouts round
/// to 4 ms). On EINTR the timeout is recomputed from the same deadline and the wait resumes.
///
/// Returns `Ok(true)` when a read will not block (`POLLIN`, or `POLLERR`/`POLLHUP`, whose
/// error the read itself then reports), `Ok(false)` when the deadline passed first (a past
/// deadline polls once without waiting), and `Err(EBADF)` for an fd the kernel does not know
/// (`POLLNVAL`). No allocation.
pub fn wait_readable(fd: BorrowedFd<'_>, deadline_ns: u64) -> io::Result<bool> {
    loop {
        let remaining_ns = deadline_ns.saturating_sub(monotonic_ns());
        let timeout = TimeSpec::from(Duration::from_nanos(remaining_ns));
        let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
        match ppoll(&mut fds, Some(timeout), None) {
            Ok(0) => return Ok(false),
            Ok(_) => {
                let revents = fds[0].revents().unwrap_or(PollFlags::empty());
                if revents.contains(PollFlags::POLLNVAL) {
                    return Err(io::Error::from(Errno::EBADF));
                }
                return Ok(
                    revents.intersects(PollFlags::POLLIN | PollFlags::POLLERR | PollFlags::POLLHUP)
                );
            }
            Err(Errno::EINTR) => continue,
            Err(e) => return Err(io::Error::from(e)),
        }
    }
}

/// What a run asks of the machine for its real-time thread. Every field defaults to off.
///
/// As JSON: `{"priority": 80, "cpu": 1, "mlock": true, "dma_latency": true}`; missing keys
/// take the default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtRequest {
    /// `SCHED_FIFO` priority 1..=99 for the calling thread; `None` keeps the normal policy.
    pub priority: Option<u8>,
    /// Pin the calling thread to this CPU (`sched_setaffinity`); `None` leaves it free.
    pub cpu: Option<usize>,
    /// Lock all current and future pages of the process (`mlockall(MCL_CURRENT|MCL_FUTURE)`).
    pub mlock: bool,
    /// Hold `/dev/cpu_dma_latency` open with the value 0 (idle CPUs poll instead of halting).
    pub dma_latency: bool,
}

/// One setting of [`RtRequest`] as asked and as granted.
///
/// `requested` is the asked value (`null`/`false` when not asked); `granted` is true only
/// when the system call succeeded; `detail` says what was obtained (`"SCHED_FIFO 80"`) or,
/// when refused, why (`"Operation not permitted"`), and is empty when nothing was asked.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Setting<T> {
    /// What was asked.
    pub requested: T,
    /// Whether the system granted it.
    pub granted: bool,
    /// What was obtained, or the reason of the refusal; empty when not asked.
    pub detail: String,
}

impl<T> Setting<T> {
    fn not_requested(requested: T) -> Self {
        Setting {
            requested,
            granted: false,
            detail: String::new(),
        }
    }

    fn granted(requested: T, detail: String) -> Self {
        Setting {
            requested,
            granted: true,
            detail,
        }
    }

    fn refused(requested: T, reason: String) -> Self {
        Setting {
            requested,
            granted: false,
            detail: reason,
        }
    }
}

/// The real-time settings of a run as granted, for the JSON report (key `rt`):
/// `{"priority": {...}, "affinity": {...}, "mlock": {...}, "dma_latency": {...}}`, each a
/// [`Setting`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtGranted {
    /// `SCHED_FIFO` priority of the calling thread.
    pub priority: Setting<Option<u8>>,
    /// CPU the calling thread is pinned to.
    pub affinity: Setting<Option<usize>>,
    /// `mlockall(MCL_CURRENT|MCL_FUTURE)` of the process.
    pub mlock: Setting<bool>,
    /// `/dev/cpu_dma_latency` held at 0.
    pub dma_latency: Setting<bool>,
}

impl RtGranted {
    /// True when every requested setting was granted (vacuously true when none was asked).
    pub fn all_granted(&self) -> bool {
        let ok = |asked: bool, granted: bool| !asked || granted;
        ok(self.priority.requested.is_some(), self.priority.granted)
            && ok(self.affinity.requested.is_some(), self.affinity.granted)
            && ok(self.mlock.requested, self.mlock.granted)
            && ok(self.dma_latency.requested, self.dma_latency.granted)
    }
}

/// Holds `/dev/cpu_dma_latency` open with the value 0 written to it. The kernel's PM QoS
/// request lasts while the file is open: dropping the guard (or [`DmaLatencyGuard::release`])
/// closes it and releases the request.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    _file: File,
}

impl DmaLatencyGuard {
    /// Closes the device and so releases the latency request.
    pub fn release(self) {}
}

/// Applies `req` to the CALLING THREAD (priority, affinity) and process (mlock, dma latency),
/// writing one `note:` line to stderr per refused setting. See [`apply_with_notes`].
pub fn apply(req: &RtRequest) -> (RtGranted, Option<DmaLatencyGuard>) {
    apply_with_notes(req, &mut io::stderr().lock())
}

/// Applies `req` like [`apply`], writing the `note:` lines to `notes` instead of stderr.
///
/// Order: affinity (`sched_setaffinity(0, {cpu})`, the calling thread), mlock
/// (`mlockall(MCL_CURRENT|MCL_FUTURE)`), dma latency (open `/dev/cpu_dma_latency` for writing
/// and write the 4-byte native-endian `i32` 0), priority last
/// (`pthread_setschedparam(self, SCHED_FIFO, priority)`, read back with
/// `pthread_getschedparam`). A refused setting (EPERM, EINVAL, a missing file) is recorded with
/// the error text and the call carries on; nothing is written for settings not asked.
pub fn apply_with_notes(
    req: &RtRequest,
    notes: &mut dyn Write,
) -> (RtGranted, Option<DmaLatencyGuard>) {
    let affinity = apply_affinity(req.cpu);
    if let (Some(cpu), false) = (req.cpu, affinity.granted) {
        note(
            notes,
            format_args!(
                "pinning to CPU {cpu} refused ({}); running unpinned",
                affinity.detail
            ),
        );
    }

    let mlock = apply_mlock(req.mlock);
    if req.mlock && !mlock.granted {
        note(
            notes,
            format_args!(
                "mlockall refused ({}); pages may be faulted in during the run",
                mlock.detail
            ),
        );
    }

    let (dma_latency, guard) = apply_dma_latency(req.dma_latency);
    if req.dma_latency && !dma_latency.granted {
        note(
            notes,
            format_args!(
                "{CPU_DMA_LATENCY_PATH} refused ({}); idle CPUs may halt (about 30 us per wake-up)",
                dma_latency.detail
            ),
        );
    }

    let priority = apply_priority(req.priority);
    if let (Some(p), false) = (req.priority, priority.granted) {
        note(
            notes,
            format_args!(
                "SCHED_FIFO {p} refused ({}); running at normal priority",
                priority.detail
            ),
        );
    }

    (
        RtGranted {
            priority,
            affinity,
            mlock,
            dma_latency,
        },
        guard,
    )
}

/// Writes `note: <text>` and a newline; a failing notes stream is ignored (it is advisory).
fn note(notes: &mut dyn Write, text: std::fmt::Arguments<'_>) {
    let _ = writeln!(notes, "note: {text}");
}

fn apply_affinity(cpu: Option<usize>) -> Setting<Option<usize>> {
    let Some(cpu) = cpu else {
        return Setting::not_requested(None);
    };
    let mut set = CpuSet::new();
    let result = set
        .set(cpu)
        .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set));
    match result {
        Ok(()) => Setting::granted(Some(cpu), format!("CPU {cpu}")),
        Err(e) => Setting::refused(Some(cpu), e.desc().to_string()),
    }
}

fn apply_mlock(mlock: bool) -> Setting<bool> {
    if !mlock {
        return Setting::not_requested(false);
    }
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => Setting::granted(true, "MCL_CURRENT|MCL_FUTURE".to_string()),
        Err(e) => Setting::refused(true, e.desc().to_string()),
    }
}

fn apply_dma_latency(dma_latency: bool) -> (Setting<bool>, Option<DmaLatencyGuard>) {
    if !dma_latency {
        return (Setting::not_requested(false), None);
    }
    let opened = OpenOptions::new()
        .write(true)
        .open(CPU_DMA_LATENCY_PATH)
        .and_then(|mut file| {
            file.write_all(&0i32.to_ne_bytes())?;
            Ok(file)
        });
    match opened {
        Ok(file) => (
            Setting::granted(true, "0 us".to_string()),
            Some(DmaLatencyGuard { _file: file }),
        ),
        Err(e) => (Setting::refused(true, io_error_text(&e)), None),
    }
}

fn apply_priority(priority: Option<u8>) -> Setting<Option<u8>> {
    let Some(p) = priority else {
        return Setting::not_requested(None);
    };
    if !(1..=99).contains(&p) {
        return Setting::refused(Some(p), format!("priority {p} outside 1-99"));
    }
    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let value = match ThreadPriorityValue::try_from(p) {
        Ok(v) => v,
        Err(e) => return Setting::refused(Some(p), e),
    };
    let thread = thread_native_id();
    if let Err(e) =
        set_thread_priority_and_policy(thread, ThreadPriority::Crossplatform(value), fifo)
    {
        let reason = match e {
            thread_priority::Error::OS(code) => Errno::from_raw(code).desc().to_string(),
            other => other.to_string(),
        };
        return Setting::refused(Some(p), reason);
    }
    // Read back what the kernel now has for this thread.
    match thread_schedule_policy_param(thread) {
        Ok((policy, params)) if policy == fifo && params.sched_priority == i32::from(p) => {
            Setting::granted(Some(p), format!("SCHED_FIFO {p}"))
        }
        Ok((policy, params)) => Setting::refused(
            Some(p),
            format!(
                "kernel reports {policy:?} priority {} after the change",
                params.sched_priority
            ),
        ),
        Err(e) => Setting::refused(Some(p), format!("cannot read back the policy: {e}")),
    }
}

/// The text of an I/O error without the `(os error N)` suffix, e.g. `No such file or directory`.
fn io_error_text(e: &io::Error) -> String {
    match e.raw_os_error() {
        Some(code) => Errno::from_raw(code).desc().to_string(),
        None => e.to_string(),
    }
}

/// Reads an integer from a one-line `/proc` file.
fn read_proc_i64(path: &str) -> Option<i64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// The RT throttling budget `/proc/sys/kernel/sched_rt_runtime_us` in microseconds per
/// `sched_rt_period_us`; `Some(-1)` means throttling is off, `None` that the file could not be
/// read.
///
/// With budget `R` and period `P` (default 950000 of 1000000), all RT threads of a CPU
/// together run at most `R` us per `P` us; a thread that never sleeps is stopped for `P - R` us
/// (50 ms) once every period.
pub fn rt_throttling() -> Option<i64> {
    read_proc_i64(SCHED_RT_RUNTIME_PATH)
}

/// Whether a thread that BUSY-POLLS may run under `req`: `Ok` when `req` asks no `SCHED_FIFO`
/// priority or RT throttling is off (`sched_rt_runtime_us == -1`); otherwise `Err` with the
/// explanation, so that the caller refuses FIFO for busy polling (or falls back to an
/// event-driven wait).
///
/// The reason: with throttling on, a FIFO thread that never sleeps exhausts the budget `R`
/// of each period `P` and is then stopped for `P - R` us (about 50 ms every second with the
/// defaults); a 1 kHz busy-polling controller missed 3,141 of 60,000 deadlines for this alone.
pub fn busy_poll_fifo_allowed(req: &RtRequest) -> Result<(), String> {
    let Some(p) = req.priority else {
        return Ok(());
    };
    match rt_throttling() {
        Some(-1) => Ok(()),
        Some(runtime_us) => {
            let period_us = read_proc_i64(SCHED_RT_PERIOD_PATH).unwrap_or(1_000_000);
            let stopped_ms = (period_us - runtime_us) as f64 / 1000.0;
            Err(format!(
                "SCHED_FIFO {p} with busy polling refused: RT throttling is on \
                 (sched_rt_runtime_us = {runtime_us} of sched_rt_period_us = {period_us}), so a \
                 busy-polling FIFO thread is stopped about {stopped_ms:.0} ms every {:.0} ms; \
                 write -1 to {SCHED_RT_RUNTIME_PATH} or use an event-driven wait",
                period_us as f64 / 1000.0
            ))
        }
        None => Err(format!(
            "SCHED_FIFO {p} with busy polling refused: cannot read {SCHED_RT_RUNTIME_PATH} to \
             check that RT throttling is off"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsFd;
    use std::os::unix::net::UnixDatagram;

    /// What holds however the machine keeps time: the wake returns at or after its
    /// deadline, the final gap is within the spin, and a deadline already past is the loop
    /// being behind (no spin, not an oversleep).
    #[test]
    fn an_early_wake_says_what_it_spun_and_its_longest_gap() {
        for lead_ns in [0, 200_000] {
            let deadline = monotonic_ns() + 1_000_000;
            let w = sleep_then_spin(deadline, lead_ns);
            assert!(monotonic_ns() >= deadline);
            assert!(w.final_gap_ns <= w.spun_ns, "{w:?}");
            if lead_ns == 0 {
                assert_eq!(w, SpinWake::default());
            }
        }
        let w = sleep_then_spin(monotonic_ns().saturating_sub(1_000), 200_000);
        assert_eq!(w, SpinWake::default(), "behind: nothing to spin for");
    }

    #[test]
    fn monotonic_increases() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        std::thread::sleep(Duration::from_millis(1));
        assert!(monotonic_ns() > a);
    }

    #[test]
    fn timespec_split() {
        let ts = timespec_from_ns(3 * NS_PER_S + 42);
        assert_eq!(ts.tv_sec(), 3);
        assert_eq!(ts.tv_nsec(), 42);
    }

    #[test]
    fn sleep_until_returns_at_or_after_deadline() {
        let deadline = monotonic_ns() + 2_000_000;
        sleep_until_ns(deadline);
        assert!(monotonic_ns() >= deadline);
        // A past deadline returns at once (no assertion on how fast).
        sleep_until_ns(deadline - 1_000_000);
    }

    #[test]
    fn wait_readable_timeout_then_data() {
        let (a, b) = UnixDatagram::pair().unwrap();
        let deadline = monotonic_ns() + 2_000_000;
        assert!(!wait_readable(b.as_fd(), deadline).unwrap());
        assert!(monotonic_ns() >= deadline);
        a.send(b"x").unwrap();
        assert!(wait_readable(b.as_fd(), monotonic_ns() + 1_000_000_000).unwrap());
        // Readable stays true with a past deadline (polls once without waiting).
        assert!(wait_readable(b.as_fd(), 0).unwrap());
        let mut buf = [0u8; 8];
        assert_eq!(b.recv(&mut buf).unwrap(), 1);
        assert!(!wait_readable(b.as_fd(), 0).unwrap());
    }

    #[test]
    fn default_request_grants_nothing_and_writes_nothing() {
        let mut notes = Vec::new();
        let (granted, guard) = apply_with_notes(&RtRequest::default(), &mut notes);
        assert!(notes.is_empty());
        assert!(guard.is_none());
        assert!(!granted.priority.granted && granted.priority.requested.is_none());
        assert!(!granted.affinity.granted && granted.affinity.requested.is_none());
        assert!(!granted.mlock.granted && !granted.mlock.requested);
        assert!(!granted.dma_latency.granted && !granted.dma_latency.requested);
        assert!(granted.all_granted());
        let json = serde_json::to_value(&granted).unwrap();
        for key in ["priority", "affinity", "mlock", "dma_latency"] {
            assert_eq!(json[key]["granted"], false, "{key}");
        }
    }

    #[test]
    fn request_json_defaults() {
        let req: RtRequest = serde_json::from_str(r#"{"priority": 80, "mlock": true}"#).unwrap();
        assert_eq!(
            req,
            RtRequest {
                priority: Some(80),
                cpu: None,
                mlock: true,
                dma_latency: false
            }
        );
        assert!(serde_json::from_str::<RtRequest>(r#"{"prio": 1}"#).is_err());
    }

    /// `VmLck` of this process in kB, from /proc/self/status.
    fn vm_locked_kb() -> Option<u64> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = status.lines().find(|l| l.starts_with("VmLck:"))?;
        line.split_whitespace().nth(1)?.parse().ok()
    }

    #[test]
    fn mlock_reported_as_the_syscall_returned() {
        let mut notes = Vec::new();
        let req = RtRequest {
            mlock: true,
            ..RtRequest::default()
        };
        let (granted, guard) = apply_with_notes(&req, &mut notes);
        assert!(guard.is_none());
        assert!(granted.mlock.requested);
        // The same call again has the same outcome as the one apply made.
        let again = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE);
        assert_eq!(granted.mlock.granted, again.is_ok(), "{:?}", granted.mlock);
        if granted.mlock.granted {
            assert!(notes.is_empty());
            assert!(vm_locked_kb().is_some_and(|kb| kb > 0));
        } else {
            assert!(!granted.mlock.detail.is_empty());
            let text = String::from_utf8(notes).unwrap();
            assert_eq!(text.lines().count(), 1, "{text}");
            assert!(text.starts_with("note: mlockall refused"));
        }
        // Leave the test process unlocked for the other tests.
        let _ = nix::sys::mman::munlockall();
    }

    #[test]
    fn priority_out_of_range_refused_with_one_note() {
        let mut notes = Vec::new();
        let req = RtRequest {
            priority: Some(0),
            ..RtRequest::default()
        };
        let (granted, _) = apply_with_notes(&req, &mut notes);
        assert!(!granted.priority.granted);
        assert_eq!(granted.priority.requested, Some(0));
        assert!(!granted.all_granted());
        let text = String::from_utf8(notes).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(text.starts_with("note: SCHED_FIFO 0 refused ("), "{text}");
    }

    #[test]
    fn priority_reported_as_the_kernel_has_it() {
        // On a throwaway thread, so the test harness threads keep their policy.
        std::thread::spawn(|| {
            let req = RtRequest {
                priority: Some(1),
                ..RtRequest::default()
            };
            let (granted, _) = apply_with_notes(&req, &mut io::sink());
            let (policy, params) = thread_schedule_policy_param(thread_native_id()).unwrap();
            let is_fifo_1 = policy
                == ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo)
                && params.sched_priority == 1;
            assert_eq!(
                granted.priority.granted, is_fifo_1,
                "{:?}",
                granted.priority
            );
        })
        .join()
        .unwrap();
    }

    #[test]
    fn affinity_to_a_missing_cpu_is_refused() {
        std::thread::spawn(|| {
            let mut notes = Vec::new();
            let req = RtRequest {
                cpu: Some(CpuSet::count() + 1),
                ..RtRequest::default()
            };
            let (granted, _) = apply_with_notes(&req, &mut notes);
            assert!(!granted.affinity.granted);
            assert!(!granted.affinity.detail.is_empty());
            assert_eq!(String::from_utf8(notes).unwrap().lines().count(), 1);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn dma_latency_reported_as_the_open_returned() {
        let req = RtRequest {
            dma_latency: true,
            ..RtRequest::default()
        };
        let (granted, guard) = apply_with_notes(&req, &mut io::sink());
        assert_eq!(granted.dma_latency.granted, guard.is_some());
        if let Some(g) = guard {
            g.release();
        }
    }

    #[test]
    fn busy_poll_check_follows_throttling() {
        assert!(busy_poll_fifo_allowed(&RtRequest::default()).is_ok());
        let req = RtRequest {
            priority: Some(80),
            ..RtRequest::default()
        };
        match rt_throttling() {
            Some(-1) => assert!(busy_poll_fifo_allowed(&req).is_ok()),
            _ => {
                let why = busy_poll_fifo_allowed(&req).unwrap_err();
                assert!(why.contains("sched_rt_runtime_us"), "{why}");
            }
        }
    }
}
