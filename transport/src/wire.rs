//! Wire types: one [`SampleMsg`] from the plant and one [`CommandMsg`] back, per period.
//!
//! Plain `#[repr(C)]` values with no pointers, so a transport can copy them verbatim into
//! shared memory or scale them into CAN frames. Every value that crosses the link is here;
//! a lockstep run through a link must reproduce the in-process run bit for bit.
//!
//! Two more messages travel beside the loop, to the bridge only: [`TruthMsg`] (the plant
//! emulator's true state and its timing of each period) and [`TelemetryMsg`] (the control
//! laws' internal terms). The controller never reads the truth: it sees [`SampleMsg`] only.

// The ZeroCopySend derive expands to an `unsafe impl` (the types are plain repr(C) data).
#![allow(unsafe_code)]

use axis::{AxisSample, LawTerms, RefSample};
use iceoryx2::prelude::ZeroCopySend;

/// Number of axes on the wire (A, R, P in this order).
pub const AXES: usize = axis::AXIS_COUNT;

/// Feedback of one axis at a sample time: what the controller may see.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct AxisFeedback {
    /// Encoder angle, rad (exact angle when the plant's encoder is off).
    pub angle_rad: f64,
    /// Gyro rate, rad/s (exact rate when the plant's gyro is off).
    pub rate_rad_s: f64,
    /// Raw encoder counts (0 when the encoder is off).
    pub encoder_counts: i64,
    /// Raw gyro reading, LSB (0 when the gyro is off).
    pub gyro_lsb: i64,
    /// Plant status bits of the axis (`plant_emulator::status`).
    pub status: u32,
    /// 1 when the axis exists on this plant, 0 otherwise.
    pub present: u32,
}

/// One sample from the plant, all axes, at `t_k`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct SampleMsg {
    /// Sequence number: the sample index k.
    pub seq: u64,
    /// Plant time `t_k = k Ts`, ns.
    pub plant_time_ns: u64,
    /// Monotonic clock when the plant sent it, ns (0 in lockstep simulation).
    pub sent_ns: u64,
    /// Per axis, in wire order.
    pub axes: [AxisFeedback; AXES],
    /// Plant-wide status flags (safe state, ...), see [`SampleMsg::FLAG_SAFE_STATE`].
    pub flags: u32,
    /// CRC-32 of every other field ([`SampleMsg::seal`]): the receiver drops a sample whose
    /// CRC does not match ([`SampleMsg::is_intact`]). Over CAN the frames carry their own E2E
    /// CRC and the receiving end seals the decoded sample.
    pub crc: u32,
    /// The run's keyed MAC of every field but this one ([`LinkKey::sign_sample`]): over
    /// iceoryx2 a sample without the run's key is refused (counted, never used); zero where
    /// no key is in use (lockstep simulation, CAN: see docs/protocol.md).
    pub mac: [u8; MAC_LEN],
}

/// Bytes of a keyed MAC carried by a message (HMAC-SHA-256 truncated to 128 bits, RFC 2104
/// section 5: at least half the hash and 80 bits).
pub const MAC_LEN: usize = 16;

/// Where a message's fields go, little-endian, in order: the CRC-32 and the keyed MAC read the
/// same bytes. The helpers are always inlined into `fields`, so each field is staged with a
/// move of known size (out of line, the copies were calls to `memmove`).
trait FieldSink {
    fn bytes(&mut self, b: &[u8]);
    #[inline(always)]
    fn u64(&mut self, v: u64) -> &mut Self
    where
        Self: Sized,
    {
        self.bytes(&v.to_le_bytes());
        self
    }
    #[inline(always)]
    fn u32(&mut self, v: u32) -> &mut Self
    where
        Self: Sized,
    {
        self.bytes(&v.to_le_bytes());
        self
    }
    #[inline(always)]
    fn f64(&mut self, v: f64) -> &mut Self
    where
        Self: Sized,
    {
        self.u64(v.to_bits())
    }
}

