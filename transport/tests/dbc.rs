//! The shipped DBC files describe exactly what the codec puts on the bus: every signal decoded
//! from the raw bytes with the DBC's start bit, length, sign, factor and offset equals the
//! codec's value, and the files equal `dbc(v)`'s output.

use std::path::Path;

use can_dbc::{AttributeValue, ByteOrder, Dbc, Message, MessageId, ValueType};
use transport::can::dbc::{dbc, dbc_fd_mac, signal_raw};
use transport::can::protocol::{
    encode_command, encode_sample, quantize_command, seal_fd_frame, SampleAssembler, TxCounters,
};
use transport::can::{Frame, Variant};
use transport::wire::LinkKey;
use transport::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg};

/// The shipped files: the variant, the file, whether it is a keyed run's (the FD frames with
/// their MAC).
const VARIANTS: [(Variant, &str, bool); 3] = [
    (Variant::Classic, "hil.dbc", false),
    (Variant::Fd, "hil-fd.dbc", false),
    (Variant::Fd, "hil-fd-mac.dbc", true),
];

fn text_of(v: Variant, keyed: bool) -> String {
    if keyed {
        dbc_fd_mac()
    } else {
        dbc(v)
    }
}
const AXES: [&str; 3] = ["A", "R", "P"];

fn shipped(file: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("docs")
        .join(file);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// xorshift64*, enough for a few test values.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo + 1) as u64) as i64
    }
}

/// Every signal of the frame's message, physical value by name.
fn decode(msg: &Message, f: &Frame) -> Vec<(String, f64)> {
    assert_eq!(msg.size, u64::from(f.len), "{} size", msg.name);
    msg.signals
        .iter()
        .map(|s| {
            assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{}", s.name);
            assert_eq!(s.offset, 0.0, "{}", s.name);
            let raw = signal_raw(
                f.payload(),
                s.start_bit,
                s.size,
                s.value_type == ValueType::Signed,
            );
            (s.name.clone(), raw as f64 * s.factor + s.offset)
        })
        .collect()
}

/// Which half of the MAC signal `name` is (`Fb_MAC_0`, `Cmd_MAC_1`).
fn mac_part(name: &str) -> Option<usize> {
    name.rsplit_once("_MAC_").and_then(|(_, i)| i.parse().ok())
}

/// Half `i` of the MAC in the last 16 bytes of payload `p`, as a DBC reader decodes a u64.
fn mac_value(p: &[u8], i: usize) -> f64 {
    let at = p.len() - 16 + 8 * i;
    u64::from_le_bytes(p[at..at + 8].try_into().unwrap()) as i64 as f64
}

fn message(db: &Dbc, id: u32) -> &Message {
    db.messages
        .iter()
        .find(|m| m.id == MessageId::Standard(id as u16))
        .unwrap_or_else(|| panic!("no message {id:#x} in the DBC"))
}

fn as_u64(v: &AttributeValue) -> u64 {
    match v {
        AttributeValue::Uint(x) => *x,
        AttributeValue::Int(x) => *x as u64,
        AttributeValue::Double(x) => *x as u64,
        AttributeValue::String(s) => panic!("string attribute {s}"),
    }
}

#[test]
fn shipped_files_are_current() {
    for (v, file, keyed) in VARIANTS {
        assert!(
            shipped(file) == text_of(v, keyed),
            "docs/{file} is stale: regenerate it with `hil dbc{}{} --out docs/{file}`",
            if v == Variant::Fd { " --fd" } else { "" },
            if keyed { " --mac" } else { "" }
        );
    }
}

#[test]
fn attributes() {
    for (v, file, _) in VARIANTS {
        let text = shipped(file);
        let db = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{file}: {e:?}"));
        let ids: Vec<u32> = match v {
            Variant::Classic => vec![0x80, 0x181, 0x182, 0x183, 0x201],
            Variant::Fd => vec![0x80, 0x180, 0x200],
        };
        assert_eq!(db.messages.len(), ids.len());
        for id in ids {
            let mid = MessageId::Standard(id as u16);
            let m = message(&db, id);
            let cycle = db
                .message_attribute(mid, "GenMsgCycleTime")
                .unwrap_or_else(|| panic!("{} has no cycle time", m.name));
            assert_eq!(as_u64(cycle), 1);
            if v == Variant::Fd {
                let ff = as_u64(db.message_attribute(mid, "VFrameFormat").unwrap());
                assert_eq!(ff, if id == 0x80 { 0 } else { 14 }, "{}", m.name);
            }
            assert!(db.message_comment(mid).is_some());
        }
    }
}

