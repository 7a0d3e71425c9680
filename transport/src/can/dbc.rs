//! The DBC description of the frame set, for cantools, SavvyCAN, CANalyzer and friends.
//!
//! `hil dbc [--fd]` prints it; `docs/hil.dbc` and `docs/hil-fd.dbc` are the shipped copies (a
//! test checks they equal [`dbc`]'s output).

use std::fmt::Write as _;

use super::protocol::{
    fd_axis_offset, DEMAND_LSB, DEMAND_RAW_MAX, ENCODER_RESOLUTION_DEG, FD_COMMAND_LEN,
    FD_DEMAND_LSB, FD_DEMAND_RAW_MAX, FD_FEEDBACK_LEN, FD_MAC_LEN, GYRO_RESOLUTION_DPS, I24_MAX,
    I24_MIN, SYNC_LEN,
};
use super::{Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID};

/// Axis names in wire order.
const AXIS_NAMES: [&str; axis::AXIS_COUNT] = axis::Axis::NAMES;

struct Signal {
    name: String,
    start: u32,
    size: u32,
    signed: bool,
    factor: f64,
    min: f64,
    max: f64,
    unit: &'static str,
    comment: String,
}

struct Message {
    id: u32,
    name: String,
    size: u8,
    sender: &'static str,
    receiver: &'static str,
    fd: bool,
    comment: String,
    signals: Vec<Signal>,
}

fn raw(name: impl Into<String>, start: u32, size: u32, max: u32, comment: &str) -> Signal {
    Signal {
        name: name.into(),
        start,
        size,
        signed: false,
        factor: 1.0,
        min: 0.0,
        max: f64::from(max),
        unit: "",
        comment: comment.to_string(),
    }
}

fn status_signals(ax: &str, start: u32) -> Vec<Signal> {
    [
        ("AtStop", "the axis is at a mechanical stop"),
        ("Stuck", "the axis is stuck (static friction holds it)"),
        ("Saturated", "the drive demand is saturated"),
        (
            "SafeState",
            "the plant is in its safe state (zero torque); the same in every axis",
        ),
    ]
    .iter()
    .enumerate()
    .map(|(b, (n, c))| raw(format!("{ax}_Status_{n}"), start + b as u32, 1, 1, c))
    .collect()
}

fn sensor_signals(ax: &str, enc_start: u32, gyro_start: u32, size: u32) -> Vec<Signal> {
    let (lo, hi) = if size == 24 {
        (I24_MIN as f64, I24_MAX as f64)
    } else {
        (f64::from(i32::MIN), f64::from(i32::MAX))
    };
    vec![
        Signal {
            name: format!("{ax}_Encoder_Pos"),
            start: enc_start,
            size,
            signed: true,
            factor: ENCODER_RESOLUTION_DEG,
            min: lo * ENCODER_RESOLUTION_DEG,
            max: hi * ENCODER_RESOLUTION_DEG,
            unit: "deg",
            comment: format!(
                "Encoder angle of axis {ax} at the SYNC time t_k: counts of 360/2^19 deg"
            ),
        },
        Signal {
            name: format!("{ax}_Gyro_Rate"),
            start: gyro_start,
            size,
            signed: true,
            factor: GYRO_RESOLUTION_DPS,
            min: lo * GYRO_RESOLUTION_DPS,
            max: hi * GYRO_RESOLUTION_DPS,
            unit: "deg/s",
            comment: format!("Gyro rate of axis {ax} at the SYNC time t_k: LSB of 100/2^22 deg/s"),
        },
    ]
}

fn sync_message() -> Message {
    Message {
        id: SYNC_ID,
        name: "SYNC".into(),
        size: SYNC_LEN,
        sender: "PLANT",
        receiver: "CONTROLLER",
        fd: false,
        comment: "CANopen-style SYNC: starts cycle k (period 1 ms). Sent by the cycle master: the \
                  plant emulator at t_k, or the controller on the bench with the real gimbal."
            .into(),
        signals: vec![raw(
            "Sync_Counter",
            0,
            32,
            u32::MAX,
            "k mod 2^32, the cycle master's full cycle counter: the receiver resynchronises on it",
        )],
    }
}