/// CRC-32 (ISO-HDLC, the Ethernet one) of a message's fields: the fields are staged in a
/// buffer on the stack and fed to `crc32fast` in runs of [`FieldCrc::STAGE`] bytes (the CRC of
/// the concatenation is the same however it is cut). One call per 8-byte field through the
/// byte-wise table cost 42 % of a lockstep period in `hil sim`; `crc32fast` folds with
/// carry-less multiplication where the CPU has it (and falls back to slice-by-16 where it
/// has not: the same value either way), 37 ns a sample against 57 through `crc`'s
/// slice-by-16 table (measured on this machine kind, 148 bytes).
struct FieldCrc {
    digest: crc32fast::Hasher,
    stage: [u8; FieldCrc::STAGE],
    len: usize,
}

impl FieldCrc {
    /// Bytes staged before they are fed to the hasher (a sample's fields are 148).
    const STAGE: usize = 160;

    fn new() -> Self {
        Self {
            digest: crc32fast::Hasher::new(),
            stage: [0; Self::STAGE],
            len: 0,
        }
    }
    fn finish(mut self) -> u32 {
        self.digest.update(&self.stage[..self.len]);
        self.digest.finalize()
    }
}

impl FieldSink for FieldCrc {
    // Inlined into each field's call, where the length is known and the copy is a move.
    #[inline(always)]
    fn bytes(&mut self, b: &[u8]) {
        if self.len + b.len() > Self::STAGE {
            self.digest.update(&self.stage[..self.len]);
            self.len = 0;
        }
        if b.len() > Self::STAGE {
            self.digest.update(b);
            return;
        }
        self.stage[self.len..self.len + b.len()].copy_from_slice(b);
        self.len += b.len();
    }
}

type HmacSha256 = hmac::Hmac<sha2::Sha256>;

impl FieldSink for HmacSha256 {
    fn bytes(&mut self, b: &[u8]) {
        hmac::Mac::update(self, b);
    }
}

/// A run's secret key for the keyed MAC of its messages (HMAC-SHA-256), drawn from the
/// operating system for each run and handed to its processes in their 0600 `run.json` only
/// (never on a command line or in an environment). A CRC detects noise; the MAC detects a
/// message that did not come from a process holding the key. Allocation-free.
#[derive(Clone)]
pub struct LinkKey {
    key: [u8; 32],
    /// The HMAC keyed once (its inner and outer pads hashed): each message clones it
    /// instead of hashing the key again on the real-time path.
    keyed: HmacSha256,
}

impl PartialEq for LinkKey {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}

impl Eq for LinkKey {}

impl std::fmt::Debug for LinkKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LinkKey(..)")
    }
}

impl LinkKey {
    /// A fresh random key (`getrandom`: the kernel's CSPRNG).
    pub fn random() -> Result<Self, String> {
        let mut k = [0u8; 32];
        getrandom::fill(&mut k).map_err(|e| format!("no random key: {e}"))?;
        Ok(Self::of(k))
    }

