//! The byte codec of the loop's messages, for a transport that carries bytes (datagram
//! sockets, [`crate::datagram_link`]): [`SampleMsg`] and [`CommandMsg`] written field by
//! field, in declaration order, little-endian, no padding beyond the structs' own `reserved`.
//!
//! The encodings are [`SAMPLE_BYTES`] (168) and [`COMMAND_BYTES`] (104) bytes long, the sizes of
//! the `repr(C)` structs that iceoryx2 copies into shared memory, so every transport carries
//! the same number of bytes. Every bit of every field survives a round trip (NaN payloads and
//! signed zeros included). Nothing here allocates.

use crate::wire::{AxisCommand, AxisFeedback, CommandMsg, SampleMsg, AXES};

/// Bytes of an encoded [`SampleMsg`] (its `repr(C)` size).
pub const SAMPLE_BYTES: usize = 168;
/// Bytes of an encoded [`CommandMsg`] (its `repr(C)` size).
pub const COMMAND_BYTES: usize = 104;

/// Writes little-endian fields into a buffer, front to back.
struct Put<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Put<'_> {
    fn bytes<const N: usize>(&mut self, b: [u8; N]) {
        self.buf[self.pos..self.pos + N].copy_from_slice(&b);
        self.pos += N;
    }
    fn u64(&mut self, v: u64) {
        self.bytes(v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.bytes(v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.bytes(v.to_le_bytes());
    }
}

/// Reads little-endian fields from a buffer, front to back.
struct Take<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Take<'_> {
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut b = [0u8; N];
        b.copy_from_slice(&self.buf[self.pos..self.pos + N]);
        self.pos += N;
        b
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.bytes())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.bytes())
    }
}

/// Writes `s` into `buf` in field order, little-endian. No allocation.
pub fn encode_sample(s: &SampleMsg, buf: &mut [u8; SAMPLE_BYTES]) {
    let mut p = Put { buf, pos: 0 };
    p.u64(s.seq);
    p.u64(s.plant_time_ns);
    p.u64(s.sent_ns);
    for a in &s.axes {
        p.f64(a.angle_rad);
        p.f64(a.rate_rad_s);
        p.i64(a.encoder_counts);
        p.i64(a.gyro_lsb);
        p.u32(a.status);
        p.u32(a.present);
    }
    p.u32(s.flags);
    p.u32(s.crc);
    p.bytes(s.mac);
    debug_assert_eq!(p.pos, SAMPLE_BYTES);
}

/// Reads the sample that [`encode_sample`] wrote into `buf`. No allocation.
pub fn decode_sample(buf: &[u8; SAMPLE_BYTES]) -> SampleMsg {
    let mut t = Take { buf, pos: 0 };
    let seq = t.u64();
    let plant_time_ns = t.u64();
    let sent_ns = t.u64();
    let mut axes = [AxisFeedback::default(); AXES];
    for a in &mut axes {
        a.angle_rad = t.f64();
        a.rate_rad_s = t.f64();
        a.encoder_counts = t.i64();
        a.gyro_lsb = t.i64();
        a.status = t.u32();
        a.present = t.u32();
    }
    let flags = t.u32();
    let crc = t.u32();
    let mac = t.bytes();
    debug_assert_eq!(t.pos, SAMPLE_BYTES);
    SampleMsg {
        seq,
        plant_time_ns,
        sent_ns,
        axes,
        flags,
        crc,
        mac,
    }
}

/// Writes `c` into `buf` in field order, little-endian. No allocation.
pub fn encode_command(c: &CommandMsg, buf: &mut [u8; COMMAND_BYTES]) {
    let mut p = Put { buf, pos: 0 };
    p.u64(c.seq);
    p.u64(c.received_ns);
    p.u64(c.sent_ns);
    p.u64(c.compute_ns);
    p.u64(c.rx_gaps);
    p.u64(c.rx_duplicates);
    p.u64(c.rx_stale);
    for a in &c.axes {
        p.f64(a.u);
    }
    p.u32(c.crc);
    p.u32(c.reserved);
    p.bytes(c.mac);
    debug_assert_eq!(p.pos, COMMAND_BYTES);
}