/// The command message: CRC, alive counter, echo, then one signed demand of `width` bits per
/// axis, `lsb` drive units each (the two variants differ only in these numbers).
fn command_message(
    id: u32,
    size: u8,
    width: u32,
    lsb: f64,
    lim: f64,
    fd: bool,
    comment: &str,
) -> Message {
    let mut signals = vec![
        raw(
            "Cmd_CRC",
            0,
            8,
            255,
            &format!(
                "E2E CRC-8 SAE J1850 over the Data ID (CAN ID, 2 bytes LE), the cycle k answered \
                 (k mod 2^32, 4 bytes LE, implicit: not sent) and bytes 1..{}",
                size - 1
            ),
        ),
        raw(
            "Cmd_Counter",
            8,
            4,
            14,
            "E2E alive counter 0..14, +1 per frame",
        ),
        raw(
            "Cmd_Echo",
            12,
            4,
            15,
            "k mod 16 of the SYNC this command answers (FD: bits 0..3 of the echo)",
        ),
    ];
    if fd {
        signals.push(raw(
            "Cmd_Echo_High",
            8 * u32::from(size) - 16,
            16,
            u32::from(u16::MAX),
            "bits 4..19 of k: with Cmd_Echo, k mod 2^20 of the SYNC this command answers",
        ));
    }
    for (i, ax) in AXIS_NAMES.iter().enumerate() {
        signals.push(Signal {
            name: format!("Cmd_{ax}_Demand"),
            start: 16 + width * i as u32,
            size: width,
            signed: true,
            factor: lsb,
            min: -lim,
            max: lim,
            unit: "V",
            comment: format!(
                "Drive demand u of axis {ax}, drive units (volts for a voltage drive), saturating"
            ),
        });
    }
    Message {
        id,
        name: "Cmd".into(),
        size,
        sender: "CONTROLLER",
        receiver: "PLANT",
        fd,
        comment: comment.into(),
        signals,
    }
}

/// The frame set of the variant: SYNC, the feedback frames, the command frame.
fn messages(v: Variant) -> Vec<Message> {
    let mut out = vec![sync_message()];
    match v {
        Variant::Classic => {
            out.extend(
                AXIS_NAMES
                    .iter()
                    .enumerate()
                    .map(|(i, ax)| classic_feedback_message(i, ax)),
            );
            out.push(classic_command_message());
        }
        Variant::Fd => {
            out.push(fd_feedback_message());
            out.push(fd_command_message());
        }
    }
    out
}

/// Classic CAN: the feedback frame of axis `ax` (the `i`-th in wire order): CRC, alive
/// counter, status bits, then its 24-bit encoder and gyro readings.
fn classic_feedback_message(i: usize, ax: &str) -> Message {
    let mut signals = vec![
        raw(
            format!("Fb_{ax}_CRC"),
            0,
            8,
            255,
            "E2E CRC-8 SAE J1850 over the Data ID (CAN ID, 2 bytes LE) and bytes 1..7",
        ),
        raw(
            format!("Fb_{ax}_Counter"),
            8,
            4,
            14,
            "E2E alive counter 0..14, +1 per frame",
        ),
    ];
    signals.extend(status_signals(ax, 12));
    signals.extend(sensor_signals(ax, 16, 40, 24));
    Message {
        id: FEEDBACK_IDS[i],
        name: format!("Fb_{ax}"),
        size: 8,
        sender: "PLANT",
        receiver: "CONTROLLER",
        fd: false,
        comment: format!(
            "Feedback of axis {ax} (TPDO1 of node {}), sampled at t_k, sent right \
             after SYNC k; absent axes send no frame.",
            i + 1
        ),
        signals,
    }
}

/// Classic CAN: the command frame, 16-bit demands.
fn classic_command_message() -> Message {
    command_message(
        COMMAND_ID,
        8,
        16,
        DEMAND_LSB,
        f64::from(DEMAND_RAW_MAX) * DEMAND_LSB,
        false,
        "Command of all axes (RPDO1 of node 1), answering SYNC k.",
    )
}

