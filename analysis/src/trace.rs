//! The trace: one CSV row per period and run, the same columns for `hil sim` and `hil run`.
//!
//! Floats are written with Rust's shortest round-trip formatting, so a trace read back gives
//! the exact f64 values, and two traces are equal as files exactly when the runs are equal bit
//! for bit.
//!
//! A value the harness did not get is an empty cell, never a zero: a period whose controller
//! telemetry is missing (a skipped stale sample, a lost record) has empty reference, `u` and
//! law-term cells; a period whose plant truth is missing has every axis cell empty.
//! [`TraceReader`] reads a trace back one row at a time (constant memory), up to its last whole
//! row, and [`metrics_from_trace`] computes the tracking metrics from it.

use std::collections::BTreeMap;
use std::io::{self, BufRead, Write};

use transport::wire::AXES;

use crate::metrics::{
    axis_metrics, AxisMetrics, EffortSpec, MetricSample, MetricsAccumulator, Pass,
};
use scenarios::doc::{Axis, MetricWindows};
use scenarios::plan::RunPlan;
use sim::runner::{RunRecord, TraceRow};

/// Per-axis columns, in order; each is prefixed with the axis name (`A_angle_rad`). `u` is what
/// the controller demanded, `applied_u` what the plant's drive was given over the period
/// (the held command, zero in the safe state, after the actuator faults): the two differ
/// whenever the plant did not take the controller's command.
pub const AXIS_COLUMNS: [&str; 19] = [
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
    "applied_u",
];

/// Writes trace rows for a fixed set of axes.
#[derive(Debug)]
pub struct TraceWriter<W: Write> {
    out: W,
    axes: Vec<Axis>,
}

impl<W: Write> TraceWriter<W> {
    /// Writes the header: `run,seed,k,t_s` then the axis columns of every axis in `axes`.
    pub fn new(mut out: W, axes: &[Axis]) -> io::Result<Self> {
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
                    Some(x) if r.missing_telemetry => {
                        // The plant's columns; the controller's are missing, not zero.
                        let p = &x.plant;
                        write!(
                            self.out,
                            ",,,{},{},{},{},{},{},,,,,,,,,,{},{}",
                            p.angle_rad,
                            p.rate_rad_s,
                            p.measured_angle_rad,
                            p.measured_rate_rad_s,
                            p.encoder_counts,
                            p.current_a,
                            p.status,
                            x.applied_u
                        )?;
                    }
                    Some(x) => {
                        let (p, s, o) = (&x.plant, &x.step, &x.step.output);
                        let t = &o.terms;
                        write!(
                            self.out,
                            ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
                            p.status,
                            x.applied_u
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

/// One axis of a row read back: what the metrics need. A `None` was an empty cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadAxis {
    pub ref_rad: Option<f64>,
    pub ref_rad_s: Option<f64>,
    pub angle_rad: f64,
    pub rate_rad_s: f64,
    pub u: Option<f64>,
}

/// One row read back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadRow {
    pub run: usize,
    pub k: u64,
    /// The period's plant time, ns (exact: recovered from the shortest round-trip `t_s`).
    pub t_ns: u64,
    /// `None`: the axis is not in the trace, or the row has no truth for it.
    pub axes: [Option<ReadAxis>; AXES],
}

/// Reads a trace written by [`TraceWriter`] one row at a time. A last line without its newline
/// (a trace cut by a crash or a full disk) is not a row: reading stops before it and
/// [`TraceReader::truncated`] says so.
#[derive(Debug)]
pub struct TraceReader<R: BufRead> {
    input: R,
    /// Per axis, the columns of `ref_rad`, `ref_rad_s`, `angle_rad`, `rate_rad_s`, `u`.
    cols: [Option<[usize; 5]>; AXES],
    line: String,
    /// Data rows read so far (the header not counted).
    pub rows: u64,
    /// The trace ended in a partial line.
    pub truncated: bool,
}

fn bad(what: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, what)
}

impl<R: BufRead> TraceReader<R> {
    /// Reads the header.
    pub fn new(mut input: R) -> io::Result<Self> {
        let mut line = String::new();
        input.read_line(&mut line)?;
        let header: Vec<&str> = line.trim_end_matches('\n').split(',').collect();
        if header.get(..4) != Some(&["run", "seed", "k", "t_s"][..]) {
            return Err(bad(format!("not a trace header: {:?}", line.trim_end())));
        }
        let mut cols = [None; AXES];
        for a in [Axis::A, Axis::R, Axis::P] {
            let find = |c: &str| {
                let name = format!("{}_{c}", a.as_str());
                header.iter().position(|h| *h == name)
            };
            if let (Some(r), Some(rs), Some(y), Some(v), Some(u)) = (
                find("ref_rad"),
                find("ref_rad_s"),
                find("angle_rad"),
                find("rate_rad_s"),
                find("u"),
            ) {
                cols[a.index()] = Some([r, rs, y, v, u]);
            }
        }
        Ok(TraceReader {
            input,
            cols,
            line: String::new(),
            rows: 0,
            truncated: false,
        })
    }

