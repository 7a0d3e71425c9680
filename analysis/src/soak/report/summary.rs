//! The soak's summary page (`summary.html`, `summary.md`): the report's figures as a page, one
//! section per function, in the order the page shows them.

use std::path::Path;

use anyhow::Result;
use plots::Block;
use run_folder::RunFolder;

use super::SoakReport;

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

fn header(cols: &[&str]) -> Vec<String> {
    cols.iter().map(|c| c.to_string()).collect()
}

/// `yes, 0.120 s`, `NO (2.500 s)` or `NO (run ended)`.
fn recovered(ok: bool, time_s: Option<f64>) -> String {
    match (ok, time_s) {
        (true, Some(t)) => format!("yes, {t:.3} s"),
        (false, Some(t)) => format!("NO ({t:.3} s)"),
        _ => "NO (run ended)".into(),
    }
}

/// Writes the summary page of `r` into the run folder `dir`.
pub(super) fn write_summary(dir: &Path, r: &SoakReport) -> Result<()> {
    let mut blocks = vec![Block::Text(format!(
        "Scenario `{}` ({}), controller {}, link {}, seed {}: {:.1} s of {:.1} s recorded.",
        r.scenario, r.file, r.controller, r.link, r.seed, r.recorded_s, r.duration_s
    ))];
    if !r.failures.is_empty() {
        blocks.push(Block::Heading("Why it failed".into()));
        let failures: Vec<String> = r.failures.iter().map(|f| f.to_string()).collect();
        blocks.push(Block::Pre(failures.join("\n")));
    }
    gates(r, &mut blocks);
    timing(r, &mut blocks);
    tracking(r, &mut blocks);
    faults(r, &mut blocks);
    unexpected_safe_states(r, &mut blocks);
    harness_stalls(r, &mut blocks);
    memory(r, &mut blocks);
    blocks.push(Block::Heading("Plots".into()));
    for p in &r.plots {
        blocks.push(Block::Image {
            path: p.clone(),
            caption: p.clone(),
        });
    }
    let page = plots::Page {
        title: format!("Soak: {}", r.scenario),
        verdict: r.verdict.to_string(),
        blocks,
    };
    let folder = RunFolder::new(dir);
    plots::write_html(&folder.summary_html(), &page)?;
    plots::write_markdown(&folder.summary_md(), &page)?;
    Ok(())
}

fn gates(r: &SoakReport, blocks: &mut Vec<Block>) {
    blocks.push(Block::Heading("Gates".into()));
    let rows = r.gates.iter().map(|g| {
        let bound = match (g.min, g.max) {
            (Some(a), Some(b)) => format!("[{a}, {b}]"),
            (Some(a), None) => format!(">= {a}"),
            (None, Some(b)) => format!("<= {b}"),
            (None, None) => "-".into(),
        };
        let result = if g.passed { "pass" } else { "FAIL" };
        vec![g.name.clone(), fmt_opt(g.value), bound, result.into()]
    });
    blocks.push(Block::Table {
        header: header(&["gate", "value", "bound", "result"]),
        rows: rows.collect(),
    });
}

fn timing(r: &SoakReport, blocks: &mut Vec<Block>) {
    let t = &r.timing;
    let lat = |name: &str, l: &rt::stats::LatencySummary| {
        vec![
            name.to_string(),
            fmt_opt(l.p50),
            fmt_opt(l.p99),
            fmt_opt(l.p999),
            fmt_opt(l.max),
            l.count.to_string(),
        ]
    };
    blocks.push(Block::Heading("Timing".into()));
    blocks.push(Block::Table {
        header: header(&["", "p50 us", "p99 us", "p99.9 us", "max us", "count"]),
        rows: vec![
            lat("round trip", &t.round_trip_us),
            lat("plant wake lateness", &t.plant_wake_lateness_us),
            lat("controller compute", &t.controller_compute_us),
        ],
    });
    blocks.push(Block::Text(format!(
        "{} periods; {} deadline misses (longest run {}), {} overruns, {} samples lost, {} duplicated, {} stale, {} corrupt messages dropped; safe state entered {} times, left {} times.",
        t.periods, t.deadline_misses, t.max_consecutive_misses, t.overruns, t.lost_samples,
        t.duplicate_samples, t.stale_samples, t.corrupt_dropped, t.safe_state_entries,
        t.safe_state_exits
    )));
}