    /// The key as 64 hex digits (for `run.json`).
    pub fn to_hex(&self) -> String {
        self.key.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The key from 64 hex digits.
    pub fn from_hex(s: &str) -> Result<Self, String> {
        let b = s.as_bytes();
        if b.len() != 64 || !s.is_ascii() {
            return Err(format!(
                "a link key is 64 hex digits, got {} characters",
                s.len()
            ));
        }
        let mut k = [0u8; 32];
        for (i, out) in k.iter_mut().enumerate() {
            *out = u8::from_str_radix(&s[2 * i..2 * i + 2], 16)
                .map_err(|e| format!("a link key is 64 hex digits: {e}"))?;
        }
        Ok(Self::of(k))
    }

    fn of(key: [u8; 32]) -> Self {
        // An HMAC takes a key of any length: this cannot fail.
        let keyed = <HmacSha256 as hmac::Mac>::new_from_slice(&key)
            .unwrap_or_else(|_| unreachable!("HMAC accepts any key length"));
        Self { key, keyed }
    }

    fn mac(&self, fields: impl FnOnce(&mut HmacSha256)) -> [u8; MAC_LEN] {
        let mut h = self.keyed.clone();
        fields(&mut h);
        let full = hmac::Mac::finalize(h).into_bytes();
        let mut out = [0u8; MAC_LEN];
        out.copy_from_slice(&full[..MAC_LEN]);
        out
    }

    /// `mac` = HMAC-SHA-256(key, every other field of the sample incl. its CRC)[..16]; call
    /// after [`SampleMsg::seal`].
    pub fn sign_sample(&self, s: &mut SampleMsg) {
        s.mac = self.mac(|h| {
            s.fields(h);
            h.u32(s.crc);
        });
    }

    /// The sample's MAC is the key's (compared in constant time).
    pub fn verify_sample(&self, s: &SampleMsg) -> bool {
        let want = self.mac(|h| {
            s.fields(h);
            h.u32(s.crc);
        });
        ct_eq(&want, &s.mac)
    }

    /// `mac` = HMAC-SHA-256(key, every other field of the command incl. its CRC)[..16]; call
    /// after [`CommandMsg::seal`].
    pub fn sign_command(&self, c: &mut CommandMsg) {
        c.mac = self.mac(|h| {
            c.fields(h);
            h.u32(c.crc);
        });
    }

    /// The MAC of a CAN FD frame (docs/protocol.md, "The MAC on CAN FD"): HMAC-SHA-256(key,
    /// `"hil-can-fd"` || the CAN ID as u32 LE || the cycle counter `k mod 2^32` as u32 LE ||
    /// `body`)[..16], `body` the frame's payload before the MAC (its CRC included). The
    /// cycle counter is the SYNC's, which both ends know exactly (a receiver that joins late
    /// too), so a frame of another cycle (a replay) fails, up to 2^32 cycles apart.
    pub fn frame_mac(&self, id: u32, cycle: u32, body: &[u8]) -> [u8; MAC_LEN] {
        self.mac(|h| {
            hmac::Mac::update(h, b"hil-can-fd");
            hmac::Mac::update(h, &id.to_le_bytes());
            hmac::Mac::update(h, &cycle.to_le_bytes());
            hmac::Mac::update(h, body);
        })
    }

    /// `tag` is [`frame_mac`](Self::frame_mac)'s for the frame (compared in constant time).
    pub fn verify_frame_mac(&self, id: u32, cycle: u32, body: &[u8], tag: &[u8]) -> bool {
        <&[u8; MAC_LEN]>::try_from(tag).is_ok_and(|t| ct_eq(&self.frame_mac(id, cycle, body), t))
    }

    /// The command's MAC is the key's (compared in constant time).
    pub fn verify_command(&self, c: &CommandMsg) -> bool {
        let want = self.mac(|h| {
            c.fields(h);
            h.u32(c.crc);
        });
        ct_eq(&want, &c.mac)
    }
}

/// Equal in time independent of where the first difference is.
fn ct_eq(a: &[u8; MAC_LEN], b: &[u8; MAC_LEN]) -> bool {
    a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

impl SampleMsg {
    fn fields(&self, c: &mut impl FieldSink) {
        c.u64(self.seq).u64(self.plant_time_ns).u64(self.sent_ns);
        for a in &self.axes {
            c.f64(a.angle_rad)
                .f64(a.rate_rad_s)
                .u64(a.encoder_counts as u64)
                .u64(a.gyro_lsb as u64)
                .u32(a.status)
                .u32(a.present);
        }
        c.u32(self.flags);
    }

    /// The CRC-32 of every field but `crc` and `mac`.
    pub fn field_crc(&self) -> u32 {
        let mut c = FieldCrc::new();
        self.fields(&mut c);
        c.finish()
    }

    /// Sets `crc`: call last, after every other field is final.
    pub fn seal(&mut self) {
        self.crc = self.field_crc();
    }

    /// The CRC matches: nothing changed since [`SampleMsg::seal`].
    pub fn is_intact(&self) -> bool {
        self.crc == self.field_crc()
    }

    /// The plant is in its safe state (zero torque).
    pub const FLAG_SAFE_STATE: u32 = 1 << 0;
    /// The last sample of the run: the controller answers it and stops.
    pub const FLAG_LAST: u32 = 1 << 1;
    /// The plant stops early (Ctrl-C, error): the controller stops.
    pub const FLAG_ABORT: u32 = 1 << 2;
}

/// Command of one axis.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct AxisCommand {
    /// Drive demand u, drive units (volts for a voltage drive), before the plant's saturation.
    pub u: f64,
}

/// One command from the controller, answering the sample with the same `seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct CommandMsg {
    /// Echo of [`SampleMsg::seq`].
    pub seq: u64,
    /// Monotonic clock when the controller received the sample, ns (0 in lockstep simulation).
    pub received_ns: u64,
    /// Monotonic clock when the controller sent this command, ns (0 in lockstep simulation).
    pub sent_ns: u64,
    /// Time the control laws took, ns (0 in lockstep simulation).
    pub compute_ns: u64,
    /// Samples the controller never received (sequence gaps), cumulative.
    pub rx_gaps: u64,
    /// Samples the controller received twice, cumulative.
    pub rx_duplicates: u64,
    /// Samples the controller skipped because a newer one was already waiting, cumulative.
    pub rx_stale: u64,
    /// Per axis, in wire order.
    pub axes: [AxisCommand; AXES],
    /// CRC-32 of every other field ([`CommandMsg::seal`]).
    pub crc: u32,
    /// Padding, always 0.
    pub reserved: u32,
    /// The run's keyed MAC of every field but this one ([`LinkKey::sign_command`]): over
    /// iceoryx2 the plant applies no command without it (a command not from the run's
    /// controller is refused and counted).
    pub mac: [u8; MAC_LEN],
}

