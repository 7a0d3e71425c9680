//! Worst-case frame lengths, bus load and worst-case response times of the frame set.
//!
//! # Frame length with worst-case bit stuffing
//!
//! Classic CAN, 11-bit identifier, n data bytes (Davis, Burns, Bril, Lukkien 2007, eq. 4 with
//! g = 34 bits exposed to stuffing):
//!
//! `bits = 47 + 8n + floor((34 + 8n - 1) / 4)`
//!
//! (34 + 8n stuffable bits: SOF, ID, RTR, IDE, r0, DLC, data, CRC; 13 unstuffed bits: CRC
//! delimiter, ACK slot and delimiter, EOF, the 3-bit intermission.) 0 bytes: 55 bits, 1 byte:
//! 65, 8 bytes: 135.
//!
//! CAN FD, 11-bit identifier, BRS set (ISO 11898-1:2015 frame format), split into the two
//! phases:
//!
//! * arbitration phase, at the nominal bitrate: SOF, ID (11), RRS, IDE, FDF, res, BRS = 17
//!   bits plus their worst-case dynamic stuff bits floor((17 - 1) / 4) = 4, plus ACK slot, ACK
//!   delimiter, EOF (7) and intermission (3) = 12 bits: 33 bits;
//! * data phase, at the data bitrate: ESI, DLC (4), 8n data bits, the rest of the dynamic stuff
//!   bits `floor((22 + 8n - 1) / 4) - 4` (the whole dynamically stuffed run SOF..data is
//!   22 + 8n bits; the 4 counted in the arbitration phase are the most it can hold), the stuff
//!   count (4), the CRC (17 bits for n <= 16, 21 above), its fixed stuff bits (one per 4 bits
//!   of stuff count + CRC: 6 for CRC-17, 7 for CRC-21) and the CRC delimiter.
//!
//! Counting the bits around the bitrate switch (BRS, CRC delimiter) whole in one phase is the
//! usual approximation (e.g. Bordoloi and Samii 2014, "The frame packing problem for CAN-FD");
//! it changes C by well under 1 us here.
//!
//! # Response times
//!
//! The revised CAN schedulability analysis (Davis et al. 2007, sections 3-4): per frame m,
//! blocking `B_m = max C_k` over lower-priority frames; busy period
//! `t_m = B_m + sum_{k in hp(m) + m} ceil((t_m + J_k) / T_k) C_k`; `Q_m = ceil((t_m + J_m) / T_m)`
//! instances; for q = 0..Q_m-1 the queueing delay
//! `w_m(q) = B_m + q C_m + sum_{k in hp(m)} ceil((w_m(q) + J_k + tau_bit) / T_k) C_k`, each
//! iterated to its fixed point; `R_m = max_q (J_m + w_m(q) - q T_m + C_m)`. Priorities by ID
//! (lower ID wins).

use serde::Serialize;

use super::protocol::SYNC_LEN;
use super::{Variant, COMMAND_ID, FD_COMMAND_ID, FD_FEEDBACK_ID, FEEDBACK_IDS, SYNC_ID};

/// Worst-case length of a classic data frame with an 11-bit ID and `n` bytes, bits.
pub fn classic_frame_bits(n: u32) -> u32 {
    47 + 8 * n + (34 + 8 * n - 1) / 4
}

/// Worst-case bits of a CAN FD frame with an 11-bit ID and `n` bytes (BRS set):
/// (arbitration-phase bits, data-phase bits). `n` must be a valid FD length.
pub fn fd_frame_bits(n: u32) -> (u32, u32) {
    let arbitration = 17 + 4 + 12;
    let dynamic_stuff = (22 + 8 * n - 1) / 4 - 4;
    let (crc, fixed_stuff) = if n <= 16 { (17, 6) } else { (21, 7) };
    let data = 5 + 8 * n + dynamic_stuff + 4 + crc + fixed_stuff + 1;
    (arbitration, data)
}

/// One frame's timing, for [`response_times`]: nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedFrame {
    /// The identifier (priority: lower wins).
    pub id: u32,
    /// Worst-case transmission time C.
    pub c_ns: u64,
    /// Period T.
    pub period_ns: u64,
    /// Queueing jitter J.
    pub jitter_ns: u64,
}

fn ceil_div(a: u64, b: u64) -> u64 {
    a.div_ceil(b)
}

