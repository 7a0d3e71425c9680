//! `hil`: the command-line front end of the gimbal HIL harness.
//!
//! Exit codes: 0 pass (or not judged: no gate), 1 a gate (verdict) failed, 2 an error (bad
//! input, I/O, ...), 3 inconclusive (a gate failed only over a window the machine caused).
//!
//! One module per command under [`cmd`], each in three steps as ripgrep does it: its
//! arguments are *defined* (a clap `Args` struct), *validated* before any work starts (every
//! value against its file and limits, with an error naming the flag or the file's field), and
//! then *run*. This file only parses the command line, installs the stop flag of the commands
//! that stop on one, and maps the outcome to the exit code.

// The flags' doc comments are the help text (`out/<scenario name>` is not HTML).
#![allow(rustdoc::invalid_html_tags)]

mod bench_link;
mod bench_loop;
mod c_alloc;
mod can_tools;
mod cmd;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use analysis::verdict::Verdict;
use runtime::stop_flag;

#[derive(Debug, Parser)]
#[command(
    name = "hil",
    version,
    about = "Hardware-in-the-loop test harness for gimbal motion controllers"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario in-process, in lockstep, as fast as the CPU allows.
    Sim(cmd::sim::Args),
    /// Run a scenario in real time: the plant emulator, the controller and the bridge as three
    /// processes closing the 1 kHz loop over iceoryx2.
    Run(cmd::run::Args),
    /// Soak-test a controller: a real-time run of hours with the scenario's faults injected,
    /// a progress line, the trace streamed to `trace.mcap`, and a verdict, a report, plots and
    /// a summary page (exit 0 pass, 1 fail, 2 error).
    Soak(cmd::soak::Args),
    /// Run a scenario over a grid of seeds, inertia deviations and parameter values, in
    /// lockstep, in parallel on all cores: each point as a JSON line, the distribution of
    /// every metric and the gates' pass rates (`--shard K/N` and `hil sweep merge` for a
    /// batch engine).
    Sweep(cmd::sweep::Args),
    /// Rebuild a soak's report, plots and summary from its run folder (its trace.mcap), e.g.
    /// after a crash or a Ctrl-C; `--csv` exports the trace as CSV.
    Report(cmd::report::Args),
    /// A drive emulator on a CAN bus: the plant of a scenario answering SYNC from the bus,
    /// as a real drive would, to rehearse `hil run --no-plant` on vcan.
    DriveEmulator(cmd::drive::Args),
    /// (internal) The plant-emulator process of a run.
    #[command(hide = true)]
    Plant(cmd::process::Args),
    /// (internal) The controller process of a run.
    #[command(hide = true)]
    Controller(cmd::process::Args),
    /// (internal) The bridge process of a run.
    #[command(hide = true)]
    Bridge(cmd::process::Args),
    /// Check scenario files without running them.
    Check(cmd::check::Args),
    /// What this machine grants a real-time run (limits, RT throttling, cpu_dma_latency, CPU
    /// isolation, the iceoryx2 directory, CAN interfaces) and what to change.
    Doctor(cmd::doctor::Args),
    /// Print the JSON Schema of scenario files.
    Schema(cmd::schema::Args),
    /// Print the DBC file of the CAN frame protocol (classic, or CAN FD with --fd).
    Dbc(cmd::can::DbcArgs),
    /// Worst-case bus load and response times of the CAN frame set (classic and CAN FD).
    Busload(cmd::can::BusloadArgs),
    /// Measure the harness's building blocks.
    Bench {
        #[command(subcommand)]
        what: cmd::bench::BenchCommand,
    },
}

/// Counts allocations so the real-time loops can report that they make none.
#[global_allocator]
static ALLOC: runtime::alloc_count::CountingAlloc = runtime::alloc_count::CountingAlloc;

impl Command {
    /// The commands that stop on a flag (the real-time loop, its processes): SIGINT, SIGTERM
    /// and SIGHUP set it from the very start, before any work (a Ctrl-C during start-up still
    /// ends with a report). The others keep the default actions: a Ctrl-C stops a `hil sim`.
    fn stops_on_flag(&self) -> bool {
        matches!(
            self,
            Command::Run(_)
                | Command::Soak(_)
                | Command::DriveEmulator(_)
                | Command::Plant(_)
                | Command::Controller(_)
                | Command::Bridge(_)
        )
    }

    /// Runs the command; returns its verdict.
    fn run(self) -> Result<Verdict> {
        let passed = match self {
            Command::Sim(a) => return cmd::sim::run(a),
            Command::Sweep(a) => return cmd::sweep::run(a),
            Command::Run(a) => return cmd::run::run(a),
            Command::Soak(a) => return cmd::soak::run(a),
            Command::Report(a) => return cmd::report::run(a),
            Command::DriveEmulator(a) => cmd::drive::run(a),
            Command::Plant(a) => cmd::process::run("plant", a, runtime::plant::run),
            Command::Controller(a) => cmd::process::run("controller", a, runtime::controller::run),
            Command::Bridge(a) => cmd::process::run("bridge", a, runtime::monitor::run),
            Command::Check(a) => cmd::check::run(a),
            Command::Doctor(a) => cmd::doctor::run(a),
            Command::Schema(a) => cmd::schema::run(a),
            Command::Dbc(a) => cmd::can::dbc(a),
            Command::Busload(a) => cmd::can::busload(a),
            Command::Bench { what } => cmd::bench::run(what),
        };
        passed.map(Verdict::from_passed)
    }
}

fn main() -> ExitCode {
    c_alloc::install();
    let cli = Cli::parse();
    if cli.command.stops_on_flag() {
        if let Err(e) = stop_flag() {
            eprintln!("error: cannot install the signal handlers: {e:#}");
            return ExitCode::from(Verdict::Error.exit_code());
        }
    }
    let verdict = match cli.command.run() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e:#}");
            Verdict::Error
        }
    };
    ExitCode::from(verdict.exit_code())
}