impl CommandMsg {
    fn fields(&self, c: &mut impl FieldSink) {
        c.u64(self.seq)
            .u64(self.received_ns)
            .u64(self.sent_ns)
            .u64(self.compute_ns)
            .u64(self.rx_gaps)
            .u64(self.rx_duplicates)
            .u64(self.rx_stale);
        for a in &self.axes {
            c.f64(a.u);
        }
        c.u32(self.reserved);
    }

    /// The CRC-32 of every field but `crc` and `mac`.
    pub fn field_crc(&self) -> u32 {
        let mut c = FieldCrc::new();
        self.fields(&mut c);
        c.finish()
    }

    /// Sets `crc`: call last, after every other field is final.
    pub fn seal(&mut self) {
        self.crc = self.field_crc();
    }

    /// The CRC matches: nothing changed since [`CommandMsg::seal`].
    pub fn is_intact(&self) -> bool {
        self.crc == self.field_crc()
    }

    /// The per-axis demands as an array.
    pub fn u(&self) -> [f64; AXES] {
        [self.axes[0].u, self.axes[1].u, self.axes[2].u]
    }
}

/// The plant's true state of one axis at `t_k` and what its sensors read (for the record):
/// the plant's own [`AxisSample`], and whether the axis exists on this plant.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisTruth {
    pub sample: AxisSample,
    /// 1 when the axis exists on this plant, 0 otherwise (then `sample` is all zeros).
    pub present: u32,
}

// SAFETY: `repr(C)` plain data with no pointers (`AxisSample` is `repr(C)` floats and
// integers), the same layout in every process of the build; what the derive would write,
// which cannot see into `AxisSample` (it is defined in the `axis` crate, without iceoryx2).
unsafe impl ZeroCopySend for AxisTruth {}

/// What the hand-written `ZeroCopySend` impls rely on, checked by the compiler: plain `Copy`
/// data that borrows nothing (a `String` or a reference in these records fails to build).
const _: () = {
    const fn plain<T: Copy + 'static>() {}
    plain::<AxisTruth>();
    plain::<AxisTelemetry>();
};