/// Worst-case response times `R_i`, ns, in the order of `frames` (revised analysis, see the
/// module doc). `None` when the busy period does not end (the frames of at least that
/// priority load the bus fully) or exceeds 10^6 periods.
pub fn response_times(frames: &[TimedFrame], tau_bit_ns: u64) -> Vec<Option<u64>> {
    frames
        .iter()
        .map(|m| {
            let hp: Vec<&TimedFrame> = frames.iter().filter(|k| k.id < m.id).collect();
            let b = frames
                .iter()
                .filter(|k| k.id > m.id)
                .map(|k| k.c_ns)
                .max()
                .unwrap_or(0);
            let limit = m.period_ns.saturating_mul(1_000_000);
            // Busy period.
            let mut t = m.c_ns;
            loop {
                let next = b + hp
                    .iter()
                    .chain(std::iter::once(&m))
                    .map(|k| ceil_div(t + k.jitter_ns, k.period_ns) * k.c_ns)
                    .sum::<u64>();
                if next == t {
                    break;
                }
                if next > limit {
                    return None;
                }
                t = next;
            }
            let q_count = ceil_div(t + m.jitter_ns, m.period_ns).max(1);
            let mut r_max = 0;
            for q in 0..q_count {
                let mut w = b + q * m.c_ns;
                loop {
                    let next = b
                        + q * m.c_ns
                        + hp.iter()
                            .map(|k| ceil_div(w + k.jitter_ns + tau_bit_ns, k.period_ns) * k.c_ns)
                            .sum::<u64>();
                    if next == w {
                        break;
                    }
                    if next > limit {
                        return None;
                    }
                    w = next;
                }
                let r = (m.jitter_ns + w + m.c_ns).saturating_sub(q * m.period_ns);
                r_max = r_max.max(r);
            }
            Some(r_max)
        })
        .collect()
}

/// One frame of the bus-load table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameLoad {
    pub name: String,
    pub id: u32,
    pub bytes: u32,
    pub fd: bool,
    /// Worst-case bits at the nominal (arbitration) bitrate.
    pub arbitration_bits: u32,
    /// Worst-case bits at the data bitrate (0 for a classic frame).
    pub data_bits: u32,
    /// Worst-case transmission time C_i, us.
    pub c_us: f64,
    /// Worst-case response time R_i, us (None: unbounded).
    pub r_us: Option<f64>,
    /// Deadline (= period), us.
    pub deadline_us: f64,
    /// C_i / T_i, %.
    pub load_percent: f64,
}

/// The frame set's worst-case bus load.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BusLoad {
    pub variant: Variant,
    /// A keyed run's FD frame set: the feedback and command frames carry the 16-byte MAC.
    pub keyed: bool,
    /// Nominal (arbitration) bitrate, bit/s.
    pub bitrate: u64,
    /// Data bitrate of the FD frames, bit/s (= `bitrate` for classic).
    pub fd_bitrate: u64,
    pub period_us: f64,
    pub frames: Vec<FrameLoad>,
    /// Sum of C_i per period, us.
    pub total_us: f64,
    /// Sum of C_i / T_i, %.
    pub load_percent: f64,
    /// Every R_i <= its deadline.
    pub schedulable: bool,
}

/// The frames of one cycle: (name, ID, bytes, FD).
pub fn frame_set(v: Variant) -> Vec<(&'static str, u32, u32, bool)> {
    match v {
        Variant::Classic => vec![
            ("SYNC", SYNC_ID, u32::from(SYNC_LEN), false),
            ("Fb_A", FEEDBACK_IDS[0], 8, false),
            ("Fb_R", FEEDBACK_IDS[1], 8, false),
            ("Fb_P", FEEDBACK_IDS[2], 8, false),
            ("Cmd", COMMAND_ID, 8, false),
        ],
        Variant::Fd => vec![
            ("SYNC", SYNC_ID, u32::from(SYNC_LEN), false),
            ("Fb", FD_FEEDBACK_ID, 32, true),
            ("Cmd", FD_COMMAND_ID, 16, true),
        ],
    }
}

/// Bits of a time in ns at `bitrate`, rounded up.
fn bits_ns(bits: u32, bitrate: u64) -> u64 {
    ceil_div(u64::from(bits) * 1_000_000_000, bitrate.max(1))
}

/// Worst-case load of the variant's frame set, every frame periodic with `period_us`, no
/// jitter, deadline = period. `fd_bitrate` is used by FD frames only.
pub fn load(v: Variant, bitrate: u64, fd_bitrate: u64, period_us: u64) -> BusLoad {
    load_of(v, frame_set(v), bitrate, fd_bitrate, period_us)
}

/// [`load`] of a keyed run's CAN FD frame set: the feedback (48 bytes) and the command (32)
/// with their MAC.
pub fn load_keyed_fd(bitrate: u64, fd_bitrate: u64, period_us: u64) -> BusLoad {
    let mac = u32::from(super::protocol::FD_MAC_LEN);
    let frames = frame_set(Variant::Fd)
        .into_iter()
        .map(|(n, id, bytes, fd)| (n, id, if fd { bytes + mac } else { bytes }, fd))
        .collect();
    BusLoad {
        keyed: true,
        ..load_of(Variant::Fd, frames, bitrate, fd_bitrate, period_us)
    }
}

