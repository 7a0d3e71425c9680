//! `hil report`: a soak's report, plots and summary rebuilt from its run folder (its
//! `trace.mcap`), e.g. after a crash or a Ctrl-C; `--csv` exports the trace.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

#[derive(Debug, Parser)]
pub struct Args {
    /// A run folder (out/<scenario>/run-*/).
    pub run_dir: PathBuf,
    /// Also write the JSON report here.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Write a JUnit report.
    #[arg(long, value_name = "OUT.xml")]
    pub junit: Option<PathBuf>,
    /// Export the trace as CSV (one row per period) to this file.
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Print only the verdict line.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<analysis::verdict::Verdict> {
    if let Some(c) = &a.csv {
        export_csv(&a.run_dir, c)?;
    }
    let r = analysis::soak::report::build(&a.run_dir)?;
    super::soak::print_soak(&r, a.json.as_deref(), a.junit.as_deref(), a.quiet)
}

/// `hil report --csv`: the trace as CSV, one row per period, the main columns.
fn export_csv(run_dir: &Path, out: &Path) -> Result<()> {
    let f =
        std::fs::File::create(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut w = std::io::BufWriter::new(f);
    let mut header = false;
    let trace = run_folder::RunFolder::new(run_dir).trace_mcap();
    analysis::soak::trace::read(&trace, |r| {
        if !header {
            header = true;
            write!(
                w,
                "k,t_s,round_trip_ns,flags,faults_active,deadline_misses,bus_error_frames,bus_down_events"
            )?;
            for n in r.axes.keys() {
                write!(
                    w,
                    ",{n}_angle_rad,{n}_measured_angle_rad,{n}_ref_rad,{n}_u,{n}_applied_u"
                )?;
            }
            writeln!(w)?;
        }
        write!(
            w,
            "{},{},{},{},{},{},{},{}",
            r.k,
            r.t_s,
            r.round_trip_ns().map_or(String::new(), |x| x.to_string()),
            r.flags,
            r.faults_active,
            r.deadline_misses,
            r.bus_error_frames,
            r.bus_down_events
        )?;
        for a in r.axes.values() {
            write!(
                w,
                ",{},{},{},{},{}",
                a.plant.angle_rad, a.plant.measured_angle_rad, a.ref_rad, a.u, a.applied_u
            )?;
        }
        writeln!(w)?;
        Ok(())
    })?;
    w.flush()
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}
