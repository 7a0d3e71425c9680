//! `hil sweep`: one scenario over a grid of seeds, inertia deviations and parameter values,
//! every point a lockstep run (as `hil sim`), in parallel on all cores; each point's result
//! streamed as a JSON line, and the distribution of every metric and the gates' pass rates
//! summarised. `--shard K/N` runs a deterministic slice of the points (for a batch engine:
//! a Slurm job array, a Kubernetes Indexed Job), and `hil sweep merge` combines the slices'
//! lines into the summary the unsharded sweep writes, byte for byte.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use controller::LawKind;
use serde_json::{json, Value};

use analysis::report::{evaluate_gates, judge, RunReport};
use analysis::verdict::Verdict;
use scenarios::plan::{plan, RunFilter, RunPlan};
use sim::node::ControllerNode;
use sim::runner::{run_lockstep_with, Wire};

use super::parse_law;

#[derive(Debug, Parser)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The scenario file (scenarios/*.json).
    #[arg(required = true)]
    pub scenario: Option<PathBuf>,
    /// The seeds: `A..B` (both included) or a list `0,3,7` [default: the scenario's].
    #[arg(long, value_name = "A..B|LIST")]
    pub seeds: Option<String>,
    /// Inertia deviations, J = J0 (1 + dj): each run of the scenario at each of these
    /// (comma-separated) [default: each run's own].
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub dj: Vec<f64>,
    /// `PATH=V1,V2,...`: the scenario's field PATH (dotted, as the scenario errors name it:
    /// `axes.A.nominal.b0_rad_s2_per_u`, `runs.0.dj`) set to each value (JSON: numbers,
    /// strings, true/false); several `--set` make a grid; repeatable.
    #[arg(long = "set", value_name = "PATH=VALUES")]
    pub sets: Vec<String>,
    /// Integrate every point's plant with this integrator instead of the scenario's, as
    /// `hil sim --integrator` (`exact`: the reference plant's axes; `fast`: the physical
    /// plant's, within the tolerance docs/performance.md states); part of the sweep's
    /// fingerprint.
    #[arg(long, value_name = "rk4|exact|fast", value_parser = ["rk4", "exact", "fast"])]
    pub integrator: Option<String>,
    /// Only the runs of this law (pid, nftsmc, anftsmc, proposed); repeatable.
    #[arg(long = "controller", value_name = "NAME", value_parser = parse_law)]
    pub controllers: Vec<LawKind>,
    /// Worker threads [default: the machine's cores].
    #[arg(long, value_name = "N")]
    pub workers: Option<usize>,
    /// Run only the points of slice K of N (K = 1..N): the points whose index is K - 1
    /// modulo N.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Stream each point's result to this file as a JSON line (in the order they finish).
    #[arg(long, value_name = "OUT.jsonl")]
    pub jsonl: Option<PathBuf>,
    /// Write the summary (every metric's distribution, the gates' pass rates) here
    /// [default: out/<scenario name>/sweep.json].
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// Print only the verdict line.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Combine the JSON lines of a sweep's shards into its summary (the one the unsharded
    /// sweep writes, byte for byte); every point must be there once.
    Merge {
        /// The shards' `--jsonl` files.
        #[arg(required = true, value_name = "PART.jsonl")]
        parts: Vec<PathBuf>,
        /// Where to write the summary.
        #[arg(long, value_name = "OUT", required = true)]
        json: PathBuf,
    },
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("expected K/N with 1 <= K <= N (e.g. 2/4), got `{s}`");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// `A..B` (inclusive) or `a,b,c`.
fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let bad = || anyhow::anyhow!("--seeds: expected A..B or a list of seeds, got `{s}`");
    if let Some((a, b)) = s.split_once("..") {
        let (a, b): (u64, u64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if a > b || b - a >= 1_000_000 {
            bail!("--seeds: expected A <= B and at most 1000000 seeds, got `{s}`");
        }
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|x| x.trim().parse().map_err(|_| bad()))
        .collect()
}

/// One `--set PATH=V1,V2,...`: the path's segments and the values.
fn parse_set(s: &str) -> Result<(String, Vec<Value>)> {
    let (path, values) = s
        .split_once('=')
        .with_context(|| format!("--set: expected PATH=V1,V2,..., got `{s}`"))?;
    if path.is_empty() || path.split('.').any(str::is_empty) {
        bail!("--set {s}: expected a dotted path such as axes.A.nominal.b0_rad_s2_per_u");
    }
    let values = values
        .split(',')
        .map(|v| serde_json::from_str(v.trim()).unwrap_or_else(|_| Value::String(v.trim().into())))
        .collect();
    Ok((path.to_string(), values))
}

