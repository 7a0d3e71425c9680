//! Encoding and decoding of the frame set (layouts in `docs/protocol.md`).
//!
//! * [`encode_sample`] turns a [`SampleMsg`] into SYNC + feedback frames, [`SampleAssembler`]
//!   turns received frames back into [`SampleMsg`]s, one per cycle.
//! * [`encode_command`] turns a [`CommandMsg`] into the command frame, [`CommandDecoder`]
//!   checks and decodes it.
//!
//! E2E protection (after AUTOSAR E2E profile 11, "both" Data ID mode): byte 0 of every
//! feedback and command frame is a CRC-8 SAE J1850 over the 2-byte Data ID (the CAN ID,
//! little-endian) followed by payload bytes 1..len; the low nibble of byte 1 is an alive
//! counter 0..14 per frame ID. The SYNC frame carries the 8-bit cycle counter only.
//!
//! Nothing here allocates: a cycle's frames fit in a [`FrameSet`].

use crc::{Crc, CRC_8_SAE_J1850};
use serde::Serialize;

use super::{
    CanError, Frame, Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID,
};
use crate::wire::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg, AXES};

/// Encoder resolution fixed by the protocol: 360 / 2^19 deg per count.
pub const ENCODER_RESOLUTION_DEG: f64 = 360.0 / 524_288.0;
/// Gyro resolution fixed by the protocol: 100 / 2^22 deg/s per LSB.
pub const GYRO_RESOLUTION_DPS: f64 = 100.0 / 4_194_304.0;
/// Encoder count, rad: computed as the plant computes its `q_rad` (`resolution_deg.to_radians()`),
/// so `counts as f64 * Q_ENC_RAD` is bit-identical to the plant's measured angle.
pub const Q_ENC_RAD: f64 = ENCODER_RESOLUTION_DEG.to_radians();
/// Gyro LSB, rad/s (`resolution_dps.to_radians()`, as the plant).
pub const Q_GYRO_RAD: f64 = GYRO_RESOLUTION_DPS.to_radians();
/// Classic command demand LSB, drive units (volts for a voltage drive).
pub const DEMAND_LSB: f64 = 0.01;
/// CAN FD command demand LSB, drive units.
pub const FD_DEMAND_LSB: f64 = 1e-5;
/// Largest classic demand magnitude, raw (symmetric range +/-327.67).
pub const DEMAND_RAW_MAX: i16 = i16::MAX;
/// Largest CAN FD demand magnitude, raw (symmetric range +/-21474.83647).
pub const FD_DEMAND_RAW_MAX: i32 = i32::MAX;
/// Smallest and largest signed 24-bit values (the classic feedback fields).
pub const I24_MIN: i64 = -(1 << 23);
pub const I24_MAX: i64 = (1 << 23) - 1;
/// The alive counter runs 0..=14 and wraps to 0 (E2E profile 11; 15 is never sent).
pub const ALIVE_MODULUS: u8 = 15;
/// Payload length of the CAN FD feedback frame.
pub const FD_FEEDBACK_LEN: u8 = 32;
/// Payload length of the CAN FD command frame.
pub const FD_COMMAND_LEN: u8 = 16;

/// Status bits in the frames (the high nibble of byte 1, classic; the axis status byte, FD).
pub mod status_bits {
    /// `plant_emulator::status::AT_STOP`.
    pub const AT_STOP: u8 = 1 << 0;
    /// `plant_emulator::status::STUCK`.
    pub const STUCK: u8 = 1 << 1;
    /// `plant_emulator::status::SATURATED`.
    pub const SATURATED: u8 = 1 << 2;
    /// `SampleMsg::FLAG_SAFE_STATE`, repeated in every feedback frame / axis.
    pub const SAFE_STATE: u8 = 1 << 3;
}

const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The E2E CRC of a frame: CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the
/// Data ID (the 11-bit CAN ID as 2 bytes, little-endian) then `payload[1..]` (byte 0 is
/// where the CRC goes).
pub fn e2e_crc(id: u32, payload: &[u8]) -> u8 {
    let mut d = CRC8.digest();
    d.update(&(id as u16).to_le_bytes());
    if payload.len() > 1 {
        d.update(&payload[1..]);
    }
    d.finalize()
}

/// Alive counters of the frames one side sends (each starts at 0).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TxCounters {
    /// Classic feedback frames of A, R, P.
    pub feedback: [u8; AXES],
    /// The CAN FD feedback frame.
    pub fd_feedback: u8,
    /// The command frame (either variant).
    pub command: u8,
}

/// Returns the counter to send and advances it (0..=14, wraps to 0).
fn bump(c: &mut u8) -> u8 {
    let v = *c % ALIVE_MODULUS;
    *c = (v + 1) % ALIVE_MODULUS;
    v
}

/// The frames of one cycle: a fixed-capacity list (at most SYNC + 3 feedback frames).
#[derive(Debug, Clone, Copy)]
pub struct FrameSet {
    frames: [Frame; 4],
    len: usize,
}

impl FrameSet {
    fn new() -> Self {
        Self {
            frames: [Frame::default(); 4],
            len: 0,
        }
    }

    fn push(&mut self, f: Frame) {
        self.frames[self.len] = f;
        self.len += 1;
    }