    /// The next whole row; `None` at the end (or before a partial last line).
    pub fn next_row(&mut self) -> io::Result<Option<ReadRow>> {
        self.line.clear();
        if self.input.read_line(&mut self.line)? == 0 {
            return Ok(None);
        }
        if !self.line.ends_with('\n') {
            self.truncated = true;
            return Ok(None);
        }
        let row_no = self.rows + 1;
        let cells: Vec<&str> = self.line.trim_end_matches('\n').split(',').collect();
        let num = |i: usize| -> io::Result<Option<f64>> {
            match cells.get(i).copied() {
                None | Some("") => Ok(None),
                Some(c) => c
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|e| bad(format!("trace row {row_no}, column {}: {c:?}: {e}", i + 1))),
            }
        };
        let int = |i: usize| -> io::Result<u64> {
            cells
                .get(i)
                .and_then(|c| c.parse::<u64>().ok())
                .ok_or_else(|| {
                    bad(format!(
                        "trace row {row_no}, column {}: not an integer",
                        i + 1
                    ))
                })
        };
        let run = int(0)? as usize;
        let k = int(2)?;
        let t_s = num(3)?.ok_or_else(|| bad(format!("trace row {row_no}: no t_s")))?;
        let mut axes = [None; AXES];
        for (slot, cols) in axes.iter_mut().zip(self.cols) {
            let Some([r, rs, y, v, u]) = cols else {
                continue;
            };
            if let (Some(angle_rad), Some(rate_rad_s)) = (num(y)?, num(v)?) {
                *slot = Some(ReadAxis {
                    ref_rad: num(r)?,
                    ref_rad_s: num(rs)?,
                    angle_rad,
                    rate_rad_s,
                    u: num(u)?,
                });
            }
        }
        self.rows += 1;
        Ok(Some(ReadRow {
            run,
            k,
            t_ns: (t_s * 1e9).round() as u64,
            axes,
        }))
    }
}

/// The tracking metrics of every axis with a reference in `plan`, and the time of the first
/// non-finite state or command, computed from a trace read back twice from `open()` (the two
/// passes of [`MetricsAccumulator`]): constant memory at any length, and equal bit for bit to
/// the metrics of the same rows in memory ([`record_metrics`]). A period
/// whose reference (telemetry) or truth is missing is left out.
pub fn metrics_from_trace<R: BufRead>(
    mut open: impl FnMut() -> io::Result<R>,
    plan: &RunPlan,
    windows: &MetricWindows,
) -> io::Result<(BTreeMap<Axis, AxisMetrics>, Option<f64>)> {
    let mut accs: Vec<(Axis, MetricsAccumulator)> = [Axis::A, Axis::R, Axis::P]
        .into_iter()
        .filter_map(|name| {
            let (_, _, reference) = plan.laws[name.index()].as_ref()?;
            Some((
                name,
                MetricsAccumulator::new(reference, plan.duration_s, windows)
                    .with_effort(EffortSpec::of_plan(plan, name.index())),
            ))
        })
        .collect();
    let mut diverged_at_s = None;
    for pass in [Pass::First, Pass::Second] {
        let mut reader = TraceReader::new(open()?)?;
        while let Some(row) = reader.next_row()? {
            if pass == Pass::First && diverged_at_s.is_none() {
                let bad = row.axes.iter().flatten().any(|a| {
                    !(a.angle_rad.is_finite()
                        && a.rate_rad_s.is_finite()
                        && a.u.is_none_or(f64::is_finite))
                });
                if bad {
                    diverged_at_s = Some(row.t_ns as f64 * 1e-9);
                }
            }
            for (name, acc) in accs.iter_mut() {
                let Some(a) = row.axes[name.index()] else {
                    continue;
                };
                let (Some(ref_rad), Some(ref_rad_s)) = (a.ref_rad, a.ref_rad_s) else {
                    continue;
                };
                acc.push(
                    pass,
                    &MetricSample {
                        t_ns: row.t_ns,
                        ref_rad,
                        ref_rad_s,
                        angle_rad: a.angle_rad,
                        rate_rad_s: a.rate_rad_s,
                        // With the reference, the telemetry and its command are there.
                        u: a.u.unwrap_or(f64::NAN),
                    },
                );
            }
        }
        if pass == Pass::First {
            accs.iter_mut().for_each(|(_, a)| a.end_first_pass());
        }
    }
    Ok((
        accs.into_iter().map(|(n, a)| (n, a.finish())).collect(),
        diverged_at_s,
    ))
}

