//! The commands of `hil`, one module each: `Args` (defined with clap), a validation of every
//! value before any work starts, then the run. What several commands share is here: one
//! duration parser, one law parser, one set of checks of a real-time run's values, one way
//! to write an output file.

pub mod bench;
pub mod can;
pub mod check;
pub mod doctor;
pub mod drive;
pub mod loop_args;
pub mod process;
pub mod report;
pub mod run;
pub mod schema;
pub mod sim;
pub mod soak;
pub mod sweep;

use std::path::Path;

use analysis::verdict::{Attempt, Verdict};
use anyhow::{Context, Result};
use controller::LawKind;
use runtime::LinkSpec;

/// The plant's early wake before each period, us: above the wake-up lateness measured here
/// (p99 35-70 us), 6 % of one CPU at 1 kHz at most.
pub const DEFAULT_WAKE_LEAD_US: u64 = 60;

/// The CPUs the plant and the controller are pinned to by default: one each, the controller
/// on CPU 0 (where the bridge and the rest of the machine also run on a 2-CPU machine).
pub const DEFAULT_PLANT_CPU: usize = 1;
pub const DEFAULT_CONTROLLER_CPU: usize = 0;

/// `--plant-cpu` and `--controller-cpu`, checked, or their defaults: a CPU given must be one
/// this process may run on (its affinity mask; the defaults are not checked, a refused pin is
/// only noted, as before), only where the run pins its processes (`pins`: real time, not
/// lockstep), and a busy-polling controller never shares the plant's CPU (at the same
/// SCHED_FIFO priority it would starve the plant).
pub fn placement(
    plant: Option<usize>,
    controller: Option<usize>,
    pins: bool,
    busy_poll: bool,
) -> Result<(usize, usize)> {
    for (flag, cpu) in [("--plant-cpu", plant), ("--controller-cpu", controller)] {
        let Some(cpu) = cpu else { continue };
        if !pins {
            anyhow::bail!("{flag}: a run with --no-rt or --lockstep pins no process to a CPU");
        }
        check_cpu(flag, cpu)?;
    }
    let plant = plant.unwrap_or(DEFAULT_PLANT_CPU);
    let controller = controller.unwrap_or(DEFAULT_CONTROLLER_CPU);
    if pins && busy_poll && plant == controller {
        anyhow::bail!(
            "--busy-poll with the plant and the controller on CPU {plant}: the spinning \
             controller would starve the plant; give them two CPUs or drop --busy-poll"
        );
    }
    Ok((plant, controller))
}

/// A CPU number given on the command line is one this process may run on.
fn check_cpu(flag: &str, cpu: usize) -> Result<()> {
    let allowed = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0))
        .context("cannot read this process's CPU affinity")?;
    if !allowed.is_set(cpu).unwrap_or(false) {
        let cpus: Vec<String> = (0..nix::sched::CpuSet::count())
            .filter(|&c| allowed.is_set(c).unwrap_or(false))
            .map(|c| c.to_string())
            .collect();
        anyhow::bail!(
            "{flag}: expected a CPU this process may run on ({}), got {cpu}",
            cpus.join(", ")
        );
    }
    Ok(())
}

/// `pid`, `nftsmc`, `anftsmc` or `proposed`.
pub fn parse_law(s: &str) -> Result<LawKind, String> {
    LawKind::from_name(s).ok_or_else(|| {
        format!("unknown controller `{s}`: expected one of pid, nftsmc, anftsmc, proposed")
    })
}

/// `90`, `90s`, `30m`, `2h`, `1.5h`, `1h30m` -> seconds: one parser for every command.
pub fn parse_duration(s: &str) -> Result<f64, String> {
    scenarios::limits::parse_duration(s)
}

/// The default command deadline of a link, us: 500, and 800 on classic CAN (whose five
/// frames alone take up to 635 us of bus time at 1 Mbit/s).
pub fn default_deadline_us(link: &LinkSpec) -> u64 {
    match link {
        LinkSpec::Can { fd: false, .. } => 800,
        _ => 500,
    }
}