/// Sets the field at the dotted `path` of the scenario document `doc` (objects are created
/// as needed; a number segment indexes an array, which must have that element).
fn set_path(doc: &mut Value, path: &str, v: Value) -> Result<()> {
    let mut at = doc;
    for seg in path.split('.') {
        at = match at {
            Value::Array(a) => {
                let i: usize = seg.parse().with_context(|| {
                    format!("--set {path}: `{seg}` indexes a list, expected a number")
                })?;
                let n = a.len();
                a.get_mut(i)
                    .with_context(|| format!("--set {path}: index {i} of a list of {n}"))?
            }
            Value::Object(m) => m
                .entry(seg.to_string())
                .or_insert(Value::Object(Default::default())),
            _ => bail!("--set {path}: `{seg}` is inside a value that is not an object or a list"),
        };
    }
    *at = v;
    Ok(())
}

/// One point of the sweep: its index, the values set, and the run.
struct Point {
    index: usize,
    set: BTreeMap<String, Value>,
    plan: RunPlan,
    scenario: std::sync::Arc<scenarios::Scenario>,
}

/// Every point, in index order: for each combination of the `--set` values (the first
/// `--set` varying slowest), for each `--dj`, the scenario's runs and seeds as `hil sim`
/// plans them.
fn points(args: &Args, file: &Path) -> Result<Vec<Point>> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    scenarios::parse_str(&text, file)?;
    let doc: Value = serde_json::from_str(&text).with_context(|| format!("{}", file.display()))?;
    let mut grid: Vec<(String, Vec<Value>)> = args
        .sets
        .iter()
        .map(|s| parse_set(s))
        .collect::<Result<_>>()?;
    let runs = doc["runs"].as_array().map_or(0, Vec::len);
    if !args.dj.is_empty() {
        grid.push(("dj".into(), args.dj.iter().map(|d| json!(d)).collect()));
    }
    let filter = RunFilter {
        controllers: args.controllers.clone(),
        seeds: args.seeds.as_deref().map(parse_seeds).transpose()?,
    };
    let mut out = Vec::new();
    let combos = grid.iter().map(|(_, v)| v.len()).product::<usize>();
    for c in 0..combos {
        let (mut d, mut set, mut rest) = (doc.clone(), BTreeMap::new(), c);
        for (path, values) in grid.iter().rev() {
            let v = values[rest % values.len()].clone();
            rest /= values.len();
            if path == "dj" {
                for r in 0..runs {
                    set_path(&mut d, &format!("runs.{r}.dj"), v.clone())?;
                }
            } else {
                set_path(&mut d, path, v.clone())?;
            }
            set.insert(path.clone(), v);
        }
        let what = || {
            format!(
                "{} with {}",
                file.display(),
                serde_json::to_string(&set).unwrap_or_default()
            )
        };
        let s = scenarios::parse_str(&d.to_string(), file).with_context(what)?;
        let mut plans = plan(&s, &filter).with_context(what)?;
        if let Some(i) = args.integrator.as_deref() {
            for p in &mut plans {
                super::set_integrator(&mut p.plant, i);
            }
        }
        let s = std::sync::Arc::new(s);
        for p in plans {
            scenarios::limits::check_sim_periods(p.sample_count()).map_err(|e| {
                anyhow::anyhow!("{}: duration_s: run {}: {e}", file.display(), p.label)
            })?;
            out.push(Point {
                index: out.len(),
                set: set.clone(),
                plan: p,
                scenario: s.clone(),
            });
        }
    }
    Ok(out)
}