/// CAN FD: the one feedback frame of all axes: its header, each axis's block (32-bit
/// encoder and gyro readings, status bits), then the padding.
fn fd_feedback_message() -> Message {
    let mut signals = fd_feedback_header();
    for (i, ax) in AXIS_NAMES.iter().enumerate() {
        let o = 8 * fd_axis_offset(i) as u32;
        signals.extend(sensor_signals(ax, o, o + 32, 32));
        signals.extend(status_signals(ax, o + 64));
        signals.push(raw(
            format!("{ax}_Status_Reserved"),
            o + 68,
            4,
            0,
            "reserved status bits, 0",
        ));
    }
    let pad = 8 * fd_axis_offset(AXIS_NAMES.len()) as u32;
    signals.push(raw(
        "Fb_Padding",
        pad,
        8 * u32::from(FD_FEEDBACK_LEN) - pad,
        0,
        "padding, 0",
    ));
    Message {
        id: FD_FEEDBACK_ID,
        name: "Fb".into(),
        size: FD_FEEDBACK_LEN,
        sender: "PLANT",
        receiver: "CONTROLLER",
        fd: true,
        comment: "Feedback of all axes (CAN FD, BRS), sampled at t_k, sent right after \
                  SYNC k; bytes 29..31 are padding (0)."
            .into(),
        signals,
    }
}

/// CAN FD: the feedback frame's header: CRC, alive counter, a present bit per axis and a
/// reserved bit.
fn fd_feedback_header() -> Vec<Signal> {
    let mut signals = vec![
        raw(
            "Fb_CRC",
            0,
            8,
            255,
            "E2E CRC-8 SAE J1850 over the Data ID (CAN ID, 2 bytes LE) and bytes 1..31",
        ),
        raw(
            "Fb_Counter",
            8,
            4,
            14,
            "E2E alive counter 0..14, +1 per frame",
        ),
    ];
    for (i, ax) in AXIS_NAMES.iter().enumerate() {
        signals.push(raw(
            format!("Fb_Present_{ax}"),
            12 + i as u32,
            1,
            1,
            "1 when the axis exists (its block is valid)",
        ));
    }
    signals.push(raw("Fb_Reserved", 15, 1, 0, "reserved, 0"));
    signals
}

/// CAN FD: the command frame, 32-bit demands and the high bits of the echo.
fn fd_command_message() -> Message {
    command_message(
        FD_COMMAND_ID,
        FD_COMMAND_LEN,
        32,
        FD_DEMAND_LSB,
        f64::from(FD_DEMAND_RAW_MAX) * FD_DEMAND_LSB,
        true,
        "Command of all axes (CAN FD, BRS), answering SYNC k.",
    )
}

/// A signal's limit as the DBC writes it: a 64-bit signal's largest value exactly
/// (18446744073709551615, which an f64 rounds up past the range), else the number.
fn limit(x: f64) -> String {
    if x == u64::MAX as f64 {
        u64::MAX.to_string()
    } else {
        x.to_string()
    }
}

fn quote(s: &str) -> String {
    s.replace('"', "'")
}

/// The raw value of a little-endian (Intel) signal of `size` bits from `start_bit`, as a DBC
/// reader takes it from a payload: `sum(bit(start_bit + i) << i)`, sign-extended when
/// `signed`. (The tests and the fuzzer read the frames through the DBC with it.)
pub fn signal_raw(payload: &[u8], start_bit: u64, size: u64, signed: bool) -> i64 {
    let mut raw: u64 = 0;
    for i in 0..size.min(64) {
        let b = start_bit + i;
        let bit = (payload[(b / 8) as usize] >> (b % 8)) & 1;
        raw |= u64::from(bit) << i;
    }
    if signed && (1..64).contains(&size) && raw >> (size - 1) & 1 == 1 {
        (raw | !0u64 << size) as i64
    } else {
        raw as i64
    }
}

