//! The metric tables `hil sim` and `hil run` print.

use std::io::Write;

use crate::metrics::AxisMetrics;
use crate::report::RunReport;
use scenarios::doc::Axis;

fn opt(v: Option<f64>, width: usize, prec: usize) -> String {
    match v {
        Some(x) => format!("{x:>width$.prec$}"),
        None => format!("{:>width$}", "-"),
    }
}

/// Prints the metrics of `runs`: one table for sine and hold axes, one for step axes.
pub fn print_tables(out: &mut impl Write, runs: &[RunReport]) -> std::io::Result<()> {
    print_sine_table(out, runs)?;
    print_steps_table(out, runs)
}

/// The table of the sine and hold axes (none without such axes): a row per run and axis,
/// its windowed tracking errors and, for a sine, its convergence, phase lag and the
/// tracking before the disturbance.
fn print_sine_table(out: &mut impl Write, runs: &[RunReport]) -> std::io::Result<()> {
    let sine: Vec<_> = rows_of(runs, |m| {
        matches!(m, AxisMetrics::Sine(_) | AxisMetrics::Hold(_))
    });
    if !sine.is_empty() {
        writeln!(
            out,
            "{:<22} {:>4} {:>4} {:>11} {:>11} {:>11} {:>11} {:>8} {:>10} {:>11}",
            "run",
            "seed",
            "axis",
            "posMAE deg",
            "posRMS deg",
            "spdMAE dps",
            "spdRMS dps",
            "conv s",
            "lag rad",
            "preRMS deg"
        )?;
        for (run, axis, m) in sine {
            let (w, conv, lag, pre) = match m {
                AxisMetrics::Sine(s) => (
                    s.window,
                    s.convergence_s,
                    Some(s.phase_lag_rad),
                    Some(s.pre_disturbance.pos_rms_deg),
                ),
                AxisMetrics::Hold(h) => (h.window, None, None, None),
                AxisMetrics::Steps(_) => continue,
            };
            writeln!(
                out,
                "{:<22} {:>4} {:>4} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e} {} {} {}",
                run.label,
                run.seed,
                axis.as_str(),
                w.pos_mae_deg,
                w.pos_rms_deg,
                w.spd_mae_dps,
                w.spd_rms_dps,
                opt(conv, 8, 3),
                opt(lag, 10, 6),
                match pre {
                    Some(p) => format!("{p:>11.3e}"),
                    None => format!("{:>11}", "-"),
                }
            )?;
        }
    }
    Ok(())
}

/// The table of the step axes (none without such axes): a row per step of each run and
/// axis, its rise, settling, overshoot and steady state.
fn print_steps_table(out: &mut impl Write, runs: &[RunReport]) -> std::io::Result<()> {
    let steps: Vec<_> = rows_of(runs, |m| matches!(m, AxisMetrics::Steps(_)));
    if !steps.is_empty() {
        writeln!(
            out,
            "{:<22} {:>4} {:>4} {:>7} {:>8} {:>8} {:>8} {:>11} {:>11} {:>11}",
            "run",
            "seed",
            "axis",
            "A deg",
            "rise s",
            "settle s",
            "OS %",
            "ssRMS deg",
            "ssRMS@ts",
            "offset deg"
        )?;
        for (run, axis, m) in steps {
            let AxisMetrics::Steps(st) = m else { continue };
            for p in &st.steps {
                writeln!(
                    out,
                    "{:<22} {:>4} {:>4} {:>7.2} {} {} {:>8.2} {} {} {}",
                    run.label,
                    run.seed,
                    axis.as_str(),
                    p.amplitude_deg,
                    // `never`: the 90 % level was not reached; `-`: no data.
                    match p.reached {
                        Some(false) => format!("{:>8}", "never"),
                        _ => opt(p.rise_s, 8, 4),
                    },
                    opt(p.settling_s, 8, 4),
                    p.overshoot_pct,
                    opt(p.ss_rms_deg, 11, 6),
                    opt(p.ss_rms_from_settle_deg, 11, 6),
                    opt(p.final_offset_deg, 11, 6),
                )?;
            }
        }
    }
    Ok(())
}

fn rows_of(
    runs: &[RunReport],
    pick: impl Fn(&AxisMetrics) -> bool,
) -> Vec<(&RunReport, Axis, &AxisMetrics)> {
    runs.iter()
        .flat_map(|run| run.axes.iter().map(move |(a, m)| (run, *a, m)))
        .filter(|(_, _, m)| pick(m))
        .collect()
}