fn tracking(r: &SoakReport, blocks: &mut Vec<Block>) {
    blocks.push(Block::Heading("Tracking".into()));
    blocks.push(Block::Text(format!(
        "Judged (outside every fault's and stall's window, after settle_s): {} of the periods.",
        r.judged_fraction
            .map_or("-".into(), |f| format!("{:.1} %", f * 100.0))
    )));
    let rows = r.axes.iter().map(|(n, a)| {
        vec![
            n.clone(),
            fmt_opt(a.max_tracking_error_deg),
            fmt_opt(a.rms_tracking_error_deg),
            fmt_opt(a.max_tracking_error_all_deg),
            format!("{:.2}", a.saturated_pct),
        ]
    });
    blocks.push(Block::Table {
        header: header(&[
            "axis",
            "max deg (outside faults)",
            "rms deg",
            "max deg (all)",
            "saturated %",
        ]),
        rows: rows.collect(),
    });
}

fn faults(r: &SoakReport, blocks: &mut Vec<Block>) {
    blocks.push(Block::Heading("Faults".into()));
    let rows = r.faults.iter().map(|f| {
        let axis = f.axis.as_ref().map_or(String::new(), |a| format!(" ({a})"));
        vec![
            f.index.to_string(),
            format!("{}{axis}", f.label),
            format!("{}", f.start_s),
            format!("{}", f.duration_s),
            f.detected.to_string(),
            f.observed.clone(),
            recovered(f.recovered, f.recovery_time_s),
        ]
    });
    blocks.push(Block::Table {
        header: header(&[
            "#",
            "fault",
            "start s",
            "duration s",
            "detected",
            "observed",
            "recovered",
        ]),
        rows: rows.collect(),
    });
}

fn unexpected_safe_states(r: &SoakReport, blocks: &mut Vec<Block>) {
    if r.unexpected_safe_states.is_empty() {
        return;
    }
    blocks.push(Block::Heading(
        "Safe-state entries no fault explains".into(),
    ));
    let rows = r.unexpected_safe_states.iter().map(|u| {
        vec![
            format!("{:.3}", u.t_s),
            format!("{:.1}", u.controller_silent_ms),
            u.plant_overruns_meanwhile.to_string(),
        ]
    });
    blocks.push(Block::Table {
        header: header(&["t s", "controller silent ms", "plant overruns meanwhile"]),
        rows: rows.collect(),
    });
}

fn harness_stalls(r: &SoakReport, blocks: &mut Vec<Block>) {
    if r.harness_stalls.is_empty() && !r.host_steal_ms.is_some_and(|m| m > 0.0) {
        return;
    }
    blocks.push(Block::Heading(
        "Harness stalls (the machine stopped the loop)".into(),
    ));
    blocks.push(Block::Text(format!(
        "{} stalls did what a gate judges (an error out of bounds, the safe state, a run of misses too long), {} of them the machine's on measured evidence; {} windows were the controller's (its steps took the time: they excuse nothing); hypervisor steal over the run: {} ms. Each stall's window is judged like a fault's: excluded from the tracking, safe-state and consecutive-miss gates, the loop back within its bounds by the window's end.",
        r.harness_stall_count,
        r.machine_window_count,
        r.controller_window_count,
        r.host_steal_ms.map_or("-".into(), |m| format!("{m:.0}"))
    )));
    let rows = r.harness_stalls.iter().map(|h| {
        vec![
            format!("{:.3}", h.start_s),
            h.end_s.map_or("-".into(), |e| format!("{e:.3}")),
            format!("{:?}", h.attribution).to_lowercase(),
            h.evidence.clone(),
            format!("{:.1}", h.controller_silent_ms),
            h.deadline_misses.to_string(),
            h.overruns.to_string(),
            h.safe_state_entered_s
                .map_or("no".into(), |t| format!("entered {t:.3} s")),
            recovered(h.recovered, h.recovery_time_s),
        ]
    });
    blocks.push(Block::Table {
        header: header(&[
            "start s",
            "end s",
            "attribution",
            "evidence",
            "controller silent ms",
            "misses",
            "overruns",
            "safe state",
            "recovered",
        ]),
        rows: rows.collect(),
    });
}

fn memory(r: &SoakReport, blocks: &mut Vec<Block>) {
    blocks.push(Block::Heading("Memory (resident set size)".into()));
    let rows = r.memory["processes"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(n, m)| {
            vec![
                n.clone(),
                m["start_kib"].to_string(),
                m["end_kib"].to_string(),
                m["max_kib"].to_string(),
            ]
        });
    blocks.push(Block::Table {
        header: header(&["process", "start KiB", "end KiB", "max KiB"]),
        rows: rows.collect(),
    });
}
