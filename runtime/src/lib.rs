//! The runtime: the three processes of a real-time run (`hil plant`, `hil controller` and
//! `hil bridge`, the monitor) and the `hil run` orchestrator that starts, watches and stops
//! them. They are the I/O around the pure parts: the cycle's state machines (`cycle`), the
//! nodes (`sim::node`), the links (`transport`), the real-time utilities (`rt`), the run folder (`run_folder`) and the
//! analysis (`analysis`).
//!
//! Each process is the same `hil` executable started with a hidden subcommand and the path of
//! the run's `run.json` ([`RunConfig`]); each loads the scenario itself and plans the same run,
//! so no state but the link crosses between them.

pub mod alloc_count;
pub mod controller;
pub mod monitor;
pub mod orchestrate;
pub mod plant;

/// Where the periods of `period_ns` start, ns past a whole millisecond of `CLOCK_MONOTONIC`:
/// off the grid of the kernel's periodic tick (whole milliseconds here, HZ 250), which on a
/// period's start made every fourth early wake up to 25 us late (measured: 1,245 of 5,001
/// periods of 1 ms, in the spin's gap across the start).
///
/// The starts `o + k P` fall, modulo 1 ms, on the multiples of `g = gcd(P, 1 ms)` shifted by
/// `o`; `o = g / 2` keeps every one of them at least `g / 2` from a whole millisecond: 0.5 ms
/// for P = 1 or 2 ms, 0.25 ms for P = 0.5 or 1.5 ms. (A period sharing no factor with 1 ms
/// drifts through the grid whatever the offset.)
pub fn grid_offset_ns(period_ns: u64) -> u64 {
    let (mut a, mut b) = (period_ns, 1_000_000u64);
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a / 2
}

/// The start of a real-time run's first period of `period_ns` when it is planned at
/// `now_ns`: 20 ms ahead (every process settled), [`grid_offset_ns`] past a whole
/// millisecond.
pub fn first_period_ns(now_ns: u64, period_ns: u64) -> u64 {
    (now_ns / 1_000_000 + 20) * 1_000_000 + grid_offset_ns(period_ns)
}

pub use run_folder::steal;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use ::rt::RtRequest;

pub use run_folder::{write_atomic, ControllerBuild, CpuUse, LinkSpec, RunConfig, RunFolder};

/// The run folder's copy of the scenario it ran, as loaded (defaults filled in); the command
/// line's overrides (`--duration`, `--seed`, `--controller`) are in `run.json` beside it, so
/// the folder is rebuilt from these two files alone.
pub const SCENARIO_FILE: &str = run_folder::names::SCENARIO;

/// The process's one stop flag, set by SIGINT, SIGTERM or SIGHUP (a closed terminal stops a
/// run like Ctrl-C). The handlers are installed at the first call and every call returns the
/// same flag, so `hil` installs them first thing and a signal during start-up is never lost.
pub fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(Arc::clone(f));
    }
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(sig, Arc::clone(&flag))?;
    }
    Ok(Arc::clone(FLAG.get_or_init(|| flag)))
}

/// The environment variable that carries the orchestrator's pid to the processes of a run.
pub const ORCHESTRATOR_PID_ENV: &str = "HIL_ORCHESTRATOR_PID";

/// Set (to `1`) for a controller the orchestrator restarted after a crash fault: it joins a
/// run in progress, so the samples before its first are not its losses. The first controller
/// of a run counts every sample from k = 0 it never received (`lost_samples`).
pub const CONTROLLER_RESTART_ENV: &str = "HIL_CONTROLLER_RESTART";

/// A process of a run stops when the orchestrator that started it dies (`kill -9`, a crash):
/// the kernel sends it SIGTERM (`PR_SET_PDEATHSIG`), which sets the stop flag as Ctrl-C does
/// (the plant sends its last record flagged abort and holds no demand, the bridge writes
/// what it has). An orchestrator that died before this call is seen at once: the parent is
/// no longer the pid it passed in [`ORCHESTRATOR_PID_ENV`], and the process stops itself the
/// same way. Without that variable (a process started by hand) nothing is watched.
pub fn stop_with_orchestrator() -> anyhow::Result<()> {
    use anyhow::Context;
    use nix::sys::signal::Signal;
    let Some(pid) = std::env::var(ORCHESTRATOR_PID_ENV).ok() else {
        return Ok(());
    };
    let pid: i32 = pid
        .trim()
        .parse()
        .with_context(|| format!("{ORCHESTRATOR_PID_ENV}={pid}: not a pid"))?;
    // The handlers first, so the signal sets the flag instead of killing the process.
    stop_flag()?;
    nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).context("prctl(PR_SET_PDEATHSIG)")?;
    if nix::unistd::getppid().as_raw() != pid {
        eprintln!("the orchestrator (pid {pid}) is gone: stopping");
        nix::sys::signal::raise(Signal::SIGTERM).context("raise(SIGTERM)")?;
    }
    Ok(())
}

/// Marks a process ready (its ports exist): `<run_dir>/<name>.ready` holding its pid.
pub fn mark_ready(cfg: &RunConfig, name: &str) -> anyhow::Result<()> {
    write_atomic(
        &cfg.folder().ready(name),
        std::process::id().to_string().as_bytes(),
    )
}