/// The checks of a real-time run's values against its scenario, before any work starts:
/// the same rules for `hil run`, `hil soak` and `hil drive-emulator`.
pub fn check_run_values(
    loaded: &scenarios::LoadedScenario,
    duration_s: Option<f64>,
    deadline_us: Option<u64>,
    safe_after_misses: Option<u64>,
) -> Result<()> {
    let period_ns = loaded.scenario.period_ns;
    let file = loaded.file.display();
    if let Some(d) = duration_s {
        scenarios::limits::check_duration(d, period_ns)
            .map_err(|e| anyhow::anyhow!("--duration: expected {e} for {file}, got {d} s"))?;
    }
    if let Some(us) = deadline_us {
        scenarios::limits::check_deadline_us(us, period_ns)
            .map_err(|e| anyhow::anyhow!("{e} ({file})"))?;
    }
    if let Some(n) = safe_after_misses {
        scenarios::limits::check_safe_after_misses(n).map_err(anyhow::Error::msg)?;
    }
    Ok(())
}

/// A controller build given on the command line (`--controller-lib`, `--controller-cmd`):
/// what the run folder says (`run.json`), its identity for the reports, and the library,
/// loaded now so that a bad one fails with its own error (naming the file) before any work.
#[derive(Debug)]
pub struct BuildArg {
    pub build: runtime::ControllerBuild,
    pub id: run_folder::BuildIdentity,
    pub library: Option<controller_ffi::ExternalLibrary>,
}

/// `--controller-lib LIB.so` or `--controller-cmd CMD` (the built-in laws: `None`).
pub fn controller_build_arg(lib: Option<&Path>, cmd: Option<&str>) -> Result<Option<BuildArg>> {
    Ok(match (lib, cmd) {
        (Some(p), _) => {
            let ctx = || format!("--controller-lib {}", p.display());
            let path = std::fs::canonicalize(p).with_context(ctx)?;
            let library = controller_ffi::ExternalLibrary::load(&path).with_context(ctx)?;
            Some(BuildArg {
                id: run_folder::BuildIdentity {
                    kind: "library".into(),
                    path: path.display().to_string(),
                    sha256: Some(library.sha256().to_string()),
                    abi_version: Some(library.abi_version()),
                    command: None,
                },
                build: runtime::ControllerBuild::Library { path },
                library: Some(library),
            })
        }
        (None, Some(c)) => {
            // The command's executable, when its first word is a file: hashed like a library.
            let exe = c.split_whitespace().next().unwrap_or_default();
            let file = std::fs::canonicalize(exe).ok().filter(|f| f.is_file());
            Some(BuildArg {
                id: run_folder::BuildIdentity {
                    kind: "command".into(),
                    path: file
                        .as_ref()
                        .map_or_else(|| exe.to_string(), |f| f.display().to_string()),
                    sha256: file.as_deref().and_then(sha256_of_file),
                    abi_version: None,
                    command: Some(c.to_string()),
                },
                build: runtime::ControllerBuild::Command {
                    command: c.to_string(),
                },
                library: None,
            })
        }
        (None, None) => None,
    })
}

/// The SHA-256 of a file, lower-case hex (`None` when it cannot be read).
fn sha256_of_file(path: &Path) -> Option<String> {
    use sha2::{Digest, Sha256};
    use std::fmt::Write as _;
    let digest = Sha256::digest(std::fs::read(path).ok()?);
    Some(digest.iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    }))
}

/// The line that names a controller build in the printed output.
pub fn build_line(id: &run_folder::BuildIdentity) -> String {
    format!(
        "controller build: {} {} (sha256 {}{})",
        id.kind,
        id.path,
        id.sha256.as_deref().unwrap_or("-"),
        id.abi_version
            .map(|v| format!(", ABI version {v}"))
            .unwrap_or_default()
    )
}

/// `--can-fd-no-brs`: this process and the ones it starts send FD frames without BRS.
pub fn no_brs(on: bool) {
    if on {
        // Before any thread of the run starts: the processes it spawns inherit it.
        std::env::set_var(transport::socketcan_link::NO_BRS_ENV, "1");
    }
}

/// Runs `attempt` (given its number, from 1) once, and again while its verdict is
/// inconclusive, up to `retries` more times; says each attempt that is retried; returns the
/// last outcome and, when there was a retry, every attempt (`summary` of each).
pub fn retry_inconclusive<R>(
    retries: u32,
    mut attempt: impl FnMut(u32) -> Result<R>,
    verdict_of: impl Fn(&R) -> Verdict,
    summary: impl Fn(u32, &R) -> Attempt,
) -> Result<(R, Vec<Attempt>)> {
    let mut attempts = Vec::new();
    let mut n = 1;
    loop {
        let r = attempt(n)?;
        let v = verdict_of(&r);
        attempts.push(summary(n, &r));
        if v != Verdict::Inconclusive
            || n > retries
            || runtime::stop_flag()?.load(std::sync::atomic::Ordering::SeqCst)
        {
            if attempts.len() == 1 {
                attempts.clear();
            }
            return Ok((r, attempts));
        }
        let a = attempts.last().expect("pushed");
        println!(
            "attempt {n} of at most {}: verdict {} ({}); retrying",
            retries + 1,
            v.upper(),
            a.inconclusive_gates.join("; ")
        );
        n += 1;
    }
}

