//! Encoding and decoding of the frame set (layouts in `docs/protocol.md`).
//!
//! * [`encode_sample`] turns a [`SampleMsg`](crate::wire::SampleMsg) into SYNC + feedback frames, [`SampleAssembler`]
//!   turns received frames back into [`SampleMsg`](crate::wire::SampleMsg)s, one per cycle.
//! * [`encode_command`] turns a [`CommandMsg`](crate::wire::CommandMsg) into the command frame, [`CommandDecoder`]
//!   checks and decodes it.
//!
//! E2E protection (after AUTOSAR E2E profile 11, "both" Data ID mode): byte 0 of every
//! feedback and command frame is a CRC-8 SAE J1850 over the 2-byte Data ID (the CAN ID,
//! little-endian) followed by payload bytes 1..len; the low nibble of byte 1 is an alive
//! counter 0..14 per frame ID. The SYNC frame carries the plant's full cycle counter
//! (`k mod 2^32`, 4 bytes), so a receiver resynchronises on it after any outage. A command's
//! CRC also covers the 32-bit cycle it answers (implicit data, not sent), and the command
//! echoes its low bits (4 in classic, 20 in FD): [`CommandDecoder`] accepts a command only
//! when the cycle the plant waits for is the one cycle since the last accepted command that
//! the frame can answer, so a late command is never taken for the current one.
//!
//! Nothing here allocates: a cycle's frames fit in a [`FrameSet`].

use crc::{Crc, CRC_8_SAE_J1850};
use serde::{Deserialize, Serialize};

use super::{CanError, Frame, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID};
use crate::wire::AXES;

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
/// Bytes of the MAC a keyed run's CAN FD frames carry after their payload
/// ([`crate::wire::LinkKey::frame_mac`]): the feedback frame is then 48 bytes, the command 32.
pub const FD_MAC_LEN: u8 = crate::wire::MAC_LEN as u8;

/// Appends the MAC of cycle `k` to CAN FD frame `f` (a keyed run's FD feedback and command
/// frames): bytes `len..len + 16` = `key.frame_mac(id, k mod 2^32, payload)`, the length 16
/// more.
///
/// # Panics
/// When `f` holds more than 48 bytes (the MAC would not fit a 64-byte frame): the frame set's
/// frames are 32 and 16.
pub fn seal_fd_frame(key: &crate::wire::LinkKey, f: &mut Frame, k: u64) {
    let n = usize::from(f.len);
    assert!(
        n + crate::wire::MAC_LEN <= f.data.len(),
        "a {n}-byte frame has no room for a MAC"
    );
    let tag = key.frame_mac(f.id, k as u32, &f.data[..n]);
    f.data[n..n + tag.len()].copy_from_slice(&tag);
    f.len += FD_MAC_LEN;
}

/// Whether the last 16 bytes of `f` are the MAC of cycle `k` over the bytes before them.
fn fd_mac_ok(key: &crate::wire::LinkKey, f: &Frame, k: u64) -> bool {
    let n = usize::from(f.len.saturating_sub(FD_MAC_LEN));
    key.verify_frame_mac(f.id, k as u32, &f.data[..n], &f.data[n..usize::from(f.len)])
}
/// Payload length of the SYNC frame: the cycle counter `k mod 2^32`, u32 little-endian.
pub const SYNC_LEN: u8 = 4;
/// Bits of the cycle index a classic command echoes (byte 1, bits 4-7).
pub const CLASSIC_ECHO_BITS: u32 = 4;
/// Bits of the cycle index a CAN FD command echoes (byte 1 bits 4-7: bits 0-3 of k; bytes
/// 14-15: bits 4-19 of k).
pub const FD_ECHO_BITS: u32 = 20;
/// The most earlier cycles [`CommandDecoder`] tries a command's CRC against (a window of
/// 2^16 x 16 periods, 17.5 min at 1 ms, in classic CAN; in FD 2^32 periods, 49.7 days at
/// 1 ms: the CRC covers k mod 2^32, so cycles 2^32 apart are the same command).
pub const MAX_ALIAS_CANDIDATES: u64 = 1 << 16;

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

/// The E2E CRC of a command frame answering cycle `k`: as [`e2e_crc`], with the cycle
/// counter `k mod 2^32` (4 bytes, little-endian) after the Data ID as implicit data (the
/// receiver supplies the cycle it waits for; a command for another cycle fails the CRC).
pub fn command_crc(id: u32, k: u64, payload: &[u8]) -> u8 {
    let mut d = CRC8.digest();
    d.update(&(id as u16).to_le_bytes());
    d.update(&(k as u32).to_le_bytes());
    if payload.len() > 1 {
        d.update(&payload[1..]);
    }
    d.finalize()
}