impl AxisTruth {
    /// The truth of one axis: `None` is an absent axis.
    pub fn of(sample: Option<AxisSample>) -> Self {
        match sample {
            Some(sample) => Self { sample, present: 1 },
            None => Self::default(),
        }
    }

    /// The inverse of [`AxisTruth::of`]: `None` for an absent axis.
    pub fn sample(&self) -> Option<AxisSample> {
        (self.present == 1).then_some(self.sample)
    }
}

/// The plant emulator's record of period k, published after the period's command wait.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct TruthMsg {
    /// The sample index k.
    pub seq: u64,
    /// Plant time `t_k`, ns.
    pub plant_time_ns: u64,
    /// Planned start of the period on the monotonic clock, ns (0 in lockstep).
    pub planned_ns: u64,
    /// When the plant woke for the period, ns.
    pub wake_ns: u64,
    /// When sample k was sent, ns.
    pub sample_sent_ns: u64,
    /// The command deadline of the period, ns (0 in lockstep).
    pub deadline_ns: u64,
    /// When command k arrived, ns (0 when it missed its deadline).
    pub command_rx_ns: u64,
    /// Sequence number of the command applied over the period (held one on a miss).
    pub command_seq: u64,
    /// The demands applied over `[t_k, t_k + Ts)` (0 in the safe state), as the drives were
    /// given them: after the actuator faults (a torque loss, a lower saturation).
    pub applied_u: [f64; AXES],
    /// Bits of `TruthMsg::FLAG_*`.
    pub flags: u32,
    /// Bit i: the scenario's fault i was active over the period (the first 32 faults).
    pub faults_active: u32,
    /// Cumulative counters at the end of the period.
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    /// Periods in a row without their command: misses, and overrun periods left unanswered.
    pub consecutive_misses: u64,
    pub safe_state_entries: u64,
    /// Commands the plant dropped because their CRC did not match, cumulative.
    pub rejected_commands: u64,
    /// Times the plant left its safe state (re-armed by on-time commands), cumulative.
    pub safe_state_exits: u64,
    /// What the injected link faults did in this period: bits of `LINK_*` in the `faults`
    /// crate (sample dropped, duplicated, ...).
    pub link_events: u64,
    /// How many times each of those happened in this period: byte b counts the event of
    /// bit b (saturating at 255), so that two commands corrupted in one period count two.
    pub link_event_counts: u64,
    pub axes: [AxisTruth; AXES],
    /// The plant thread's cumulative run-queue wait (runnable, not running), ns, read after
    /// the period's command wait, when [`TruthMsg::FLAG_SCHED_WAIT`] says it was measured.
    pub sched_wait_total_ns: u64,
    /// Commands the plant's link refused because their keyed MAC was not the run's (not from
    /// the run's controller: [`LinkKey`]), cumulative; never applied.
    pub forged_commands: u64,
    /// The plant's spin before its periods' starts (its early wake), cumulative, ns.
    pub wake_spin_total_ns: u64,
}

impl TruthMsg {
    /// A period's record made from the drive's feedback on the bus, for a run with no plant
    /// emulator (`n` periods): the "true" state is what the drive's sensors say (the report
    /// says so).
    pub fn from_drive_sample(s: &SampleMsg, n: u64) -> TruthMsg {
        let mut t = TruthMsg {
            seq: s.seq,
            plant_time_ns: s.plant_time_ns,
            command_seq: s.seq,
            flags: if s.seq + 1 >= n {
                TruthMsg::FLAG_LAST
            } else {
                0
            },
            ..TruthMsg::default()
        };
        for (out, a) in t.axes.iter_mut().zip(s.axes.iter()) {
            if a.present == 1 {
                *out = AxisTruth::of(Some(AxisSample {
                    angle_rad: a.angle_rad,
                    rate_rad_s: a.rate_rad_s,
                    current_a: 0.0,
                    measured_angle_rad: a.angle_rad,
                    measured_rate_rad_s: a.rate_rad_s,
                    encoder_counts: a.encoder_counts,
                    gyro_lsb: a.gyro_lsb,
                    status: a.status,
                }));
            }
        }
        t
    }

