//! The command side of the frame set: [`encode_command`] turns a [`CommandMsg`] into the
//! command frame, [`CommandDecoder`] checks its CRC (over the cycle it answers) and echo and
//! decodes it, so a late command is never taken for the current one.

use super::*;
use crate::can::{CanError, Frame, Variant, COMMAND_ID, FD_COMMAND_ID};
use crate::wire::{AxisCommand, CommandMsg, AXES};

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

/// The echo a command for cycle `k` carries: `k mod 2^echo_bits(v)`.
pub fn echo_of(v: Variant, k: u64) -> u32 {
    (k & ((1u64 << echo_bits(v)) - 1)) as u32
}

/// Bits of the cycle index a command echoes: [`CLASSIC_ECHO_BITS`] or [`FD_ECHO_BITS`].
pub const fn echo_bits(v: Variant) -> u32 {
    match v {
        Variant::Classic => CLASSIC_ECHO_BITS,
        Variant::Fd => FD_ECHO_BITS,
    }
}

/// The echo field of a command payload (byte 1 bits 4-7; FD: plus bytes 14-15 as bits 4-19).
fn read_echo(v: Variant, p: &[u8]) -> u32 {
    let lo = u32::from(p[1] >> 4);
    match v {
        Variant::Classic => lo,
        Variant::Fd => lo | u32::from(u16::from_le_bytes([p[14], p[15]])) << 4,
    }
}