/// What identifies a sweep, for the merge of its shards: the SHA-256 of the scenario's text
/// and of the grid's arguments (seeds, dj, sets, laws, the integrator), hex.
fn fingerprint(args: &Args, text: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut grid = json!({
        "seeds": args.seeds, "dj": args.dj, "set": args.sets,
        "controllers": args.controllers.iter().map(|c| c.name()).collect::<Vec<_>>(),
    });
    // Only when given: the fingerprint of a sweep without it is the one it always was.
    if let Some(i) = &args.integrator {
        grid["integrator"] = json!(i);
    }
    let mut h = Sha256::new();
    h.update(text.as_bytes());
    h.update(grid.to_string().as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// Runs one point in lockstep: its JSON line (its metrics, its gates, its verdict).
fn run_point(pt: &Point, total: usize, file: &Path, sweep: &str) -> Value {
    let p = &pt.plan;
    let s = &pt.scenario;
    let head = json!({
        "index": pt.index, "points": total, "scenario": s.name, "file": file.display().to_string(),
        "sweep": sweep, "set": pt.set, "label": p.label, "controller": p.controller.name(),
        "seed": p.seed, "dj": p.dj,
    });
    let outcome = ControllerNode::of_plan(p, None, 500_000)
        .map_err(anyhow::Error::from)
        .and_then(|ctrl| run_lockstep_with(p, Wire::Direct, ctrl).map_err(anyhow::Error::from));
    let mut line = head;
    match outcome {
        Err(e) => {
            line["verdict"] = json!("error");
            line["error"] = json!(format!("{e:#}"));
        }
        Ok(record) => {
            let axes = analysis::trace::record_metrics(&record, p, &s.metrics);
            let run = RunReport::of_plan(p, record.diverged_at_s(), axes);
            let gates = evaluate_gates(&s.gates, std::slice::from_ref(&run));
            line["verdict"] = json!(judge(&gates, &[]));
            line["gates"] = gates
                .iter()
                .map(|g| json!({"gate": gate_key(&g.name), "passed": g.passed, "judged": g.judged, "value": g.value}))
                .collect();
            line["axes"] = serde_json::to_value(&run).map_or(Value::Null, |v| v["axes"].clone());
        }
    }
    line
}

/// A gate's name without its run (`A pos_mae_deg <= 0.02 (pid, seed 0)`: `A pos_mae_deg <=
/// 0.02`), to count its passes over the sweep.
fn gate_key(name: &str) -> String {
    name.rsplit_once(" (").map_or(name, |(g, _)| g).to_string()
}

pub fn run(args: Args) -> Result<Verdict> {
    if let Some(SweepCommand::Merge { parts, json }) = &args.command {
        return merge(parts, json);
    }
    let file = args.scenario.clone().expect("clap requires the scenario");
    let all = points(&args, &file)?;
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    let sweep_id = fingerprint(&args, &text);
    let total = all.len();
    let mine: Vec<Point> = match args.shard {
        Some((k, n)) => all.into_iter().filter(|p| p.index % n == k - 1).collect(),
        None => all,
    };
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, mine.len().max(1));
    let mut jsonl = match &args.jsonl {
        Some(p) => Some(super::create_file(p)?),
        None => None,
    };
    let t0 = Instant::now();
    let lines = execute(&mine, total, &file, &sweep_id, workers, |line| {
        if let (Some(w), Some(p)) = (jsonl.as_mut(), args.jsonl.as_ref()) {
            writeln!(w, "{line}")
                .and_then(|()| w.flush())
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        Ok(())
    })?;
    let wall_s = t0.elapsed().as_secs_f64();
    let name = lines
        .first()
        .and_then(|l| l["scenario"].as_str())
        .unwrap_or("sweep")
        .to_string();
    let shard = args.shard.map(|(k, n)| format!("{k}/{n}"));
    let summary = summarise(&lines, total, shard)?;
    let out = args
        .json
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&name).join("sweep.json"));
    super::write_json(&out, &summary)?;
    let verdict = verdict_of(&summary);
    println!(
        "{name}: sweep of {} of {total} points, {workers} workers, {wall_s:.2} s ({:.1} points/s); \
         pass rate {}; verdict {}; summary {}",
        lines.len(),
        lines.len() as f64 / wall_s.max(1e-9),
        summary["pass_rate"],
        verdict_name(verdict),
        out.display()
    );
    Ok(verdict)
}

/// Runs the points on `workers` threads; `each` sees every line as it finishes (on this
/// thread); the lines in index order.
fn execute(
    pts: &[Point],
    total: usize,
    file: &Path,
    sweep: &str,
    workers: usize,
    mut each: impl FnMut(&Value) -> Result<()>,
) -> Result<Vec<Value>> {
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel::<(usize, Value)>();
    let mut lines: Vec<Option<Value>> = vec![None; pts.len()];
    std::thread::scope(|scope| -> Result<()> {
        for _ in 0..workers {
            let tx = tx.clone();
            let next = &next;
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(pt) = pts.get(i) else { break };
                if tx.send((i, run_point(pt, total, file, sweep))).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for (i, line) in rx {
            each(&line)?;
            lines[i] = Some(line);
        }
        Ok(())
    })?;
    Ok(lines.into_iter().flatten().collect())
}

/// Nearest-rank percentile of sorted values.
fn rank(sorted: &[f64], p: f64) -> f64 {
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// The numbers of a point's metrics, by path (`A/pos_mae_deg`, `P/steps/0/rise_s`).
fn leaves(prefix: &str, v: &Value, out: &mut Vec<(String, Option<f64>)>) {
    match v {
        Value::Object(m) => m
            .iter()
            .for_each(|(k, x)| leaves(&format!("{prefix}/{k}"), x, out)),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, x)| leaves(&format!("{prefix}/{i}"), x, out)),
        Value::Number(n) => out.push((prefix.to_string(), n.as_f64())),
        Value::Null => out.push((prefix.to_string(), None)),
        _ => {}
    }
}