fn load_of(
    v: Variant,
    set: Vec<(&'static str, u32, u32, bool)>,
    bitrate: u64,
    fd_bitrate: u64,
    period_us: u64,
) -> BusLoad {
    let period_ns = period_us * 1000;
    let mut frames = Vec::new();
    let mut timed = Vec::new();
    for (name, id, bytes, fd) in set {
        let (arb, data) = if fd {
            fd_frame_bits(bytes)
        } else {
            (classic_frame_bits(bytes), 0)
        };
        let c_ns = bits_ns(arb, bitrate) + if fd { bits_ns(data, fd_bitrate) } else { 0 };
        timed.push(TimedFrame {
            id,
            c_ns,
            period_ns,
            jitter_ns: 0,
        });
        frames.push(FrameLoad {
            name: name.to_string(),
            id,
            bytes,
            fd,
            arbitration_bits: arb,
            data_bits: data,
            c_us: c_ns as f64 / 1000.0,
            r_us: None,
            deadline_us: period_us as f64,
            load_percent: 100.0 * c_ns as f64 / period_ns as f64,
        });
    }
    let r = response_times(&timed, bits_ns(1, bitrate));
    for (f, r) in frames.iter_mut().zip(r) {
        f.r_us = r.map(|r| r as f64 / 1000.0);
    }
    let total_ns: u64 = timed.iter().map(|t| t.c_ns).sum();
    BusLoad {
        variant: v,
        keyed: false,
        bitrate,
        fd_bitrate: if v == Variant::Fd {
            fd_bitrate
        } else {
            bitrate
        },
        period_us: period_us as f64,
        schedulable: frames
            .iter()
            .all(|f| f.r_us.is_some_and(|r| r <= f.deadline_us)),
        frames,
        total_us: total_ns as f64 / 1000.0,
        load_percent: 100.0 * total_ns as f64 / period_ns as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_frame_lengths() {
        assert_eq!(classic_frame_bits(8), 135);
        assert_eq!(classic_frame_bits(0), 55);
        assert_eq!(classic_frame_bits(1), 65);
        // Without stuffing an 8-byte frame is 111 bits (44 + 64 + 3 intermission).
        assert_eq!(classic_frame_bits(8) - (34 + 64 - 1) / 4, 111);
    }

    #[test]
    fn fd_frame_lengths() {
        // 32 bytes: 33 arbitration bits; 5 + 256 + 65 + 4 + 21 + 7 + 1 data bits.
        assert_eq!(fd_frame_bits(32), (33, 359));
        // 16 bytes: 5 + 128 + 33 + 4 + 17 + 6 + 1.
        assert_eq!(fd_frame_bits(16), (33, 194));
        assert_eq!(fd_frame_bits(8), (33, 5 + 64 + 17 + 4 + 17 + 6 + 1));
    }

    #[test]
    fn two_frames_by_hand() {
        // A (high) C = 135, B (low) C = 65, T = 1000, tau = 1.
        // R_A = B_A + C_A = 65 + 135 = 200; R_B: w = ceil((w + 1) / 1000) 135 = 135, R = 200.
        let f = [
            TimedFrame {
                id: 1,
                c_ns: 135,
                period_ns: 1000,
                jitter_ns: 0,
            },
            TimedFrame {
                id: 2,
                c_ns: 65,
                period_ns: 1000,
                jitter_ns: 0,
            },
        ];
        assert_eq!(response_times(&f, 1), vec![Some(200), Some(200)]);
        // With jitter 50 on A: R_A = 50 + 65 + 135; B sees A twice only if w + 50 + 1 > 1000.
        let mut g = f;
        g[0].jitter_ns = 50;
        assert_eq!(response_times(&g, 1), vec![Some(250), Some(200)]);
    }

    /// The example of Davis et al. 2007 (section 3): three frames of C = 1 ms, T = 2.5, 3.5,
    /// 3.5 ms; the original analysis gives R_C = 3 ms, the revised one 3.5 ms (the second
    /// instance in the busy period is the worst).
    #[test]
    fn davis_2007_example() {
        let mk = |id, t| TimedFrame {
            id,
            c_ns: 1_000_000,
            period_ns: t,
            jitter_ns: 0,
        };
        let f = [mk(1, 2_500_000), mk(2, 3_500_000), mk(3, 3_500_000)];
        let r = response_times(&f, 8_000);
        assert_eq!(r, vec![Some(2_000_000), Some(3_000_000), Some(3_500_000)]);
    }

    #[test]
    fn overload_is_unbounded() {
        let f = [TimedFrame {
            id: 1,
            c_ns: 1_001,
            period_ns: 1000,
            jitter_ns: 0,
        }];
        assert_eq!(response_times(&f, 1), vec![None]);
    }

    #[test]
    fn variant_loads() {
        let c = load(Variant::Classic, 1_000_000, 1_000_000, 1000);
        // The SYNC carries the 32-bit cycle counter: 4 bytes, 95 bits.
        assert_eq!(c.total_us, 95.0 + 4.0 * 135.0);
        assert!((c.load_percent - 63.5).abs() < 1e-9);
        assert!(c.schedulable);
        // The command, lowest priority, waits for everything else: 95 + 3 * 135 + 135.
        assert_eq!(c.frames[4].r_us, Some(635.0));
        let f = load(Variant::Fd, 1_000_000, 5_000_000, 1000);
        assert_eq!(f.frames[1].c_us, 33.0 + 359.0 * 0.2);
        assert!(f.load_percent < 28.0);
    }
}
