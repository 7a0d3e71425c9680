//! The feedback side of the frame set: [`encode_sample`] turns a [`SampleMsg`] into SYNC +
//! feedback frames, [`SampleAssembler`] turns received frames back into one [`SampleMsg`] per
//! cycle, checking each frame's E2E CRC and alive counter.

use super::*;
use crate::can::{CanError, Frame, Variant, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID};
use crate::wire::{AxisFeedback, SampleMsg, AXES};

/// The frames of sample `s`: SYNC (counter `s.seq mod 2^32`), then the feedback frame of each
/// present axis (classic) or the one feedback frame of all axes (FD).
///
/// Values beyond a field's range saturate (classic: encoder counts and gyro LSB in signed
/// 24 bits, i.e. +/-16 turns and +/-200 deg/s; FD: signed 32 bits); [`check_sample_range`]
/// tells when that happens, and `counters.saturations` counts each saturated value. Status bits beyond the three of the protocol are dropped.
/// `FLAG_SAFE_STATE` goes into every feedback frame; `FLAG_LAST` and `FLAG_ABORT` do not
/// travel on the bus (the harness ends a run out of band).
pub fn encode_sample(v: Variant, s: &SampleMsg, counters: &mut TxCounters) -> FrameSet {
    let mut set = FrameSet::new();
    set.push(sync_frame(s.seq));
    let safe = s.flags & SampleMsg::FLAG_SAFE_STATE != 0;
    let (lo, hi) = match v {
        Variant::Classic => (I24_MIN, I24_MAX),
        Variant::Fd => (i64::from(i32::MIN), i64::from(i32::MAX)),
    };
    for (i, a) in s.axes.iter().enumerate() {
        if a.present == 0 {
            continue;
        }
        let sat = &mut counters.saturations;
        sat.encoder_counts[i] += u64::from(!(lo..=hi).contains(&a.encoder_counts));
        sat.gyro_lsb[i] += u64::from(!(lo..=hi).contains(&a.gyro_lsb));
    }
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
    /// Of the `echo_mismatches`: commands that fit the expected cycle but also an earlier
    /// one of the window (after an outage of 16 or more cycles in classic CAN): not used.
    pub ambiguous_commands: u64,
    /// CAN FD frames of a keyed run whose MAC was not the run's for their cycle (forged or
    /// replayed): not used.
    pub forged_frames: u64,
}

/// Cycles past the open one a keyed feedback frame's MAC is also tried against: a frame of a
/// cycle whose SYNC was lost is then an orphan (unused), not a forgery.
const LOST_SYNC_LOOKAHEAD: u64 = 16;

/// What the MAC of a keyed FD feedback frame says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MacCheck {
    /// The open cycle's (or no key).
    Ok,
    /// Of no open cycle, or of a later cycle whose SYNC was lost: not used.
    Orphan,
    /// Of no cycle near: not from the run's plant.
    Forged,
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
    last_sync: Option<(u64, u32)>,
    alive: [Option<u8>; AXES],
    fd_alive: Option<u8>,
    cycle: Option<Cycle>,
    stats: RxStats,
    /// A keyed run's key: its FD feedback frames carry the MAC ([`seal_fd_frame`]).
    key: Option<crate::wire::LinkKey>,
}

impl SampleAssembler {
    /// Expects the MAC of `key` on the FD feedback frames (a keyed run's; classic CAN has no
    /// room for one: ignored there).
    pub fn with_key(mut self, key: Option<crate::wire::LinkKey>) -> Self {
        self.key = key.filter(|_| self.variant == Variant::Fd);
        self
    }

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
            key: None,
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
        let Some(c) = sync_counter(f) else {
            self.stats.format_errors += 1;
            return Err(CanError::Length {
                id: f.id,
                len: f.len,
                expected: SYNC_LEN,
            });
        };
        let Some(k) = advance_cycle(self.last_sync, c) else {
            // The same SYNC again, or one from the past: ignore it, the open cycle goes on.
            self.stats.counter_errors += 1;
            let lc = self.last_sync.map_or(0, |(_, lc)| lc);
            return Err(CanError::Counter {
                id: SYNC_ID,
                expected: lc.wrapping_add(1),
                got: c,
            });
        };
        if let Some((lk, _)) = self.last_sync {
            let skipped = k - lk - 1;
            if skipped > 0 {
                self.stats.counter_errors += 1;
                self.stats.lost_frames += skipped;
                self.stats.lost_cycles += skipped;
            }
        }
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

    /// Length and CRC (over the payload before a MAC); on failure the open cycle is dropped.
    fn check_frame(&mut self, f: &Frame, body_len: u8) -> Result<(), CanError> {
        let mac_len = if self.key.is_some() { FD_MAC_LEN } else { 0 };
        let expected_len = body_len + mac_len;
        if f.len != expected_len {
            self.stats.format_errors += 1;
            self.poison();
            return Err(CanError::Length {
                id: f.id,
                len: f.len,
                expected: expected_len,
            });
        }
        let p = &f.payload()[..usize::from(body_len)];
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

    /// A keyed run's FD feedback frame against the open cycle's MAC. A frame that fails it
    /// moves nothing (not the alive counter, not the open cycle: the genuine frame can still
    /// come).
    fn check_mac(&mut self, f: &Frame) -> MacCheck {
        let Some(key) = &self.key else {
            return MacCheck::Ok;
        };
        let verdict = match self.cycle.map(|c| c.k) {
            // Before the first SYNC there is no cycle to check it against.
            None => MacCheck::Orphan,
            Some(k) if fd_mac_ok(key, f, k) => MacCheck::Ok,
            // A genuine frame of a later cycle whose SYNC was lost: unused, as without a key.
            Some(k) if (1..=LOST_SYNC_LOOKAHEAD).any(|j| fd_mac_ok(key, f, k + j)) => {
                MacCheck::Orphan
            }
            Some(_) => MacCheck::Forged,
        };
        match verdict {
            MacCheck::Orphan => self.stats.orphan_frames += 1,
            MacCheck::Forged => self.stats.forged_frames += 1,
            MacCheck::Ok => {}
        }
        verdict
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
        match self.check_mac(f) {
            MacCheck::Ok => {}
            MacCheck::Orphan => return Ok(None),
            MacCheck::Forged => return Err(CanError::Forged { id }),
        }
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
            // No room for the run's MAC in the frames: see docs/protocol.md.
            mac: [0; crate::wire::MAC_LEN],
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
