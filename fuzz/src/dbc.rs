//! The DBC files' round trip: the frames the codec encodes from random messages (boundary
//! values, saturating readings and demands, any cycle), read back through the DBC's own
//! signal definitions (start bit, size, sign, as can-dbc parses them from [`dbc`]'s text),
//! give exactly the raw values the codec's receivers decode, for every signal of every frame.

use std::sync::OnceLock;

use can_dbc::{ByteOrder, Dbc, MessageId, ValueType};
use transport::can::dbc::{dbc, signal_raw};
use transport::can::protocol::{
    demand_raw, encode_command, encode_sample, fd_demand_raw, CommandDecoder, SampleAssembler,
    TxCounters, DEMAND_LSB, FD_DEMAND_LSB,
};
use transport::can::{Frame, Variant};
use transport::{CommandMsg, SampleMsg};

use crate::can::{command, sample, variant};
use crate::Gen;

/// The two DBCs (classic, FD), parsed once.
fn dbcs() -> &'static [Dbc; 2] {
    static DBCS: OnceLock<[Dbc; 2]> = OnceLock::new();
    DBCS.get_or_init(|| {
        [Variant::Classic, Variant::Fd].map(|v| {
            let text = dbc(v);
            Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("the {v:?} DBC: {e:?}"))
        })
    })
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
    let db = &dbcs()[usize::from(v == Variant::Fd)];
    let k = g.u64() >> g.below(64);
    let mut s = sample(g, k);
    for a in &mut s.axes {
        a.present = 1;
    }
    let mut tx = TxCounters::default();
    let frames = encode_sample(v, &s, &mut tx);
    let mut rx = SampleAssembler::new(v, [true; 3], 1_000_000);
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
    let f = encode_command(v, &c, &mut tx);
    let got = CommandDecoder::new(v)
        .push(&f, k)
        .expect("the codec's own command decodes")
        .expect("a command frame");
    for (name, raw) in signals(db, &f) {
        let want = expected_command(v, &name, &f, &c, &got);
        assert_eq!(raw, want, "{v:?} {name}, cycle {k}");
    }
}