/// Writes an output file whole: beside, then renamed, so a reader never sees half a report.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// Creates (truncates) `path`, its folder too, for a stream of lines.
pub fn create_file(path: &Path) -> Result<std::io::BufWriter<std::fs::File>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the folder {}", dir.display()))?;
    }
    let f =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(std::io::BufWriter::new(f))
}

/// Writes `value` as pretty JSON and a final newline.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).context("cannot serialise the report")?;
    write_file(path, format!("{text}\n").as_bytes())
}

/// `--integrator`: `rk4` on every axis; `exact` on the reference plant's axes; `fast` on the
/// physical plant's. Returns how many axes it applied to.
pub(crate) fn set_integrator(plant: &mut plant_emulator::PlantConfig, integrator: &str) -> usize {
    use plant_emulator::{Integrator, PhysicalIntegrator, PlantModel};
    let mut applied = 0;
    for a in plant.axes.iter_mut().flatten() {
        match &mut a.dynamics {
            PlantModel::Reference(r) => {
                let to = match integrator {
                    "rk4" => Some(Integrator::Rk4),
                    "exact" => Some(Integrator::Exact),
                    _ => None,
                };
                if let Some(to) = to {
                    r.integrator = to;
                    applied += 1;
                }
            }
            PlantModel::Physical(p) => {
                let to = match integrator {
                    "rk4" => Some(PhysicalIntegrator::Rk4),
                    "fast" => Some(PhysicalIntegrator::Fast),
                    _ => None,
                };
                if let Some(to) = to {
                    p.integrator = to;
                    applied += 1;
                }
            }
        }
    }
    applied
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attempts_of(verdicts: &[Verdict], retries: u32) -> (Verdict, Vec<Attempt>) {
        let summary = |n: u32, v: &Verdict| Attempt {
            attempt: n,
            verdict: *v,
            failures: Vec::new(),
            inconclusive_gates: vec!["harness stall at 1.000 s".into()],
            run_dirs: Vec::new(),
        };
        let run = |n: u32| Ok(verdicts[n as usize - 1]);
        retry_inconclusive(retries, run, |v| *v, summary).unwrap()
    }

    #[test]
    fn an_inconclusive_run_is_retried_up_to_n_times_and_each_attempt_listed() {
        use Verdict::*;
        let (v, a) = attempts_of(&[Inconclusive, Inconclusive, Pass], 5);
        assert_eq!(v, Pass);
        assert_eq!(
            a.iter().map(|a| a.verdict).collect::<Vec<_>>(),
            [Inconclusive, Inconclusive, Pass]
        );
        assert_eq!(a[2].attempt, 3);
        let (v, a) = attempts_of(&[Inconclusive, Inconclusive, Pass], 1);
        assert_eq!((v, a.len()), (Inconclusive, 2));
        // No retry: no attempts listed; a failure is never retried.
        assert_eq!(attempts_of(&[Inconclusive], 0), (Inconclusive, vec![]));
        assert_eq!(attempts_of(&[Fail, Pass], 3), (Fail, vec![]));
    }

    #[test]
    fn a_cpu_the_process_may_not_use_is_refused_naming_the_flag() {
        let first = (0..nix::sched::CpuSet::count())
            .find(|&c| {
                nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0))
                    .unwrap()
                    .is_set(c)
                    .unwrap()
            })
            .unwrap();
        assert_eq!(
            super::placement(Some(first), None, true, false).unwrap(),
            (first, super::DEFAULT_CONTROLLER_CPU)
        );
        let e = super::placement(None, Some(100_000), true, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--controller-cpu: expected a CPU this process may run on ("),
            "{e}"
        );
        assert!(e.ends_with("got 100000"), "{e}");
        // Not pinning: a CPU given is an error; the defaults are never checked.
        assert!(super::placement(Some(first), None, false, false).is_err());
        assert_eq!(
            super::placement(None, None, false, true).unwrap(),
            (super::DEFAULT_PLANT_CPU, super::DEFAULT_CONTROLLER_CPU)
        );
        // A busy-polling controller never shares the plant's CPU.
        let e = super::placement(Some(first), Some(first), true, true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--busy-poll with the plant and the controller on CPU"),
            "{e}"
        );
    }
}
