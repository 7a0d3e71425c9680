//! The DBC files' round trip: the frames the codec encodes from random messages (boundary
//! values, saturating readings and demands, any cycle), read back through the DBC's own
//! signal definitions (start bit, size, sign, as can-dbc parses them from [`dbc`]'s text),
//! give exactly the raw values the codec's receivers decode, for every signal of every frame.

use std::sync::OnceLock;

use can_dbc::{ByteOrder, Dbc, MessageId, ValueType};
use transport::can::dbc::{dbc, dbc_fd_mac, signal_raw};
use transport::can::protocol::{
    demand_raw, encode_command, encode_sample, fd_demand_raw, seal_fd_frame, CommandDecoder,
    SampleAssembler, TxCounters, DEMAND_LSB, FD_DEMAND_LSB,
};
use transport::can::{Frame, Variant};
use transport::wire::LinkKey;
use transport::{CommandMsg, SampleMsg};

use crate::can::{command, sample, variant};
use crate::Gen;

/// The three DBCs (classic, FD, a keyed run's FD), parsed once.
fn dbcs() -> &'static [Dbc; 3] {
    static DBCS: OnceLock<[Dbc; 3]> = OnceLock::new();
    DBCS.get_or_init(|| {
        [dbc(Variant::Classic), dbc(Variant::Fd), dbc_fd_mac()].map(|text| {
            Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("a shipped DBC: {e:?}"))
        })
    })
}

/// Half `i` of the MAC in the last 16 bytes of `p`, as a DBC reader takes a u64 (raw i64).
fn mac_half(p: &[u8], i: usize) -> i64 {
    let at = p.len() - 16 + 8 * i;
    i64::from_le_bytes(p[at..at + 8].try_into().expect("8 bytes"))
}

/// Every signal of `f`'s message in `db`, raw, by name.
fn signals(db: &Dbc, f: &Frame) -> Vec<(String, i64)> {
    let m = db
        .messages
        .iter()
        .find(|m| m.id == MessageId::Standard(f.id as u16))
        .unwrap_or_else(|| panic!("frame {:#x} has no message in the DBC", f.id));
    assert_eq!(m.size, u64::from(f.len), "{}: size", m.name);
    m.signals
        .iter()
        .map(|s| {
            assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{}", s.name);
            let signed = s.value_type == ValueType::Signed;
            let raw = signal_raw(f.payload(), s.start_bit, s.size, signed);
            (s.name.clone(), raw)
        })
        .collect()
}

/// Which axis a signal named `X_...` or `Cmd_X_...` is of.
fn axis_of(name: &str) -> Option<usize> {
    let rest = name.strip_prefix("Cmd_").unwrap_or(name);
    ["A_", "R_", "P_"].iter().position(|p| rest.starts_with(p))
}

/// The raw value the codec's receiver says signal `name` of frame `f` holds.
fn expected_sample(name: &str, f: &Frame, d: &SampleMsg) -> i64 {
    let p = f.payload();
    let safe = i64::from(d.flags & SampleMsg::FLAG_SAFE_STATE != 0);
    if name == "Sync_Counter" {
        return (d.seq % (1 << 32)) as i64;
    }
    if let Some(i) = name.strip_prefix("Fb_MAC_") {
        return mac_half(p, usize::from(i == "1"));
    }
    if name.ends_with("_CRC") {
        return i64::from(p[0]);
    }
    if name.ends_with("_Counter") {
        return i64::from(p[1] & 0xf);
    }
    if name.starts_with("Fb_Present_") {
        return 1;
    }
    if matches!(name, "Fb_Padding" | "Fb_Reserved") || name.ends_with("_Status_Reserved") {
        return 0;
    }
    let i = axis_of(name).unwrap_or_else(|| panic!("unexpected signal {name}"));
    let a = &d.axes[i];
    match &name[2..] {
        "Encoder_Pos" => a.encoder_counts,
        "Gyro_Rate" => a.gyro_lsb,
        "Status_AtStop" => i64::from(a.status & 1),
        "Status_Stuck" => i64::from(a.status >> 1 & 1),
        "Status_Saturated" => i64::from(a.status >> 2 & 1),
        "Status_SafeState" => safe,
        other => panic!("unexpected signal {other}"),
    }
}

/// The raw value of command signal `name`, from what the plant's decoder took (`got`) and
/// the demand sent (`sent`); the decoded demand is the raw value times the LSB.
fn expected_command(v: Variant, name: &str, f: &Frame, sent: &CommandMsg, got: &CommandMsg) -> i64 {
    let p = f.payload();
    match name {
        "Cmd_MAC_0" => mac_half(p, 0),
        "Cmd_MAC_1" => mac_half(p, 1),
        "Cmd_CRC" => i64::from(p[0]),
        "Cmd_Counter" => i64::from(p[1] & 0xf),
        "Cmd_Echo" => (got.seq % 16) as i64,
        "Cmd_Echo_High" => (got.seq >> 4 & 0xffff) as i64,
        n => {
            let i = axis_of(n).unwrap_or_else(|| panic!("unexpected signal {n}"));
            let (raw, lsb) = match v {
                Variant::Classic => (i64::from(demand_raw(sent.axes[i].u)), DEMAND_LSB),
                Variant::Fd => (i64::from(fd_demand_raw(sent.axes[i].u)), FD_DEMAND_LSB),
            };
            assert_eq!(got.axes[i].u, raw as f64 * lsb, "{n}: decoded demand");
            raw
        }
    }
}

pub fn round_trip(g: &mut Gen) {
    let v = variant(g);
    let keyed = v == Variant::Fd && g.chance(0.5);
    let db = &dbcs()[usize::from(v == Variant::Fd) + usize::from(keyed)];
    let key = keyed.then(|| {
        let mut k = [0u8; 32];
        g.bytes(&mut k);
        let hex: String = k.iter().map(|b| format!("{b:02x}")).collect();
        LinkKey::from_hex(&hex).expect("64 hex digits")
    });
    let seal = |mut f: Frame, k: u64| {
        if let Some(key) = key.as_ref().filter(|_| f.fd) {
            seal_fd_frame(key, &mut f, k);
        }
        f
    };
    let k = g.u64() >> g.below(64);
    let mut s = sample(g, k);
    for a in &mut s.axes {
        a.present = 1;
    }
    let mut tx = TxCounters::default();
    let frames: Vec<Frame> = encode_sample(v, &s, &mut tx)
        .iter()
        .map(|f| seal(*f, k))
        .collect();
    let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000).with_key(key.clone());
    let mut decoded = None;
    for f in &frames {
        if let Some(m) = rx.push(f).expect("the codec's own frame decodes") {
            decoded = Some(m);
        }
    }
    let d = decoded.expect("the codec's own frame set makes a sample");
    for f in &frames {
        for (name, raw) in signals(db, f) {
            assert_eq!(
                raw,
                expected_sample(&name, f, &d),
                "{v:?} {name}, cycle {k}"
            );
        }
    }
    let c = command(g, k);
    let f = seal(encode_command(v, &c, &mut tx), k);
    let got = CommandDecoder::new(v)
        .with_key(key.clone())
        .push(&f, k)
        .expect("the codec's own command decodes")
        .expect("a command frame");
    for (name, raw) in signals(db, &f) {
        let want = expected_command(v, &name, &f, &c, &got);
        assert_eq!(raw, want, "{v:?} {name}, cycle {k}");
    }
}
