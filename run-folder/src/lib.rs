//! The run folder: the directory `hil run` and `hil soak` write for each run, the one boundary
//! between the processes of a run (`hil plant`, `hil controller`, `hil bridge`, the
//! orchestrator) and the report (`hil run`'s, `hil soak`'s, `hil report RUN_DIR`'s).
//!
//! Every file of the folder is named here and only here, with the type it holds: each process
//! writes a file through its accessor ([`RunFolder`]) and every reader reads it back through
//! the same accessor, into the same struct. The data types it holds are its own (re-exported
//! where they used to live) or come from the `transport` and `rt` crates; it knows the
//! scenario document only to resolve a run's plan from `run.json` ([`RunConfig::plan`]).
//!
//! The files (`<run_dir>/...`):
//!
//! | file | written by | type |
//! |---|---|---|
//! | `run.json` | orchestrator, before the processes start | [`RunConfig`] (holds `format_version`) |
//! | `scenario.json` | orchestrator | the scenario as loaded (`scenarios::Scenario`) |
//! | `<process>.ready` | each process when its ports exist | its pid, as text |
//! | `plant-start.json` | plant | [`PlantStart`] |
//! | `plant-timing.json` | plant | [`PlantTiming`] |
//! | `<process>-rt.json` | each process | [`rt::RtGranted`] |
//! | `<process>-cpu.json` | each process | [`CpuUse`] |
//! | `plant-loop.json`, `controller-loop.json` | plant, controller | [`LoopAllocationCounts`] |
//! | `controller-link.json` | controller, over CAN | [`FieldSaturations`] |
//! | `controller-build.json` | controller, a `--controller-lib` build | [`BuildContract`] |
//! | `bridge-report.json` | bridge | [`BridgeReport`] |
//! | `status.json` | bridge, soak, every second | [`SoakStatus`] |
//! | `trace.csv` / `trace.mcap` | bridge (`hil run` / `hil soak`) | `analysis::trace` / `analysis::soak::trace` |
//! | `bus.log` | bridge, over CAN | the bus monitor's log |
//! | `round-trip.hlog` | bridge, `--hlog` | HdrHistogram interval log |
//! | `host-steal.jsonl` | orchestrator, soak | `crate::steal::StealInterval` per line |
//! | `memory.json` | orchestrator | [`MemoryWatch`] |
//! | `process-faults.json` | orchestrator | `Vec<`[`InjectionLog`]`>` |
//! | `processes.json` | orchestrator | `Vec<`[`ProcessExit`]`>` |
//! | `stop.json` | orchestrator, a run stopped during start-up | [`StopRecord`] |
//! | `report.json`, `summary.html`, `summary.md`, `plots/` | soak report | `analysis::soak::report` |
//!
//! The folder's format is versioned: `run.json` holds `format_version` ([`RUN_FORMAT_VERSION`]);
//! a folder of another version is refused with an error naming the file and both versions
//! ([`RunFolder::open`], [`RunConfig::load`]). A `run.json` without the key was written before
//! the key existed, by a `hil` whose files were these: it is version 1.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rt::stats::LatencySummary;
use rt::RtRequest;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

pub use rt::RtGranted;
pub use transport::can::protocol::FieldSaturations;

mod bridge;
mod build;
mod plan;
pub mod steal;

pub use bridge::{BridgeReport, MonitorLoss, NoiseAttribution, Timing, WakeMode};
pub use build::{BuildContract, BuildIdentity, BuildStepFailure};

/// The format of the run folder this `hil` writes and reads (`format_version` in `run.json`).
/// Bump it when a file changes in a way an older reader would misread.
pub const RUN_FORMAT_VERSION: u32 = 1;

/// The report `hil sim` writes by default, `out/<scenario>/sim-report.json` (not in a run
/// folder: one file for all runs).
pub const SIM_REPORT_FILE: &str = "sim-report.json";
/// The report `hil run` writes by default, `out/<scenario>/run-report.json`, beside the runs'
/// folders.
pub const RUN_REPORT_FILE: &str = "run-report.json";