    /// Command k did not arrive by its deadline: the previous command was held.
    pub const FLAG_MISS: u32 = 1 << 0;
    /// The plant woke after the whole period had passed (the harness was late, not the
    /// controller): it catches up, sending the sample at once and waiting for its command a
    /// deadline's budget after the send while the controller was heard from within the
    /// watchdog's count of periods. Never also a miss (`FLAG_MISS`, `deadline_misses`); left
    /// unanswered it still counts in `consecutive_misses`, which the watchdog reads.
    pub const FLAG_OVERRUN: u32 = 1 << 1;
    /// The plant was in its safe state (zero torque) over the period.
    pub const FLAG_SAFE_STATE: u32 = 1 << 2;
    /// The last record of the run.
    pub const FLAG_LAST: u32 = 1 << 3;
    /// The run was stopped early.
    pub const FLAG_ABORT: u32 = 1 << 4;
    /// `sched_wait_total_ns` was measured (`/proc/self/task/TID/schedstat`).
    pub const FLAG_SCHED_WAIT: u32 = 1 << 5;
    /// Early wake: the plant's spin was interrupted across the period's start for at least as
    /// long as its wake-up lateness (the thread did not run: an interrupt, a preemption, the
    /// hypervisor's), so the lateness is the machine's (`rt::SpinWake::final_gap_ns`).
    pub const FLAG_WAKE_STALLED: u32 = 1 << 6;
    /// Early wake: the plant's timer woke it after the period's start, later than the lead.
    pub const FLAG_WAKE_OVERSLEPT: u32 = 1 << 7;

    /// The wake flags of a period whose early wake did `w` and woke `lateness_ns` late: a
    /// stall counts when the period was late by 1 us or more (a clock read of the spin takes
    /// tens of ns) and the spin's gap across the start was at least that lateness.
    pub fn wake_flags(w: &rt::SpinWake, lateness_ns: u64) -> u32 {
        let mut flags = 0;
        if w.overslept {
            flags |= Self::FLAG_WAKE_OVERSLEPT;
        }
        if lateness_ns >= 1_000 && w.final_gap_ns >= lateness_ns {
            flags |= Self::FLAG_WAKE_STALLED;
        }
        flags
    }
}

/// A control law's reference and internal terms of one axis at one sample: the law's own
/// [`RefSample`] and [`LawTerms`] (the `axis` crate's), as it produced them.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisTelemetry {
    pub reference: RefSample,
    /// The command u_k, drive units.
    pub u: f64,
    pub terms: LawTerms,
    /// 1 when the axis has a law.
    pub present: u64,
}

// SAFETY: `repr(C)` plain data with no pointers (`RefSample` and `LawTerms` are `repr(C)`
// floats), the same layout in every process of the build; the derive cannot see into the
// `axis` crate's types.
unsafe impl ZeroCopySend for AxisTelemetry {}

/// The controller's record of one step, published after the command. It repeats the
/// command's timestamps and counters, so the bridge gets them whatever link carried the
/// command (a CAN frame has no room for them).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct TelemetryMsg {
    /// Echo of the sample's `seq`.
    pub seq: u64,
    /// As in the command: receive, send and compute times, ns.
    pub received_ns: u64,
    pub sent_ns: u64,
    pub compute_ns: u64,
    /// As in the command: the controller's cumulative receive counters.
    pub rx_gaps: u64,
    pub rx_duplicates: u64,
    pub rx_stale: u64,
    /// As the cycle master (the bench, no plant): cycles whose feedback missed its deadline.
    pub cycle_misses: u64,
    /// Samples the controller dropped because their CRC did not match, cumulative.
    pub rx_corrupt: u64,
    pub axes: [AxisTelemetry; AXES],
    /// Who held the CPU (`rt::sched`), what [`TelemetryMsg::EVIDENCE_CPU`] and
    /// [`TelemetryMsg::EVIDENCE_SCHED`] in `evidence` say was measured: this step's thread CPU
    /// time, ns; the cumulative wall and thread CPU time of every step so far, ns (so a lost
    /// record costs nothing: the next one's totals cover it); the controller thread's
    /// cumulative run-queue wait (runnable, not running), ns, read after the step.
    pub compute_cpu_ns: u64,
    pub step_wall_total_ns: u64,
    pub step_cpu_total_ns: u64,
    pub sched_wait_total_ns: u64,
    pub evidence: u64,
    /// Samples the controller's link refused because their keyed MAC was not the run's (not
    /// from the run's plant: [`LinkKey`]), cumulative; never stepped on.
    pub rx_forged: u64,
    /// The controller's early wake: its polling for samples so far, ns.
    pub wake_spin_total_ns: u64,
}