/// Counts the allocations of a real-time loop after its first periods (which may set up
/// lazily allocated state in the transport), and writes them to `<name>-loop.json`
/// ([`run_folder::LoopAllocationCounts`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopAllocations {
    /// Periods counted.
    pub periods: u64,
    /// Allocations made by the process during those periods outside the link's calls
    /// (must be 0).
    pub allocations: u64,
    /// Allocations inside the link's publish calls (iceoryx2 0.10 allocates one small block
    /// per loaned sample; see `transport/tests/loop_allocations.rs`).
    pub link_allocations: u64,
    /// The first period counted.
    pub from_period: u64,
    start: Option<u64>,
}

impl LoopAllocations {
    /// The periods before this one are not counted.
    pub const WARM_UP: u64 = 3;

    /// Call at the top of each period.
    #[inline]
    pub fn period(&mut self, k: u64) {
        // The first period at or after the warm-up (a controller may never see sample
        // `WARM_UP` itself: skipped as stale on a busy machine).
        if k >= Self::WARM_UP && self.start.is_none() {
            self.start = Some(crate::alloc_count::allocations());
            self.from_period = k;
        }
        if self.start.is_some() {
            self.periods += 1;
        }
    }

    /// Runs a link call, counting its allocations apart.
    #[inline]
    pub fn link<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let before = crate::alloc_count::allocations();
        let out = f();
        if self.start.is_some() {
            self.link_allocations += crate::alloc_count::allocations() - before;
        }
        out
    }

    /// Call after the loop; writes the file.
    pub fn finish(mut self, cfg: &RunConfig, name: &str) -> anyhow::Result<Self> {
        if let Some(s) = self.start {
            self.allocations = crate::alloc_count::allocations() - s - self.link_allocations;
        }
        cfg.folder()
            .loop_allocations(name)
            .write(&run_folder::LoopAllocationCounts {
                periods: self.periods,
                allocations: self.allocations,
                link_allocations: self.link_allocations,
                from_period: self.from_period,
            })?;
        Ok(self)
    }
}

/// Measures this process since `started` and writes `<name>-cpu.json`.
pub fn write_cpu_use(
    cfg: &RunConfig,
    name: &str,
    started: std::time::Instant,
) -> anyhow::Result<()> {
    use nix::sys::resource::{getrusage, UsageWho};
    let u = getrusage(UsageWho::RUSAGE_SELF)?;
    let secs = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
    let (user_s, system_s) = (secs(u.user_time()), secs(u.system_time()));
    let wall_s = started.elapsed().as_secs_f64();
    let c = CpuUse {
        user_s,
        system_s,
        wall_s,
        cpu_pct: if wall_s > 0.0 {
            (user_s + system_s) / wall_s * 100.0
        } else {
            0.0
        },
        max_rss_kib: u.max_rss(),
    };
    cfg.folder().cpu(name).write(&c)
}

/// The configuration of `hil drive-emulator`: the plant of one run of `scenario`, answering
/// SYNC on the bus (its records go to its own folder under `out/<scenario>/`).
pub fn drive_emulator_config(
    scenario: &Path,
    link: LinkSpec,
    controller: Option<::controller::LawKind>,
    seed: u64,
    duration_s: Option<f64>,
) -> anyhow::Result<RunConfig> {
    let s = scenarios::load(scenario)?.scenario;
    let run_id = format!(
        "drive-{}-{}",
        std::process::id(),
        ::rt::monotonic_ns() % 1_000_000_000
    );
    let run_dir = PathBuf::from("out").join(&s.name).join(&run_id);
    std::fs::create_dir_all(&run_dir)?;
    Ok(RunConfig {
        format_version: run_folder::RUN_FORMAT_VERSION,
        run_id,
        // The drive emulator speaks CAN only: no iceoryx2 loop to sign.
        link_key: None,
        link,
        scenario: scenario.to_path_buf(),
        plan_index: 0,
        controllers: controller
            .map(|c| vec![c.name().to_string()])
            .unwrap_or_default(),
        seed,
        duration_s,
        lockstep: false,
        deadline_us: 800,
        safe_after_misses: 20,
        busy_poll: false,
        // A drive is woken by the bus's SYNC: no timer to wake early for.
        wake_lead_us: 0,
        // The emulated drive answers within its deadline like hardware would: real-time
        // priority and locked memory (refusals are reported and it carries on).
        rt_plant: RtRequest {
            priority: Some(80),
            cpu: None,
            mlock: true,
            dma_latency: true,
        },
        rt_controller: RtRequest::default(),
        rt_bridge: RtRequest::default(),
        noise_canary: false,
        with_bridge: false,
        hlog: false,
        run_dir,
        peer_timeout_s: 10.0,
        plant_is_drive: true,
        no_plant: false,
        max_demand: None,
        rearm_after_commands: None,
        controller_build: None,
        controller_build_id: None,
        soak: false,
    })
}

#[cfg(test)]
mod tests {
    /// No period start of a period that shares a factor with 1 ms falls on a whole
    /// millisecond (the kernel tick's grid); each stays at least half that factor away.
    #[test]
    fn no_period_starts_on_the_tick_grid() {
        for (period_ns, offset_ns) in [
            (1_000_000, 500_000),
            (2_000_000, 500_000),
            (500_000, 250_000),
            (1_500_000, 250_000),
            (250_000, 125_000),
            (300_000, 50_000),
        ] {
            assert_eq!(super::grid_offset_ns(period_ns), offset_ns, "{period_ns}");
            let t0 = super::first_period_ns(123_456_789_012, period_ns);
            for k in 0..10_000u64 {
                let r = (t0 + k * period_ns) % 1_000_000;
                let from_tick = r.min(1_000_000 - r);
                assert!(
                    from_tick >= offset_ns,
                    "{period_ns}: k = {k} at {r} ns past a ms"
                );
            }
        }
    }
}