/// The names of the files, in one place (see the module's doc for what each holds).
pub mod names {
    pub const RUN: &str = "run.json";
    pub const SCENARIO: &str = "scenario.json";
    pub const PLANT_START: &str = "plant-start.json";
    pub const PLANT_TIMING: &str = "plant-timing.json";
    pub const CONTROLLER_LINK: &str = "controller-link.json";
    pub const CONTROLLER_BUILD: &str = "controller-build.json";
    pub const BRIDGE_REPORT: &str = "bridge-report.json";
    pub const STATUS: &str = "status.json";
    pub const TRACE_CSV: &str = "trace.csv";
    pub const TRACE_MCAP: &str = "trace.mcap";
    pub const BUS_LOG: &str = "bus.log";
    pub const ROUND_TRIP_HLOG: &str = "round-trip.hlog";
    pub const HOST_STEAL: &str = "host-steal.jsonl";
    pub const MEMORY: &str = "memory.json";
    pub const PROCESS_FAULTS: &str = "process-faults.json";
    pub const PROCESSES: &str = "processes.json";
    pub const STOP: &str = "stop.json";
    pub const SOAK_REPORT: &str = "report.json";
    pub const SUMMARY_HTML: &str = "summary.html";
    pub const SUMMARY_MD: &str = "summary.md";
    pub const PLOTS: &str = "plots";
    /// `<process>.ready`.
    pub const READY_SUFFIX: &str = ".ready";
    /// `<process>-rt.json`.
    pub const RT_SUFFIX: &str = "-rt.json";
    /// `<process>-cpu.json`.
    pub const CPU_SUFFIX: &str = "-cpu.json";
    /// `<process>-loop.json`.
    pub const LOOP_SUFFIX: &str = "-loop.json";
}

/// The processes of a run, by the names their files carry.
pub const PROCESSES: [&str; 3] = ["plant", "controller", "bridge"];
/// The processes whose real-time loops count their allocations.
pub const LOOP_PROCESSES: [&str; 2] = ["plant", "controller"];

/// Writes `bytes` to `path` through a temporary file and a rename: a reader never sees half.
///
/// The file is the user's alone (mode 0600): `run.json` holds the run's link key.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(&tmp)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    f.write_all(bytes)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// How a JSON file is laid out (each file keeps the layout it has always had).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Pretty,
    Compact,
}

/// One JSON file of a run folder holding a `T`: its path, and the typed read and write.
#[derive(Debug, Clone)]
pub struct RunFile<T> {
    path: PathBuf,
    layout: Layout,
    _t: PhantomData<fn() -> T>,
}

impl<T: Serialize + DeserializeOwned> RunFile<T> {
    fn new(path: PathBuf, layout: Layout) -> Self {
        Self {
            path,
            layout,
            _t: PhantomData,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn exists(&self) -> bool {
        self.path.exists()
    }

    /// Reads the file: `Ok(None)` when it is missing (a process that died before writing
    /// it); an error naming the file when it cannot be read or does not hold a `T`.
    pub fn read(&self) -> Result<Option<T>> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => {
                return Err(e).with_context(|| format!("cannot read {}", self.path.display()))
            }
        };
        serde_json::from_str(&text)
            .map(Some)
            .with_context(|| format!("{}: not what a run folder holds there", self.path.display()))
    }

    /// The file's contents; `None` when it is missing or unreadable (what a report shows as
    /// absent, as it did before the files were typed).
    pub fn get(&self) -> Option<T> {
        self.read().ok().flatten()
    }

    /// Writes `v` atomically (see [`write_atomic`]).
    pub fn write(&self, v: &T) -> Result<()> {
        let text = match self.layout {
            Layout::Pretty => serde_json::to_string_pretty(v)?,
            Layout::Compact => serde_json::to_string(v)?,
        };
        write_atomic(&self.path, text.as_bytes())
    }
}

/// A run's folder (see the module's doc for its files).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFolder {
    dir: PathBuf,
}