#[test]
fn signals_decode_to_the_codec_values() {
    let q_deg = 360.0 / 2f64.powi(19);
    let qw_dps = 100.0 / 2f64.powi(22);
    for (v, file, keyed) in VARIANTS {
        let text = shipped(file);
        let db = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{file}: {e:?}"));
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ v as u64);
        let mut tx = TxCounters::default();
        let key = keyed.then(|| LinkKey::random().unwrap());
        // A keyed run's FD frames: the feedback and command frames sealed with the cycle's MAC.
        let seal = |mut f: Frame, k: u64| {
            if let Some(key) = &key {
                if f.fd {
                    seal_fd_frame(key, &mut f, k);
                }
            }
            f
        };
        let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000).with_key(key.clone());
        let mut checked = std::collections::BTreeSet::new();
        for k in 0..50u64 {
            let seq = 1000 + k;
            let mut s = SampleMsg {
                seq,
                flags: if k % 3 == 0 {
                    SampleMsg::FLAG_SAFE_STATE
                } else {
                    0
                },
                ..SampleMsg::default()
            };
            let lim = (1 << 23) - 1;
            for a in &mut s.axes {
                let counts = rng.range(-lim - 1, lim);
                let lsb = rng.range(-lim - 1, lim);
                *a = AxisFeedback {
                    angle_rad: 0.0,
                    rate_rad_s: 0.0,
                    encoder_counts: counts,
                    gyro_lsb: lsb,
                    status: rng.range(0, 7) as u32,
                    present: 1,
                };
            }
            let set: Vec<Frame> = encode_sample(v, &s, &mut tx)
                .iter()
                .map(|f| seal(*f, seq))
                .collect();
            let mut decoded = None;
            for f in &set {
                if let Some(m) = rx.push(f).unwrap() {
                    decoded = Some(m);
                }
            }
            let d = decoded.expect("a sample");
            let safe = f64::from(u8::from(s.flags & SampleMsg::FLAG_SAFE_STATE != 0));
            for f in &set {
                let msg = message(&db, f.id);
                for (name, phys) in decode(msg, f) {
                    checked.insert((f.id, name.clone()));
                    let p = f.payload();
                    let expected = if name == "Sync_Counter" {
                        (seq % (1 << 32)) as f64
                    } else if name == "Fb_Padding" || name == "Fb_Reserved" {
                        0.0
                    } else if name.ends_with("_CRC") {
                        f64::from(p[0])
                    } else if let Some(i) = mac_part(&name) {
                        mac_value(p, i)
                    } else if name.ends_with("_Counter") {
                        f64::from(p[1] & 0xf)
                    } else if let Some(ax) = name.strip_prefix("Fb_Present_") {
                        let _ = ax;
                        1.0
                    } else {
                        let i = AXES
                            .iter()
                            .position(|a| name.starts_with(&format!("{a}_")))
                            .unwrap_or_else(|| panic!("unexpected signal {name}"));
                        let a = &s.axes[i];
                        let got = &d.axes[i];
                        match &name[2..] {
                            "Encoder_Pos" => {
                                let deg = a.encoder_counts as f64 * q_deg;
                                assert!(
                                    (got.angle_rad - deg.to_radians()).abs()
                                        <= 1e-15 * deg.to_radians().abs().max(1.0),
                                    "{name}"
                                );
                                assert_eq!(got.encoder_counts, a.encoder_counts);
                                deg
                            }
                            "Gyro_Rate" => {
                                let dps = a.gyro_lsb as f64 * qw_dps;
                                assert!(
                                    (got.rate_rad_s - dps.to_radians()).abs()
                                        <= 1e-15 * dps.to_radians().abs().max(1.0),
                                    "{name}"
                                );
                                dps
                            }
                            "Status_AtStop" => f64::from(got.status & 1),
                            "Status_Stuck" => f64::from(got.status >> 1 & 1),
                            "Status_Saturated" => f64::from(got.status >> 2 & 1),
                            "Status_SafeState" => safe,
                            "Status_Reserved" => 0.0,
                            other => panic!("unexpected signal {other}"),
                        }
                    };
                    assert_eq!(phys, expected, "{file} {name} cycle {k}");
                }
            }
            assert_eq!(d.axes.map(|a| a.status), s.axes.map(|a| a.status));

            // The command.
            let u = [0, 1, 2].map(|_| rng.range(-40_000, 40_000) as f64 * 0.0123);
            let c = CommandMsg {
                seq,
                axes: u.map(|u| AxisCommand { u }),
                ..CommandMsg::default()
            };
            let f = seal(encode_command(v, &c, &mut tx), seq);
            let q = quantize_command(v, &c);
            for (name, phys) in decode(message(&db, f.id), &f) {
                checked.insert((f.id, name.clone()));
                let expected = match name.as_str() {
                    n if mac_part(n).is_some() => mac_value(f.payload(), mac_part(n).unwrap()),
                    "Cmd_CRC" => f64::from(f.payload()[0]),
                    "Cmd_Counter" => f64::from(f.payload()[1] & 0xf),
                    "Cmd_Echo" => (seq % 16) as f64,
                    "Cmd_Echo_High" => (seq >> 4 & 0xffff) as f64,
                    n => {
                        let i = AXES
                            .iter()
                            .position(|a| n == format!("Cmd_{a}_Demand"))
                            .unwrap_or_else(|| panic!("unexpected signal {n}"));
                        q.axes[i].u
                    }
                };
                assert_eq!(phys, expected, "{file} {name} cycle {k}");
            }
        }
        let total: usize = db.messages.iter().map(|m| m.signals.len()).sum();
        assert_eq!(checked.len(), total, "{file}: every signal checked");
    }
}

/// Issue 10, item 8: docs/protocol.md says the CRC, counter, present and padding fields are in
/// the DBC: every bit of every frame is some signal's (no undescribed bytes), in both files.
#[test]
fn every_bit_of_every_frame_is_a_signal() {
    for (_, file, _) in VARIANTS {
        let text = shipped(file);
        let db = Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{file}: {e:?}"));
        for m in &db.messages {
            let mut used = vec![false; m.size as usize * 8];
            for g in &m.signals {
                for b in g.start_bit..g.start_bit + g.size {
                    used[b as usize] = true;
                }
            }
            let free: Vec<usize> = (0..used.len()).filter(|&b| !used[b]).collect();
            assert!(
                free.is_empty(),
                "{file} {}: bits {free:?} in no signal",
                m.name
            );
        }
    }
}