/// The SYNC frame of cycle `k`: the cycle counter `k mod 2^32`, u32 little-endian.
pub fn sync_frame(k: u64) -> Frame {
    Frame::new(SYNC_ID, &(k as u32).to_le_bytes(), false)
}

/// The cycle counter of a SYNC frame (`None` when its length is not [`SYNC_LEN`]).
pub fn sync_counter(f: &Frame) -> Option<u32> {
    (f.id == SYNC_ID && f.len == SYNC_LEN)
        .then(|| u32::from_le_bytes([f.data[0], f.data[1], f.data[2], f.data[3]]))
}

/// The cycle index of SYNC counter `c` given the last one `(k, counter)`: it advances by the
/// counter's difference modulo 2^32. `None` for a repeated counter or one from the past (a
/// difference of 2^31 or more).
pub fn advance_cycle(last: Option<(u64, u32)>, c: u32) -> Option<u64> {
    match last {
        None => Some(u64::from(c)),
        Some((lk, lc)) => {
            let d = c.wrapping_sub(lc);
            (d != 0 && d < 1 << 31).then(|| lk + u64::from(d))
        }
    }
}

/// Values a sender clamped to a field's range, per field and axis (A, R, P), cumulative:
/// a value out of range is sent saturated, and counted here.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldSaturations {
    /// Encoder counts beyond the field (classic: signed 24 bits, +/-16 turns).
    pub encoder_counts: [u64; AXES],
    /// Gyro LSB beyond the field (classic: signed 24 bits, +/-200 deg/s).
    pub gyro_lsb: [u64; AXES],
    /// Demands beyond the field (classic: +/-327.67; FD: +/-21474.83647 drive units).
    pub demand: [u64; AXES],
}

impl FieldSaturations {
    /// Saturations of all fields and axes.
    pub fn total(&self) -> u64 {
        self.encoder_counts
            .iter()
            .chain(&self.gyro_lsb)
            .chain(&self.demand)
            .sum()
    }
}

/// Alive counters of the frames one side sends (each starts at 0), and what it saturated.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TxCounters {
    /// Classic feedback frames of A, R, P.
    pub feedback: [u8; AXES],
    /// The CAN FD feedback frame.
    pub fd_feedback: u8,
    /// The command frame (either variant).
    pub command: u8,
    /// Values sent saturated (out of their field's range).
    pub saturations: FieldSaturations,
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
            return Err(CanError::Counter {
                id,
                expected: u32::from(expected),
                got: u32::from(got),
            });
        }
        if delta > 1 {
            stats.counter_errors += 1;
            stats.lost_frames += u64::from(delta - 1);
        }
    }
    *last = Some(got);
    Ok(())
}

mod command;
mod sample;