    /// The frames, in sending order (SYNC first).
    pub fn as_slice(&self) -> &[Frame] {
        &self.frames[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn iter(&self) -> std::slice::Iter<'_, Frame> {
        self.as_slice().iter()
    }
}

impl<'a> IntoIterator for &'a FrameSet {
    type Item = &'a Frame;
    type IntoIter = std::slice::Iter<'a, Frame>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

fn status_nibble(status: u32, safe: bool) -> u8 {
    (status & 0x7) as u8 | if safe { status_bits::SAFE_STATE } else { 0 }
}

fn i24_bytes(x: i64) -> [u8; 3] {
    let b = (x.clamp(I24_MIN, I24_MAX) as i32).to_le_bytes();
    [b[0], b[1], b[2]]
}

fn read_i24(b: &[u8]) -> i64 {
    let v = u32::from(b[0]) | u32::from(b[1]) << 8 | u32::from(b[2]) << 16;
    i64::from(((v << 8) as i32) >> 8)
}

fn clamp_i32(x: i64) -> i32 {
    x.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

fn read_i32(b: &[u8]) -> i32 {
    i32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

/// Byte offset of axis `i`'s 9-byte block in the CAN FD feedback frame.
pub const fn fd_axis_offset(i: usize) -> usize {
    2 + 9 * i
}

/// The frames of sample `s`: SYNC (counter `s.seq mod 256`), then the feedback frame of each
/// present axis (classic) or the one feedback frame of all axes (FD).
///
/// Values beyond a field's range saturate (classic: encoder counts and gyro LSB in signed
/// 24 bits, i.e. +/-16 turns and +/-200 deg/s; FD: signed 32 bits); [`check_sample_range`]
/// tells when that happens. Status bits beyond the three of the protocol are dropped.
/// `FLAG_SAFE_STATE` goes into every feedback frame; `FLAG_LAST` and `FLAG_ABORT` do not
/// travel on the bus (the harness ends a run out of band).
pub fn encode_sample(v: Variant, s: &SampleMsg, counters: &mut TxCounters) -> FrameSet {
    let mut set = FrameSet::new();
    set.push(Frame::new(SYNC_ID, &[(s.seq & 0xff) as u8], false));
    let safe = s.flags & SampleMsg::FLAG_SAFE_STATE != 0;
    match v {
        Variant::Classic => {
            for (i, a) in s.axes.iter().enumerate() {
                if a.present == 0 {
                    continue;
                }
                let id = FEEDBACK_IDS[i];
                let mut p = [0u8; 8];
                p[1] = bump(&mut counters.feedback[i]) | status_nibble(a.status, safe) << 4;
                p[2..5].copy_from_slice(&i24_bytes(a.encoder_counts));
                p[5..8].copy_from_slice(&i24_bytes(a.gyro_lsb));
                p[0] = e2e_crc(id, &p);
                set.push(Frame::new(id, &p, false));
            }
        }
        Variant::Fd => {
            let mut p = [0u8; FD_FEEDBACK_LEN as usize];
            let mut mask = 0u8;
            for (i, a) in s.axes.iter().enumerate() {
                if a.present == 0 {
                    continue;
                }
                mask |= 1 << i;
                let o = fd_axis_offset(i);
                p[o..o + 4].copy_from_slice(&clamp_i32(a.encoder_counts).to_le_bytes());
                p[o + 4..o + 8].copy_from_slice(&clamp_i32(a.gyro_lsb).to_le_bytes());
                p[o + 8] = status_nibble(a.status, safe);
            }
            p[1] = bump(&mut counters.fd_feedback) | mask << 4;
            p[0] = e2e_crc(FD_FEEDBACK_ID, &p);
            set.push(Frame::new(FD_FEEDBACK_ID, &p, true));
        }
    }
    set
}

/// Whether every present axis of `s` fits the variant's fields (else [`encode_sample`]
/// saturates it): `OutOfRange` names the feedback frame and the field.
pub fn check_sample_range(v: Variant, s: &SampleMsg) -> Result<(), CanError> {
    let (lo, hi) = match v {
        Variant::Classic => (I24_MIN, I24_MAX),
        Variant::Fd => (i64::from(i32::MIN), i64::from(i32::MAX)),
    };
    for (i, a) in s.axes.iter().enumerate() {
        if a.present == 0 {
            continue;
        }
        let id = match v {
            Variant::Classic => FEEDBACK_IDS[i],
            Variant::Fd => FD_FEEDBACK_ID,
        };
        for (field, value) in [
            ("encoder counts", a.encoder_counts),
            ("gyro LSB", a.gyro_lsb),
        ] {
            if !(lo..=hi).contains(&value) {
                return Err(CanError::OutOfRange { id, field, value });
            }
        }
    }
    Ok(())
}

/// What a receiver counted (cumulative).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RxStats {
    /// Samples (or commands) delivered.
    pub delivered: u64,
    /// Frames whose E2E CRC did not match (never used).
    pub crc_errors: u64,
    /// Alive-counter (or SYNC-counter) irregularities: jumps and repeats.
    pub counter_errors: u64,
    /// Frames shown missing by a counter gap (SYNC counter or an alive counter).
    pub lost_frames: u64,
    /// Cycles that delivered nothing: skipped SYNCs, incomplete cycles, cycles with a corrupted
    /// frame.
    pub lost_cycles: u64,
    /// Frames of a wrong length or with a value out of range (never used).
    pub format_errors: u64,
    /// Frames with an identifier not in the frame set (or of an axis not configured).
    pub unknown_frames: u64,
    /// Valid feedback frames with no open cycle for them (before the first SYNC, a second copy
    /// within a cycle, or after a lost SYNC): not used.
    pub orphan_frames: u64,
    /// Commands whose echo was not the expected cycle (stale or early): not used.
    pub echo_mismatches: u64,
}

/// Checks an alive counter against the last one of its ID. A jump (frames lost in between)
/// is counted and accepted; a repeated counter (the same data again) is refused.
fn check_alive(
    stats: &mut RxStats,
    last: &mut Option<u8>,
    id: u32,
    got: u8,
) -> Result<(), CanError> {
    if got >= ALIVE_MODULUS {
        stats.format_errors += 1;
        return Err(CanError::OutOfRange {
            id,
            field: "alive counter",
            value: i64::from(got),
        });
    }
    if let Some(prev) = *last {
        let expected = (prev + 1) % ALIVE_MODULUS;
        let delta = (got + ALIVE_MODULUS - prev) % ALIVE_MODULUS;
        if delta == 0 {
            stats.counter_errors += 1;
            return Err(CanError::Counter { id, expected, got });
        }
        if delta > 1 {
            stats.counter_errors += 1;
            stats.lost_frames += u64::from(delta - 1);
        }
    }
    *last = Some(got);
    Ok(())
}

#[derive(Debug, Clone, Copy)]
struct Cycle {
    k: u64,
    /// Frames received in the cycle (classic: per axis; FD: index 0 for the one frame).
    got: [bool; AXES],
    axes: [AxisFeedback; AXES],
    safe: bool,
    /// Delivered, or dropped because of a corrupted frame.
    done: bool,
}

/// Rebuilds the [`SampleMsg`] of each cycle from the received frames.
///
/// A SYNC opens cycle k; the feedback frames of the configured axes complete it and
/// [`push`](Self::push) returns the sample. Every frame's length, CRC and alive counter are
/// checked; a corrupted frame is never used and drops its cycle. A cycle still incomplete at
/// the next SYNC is lost. The counts are in [`stats`](Self::stats).
#[derive(Debug, Clone)]
pub struct SampleAssembler {
    variant: Variant,
    present: [bool; AXES],
    period_ns: u64,
    /// (k, counter) of the last SYNC.
    last_sync: Option<(u64, u8)>,
    alive: [Option<u8>; AXES],
    fd_alive: Option<u8>,
    cycle: Option<Cycle>,
    stats: RxStats,
}

impl SampleAssembler {
    /// `present`: which axes exist (A, R, P); `period_ns`: the cycle period, for
    /// `plant_time_ns = k * period_ns`.
    pub fn new(v: Variant, present: [bool; AXES], period_ns: u64) -> Self {
        Self {
            variant: v,
            present,
            period_ns,
            last_sync: None,
            alive: [None; AXES],
            fd_alive: None,
            cycle: None,
            stats: RxStats::default(),
        }
    }

    /// What was counted so far.
    pub fn stats(&self) -> RxStats {
        self.stats
    }

    /// The cycle index of the last SYNC.
    pub fn cycle(&self) -> Option<u64> {
        self.last_sync.map(|(k, _)| k)
    }

    fn present_mask(&self) -> u8 {
        (0..AXES)
            .filter(|&i| self.present[i])
            .fold(0, |m, i| m | 1 << i)
    }

    /// Drops the open cycle (a corrupted frame in it).
    fn poison(&mut self) {
        if let Some(c) = self.cycle.as_mut() {
            if !c.done {
                c.done = true;
                self.stats.lost_cycles += 1;
            }
        }
    }

    /// Takes one received frame. `Ok(Some(sample))` when it completes a cycle; `Ok(None)` when
    /// it is accepted (or belongs to the other direction: command frames); `Err` when it is
    /// not used.
    pub fn push(&mut self, f: &Frame) -> Result<Option<SampleMsg>, CanError> {
        match (self.variant, f.id) {
            (_, SYNC_ID) => self.on_sync(f),
            (Variant::Classic, id) if FEEDBACK_IDS.contains(&id) => {
                let i = FEEDBACK_IDS.iter().position(|&x| x == id).unwrap_or(0);
                self.on_classic(i, f)
            }
            (Variant::Fd, FD_FEEDBACK_ID) => self.on_fd(f),
            (_, COMMAND_ID | FD_COMMAND_ID) => Ok(None),
            (_, id) => {
                self.stats.unknown_frames += 1;
                Err(CanError::UnknownId { id })
            }
        }
    }

    fn on_sync(&mut self, f: &Frame) -> Result<Option<SampleMsg>, CanError> {
        if f.len != 1 {
            self.stats.format_errors += 1;
            return Err(CanError::Length {
                id: f.id,
                len: f.len,
                expected: 1,
            });
        }
        let c = f.data[0];
        let k = match self.last_sync {
            None => u64::from(c),
            Some((lk, lc)) => {
                let d = c.wrapping_sub(lc);
                if d == 0 {
                    // The same SYNC again: ignore it, the open cycle goes on.
                    self.stats.counter_errors += 1;
                    return Err(CanError::Counter {
                        id: SYNC_ID,
                        expected: lc.wrapping_add(1),
                        got: c,
                    });
                }
                if d > 1 {
                    self.stats.counter_errors += 1;
                    self.stats.lost_frames += u64::from(d - 1);
                    self.stats.lost_cycles += u64::from(d - 1);
                }
                lk + u64::from(d)
            }
        };
        if let Some(prev) = &self.cycle {
            if !prev.done {
                self.stats.lost_cycles += 1;
            }
        }
        self.last_sync = Some((k, c));
        self.cycle = Some(Cycle {
            k,
            got: [false; AXES],
            axes: [AxisFeedback::default(); AXES],
            safe: false,
            done: false,
        });
        if self.variant == Variant::Classic && !self.present.iter().any(|&p| p) {
            return Ok(self.complete());
        }
        Ok(None)
    }

    /// Length, CRC; on failure the open cycle is dropped.
    fn check_frame(&mut self, f: &Frame, expected_len: u8) -> Result<(), CanError> {
        if f.len != expected_len {
            self.stats.format_errors += 1;
            self.poison();
            return Err(CanError::Length {
                id: f.id,
                len: f.len,
                expected: expected_len,
            });
        }
        let p = f.payload();
        let computed = e2e_crc(f.id, p);
        if computed != p[0] {
            self.stats.crc_errors += 1;
            self.poison();
            return Err(CanError::Crc {
                id: f.id,
                computed,
                received: p[0],
            });
        }
        Ok(())
    }

    fn on_classic(&mut self, i: usize, f: &Frame) -> Result<Option<SampleMsg>, CanError> {
        let id = FEEDBACK_IDS[i];
        if !self.present[i] {
            self.stats.unknown_frames += 1;
            return Err(CanError::UnknownId { id });
        }
        self.check_frame(f, 8)?;
        let p = f.payload();
        if let Err(e) = check_alive(&mut self.stats, &mut self.alive[i], id, p[1] & 0xf) {
            if matches!(e, CanError::OutOfRange { .. }) {
                self.poison();
            }
            return Err(e);
        }
        let status = p[1] >> 4;
        let counts = read_i24(&p[2..5]);
        let lsb = read_i24(&p[5..8]);
        let Some(c) = self.cycle.as_mut() else {
            self.stats.orphan_frames += 1;
            return Ok(None);
        };
        if c.got[i] {
            self.stats.orphan_frames += 1;
            return Ok(None);
        }
        c.got[i] = true;
        if c.done {
            return Ok(None);
        }
        c.axes[i] = axis(counts, lsb, status);
        c.safe |= status & status_bits::SAFE_STATE != 0;
        if (0..AXES).all(|j| !self.present[j] || c.got[j]) {
            return Ok(self.complete());
        }
        Ok(None)
    }

    fn on_fd(&mut self, f: &Frame) -> Result<Option<SampleMsg>, CanError> {
        let id = FD_FEEDBACK_ID;
        self.check_frame(f, FD_FEEDBACK_LEN)?;
        let p = f.payload();
        if let Err(e) = check_alive(&mut self.stats, &mut self.fd_alive, id, p[1] & 0xf) {
            if matches!(e, CanError::OutOfRange { .. }) {
                self.poison();
            }
            return Err(e);
        }
        let mask = p[1] >> 4;
        if mask != self.present_mask() {
            self.stats.format_errors += 1;
            self.poison();
            return Err(CanError::OutOfRange {
                id,
                field: "present mask",
                value: i64::from(mask),
            });
        }
        let mut axes = [AxisFeedback::default(); AXES];
        let mut safe = false;
        for (i, a) in axes.iter_mut().enumerate() {
            if !self.present[i] {
                continue;
            }
            let o = fd_axis_offset(i);
            let status = p[o + 8];
            *a = axis(
                i64::from(read_i32(&p[o..o + 4])),
                i64::from(read_i32(&p[o + 4..o + 8])),
                status,
            );
            safe |= status & status_bits::SAFE_STATE != 0;
        }
        let Some(c) = self.cycle.as_mut() else {
            self.stats.orphan_frames += 1;
            return Ok(None);
        };
        if c.got[0] {
            self.stats.orphan_frames += 1;
            return Ok(None);
        }
        c.got[0] = true;
        if c.done {
            return Ok(None);
        }
        c.axes = axes;
        c.safe = safe;
        Ok(self.complete())
    }

    /// Delivers the open cycle.
    fn complete(&mut self) -> Option<SampleMsg> {
        let c = self.cycle.as_mut()?;
        c.done = true;
        self.stats.delivered += 1;
        let mut s = SampleMsg {
            seq: c.k,
            plant_time_ns: c.k.wrapping_mul(self.period_ns),
            sent_ns: 0,
            axes: c.axes,
            flags: if c.safe {
                SampleMsg::FLAG_SAFE_STATE
            } else {
                0
            },
            crc: 0,
        };
        // The frames' E2E CRCs checked the transfer: seal what they delivered.
        s.seal();
        Some(s)
    }
}

fn axis(counts: i64, lsb: i64, status: u8) -> AxisFeedback {
    AxisFeedback {
        angle_rad: counts as f64 * Q_ENC_RAD,
        rate_rad_s: lsb as f64 * Q_GYRO_RAD,
        encoder_counts: counts,
        gyro_lsb: lsb,
        status: u32::from(status & 0x7),
        present: 1,
    }
}

/// The classic raw demand: `round(u / 0.01)` (half away from zero), clamped to +/-32767;
/// NaN sends 0.
pub fn demand_raw(u: f64) -> i16 {
    if u.is_nan() {
        return 0;
    }
    let m = f64::from(DEMAND_RAW_MAX);
    (u / DEMAND_LSB).round().clamp(-m, m) as i16
}

/// The CAN FD raw demand: `round(u / 1e-5)`, clamped to +/-(2^31 - 1); NaN sends 0.
pub fn fd_demand_raw(u: f64) -> i32 {
    if u.is_nan() {
        return 0;
    }
    let m = f64::from(FD_DEMAND_RAW_MAX);
    (u / FD_DEMAND_LSB).round().clamp(-m, m) as i32
}

/// The command frame of `c`: echo = `c.seq mod 16`, the demands scaled and saturated.
pub fn encode_command(v: Variant, c: &CommandMsg, counters: &mut TxCounters) -> Frame {
    let echo = ((c.seq % 16) as u8) << 4;
    match v {
        Variant::Classic => {
            let mut p = [0u8; 8];
            p[1] = bump(&mut counters.command) | echo;
            for (i, a) in c.axes.iter().enumerate() {
                p[2 + 2 * i..4 + 2 * i].copy_from_slice(&demand_raw(a.u).to_le_bytes());
            }
            p[0] = e2e_crc(COMMAND_ID, &p);
            Frame::new(COMMAND_ID, &p, false)
        }
        Variant::Fd => {
            let mut p = [0u8; FD_COMMAND_LEN as usize];
            p[1] = bump(&mut counters.command) | echo;
            for (i, a) in c.axes.iter().enumerate() {
                p[2 + 4 * i..6 + 4 * i].copy_from_slice(&fd_demand_raw(a.u).to_le_bytes());
            }
            p[0] = e2e_crc(FD_COMMAND_ID, &p);
            Frame::new(FD_COMMAND_ID, &p, true)
        }
    }
}

fn decode_demands(v: Variant, p: &[u8]) -> [AxisCommand; AXES] {
    let mut axes = [AxisCommand::default(); AXES];
    for (i, a) in axes.iter_mut().enumerate() {
        a.u = match v {
            Variant::Classic => {
                f64::from(i16::from_le_bytes([p[2 + 2 * i], p[3 + 2 * i]])) * DEMAND_LSB
            }
            Variant::Fd => f64::from(read_i32(&p[2 + 4 * i..])) * FD_DEMAND_LSB,
        };
    }
    axes
}

/// The command as the plant receives it: `c` with each `u` replaced by decode(encode(u)).
pub fn quantize_command(v: Variant, c: &CommandMsg) -> CommandMsg {
    let mut q = *c;
    for a in &mut q.axes {
        a.u = match v {
            Variant::Classic => f64::from(demand_raw(a.u)) * DEMAND_LSB,
            Variant::Fd => f64::from(fd_demand_raw(a.u)) * FD_DEMAND_LSB,
        };
    }
    q.seal();
    q
}

/// Checks and decodes command frames (the plant's side).
#[derive(Debug, Clone)]
pub struct CommandDecoder {
    variant: Variant,
    alive: Option<u8>,
    stats: RxStats,
}

impl CommandDecoder {
    pub fn new(v: Variant) -> Self {
        Self {
            variant: v,
            alive: None,
            stats: RxStats::default(),
        }
    }

    /// What was counted so far (`echo_mismatches`: stale or early commands).
    pub fn stats(&self) -> RxStats {
        self.stats
    }

    /// Takes one received frame while the plant waits for the answer to cycle
    /// `expected_seq`. `Ok(Some(cmd))` with `cmd.seq = expected_seq` and the decoded demands
    /// (the timing fields 0); `Ok(None)` for SYNC and feedback frames (the other direction);
    /// `Err` when the frame is not used: wrong length, CRC, repeated or out-of-range alive
    /// counter, or an echo other than `expected_seq mod 16`.
    pub fn push(&mut self, f: &Frame, expected_seq: u64) -> Result<Option<CommandMsg>, CanError> {
        let (id, len) = match self.variant {
            Variant::Classic => (COMMAND_ID, 8),
            Variant::Fd => (FD_COMMAND_ID, FD_COMMAND_LEN),
        };
        if f.id != id {
            if f.id == SYNC_ID || f.id == FD_FEEDBACK_ID || FEEDBACK_IDS.contains(&f.id) {
                return Ok(None);
            }
            self.stats.unknown_frames += 1;
            return Err(CanError::UnknownId { id: f.id });
        }
        if f.len != len {
            self.stats.format_errors += 1;
            return Err(CanError::Length {
                id,
                len: f.len,
                expected: len,
            });
        }
        let p = f.payload();
        let computed = e2e_crc(id, p);
        if computed != p[0] {
            self.stats.crc_errors += 1;
            return Err(CanError::Crc {
                id,
                computed,
                received: p[0],
            });
        }
        check_alive(&mut self.stats, &mut self.alive, id, p[1] & 0xf)?;
        let echo = p[1] >> 4;
        let expected = (expected_seq % 16) as u8;
        if echo != expected {
            self.stats.echo_mismatches += 1;
            return Err(CanError::Echo {
                id,
                expected,
                got: echo,
            });
        }
        self.stats.delivered += 1;
        let mut c = CommandMsg {
            seq: expected_seq,
            axes: decode_demands(self.variant, p),
            ..CommandMsg::default()
        };
        // The frame's E2E CRC checked the transfer: seal what it delivered.
        c.seal();
        Ok(Some(c))
    }
}

/// Checks that the plant's sensors use the protocol's fixed scaling: the frames carry raw
/// counts and LSB, and the receiver rebuilds the angle and rate with [`Q_ENC_RAD`] and
/// [`Q_GYRO_RAD`], so any other resolution would be misread.
pub fn check_sample_scaling(
    encoder_resolution_deg: f64,
    gyro_resolution_dps: f64,
) -> Result<(), String> {
    let mut errs = Vec::new();
    if encoder_resolution_deg != ENCODER_RESOLUTION_DEG {
        errs.push(format!(
            "the encoder resolution is {encoder_resolution_deg} deg, but the CAN protocol carries \
             encoder counts of 360/2^19 deg = {ENCODER_RESOLUTION_DEG} deg (19 bits per turn, \
             signed 24-bit field: +/-16 turns): set sensors.encoder.resolution_deg to \
             {ENCODER_RESOLUTION_DEG}"
        ));
    }
    if gyro_resolution_dps != GYRO_RESOLUTION_DPS {
        errs.push(format!(
            "the gyro resolution is {gyro_resolution_dps} deg/s, but the CAN protocol carries \
             gyro LSB of 100/2^22 deg/s = {GYRO_RESOLUTION_DPS} deg/s (signed 24-bit field: \
             +/-200 deg/s): set sensors.gyro.resolution_dps to {GYRO_RESOLUTION_DPS}"
        ));
    }
    if errs.is_empty() {
        Ok(())
    } else {
        Err(errs.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(seq: u64, enc: [i64; 3], gyro: [i64; 3], status: [u32; 3], flags: u32) -> SampleMsg {
        let mut s = SampleMsg {
            seq,
            flags,
            ..SampleMsg::default()
        };
        for i in 0..AXES {
            s.axes[i] = AxisFeedback {
                angle_rad: Q_ENC_RAD * enc[i] as f64,
                rate_rad_s: Q_GYRO_RAD * gyro[i] as f64,
                encoder_counts: enc[i],
                gyro_lsb: gyro[i],
                status: status[i],
                present: 1,
            };
        }
        s
    }

    fn command(seq: u64, u: [f64; 3]) -> CommandMsg {
        CommandMsg {
            seq,
            axes: u.map(|u| AxisCommand { u }),
            ..CommandMsg::default()
        }
    }

    const VARIANTS: [Variant; 2] = [Variant::Classic, Variant::Fd];

    /// Sends `s` through encode and an assembler; returns the one sample.
    fn roundtrip(v: Variant, s: &SampleMsg) -> SampleMsg {
        let mut tx = TxCounters::default();
        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000);
        let set = encode_sample(v, s, &mut tx);
        let mut out = None;
        for f in &set {
            if let Some(m) = rx.push(f).unwrap() {
                assert!(out.is_none());
                out = Some(m);
            }
        }
        out.expect("a sample")
    }

    #[test]
    fn crc_parameters_are_sae_j1850() {
        // The catalogue's check value of CRC-8/SAE-J1850 over "123456789".
        assert_eq!(CRC8.checksum(b"123456789"), 0x4b);
        assert_eq!(CRC_8_SAE_J1850.poly, 0x1d);
        assert_eq!(CRC_8_SAE_J1850.init, 0xff);
        assert_eq!(CRC_8_SAE_J1850.xorout, 0xff);
        const { assert!(!CRC_8_SAE_J1850.refin && !CRC_8_SAE_J1850.refout) };
    }

    #[test]
    fn scaling_constants_match_the_plant() {
        let q_deg: f64 = 360.0 / 2f64.powi(19);
        assert_eq!(Q_ENC_RAD, q_deg.to_radians());
        let qw: f64 = 100.0 / 2f64.powi(22);
        assert_eq!(Q_GYRO_RAD, qw.to_radians());
        assert!(check_sample_scaling(q_deg, qw).is_ok());
        let e = check_sample_scaling(0.001, qw).unwrap_err();
        assert!(e.contains("encoder"), "{e}");
        assert!((I24_MAX as f64 * GYRO_RESOLUTION_DPS - 200.0).abs() < 1e-4);
    }

    #[test]
    fn classic_layout() {
        let s = sample(
            0x1234,
            [-2, 0x0a0b0c, 0],
            [1, -1, 0],
            [1, 2, 4],
            SampleMsg::FLAG_SAFE_STATE,
        );
        let mut tx = TxCounters::default();
        let set = encode_sample(Variant::Classic, &s, &mut tx);
        assert_eq!(set.len(), 4);
        let f = set.as_slice();
        assert_eq!((f[0].id, f[0].payload()), (0x080, &[0x34u8][..]));
        assert_eq!(f[1].id, 0x181);
        assert_eq!(f[1].len, 8);
        assert_eq!(f[1].payload()[1], 0x90); // counter 0, status at-stop + safe
        assert_eq!(&f[1].payload()[2..8], &[0xfe, 0xff, 0xff, 0x01, 0x00, 0x00]);
        assert_eq!(f[2].payload()[1], 0xa0);
        assert_eq!(&f[2].payload()[2..5], &[0x0c, 0x0b, 0x0a]);
        assert_eq!(f[3].payload()[1], 0xc0);
        // The CRC over the Data ID (LE) then bytes 1..8.
        let mut buf = vec![0x81, 0x01];
        buf.extend_from_slice(&f[1].payload()[1..]);
        assert_eq!(f[1].payload()[0], CRC8.checksum(&buf));
        let c = encode_command(
            Variant::Classic,
            &command(0x13, [1.0, -0.005, 400.0]),
            &mut tx,
        );
        assert_eq!(c.id, 0x201);
        assert_eq!(c.payload()[1], 0x30);
        assert_eq!(&c.payload()[2..8], &[100, 0, 0xff, 0xff, 0xff, 0x7f]);
    }

    #[test]
    fn fd_layout() {
        let mut s = sample(7, [5, -5, 9], [-3, 3, 8], [4, 0, 1], 0);
        s.axes[1].present = 0;
        let mut tx = TxCounters::default();
        let set = encode_sample(Variant::Fd, &s, &mut tx);
        assert_eq!(set.len(), 2);
        let f = set.as_slice()[1];
        assert_eq!((f.id, f.len, f.fd), (0x180, 32, true));
        assert_eq!(f.payload()[1], 0b0101_0000);
        assert_eq!(
            &f.payload()[2..11],
            &[5, 0, 0, 0, 0xfd, 0xff, 0xff, 0xff, 4]
        );
        assert_eq!(&f.payload()[11..20], &[0; 9]);
        assert_eq!(f.payload()[28], 1);
        let mut rx = SampleAssembler::new(Variant::Fd, [true, false, true], 1_000_000);
        assert_eq!(rx.push(&set.as_slice()[0]), Ok(None));
        let m = rx.push(&f).unwrap().unwrap();
        assert_eq!(m.seq, 7);
        assert_eq!(m.plant_time_ns, 7_000_000);
        assert_eq!(m.axes[1], AxisFeedback::default());
        assert_eq!(m.axes[2].encoder_counts, 9);
        let c = encode_command(Variant::Fd, &command(0x21, [1.0, -1e-5, 0.0]), &mut tx);
        assert_eq!((c.id, c.len, c.fd), (0x200, 16, true));
        assert_eq!(c.payload()[1], 0x10);
        assert_eq!(
            &c.payload()[2..10],
            &[0xa0, 0x86, 0x01, 0, 0xff, 0xff, 0xff, 0xff]
        );
    }

    #[test]
    fn sync_counter_reconstructs_k_and_counts_skips() {
        let mut tx = TxCounters::default();
        let mut rx = SampleAssembler::new(Variant::Classic, [true; 3], 1_000_000);
        let mut got = Vec::new();
        for k in (250..262).filter(|&k| k != 255 && k != 256 && k != 259) {
            let s = sample(k, [k as i64; 3], [0; 3], [0; 3], 0);
            for f in &encode_sample(Variant::Classic, &s, &mut tx) {
                if let Some(m) = rx.push(f).unwrap() {
                    got.push(m.seq);
                }
            }
        }
        assert_eq!(got, vec![250, 251, 252, 253, 254, 257, 258, 260, 261]);
        let st = rx.stats();
        assert_eq!(st.lost_cycles, 3);
        // Not sent at all here, so the alive counters advance without gaps.
        assert_eq!(st.lost_frames, 3);
        assert_eq!(st.counter_errors, 2);
        assert_eq!(st.crc_errors, 0);
    }

    #[test]
    fn a_lost_frame_loses_its_cycle_and_shows_in_the_alive_counter() {
        let mut tx = TxCounters::default();
        let mut rx = SampleAssembler::new(Variant::Classic, [true; 3], 1_000_000);
        let mut got = Vec::new();
        for k in 0..20u64 {
            let s = sample(k, [1; 3], [2; 3], [0; 3], 0);
            for (j, f) in encode_sample(Variant::Classic, &s, &mut tx)
                .iter()
                .enumerate()
            {
                if k == 5 && j == 2 {
                    continue; // drop R of cycle 5
                }
                if let Some(m) = rx.push(f).unwrap() {
                    got.push(m.seq);
                }
            }
        }
        assert_eq!(got.len(), 19);
        assert!(!got.contains(&5));
        let st = rx.stats();
        assert_eq!(
            (st.lost_cycles, st.lost_frames, st.counter_errors),
            (1, 1, 1)
        );
    }

    #[test]
    fn repeated_frames_are_refused() {
        let mut tx = TxCounters::default();
        let s = sample(3, [1; 3], [2; 3], [0; 3], 0);
        let set = encode_sample(Variant::Classic, &s, &mut tx);
        let mut rx = SampleAssembler::new(Variant::Classic, [true; 3], 1_000_000);
        let f = set.as_slice();
        assert_eq!(rx.push(&f[0]), Ok(None));
        assert_eq!(rx.push(&f[1]), Ok(None));
        assert!(matches!(
            rx.push(&f[1]),
            Err(CanError::Counter {
                id: 0x181,
                expected: 1,
                got: 0
            })
        ));
        assert!(matches!(
            rx.push(&f[0]),
            Err(CanError::Counter { id: 0x80, .. })
        ));
        assert_eq!(rx.push(&f[2]), Ok(None));
        assert!(rx.push(&f[3]).unwrap().is_some());
    }

    #[test]
    fn commands_check_echo_and_counter() {
        for v in VARIANTS {
            let mut tx = TxCounters::default();
            let mut rx = CommandDecoder::new(v);
            let f = encode_command(v, &command(17, [1.0, 2.0, 3.0]), &mut tx);
            let m = rx.push(&f, 17).unwrap().unwrap();
            assert_eq!(m.seq, 17);
            assert!((m.axes[2].u - 3.0).abs() < 1e-9);
            // A late answer to cycle 17 while the plant waits for 18.
            let f = encode_command(v, &command(17, [1.0, 2.0, 3.0]), &mut tx);
            assert!(matches!(
                rx.push(&f, 18),
                Err(CanError::Echo {
                    expected: 2,
                    got: 1,
                    ..
                })
            ));
            // The same frame again: refused by the counter.
            assert!(matches!(rx.push(&f, 17), Err(CanError::Counter { .. })));
            // Skip one counter value: counted, used.
            let _ = encode_command(v, &command(18, [0.0; 3]), &mut tx);
            let f = encode_command(v, &command(19, [0.0; 3]), &mut tx);
            assert!(rx.push(&f, 19).unwrap().is_some());
            let st = rx.stats();
            assert_eq!(
                (st.echo_mismatches, st.counter_errors, st.lost_frames),
                (1, 2, 1)
            );
            // SYNC and feedback pass by.
            assert_eq!(rx.push(&Frame::new(0x80, &[1], false), 19), Ok(None));
            assert!(matches!(
                rx.push(&Frame::new(0x7ff, &[1], false), 19),
                Err(CanError::UnknownId { id: 0x7ff })
            ));
        }
    }

    #[test]
    fn alive_counter_wraps_at_14() {
        let mut tx = TxCounters::default();
        let mut rx = CommandDecoder::new(Variant::Classic);
        for k in 0..40u64 {
            let f = encode_command(Variant::Classic, &command(k, [0.0; 3]), &mut tx);
            assert_eq!(u64::from(f.payload()[1] & 0xf), k % 15);
            rx.push(&f, k).unwrap().unwrap();
        }
        assert_eq!(rx.stats().counter_errors, 0);
    }

    #[test]
    fn demand_saturates_and_rounds_half_away() {
        assert_eq!(demand_raw(1000.0), 32767);
        assert_eq!(demand_raw(-1000.0), -32767);
        assert_eq!(demand_raw(f64::INFINITY), 32767);
        assert_eq!(demand_raw(f64::NAN), 0);
        assert_eq!(demand_raw(0.025), 3); // 2.5000000000000004 -> 3
        assert_eq!(demand_raw(-0.015), -2);
        assert_eq!(fd_demand_raw(1e9), i32::MAX);
        assert_eq!(fd_demand_raw(-1e9), -i32::MAX);
        let q = quantize_command(Variant::Classic, &command(1, [1.234, 500.0, -0.004]));
        assert_eq!(q.u(), [1.23, 327.67, -0.0]);
        assert_eq!(q.seq, 1);
    }

    #[test]
    fn out_of_range_samples_saturate() {
        let s = sample(1, [I24_MAX + 10, I24_MIN - 1, 0], [0; 3], [0; 3], 0);
        assert!(matches!(
            check_sample_range(Variant::Classic, &s),
            Err(CanError::OutOfRange { id: 0x181, .. })
        ));
        assert!(check_sample_range(Variant::Fd, &s).is_ok());
        let m = roundtrip(Variant::Classic, &s);
        assert_eq!(m.axes[0].encoder_counts, I24_MAX);
        assert_eq!(m.axes[1].encoder_counts, I24_MIN);
        assert_eq!(
            roundtrip(Variant::Fd, &s).axes[0].encoder_counts,
            I24_MAX + 10
        );
    }

    /// Every single-bit flip of every byte of each frame is caught by the CRC (or the length /
    /// SYNC checks), and the cycle delivers nothing.
    #[test]
    fn every_bit_flip_is_detected() {
        for v in VARIANTS {
            for seed in 0..3i64 {
                let s = sample(
                    40 + seed as u64,
                    [12345 * seed - 7, -99, I24_MAX],
                    [-4_000_000 + seed, 17, 0],
                    [1, 2, 4],
                    SampleMsg::FLAG_SAFE_STATE * (seed as u32 & 1),
                );
                let mut tx = TxCounters::default();
                let set = encode_sample(v, &s, &mut tx);
                for fi in 1..set.len() {
                    let f0 = set.as_slice()[fi];
                    for bit in 0..usize::from(f0.len) * 8 {
                        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000);
                        let mut f = f0;
                        f.data[bit / 8] ^= 1 << (bit % 8);
                        let mut delivered = false;
                        let mut crc_error = false;
                        for (j, g) in set.iter().enumerate() {
                            let g = if j == fi { &f } else { g };
                            match rx.push(g) {
                                Ok(Some(_)) => delivered = true,
                                Ok(None) => {}
                                Err(CanError::Crc { id, .. }) => {
                                    assert_eq!(id, f0.id);
                                    crc_error = true;
                                }
                                Err(e) => panic!("{v:?} frame {fi} bit {bit}: {e}"),
                            }
                        }
                        assert!(crc_error && !delivered, "{v:?} frame {fi} bit {bit}");
                        assert_eq!(rx.stats().crc_errors, 1);
                        assert_eq!(rx.stats().lost_cycles, 1);
                    }
                }
                // The command frame.
                let c0 = encode_command(v, &command(9, [1.5, -2.25, 300.0]), &mut tx);
                for bit in 0..usize::from(c0.len) * 8 {
                    let mut c = c0;
                    c.data[bit / 8] ^= 1 << (bit % 8);
                    let mut rx = CommandDecoder::new(v);
                    assert!(
                        matches!(rx.push(&c, 9), Err(CanError::Crc { .. })),
                        "{v:?} command bit {bit}"
                    );
                }
            }
        }
    }

    #[test]
    fn corrupted_sync_counter_changes_k_but_not_data() {
        // SYNC has no CRC (CANopen SYNC): a corrupted counter shows as a jump, counted.
        let mut tx = TxCounters::default();
        let mut rx = SampleAssembler::new(Variant::Classic, [true; 3], 1_000_000);
        for f in &encode_sample(
            Variant::Classic,
            &sample(0, [0; 3], [0; 3], [0; 3], 0),
            &mut tx,
        ) {
            rx.push(f).unwrap();
        }
        let mut set = encode_sample(
            Variant::Classic,
            &sample(1, [0; 3], [0; 3], [0; 3], 0),
            &mut tx,
        );
        set.frames[0].data[0] ^= 0x04;
        let mut seqs = Vec::new();
        for f in &set {
            if let Some(m) = rx.push(f).unwrap() {
                seqs.push(m.seq);
            }
        }
        assert_eq!(seqs, vec![5]);
        assert_eq!(rx.stats().counter_errors, 1);
    }

    proptest! {
        #[test]
        fn samples_roundtrip_bit_identical(
            seq in 0u64..1_000_000,
            enc in prop::array::uniform3(I24_MIN..=I24_MAX),
            gyro in prop::array::uniform3(I24_MIN..=I24_MAX),
            status in prop::array::uniform3(0u32..8),
            safe in any::<bool>(),
            absent in 0usize..4,
        ) {
            for v in VARIANTS {
                let flags = if safe { SampleMsg::FLAG_SAFE_STATE } else { 0 };
                let mut s = sample(seq, enc, gyro, status, flags);
                let mut present = [true; 3];
                if absent < 3 {
                    s.axes[absent] = AxisFeedback::default();
                    present[absent] = false;
                }
                let mut tx = TxCounters::default();
                let mut rx = SampleAssembler::new(v, present, 1_000_000);
                let mut out = None;
                for f in &encode_sample(v, &s, &mut tx) {
                    if let Some(m) = rx.push(f).unwrap() {
                        out = Some(m);
                    }
                }
                let m = out.expect("a sample");
                prop_assert_eq!(m.seq, seq & 0xff);
                prop_assert_eq!(m.flags, flags);
                for i in 0..AXES {
                    prop_assert_eq!(m.axes[i], s.axes[i]);
                    if present[i] {
                        let q_rad = (360.0 / 2f64.powi(19)).to_radians();
                        prop_assert_eq!(m.axes[i].angle_rad.to_bits(), (q_rad * enc[i] as f64).to_bits());
                        let qw_rad = (100.0 / 2f64.powi(22)).to_radians();
                        prop_assert_eq!(m.axes[i].rate_rad_s.to_bits(), (qw_rad * gyro[i] as f64).to_bits());
                    }
                }
            }
        }

        #[test]
        fn commands_roundtrip_and_saturate(
            seq in any::<u64>(),
            u in prop::array::uniform3(-400.0f64..400.0),
        ) {
            for v in VARIANTS {
                let c = command(seq, u);
                let mut tx = TxCounters::default();
                let f = encode_command(v, &c, &mut tx);
                let mut rx = CommandDecoder::new(v);
                let m = rx.push(&f, seq).unwrap().unwrap();
                prop_assert_eq!(m.seq, seq);
                prop_assert_eq!(m.u(), quantize_command(v, &c).u());
                for (ui, a) in u.iter().zip(m.axes.iter()) {
                    let lim = match v { Variant::Classic => 327.67, Variant::Fd => 21474.83647 };
                    let expect = ui.clamp(-lim, lim);
                    let tol = match v { Variant::Classic => 0.005, Variant::Fd => 0.000005 } + 1e-9;
                    prop_assert!((a.u - expect).abs() <= tol, "{} -> {}", ui, a.u);
                }
            }
        }

        #[test]
        fn skipped_alive_counters_are_counted(skip in 1u64..14, at in 1u64..30) {
            let mut tx = TxCounters::default();
            let mut rx = SampleAssembler::new(Variant::Classic, [true, false, false], 1_000_000);
            let mut s = sample(0, [1; 3], [1; 3], [0; 3], 0);
            s.axes[1].present = 0;
            s.axes[2].present = 0;
            let mut delivered = 0;
            for k in 0..50u64 {
                s.seq = k;
                let set = encode_sample(Variant::Classic, &s, &mut tx);
                // Frames of A lost in cycles at..at+skip (the SYNCs arrive).
                let lose = (at..at + skip).contains(&k);
                for (j, f) in set.iter().enumerate() {
                    if lose && j == 1 {
                        continue;
                    }
                    if rx.push(f).unwrap().is_some() {
                        delivered += 1;
                    }
                }
            }
            let st = rx.stats();
            prop_assert_eq!(delivered, 50 - skip);
            prop_assert_eq!(st.lost_frames, skip);
            prop_assert_eq!(st.counter_errors, 1);
            prop_assert_eq!(st.lost_cycles, skip);
        }
    }
}
