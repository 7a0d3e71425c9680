//! `hil dbc` and `hil busload`: the CAN frame protocol's DBC file and its worst-case bus load.

use std::io::{self, Write};

use serde::Serialize;

use transport::can::busload::{load, BusLoad};
use transport::can::protocol::{
    encode_command, encode_sample, FieldSaturations, TxCounters, DEMAND_LSB, DEMAND_RAW_MAX,
    ENCODER_RESOLUTION_DEG, FD_DEMAND_LSB, FD_DEMAND_RAW_MAX, GYRO_RESOLUTION_DPS, I24_MAX,
    Q_ENC_RAD, Q_GYRO_RAD,
};
use transport::can::Variant;
use transport::wire::{AxisFeedback, CommandMsg, SampleMsg, AXES};

use scenarios::plan::{plan, RunFilter};
use scenarios::Scenario;
use sim::runner::{run_lockstep_over, TraceRow, Wire};

/// The DBC text of the classic (`fd = false`) or CAN FD frame set; `mac`: a keyed run's FD
/// frame set (each feedback and command frame with its MAC).
pub fn dbc_text(fd: bool, mac: bool) -> String {
    match (fd, mac) {
        (true, true) => transport::can::dbc::dbc_fd_mac(),
        (true, false) => transport::can::dbc::dbc(Variant::Fd),
        (false, _) => transport::can::dbc::dbc(Variant::Classic),
    }
}

/// Both variants' bus load.
#[derive(Debug, Clone, Serialize)]
pub struct BusLoadReport {
    pub classic: BusLoad,
    pub fd: BusLoad,
    /// A keyed run's FD frame set (each feedback and command frame with its MAC).
    pub fd_mac: BusLoad,
}

/// Classic at `bitrate`; FD at `bitrate` (arbitration) and `fd_bitrate` (data).
pub fn busload(bitrate: u64, fd_bitrate: u64, period_us: u64) -> BusLoadReport {
    BusLoadReport {
        classic: load(Variant::Classic, bitrate, fd_bitrate, period_us),
        fd: load(Variant::Fd, bitrate, fd_bitrate, period_us),
        fd_mac: transport::can::busload::load_keyed_fd(bitrate, fd_bitrate, period_us),
    }
}

fn mbit(b: u64) -> String {
    format!("{}", b as f64 / 1e6)
}