impl RunFolder {
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// Opens the folder of a finished (or crashed) run: reads its `run.json` (checking its
    /// format version) and points the configuration at `dir`, wherever the folder was moved.
    pub fn open(dir: &Path) -> Result<(Self, RunConfig)> {
        let folder = Self::new(dir);
        let cfg = RunConfig::load(&folder.file(names::RUN))
            .with_context(|| format!("{} is not a run folder", dir.display()))?;
        let cfg = RunConfig {
            run_dir: dir.to_path_buf(),
            ..cfg
        };
        Ok((folder, cfg))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn json<T: Serialize + DeserializeOwned>(&self, name: &str) -> RunFile<T> {
        RunFile::new(self.file(name), Layout::Pretty)
    }

    /// `run.json`. Read it with [`RunConfig::load`] (which checks the format version).
    pub fn run_config(&self) -> RunFile<RunConfig> {
        self.json(names::RUN)
    }

    /// `scenario.json`: the folder's copy of the scenario, read with `scenarios::load`.
    pub fn scenario(&self) -> PathBuf {
        self.file(names::SCENARIO)
    }

    /// `<process>.ready`: the process's ports exist; holds its pid.
    pub fn ready(&self, process: &str) -> PathBuf {
        self.file(&format!("{process}{}", names::READY_SUFFIX))
    }

    pub fn plant_start(&self) -> RunFile<PlantStart> {
        RunFile::new(self.file(names::PLANT_START), Layout::Compact)
    }

    pub fn plant_timing(&self) -> RunFile<PlantTiming> {
        self.json(names::PLANT_TIMING)
    }

    /// `<process>-rt.json`.
    pub fn rt(&self, process: &str) -> RunFile<RtGranted> {
        self.json(&format!("{process}{}", names::RT_SUFFIX))
    }

    /// `<process>-cpu.json`.
    pub fn cpu(&self, process: &str) -> RunFile<CpuUse> {
        self.json(&format!("{process}{}", names::CPU_SUFFIX))
    }

    /// `<process>-loop.json`.
    pub fn loop_allocations(&self, process: &str) -> RunFile<LoopAllocationCounts> {
        self.json(&format!("{process}{}", names::LOOP_SUFFIX))
    }

    /// `controller-link.json`: over CAN, the demands the controller sent saturated (only
    /// `demand` is the controller's).
    pub fn controller_link(&self) -> RunFile<FieldSaturations> {
        self.json(names::CONTROLLER_LINK)
    }

    /// `controller-build.json`: a controller build's real-time contract over the run (its
    /// step times against the deadline, its C allocations, the step that failed).
    pub fn controller_build(&self) -> RunFile<BuildContract> {
        self.json(names::CONTROLLER_BUILD)
    }

    /// `bridge-report.json`; its `run` is the run's `analysis::report::RunReport`.
    pub fn bridge_report(&self) -> RunFile<BridgeReport> {
        self.json(names::BRIDGE_REPORT)
    }

    pub fn status(&self) -> RunFile<SoakStatus> {
        RunFile::new(self.file(names::STATUS), Layout::Compact)
    }

    pub fn trace_csv(&self) -> PathBuf {
        self.file(names::TRACE_CSV)
    }

    pub fn trace_mcap(&self) -> PathBuf {
        self.file(names::TRACE_MCAP)
    }

    pub fn bus_log(&self) -> PathBuf {
        self.file(names::BUS_LOG)
    }

    pub fn round_trip_hlog(&self) -> PathBuf {
        self.file(names::ROUND_TRIP_HLOG)
    }

    pub fn host_steal(&self) -> PathBuf {
        self.file(names::HOST_STEAL)
    }

    pub fn memory(&self) -> RunFile<MemoryWatch> {
        self.json(names::MEMORY)
    }

    pub fn process_faults(&self) -> RunFile<Vec<InjectionLog>> {
        self.json(names::PROCESS_FAULTS)
    }

    pub fn processes(&self) -> RunFile<Vec<ProcessExit>> {
        self.json(names::PROCESSES)
    }

    pub fn stop(&self) -> RunFile<StopRecord> {
        RunFile::new(self.file(names::STOP), Layout::Compact)
    }

    /// `report.json`: the soak's report (`analysis::soak::report::SoakReport`).
    pub fn soak_report(&self) -> PathBuf {
        self.file(names::SOAK_REPORT)
    }

    pub fn summary_html(&self) -> PathBuf {
        self.file(names::SUMMARY_HTML)
    }

    pub fn summary_md(&self) -> PathBuf {
        self.file(names::SUMMARY_MD)
    }

    pub fn plots(&self) -> PathBuf {
        self.file(names::PLOTS)
    }
}

/// The link that closes the loop between the plant and the controller. The bridge's
/// records (truth, telemetry) travel over iceoryx2 whatever the link.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkSpec {
    /// iceoryx2 shared memory.
    Iceoryx2,
    /// SocketCAN on an interface (`vcan0`, `can0`), classic CAN or CAN FD.
    Can { iface: String, fd: bool },
}

