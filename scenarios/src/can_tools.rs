//! `hil dbc` and `hil busload`: the CAN frame protocol's DBC file and its worst-case bus load.

use std::io::{self, Write};

use serde::Serialize;

use bridge::can::busload::{load, BusLoad};
use bridge::can::Variant;

/// The DBC text of the classic (`fd = false`) or CAN FD frame set.
pub fn dbc_text(fd: bool) -> String {
    bridge::can::dbc::dbc(if fd { Variant::Fd } else { Variant::Classic })
}

/// Both variants' bus load.
#[derive(Debug, Clone, Serialize)]
pub struct BusLoadReport {
    pub classic: BusLoad,
    pub fd: BusLoad,
}

/// Classic at `bitrate`; FD at `bitrate` (arbitration) and `fd_bitrate` (data).
pub fn busload(bitrate: u64, fd_bitrate: u64, period_us: u64) -> BusLoadReport {
    BusLoadReport {
        classic: load(Variant::Classic, bitrate, fd_bitrate, period_us),
        fd: load(Variant::Fd, bitrate, fd_bitrate, period_us),
    }
}

fn mbit(b: u64) -> String {
    format!("{}", b as f64 / 1e6)
}

/// Prints one table per variant.
pub fn print_busload(out: &mut impl Write, r: &BusLoadReport) -> io::Result<()> {
    for l in [&r.classic, &r.fd] {
        match l.variant {
            Variant::Classic => writeln!(
                out,
                "classic CAN at {} Mbit/s, period {} us, worst-case bit stuffing",
                mbit(l.bitrate),
                l.period_us
            )?,
            Variant::Fd => writeln!(
                out,
                "CAN FD at {}/{} Mbit/s (arbitration/data), period {} us, worst-case bit stuffing",
                mbit(l.bitrate),
                mbit(l.fd_bitrate),
                l.period_us
            )?,
        }
        writeln!(
            out,
            "{:<6} {:>5} {:>5} {:>12} {:>8} {:>8} {:>9} {:>7}",
            "frame", "ID", "bytes", "bits", "C_i us", "R_i us", "deadline", "load %"
        )?;
        for f in &l.frames {
            let bits = if f.fd {
                format!("{}+{}", f.arbitration_bits, f.data_bits)
            } else {
                f.arbitration_bits.to_string()
            };
            let r = f
                .r_us
                .map_or_else(|| "unbounded".to_string(), |r| format!("{r:.1}"));
            writeln!(
                out,
                "{:<6} {:>#5x} {:>5} {:>12} {:>8.1} {:>8} {:>9.0} {:>7.2}",
                f.name, f.id, f.bytes, bits, f.c_us, r, f.deadline_us, f.load_percent
            )?;
        }
        writeln!(
            out,
            "total  {:.1} us per period, load {:.2} %, {}\n",
            l.total_us,
            l.load_percent,
            if l.schedulable {
                "every R_i within its deadline"
            } else {
                "NOT schedulable"
            }
        )?;
    }
    Ok(())
}