/// Reads the command that [`encode_command`] wrote into `buf`. No allocation.
pub fn decode_command(buf: &[u8; COMMAND_BYTES]) -> CommandMsg {
    let mut t = Take { buf, pos: 0 };
    let seq = t.u64();
    let received_ns = t.u64();
    let sent_ns = t.u64();
    let compute_ns = t.u64();
    let rx_gaps = t.u64();
    let rx_duplicates = t.u64();
    let rx_stale = t.u64();
    let mut axes = [AxisCommand::default(); AXES];
    for a in &mut axes {
        a.u = t.f64();
    }
    let crc = t.u32();
    let reserved = t.u32();
    let mac = t.bytes();
    debug_assert_eq!(t.pos, COMMAND_BYTES);
    CommandMsg {
        seq,
        received_ns,
        sent_ns,
        compute_ns,
        rx_gaps,
        rx_duplicates,
        rx_stale,
        axes,
        crc,
        reserved,
        mac,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn encoded_sizes_match_the_shared_memory_payloads() {
        assert_eq!(std::mem::size_of::<SampleMsg>(), SAMPLE_BYTES);
        assert_eq!(std::mem::size_of::<CommandMsg>(), COMMAND_BYTES);
    }

    #[test]
    fn sample_round_trips_through_bytes() {
        let mut s = SampleMsg {
            seq: 7,
            plant_time_ns: u64::MAX - 3,
            sent_ns: 123_456_789,
            flags: SampleMsg::FLAG_LAST,
            crc: 0xdead_beef,
            mac: [0xa5; crate::wire::MAC_LEN],
            ..SampleMsg::default()
        };
        for (i, a) in s.axes.iter_mut().enumerate() {
            let k = i as f64 + 1.0;
            *a = AxisFeedback {
                angle_rad: -0.5 * k,
                rate_rad_s: f64::MIN_POSITIVE * k,
                encoder_counts: -(i as i64) - 100,
                gyro_lsb: i64::MIN + i as i64,
                status: 1 << i,
                present: i as u32 % 2,
            };
        }
        let mut buf = [0u8; SAMPLE_BYTES];
        encode_sample(&s, &mut buf);
        assert_eq!(&buf[..8], &7u64.to_le_bytes());
        assert_eq!(
            &buf[SAMPLE_BYTES - 20..SAMPLE_BYTES - 16],
            &0xdead_beefu32.to_le_bytes()
        );
        assert_eq!(&buf[SAMPLE_BYTES - 16..], &[0xa5; crate::wire::MAC_LEN]);
        assert_eq!(decode_sample(&buf), s);
    }

    #[test]
    fn command_round_trips_through_bytes() {
        let c = CommandMsg {
            seq: 1,
            received_ns: 2,
            sent_ns: 3,
            compute_ns: 4,
            rx_gaps: 5,
            rx_duplicates: 6,
            rx_stale: 7,
            axes: [
                AxisCommand { u: 1.5 },
                AxisCommand { u: -2.25 },
                AxisCommand { u: 1e-300 },
            ],
            crc: 0x1234_5678,
            reserved: 9,
            mac: [7; crate::wire::MAC_LEN],
        };
        let mut buf = [0u8; COMMAND_BYTES];
        encode_command(&c, &mut buf);
        assert_eq!(
            &buf[COMMAND_BYTES - 32..COMMAND_BYTES - 24],
            &1e-300f64.to_le_bytes()
        );
        assert_eq!(decode_command(&buf), c);
    }

    fn arb_f64() -> impl Strategy<Value = f64> {
        // Every bit pattern: NaNs with payloads, infinities, subnormals, -0.0.
        any::<u64>().prop_map(f64::from_bits)
    }

    prop_compose! {
        fn arb_axis_feedback()(
            angle_rad in arb_f64(),
            rate_rad_s in arb_f64(),
            encoder_counts in any::<i64>(),
            gyro_lsb in any::<i64>(),
            status in any::<u32>(),
            present in any::<u32>(),
        ) -> AxisFeedback {
            AxisFeedback { angle_rad, rate_rad_s, encoder_counts, gyro_lsb, status, present }
        }
    }

    prop_compose! {
        fn arb_sample()(
            seq in any::<u64>(),
            plant_time_ns in any::<u64>(),
            sent_ns in any::<u64>(),
            axes in [arb_axis_feedback(), arb_axis_feedback(), arb_axis_feedback()],
            flags in any::<u32>(),
            crc in any::<u32>(),
            mac in any::<[u8; crate::wire::MAC_LEN]>(),
        ) -> SampleMsg {
            SampleMsg { seq, plant_time_ns, sent_ns, axes, flags, crc, mac }
        }
    }

    prop_compose! {
        fn arb_command()(
            ints in any::<[u64; 7]>(),
            u in [arb_f64(), arb_f64(), arb_f64()],
            crc in any::<u32>(),
            reserved in any::<u32>(),
            mac in any::<[u8; crate::wire::MAC_LEN]>(),
        ) -> CommandMsg {
            CommandMsg {
                seq: ints[0],
                received_ns: ints[1],
                sent_ns: ints[2],
                compute_ns: ints[3],
                rx_gaps: ints[4],
                rx_duplicates: ints[5],
                rx_stale: ints[6],
                axes: u.map(|u| AxisCommand { u }),
                crc,
                reserved,
                mac,
            }
        }
    }

    fn sample_bits(s: &SampleMsg) -> Vec<u64> {
        let mut v = vec![s.seq, s.plant_time_ns, s.sent_ns];
        for a in &s.axes {
            v.extend([
                a.angle_rad.to_bits(),
                a.rate_rad_s.to_bits(),
                a.encoder_counts as u64,
                a.gyro_lsb as u64,
                u64::from(a.status),
                u64::from(a.present),
            ]);
        }
        v.extend([u64::from(s.flags), u64::from(s.crc)]);
        v.extend(s.mac.iter().map(|&b| u64::from(b)));
        v
    }

    fn command_bits(c: &CommandMsg) -> Vec<u64> {
        let mut v = vec![
            c.seq,
            c.received_ns,
            c.sent_ns,
            c.compute_ns,
            c.rx_gaps,
            c.rx_duplicates,
            c.rx_stale,
        ];
        v.extend(c.axes.iter().map(|a| a.u.to_bits()));
        v.extend([u64::from(c.crc), u64::from(c.reserved)]);
        v.extend(c.mac.iter().map(|&b| u64::from(b)));
        v
    }

    proptest! {
        #[test]
        fn every_sample_survives_bit_for_bit(s in arb_sample()) {
            let mut buf = [0u8; SAMPLE_BYTES];
            encode_sample(&s, &mut buf);
            let back = decode_sample(&buf);
            prop_assert_eq!(sample_bits(&back), sample_bits(&s));
            let mut again = [0u8; SAMPLE_BYTES];
            encode_sample(&back, &mut again);
            prop_assert_eq!(again, buf);
        }

        #[test]
        fn every_command_survives_bit_for_bit(c in arb_command()) {
            let mut buf = [0u8; COMMAND_BYTES];
            encode_command(&c, &mut buf);
            let back = decode_command(&buf);
            prop_assert_eq!(command_bits(&back), command_bits(&c));
            let mut again = [0u8; COMMAND_BYTES];
            encode_command(&back, &mut again);
            prop_assert_eq!(again, buf);
        }
    }
}
