//! The CAN receivers: [`SampleAssembler`] (the controller's side) and [`CommandDecoder`] (the
//! plant's), fed streams mixing valid cycles, mutated frames and garbage.

use transport::can::protocol::{
    encode_command, encode_sample, seal_fd_frame, sync_frame, CommandDecoder, SampleAssembler,
    TxCounters,
};
use transport::can::{
    Frame, Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID,
};
use transport::wire::LinkKey;
use transport::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg, AXES};

use crate::Gen;

const IDS: [u32; 7] = [
    SYNC_ID,
    FEEDBACK_IDS[0],
    FEEDBACK_IDS[1],
    FEEDBACK_IDS[2],
    FD_FEEDBACK_ID,
    COMMAND_ID,
    FD_COMMAND_ID,
];

pub(crate) fn variant(g: &mut Gen) -> Variant {
    if g.chance(0.5) {
        Variant::Classic
    } else {
        Variant::Fd
    }
}

pub(crate) fn sample(g: &mut Gen, k: u64) -> SampleMsg {
    let mut s = SampleMsg {
        seq: k,
        plant_time_ns: g.u64(),
        ..SampleMsg::default()
    };
    for a in &mut s.axes {
        *a = AxisFeedback {
            angle_rad: g.f64(),
            rate_rad_s: g.f64(),
            encoder_counts: g.u64() as i64 >> g.below(64),
            gyro_lsb: g.u64() as i64 >> g.below(64),
            status: g.u64() as u32,
            present: g.below(2) as u32,
        };
    }
    s
}

pub(crate) fn command(g: &mut Gen, k: u64) -> CommandMsg {
    CommandMsg {
        seq: k,
        axes: [(); AXES].map(|_| AxisCommand { u: g.f64() }),
        ..CommandMsg::default()
    }
}

/// A frame of garbage: a known or random id, any length up to 64, any bytes.
fn garbage(g: &mut Gen) -> Frame {
    let id = if g.chance(0.8) {
        IDS[g.below(IDS.len())]
    } else {
        g.u64() as u32 & 0x7ff
    };
    let mut data = [0u8; 64];
    g.bytes(&mut data);
    let n = g.below(65);
    Frame::new(id, &data[..n], g.chance(0.5))
}

/// `f`, damaged now and then: a flipped bit, a cut, another id, the FD flag flipped.
fn damaged(g: &mut Gen, mut f: Frame) -> Frame {
    match g.below(8) {
        0 => {
            let n = f.len as usize;
            g.mutate(&mut f.data[..n]);
        }
        1 => {
            let n = g.below(f.len as usize + 1);
            f = Frame::new(f.id, &f.data[..n], f.fd);
        }
        2 => f.id = IDS[g.below(IDS.len())],
        3 => f.fd = !f.fd,
        _ => {}
    }
    f
}

/// The next cycle index: mostly the next, sometimes a jump, a repeat or a step back.
fn next_k(g: &mut Gen, k: u64) -> u64 {
    match g.below(16) {
        0 => g.u64(),
        1 => k,
        2 => k.saturating_sub(g.below(40) as u64),
        3 => k.saturating_add(g.below(70_000) as u64),
        _ => k.wrapping_add(1),
    }
}

/// Half the time a keyed run's key (the receivers then expect the MAC on the FD frames).
fn key(g: &mut Gen) -> Option<LinkKey> {
    if g.chance(0.5) {
        return None;
    }
    let mut k = [0u8; 32];
    g.bytes(&mut k);
    let hex: String = k.iter().map(|b| format!("{b:02x}")).collect();
    LinkKey::from_hex(&hex).ok()
}

/// `f` sealed with `key`'s MAC of cycle `k` when it is an FD frame of a keyed run; now and then
/// sealed for a neighbouring cycle (a replay).
fn sealed(g: &mut Gen, key: Option<&LinkKey>, mut f: Frame, k: u64) -> Frame {
    if let Some(key) = key.filter(|_| f.fd && usize::from(f.len) + 16 <= 64) {
        let at = if g.chance(0.9) { k } else { next_k(g, k) };
        seal_fd_frame(key, &mut f, at);
    }
    f
}

/// A stream of up to 64 frames into a `SampleAssembler` of a random variant, axes, period
/// and key.
pub fn sample_assembler(g: &mut Gen) {
    let v = variant(g);
    let present = [g.chance(0.8), g.chance(0.8), g.chance(0.8)];
    let period_ns = [0, 1, 1_000_000, 2_000_000, u64::MAX][g.below(5)];
    let key = key(g);
    let mut rx = SampleAssembler::new(v, present, period_ns).with_key(key.clone());
    let mut tx = TxCounters::default();
    let mut k = g.u64() >> g.below(64);
    for _ in 0..g.below(64) {
        if g.chance(0.7) {
            k = next_k(g, k);
            let _ = rx.push(&damaged(g, sync_frame(k)));
            let s = sample(g, k);
            for f in encode_sample(v, &s, &mut tx).iter() {
                let f = sealed(g, key.as_ref(), *f, k);
                let _ = rx.push(&damaged(g, f));
            }
        } else {
            let _ = rx.push(&garbage(g));
        }
    }
    let _ = rx.stats();
}

/// A stream of up to 64 frames into a `CommandDecoder` of a random variant and key, each
/// pushed while the plant waits for a cycle near the one it answers (or anywhere).
pub fn command_decoder(g: &mut Gen) {
    let v = variant(g);
    let key = key(g);
    let mut rx = CommandDecoder::new(v).with_key(key.clone());
    let mut tx = TxCounters::default();
    let mut k = g.u64() >> g.below(64);
    for _ in 0..g.below(64) {
        k = next_k(g, k);
        let f = if g.chance(0.7) {
            let c = command(g, k);
            let f = encode_command(v, &c, &mut tx);
            let f = sealed(g, key.as_ref(), f, k);
            damaged(g, f)
        } else {
            garbage(g)
        };
        let expected = match g.below(4) {
            0 => g.u64(),
            1 => k.wrapping_add(g.below(3) as u64),
            _ => k,
        };
        let _ = rx.push(&f, expected);
    }
    let _ = rx.stats();
}