/// The metrics of every axis of a run that has a reference in the plan, from the run's rows
/// (the periods without telemetry left out).
pub fn record_metrics(
    record: &RunRecord,
    plan: &RunPlan,
    windows: &MetricWindows,
) -> BTreeMap<Axis, AxisMetrics> {
    let mut out = BTreeMap::new();
    for name in [Axis::A, Axis::R, Axis::P] {
        let Some((_, _, reference)) = &plan.laws[name.index()] else {
            continue;
        };
        let samples: Vec<MetricSample> = record
            .rows
            .iter()
            .filter(|r| !r.missing_telemetry)
            .filter_map(|r| {
                r.axes[name.index()].map(|a| MetricSample {
                    t_ns: r.t_ns,
                    ref_rad: a.step.reference.pos_rad,
                    ref_rad_s: a.step.reference.vel_rad_s,
                    angle_rad: a.plant.angle_rad,
                    rate_rad_s: a.plant.rate_rad_s,
                    u: a.step.output.u,
                })
            })
            .collect();
        out.insert(
            name,
            axis_metrics(
                &samples,
                reference,
                plan.duration_s,
                windows,
                Some(EffortSpec::of_plan(plan, name.index())),
            ),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trace_is_read_back_exactly_with_missing_cells_and_up_to_its_last_whole_row() {
        let axis = sim::runner::AxisRow::default();
        let mut present = TraceRow {
            k: 7,
            t_ns: 7_000_000,
            axes: [Some(axis), None, None],
            missing_telemetry: false,
        };
        present.axes[0].as_mut().unwrap().plant.angle_rad = 0.1 + 0.2;
        present.axes[0].as_mut().unwrap().step.reference.pos_rad = -1e-300;
        let no_telemetry = TraceRow {
            k: 8,
            t_ns: 8_000_000,
            missing_telemetry: true,
            ..present
        };
        let no_truth = TraceRow {
            k: 9,
            t_ns: 9_000_000,
            axes: [None; AXES],
            missing_telemetry: true,
        };
        let mut w = TraceWriter::new(Vec::new(), &[Axis::A]).unwrap();
        w.write_run(0, 3, &[present, no_telemetry, no_truth])
            .unwrap();
        let mut bytes = w.finish().unwrap();
        bytes.extend_from_slice(b"0,3,10,0.01,0.5"); // cut mid-row
        let mut r = TraceReader::new(&bytes[..]).unwrap();
        let a = r.next_row().unwrap().unwrap();
        assert_eq!((a.k, a.t_ns), (7, 7_000_000));
        let x = a.axes[0].unwrap();
        assert_eq!(x.angle_rad, 0.1 + 0.2);
        assert_eq!(x.ref_rad, Some(-1e-300));
        assert_eq!(x.u, Some(0.0));
        let b = r.next_row().unwrap().unwrap().axes[0].unwrap();
        assert_eq!((b.ref_rad, b.ref_rad_s, b.u), (None, None, None));
        assert_eq!(b.angle_rad, 0.1 + 0.2);
        assert_eq!(r.next_row().unwrap().unwrap().axes, [None; AXES]);
        assert_eq!(r.next_row().unwrap(), None);
        assert!(r.truncated);
        assert_eq!(r.rows, 3);
    }
}