/// The FD frame set of a keyed run: the feedback and command frames with the 16-byte MAC
/// after their payload (`{Fb,Cmd}_MAC_0` its bytes 0-7, `_MAC_1` 8-15, each a little-endian
/// u64 as a DBC reader takes it).
fn with_mac(mut msgs: Vec<Message>) -> Vec<Message> {
    for m in msgs.iter_mut().filter(|m| m.fd) {
        let prefix = if m.id == FD_COMMAND_ID { "Cmd" } else { "Fb" };
        let start = 8 * u32::from(m.size);
        for (i, at) in [start, start + 64].into_iter().enumerate() {
            m.signals.push(Signal {
                name: format!("{prefix}_MAC_{i}"),
                start: at,
                size: 64,
                signed: false,
                factor: 1.0,
                min: 0.0,
                max: u64::MAX as f64,
                unit: "",
                comment: format!(
                    "bytes {}..{} of the MAC: HMAC-SHA-256(run key, 'hil-can-fd', CAN ID u32 LE, \
                     SYNC counter k mod 2^32 u32 LE, bytes 0..{})[..16]",
                    8 * i,
                    8 * i + 7,
                    m.size - 1
                ),
            });
        }
        m.comment = format!(
            "{} A keyed run's frame: bytes {}..{} are its MAC over the cycle k.",
            m.comment,
            m.size,
            m.size + FD_MAC_LEN - 1
        );
        m.size += FD_MAC_LEN;
    }
    msgs
}

/// The DBC file of the variant's frame set.
pub fn dbc(v: Variant) -> String {
    render(v, &messages(v), "")
}

/// The DBC file of a keyed run's CAN FD frame set (docs/hil-fd-mac.dbc): the harness's own
/// plant emulator and controller over CAN FD (docs/protocol.md, "The MAC on CAN FD").
pub fn dbc_fd_mac() -> String {
    render(
        Variant::Fd,
        &with_mac(messages(Variant::Fd)),
        ", a keyed run (each feedback and command frame carries the run's MAC)",
    )
}

/// The new symbols the file declares (the `NS_` section), as every DBC writer lists them.
const NEW_SYMBOLS: [&str; 28] = [
    "NS_DESC_",
    "CM_",
    "BA_DEF_",
    "BA_",
    "VAL_",
    "CAT_DEF_",
    "CAT_",
    "FILTER",
    "BA_DEF_DEF_",
    "EV_DATA_",
    "ENVVAR_DATA_",
    "SGTYPE_",
    "SGTYPE_VAL_",
    "BA_DEF_SGTYPE_",
    "BA_SGTYPE_",
    "SIG_TYPE_REF_",
    "VAL_TABLE_",
    "SIG_GROUP_",
    "SIG_VALTYPE_",
    "SIGTYPE_VALTYPE_",
    "BO_TX_BU_",
    "BA_DEF_REL_",
    "BA_REL_",
    "BA_DEF_DEF_REL_",
    "BU_SG_REL_",
    "BU_EV_REL_",
    "BU_BO_REL_",
    "SG_MUL_VAL_",
];

/// The DBC text of `msgs`: header, messages, comments, attributes.
fn render(v: Variant, msgs: &[Message], keyed: &str) -> String {
    let mut s = String::new();
    render_header(&mut s, v);
    render_messages(&mut s, msgs);
    render_comments(&mut s, v, msgs, keyed);
    render_attributes(&mut s, v, msgs);
    s
}

/// The header: `VERSION`, the `NS_` section, `BS_` and the nodes (`BU_`).
fn render_header(s: &mut String, v: Variant) {
    let _ = writeln!(s, "VERSION \"gimbal-hil {} 1\"", v.name());
    s.push_str("\n\nNS_ :\n");
    for ns in NEW_SYMBOLS {
        let _ = writeln!(s, "\t{ns}");
    }
    s.push_str("\nBS_:\n\nBU_: PLANT CONTROLLER\n\n");
}