impl LinkSpec {
    /// Parses `iceoryx2` or `can:IFACE`; `fd` selects the CAN FD frame set.
    pub fn parse(s: &str, fd: bool) -> Result<Self> {
        match s.split_once(':') {
            None if s == "iceoryx2" => {
                anyhow::ensure!(!fd, "--can-fd needs --link can:IFACE");
                Ok(LinkSpec::Iceoryx2)
            }
            Some(("can", iface)) if !iface.is_empty() && iface.len() < 16 => Ok(LinkSpec::Can {
                iface: iface.to_string(),
                fd,
            }),
            _ => bail!("--link {s}: expected `iceoryx2` or `can:IFACE` (for example can:vcan0)"),
        }
    }

    /// `iceoryx2`, `can:vcan0` or `canfd:vcan0`, for reports.
    pub fn name(&self) -> String {
        match self {
            LinkSpec::Iceoryx2 => "iceoryx2".into(),
            LinkSpec::Can { iface, fd: false } => format!("can:{iface}"),
            LinkSpec::Can { iface, fd: true } => format!("canfd:{iface}"),
        }
    }
}

/// A `run.json` without `format_version` predates the key: its files are version 1's.
fn format_version_1() -> u32 {
    1
}

/// Everything the three processes of one run need, written by `hil run` as `run.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The run folder's format ([`RUN_FORMAT_VERSION`]).
    // Default: a `run.json` written before the key existed is version 1 (see the module doc).
    #[serde(default = "format_version_1")]
    pub format_version: u32,
    /// Unique per run: names the iceoryx2 services.
    pub run_id: String,
    /// The run's link key, 64 hex digits (`transport::wire::LinkKey`): every iceoryx2 sample
    /// and command of the run carries its keyed MAC. Drawn for each run; only in this file
    /// (mode 0600), never on a command line or in an environment.
    // Default: folders written before the key existed (no MAC).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_key: Option<String>,
    /// The link that closes the loop.
    pub link: LinkSpec,
    /// The scenario file.
    pub scenario: PathBuf,
    /// Index of the plan among the scenario's plans for `controllers`/`seed` below.
    pub plan_index: usize,
    /// The law filter the plan was made with.
    pub controllers: Vec<String>,
    /// The seed of the run.
    pub seed: u64,
    /// Overrides the scenario's duration, s.
    pub duration_s: Option<f64>,
    /// The plant advances only when the command for the current sample has arrived.
    pub lockstep: bool,
    /// Command deadline after the start of each period, us (real time only).
    pub deadline_us: u64,
    /// Consecutive deadline misses after which the plant enters its safe state.
    pub safe_after_misses: u64,
    /// The controller spins on the subscriber instead of sleeping on the event.
    pub busy_poll: bool,
    /// The plant wakes this long before each period and spins to its start
    /// (`rt::sleep_then_spin_until_ns`), then polls for the command for up to as long (on
    /// two CPUs); the controller polls from as long before each sample; 0: it sleeps to the
    /// start. Absent in a `run.json`
    /// written before it: 0.
    #[serde(default)]
    pub wake_lead_us: u64,
    /// Real-time settings per process.
    pub rt_plant: RtRequest,
    pub rt_controller: RtRequest,
    pub rt_bridge: RtRequest,
    /// Run the machine-noise canary in the bridge.
    pub noise_canary: bool,
    /// Start the bridge (off only to measure what the bridge costs the loop).
    pub with_bridge: bool,
    /// The bridge writes an HdrHistogram interval log of the round trip (`round-trip.hlog`,
    /// one interval per second).
    pub hlog: bool,
    /// The folder of the run's files.
    pub run_dir: PathBuf,
    /// How long a lockstep process waits for its peer before it gives up, s.
    pub peer_timeout_s: f64,
    /// The plant answers SYNC from the bus instead of sending it: a drive emulator
    /// (`hil drive-emulator`), to rehearse the bench on vcan.
    // Default: older folders' `run.json` (and hand-written ones) lack the key: false.
    #[serde(default)]
    pub plant_is_drive: bool,
    /// No plant emulator: the controller sends SYNC and drives a real drive (the bench).
    // Default: older folders' `run.json` lack the key: false.
    #[serde(default)]
    pub no_plant: bool,
    /// The largest |demand| the controller sends, drive units (the bench's torque limit).
    // Default: older folders' `run.json` lack the key: no limit.
    #[serde(default)]
    pub max_demand: Option<f64>,
    /// The plant leaves its safe state after this many consecutive on-time commands; latched
    /// when `None`.
    // Default: older folders' `run.json` lack the key: latched.
    #[serde(default)]
    pub rearm_after_commands: Option<u64>,
    /// The controller: the built-in laws (`None`), a C-ABI library, or an executable.
    // Default: older folders' `run.json` lack the key: the built-in laws.
    #[serde(default)]
    pub controller_build: Option<ControllerBuild>,
    /// The controller build's identity (its file's path and SHA-256), taken when the run
    /// was planned; `None` for the built-in laws.
    // Default: older folders' `run.json` lack the key.
    #[serde(default)]
    pub controller_build_id: Option<BuildIdentity>,
    /// Soak mode: the bridge streams the trace (MCAP) and keeps no rows in memory, and writes
    /// `status.json` every second for the progress line.
    // Default: older folders' `run.json` lack the key: not a soak.
    #[serde(default)]
    pub soak: bool,
}