/// The sweep's summary from its lines (index order): the same for the unsharded sweep and
/// the merge of its shards.
fn summarise(lines: &[Value], total: usize, shard: Option<String>) -> Result<Value> {
    let mut metrics: BTreeMap<String, (Vec<(f64, usize)>, u64)> = BTreeMap::new();
    let mut gates: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    let (mut passed, mut not_judged, mut errors) = (0u64, 0u64, Vec::new());
    for (li, l) in lines.iter().enumerate() {
        match l["verdict"].as_str() {
            Some("pass") => passed += 1,
            Some("not_judged") => not_judged += 1,
            Some("error") => errors.push(json!({"index": l["index"], "error": l["error"]})),
            _ => {}
        }
        if let Some(axes) = l["axes"].as_object() {
            let mut found = Vec::new();
            for (a, m) in axes {
                leaves(a, m, &mut found);
            }
            for (k, v) in found {
                let e = metrics.entry(k).or_default();
                match v.filter(|x| x.is_finite()) {
                    Some(x) => e.0.push((x, li)),
                    None => e.1 += 1,
                }
            }
        }
        // A gate that did not judge (optional, its metric missing) is not counted.
        for g in l["gates"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|g| g["judged"] != false)
        {
            let e = gates
                .entry(g["gate"].as_str().unwrap_or_default().to_string())
                .or_default();
            e.0 += 1;
            e.1 += u64::from(g["passed"] == true);
        }
    }
    let who = |li: usize| {
        let l = &lines[li];
        json!({"index": l["index"], "label": l["label"], "seed": l["seed"], "dj": l["dj"], "set": l["set"]})
    };
    let metrics: serde_json::Map<String, Value> = metrics
        .into_iter()
        .map(|(k, (mut v, missing))| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let xs: Vec<f64> = v.iter().map(|x| x.0).collect();
            let s = if xs.is_empty() {
                json!({"count": 0, "missing": missing})
            } else {
                json!({"count": xs.len(), "missing": missing, "min": xs[0], "p50": rank(&xs, 0.5),
                       "p90": rank(&xs, 0.9), "p99": rank(&xs, 0.99), "max": xs[xs.len() - 1],
                       "max_run": who(v[v.len() - 1].1)})
            };
            (k, s)
        })
        .collect();
    let gates: serde_json::Map<String, Value> = gates
        .into_iter()
        .map(|(k, (n, p))| {
            (
                k,
                json!({"judged": n, "passed": p, "pass_rate": p as f64 / n.max(1) as f64}),
            )
        })
        .collect();
    let n = lines.len();
    Ok(json!({
        "mode": "sweep",
        "scenario": lines.first().map_or(Value::Null, |l| l["scenario"].clone()),
        "file": lines.first().map_or(Value::Null, |l| l["file"].clone()),
        "sweep": lines.first().map_or(Value::Null, |l| l["sweep"].clone()),
        "points": total, "shard": shard, "runs": n, "passed": passed, "not_judged": not_judged,
        "pass_rate": if n == 0 { Value::Null } else { json!(passed as f64 / n as f64) },
        "errors": errors, "metrics": metrics, "gates": gates,
    }))
}

/// ERROR (exit 2) when a point could not run; FAIL when one failed a gate; NOT JUDGED when no
/// point passed a gate (none judged, or no point ran: an empty shard); else PASS (points no
/// gate judged beside the passed ones are counted apart, `not_judged`).
fn verdict_of(summary: &Value) -> Verdict {
    let n = |k: &str| summary[k].as_u64().unwrap_or(0);
    if summary["errors"].as_array().is_some_and(|e| !e.is_empty()) {
        Verdict::Error
    } else if n("passed") + n("not_judged") < n("runs") {
        Verdict::Fail
    } else if n("passed") == 0 {
        Verdict::NotJudged
    } else {
        Verdict::Pass
    }
}

