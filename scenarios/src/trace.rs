//! The trace: one CSV row per period and run, the same columns for `hil sim` and `hil run`.
//!
//! Floats are written with Rust's shortest round-trip formatting, so a trace read back gives
//! the exact f64 values, and two traces are equal as files exactly when the runs are equal bit
//! for bit.

use std::io::{self, Write};

use crate::doc::AxisName;
use crate::runner::TraceRow;

/// Per-axis columns, in order; each is prefixed with the axis name (`A_angle_rad`).
pub const AXIS_COLUMNS: [&str; 18] = [
    "ref_rad",
    "ref_rad_s",
    "angle_rad",
    "rate_rad_s",
    "meas_angle_rad",
    "meas_rate_rad_s",
    "encoder_counts",
    "current_a",
    "u",
    "u_eq",
    "u_sw",
    "s",
    "kbar",
    "d_bound",
    "d0h",
    "d1h",
    "d2h",
    "status",
];

/// Writes trace rows for a fixed set of axes.
#[derive(Debug)]
pub struct TraceWriter<W: Write> {
    out: W,
    axes: Vec<AxisName>,
}

impl<W: Write> TraceWriter<W> {
    /// Writes the header: `run,seed,k,t_s` then the axis columns of every axis in `axes`.
    pub fn new(mut out: W, axes: &[AxisName]) -> io::Result<Self> {
        write!(out, "run,seed,k,t_s")?;
        for a in axes {
            for c in AXIS_COLUMNS {
                write!(out, ",{}_{c}", a.as_str())?;
            }
        }
        writeln!(out)?;
        Ok(Self {
            out,
            axes: axes.to_vec(),
        })
    }

    /// Appends the rows of one run.
    pub fn write_run(&mut self, run: usize, seed: u64, rows: &[TraceRow]) -> io::Result<()> {
        for r in rows {
            write!(self.out, "{run},{seed},{},{}", r.k, r.t_ns as f64 * 1e-9)?;
            for a in &self.axes {
                match &r.axes[a.index()] {
                    Some(x) => {
                        let (p, s, o) = (&x.plant, &x.step, &x.step.output);
                        let t = &o.terms;
                        write!(
                            self.out,
                            ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                            s.reference.pos_rad,
                            s.reference.vel_rad_s,
                            p.angle_rad,
                            p.rate_rad_s,
                            p.measured_angle_rad,
                            p.measured_rate_rad_s,
                            p.encoder_counts,
                            p.current_a,
                            o.u,
                            t.u_eq,
                            t.u_sw,
                            t.s,
                            t.kbar,
                            t.d_bound,
                            t.d_hat[0],
                            t.d_hat[1],
                            t.d_hat[2],
                            p.status
                        )?;
                    }
                    None => {
                        for _ in AXIS_COLUMNS {
                            write!(self.out, ",")?;
                        }
                    }
                }
            }
            writeln!(self.out)?;
        }
        Ok(())
    }

    /// Flushes what is buffered to the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}