/// A controller build under test, in place of the built-in laws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerBuild {
    /// A shared library implementing `include/hil_controller.h`, loaded into the controller
    /// process; its parameters per axis are the plan's `build_params` (the scenario's
    /// `gains.build`, else the PID gains of a `pid` run).
    Library { path: PathBuf },
    /// An executable started with `sh -c`, which speaks the link protocol itself.
    Command { command: String },
}

impl RunConfig {
    /// Reads `run.json`; refuses one of another format version, naming the file and both
    /// versions.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        // The version first: a newer folder may hold keys this `hil` does not know.
        #[derive(Deserialize)]
        struct Version {
            #[serde(default = "format_version_1")]
            format_version: u32,
        }
        let v: Version = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a run configuration", path.display()))?;
        if v.format_version != RUN_FORMAT_VERSION {
            bail!(
                "{}: run folder format version {}, but this hil reads version {} \
                 (use the hil that wrote it)",
                path.display(),
                v.format_version,
                RUN_FORMAT_VERSION
            );
        }
        serde_json::from_str(&text)
            .with_context(|| format!("{}: not a run configuration", path.display()))
    }

    /// The run's folder.
    pub fn folder(&self) -> RunFolder {
        RunFolder::new(&self.run_dir)
    }

    /// A file of the run by its name; prefer [`Self::folder`]'s accessors, which name them.
    pub fn file(&self, name: &str) -> PathBuf {
        self.run_dir.join(name)
    }
}

/// `plant-start.json`: the plant's `t0` (CLOCK_MONOTONIC, ns), from which the orchestrator
/// times the process faults and the soak's progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlantStart {
    pub t0_ns: u64,
}