/// Prints one table per variant.
pub fn print_busload(out: &mut impl Write, r: &BusLoadReport) -> io::Result<()> {
    for l in [&r.classic, &r.fd, &r.fd_mac] {
        match l.variant {
            Variant::Classic => writeln!(
                out,
                "classic CAN at {} Mbit/s, period {} us, worst-case bit stuffing",
                mbit(l.bitrate),
                l.period_us
            )?,
            Variant::Fd => writeln!(
                out,
                "CAN FD at {}/{} Mbit/s (arbitration/data), period {} us, worst-case bit stuffing{}",
                mbit(l.bitrate),
                mbit(l.fd_bitrate),
                l.period_us,
                if l.keyed {
                    ", a keyed run (the feedback and the command with their 16-byte MAC)"
                } else {
                    ""
                }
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

/// What a scenario reaches, against the CAN frame set's fields: the largest magnitudes over a
/// lockstep run of each of its runs (first seed, over the direct wire: the plant's own values,
/// before any CAN saturation), per axis A, R, P, and how many periods would be sent saturated.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ReachableRanges {
    /// Largest |measured angle|, deg.
    pub max_abs_angle_deg: [f64; AXES],
    /// Largest |measured rate|, deg/s.
    pub max_abs_rate_dps: [f64; AXES],
    /// Largest |u|, drive units.
    pub max_abs_u: [f64; AXES],
    /// Periods with a value beyond its field, per field and axis.
    pub saturations: FieldSaturations,
}

/// Why [`reachable_ranges`] could not run the scenario.
#[derive(Debug, thiserror::Error)]
pub enum RangeCheckError {
    #[error(transparent)]
    Plan(#[from] scenarios::plan::PlanError),
    #[error(transparent)]
    Run(#[from] sim::runner::RunError),
}

/// Runs each run of `s` (first seed) in lockstep over the direct wire and measures the
/// reachable ranges against the `v` frame set (the values are encoded with the protocol's
/// fixed resolutions, as the CAN wire would).
pub fn reachable_ranges(s: &Scenario, v: Variant) -> Result<ReachableRanges, RangeCheckError> {
    let filter = RunFilter {
        controllers: Vec::new(),
        seeds: s.seeds.first().map(|&x| vec![x]),
    };
    let mut r = ReachableRanges::default();
    let mut tx = TxCounters::default();
    for p in plan(s, &filter)? {
        let rec = run_lockstep_over(&p, Wire::Direct)?;
        tally_rows(v, &rec.rows, &mut r, &mut tx);
    }
    r.saturations = tx.saturations;
    Ok(r)
}

/// The ranges of `rows` (a run's trace) against the `v` frame set.
pub fn ranges_of_rows(v: Variant, rows: &[TraceRow]) -> ReachableRanges {
    let mut r = ReachableRanges::default();
    let mut tx = TxCounters::default();
    tally_rows(v, rows, &mut r, &mut tx);
    r.saturations = tx.saturations;
    r
}

fn tally_rows(v: Variant, rows: &[TraceRow], r: &mut ReachableRanges, tx: &mut TxCounters) {
    for row in rows {
        let mut sample = SampleMsg {
            seq: row.k,
            ..SampleMsg::default()
        };
        let mut cmd = CommandMsg {
            seq: row.k,
            ..CommandMsg::default()
        };
        for (i, a) in row.axes.iter().enumerate() {
            let Some(a) = a else { continue };
            let (angle, rate) = (a.plant.measured_angle_rad, a.plant.measured_rate_rad_s);
            let u = a.step.output.u;
            r.max_abs_angle_deg[i] = r.max_abs_angle_deg[i].max(angle.to_degrees().abs());
            r.max_abs_rate_dps[i] = r.max_abs_rate_dps[i].max(rate.to_degrees().abs());
            r.max_abs_u[i] = r.max_abs_u[i].max(u.abs());
            sample.axes[i] = AxisFeedback {
                angle_rad: angle,
                rate_rad_s: rate,
                encoder_counts: (angle / Q_ENC_RAD).round() as i64,
                gyro_lsb: (rate / Q_GYRO_RAD).round() as i64,
                status: 0,
                present: 1,
            };
            cmd.axes[i].u = u;
        }
        let _ = encode_sample(v, &sample, tx);
        let _ = encode_command(v, &cmd, tx);
    }
}

/// One warning per field and axis that `r` saturates (empty when everything fits).
pub fn range_warnings(v: Variant, r: &ReachableRanges) -> Vec<String> {
    let (enc, gyro, u) = match v {
        Variant::Classic => (
            I24_MAX as f64 * ENCODER_RESOLUTION_DEG,
            I24_MAX as f64 * GYRO_RESOLUTION_DPS,
            f64::from(DEMAND_RAW_MAX) * DEMAND_LSB,
        ),
        Variant::Fd => (
            f64::from(i32::MAX) * ENCODER_RESOLUTION_DEG,
            f64::from(i32::MAX) * GYRO_RESOLUTION_DPS,
            f64::from(FD_DEMAND_RAW_MAX) * FD_DEMAND_LSB,
        ),
    };
    let s = &r.saturations;
    let mut out = Vec::new();
    for (i, ax) in plant_emulator::Axis::NAMES.iter().enumerate() {
        for (what, n, max, lim, unit) in [
            (
                "angle",
                s.encoder_counts[i],
                r.max_abs_angle_deg[i],
                enc,
                "deg",
            ),
            ("rate", s.gyro_lsb[i], r.max_abs_rate_dps[i], gyro, "deg/s"),
            ("demand u", s.demand[i], r.max_abs_u[i], u, "drive units"),
        ] {
            if n > 0 {
                out.push(format!(
                    "axis {ax}: the {what} reaches {max:.1} {unit}, beyond the {} CAN field \
                     (+/-{lim:.2} {unit}): {n} periods are sent saturated",
                    v.name()
                ));
            }
        }
    }
    out
}

/// `hil check --wire WIRE`: the range warnings of `s` over `wire` (`direct`: none).
pub fn check_wire(s: &Scenario, wire: &str) -> Result<Vec<String>, RangeCheckError> {
    let v = match wire {
        "can" => Variant::Classic,
        "can-fd" => Variant::Fd,
        _ => return Ok(Vec::new()),
    };
    Ok(range_warnings(v, &reachable_ranges(s, v)?))
}