impl TelemetryMsg {
    /// `compute_cpu_ns` and `step_cpu_total_ns` were measured (`CLOCK_THREAD_CPUTIME_ID`).
    pub const EVIDENCE_CPU: u64 = 1 << 0;
    /// `sched_wait_total_ns` was measured (`/proc/self/task/TID/schedstat`).
    pub const EVIDENCE_SCHED: u64 = 1 << 1;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The staged CRC is the CRC-32/ISO-HDLC of the fields' bytes in order, however they are
    /// cut: against the byte-wise table over the whole concatenation, and the check value.
    #[test]
    fn the_staged_field_crc_is_the_crc_32_of_the_concatenated_fields() {
        struct Collect(Vec<u8>);
        impl FieldSink for Collect {
            fn bytes(&mut self, b: &[u8]) {
                self.0.extend_from_slice(b);
            }
        }
        let plain = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
        let mut m = SampleMsg {
            seq: 7,
            plant_time_ns: 7_000_000,
            flags: SampleMsg::FLAG_LAST,
            ..SampleMsg::default()
        };
        m.axes[1].angle_rad = -0.25;
        m.axes[2].encoder_counts = -12345;
        let mut all = Collect(Vec::new());
        m.fields(&mut all);
        assert_eq!(m.field_crc(), plain.checksum(&all.0));
        let mut c = CommandMsg {
            seq: 9,
            ..CommandMsg::default()
        };
        c.axes[0].u = 3.5;
        let mut all = Collect(Vec::new());
        c.fields(&mut all);
        assert_eq!(c.field_crc(), plain.checksum(&all.0));
        // Runs longer than the stage, and across its end.
        let long: Vec<u8> = (0..1000u32).map(|i| (i * 31 % 251) as u8).collect();
        for cut in [1, 8, 159, 160, 161, 400] {
            let mut f = FieldCrc::new();
            for chunk in long.chunks(cut) {
                f.bytes(chunk);
            }
            assert_eq!(f.finish(), plain.checksum(&long), "chunks of {cut}");
        }
        let mut f = FieldCrc::new();
        f.bytes(b"123456789");
        assert_eq!(f.finish(), 0xCBF4_3926);
    }

    /// A wake is the machine's only when the spin's gap covers a lateness of 1 us or more; an
    /// oversleep is flagged whatever the lateness.
    #[test]
    fn a_wake_is_flagged_stalled_only_when_a_gap_of_the_spin_covers_its_lateness() {
        let w = |final_gap_ns, overslept| rt::SpinWake {
            spun_ns: 60_000,
            final_gap_ns,
            overslept,
        };
        assert_eq!(
            TruthMsg::wake_flags(&w(30_000, false), 25_000),
            TruthMsg::FLAG_WAKE_STALLED
        );
        assert_eq!(
            TruthMsg::wake_flags(&w(5_000, false), 25_000),
            0,
            "late after the spin"
        );
        assert_eq!(TruthMsg::wake_flags(&w(5_000, false), 100), 0, "on time");
        assert_eq!(
            TruthMsg::wake_flags(&w(0, true), 80_000),
            TruthMsg::FLAG_WAKE_OVERSLEPT
        );
        assert_eq!(TruthMsg::wake_flags(&rt::SpinWake::default(), 0), 0);
    }