fn verdict_name(v: Verdict) -> &'static str {
    match v {
        Verdict::Pass => "PASS",
        Verdict::NotJudged => "NOT JUDGED",
        Verdict::Error => "ERROR (a point could not run: see `errors`)",
        _ => "FAIL",
    }
}

/// `hil sweep merge`: the shards' lines, each point once, in index order; their summary.
fn merge(parts: &[PathBuf], out: &Path) -> Result<Verdict> {
    let mut by_index: BTreeMap<u64, Value> = BTreeMap::new();
    let mut total: Option<u64> = None;
    let mut sweep: Option<String> = None;
    for p in parts {
        let f = std::fs::File::open(p).with_context(|| format!("cannot open {}", p.display()))?;
        for (n, line) in std::io::BufReader::new(f).lines().enumerate() {
            let line = line.with_context(|| format!("cannot read {}", p.display()))?;
            if line.trim().is_empty() {
                continue;
            }
            let v: Value = serde_json::from_str(&line).with_context(|| {
                format!(
                    "{}: line {}: expected a sweep's JSON line",
                    p.display(),
                    n + 1
                )
            })?;
            let (Some(i), Some(t), Some(id)) = (
                v["index"].as_u64(),
                v["points"].as_u64(),
                v["sweep"].as_str(),
            ) else {
                bail!(
                    "{}: line {}: expected `index`, `points` and `sweep`",
                    p.display(),
                    n + 1
                );
            };
            if *total.get_or_insert(t) != t || i >= t {
                bail!(
                    "{}: line {}: point {i} of a sweep of {t} points, the others have {}",
                    p.display(),
                    n + 1,
                    total.unwrap_or(0)
                );
            }
            if *sweep.get_or_insert_with(|| id.to_string()) != id {
                bail!(
                    "{}: line {}: a point of another sweep (another scenario text or grid)",
                    p.display(),
                    n + 1
                );
            }
            if by_index.insert(i, v).is_some() {
                bail!(
                    "{}: line {}: point {i} is in the parts twice",
                    p.display(),
                    n + 1
                );
            }
        }
    }
    let total = total.context("the parts hold no point")?;
    let missing: Vec<u64> = (0..total).filter(|i| !by_index.contains_key(i)).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(u64::to_string).collect();
        bail!(
            "{} of the sweep's {total} points are in none of the parts (a shard missing?): {}{}",
            missing.len(),
            shown.join(", "),
            if missing.len() > 10 { ", ..." } else { "" }
        );
    }
    let lines: Vec<Value> = by_index.into_values().collect();
    let summary = summarise(&lines, total as usize, None)?;
    super::write_json(out, &summary)?;
    let verdict = verdict_of(&summary);
    println!(
        "merged {} parts: {} points; pass rate {}; verdict {}; summary {}",
        parts.len(),
        lines.len(),
        summary["pass_rate"],
        verdict_name(verdict),
        out.display()
    );
    Ok(verdict)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_shards_and_sets_parse_or_say_what_was_expected() {
        assert_eq!(parse_seeds("2..4").unwrap(), [2, 3, 4]);
        assert_eq!(parse_seeds("0,3,7").unwrap(), [0, 3, 7]);
        assert!(parse_seeds("4..2").is_err());
        assert_eq!(parse_shard("2/4"), Ok((2, 4)));
        assert!(parse_shard("0/4").unwrap_err().contains("K/N"));
        assert!(parse_shard("5/4").is_err());
        let (p, v) = parse_set("axes.A.nominal.b0_rad_s2_per_u=20,25").unwrap();
        assert_eq!(
            (p.as_str(), v),
            ("axes.A.nominal.b0_rad_s2_per_u", vec![json!(20), json!(25)])
        );
        assert!(parse_set("nopath").is_err());
        let mut d = json!({"runs": [{"controller": "pid"}]});
        set_path(&mut d, "runs.0.dj", json!(0.1)).unwrap();
        set_path(&mut d, "axes.A.x", json!(1)).unwrap();
        assert_eq!(
            d,
            json!({"runs": [{"controller": "pid", "dj": 0.1}], "axes": {"A": {"x": 1}}})
        );
        assert!(set_path(&mut d, "runs.3.dj", json!(0))
            .unwrap_err()
            .to_string()
            .contains("index 3"));
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(
            (rank(&xs, 0.5), rank(&xs, 0.99), rank(&xs, 1.0)),
            (50.0, 99.0, 100.0)
        );
        assert_eq!(rank(&[3.0], 0.5), 3.0);
    }
}