/// The plant's own view of the loop's timing, written to `plant-timing.json`: it does not
/// depend on the bridge, so runs with and without the bridge can be compared.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantTiming {
    pub periods: u64,
    pub round_trip_us: LatencySummary,
    pub plant_wake_lateness_us: LatencySummary,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub late_commands: u64,
    pub safe_state_entries: u64,
    /// Samples the link refused to send (a CAN bus-off).
    // Default: folders written before the key existed lack it: none counted.
    #[serde(default)]
    pub send_errors: u64,
    /// Over CAN: the sample values (encoder counts, gyro LSB) sent saturated, per field and
    /// axis; absent over iceoryx2, which carries the values as they are.
    // Default: absent over iceoryx2 (not written).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field_saturations: Option<FieldSaturations>,
}

/// `<process>-loop.json`: the allocations of a real-time loop after its first periods
/// (counted by `runtime::LoopAllocations`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoopAllocationCounts {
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
}

/// CPU time of a process, written to `<process>-cpu.json` when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CpuUse {
    pub user_s: f64,
    pub system_s: f64,
    pub wall_s: f64,
    /// `(user + system) / wall`, in % of one CPU.
    pub cpu_pct: f64,
    /// Peak resident set size, KiB.
    pub max_rss_kib: i64,
}

/// The soak's `status.json`, for the progress line: cycles, misses, the round trip's p99 of
/// the last second and the worst so far. (Keys in the order the file has always had.)
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SoakStatus {
    pub cycles: u64,
    pub deadline_misses: u64,
    /// Bit i: the scenario's fault i is active.
    pub faults_active: u32,
    pub overruns: u64,
    pub p99_us: Option<f64>,
    pub plant_time_s: f64,
    pub safe_state_entries: u64,
    pub worst_p99_us: Option<f64>,
}

/// How one process of a run ended (`processes.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessExit {
    pub name: String,
    /// `exit 0`, `exit 2`, `killed by SIGKILL`, ...
    pub status: String,
    pub success: bool,
    /// Stopped by the orchestrator (after another process died, or Ctrl-C).
    pub stopped: bool,
    /// Its process id.
    // Default: folders written before the key existed lack it.
    #[serde(default)]
    pub pid: Option<u32>,
}

/// When a process or bus fault was actually injected, for the report
/// (`process-faults.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InjectionLog {
    /// Index in the scenario's `faults`.
    pub index: usize,
    pub kind: String,
    /// Plant time of the injection and of its end, s (null when it never happened).
    pub injected_at_s: Option<f64>,
    pub ended_at_s: Option<f64>,
    /// The controller was started again at this plant time, s.
    pub restarted_at_s: Option<f64>,
    /// What was done, or why not.
    pub note: String,
    /// `can_error_frames`: the error frames written to the bus.
    // Default: only `can_error_frames` writes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_frames_written: Option<u64>,
}

/// Resident set size of each process (`memory.json`): its first sample (the start of the
/// run), its last (the end) and its peak, KiB.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryWatch {
    pub processes: std::collections::BTreeMap<String, MemoryUse>,
}

/// See [`MemoryWatch`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryUse {
    pub start_kib: u64,
    pub end_kib: u64,
    pub max_kib: u64,
    pub samples: u64,
}