/// The command frame of `c`: echo = the low bits of `c.seq` (4 classic, 20 FD), the CRC over
/// the Data ID, the cycle `c.seq mod 2^32` and the payload, the demands scaled and saturated.
pub fn encode_command(v: Variant, c: &CommandMsg, counters: &mut TxCounters) -> Frame {
    let echo = echo_of(v, c.seq);
    let lo = ((echo & 0xf) as u8) << 4;
    for (i, a) in c.axes.iter().enumerate() {
        // Beyond the largest raw value after rounding (NaN sends 0, not counted).
        let raw = match v {
            Variant::Classic => (a.u / DEMAND_LSB).round().abs() > f64::from(DEMAND_RAW_MAX),
            Variant::Fd => (a.u / FD_DEMAND_LSB).round().abs() > f64::from(FD_DEMAND_RAW_MAX),
        };
        counters.saturations.demand[i] += u64::from(raw);
    }
    match v {
        Variant::Classic => {
            let mut p = [0u8; 8];
            p[1] = bump(&mut counters.command) | lo;
            for (i, a) in c.axes.iter().enumerate() {
                p[2 + 2 * i..4 + 2 * i].copy_from_slice(&demand_raw(a.u).to_le_bytes());
            }
            p[0] = command_crc(COMMAND_ID, c.seq, &p);
            Frame::new(COMMAND_ID, &p, false)
        }
        Variant::Fd => {
            let mut p = [0u8; FD_COMMAND_LEN as usize];
            p[1] = bump(&mut counters.command) | lo;
            for (i, a) in c.axes.iter().enumerate() {
                p[2 + 4 * i..6 + 4 * i].copy_from_slice(&fd_demand_raw(a.u).to_le_bytes());
            }
            p[14..16].copy_from_slice(&((echo >> 4) as u16).to_le_bytes());
            p[0] = command_crc(FD_COMMAND_ID, c.seq, &p);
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
///
/// Which cycle a command answers: the controller answers cycles in order, so a command
/// received while the plant waits for cycle k answers some cycle j with `floor <= j <= k`,
/// `floor` one past the last accepted command's cycle (the first cycle waited for before
/// any; a second answer to the last accepted cycle is late as well). Its echo gives j modulo 2^4 (classic) or 2^20 (FD), and its CRC covers the full
/// `j mod 2^32`. The command is accepted only when k is the *only* cycle of that window
/// with the frame's echo and a matching CRC; a command whose CRC fits an earlier cycle of
/// the window is late (refused: `echo_mismatches`), also when it fits k too (ambiguous, after
/// an outage of 16 or more cycles in classic CAN: refused, counted in `ambiguous_commands`
/// as well; the plant holds its previous command until a command is unambiguous again). A
/// refused command that fits an earlier cycle e moves the window's start past e (the next
/// command answers a later cycle), so the window shrinks back after an outage and the
/// decoder re-arms (measured, classic: at once after outages up to 1,000 cycles; 93
/// commands refused after 4,096, 685 after 65,536; FD: at once up to 2^20). So a command for an earlier cycle is never
/// accepted after any outage (back to [`MAX_ALIAS_CANDIDATES`] echo periods: 17.5 min at 1 ms
/// in classic CAN, 2^32 periods in FD, where the CRC's k mod 2^32 repeats).
#[derive(Debug, Clone)]
pub struct CommandDecoder {
    variant: Variant,
    alive: Option<u8>,
    /// The earliest cycle a next command can answer.
    floor: Option<u64>,
    stats: RxStats,
    /// A keyed run's key: its FD command frames carry the MAC ([`seal_fd_frame`]).
    key: Option<crate::wire::LinkKey>,
}

impl CommandDecoder {
    pub fn new(v: Variant) -> Self {
        Self {
            variant: v,
            alive: None,
            floor: None,
            stats: RxStats::default(),
            key: None,
        }
    }

    /// Expects the MAC of `key` on the FD command frames, over the cycle the plant waits for
    /// (a keyed run's; classic CAN has no room for one: ignored there).
    pub fn with_key(mut self, key: Option<crate::wire::LinkKey>) -> Self {
        self.key = key.filter(|_| self.variant == Variant::Fd);
        self
    }

    /// What was counted so far (`echo_mismatches`: stale or early commands).
    pub fn stats(&self) -> RxStats {
        self.stats
    }

    /// The earliest cycle j of the window `floor - 1 .. k` (k excluded) with echo `echo`
    /// whose command CRC matches the frame, looking at most [`MAX_ALIAS_CANDIDATES`] cycles
    /// with that echo back from k.
    fn earliest_match(&self, id: u32, p: &[u8], k: u64, echo: u32) -> Option<u64> {
        let m = 1u64 << echo_bits(self.variant);
        // From the last accepted command's cycle (a second answer to it is late too).
        let floor = self.floor.map_or(k, |f| f.saturating_sub(1));
        // The latest cycle j < k with j mod m == echo.
        let back = k.wrapping_sub(u64::from(echo)) % m;
        let top = k.checked_sub(if back == 0 { m } else { back })?;
        if top < floor {
            return None;
        }
        let n = ((top - floor) / m).min(MAX_ALIAS_CANDIDATES - 1);
        let mut j = top - n * m;
        loop {
            if command_crc(id, j, p) == p[0] {
                return Some(j);
            }
            if j == top {
                return None;
            }
            j += m;
        }
    }

    /// Takes one received frame while the plant waits for the answer to cycle
    /// `expected_seq`. `Ok(Some(cmd))` with `cmd.seq = expected_seq` and the decoded demands
    /// (the timing fields 0); `Ok(None)` for SYNC and feedback frames (the other direction);
    /// `Err` when the frame is not used: wrong length, CRC, repeated or out-of-range alive
    /// counter, or a command for another cycle (see the type's documentation).
    pub fn push(&mut self, f: &Frame, expected_seq: u64) -> Result<Option<CommandMsg>, CanError> {
        let (id, body_len) = match self.variant {
            Variant::Classic => (COMMAND_ID, 8),
            Variant::Fd => (FD_COMMAND_ID, FD_COMMAND_LEN),
        };
        let len = body_len + if self.key.is_some() { FD_MAC_LEN } else { 0 };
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
        self.floor.get_or_insert(expected_seq);
        let p = &f.payload()[..usize::from(body_len)];
        let echo = read_echo(self.variant, p);
        let expected = echo_of(self.variant, expected_seq);
        let fits_k = echo == expected && command_crc(id, expected_seq, p) == p[0];
        let earlier = self.earliest_match(id, p, expected_seq, echo);
        if !fits_k && earlier.is_none() {
            // Fits no cycle it could answer: corrupted.
            self.stats.crc_errors += 1;
            return Err(CanError::Crc {
                id,
                computed: command_crc(id, expected_seq, p),
                received: p[0],
            });
        }
        // A keyed run's command counts only with the MAC of a cycle it fits (this one, or the
        // earlier one it is late for): one the key did not make, or made for another cycle,
        // moves nothing, not even the alive counter or the window.
        if let Some(key) = &self.key {
            let of_k = fits_k && fd_mac_ok(key, f, expected_seq);
            if !of_k && !earlier.is_some_and(|e| fd_mac_ok(key, f, e)) {
                self.stats.forged_frames += 1;
                return Err(CanError::Forged { id });
            }
        }
        check_alive(&mut self.stats, &mut self.alive, id, p[1] & 0xf)?;
        if let Some(e) = earlier {
            // A late command (or one that fits an earlier cycle as well as this one). It
            // answers cycle e or a later one, so the next command answers a cycle after e:
            // the window shrinks (re-arming after an outage).
            self.floor = Some(self.floor.map_or(e + 1, |f| f.max(e + 1)));
            self.stats.echo_mismatches += 1;
            if fits_k {
                self.stats.ambiguous_commands += 1;
            }
            return Err(CanError::Echo {
                id,
                expected,
                got: echo,
            });
        }
        self.floor = Some(expected_seq + 1);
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