pub use command::*;
pub use sample::*;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::Variant;
    use crate::wire::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg};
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

    /// A keyed run's FD frames: the feedback and command frames carry the MAC of their cycle
    /// (48 and 32 bytes); the keyed receivers take them, and refuse, counting each, a frame
    /// of another key, one sealed for another cycle (a replay), and an unsealed one.
    #[test]
    fn keyed_fd_frames_carry_the_cycles_mac_and_forged_or_replayed_ones_are_refused() {
        let key = crate::wire::LinkKey::random().unwrap();
        let other = crate::wire::LinkKey::random().unwrap();
        let v = Variant::Fd;
        let s = sample(41, [5, -6, 7], [1, 2, -3], [0, 1, 4], 0);
        let mut tx = TxCounters::default();
        let sealed = |key: &crate::wire::LinkKey, k: u64, tx: &mut TxCounters| {
            let mut set = encode_sample(v, &sample(k, [5, -6, 7], [1, 2, -3], [0, 1, 4], 0), tx);
            let fb = set.iter().position(|f| f.id == FD_FEEDBACK_ID).unwrap();
            let mut f = set.iter().nth(fb).copied().unwrap();
            seal_fd_frame(key, &mut f, k);
            set = {
                let mut out = FrameSet::new();
                out.push(set.iter().next().copied().unwrap()); // the SYNC
                out.push(f);
                out
            };
            set
        };
        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000).with_key(Some(key.clone()));
        let set = sealed(&key, 41, &mut tx);
        assert_eq!(set.iter().nth(1).unwrap().len, FD_FEEDBACK_LEN + FD_MAC_LEN);
        let got: Vec<_> = set.iter().filter_map(|f| rx.push(f).unwrap()).collect();
        assert_eq!(got.len(), 1);
        assert_eq!(
            got[0].axes.map(|a| a.encoder_counts),
            s.axes.map(|a| a.encoder_counts)
        );
        // Another key's frame at cycle 42, then at cycle 43 one sealed as 42's (a replay).
        for (key_used, k, k_sealed) in [(&other, 42, 42), (&key, 43, 42)] {
            let mut set = sealed(key_used, k, &mut tx);
            if k_sealed != k {
                let mut f = set.iter().nth(1).copied().unwrap();
                f.len -= FD_MAC_LEN;
                seal_fd_frame(key_used, &mut f, k_sealed);
                let sync = set.iter().next().copied().unwrap();
                set = FrameSet::new();
                set.push(sync);
                set.push(f);
            }
            let mut it = set.iter();
            assert_eq!(rx.push(it.next().unwrap()), Ok(None));
            let r = rx.push(it.next().unwrap());
            assert_eq!(r, Err(CanError::Forged { id: FD_FEEDBACK_ID }));
        }
        assert_eq!(rx.stats().forged_frames, 2);
        assert_eq!(rx.stats().delivered, 1);
        // The command: sealed for cycle 7, taken at 7; another key's, or an unsealed one, not.
        let mut dec = CommandDecoder::new(v).with_key(Some(key.clone()));
        let c = command(7, [0.5, -0.25, 1.0]);
        let mut f = encode_command(v, &c, &mut tx);
        seal_fd_frame(&key, &mut f, 7);
        assert_eq!(f.len, FD_COMMAND_LEN + FD_MAC_LEN);
        assert_eq!(
            dec.push(&f, 7).unwrap().unwrap().axes,
            quantize_command(v, &c).axes
        );
        let mut f = encode_command(v, &command(8, [0.5, 0.0, 0.0]), &mut tx);
        let unsealed = f;
        seal_fd_frame(&other, &mut f, 8);
        assert_eq!(dec.push(&f, 8), Err(CanError::Forged { id: FD_COMMAND_ID }));
        assert!(matches!(
            dec.push(&unsealed, 8),
            Err(CanError::Length { .. })
        ));
        assert_eq!(dec.stats().forged_frames, 1);
        // The forged one moved nothing: the genuine command of cycle 8 is taken after it.
        let mut g = unsealed;
        seal_fd_frame(&key, &mut g, 8);
        assert!(dec.push(&g, 8).unwrap().is_some());
        // Classic CAN has no room for a MAC: the key is ignored there.
        let mut dec = CommandDecoder::new(Variant::Classic).with_key(Some(key));
        let f = encode_command(Variant::Classic, &command(3, [0.1, 0.2, 0.3]), &mut tx);
        assert!(dec.push(&f, 3).unwrap().is_some());
    }

    /// A forged feedback frame moves nothing: the genuine frame of the same cycle after it is
    /// delivered; a frame before the first SYNC, or of a cycle whose SYNC was lost, is an
    /// orphan (unused), never counted as forged.
    #[test]
    fn a_forged_feedback_frame_moves_nothing_and_a_lost_sync_is_no_forgery() {
        let (key, other) = (
            crate::wire::LinkKey::random().unwrap(),
            crate::wire::LinkKey::random().unwrap(),
        );
        let v = Variant::Fd;
        let mut tx = TxCounters::default();
        // (SYNC, feedback sealed with `key` for cycle `as_k`) of cycle k.
        let mut frames = |key: &crate::wire::LinkKey, k: u64, as_k: u64| {
            let s = sample(k, [1, 2, 3], [4, 5, 6], [0; 3], 0);
            let set = encode_sample(v, &s, &mut tx);
            let mut it = set.iter().copied();
            let (sync, mut fb) = (it.next().unwrap(), it.next().unwrap());
            seal_fd_frame(key, &mut fb, as_k);
            (sync, fb)
        };
        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000).with_key(Some(key.clone()));
        // Before any SYNC: an orphan.
        let (_, early) = frames(&key, 9, 9);
        assert_eq!(rx.push(&early), Ok(None));
        assert_eq!((rx.stats().orphan_frames, rx.stats().forged_frames), (1, 0));
        // Cycle 10: a forged frame, then the genuine one, delivered.
        let (sync, forged) = frames(&other, 10, 10);
        let (_, genuine) = frames(&key, 10, 10);
        assert_eq!(rx.push(&sync), Ok(None));
        assert_eq!(
            rx.push(&forged),
            Err(CanError::Forged { id: FD_FEEDBACK_ID })
        );
        assert!(rx.push(&genuine).unwrap().is_some_and(|s| s.seq == 10));
        // SYNC 11 lost: cycle 11's genuine feedback arrives with cycle 10 open: an orphan.
        let (_, late) = frames(&key, 11, 11);
        assert_eq!(rx.push(&late), Ok(None));
        assert_eq!(rx.stats().forged_frames, 1, "{:?}", rx.stats());
        assert_eq!(rx.stats().orphan_frames, 2, "{:?}", rx.stats());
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
        assert_eq!(
            (f[0].id, f[0].payload()),
            (0x080, &[0x34u8, 0x12, 0, 0][..])
        );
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
            let r = rx.push(&f, 18);
            assert!(
                matches!(r, Err(CanError::Echo { expected, got, .. })
                    if expected == echo_of(v, 18) && got == echo_of(v, 17)),
                "{r:?}"
            );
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

    /// Issue 10, item 7: a value out of its field's range is sent saturated and counted, per
    /// field and axis.
    #[test]
    fn saturated_fields_are_counted() {
        let mut tx = TxCounters::default();
        let s = sample(
            1,
            [I24_MAX + 10, I24_MIN, 0],
            [0, -I24_MAX - 5, I24_MAX],
            [0; 3],
            0,
        );
        let _ = encode_sample(Variant::Classic, &s, &mut tx);
        let _ = encode_sample(Variant::Classic, &s, &mut tx);
        assert_eq!(tx.saturations.encoder_counts, [2, 0, 0]);
        assert_eq!(tx.saturations.gyro_lsb, [0, 2, 0]);
        let _ = encode_command(
            Variant::Classic,
            &command(1, [327.67, -327.68, 1e9]),
            &mut tx,
        );
        assert_eq!(tx.saturations.demand, [0, 1, 1]);
        assert_eq!(tx.saturations.total(), 6);
        let mut fd = TxCounters::default();
        let _ = encode_sample(Variant::Fd, &s, &mut fd);
        let _ = encode_command(Variant::Fd, &command(1, [327.68, f64::NAN, -1e9]), &mut fd);
        assert_eq!(fd.saturations.total(), 1);
        assert_eq!(fd.saturations.demand, [0, 0, 1]);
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

    /// Feeds the controller's assembler cycles `0..10`, an outage of `outage` cycles (no frame
    /// at all), then 10 more; returns the delivered cycle indices and the stats.
    fn across_outage(v: Variant, outage: u64) -> (Vec<u64>, RxStats) {
        let mut tx = TxCounters::default();
        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000);
        let mut got = Vec::new();
        for k in (0..10).chain(10 + outage..20 + outage) {
            let s = sample(k, [k as i64; 3], [0; 3], [0; 3], 0);
            for f in &encode_sample(v, &s, &mut tx) {
                if let Some(m) = rx.push(f).unwrap() {
                    assert_eq!(m.plant_time_ns, k * 1_000_000);
                    got.push(m.seq);
                }
            }
        }
        (got, rx.stats())
    }

    /// Issue 10, item 5: an outage of a multiple of 256 cycles (the old 8-bit SYNC counter's
    /// modulus) or of any length must not shift the controller's cycle index, and the lost
    /// cycles are counted in full.
    #[test]
    fn sync_resynchronises_after_any_outage() {
        for v in VARIANTS {
            for outage in [1, 255, 256, 257, 851, 1000, 4096, 65536, 1 << 20] {
                let (got, st) = across_outage(v, outage);
                let want: Vec<u64> = (0..10).chain(10 + outage..20 + outage).collect();
                assert_eq!(got, want, "{v:?} outage {outage}");
                assert_eq!(st.lost_cycles, outage, "{v:?} outage {outage}");
                assert_eq!(st.delivered, 20);
            }
        }
    }

    #[test]
    fn sync_counter_wraps_at_2_pow_32_and_past_syncs_are_ignored() {
        let mut rx = SampleAssembler::new(Variant::Classic, [false; 3], 1_000_000);
        let k0 = (1u64 << 32) - 2;
        let mut got = Vec::new();
        for k in k0..k0 + 4 {
            got.push(rx.push(&sync_frame(k)).unwrap().unwrap().seq);
        }
        assert_eq!(
            got,
            vec![
                u64::from(u32::MAX) - 1,
                u64::from(u32::MAX),
                1 << 32,
                (1 << 32) + 1
            ]
        );
        // A SYNC from the past (a stray or reordered frame): refused, the cycle index stays.
        assert!(matches!(
            rx.push(&sync_frame(k0)),
            Err(CanError::Counter { id: 0x80, .. })
        ));
        assert_eq!(rx.cycle(), Some(k0 + 3));
        assert_eq!(rx.stats().lost_cycles, 0);
    }

    /// Issue 10, item 5: a command exactly 16 m cycles late (the old 4-bit echo's modulus)
    /// is never accepted, whether commands were accepted in between or not (an outage).
    #[test]
    fn a_command_16m_late_is_never_accepted() {
        for v in VARIANTS {
            for m in (1..=40).chain([256, 4096, 65536]) {
                let late = 16 * m;
                // Commands for 0..100 accepted, then the controller is silent (stalled, or
                // the bus is off) until it answers cycle 100 + d while the plant waits for
                // 100 + d + late.
                for d in [0, 1] {
                    let mut tx = TxCounters::default();
                    let mut rx = CommandDecoder::new(v);
                    for k in 0..100 {
                        let f = encode_command(v, &command(k, [0.1; 3]), &mut tx);
                        assert!(rx.push(&f, k).unwrap().is_some());
                    }
                    let j = 99 + d;
                    let k = j + late;
                    let f = encode_command(v, &command(j, [1.0, 2.0, 3.0]), &mut tx);
                    let r = rx.push(&f, k);
                    assert!(
                        matches!(r, Err(CanError::Echo { .. })),
                        "{v:?} {late} late (answers {j}, plant waits for {k}): {r:?}"
                    );
                    // The answer to k itself is then taken (possibly after ambiguous ones in
                    // classic CAN), and from then on every one.
                    let mut first = None;
                    for kk in k..k + 200 + late / 30 {
                        let f = encode_command(v, &command(kk, [0.5; 3]), &mut tx);
                        match rx.push(&f, kk) {
                            Ok(Some(c)) => {
                                assert_eq!(c.seq, kk);
                                first.get_or_insert(kk);
                            }
                            Err(CanError::Echo { .. }) => assert!(
                                first.is_none() && (v == Variant::Classic || late >= 1 << 20),
                                "{v:?} {late} late: refused {kk} after {first:?}"
                            ),
                            r => panic!("{v:?} {kk}: {r:?}"),
                        }
                    }
                    assert!(first.is_some(), "{v:?} {late} late: never re-armed");
                    if v == Variant::Fd && late < 1 << 20 {
                        assert_eq!(first, Some(k), "FD's 20-bit echo leaves no ambiguity");
                    }
                }
            }
        }
    }

    /// A late command whose echo matches and whose CRC happens to fit the awaited cycle too
    /// (the CRC is affine, so that depends on the two cycles only: 1 pair in 256) is still
    /// refused: it fits an earlier cycle of the window.
    #[test]
    fn a_late_command_that_collides_with_the_awaited_cycle_is_refused() {
        let v = Variant::Classic;
        let j = 1000u64;
        let p = encode_command(v, &command(j, [1.0; 3]), &mut TxCounters::default());
        let mut found = 0;
        for m in 1..20_000u64 {
            let k = j + 16 * m;
            if command_crc(COMMAND_ID, k, p.payload()) != p.payload()[0] {
                continue;
            }
            found += 1;
            let mut tx = TxCounters::default();
            let mut rx = CommandDecoder::new(v);
            rx.push(
                &encode_command(v, &command(j - 1, [0.0; 3]), &mut tx),
                j - 1,
            )
            .unwrap()
            .unwrap();
            let f = encode_command(v, &command(j, [0.3, 1.0, 0.0]), &mut tx);
            assert_eq!(command_crc(COMMAND_ID, k, f.payload()), f.payload()[0]);
            let r = rx.push(&f, k);
            assert!(matches!(r, Err(CanError::Echo { .. })), "{m}: {r:?}");
            assert_eq!(rx.stats().ambiguous_commands, 1);
            assert_eq!(rx.stats().delivered, 1);
        }
        assert!(found > 10, "{found} colliding pairs");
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
                prop_assert_eq!(m.seq, seq);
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