/// `stop.json`: why the orchestrator stopped the run when the usual records do not say it
/// (Ctrl-C during start-up).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StopRecord {
    pub reason: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(dir: &Path) -> RunConfig {
        RunConfig {
            format_version: RUN_FORMAT_VERSION,
            run_id: "t".into(),
            link_key: None,
            link: LinkSpec::Iceoryx2,
            scenario: "s.json".into(),
            plan_index: 0,
            controllers: vec!["pid".into()],
            seed: 7,
            duration_s: Some(1.5),
            lockstep: true,
            deadline_us: 800,
            safe_after_misses: 20,
            busy_poll: false,
            wake_lead_us: 0,
            rt_plant: RtRequest::default(),
            rt_controller: RtRequest::default(),
            rt_bridge: RtRequest::default(),
            noise_canary: false,
            with_bridge: true,
            hlog: false,
            run_dir: dir.to_path_buf(),
            peer_timeout_s: 10.0,
            plant_is_drive: false,
            no_plant: false,
            max_demand: None,
            rearm_after_commands: Some(5),
            controller_build: None,
            controller_build_id: None,
            soak: true,
        }
    }

    #[test]
    fn a_run_folder_round_trips_through_its_accessors() {
        let d = tempfile::tempdir().unwrap();
        let cfg = config(d.path());
        let f = cfg.folder();
        f.run_config().write(&cfg).unwrap();
        f.plant_start().write(&PlantStart { t0_ns: 42 }).unwrap();
        f.stop()
            .write(&StopRecord {
                reason: "why".into(),
            })
            .unwrap();
        let procs = vec![ProcessExit {
            name: "plant".into(),
            status: "exit 0".into(),
            success: true,
            stopped: false,
            pid: Some(3),
        }];
        f.processes().write(&procs).unwrap();
        let counts = LoopAllocationCounts {
            periods: 9,
            allocations: 1,
            link_allocations: 2,
            from_period: 3,
        };
        f.loop_allocations("plant").write(&counts).unwrap();
        let moved = tempfile::tempdir().unwrap();
        for e in std::fs::read_dir(d.path()).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), moved.path().join(e.file_name())).unwrap();
        }
        let (g, back) = RunFolder::open(moved.path()).unwrap();
        assert_eq!(
            back,
            RunConfig {
                run_dir: moved.path().to_path_buf(),
                ..cfg
            }
        );
        assert_eq!(
            g.plant_start().read().unwrap(),
            Some(PlantStart { t0_ns: 42 })
        );
        assert_eq!(g.stop().get().unwrap().reason, "why");
        assert_eq!(g.processes().get().unwrap(), procs);
        assert_eq!(g.loop_allocations("plant").get(), Some(counts));
        // A file that is not there is absent, not an error.
        assert_eq!(g.memory().read().unwrap(), None);
        assert_eq!(g.loop_allocations("controller").get(), None);
        // The keys the files have always had.
        let start = std::fs::read_to_string(g.plant_start().path()).unwrap();
        assert_eq!(start, r#"{"t0_ns":42}"#);
        assert!(g.run_config().path().ends_with("run.json"));
        assert!(g
            .loop_allocations("plant")
            .path()
            .ends_with("plant-loop.json"));
        assert!(g.rt("bridge").path().ends_with("bridge-rt.json"));
        assert!(g.ready("controller").ends_with("controller.ready"));
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(g.run_config().path()).unwrap()).unwrap();
        assert_eq!(run["format_version"], RUN_FORMAT_VERSION);
    }

    #[test]
    fn a_folder_of_another_format_version_is_refused_naming_the_file_and_the_versions() {
        let d = tempfile::tempdir().unwrap();
        let cfg = config(d.path());
        let mut v = serde_json::to_value(&cfg).unwrap();
        v["format_version"] = 99.into();
        // A newer format may hold keys this one does not know: the version is said first.
        v["something_new"] = true.into();
        std::fs::write(cfg.folder().run_config().path(), v.to_string()).unwrap();
        let e = format!("{:#}", RunFolder::open(d.path()).unwrap_err());
        assert!(e.contains("run.json"), "{e}");
        assert!(e.contains("format version 99"), "{e}");
        assert!(
            e.contains(&format!("reads version {RUN_FORMAT_VERSION}")),
            "{e}"
        );
    }

    #[test]
    fn a_run_json_older_than_the_version_key_is_version_1() {
        let d = tempfile::tempdir().unwrap();
        let cfg = config(d.path());
        let mut v = serde_json::to_value(&cfg).unwrap();
        v.as_object_mut().unwrap().remove("format_version");
        std::fs::write(cfg.folder().run_config().path(), v.to_string()).unwrap();
        let (_, back) = RunFolder::open(d.path()).unwrap();
        assert_eq!(back.format_version, 1);
    }

    #[test]
    fn a_file_that_does_not_hold_its_type_is_an_error_naming_it() {
        let d = tempfile::tempdir().unwrap();
        let f = RunFolder::new(d.path());
        std::fs::write(f.plant_start().path(), "{\"t0\": 1}").unwrap();
        let e = format!("{:#}", f.plant_start().read().unwrap_err());
        assert!(e.contains("plant-start.json"), "{e}");
        assert_eq!(f.plant_start().get(), None);
    }
}