    #[test]
    fn layouts_are_fixed_size_and_the_link_messages_padding_free() {
        // 8 + 8 + 8 + 8 + 4 + 4 bytes per axis.
        assert_eq!(std::mem::size_of::<AxisFeedback>(), 40);
        assert_eq!(std::mem::size_of::<SampleMsg>(), 24 + 3 * 40 + 8 + MAC_LEN);
        assert_eq!(std::mem::size_of::<CommandMsg>(), 56 + 3 * 8 + 8 + MAC_LEN);
        // The plant's sample and the law's terms carried whole: 5 + 2 words and a status
        // word (padded), then the presence (padded: 8 bytes of padding in all, never read as
        // a value; no CRC or MAC covers the truth record); the reference, u, 11 terms and the
        // presence (no padding).
        assert_eq!(std::mem::size_of::<AxisTruth>(), 64 + 8);
        assert_eq!(std::mem::size_of::<AxisTelemetry>(), 16 * 8);
    }

    #[test]
    fn a_sealed_message_is_intact_and_any_bit_flip_is_caught() {
        let mut s = SampleMsg {
            seq: 7,
            plant_time_ns: 7_000_000,
            ..SampleMsg::default()
        };
        s.axes[1].angle_rad = 0.25;
        s.axes[1].present = 1;
        s.seal();
        assert!(s.is_intact());
        for bit in 0..64 {
            let mut c = s;
            c.axes[1].angle_rad = f64::from_bits(c.axes[1].angle_rad.to_bits() ^ (1 << bit));
            assert!(!c.is_intact(), "bit {bit}");
            let mut c = s;
            c.seq ^= 1 << bit;
            assert!(!c.is_intact(), "seq bit {bit}");
        }
        let mut c = CommandMsg {
            seq: 3,
            ..CommandMsg::default()
        };
        c.axes[0].u = -1.5;
        c.seal();
        assert!(c.is_intact());
        c.axes[0].u = -1.5000000000000002;
        assert!(!c.is_intact());
    }

    #[test]
    fn the_mac_is_the_keys_and_catches_any_change_a_resealed_crc_does_not() {
        let key = LinkKey::random().unwrap();
        assert_eq!(LinkKey::from_hex(&key.to_hex()).unwrap(), key);
        assert_eq!(
            format!("{key:?}"),
            "LinkKey(..)",
            "a key must not leak into logs"
        );
        for bad in ["", "00", &"g".repeat(64), &"0".repeat(63), &"é".repeat(32)] {
            let e = LinkKey::from_hex(bad).unwrap_err();
            assert!(e.contains("64 hex digits"), "{e}");
        }
        let mut c = CommandMsg {
            seq: 11,
            ..CommandMsg::default()
        };
        c.axes[2].u = 0.75;
        c.seal();
        key.sign_command(&mut c);
        assert!(key.verify_command(&c));
        assert_ne!(c.mac, [0; MAC_LEN]);
        // Another key's MAC, and no MAC at all, are refused.
        let other = LinkKey::random().unwrap();
        assert!(!other.verify_command(&c));
        let mut unsigned = c;
        unsigned.mac = [0; MAC_LEN];
        assert!(!key.verify_command(&unsigned));
        // A changed command with a correct CRC (anyone can compute one) is refused.
        let mut forged = c;
        forged.axes[2].u = 28.0;
        forged.seal();
        assert!(forged.is_intact());
        assert!(!key.verify_command(&forged));
        let mut s = SampleMsg {
            seq: 11,
            ..SampleMsg::default()
        };
        s.seal();
        key.sign_sample(&mut s);
        assert!(key.verify_sample(&s));
        for bit in 0..64 {
            let mut f = s;
            f.plant_time_ns ^= 1 << bit;
            f.seal();
            assert!(!key.verify_sample(&f), "bit {bit}");
        }
    }
}