/// The messages (`BO_`), each with its signals (`SG_`).
fn render_messages(s: &mut String, msgs: &[Message]) {
    for m in msgs {
        let _ = writeln!(s, "BO_ {} {}: {} {}", m.id, m.name, m.size, m.sender);
        for g in &m.signals {
            let _ = writeln!(
                s,
                " SG_ {} : {}|{}@1{} ({},0) [{}|{}] \"{}\" {}",
                g.name,
                g.start,
                g.size,
                if g.signed { '-' } else { '+' },
                g.factor,
                g.min,
                limit(g.max),
                g.unit,
                m.receiver
            );
        }
        s.push('\n');
    }
}

/// The comments (`CM_`): the file's, the nodes', then each message's and its signals'.
fn render_comments(s: &mut String, v: Variant, msgs: &[Message], keyed: &str) {
    let _ = writeln!(
        s,
        "CM_ \"Gimbal HIL frame set, {}{keyed}: SYNC 0x080, feedback, command; period 1 ms. See \
         docs/protocol.md.\";",
        match v {
            Variant::Classic => "classic CAN 1 Mbit/s",
            Variant::Fd => "CAN FD 1 Mbit/s arbitration, 5 Mbit/s data",
        }
    );
    let _ = writeln!(
        s,
        "CM_ BU_ PLANT \"The plant emulator (or the gimbal's drives and sensors).\";"
    );
    let _ = writeln!(
        s,
        "CM_ BU_ CONTROLLER \"The motion controller under test.\";"
    );
    for m in msgs {
        let _ = writeln!(s, "CM_ BO_ {} \"{}\";", m.id, quote(&m.comment));
        for g in &m.signals {
            let _ = writeln!(s, "CM_ SG_ {} {} \"{}\";", m.id, g.name, quote(&g.comment));
        }
    }
}

/// The attributes: their definitions (`BA_DEF_`), defaults (`BA_DEF_DEF_`) and values
/// (`BA_`): the cycle time of every message and, on CAN FD, the bus type and frame formats.
fn render_attributes(s: &mut String, v: Variant, msgs: &[Message]) {
    s.push_str("BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 65535;\n");
    if v == Variant::Fd {
        s.push_str("BA_DEF_ \"BusType\" STRING ;\n");
        s.push_str(
            "BA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\
             \"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\
             \"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\
             \"ExtendedCAN_FD\";\n",
        );
    }
    s.push_str("BA_DEF_DEF_ \"GenMsgCycleTime\" 0;\n");
    if v == Variant::Fd {
        s.push_str("BA_DEF_DEF_ \"BusType\" \"CAN FD\";\n");
        s.push_str("BA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";\n");
        s.push_str("BA_ \"BusType\" \"CAN FD\";\n");
    }
    for m in msgs {
        let _ = writeln!(s, "BA_ \"GenMsgCycleTime\" BO_ {} 1;", m.id);
    }
    if v == Variant::Fd {
        for m in msgs {
            let _ = writeln!(
                s,
                "BA_ \"VFrameFormat\" BO_ {} {};",
                m.id,
                if m.fd { 14 } else { 0 }
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_fit_their_frames_without_overlap() {
        let sets = [
            messages(Variant::Classic),
            messages(Variant::Fd),
            with_mac(messages(Variant::Fd)),
        ];
        for msgs in sets {
            for m in msgs {
                let mut used = vec![false; usize::from(m.size) * 8];
                for g in &m.signals {
                    for b in g.start..g.start + g.size {
                        let b = b as usize;
                        assert!(b < used.len(), "{} {} beyond the frame", m.name, g.name);
                        assert!(!used[b], "{} {} overlaps", m.name, g.name);
                        used[b] = true;
                    }
                }
            }
        }
    }

    #[test]
    fn factors_print_exactly() {
        let t = dbc(Variant::Classic);
        assert!(t.contains("(0.0006866455078125,0)"), "{t}");
        assert!(t.contains("(0.00002384185791015625,0)"), "{t}");
        assert!(t.contains("BA_ \"GenMsgCycleTime\" BO_ 513 1;"));
        assert!(dbc(Variant::Fd).contains("BA_ \"VFrameFormat\" BO_ 384 14;"));
    }
}
